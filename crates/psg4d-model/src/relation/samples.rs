//! The relation model's training samples: per video the tubes (predicted
//! by stage 1, or the ground truth's with the features of the queries that
//! best cover them, to isolate the relation model), their feature tubes
//! and the ground truth, cached per video.

use super::tokens::{tubes, Tubes};
use super::RelConfig;
use crate::error::{ModelError, Result};
use crate::tubes::{load_features, save_features, TubeMaker};
use psg4d_core::SceneGraph4D;
use std::path::Path;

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
