//! The whole PSG4DFormer pipeline at inference: stage 1 (panoptic
//! segmentation and tracking into tubes with feature tubes, 3D centroids
//! from depth), then the relation model — over a whole video, or online
//! window by window.

use crate::error::{ModelError, Result};
use crate::relation::data::tubes;
use crate::relation::infer::{relations, with_relations, RelInferConfig};
use crate::relation::train::load_rel;
use crate::relation::{RelConfig, RelNet};
use crate::stage1::segment::{frame_segments, Stage1};
use crate::stage1::{SegConfig, SegModel, TrainConfig};
use candle_core::{DType, Device};
use psg4d_core::{SceneGraph4D, Vocabulary};
use serde_json::Value;
use std::path::Path;

/// Stage 1 (`S`) and the relation model, loaded from one model folder:
/// the relation run's `config.json` (with "vocabulary") and
/// `model.safetensors`, and the stage-1 model in `seg/`.
pub struct PipelineWith<S> {
    pub stage1: S,
    pub rel: RelNet,
    pub rel_cfg: RelConfig,
    pub infer: RelInferConfig,
    pub vocab: Vocabulary,
}

/// The RGB-D pipeline.
pub type Pipeline = PipelineWith<Stage1>;

/// The point-cloud pipeline: the point model in `seg/` (a
/// `psg4d-points-run`) and the relation model trained on its tubes; its
/// graphs have point masks.
pub type PointPipeline = PipelineWith<crate::points::PointStage1>;

/// The relation run of a model folder: the network, its config, its
/// inference settings and the vocabulary it was trained on.
fn load_relation_parts(dir: &Path) -> Result<(RelNet, RelConfig, RelInferConfig, Vocabulary)> {
    let (rel, rel_cfg, v) = load_rel(dir)?;
    let cp = dir.join("config.json");
    let vocab: Vocabulary =
        serde_json::from_value(v.get("vocabulary").cloned().ok_or_else(|| {
            ModelError::invalid(&cp, "no \"vocabulary\" (not a relation run folder?)")
        })?)
        .map_err(ModelError::json(&cp, Some("vocabulary")))?;
    let infer = match v.get("train").and_then(|t| t.get("infer")) {
        Some(i) => {
            serde_json::from_value(i.clone()).map_err(ModelError::json(&cp, Some("train.infer")))?
        }
        None => RelInferConfig::default(),
    };
    Ok((rel, rel_cfg, infer, vocab))
}

/// Tubes to relations to the graph, for either stage 1.
fn relate(
    rel: &RelNet,
    rel_cfg: &RelConfig,
    infer: &RelInferConfig,
    vocab: &Vocabulary,
    graph: SceneGraph4D,
    tracks: &[crate::tracker::TrackOut],
) -> Result<SceneGraph4D> {
    let tb = tubes(&graph, tracks, rel_cfg);
    let rels = relations(rel, rel_cfg, infer, &tb, vocab.predicates())
        .map_err(ModelError::tensor("relation model"))?;
    Ok(with_relations(graph, rels))
}

impl<S: crate::relation::samples::TubeMaker> PipelineWith<S> {
    /// The relation run in `dir`, then its stage 1 from `dir/seg` by
    /// `load` (in that order, so a folder that is no relation run says so
    /// first).
    fn load_with(dir: &Path, load: impl FnOnce(&Path) -> Result<S>) -> Result<Self> {
        let (rel, rel_cfg, infer, vocab) = load_relation_parts(dir)?;
        let stage1 = load(&dir.join("seg"))?;
        crate::relation::samples::check_fit(dir, &stage1, &rel_cfg, &vocab)?;
        Ok(PipelineWith {
            stage1,
            rel,
            rel_cfg,
            infer,
            vocab,
        })
    }

    /// The 4D panoptic scene graph of a video (point masks with a point
    /// stage 1).
    pub fn infer(
        &self,
        video: &dyn psg4d_data::Video,
        each: &mut dyn FnMut(u32),
    ) -> Result<SceneGraph4D> {
        let (graph, tracks) = self.stage1.track(video, &self.vocab, each)?;
        relate(
            &self.rel,
            &self.rel_cfg,
            &self.infer,
            &self.vocab,
            graph,
            &tracks,
        )
    }
}

impl Pipeline {
    pub fn load(dir: &Path) -> Result<Self> {
        Self::load_with(dir, Stage1::load)
    }
}

impl PointPipeline {
    pub fn load(dir: &Path) -> Result<Self> {
        Self::load_with(dir, crate::points::PointStage1::load)
    }
}

/// Writes an untrained (seeded) model folder that [`Pipeline::load`]
/// reads like a trained one: `config.json` and `model.safetensors` of the
/// relation model, and `seg/` with the stage-1 model and its
/// post-processing and tracker settings. For tests and benchmarks of
/// memory and speed, where the weights do not matter.
pub fn write_untrained(
    dir: &Path,
    seg: &SegConfig,
    settings: &TrainConfig,
    rel_cfg: &RelConfig,
    infer: &RelInferConfig,
    vocab: &Vocabulary,
    seed: u64,
) -> Result<()> {
    use candle_nn::{VarBuilder, VarMap};
    let write = |path: &Path, v: &Value| {
        std::fs::write(path, serde_json::to_string_pretty(v).expect("json"))
            .map_err(ModelError::io(path))
    };
    let sd = dir.join("seg");
    std::fs::create_dir_all(&sd).map_err(ModelError::io(&sd))?;
    let vm = VarMap::new();
    SegModel::new(seg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))
        .map_err(ModelError::tensor("building the stage-1 model"))?;
    crate::init::seeded_init(&vm, seed).map_err(ModelError::tensor("initialising"))?;
    let wp = sd.join("model.safetensors");
    vm.save(&wp)
        .map_err(ModelError::tensor(wp.display().to_string()))?;
    write(
        &sd.join("config.json"),
        &serde_json::json!({"format": "psg4d-seg-run", "version": 1, "model": seg, "train": settings}),
    )?;
    let (_, vm) = crate::relation::train::build(rel_cfg, seed)?;
    let wp = dir.join("model.safetensors");
    vm.save(&wp)
        .map_err(ModelError::tensor(wp.display().to_string()))?;
    write(
        &dir.join("config.json"),
        &serde_json::json!({"format": "psg4d-rel-run", "version": 1, "model": rel_cfg, "train": {"infer": infer}, "vocabulary": vocab}),
    )
}

/// The pipeline on a stream: stage 1 and the tracker frame by frame, the
/// relation model over each window of `window` frames as it closes.
/// Memory is bounded: the tracker forgets frames before the current window.
pub struct Online<'a> {
    p: &'a Pipeline,
    tracker: crate::tracker::Tracker,
    window: u32,
    start: u32,
    video_id: String,
}

/// One closed window: frames `start..end` and its scene graph, in the
/// stream's frame numbers.
pub struct WindowGraph {
    pub start: u32,
    pub end: u32,
    pub graph: SceneGraph4D,
}

impl<'a> Online<'a> {
    pub fn new(p: &'a Pipeline, window: u32, video_id: &str) -> Self {
        Online {
            p,
            tracker: crate::tracker::Tracker::new(p.stage1.settings.tracker.clone()),
            window: window.max(1),
            start: 0,
            video_id: video_id.to_string(),
        }
    }

    /// Adds frame `t` (frames in order from 0); returns the window it closes.
    pub fn frame(&mut self, video: &dyn psg4d_data::Video, t: u32) -> Result<Option<WindowGraph>> {
        let segs = frame_segments(
            &self.p.stage1.model,
            video,
            t,
            &self.p.vocab,
            &self.p.stage1.settings.panoptic,
        )?;
        self.tracker.step(t, segs);
        if t + 1 >= self.start + self.window {
            return self.close(video, t + 1).map(Some);
        }
        Ok(None)
    }

    /// Closes the last, partial window at `end` (the number of frames seen).
    pub fn finish(
        &mut self,
        video: &dyn psg4d_data::Video,
        end: u32,
    ) -> Result<Option<WindowGraph>> {
        if end > self.start {
            return self.close(video, end).map(Some);
        }
        Ok(None)
    }

    /// Tube frames the tracker holds now.
    pub fn held_frames(&self) -> usize {
        self.tracker.held_frames()
    }

    fn close(&mut self, video: &dyn psg4d_data::Video, end: u32) -> Result<WindowGraph> {
        let (start, n) = (self.start, end - self.start);
        let (h, w) = video.size();
        let tracks = self.tracker.snapshot(start, end);
        let local = crate::tracks_graph(&self.video_id, n, h, w, self.p.vocab.clone(), &tracks);
        let tb = tubes(&local, &tracks, &self.p.rel_cfg);
        let rels = relations(
            &self.p.rel,
            &self.p.rel_cfg,
            &self.p.infer,
            &tb,
            self.p.vocab.predicates(),
        )
        .map_err(ModelError::tensor("relation model"))?;
        // Back to stream frame numbers.
        let mut g = with_relations(local, rels);
        g.num_frames = end;
        for e in &mut g.entities {
            let frames: Vec<u32> = e.tube.frames().iter().map(|f| f + start).collect();
            e.tube = psg4d_core::MaskTube::from_parts(frames, e.tube.masks().to_vec())
                .expect("frames stay increasing");
        }
        for r in &mut g.relations {
            for sp in &mut r.spans {
                *sp = psg4d_core::Span::new(sp.start + start, sp.end + start);
            }
        }
        self.start = end;
        self.tracker.prune(end);
        Ok(WindowGraph {
            start,
            end,
            graph: g,
        })
    }
}

/// Copies a stage-1 model's `config.json` and weights into `dst` (a
/// relation run's `seg/`), unless `dst` is `src`.
pub fn copy_stage1(src: &Path, dst: &Path) -> Result<()> {
    if src.canonicalize().ok() == dst.canonicalize().ok() {
        return Ok(());
    }
    std::fs::create_dir_all(dst).map_err(ModelError::io(dst))?;
    for f in ["config.json", "model.safetensors"] {
        let from = src.join(f);
        let bytes = std::fs::read(&from).map_err(ModelError::io(&from))?;
        let to = dst.join(f);
        psg4d_core::io::write_atomic(&to, &bytes).map_err(ModelError::io(&to))?;
    }
    Ok(())
}
