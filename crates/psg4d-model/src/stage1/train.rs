//! Training of stage 1 on the [`crate::engine`] loop: augmentation,
//! Hungarian-matched Mask2Former losses, validation PQ / VPQ / IDF1
//! (psg4d-eval) after each epoch, and the resolved config and metrics
//! (JSONL) in the run folder.

use super::config::SegConfig;
use super::data::{augment, batch, Sample};
use super::model::SegModel;
use super::panoptic::PanopticConfig;
use super::segment::segment_video;
use super::stream::{FrameIndex, FrameLoader};
use crate::engine::{self, EpochMetrics, Event, OptimConfig, Rng};
use crate::error::{ModelError, Result};
use crate::mask2former::criterion::{batch_loss_from, LossWeights, Target};
use crate::tracker::TrackerConfig;
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use psg4d_data::Dataset;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::path::Path;
use std::sync::Arc;

/// Optimisation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Epochs, batch size, learning rate, weight decay, warm-up, clip, seed.
    #[serde(flatten)]
    pub optim: OptimConfig,
    /// Train on every k-th frame of each training video.
    pub frame_stride: u32,
    /// Validation videos evaluated each epoch (all frames).
    pub val_videos: usize,
    pub panoptic: PanopticConfig,
    pub tracker: TrackerConfig,
    /// How masks are supervised (cells at 1/4 of the input unless set).
    #[serde(default, skip_serializing_if = "MaskTargets::is_cells")]
    pub mask_targets: MaskTargets,
    /// LVIS's repeat-factor sampling with this threshold (a fraction of
    /// frames, in `(0, 1]`); unset: every frame once an epoch.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub repeat_threshold: Option<f64>,
    /// Train on input-size crops of the frame resized by a factor drawn
    /// uniformly from `[lo, hi]` (large-scale jitter); unset: the whole
    /// frame resized to the input.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crop_scale: Option<[f64; 2]>,
    /// With `crop_scale`: the probability that a training frame is
    /// cropped (the others are whole frames); unset: every frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crop_prob: Option<f64>,
    /// Run the batch as this many parts at the same time, each on its own
    /// thread (batch norm then normalises per part; see
    /// `engine::split`); unset: the whole batch at once.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub batch_splits: Option<usize>,
}

/// How stage 1's masks are supervised.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MaskTargets {
    /// Targets at 1/4 of the input (segments under 2 cells dropped), 256
    /// sampled cells shared by the matcher and the losses.
    #[default]
    Cells,
    /// Mask2Former's: targets at the input's resolution (every segment with
    /// a pixel), uniform points for the matcher and importance-sampled ones
    /// (oversample 3, importance 0.75) for the losses. Written `"sampled"`;
    /// `"points"`, its name before, still reads (older run folders).
    #[serde(alias = "points")]
    Sampled,
}

impl MaskTargets {
    pub fn is_cells(&self) -> bool {
        *self == MaskTargets::Cells
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            optim: OptimConfig {
                epochs: 8,
                batch_size: Some(4),
                lr: 1e-3,
                weight_decay: 0.05,
                warmup_steps: 50,
                clip: 1.0,
                seed: 0,
            },
            frame_stride: 4,
            val_videos: 3,
            panoptic: PanopticConfig::default(),
            tracker: TrackerConfig::default(),
            mask_targets: MaskTargets::Cells,
            repeat_threshold: None,
            crop_scale: None,
            crop_prob: None,
            batch_splits: None,
        }
    }
}

impl TrainConfig {
    /// Frames per optimiser step ([`TrainConfig::check`] makes sure it is set).
    pub fn batch_size(&self) -> usize {
        self.optim.batch_size.unwrap_or(1)
    }

    /// Refuses settings that cannot train, naming the field.
    pub fn check(&self) -> Result<()> {
        self.optim.check(true)?;
        let batch_size = self.batch_size();
        if let Some(n) = self.batch_splits {
            if n == 0 || n > batch_size {
                return Err(ModelError::Input(format!(
                    "train.batch_splits: expected 1 to batch_size ({batch_size}) parts, got {n}"
                )));
            }
        }
        if let Some(t) = self.repeat_threshold {
            if !(t > 0.0 && t <= 1.0) {
                return Err(ModelError::Input(format!(
                    "train.repeat_threshold: expected a fraction of frames in (0, 1], got {t}"
                )));
            }
        }
        if let Some([lo, hi]) = self.crop_scale {
            if !(lo > 0.0 && lo <= hi && hi.is_finite()) {
                return Err(ModelError::Input(format!(
                    "train.crop_scale: expected [lo, hi] with 0 < lo <= hi, got [{lo}, {hi}]"
                )));
            }
        }
        if let Some(p) = self.crop_prob {
            if self.crop_scale.is_none() {
                return Err(ModelError::Input(
                    "train.crop_prob: needs train.crop_scale (the crops' scale range)".into(),
                ));
            }
            if !(p > 0.0 && p <= 1.0) {
                return Err(ModelError::Input(format!(
                    "train.crop_prob: expected a probability in (0, 1], got {p}"
                )));
            }
        }
        Ok(())
    }
}

/// Stage 1's validation numbers in each line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegVal {
    pub val_pq: f64,
    pub val_pq_things: f64,
    pub val_pq_stuff: f64,
    pub val_vpq: f64,
    pub val_idf1: f64,
}

/// A metrics line of a stage-1 run.
pub type SegMetrics = EpochMetrics<SegVal>;

/// Stage-1 numbers of the model on `ids`: PQ, VPQ and tracking.
pub fn evaluate(
    model: &SegModel,
    ds: &dyn Dataset,
    ids: &[String],
    pcfg: &PanopticConfig,
    tracker_cfg: &TrackerConfig,
) -> Result<psg4d_eval::Stage1Summary> {
    let mut per = Vec::new();
    for id in ids {
        let video = ds.video(id)?;
        let gt = ds.scene_graph(id, true)?;
        let (pred, _) = segment_video(
            model,
            video.as_ref(),
            ds.vocabulary(),
            pcfg,
            tracker_cfg,
            &mut |_| {},
        )?;
        per.push(psg4d_eval::stage1_video(&gt, Some(&pred))?);
    }
    Ok(psg4d_eval::Stage1Summary::from_videos(per.iter()))
}

/// The validation numbers of a summary, as written per epoch.
pub fn seg_val(summary: &psg4d_eval::Stage1Summary) -> SegVal {
    let (pq, vpq) = (summary.pq(), summary.vpq());
    SegVal {
        val_pq: pq.all.pq,
        val_pq_things: pq.things.pq,
        val_pq_stuff: pq.stuff.pq,
        val_vpq: vpq.all.pq,
        val_idf1: summary.identity().0,
    }
}

impl SegStep<'_> {
    /// The batch's frames augmented, the draws in frame order.
    fn augmented(&self, loaded: Vec<Sample>, rng: &mut Rng) -> Vec<Sample> {
        let mut uni = || rng.f() as f32;
        loaded
            .into_iter()
            .map(|s| augment(s, self.cfg, &mut uni))
            .collect()
    }

    /// The loss of frames `range` of the batch `aug`, weighted by their
    /// share of it (so the parts' losses sum to the batch's mean).
    fn part_loss(
        &self,
        aug: &[Sample],
        range: std::ops::Range<usize>,
        step: u64,
    ) -> Result<Tensor> {
        let dev = self.model.device();
        let part = &aug[range.clone()];
        let refs: Vec<&Sample> = part.iter().collect();
        let (r, d) = batch(&refs, self.cfg, dev).map_err(ModelError::tensor("batch"))?;
        let targets: Vec<Target> = part
            .iter()
            .map(|s| {
                let [mh, mw] = s.mask_size;
                Ok(Target {
                    labels: s.labels.clone(),
                    masks: Tensor::from_vec(s.masks.clone(), (s.labels.len(), mh, mw), dev)?,
                })
            })
            .collect::<candle_core::Result<_>>()
            .map_err(ModelError::tensor("targets"))?;
        let outp = self
            .model
            .forward_t(&r, &d, true)
            .map_err(ModelError::tensor("forward"))?;
        let loss = batch_loss_from(
            &outp.predictions,
            &targets,
            &self.weights,
            self.tcfg.optim.seed ^ step,
            range.start,
        )
        .map_err(ModelError::tensor("loss"))?;
        if range.len() == aug.len() {
            return Ok(loss);
        }
        (loss * (range.len() as f64 / aug.len() as f64)).map_err(ModelError::tensor("loss"))
    }
}

/// One optimisation step of stage 1 over augmented frames.
struct SegStep<'a> {
    model: SegModel,
    cfg: &'a SegConfig,
    tcfg: &'a TrainConfig,
    ds: &'a dyn Dataset,
    index: Arc<FrameIndex>,
    val: Vec<String>,
    weights: LossWeights,
    /// Set when `batch_splits` > 1.
    split: Option<engine::BatchSplit>,
}

impl<'a> engine::Step for SegStep<'a> {
    type Val = SegVal;
    type Loader = FrameLoader<'a>;

    fn samples(&self) -> usize {
        self.index.epoch_len()
    }

    fn loader(&self) -> FrameLoader<'a> {
        FrameLoader {
            ds: self.ds,
            index: self.index.clone(),
            cfg: self.cfg,
            full: self.tcfg.mask_targets == MaskTargets::Sampled,
            crop_scale: self.tcfg.crop_scale,
            crop_prob: self.tcfg.crop_prob,
            seed: self.tcfg.optim.seed,
        }
    }

    fn order(&self, rng: &mut Rng) -> Vec<usize> {
        self.index.order(rng)
    }

    fn val_items(&self) -> usize {
        self.val.len()
    }

    fn loss(
        &mut self,
        _chunk: &[usize],
        loaded: Vec<Sample>,
        rng: &mut Rng,
        step: u64,
    ) -> Result<Option<Tensor>> {
        let aug = self.augmented(loaded, rng);
        Ok(Some(self.part_loss(&aug, 0..aug.len(), step)?))
    }

    fn loss_and_grads(
        &mut self,
        _chunk: &[usize],
        loaded: Vec<Sample>,
        rng: &mut Rng,
        step: u64,
    ) -> Result<Option<engine::Gradients>> {
        let aug = self.augmented(loaded, rng);
        let parts =
            engine::split::ranges(aug.len(), self.split.as_ref().map_or(1, |sp| sp.parts()));
        let backward = |range: std::ops::Range<usize>| {
            engine::value_and_grads(&self.part_loss(&aug, range, step)?)
        };
        let results = match (&self.split, parts.len()) {
            (Some(sp), n) if n > 1 => sp.run(|k| backward(parts[k].clone()))?,
            _ => vec![backward(0..aug.len())?],
        };
        let loss = results.iter().map(|r| r.0).sum();
        let parts = results.into_iter().filter_map(|r| r.1).collect();
        Ok(Some(engine::Gradients { loss, parts }))
    }

    fn describe(&self, index: usize, batch: &[usize]) -> String {
        let frames: Vec<String> = batch
            .iter()
            .map(|&i| {
                let (id, t) = self.index.frame(i);
                format!("{id} frame {t}")
            })
            .collect();
        format!("batch {index} ({})", frames.join(", "))
    }

    fn validate(&mut self) -> Result<SegVal> {
        let s = evaluate(
            &self.model,
            self.ds,
            &self.val,
            &self.tcfg.panoptic,
            &self.tcfg.tracker,
        )?;
        Ok(seg_val(&s))
    }
}

/// Where `train_seg` trains and from what.
pub struct SegRun<'a> {
    pub train_ids: &'a [String],
    pub val_ids: &'a [String],
    /// The run folder.
    pub out: &'a Path,
    pub resume: bool,
    pub stop_after: Option<usize>,
    /// Torchvision ResNet weights for both branches.
    pub pretrained: Option<&'a Path>,
    /// A stage-1 model or run folder of the same architecture whose
    /// weights replace the initialisation (fine-tuning).
    pub init: Option<&'a Path>,
    /// Where the model trains.
    pub device: &'a Device,
}

/// What a stage-1 training invocation did.
pub struct SegTrained {
    /// The last epoch's metrics (`None` when no epoch was left to run).
    pub last: Option<SegMetrics>,
    /// What `--pretrained` loaded and skipped.
    pub import: Option<crate::backbone::import::ImportReport>,
}

/// Trains stage 1 into `run.out` (a run folder); `resume` continues after
/// the last finished epoch; `stop_after` ends this invocation after that
/// many epochs (the schedule still spans all of them).
pub fn train_seg(
    ds: &dyn Dataset,
    mcfg: &SegConfig,
    tcfg: &TrainConfig,
    run: &SegRun,
    report: &mut dyn FnMut(Event<SegVal>),
) -> Result<SegTrained> {
    tcfg.check()?;
    let dev = run.device.clone();
    let mut config = json!({"format": "psg4d-seg-run", "version": 1, "model": mcfg, "train": tcfg, "train_videos": run.train_ids, "val_videos": run.val_ids});
    if let Some(p) = run.init {
        config["init"] = json!(p.display().to_string());
    }
    let mut vm = VarMap::new();
    let model = SegModel::new(mcfg, VarBuilder::from_varmap(&vm, DType::F32, &dev))
        .map_err(ModelError::tensor("building the model"))?;
    crate::init::seeded_init(&vm, tcfg.optim.seed).map_err(ModelError::tensor("initialising"))?;
    let import = match run.pretrained {
        Some(p) => Some(crate::backbone::import::load_torchvision(&vm, p)?),
        None => None,
    };
    if let Some(dir) = run.init {
        engine::checkpoint::init_from(&mut vm, engine::RunKind::Seg, mcfg, dir)?;
    }
    let engine_run = engine::Run {
        out: run.out,
        config: &config,
        resume: run.resume,
        stop_after: run.stop_after,
        shuffle_seed: tcfg.optim.seed,
    };
    let prepare = || {
        let index = FrameIndex::build(ds, run.train_ids, tcfg.frame_stride, tcfg.repeat_threshold)?;
        if tcfg.repeat_threshold.is_some() {
            let path = run.out.join("sampling.json");
            let text = serde_json::to_vec_pretty(&json!({
                "frames": index.frames(),
                "draws_per_epoch": index.epoch_len(),
                "categories": index.categories(),
            }))
            .map_err(ModelError::json(&path, None))?;
            psg4d_core::io::write_atomic(&path, &text).map_err(ModelError::io(&path))?;
        }
        Ok(SegStep {
            model,
            cfg: mcfg,
            tcfg,
            ds,
            index: Arc::new(index),
            val: run.val_ids.iter().take(tcfg.val_videos).cloned().collect(),
            weights: LossWeights {
                point_sampling: (tcfg.mask_targets == MaskTargets::Sampled).then_some((3.0, 0.75)),
                ..LossWeights::default()
            },
            split: match tcfg.batch_splits {
                Some(n) if n > 1 => Some(engine::BatchSplit::new(n)?),
                _ => None,
            },
        })
    };
    let last = engine::fit(&mut vm, &tcfg.optim, &engine_run, prepare, report)?;
    Ok(SegTrained { last, import })
}
