//! Stage 1 at inference: a trained model from its folder, the network on a
//! frame, panoptic segments with 3D centroids, tracking into tubes, and
//! feature tubes on disk.

use super::config::SegConfig;
use super::data::{inputs, resize_nearest};
use super::model::{SegModel, SegOutput};
use super::panoptic::{panoptic, PanopticConfig, PanopticSegment};
use crate::engine::checkpoint::check_safetensors;
use crate::engine::{RunFolder, RunKind};
use crate::error::{ModelError, Result};
use crate::tracker::{tracks_graph, Segment, TrackOut, Tracker, TrackerConfig};
use candle_core::{DType, Device, IndexOp, Tensor};
use candle_nn::VarBuilder;
use psg4d_core::{Mask, Rle, SceneGraph4D, Vocabulary};
use std::path::Path;

/// A model and its weights in a run or model folder (`config.json`,
/// `model.safetensors`), for inference: the weights are plain tensors, so
/// no autograd graph is built as frames run through it.
pub fn load_model(dir: &Path, dev: &Device) -> Result<(SegModel, SegConfig)> {
    load_run(&RunFolder::expect(dir, RunKind::Seg)?, dev)
}

/// The model of a checked stage-1 run folder.
fn load_run(run: &RunFolder, dev: &Device) -> Result<(SegModel, SegConfig)> {
    let cfg: SegConfig = run.section("model")?;
    let wp = run.weights();
    check_safetensors(&wp)?;
    let bytes = std::fs::read(&wp).map_err(ModelError::io(&wp))?;
    let vb = VarBuilder::from_buffered_safetensors(bytes, DType::F32, dev)
        .map_err(ModelError::tensor(wp.display().to_string()))?;
    let model = SegModel::new(&cfg, vb)
        .map_err(|e| ModelError::invalid(&wp, format!("weights do not match config.json ({e})")))?;
    Ok((model, cfg))
}

/// Frames run at the same time, one per thread of the current pool, each
/// in a pool of its own (its ops on one thread). The results are those of
/// running the frames one after another.
pub struct FramePool {
    split: Option<crate::engine::BatchSplit>,
}

impl FramePool {
    pub fn new() -> Result<Self> {
        let threads = rayon::current_num_threads();
        Ok(FramePool {
            split: if threads > 1 {
                Some(crate::engine::BatchSplit::new(threads)?)
            } else {
                None
            },
        })
    }

    /// Frames handled at once.
    pub fn width(&self) -> usize {
        self.split.as_ref().map_or(1, |s| s.parts())
    }

    /// `f` on every item, [`FramePool::width`] at a time, results in order.
    pub fn map<R: Send>(
        &self,
        items: &[u32],
        f: impl Fn(u32) -> Result<R> + Sync,
    ) -> Result<Vec<R>> {
        let Some(sp) = &self.split else {
            return items.iter().map(|&t| f(t)).collect();
        };
        let mut out = Vec::with_capacity(items.len());
        for group in items.chunks(sp.parts()) {
            let parts = sp.run(|k| group.get(k).map(|&t| f(t)).transpose())?;
            out.extend(parts.into_iter().flatten());
        }
        Ok(out)
    }
}

/// The network on frame `t` of a video (resized to the model's input).
pub fn forward_frame(model: &SegModel, video: &dyn psg4d_data::Video, t: u32) -> Result<SegOutput> {
    let dev = model.device();
    let (rgb, depth) = inputs(video, t, &model.cfg)?;
    let [ih, iw] = model.cfg.input_size;
    let r = Tensor::from_vec(rgb, (1, 3, ih, iw), dev).map_err(ModelError::tensor("input"))?;
    let d = Tensor::from_vec(depth, (1, 2, ih, iw), dev).map_err(ModelError::tensor("input"))?;
    model
        .forward_t(&r, &d, false)
        .map_err(ModelError::tensor("forward"))
}

/// Stage 1 on frame `t` of a video: panoptic segments at the video's
/// size with categories, scores, query embeddings and 3D centroids.
pub fn frame_segments(
    model: &SegModel,
    video: &dyn psg4d_data::Video,
    t: u32,
    vocab: &psg4d_core::Vocabulary,
    pcfg: &PanopticConfig,
) -> Result<Vec<Segment>> {
    Ok(posed_frame_segments(model, video, t, vocab, pcfg)?.0)
}

/// [`frame_segments`] with the frame's camera-to-world pose, as the
/// tracker's [`Tracker::step_posed`] takes them.
pub fn posed_frame_segments(
    model: &SegModel,
    video: &dyn psg4d_data::Video,
    t: u32,
    vocab: &psg4d_core::Vocabulary,
    pcfg: &PanopticConfig,
) -> Result<(Vec<Segment>, psg4d_geometry::Mat4)> {
    let out = forward_frame(model, video, t)?;
    let geo = FrameGeometry::of(video, t)?;
    Ok((segments_of(&out, &geo, vocab, pcfg)?, geo.pose))
}

/// What post-processing needs of a frame besides the network's output:
/// its size, metric depth and camera.
pub struct FrameGeometry {
    /// `video id: frame t`, for errors.
    pub at: String,
    pub height: u32,
    pub width: u32,
    pub depth: Vec<f32>,
    pub projection: psg4d_geometry::Projection,
    /// The camera-to-world pose (for the tracker's motion model).
    pub pose: psg4d_geometry::Mat4,
}

impl FrameGeometry {
    /// Frame `t` of `video`.
    pub fn of(video: &dyn psg4d_data::Video, t: u32) -> Result<Self> {
        let (height, width) = video.size();
        Ok(FrameGeometry {
            at: format!("{}: frame {t}", video.id()),
            height,
            width,
            depth: video.depth(t)?.metres,
            projection: video.projection(t)?,
            pose: video.camera(t)?.camera_to_world,
        })
    }
}

/// The panoptic segments of one network output (batch item 0) at the
/// frame's size, with categories, scores, query embeddings and 3D
/// centroids: post-processing alone, so other thresholds can be tried on
/// the same output.
pub fn segments_of(
    out: &SegOutput,
    geo: &FrameGeometry,
    vocab: &psg4d_core::Vocabulary,
    pcfg: &PanopticConfig,
) -> Result<Vec<Segment>> {
    let (h, w) = (geo.height, geo.width);
    let is_stuff = |c: usize| vocab.category_name(c).is_some_and(|n| vocab.is_stuff(n));
    let segs = panoptic(out, 0, h as usize, w as usize, pcfg, &is_stuff)
        .map_err(ModelError::tensor("post-processing"))?;
    let centroids = segment_centroids(geo, &segs)?;
    Ok(segs
        .into_iter()
        .zip(centroids)
        .map(|(s, centroid)| {
            let bits: Vec<u8> = s.mask.iter().map(|&b| b as u8).collect();
            Segment {
                mask: Rle::encode_row_major(h, w, &bits).expect("size matches"),
                category: vocab.category_name(s.class).unwrap_or("?").to_string(),
                score: s.score,
                embedding: s.embedding,
                centroid,
            }
        })
        .collect())
}

/// Panoptic segments of every frame of a video, tracked into a scene
/// graph (entities only), with feature tubes.
pub fn segment_video(
    model: &SegModel,
    video: &dyn psg4d_data::Video,
    vocab: &psg4d_core::Vocabulary,
    pcfg: &PanopticConfig,
    tracker_cfg: &TrackerConfig,
    each: &mut dyn FnMut(u32),
) -> Result<(psg4d_core::SceneGraph4D, Vec<TrackOut>)> {
    let (h, w) = video.size();
    let mut tracker = Tracker::new(tracker_cfg.clone()).with_fps(video.fps());
    // Frames are independent until the tracker: one per thread at a time
    // (much of a forward pass is single-threaded), tracked in order.
    let frames = FramePool::new()?;
    let n = video.num_frames();
    let mut t0 = 0;
    while t0 < n {
        let group: Vec<u32> = (t0..n.min(t0 + frames.width() as u32)).collect();
        let segs = frames.map(&group, |t| {
            posed_frame_segments(model, video, t, vocab, pcfg)
        })?;
        for (t, (s, pose)) in group.into_iter().zip(segs) {
            tracker.step_posed(t, s, Some(&pose));
            each(t);
        }
        t0 += frames.width() as u32;
    }
    let tracks = tracker.finish(video.num_frames());
    Ok((
        tracks_graph(video.id(), video.num_frames(), h, w, vocab.clone(), &tracks),
        tracks,
    ))
}

/// Camera-frame 3D centroid of each segment of a frame from its depth
/// (`None` where the segment has no valid depth).
pub fn segment_centroids(
    geo: &FrameGeometry,
    segs: &[PanopticSegment],
) -> Result<Vec<Option<[f64; 3]>>> {
    let mut labels = vec![0u32; geo.depth.len()];
    for (k, s) in segs.iter().enumerate() {
        for (l, &on) in labels.iter_mut().zip(&s.mask) {
            if on {
                *l = k as u32 + 1;
            }
        }
    }
    psg4d_geometry::label_centroids(
        &geo.projection,
        &geo.depth,
        &labels,
        segs.len(),
        f64::INFINITY,
    )
    .map_err(|source| ModelError::Geometry {
        at: geo.at.clone(),
        source,
    })
}

/// Stage 1's settings at inference: post-processing and tracking. Run
/// folders keep them in their `"train"` section, beside the settings
/// training used (so a model folder holds one copy of each number).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Stage1Settings {
    pub panoptic: PanopticConfig,
    pub tracker: TrackerConfig,
}

/// A stage-1 model with its post-processing and tracker settings.
pub struct Stage1 {
    pub model: SegModel,
    pub settings: Stage1Settings,
}

impl Stage1 {
    /// From a stage-1 run or model folder.
    pub fn load(dir: &Path, dev: &Device) -> Result<Self> {
        let run = RunFolder::expect(dir, RunKind::Seg)?;
        let (model, _cfg) = load_run(&run, dev)?;
        let settings = run.section_or_default("train")?;
        Ok(Stage1 { model, settings })
    }

    /// Tracked tubes (entities with centroids) and feature tubes.
    pub fn track(
        &self,
        video: &dyn psg4d_data::Video,
        vocab: &Vocabulary,
        each: &mut dyn FnMut(u32),
    ) -> Result<(SceneGraph4D, Vec<TrackOut>)> {
        crate::tubes::check_vocabulary("stage-1", self.model.cfg.num_classes, vocab)?;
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
    ) -> Result<Vec<TrackOut>> {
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
            let o = forward_frame(&self.model, video, t)?;
            let masks = &o.predictions.last().expect("a prediction").1;
            let probs: Vec<Vec<f32>> = masks
                .dim(1)
                .and_then(|q| {
                    candle_nn::ops::sigmoid(&masks.i(0)?)?
                        .reshape((q, mh * mw))?
                        .to_vec2()
                })
                .map_err(ModelError::tensor("masks"))?;
            let emb: Vec<Vec<f32>> = o
                .queries
                .i(0)
                .and_then(|e| e.to_dtype(DType::F32))
                .and_then(|e| e.to_vec2())
                .map_err(ModelError::tensor("queries"))?;
            for (k, rle) in here {
                let bits = rle.decode_row_major();
                let g = resize_nearest(&bits, (h, w), (mh, mw));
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

impl crate::tubes::TubeMaker for Stage1 {
    fn num_classes(&self) -> usize {
        self.model.cfg.num_classes
    }

    fn embed_dim(&self) -> usize {
        self.model.cfg.hidden_dim
    }

    fn depth_scale(&self) -> f64 {
        self.model.cfg.max_depth
    }

    fn track(
        &self,
        video: &dyn psg4d_data::Video,
        vocab: &Vocabulary,
        each: &mut dyn FnMut(u32),
    ) -> Result<(SceneGraph4D, Vec<TrackOut>)> {
        Stage1::track(self, video, vocab, each)
    }

    fn gt_tracks(
        &self,
        video: &dyn psg4d_data::Video,
        gt: &mut SceneGraph4D,
    ) -> Result<Vec<TrackOut>> {
        Stage1::gt_tracks(self, video, gt)
    }
}
