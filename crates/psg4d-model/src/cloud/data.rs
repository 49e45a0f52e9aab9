//! Frames as voxelised point clouds with per-site targets: the class of
//! each site (the majority label of its points), the instance it belongs
//! to (things only), and the instance's centroid, from which the offset
//! and heat-map targets follow.

use super::config::CloudConfig;
use crate::sparse::{voxelize, Voxels, NONE};
use crate::{ModelError, Result};
use psg4d_data::points::{frame_cloud, PointsOptions};
use psg4d_data::Video;
use std::collections::{BTreeMap, HashMap};

/// One thing instance of a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Instance {
    /// The entity id in the dataset.
    pub entity: u32,
    pub class: usize,
    /// Its sites (rows).
    pub sites: Vec<u32>,
    /// Mean site position (metres, relative to the voxels' origin).
    pub centroid: [f32; 3],
    /// Heat-map spread: half the instance's RMS radius, at least one voxel.
    pub sigma: f32,
}

/// One frame ready for the network.
#[derive(Debug, Clone)]
pub struct CloudSample {
    pub voxels: Voxels,
    /// Class per site, or [`NONE`] (void: not supervised).
    pub class: Vec<u32>,
    /// Index into `instances` per site, or [`NONE`].
    pub instance: Vec<u32>,
    pub instances: Vec<Instance>,
    /// Entity id per point (0 = void), to score masks on points.
    pub point_entity: Vec<u32>,
}

impl CloudSample {
    /// Mean position of site `i` (metres from the origin).
    pub fn position(&self, i: usize) -> [f32; 3] {
        self.voxels.position(i)
    }

    /// The centroid-offset target of site `i` (zero off instances).
    pub fn offset_target(&self, i: usize) -> [f32; 3] {
        match self.instance[i] {
            NONE => [0.0; 3],
            k => {
                let (c, p) = (self.instances[k as usize].centroid, self.position(i));
                [c[0] - p[0], c[1] - p[1], c[2] - p[2]]
            }
        }
    }

    /// The heat-map target of site `i`: a Gaussian of its distance to its
    /// instance's centroid (zero off instances).
    pub fn heat_target(&self, i: usize) -> f32 {
        match self.instance[i] {
            NONE => 0.0,
            k => {
                let d = self.offset_target(i);
                let s = self.instances[k as usize].sigma;
                (-(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) / (2.0 * s * s)).exp()
            }
        }
    }
}

/// How the model makes a frame's cloud: camera coordinates, depths in
/// `(0, max_depth)`, no voxel filter (so point indices are those of
/// `psg4d points --max-depth` without `--voxel`).
pub fn points_options(cfg: &CloudConfig, frames: std::ops::Range<u32>) -> PointsOptions {
    PointsOptions {
        frames,
        max_depth: cfg.max_depth,
        voxel: None,
        world: false,
        filter: psg4d_data::points::PointFilter::None,
    }
}

/// The point cloud of frame `t` as the model sees it ([`points_options`]).
pub fn frame_points(
    video: &dyn Video,
    t: u32,
    cfg: &CloudConfig,
) -> Result<psg4d_geometry::PointCloud> {
    Ok(frame_cloud(video, t, &points_options(cfg, t..t + 1))?)
}

/// The ground truth of video `id` with point masks over the clouds the
/// model sees.
pub fn point_ground_truth(
    ds: &dyn psg4d_data::Dataset,
    id: &str,
    cfg: &CloudConfig,
) -> Result<psg4d_core::SceneGraph4D> {
    let n = ds.video(id)?.num_frames();
    Ok(psg4d_data::points::point_video(
        ds,
        id,
        &points_options(cfg, 0..n),
        &mut |_, _| Ok(()),
    )?)
}

/// Voxelises a cloud, with the config's budget.
pub fn voxels_of(
    cloud: &psg4d_geometry::PointCloud,
    cfg: &CloudConfig,
    at: &str,
) -> Result<Voxels> {
    if cloud.is_empty() {
        return Err(ModelError::Input(format!(
            "{at}: no point has a depth in (0, {} m) (max_depth); the frame has no depth the point model can use",
            cfg.max_depth
        )));
    }
    let v = voxelize(cloud, cfg.voxel_size, 0)?;
    if v.sites.len() > cfg.max_voxels {
        return Err(ModelError::Input(format!(
            "{at}: {} voxels of {} m exceed max_voxels {} (raise max_voxels or voxel_size)",
            v.sites.len(),
            cfg.voxel_size,
            cfg.max_voxels
        )));
    }
    Ok(v)
}

/// Frame `t` with targets; `class_of` maps entity ids to class indices.
pub fn sample(
    video: &dyn Video,
    t: u32,
    cfg: &CloudConfig,
    class_of: &HashMap<u32, usize>,
) -> Result<CloudSample> {
    let cloud = frame_points(video, t, cfg)?;
    sample_of(
        cloud,
        &format!("video {}, frame {t}", video.id()),
        cfg,
        class_of,
    )
}

/// [`sample`] of a cloud already made (`at` names its frame in errors).
fn sample_of(
    cloud: psg4d_geometry::PointCloud,
    at: &str,
    cfg: &CloudConfig,
    class_of: &HashMap<u32, usize>,
) -> Result<CloudSample> {
    let voxels = voxels_of(&cloud, cfg, at)?;
    let n = voxels.sites.len();
    let entity = &voxels.label;
    let class: Vec<u32> = entity
        .iter()
        .map(|e| class_of.get(e).map_or(NONE, |&c| c as u32))
        .collect();
    let mut by_entity: BTreeMap<u32, Vec<u32>> = BTreeMap::new();
    for (i, (&e, &c)) in entity.iter().zip(&class).enumerate() {
        if c != NONE && cfg.things[c as usize] {
            by_entity.entry(e).or_default().push(i as u32);
        }
    }
    let mut instance = vec![NONE; n];
    let mut instances = Vec::new();
    let pos = |i: u32| voxels.position(i as usize);
    for (e, sites) in by_entity {
        let k = instances.len() as u32;
        let mut c = [0f64; 3];
        for &s in &sites {
            instance[s as usize] = k;
            let p = pos(s);
            for a in 0..3 {
                c[a] += p[a] as f64 / sites.len() as f64;
            }
        }
        let rms = (sites
            .iter()
            .map(|&s| {
                let p = pos(s);
                (0..3).map(|a| (p[a] as f64 - c[a]).powi(2)).sum::<f64>()
            })
            .sum::<f64>()
            / sites.len() as f64)
            .sqrt();
        instances.push(Instance {
            entity: e,
            class: class_of[&e],
            sites,
            centroid: c.map(|v| v as f32),
            sigma: (0.5 * rms).max(cfg.voxel_size) as f32,
        });
    }
    Ok(CloudSample {
        voxels,
        class,
        instance,
        instances,
        point_entity: cloud.label,
    })
}

/// A frame of a video: (video id, frame).
pub type FrameRef = (String, u32);

/// Frames `0, stride, 2·stride, …` of the given videos, and the frames
/// among them left out because their cloud is empty (no depth in
/// `(0, max_depth)`: a real sensor outdoors, everything out of its
/// range), as (video, frame).
pub fn load(
    ds: &dyn psg4d_data::Dataset,
    ids: &[String],
    stride: u32,
    cfg: &CloudConfig,
) -> Result<(Vec<CloudSample>, Vec<FrameRef>)> {
    let (mut out, mut empty) = (Vec::new(), Vec::new());
    for id in ids {
        let video = ds.video(id)?;
        let class_of = crate::tubes::class_map(ds, id)?;
        for t in (0..video.num_frames()).step_by(stride.max(1) as usize) {
            let cloud = frame_points(video.as_ref(), t, cfg)?;
            if cloud.is_empty() {
                empty.push((id.clone(), t));
                continue;
            }
            let at = format!("video {id}, frame {t}");
            out.push(sample_of(cloud, &at, cfg, &class_of)?);
        }
    }
    Ok((out, empty))
}
