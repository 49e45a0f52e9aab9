//! The point-cloud stage 1's settings, saved beside its weights.

use serde::{Deserialize, Serialize};

/// The network and how a frame becomes its input.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CloudConfig {
    pub name: String,
    /// Categories (things then stuff), from the dataset's vocabulary.
    pub num_classes: usize,
    /// Which of them are things.
    pub things: Vec<bool>,
    /// Voxel edge in metres.
    pub voxel_size: f64,
    /// Depths at or beyond this many metres are dropped (the paper's λ).
    pub max_depth: f64,
    /// The most voxels a frame may have: a frame with more is an error
    /// that names this field (raise it or the voxel size).
    pub max_voxels: usize,
    /// Channels of the U-Net's levels, finest first; each level below the
    /// first is one 2³ stride-2 step coarser.
    pub widths: Vec<usize>,
    /// Channels of the per-site features the dynamic kernels read.
    pub kernel_features: usize,
    /// Hidden width of the dynamic mask head.
    pub mask_hidden: usize,
    pub candidates: CandidateConfig,
}

/// How instance candidates are mined from the centroid heat map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CandidateConfig {
    /// Lowest heat (sigmoid) of a candidate.
    pub score: f32,
    /// A candidate is the highest heat within this radius (metres), and
    /// candidates whose predicted centroids lie closer than it are one.
    pub radius: f64,
    /// The most candidates per frame.
    pub max: usize,
    /// Candidates whose masks overlap by more than this IoU are merged.
    pub merge_iou: f64,
    /// Instances with fewer sites are dropped.
    pub min_sites: usize,
}

impl Default for CandidateConfig {
    fn default() -> Self {
        CandidateConfig {
            score: 0.3,
            radius: 0.12,
            max: 32,
            merge_iou: 0.3,
            min_sites: 3,
        }
    }
}

impl CloudConfig {
    /// What trains on a 2-core CPU: three levels of 16, 32 and 48
    /// channels at 4 cm voxels.
    pub fn cpu_small(num_classes: usize, things: Vec<bool>) -> CloudConfig {
        CloudConfig {
            name: "points_cpu_small".into(),
            num_classes,
            things,
            voxel_size: 0.04,
            max_depth: 4.0,
            max_voxels: 60_000,
            widths: vec![16, 32, 48],
            kernel_features: 16,
            mask_hidden: 8,
            candidates: CandidateConfig::default(),
        }
    }

    /// Parameters of one dynamic mask head: `(F + 3) → H → 1`.
    pub fn kernel_params(&self) -> usize {
        let (f, h) = (self.kernel_features, self.mask_hidden);
        (f + 3) * h + h + h + 1
    }

    /// Checks the settings; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.voxel_size.is_finite() && self.voxel_size > 0.0) {
            return Err(format!(
                "voxel_size: expected a positive number of metres, got {}",
                self.voxel_size
            ));
        }
        if !(self.max_depth.is_finite() && self.max_depth > 0.0) {
            return Err(format!(
                "max_depth: expected a positive number of metres, got {}",
                self.max_depth
            ));
        }
        if self.widths.is_empty() || self.widths.contains(&0) {
            return Err(format!(
                "widths: expected one or more positive channel counts, got {:?}",
                self.widths
            ));
        }
        if self.things.len() != self.num_classes {
            return Err(format!(
                "things: expected {} flags (one per class), got {}",
                self.num_classes,
                self.things.len()
            ));
        }
        if self.kernel_features == 0 || self.mask_hidden == 0 || self.max_voxels == 0 {
            return Err(
                "kernel_features, mask_hidden, max_voxels: expected positive numbers".into(),
            );
        }
        Ok(())
    }
}
