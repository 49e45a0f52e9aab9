//! The whole PSG4DFormer pipeline at inference: stage 1 (panoptic
//! segmentation and tracking into tubes with feature tubes, 3D centroids
//! from depth), then the relation model — over a whole video, or online
//! window by window.

use crate::cloud::CloudStage1;
use crate::engine::{RunFolder, RunKind};
use crate::error::{ModelError, Result};
use crate::relation::infer::{relations, with_relations, RelInferConfig};
use crate::relation::tokens::tubes;
use crate::relation::{load_rel, RelConfig, RelNet};
use crate::stage1::segment::{posed_frame_segments, Stage1};
use crate::stage1::{SegConfig, SegModel, TrainConfig};
use crate::tracker::TrackOut;
use crate::tubes::TubeMaker;
use candle_core::{DType, Device};
use psg4d_core::{SceneGraph4D, Vocabulary};
use serde_json::Value;
use std::path::Path;

/// Either stage 1, as a run or model folder's `format` names it: the
/// RGB-D model (pixel masks) or the cloud model (point masks). One per
/// loaded pipeline, so the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
pub enum FrontEnd {
    Rgbd(Stage1),
    Cloud(CloudStage1),
}

impl FrontEnd {
    /// The stage 1 of a run or model folder, by its kind.
    pub fn load(dir: &Path, dev: &Device) -> Result<Self> {
        match RunFolder::open(dir)?.kind {
            RunKind::Cloud => Ok(FrontEnd::Cloud(CloudStage1::load(dir, dev)?)),
            _ => Ok(FrontEnd::Rgbd(Stage1::load(dir, dev)?)),
        }
    }

    fn tubes(&self) -> &dyn TubeMaker {
        match self {
            FrontEnd::Rgbd(s) => s,
            FrontEnd::Cloud(s) => s,
        }
    }

    /// The RGB-D model's `[height, width]` input; `None` for the cloud
    /// model, which takes every point.
    pub fn input_size(&self) -> Option<[usize; 2]> {
        match self {
            FrontEnd::Rgbd(s) => Some(s.model.cfg.input_size),
            FrontEnd::Cloud(_) => None,
        }
    }
}

impl TubeMaker for FrontEnd {
    fn num_classes(&self) -> usize {
        self.tubes().num_classes()
    }

    fn embed_dim(&self) -> usize {
        self.tubes().embed_dim()
    }

    fn depth_scale(&self) -> f64 {
        self.tubes().depth_scale()
    }

    fn track(
        &self,
        video: &dyn psg4d_data::Video,
        vocab: &Vocabulary,
        each: &mut dyn FnMut(u32),
    ) -> Result<(SceneGraph4D, Vec<TrackOut>)> {
        self.tubes().track(video, vocab, each)
    }

    fn gt_tracks(
        &self,
        video: &dyn psg4d_data::Video,
        gt: &mut SceneGraph4D,
    ) -> Result<Vec<TrackOut>> {
        self.tubes().gt_tracks(video, gt)
    }

    fn ground_truth(&self, ds: &dyn psg4d_data::Dataset, id: &str) -> Result<SceneGraph4D> {
        self.tubes().ground_truth(ds, id)
    }
}

/// Stage 1 (either front end) and the relation model, loaded from one
/// model folder: the relation run's `config.json` (with "vocabulary") and
/// `model.safetensors`, and the stage-1 model in `seg/`. With the cloud
/// model the graphs have point masks.
pub struct Pipeline {
    pub stage1: FrontEnd,
    pub rel: RelNet,
    pub rel_cfg: RelConfig,
    pub infer: RelInferConfig,
    pub vocab: Vocabulary,
}

/// The relation run of a model folder: the network, its config, its
/// inference settings and the vocabulary it was trained on.
fn load_relation_parts(
    dir: &Path,
    dev: &Device,
) -> Result<(RelNet, RelConfig, RelInferConfig, Vocabulary)> {
    let (rel, rel_cfg, v) = load_rel(dir, dev)?;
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
    if !infer.bias.is_empty() && infer.bias.len() != rel_cfg.num_predicates {
        return Err(ModelError::invalid(
            &cp,
            format!(
                "train.infer.bias: expected {} per-predicate offsets (one per predicate), got {}",
                rel_cfg.num_predicates,
                infer.bias.len()
            ),
        ));
    }
    Ok((rel, rel_cfg, infer, vocab))
}

/// That a stage 1, a relation model and a vocabulary fit together.
fn check_fit(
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

impl Pipeline {
    /// The relation run in `dir`, then its stage 1 from `dir/seg`, either
    /// kind (in that order, so a folder that is no relation run says so
    /// first), both on `dev`.
    pub fn load(dir: &Path, dev: &Device) -> Result<Self> {
        let (rel, rel_cfg, infer, vocab) = load_relation_parts(dir, dev)?;
        let stage1 = FrontEnd::load(&dir.join("seg"), dev)?;
        check_fit(dir, &stage1, &rel_cfg, &vocab)?;
        Ok(Pipeline {
            stage1,
            rel,
            rel_cfg,
            infer,
            vocab,
        })
    }

    /// The 4D panoptic scene graph of a video (point masks with the cloud
    /// model).
    pub fn infer(
        &self,
        video: &dyn psg4d_data::Video,
        each: &mut dyn FnMut(u32),
    ) -> Result<SceneGraph4D> {
        let (graph, tracks) = self.stage1.track(video, &self.vocab, each)?;
        let tb = tubes(&graph, &tracks, &self.rel_cfg);
        let rels = relations(
            &self.rel,
            &self.rel_cfg,
            &self.infer,
            &tb,
            self.vocab.predicates(),
        )
        .map_err(ModelError::tensor("relation model"))?;
        Ok(with_relations(graph, rels))
    }
}

/// Writes an untrained (seeded) model folder that [`Pipeline::load`]
/// reads like a trained one: `config.json` and `model.safetensors` of the
/// relation model, and `seg/` with the stage-1 model and its
/// post-processing and tracker settings. For tests and benchmarks of
/// memory and speed, where the weights do not matter.
#[allow(clippy::too_many_arguments)]
pub fn write_untrained(
    dir: &Path,
    seg: &SegConfig,
    settings: &TrainConfig,
    rel_cfg: &RelConfig,
    infer: &RelInferConfig,
    vocab: &Vocabulary,
    seed: u64,
    dev: &Device,
) -> Result<()> {
    use candle_nn::{VarBuilder, VarMap};
    let write = |path: &Path, v: &Value| {
        std::fs::write(path, serde_json::to_string_pretty(v).expect("json"))
            .map_err(ModelError::io(path))
    };
    let sd = dir.join("seg");
    std::fs::create_dir_all(&sd).map_err(ModelError::io(&sd))?;
    let vm = VarMap::new();
    SegModel::new(seg, VarBuilder::from_varmap(&vm, DType::F32, dev))
        .map_err(ModelError::tensor("building the stage-1 model"))?;
    crate::init::seeded_init(&vm, seed).map_err(ModelError::tensor("initialising"))?;
    let wp = sd.join("model.safetensors");
    vm.save(&wp)
        .map_err(ModelError::tensor(wp.display().to_string()))?;
    write(
        &sd.join("config.json"),
        &serde_json::json!({"format": "psg4d-seg-run", "version": 1, "model": seg, "train": settings}),
    )?;
    let (_, vm) = crate::relation::build(rel_cfg, seed, dev)?;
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
    stage1: &'a Stage1,
    tracker: crate::tracker::Tracker,
    window: u32,
    start: u32,
    video_id: String,
    last_seen: Vec<(u32, String, f32, psg4d_core::Rle)>,
}

/// One closed window: frames `start..end` and its scene graph, in the
/// stream's frame numbers.
pub struct WindowGraph {
    pub start: u32,
    pub end: u32,
    pub graph: SceneGraph4D,
}

impl<'a> Online<'a> {
    /// The stream of a pipeline with the RGB-D stage 1 (the cloud model
    /// runs over whole videos only, [`Pipeline::infer`]).
    pub fn new(p: &'a Pipeline, window: u32, video_id: &str) -> Result<Self> {
        let FrontEnd::Rgbd(stage1) = &p.stage1 else {
            return Err(ModelError::Mismatch(
                "the online pipeline needs an RGB-D stage 1; the cloud model runs on whole videos (psg4d infer)".into(),
            ));
        };
        Ok(Online {
            p,
            stage1,
            tracker: crate::tracker::Tracker::new(stage1.settings.tracker.clone()),
            window: window.max(1),
            start: 0,
            video_id: video_id.to_string(),
            last_seen: Vec::new(),
        })
    }

    /// Adds frame `t` (frames in order from 0); returns the window it closes.
    pub fn frame(&mut self, video: &dyn psg4d_data::Video, t: u32) -> Result<Option<WindowGraph>> {
        let (segs, pose) = posed_frame_segments(
            &self.stage1.model,
            video,
            t,
            &self.p.vocab,
            &self.stage1.settings.panoptic,
        )?;
        if t == 0 {
            self.tracker.set_fps(video.fps());
        }
        self.tracker.step_posed(t, segs, Some(&pose));
        self.last_seen = self.tracker.at(t);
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

    /// The tracked entities with a mask in the last frame added
    /// (`(id, category, mean score, mask)`, by id), kept from before the
    /// window it closed was pruned.
    pub fn seen(&self) -> &[(u32, String, f32, psg4d_core::Rle)] {
        &self.last_seen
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
