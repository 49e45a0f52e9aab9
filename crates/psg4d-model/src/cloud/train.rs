//! Training of the point-cloud stage 1 on the [`crate::engine`] loop,
//! with DKNet's losses: semantic cross-entropy; on thing sites the L1 and
//! direction (1 − cosine) losses of the centroid offsets; a focal
//! loss of the centroid heat map against Gaussian targets; and, for every
//! ground-truth instance, the mask of the candidate at its hottest site,
//! by binary cross-entropy and dice.

use super::config::CloudConfig;
use super::data::{load, CloudSample};
use super::infer::segment_cloud_frames;
use super::model::{Batch, CloudModel, CloudOut};
use crate::engine::{self, EpochMetrics, Event, OptimConfig, Rng};
use crate::error::{ModelError, Result};
use crate::sparse::NONE;
use crate::tracker::TrackerConfig;
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use psg4d_data::Dataset;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::path::Path;

/// Optimisation settings of the point model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CloudTrainConfig {
    /// Epochs, batch size, learning rate, weight decay, warm-up, clip, seed.
    #[serde(flatten)]
    pub optim: OptimConfig,
    /// Train on every k-th frame of each training video.
    pub frame_stride: u32,
    /// Validation videos evaluated each epoch (all frames).
    pub val_videos: usize,
    pub tracker: TrackerConfig,
    /// Weights of the semantic, offset (L1 + direction), heat-map and mask
    /// (BCE + dice) losses.
    pub loss_weights: [f64; 4],
    /// Per-class weights of the semantic cross-entropy.
    #[serde(skip_serializing_if = "ClassWeights::is_none")]
    pub class_weights: ClassWeights,
}

/// How the semantic loss weighs classes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClassWeights {
    /// Every site counts the same.
    #[default]
    None,
    /// `1/√(frequency)` of the class's sites in the training frames,
    /// scaled to a mean of 1 over the classes present: rare classes
    /// count more.
    InverseSqrt,
}

impl ClassWeights {
    pub fn is_none(&self) -> bool {
        *self == ClassWeights::None
    }

    /// The weight of each of `classes` classes over `samples`.
    pub fn weights(self, samples: &[CloudSample], classes: usize) -> Vec<f32> {
        if self == ClassWeights::None {
            return vec![1.0; classes];
        }
        let mut count = vec![0u64; classes];
        for s in samples {
            for &c in &s.class {
                if c != NONE {
                    count[c as usize] += 1;
                }
            }
        }
        let total: u64 = count.iter().sum();
        let raw: Vec<f64> = count
            .iter()
            .map(|&n| {
                if n == 0 {
                    0.0
                } else {
                    (total as f64 / n as f64).sqrt()
                }
            })
            .collect();
        let present = raw.iter().filter(|&&w| w > 0.0).count().max(1);
        let mean = raw.iter().sum::<f64>() / present as f64;
        raw.iter().map(|w| (w / mean.max(1e-12)) as f32).collect()
    }
}

impl Default for CloudTrainConfig {
    fn default() -> Self {
        CloudTrainConfig {
            optim: OptimConfig {
                epochs: 8,
                batch_size: Some(2),
                lr: 2e-3,
                weight_decay: 1e-4,
                warmup_steps: 50,
                clip: 1.0,
                seed: 0,
            },
            frame_stride: 3,
            val_videos: 3,
            tracker: TrackerConfig::default(),
            loss_weights: [1.0, 1.0, 1.0, 1.0],
            class_weights: ClassWeights::None,
        }
    }
}

/// Validation numbers of a point run, per epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CloudVal {
    pub val_pq: f64,
    pub val_pq_things: f64,
    pub val_pq_stuff: f64,
    pub val_idf1: f64,
    /// Semantic mean IoU over the classes present, on points.
    pub val_miou: f64,
}

/// `softplus(x) = log(1 + eˣ)`, stable for large `|x|`.
fn softplus(x: &Tensor) -> candle_core::Result<Tensor> {
    x.relu()? + (x.abs()?.neg()?.exp()? + 1.0)?.log()?
}

/// The four losses of a batch (`[semantic, offset, heat, mask]`).
pub fn losses(
    model: &CloudModel,
    batch: &Batch,
    samples: &[&CloudSample],
    out: &CloudOut,
    class_weights: &[f32],
) -> candle_core::Result<[Tensor; 4]> {
    let dev = out.sem.device();
    // Semantic cross-entropy on labelled sites.
    let (mut rows, mut cls) = (Vec::new(), Vec::new());
    let (mut thing_rows, mut off_t, mut heat_t) = (Vec::new(), Vec::new(), Vec::new());
    for (b, s) in samples.iter().enumerate() {
        let start = batch.starts[b];
        for i in 0..s.class.len() {
            if s.class[i] != NONE {
                rows.push((start + i) as u32);
                cls.push(s.class[i]);
            }
            heat_t.push(s.heat_target(i));
            if s.instance[i] != NONE {
                thing_rows.push((start + i) as u32);
                off_t.extend(s.offset_target(i));
            }
        }
    }
    let zero = Tensor::zeros((), DType::F32, dev)?;
    let sem = if rows.is_empty() {
        zero.clone()
    } else {
        let idx = Tensor::new(rows.as_slice(), dev)?;
        let logits = out.sem.index_select(&idx, 0)?;
        let target = Tensor::new(cls.as_slice(), dev)?;
        if class_weights.iter().all(|&w| w == 1.0) {
            candle_nn::loss::cross_entropy(&logits, &target)?
        } else {
            // Σ w_y · (−log p_y) / Σ w_y.
            let w: Vec<f32> = cls.iter().map(|&c| class_weights[c as usize]).collect();
            let w = Tensor::new(w.as_slice(), dev)?;
            let nll = candle_nn::ops::log_softmax(&logits, 1)?
                .gather(&target.unsqueeze(1)?, 1)?
                .squeeze(1)?
                .neg()?;
            ((nll * &w)?.sum_all()? / w.sum_all()?.to_scalar::<f32>()? as f64)?
        }
    };
    let m = thing_rows.len();
    let offset = if m == 0 {
        zero.clone()
    } else {
        let idx = Tensor::new(thing_rows.as_slice(), dev)?;
        let p = out.offset.index_select(&idx, 0)?;
        let t = Tensor::from_vec(off_t, (m, 3), dev)?;
        let l1 = (&p - &t)?.abs()?.sum(1)?.mean_all()?;
        let dot = (&p * &t)?.sum(1)?;
        let norms = ((p.sqr()?.sum(1)?.sqrt()? * t.sqr()?.sum(1)?.sqrt()?)? + 1e-8)?;
        let dir = (1.0 - (dot / norms)?.mean_all()?)?;
        (l1 + dir)?
    };
    // Focal loss (γ = 2) of the heat map against soft targets, over all
    // sites, normalised by the thing sites.
    let h = Tensor::from_vec(heat_t, out.heat.dims(), dev)?;
    let p = candle_nn::ops::sigmoid(&out.heat)?;
    let log_p = softplus(&out.heat.neg()?)?.neg()?;
    let log_1p = softplus(&out.heat)?.neg()?;
    let pos = (&h * (1.0 - &p)?.sqr()? * log_p)?;
    let neg = ((1.0 - &h)? * p.sqr()? * log_1p)?;
    let heat = ((pos + neg)?.sum_all()?.neg()? / (m.max(1) as f64))?;
    // Masks: one candidate per instance, at its hottest site.
    let heat_v: Vec<f32> = out.heat.detach().to_vec1()?;
    let mut mask_losses = Vec::new();
    for (b, s) in samples.iter().enumerate() {
        let start = batch.starts[b];
        let n = s.class.len();
        let insts: Vec<_> = s
            .instances
            .iter()
            .filter(|i| i.sites.len() >= model.cfg.candidates.min_sites.max(1))
            .collect();
        if insts.is_empty() {
            continue;
        }
        let cands: Vec<u32> = insts
            .iter()
            .map(|i| {
                let best = i
                    .sites
                    .iter()
                    .copied()
                    .max_by(|&a, &c| {
                        heat_v[start + a as usize].total_cmp(&heat_v[start + c as usize])
                    })
                    .expect("an instance has sites");
                (start + best as usize) as u32
            })
            .collect();
        let logits = model.masks(out, &batch.positions, &cands, start..start + n)?;
        let mut target = vec![0f32; insts.len() * n];
        for (j, i) in insts.iter().enumerate() {
            for &site in &i.sites {
                target[j * n + site as usize] = 1.0;
            }
        }
        let t = Tensor::from_vec(target, (insts.len(), n), dev)?;
        let bce = (softplus(&logits)? - (&logits * &t)?)?.mean_all()?;
        let pm = candle_nn::ops::sigmoid(&logits)?;
        let inter = (&pm * &t)?.sum(1)?;
        let denom = ((pm.sum(1)? + t.sum(1)?)? + 1.0)?;
        let dice = (1.0 - ((inter * 2.0)? + 1.0)?.div(&denom)?)?.mean_all()?;
        mask_losses.push((bce + dice)?);
    }
    let mask = if mask_losses.is_empty() {
        zero
    } else {
        (Tensor::stack(&mask_losses, 0)?.mean_all())?
    };
    Ok([sem, offset, heat, mask])
}

/// Scores the point model on `ids`: PQ and tracking on points, and the
/// semantic head's mean IoU over points (classes present in either).
pub fn evaluate_cloud(
    model: &CloudModel,
    ds: &dyn Dataset,
    ids: &[String],
    tracker: &TrackerConfig,
) -> Result<(psg4d_eval::Stage1Summary, f64)> {
    let (mut s, miou) =
        evaluate_cloud_trackers(model, ds, ids, std::slice::from_ref(tracker), &mut |_| {})?;
    Ok((s.remove(0), miou))
}

/// [`evaluate_cloud`] for each of `trackers` on one network pass per
/// video: a summary per tracker (in order) and the semantic mean IoU
/// (which no tracker setting changes). `each` is called after each
/// video's network pass with the video's id.
pub fn evaluate_cloud_trackers(
    model: &CloudModel,
    ds: &dyn Dataset,
    ids: &[String],
    trackers: &[TrackerConfig],
    each: &mut dyn FnMut(&str),
) -> Result<(Vec<psg4d_eval::Stage1Summary>, f64)> {
    let classes = model.cfg.num_classes;
    let mut per: Vec<Vec<psg4d_eval::VideoStage1>> = trackers.iter().map(|_| Vec::new()).collect();
    let (mut inter, mut union) = (vec![0u64; classes], vec![0u64; classes]);
    for id in ids {
        let video = ds.video(id)?;
        let gt = super::data::point_ground_truth(ds, id, &model.cfg)?;
        let class_of: std::collections::HashMap<u32, usize> = gt
            .entities
            .iter()
            .filter_map(|e| {
                ds.vocabulary()
                    .category_index(&e.category)
                    .map(|c| (e.id, c))
            })
            .collect();
        let frames = segment_cloud_frames(
            model,
            video.as_ref(),
            ds.vocabulary(),
            &mut |_, cloud, pred| {
                for (l, &p) in cloud.label.iter().zip(pred) {
                    let Some(&g) = class_of.get(l) else { continue };
                    union[g] += 1;
                    if g == p {
                        inter[g] += 1;
                    } else {
                        union[p] += 1;
                    }
                }
            },
        )?;
        each(id);
        for (k, tracker) in trackers.iter().enumerate() {
            let (pred, _) = frames.track(tracker)?;
            per[k].push(psg4d_eval::stage1_video(&gt, Some(&pred))?);
        }
    }
    let present: Vec<f64> = inter
        .iter()
        .zip(&union)
        .filter(|(_, &u)| u > 0)
        .map(|(&i, &u)| i as f64 / u as f64)
        .collect();
    let miou = 100.0 * present.iter().sum::<f64>() / present.len().max(1) as f64;
    Ok((
        per.iter()
            .map(|v| psg4d_eval::Stage1Summary::from_videos(v.iter()))
            .collect(),
        miou,
    ))
}

struct CloudStep<'a> {
    model: CloudModel,
    tcfg: &'a CloudTrainConfig,
    ds: &'a dyn Dataset,
    samples: Vec<CloudSample>,
    /// Training frames left out for an empty cloud, as (video, frame).
    empty: Vec<super::data::FrameRef>,
    val: Vec<String>,
    class_weights: Vec<f32>,
}

/// A copy mirrored along x (camera right), sites and targets alike.
fn flip(s: &CloudSample) -> Result<CloudSample> {
    let mut a = s.clone();
    let max_x = s
        .voxels
        .sites
        .coords()
        .iter()
        .map(|c| c[1])
        .max()
        .unwrap_or(0);
    let coords: Vec<_> = s
        .voxels
        .sites
        .coords()
        .iter()
        .map(|c| [c[0], max_x - c[1], c[2], c[3]])
        .collect();
    let extent = (max_x + 1) as f32 * s.voxels.voxel_size as f32;
    for row in a.voxels.features.chunks_exact_mut(6) {
        row[3] = extent - row[3];
    }
    for i in a.instances.iter_mut() {
        i.centroid[0] = extent - i.centroid[0];
    }
    a.voxels.sites = crate::sparse::Sites::new(coords)?;
    Ok(a)
}

impl engine::Step for CloudStep<'_> {
    type Val = CloudVal;
    type Loader = engine::InMemory;

    fn loader(&self) -> engine::InMemory {
        engine::InMemory
    }

    fn samples(&self) -> usize {
        self.samples.len()
    }

    fn val_items(&self) -> usize {
        self.val.len()
    }

    fn notes(&self) -> Vec<String> {
        match self.empty.first() {
            None => Vec::new(),
            Some((id, t)) => vec![format!(
                "{} training frames left out: no depth in (0, {} m) (max_depth), so their clouds are empty (the first: video {id}, frame {t})",
                self.empty.len(),
                self.model.cfg.max_depth
            )],
        }
    }

    fn loss(
        &mut self,
        chunk: &[usize],
        _loaded: (),
        rng: &mut Rng,
        _step: u64,
    ) -> Result<Option<Tensor>> {
        let aug: Vec<CloudSample> = chunk
            .iter()
            .map(|&i| {
                if rng.f() < 0.5 {
                    flip(&self.samples[i])
                } else {
                    Ok(self.samples[i].clone())
                }
            })
            .collect::<Result<_>>()?;
        let frames: Vec<_> = aug
            .iter()
            .map(|s| (s.voxels.sites.coords(), s.voxels.features.as_slice()))
            .collect();
        let batch = Batch::new(&frames, self.model.device())?;
        let out = self.model.forward_t(&batch, true)?;
        let refs: Vec<&CloudSample> = aug.iter().collect();
        let l = losses(&self.model, &batch, &refs, &out, &self.class_weights)
            .map_err(ModelError::tensor("loss"))?;
        let w = self.tcfg.loss_weights;
        let weighted = || -> candle_core::Result<Tensor> {
            let mut total = (&l[0] * w[0])?;
            for k in 1..4 {
                total = (total + (&l[k] * w[k])?)?;
            }
            Ok(total)
        };
        Ok(Some(weighted().map_err(ModelError::tensor("loss"))?))
    }

    fn describe(&self, index: usize, _batch: &[usize]) -> String {
        format!("batch {index}")
    }

    fn validate(&mut self) -> Result<CloudVal> {
        let (s, miou) = evaluate_cloud(&self.model, self.ds, &self.val, &self.tcfg.tracker)?;
        let pq = s.pq();
        Ok(CloudVal {
            val_pq: pq.all.pq,
            val_pq_things: pq.things.pq,
            val_pq_stuff: pq.stuff.pq,
            val_idf1: s.identity().0,
            val_miou: miou,
        })
    }
}

/// A metrics line of a point run.
pub type CloudMetrics = EpochMetrics<CloudVal>;

/// Trains the point model into `out` (a run folder of format
/// `psg4d-cloud-run`). With `init`, the weights of that cloud model or run
/// folder (the same architecture) replace the initialisation: fine-tuning.
#[allow(clippy::too_many_arguments)]
pub fn train_cloud(
    ds: &dyn Dataset,
    mcfg: &CloudConfig,
    tcfg: &CloudTrainConfig,
    train_ids: &[String],
    val_ids: &[String],
    out: &Path,
    resume: bool,
    stop_after: Option<usize>,
    init: Option<&Path>,
    dev: &Device,
    report: &mut dyn FnMut(Event<CloudVal>),
) -> Result<Option<CloudMetrics>> {
    mcfg.validate()
        .map_err(|m| ModelError::Input(format!("point model config: {m}")))?;
    tcfg.optim.check(true)?;
    let mut config = json!({"format": "psg4d-cloud-run", "version": 1, "model": mcfg, "train": tcfg, "train_videos": train_ids, "val_videos": val_ids});
    if let Some(p) = init {
        config["init"] = json!(p.display().to_string());
    }
    let mut vm = VarMap::new();
    let model = CloudModel::new(mcfg, VarBuilder::from_varmap(&vm, DType::F32, dev))
        .map_err(ModelError::tensor("building the point model"))?;
    crate::init::seeded_init(&vm, tcfg.optim.seed).map_err(ModelError::tensor("initialising"))?;
    if let Some(dir) = init {
        engine::checkpoint::init_from(&mut vm, engine::RunKind::Cloud, mcfg, dir)?;
    }
    let run = engine::Run {
        out,
        config: &config,
        resume,
        stop_after,
        shuffle_seed: tcfg.optim.seed,
    };
    let prepare = || {
        let (samples, empty) = load(ds, train_ids, tcfg.frame_stride, mcfg)?;
        if samples.is_empty() {
            return Err(ModelError::Input(format!(
                "no training frame has a depth in (0, {} m) (max_depth): every cloud is empty",
                mcfg.max_depth
            )));
        }
        Ok(CloudStep {
            model,
            tcfg,
            ds,
            class_weights: tcfg.class_weights.weights(&samples, mcfg.num_classes),
            samples,
            empty,
            val: val_ids.iter().take(tcfg.val_videos).cloned().collect(),
        })
    };
    engine::fit(&mut vm, &tcfg.optim, &run, prepare, report)
}
