//! The whole PSG4DFormer pipeline: stage 1 (panoptic segmentation and
//! tracking into tubes with feature tubes, 3D centroids from depth), then
//! the relation model. Also the relation model's inputs for training:
//! predicted tubes, or ground-truth tubes with the features of the
//! queries that best cover them (to isolate the relation model), cached
//! per video.

use crate::data::resize_nearest;
use crate::relation::data::tubes;
use crate::relation::infer::{relations, with_relations, RelInferConfig};
use crate::relation::train::{load_rel, RelSample};
use crate::relation::{RelConfig, RelNet};
use crate::seg::SegModel;
use crate::tracker::TrackOut;
use crate::train::{ctx, load_model, save_features, segment_video, Res, TrainConfig};
use candle_core::{DType, Device, IndexOp};
use psg4d_core::{Mask, SceneGraph4D, Vocabulary};
use serde_json::Value;
use std::path::Path;

/// Which tubes the relation model reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TubeSource {
    /// Stage 1's tracked tubes (end to end).
    Predicted,
    /// Ground-truth tubes and categories (isolates the relation model).
    GroundTruth,
}

/// A stage-1 model with its post-processing and tracker settings.
pub struct Stage1 {
    pub model: SegModel,
    pub settings: TrainConfig,
}

impl Stage1 {
    /// From a stage-1 run or model folder.
    pub fn load(dir: &Path) -> Res<Self> {
        let (model, _cfg) = load_model(dir)?;
        let cp = dir.join("config.json");
        let v: Value = serde_json::from_str(
            &std::fs::read_to_string(&cp).map_err(ctx(&cp.display().to_string()))?,
        )
        .map_err(ctx(&cp.display().to_string()))?;
        let settings = match v.get("train") {
            Some(t) => serde_json::from_value(t.clone())
                .map_err(ctx(&format!("{}: train", cp.display())))?,
            None => TrainConfig::default(),
        };
        Ok(Stage1 { model, settings })
    }

    /// Tracked tubes (entities with centroids) and feature tubes.
    pub fn track(
        &self,
        video: &dyn psg4d_data::Video,
        vocab: &Vocabulary,
        each: &mut dyn FnMut(u32),
    ) -> Res<(SceneGraph4D, Vec<TrackOut>)> {
        if vocab.num_categories() != self.model.cfg.num_classes {
            return Err(format!(
                "the stage-1 model predicts {} categories but the vocabulary has {}",
                self.model.cfg.num_classes,
                vocab.num_categories()
            ));
        }
        segment_video(
            &self.model,
            video,
            vocab,
            &self.settings.panoptic,
            &self.settings.tracker,
            each,
        )
    }

    /// Feature tubes for the ground-truth tubes of `gt`: at each frame each
    /// entity takes the embedding of the query whose mask has the highest
    /// soft IoU with the entity's mask.
    pub fn gt_tracks(
        &self,
        video: &dyn psg4d_data::Video,
        gt: &SceneGraph4D,
    ) -> Res<Vec<TrackOut>> {
        let cfg = &self.model.cfg;
        let [mh, mw] = cfg.mask_size();
        let (h, w) = (gt.height as usize, gt.width as usize);
        let t_n = gt.num_frames as usize;
        let d = cfg.hidden_dim;
        let mut out: Vec<TrackOut> = gt
            .entities
            .iter()
            .map(|e| TrackOut {
                entity: e.clone(),
                features: vec![0f32; t_n * d],
                present: vec![false; t_n],
                dim: d,
            })
            .collect();
        for t in 0..gt.num_frames {
            let here: Vec<(usize, &psg4d_core::Rle)> = gt
                .entities
                .iter()
                .enumerate()
                .filter_map(|(k, e)| match e.tube.get(t) {
                    Some(Mask::Pixels(r)) if !r.is_empty() => Some((k, r)),
                    _ => None,
                })
                .collect();
            if here.is_empty() {
                continue;
            }
            let o = crate::train::forward_frame(&self.model, video, t)?;
            let masks = &o.predictions.last().expect("a prediction").1;
            let q = masks.dim(1).map_err(ctx("masks"))?;
            let probs: Vec<Vec<f32>> = candle_nn::ops::sigmoid(&masks.i(0).map_err(ctx("masks"))?)
                .and_then(|m| m.reshape((q, mh * mw)))
                .and_then(|m| m.to_vec2())
                .map_err(ctx("masks"))?;
            let emb: Vec<Vec<f32>> = o
                .queries
                .i(0)
                .and_then(|e| e.to_dtype(DType::F32))
                .and_then(|e| e.to_vec2())
                .map_err(ctx("queries"))?;
            for (k, rle) in here {
                let bits = rle.decode_row_major();
                let g = resize_nearest(&bits, w, h, mw, mh);
                let gs: f32 = g.iter().map(|&b| b as f32).sum();
                let best = probs
                    .iter()
                    .map(|p| {
                        let inter: f32 = p.iter().zip(&g).map(|(a, &b)| a * b as f32).sum();
                        let sum: f32 = p.iter().sum();
                        inter / (sum + gs - inter).max(1e-6)
                    })
                    .enumerate()
                    .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
                    .map_or(0, |b| b.0);
                let tu = t as usize;
                out[k].present[tu] = true;
                out[k].features[tu * d..(tu + 1) * d].copy_from_slice(&emb[best]);
            }
        }
        Ok(out)
    }
}

/// Reads feature tubes written by [`save_features`] for the entities of `graph`.
pub fn load_features(path: &Path, graph: &SceneGraph4D) -> Res<Vec<TrackOut>> {
    crate::train::check_safetensors(path)?;
    let map = candle_core::safetensors::load(path, &Device::Cpu)
        .map_err(ctx(&path.display().to_string()))?;
    let mut out = Vec::new();
    for e in &graph.entities {
        let at = |name: String| {
            map.get(&name)
                .cloned()
                .ok_or_else(|| format!("{}: missing tensor {name}", path.display()))
        };
        let f = at(format!("track_{}.features", e.id))?;
        let p = at(format!("track_{}.present", e.id))?;
        let (n, dim) = f
            .dims2()
            .map_err(|_| format!("{}: track_{}.features: expected T×d", path.display(), e.id))?;
        if n != graph.num_frames as usize {
            return Err(format!(
                "{}: track_{}.features has {n} frames, the graph {}",
                path.display(),
                e.id,
                graph.num_frames
            ));
        }
        let features: Vec<f32> = f
            .flatten_all()
            .and_then(|f| f.to_vec1())
            .map_err(ctx("features"))?;
        let present: Vec<u8> = p.to_vec1().map_err(ctx("present"))?;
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
    stage1: &Stage1,
    ds: &dyn psg4d_data::Dataset,
    id: &str,
    source: TubeSource,
    rel_cfg: &RelConfig,
    cache: &Path,
) -> Res<RelSample> {
    let gt = ds.scene_graph(id, true).map_err(|e| e.to_string())?;
    let (gp, fp) = (
        cache.join(format!("{id}.json")),
        cache.join(format!("{id}.safetensors")),
    );
    let (graph, tracks) = if gp.is_file() && fp.is_file() {
        let g = psg4d_core::read_scene_graph(&gp).map_err(|e| e.to_string())?;
        let t = load_features(&fp, &g)?;
        (g, t)
    } else {
        let video = ds.video(id).map_err(|e| e.to_string())?;
        let (g, t) = match source {
            TubeSource::Predicted => stage1.track(video.as_ref(), ds.vocabulary(), &mut |_| {})?,
            TubeSource::GroundTruth => {
                let mut g = gt.clone();
                g.relations.clear();
                let t = stage1.gt_tracks(video.as_ref(), &g)?;
                (g, t)
            }
        };
        std::fs::create_dir_all(cache).map_err(ctx(&cache.display().to_string()))?;
        save_features(&fp, &t)?;
        psg4d_core::write_scene_graph(&gp, &g).map_err(|e| e.to_string())?;
        (g, t)
    };
    Ok(RelSample {
        tubes: tubes(&graph, &tracks, rel_cfg),
        graph,
        gt,
    })
}

/// Stage 1 and the relation model, loaded from one model folder: the
/// relation run's `config.json` (with "vocabulary") and
/// `model.safetensors`, and the stage-1 model in `seg/`.
pub struct Pipeline {
    pub stage1: Stage1,
    pub rel: RelNet,
    pub rel_cfg: RelConfig,
    pub infer: RelInferConfig,
    pub vocab: Vocabulary,
}

impl Pipeline {
    pub fn load(dir: &Path) -> Res<Self> {
        let (rel, rel_cfg, v) = load_rel(dir)?;
        let cp = dir.join("config.json");
        let vocab: Vocabulary =
            serde_json::from_value(v.get("vocabulary").cloned().ok_or_else(|| {
                format!(
                    "{}: no \"vocabulary\" (not a relation run folder?)",
                    cp.display()
                )
            })?)
            .map_err(ctx(&format!("{}: vocabulary", cp.display())))?;
        let infer = match v.get("train").and_then(|t| t.get("infer")) {
            Some(i) => serde_json::from_value(i.clone())
                .map_err(ctx(&format!("{}: train.infer", cp.display())))?,
            None => RelInferConfig::default(),
        };
        let stage1 = Stage1::load(&dir.join("seg"))?;
        if stage1.model.cfg.hidden_dim != rel_cfg.embed_dim
            || stage1.model.cfg.num_classes != rel_cfg.num_classes
            || vocab.num_categories() != rel_cfg.num_classes
            || vocab.predicates().len() != rel_cfg.num_predicates
        {
            return Err(format!(
                "{}: the stage-1 model ({} categories, {}-d queries), the relation model ({} categories, {}-d, {} predicates) and the vocabulary ({} categories, {} predicates) do not fit together",
                dir.display(),
                stage1.model.cfg.num_classes,
                stage1.model.cfg.hidden_dim,
                rel_cfg.num_classes,
                rel_cfg.embed_dim,
                rel_cfg.num_predicates,
                vocab.num_categories(),
                vocab.predicates().len()
            ));
        }
        Ok(Pipeline {
            stage1,
            rel,
            rel_cfg,
            infer,
            vocab,
        })
    }

    /// The 4D panoptic scene graph of a video.
    pub fn infer(
        &self,
        video: &dyn psg4d_data::Video,
        each: &mut dyn FnMut(u32),
    ) -> Res<SceneGraph4D> {
        let (graph, tracks) = self.stage1.track(video, &self.vocab, each)?;
        let tb = tubes(&graph, &tracks, &self.rel_cfg);
        let rels = relations(
            &self.rel,
            &self.rel_cfg,
            &self.infer,
            &tb,
            self.vocab.predicates(),
        )
        .map_err(ctx("relation model"))?;
        Ok(with_relations(graph, rels))
    }
}

/// Writes an untrained (seeded) model folder that [`Pipeline::load`]
/// reads like a trained one: `config.json` and `model.safetensors` of the
/// relation model, and `seg/` with the stage-1 model and its
/// post-processing and tracker settings. For tests and benchmarks of
/// memory and speed, where the weights do not matter.
pub fn write_untrained(
    dir: &Path,
    seg: &crate::config::SegConfig,
    settings: &TrainConfig,
    rel_cfg: &RelConfig,
    infer: &RelInferConfig,
    vocab: &Vocabulary,
    seed: u64,
) -> Res<()> {
    use candle_nn::{VarBuilder, VarMap};
    let write = |path: &Path, v: &Value| {
        std::fs::write(path, serde_json::to_string_pretty(v).expect("json"))
            .map_err(ctx(&path.display().to_string()))
    };
    let sd = dir.join("seg");
    std::fs::create_dir_all(&sd).map_err(ctx(&sd.display().to_string()))?;
    let vm = VarMap::new();
    SegModel::new(seg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))
        .map_err(ctx("building the stage-1 model"))?;
    crate::init::seeded_init(&vm, seed).map_err(ctx("initialising"))?;
    let wp = sd.join("model.safetensors");
    vm.save(&wp).map_err(ctx(&wp.display().to_string()))?;
    write(
        &sd.join("config.json"),
        &serde_json::json!({"format": "psg4d-seg-run", "version": 1, "model": seg, "train": settings}),
    )?;
    let (_, vm) = crate::relation::train::build(rel_cfg, seed)?;
    let wp = dir.join("model.safetensors");
    vm.save(&wp).map_err(ctx(&wp.display().to_string()))?;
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
    pub fn frame(&mut self, video: &dyn psg4d_data::Video, t: u32) -> Res<Option<WindowGraph>> {
        let segs = crate::train::frame_segments(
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
    pub fn finish(&mut self, video: &dyn psg4d_data::Video, end: u32) -> Res<Option<WindowGraph>> {
        if end > self.start {
            return self.close(video, end).map(Some);
        }
        Ok(None)
    }

    /// Tube frames the tracker holds now.
    pub fn held_frames(&self) -> usize {
        self.tracker.held_frames()
    }

    fn close(&mut self, video: &dyn psg4d_data::Video, end: u32) -> Res<WindowGraph> {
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
        .map_err(ctx("relation model"))?;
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
