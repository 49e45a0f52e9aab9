//! What either stage 1 hands to stage 2, and nothing else: the
//! [`TubeMaker`] trait that the RGB-D stage 1 ([`crate::stage1::Stage1`])
//! and the cloud stage 1 ([`crate::cloud::CloudStage1`]) implement, the
//! vocabulary check and ground-truth class lookup they share, and feature
//! tubes on disk. Stage 1 and
//! stage 2 meet here and in [`crate::tracker`]; neither imports the other.

use crate::engine::checkpoint::{check_safetensors, save_tensors};
use crate::error::{ModelError, Result};
use crate::tracker::TrackOut;
use candle_core::{Device, Tensor};
use psg4d_core::{SceneGraph4D, Vocabulary};
use std::collections::HashMap;
use std::path::Path;

/// What the relation model needs of a stage 1, RGB-D ([`crate::stage1::Stage1`]) or
/// point clouds ([`crate::cloud::CloudStage1`]): tracked tubes with
/// feature tubes, feature tubes for ground-truth tubes, and the ground
/// truth in its own modality (pixel or point masks).
pub trait TubeMaker {
    /// Categories it predicts.
    fn num_classes(&self) -> usize;
    /// Width of its feature tubes.
    fn embed_dim(&self) -> usize;
    /// Metres that scale its 3D centroids for the relation model.
    fn depth_scale(&self) -> f64;
    /// Tracked tubes (entities with centroids) and feature tubes.
    fn track(
        &self,
        video: &dyn psg4d_data::Video,
        vocab: &Vocabulary,
        each: &mut dyn FnMut(u32),
    ) -> Result<(SceneGraph4D, Vec<TrackOut>)>;
    /// Feature tubes for the tubes of `gt` (which may gain centroids).
    fn gt_tracks(
        &self,
        video: &dyn psg4d_data::Video,
        gt: &mut SceneGraph4D,
    ) -> Result<Vec<TrackOut>>;
    /// The ground truth of video `id`, tubes included, with masks of this
    /// stage's modality.
    fn ground_truth(&self, ds: &dyn psg4d_data::Dataset, id: &str) -> Result<SceneGraph4D> {
        Ok(ds.scene_graph(id, true)?)
    }
}

/// That a stage 1 (`what`, "stage-1" or "point") predicting `classes`
/// categories fits `vocab`.
pub fn check_vocabulary(what: &str, classes: usize, vocab: &Vocabulary) -> Result<()> {
    if vocab.num_categories() != classes {
        return Err(ModelError::Mismatch(format!(
            "the {what} model predicts {classes} categories but the vocabulary has {}",
            vocab.num_categories()
        )));
    }
    Ok(())
}

/// Entity id → class index of a video's ground truth.
pub fn class_map(
    ds: &dyn psg4d_data::Dataset,
    id: &str,
) -> psg4d_data::Result<HashMap<u32, usize>> {
    let vocab = ds.vocabulary();
    Ok(ds
        .scene_graph(id, false)?
        .entities
        .iter()
        .filter_map(|e| vocab.category_index(&e.category).map(|c| (e.id, c)))
        .collect())
}

/// Writes feature tubes as safetensors: `track_<id>.features` (`T×d`) and
/// `track_<id>.present` (`T`, 0/1).
pub fn save_features(path: &Path, tracks: &[TrackOut]) -> Result<()> {
    let dev = Device::Cpu;
    let mut feats = std::collections::HashMap::new();
    for t in tracks {
        let n = t.present.len();
        feats.insert(
            format!("track_{}.features", t.entity.id),
            Tensor::from_vec(t.features.clone(), (n, t.dim), &dev)
                .map_err(ModelError::tensor("features"))?,
        );
        feats.insert(
            format!("track_{}.present", t.entity.id),
            Tensor::from_vec(
                t.present.iter().map(|&p| p as u8).collect::<Vec<_>>(),
                n,
                &dev,
            )
            .map_err(ModelError::tensor("features"))?,
        );
    }
    save_tensors(path, &feats)
}

/// Reads feature tubes written by [`save_features`] for the entities of `graph`.
pub fn load_features(path: &Path, graph: &SceneGraph4D) -> Result<Vec<TrackOut>> {
    check_safetensors(path)?;
    let map = candle_core::safetensors::load(path, &Device::Cpu)
        .map_err(ModelError::tensor(path.display().to_string()))?;
    let mut out = Vec::new();
    for e in &graph.entities {
        let at = |name: String| {
            map.get(&name)
                .cloned()
                .ok_or_else(|| ModelError::invalid(path, format!("missing tensor {name}")))
        };
        let f = at(format!("track_{}.features", e.id))?;
        let p = at(format!("track_{}.present", e.id))?;
        let (n, dim) = f.dims2().map_err(|_| {
            ModelError::invalid(path, format!("track_{}.features: expected T×d", e.id))
        })?;
        if n != graph.num_frames as usize {
            return Err(ModelError::invalid(
                path,
                format!(
                    "track_{}.features has {n} frames, the graph {}",
                    e.id, graph.num_frames
                ),
            ));
        }
        let features: Vec<f32> = f
            .flatten_all()
            .and_then(|f| f.to_vec1())
            .map_err(ModelError::tensor("features"))?;
        let present: Vec<u8> = p.to_vec1().map_err(ModelError::tensor("present"))?;
        out.push(TrackOut {
            entity: e.clone(),
            features,
            present: present.iter().map(|&b| b != 0).collect(),
            dim,
        });
    }
    Ok(out)
}
