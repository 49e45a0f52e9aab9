//! The relation model's training samples: per video the tubes (predicted
//! by stage 1, or the ground truth's with the features of the queries that
//! best cover them, to isolate the relation model), their feature tubes
//! and the ground truth, cached per video.

use super::data::{tubes, Tubes};
use super::RelConfig;
use crate::engine::check_safetensors;
use crate::engine::{RunFolder, RunKind};
use crate::error::{ModelError, Result};
use crate::stage1::segment::{save_features, Stage1};
use crate::tracker::TrackOut;
use candle_core::Device;
use psg4d_core::{SceneGraph4D, Vocabulary};
use std::path::Path;

/// What the relation model needs of a stage 1, RGB-D ([`Stage1`]) or
/// point clouds ([`crate::points::PointStage1`]): tracked tubes with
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
pub(crate) fn check_vocabulary(what: &str, classes: usize, vocab: &Vocabulary) -> Result<()> {
    if vocab.num_categories() != classes {
        return Err(ModelError::Mismatch(format!(
            "the {what} model predicts {classes} categories but the vocabulary has {}",
            vocab.num_categories()
        )));
    }
    Ok(())
}

/// That a stage 1, a relation model and a vocabulary fit together.
pub(crate) fn check_fit(
    dir: &Path,
    stage1: &dyn TubeMaker,
    rel_cfg: &RelConfig,
    vocab: &Vocabulary,
) -> Result<()> {
    if stage1.embed_dim() != rel_cfg.embed_dim
        || stage1.num_classes() != rel_cfg.num_classes
        || vocab.num_categories() != rel_cfg.num_classes
        || vocab.predicates().len() != rel_cfg.num_predicates
    {
        return Err(ModelError::invalid(dir, format!(
            "the stage-1 model ({} categories, {}-d features), the relation model ({} categories, {}-d, {} predicates) and the vocabulary ({} categories, {} predicates) do not fit together",
            stage1.num_classes(),
            stage1.embed_dim(),
            rel_cfg.num_classes,
            rel_cfg.embed_dim,
            rel_cfg.num_predicates,
            vocab.num_categories(),
            vocab.predicates().len()
        )));
    }
    Ok(())
}

/// The stage 1 of a run or model folder, RGB-D or point clouds.
pub fn load_stage1(dir: &Path) -> Result<Box<dyn TubeMaker>> {
    match RunFolder::open(dir)?.kind {
        RunKind::Points => Ok(Box::new(crate::points::PointStage1::load(dir)?)),
        _ => Ok(Box::new(Stage1::load(dir)?)),
    }
}

/// One video for the relation model.
#[derive(Debug, Clone)]
pub struct RelSample {
    pub tubes: Tubes,
    /// The graph the tubes came from (entities only).
    pub graph: SceneGraph4D,
    pub gt: SceneGraph4D,
}

/// Which tubes the relation model reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TubeSource {
    /// Stage 1's tracked tubes (end to end).
    Predicted,
    /// Ground-truth tubes and categories (isolates the relation model).
    GroundTruth,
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

/// The relation model's sample of one dataset video, cached under `cache`
/// (`<id>.json` graph and `<id>.safetensors` feature tubes) so a second run
/// reads instead of recomputing.
pub fn sample(
    stage1: &dyn TubeMaker,
    ds: &dyn psg4d_data::Dataset,
    id: &str,
    source: TubeSource,
    rel_cfg: &RelConfig,
    cache: &Path,
) -> Result<RelSample> {
    let gt = stage1.ground_truth(ds, id)?;
    let (gp, fp) = (
        cache.join(format!("{id}.json")),
        cache.join(format!("{id}.safetensors")),
    );
    let (graph, tracks) = if gp.is_file() && fp.is_file() {
        let g = psg4d_core::read_scene_graph(&gp)?;
        let t = load_features(&fp, &g)?;
        (g, t)
    } else {
        let video = ds.video(id)?;
        let (g, t) = match source {
            TubeSource::Predicted => stage1.track(video.as_ref(), ds.vocabulary(), &mut |_| {})?,
            TubeSource::GroundTruth => {
                let mut g = gt.clone();
                g.relations.clear();
                let t = stage1.gt_tracks(video.as_ref(), &mut g)?;
                (g, t)
            }
        };
        std::fs::create_dir_all(cache).map_err(ModelError::io(cache))?;
        save_features(&fp, &t)?;
        psg4d_core::write_scene_graph(&gp, &g)?;
        (g, t)
    };
    Ok(RelSample {
        tubes: tubes(&graph, &tracks, rel_cfg),
        graph,
        gt,
    })
}

/// The samples of videos `ids` (see [`sample`]); `each` is called with each
/// video's id once its sample is ready.
pub fn samples(
    stage1: &dyn TubeMaker,
    ds: &dyn psg4d_data::Dataset,
    ids: &[String],
    source: TubeSource,
    rel_cfg: &RelConfig,
    cache: &Path,
    each: &mut dyn FnMut(&str),
) -> Result<Vec<RelSample>> {
    let mut out = Vec::new();
    for id in ids {
        out.push(sample(stage1, ds, id, source, rel_cfg, cache)?);
        each(id);
    }
    Ok(out)
}

/// The share of ground-truth relations (percent) that the samples' tubes
/// can reach at all ([`psg4d_eval::reachable_relations`]).
pub fn stage1_ceiling(samples: &[RelSample]) -> f64 {
    let (ok, all) = samples.iter().fold((0, 0), |(ok, all), s| {
        let (o, a) = psg4d_eval::reachable_relations(&s.gt, &s.graph);
        (ok + o, all + a)
    });
    100.0 * ok as f64 / all.max(1) as f64
}
