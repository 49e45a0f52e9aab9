//! Training and evaluation of the relation model on stage-1 output:
//! samples (tubes with feature tubes, their graph, the ground truth), a
//! sigmoid focal loss on per-frame predicates where both objects are
//! present plus a binary loss on pair scores, AdamW with warm-up and
//! cosine decay, gradient clipping, atomic checkpoints every epoch, exact
//! resume, validation R@K (paper protocol) each epoch, and the resolved
//! config and metrics in the run folder.

use super::infer::{relations, with_relations, RelInferConfig};
use super::samples::RelSample;
use super::targets::{targets, Association};
use super::tokens::{object_tensors, pair_tensors};
use super::{build, RelConfig, RelNet};
use crate::engine::{self, EpochMetrics, Event, OptimConfig, Rng};
use crate::error::{ModelError, Result};
use candle_core::{Device, Tensor};
use psg4d_core::SceneGraph4D;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::path::Path;

/// Optimisation settings of the relation model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelTrainConfig {
    /// Epochs, learning rate, weight decay, warm-up, clip, seed (one video
    /// per step: no batch size).
    #[serde(flatten)]
    pub optim: OptimConfig,
    /// Negative pairs drawn per video and step.
    pub negatives: usize,
    /// Focusing parameter of the focal loss (0: plain BCE).
    pub focal_gamma: f64,
    /// Weight of the pair-score loss.
    pub pair_weight: f64,
    /// How predicted tubes inherit ground-truth relations (see
    /// [`Association`]); the whole video unless set.
    #[serde(default, skip_serializing_if = "Association::is_video")]
    pub association: Association,
    pub infer: RelInferConfig,
}

impl Default for RelTrainConfig {
    fn default() -> Self {
        RelTrainConfig {
            optim: OptimConfig {
                epochs: 30,
                batch_size: None,
                lr: 1e-3,
                weight_decay: 0.01,
                warmup_steps: 50,
                clip: 1.0,
                seed: 0,
            },
            negatives: 48,
            focal_gamma: 2.0,
            pair_weight: 1.0,
            association: Association::Video,
            infer: RelInferConfig::default(),
        }
    }
}

/// The loss of one video (`None` when it has no pair to learn from).
pub fn sample_loss(
    net: &RelNet,
    cfg: &RelConfig,
    tcfg: &RelTrainConfig,
    s: &RelSample,
    pick: &mut dyn FnMut(usize) -> usize,
) -> candle_core::Result<Option<Tensor>> {
    let dev = net.device();
    // The baseline passes messages over its whole graph, so it trains on
    // every co-occurring pair, as it runs; the others on sampled negatives.
    let negatives = match cfg.variant {
        super::RelVariant::Sgg3d => usize::MAX,
        _ => tcfg.negatives,
    };
    let tg = targets(
        &s.tubes,
        &s.graph,
        &s.gt,
        cfg.num_predicates,
        negatives,
        tcfg.association,
        pick,
    );
    if tg.pairs.is_empty() {
        return Ok(None);
    }
    let (x, present) = object_tensors(&s.tubes, cfg, dev)?;
    let (g, co) = pair_tensors(&s.tubes, &tg.pairs, dev)?;
    let out = net.forward(&x, &present, &tg.pairs, &g)?;
    let (p, t_n, k) = out.frame_logits.dims3()?;
    let y = Tensor::from_vec(tg.frame_labels.clone(), (p, t_n, k), dev)?;
    let mask = co.unsqueeze(2)?.broadcast_as((p, t_n, k))?;
    // Normalised by the pair-frames where both are present (not by the
    // positives, which can be none when stage 1 found no matched pair).
    let valid = co.sum_all()?.to_scalar::<f32>()?.max(1.0) as f64;
    let frame = (focal(&out.frame_logits, &y, tcfg.focal_gamma)? * mask)?.sum_all()? / valid;
    let mut loss = frame?;
    if let Some(pl) = &out.pair_logits {
        let yp = Tensor::from_vec(tg.pair_labels.clone(), p, dev)?;
        let pair = (bce_logits(pl, &yp)?.mean_all()? * tcfg.pair_weight)?;
        loss = (loss + pair)?;
    }
    Ok(Some(loss))
}

/// Element-wise binary cross-entropy with logits (stable form).
pub fn bce_logits(z: &Tensor, y: &Tensor) -> candle_core::Result<Tensor> {
    let soft = (z.abs()?.neg()?.exp()? + 1.0)?.log()?;
    (z.relu()? - (z * y)?)? + soft
}

/// Element-wise sigmoid focal loss `(1 − p_t)^γ · BCE`.
pub fn focal(z: &Tensor, y: &Tensor, gamma: f64) -> candle_core::Result<Tensor> {
    let ce = bce_logits(z, y)?;
    if gamma == 0.0 {
        return Ok(ce);
    }
    let p = (z.neg()?.exp()? + 1.0)?.recip()?;
    // 1 − p_t = p + y − 2py.
    let one_minus = ((&p + y)? - ((&p * y)? * 2.0)?)?;
    ce * one_minus.powf(gamma)?
}

/// The relation model's predictions for a sample, as a scene graph.
pub fn predict(
    net: &RelNet,
    cfg: &RelConfig,
    icfg: &RelInferConfig,
    s: &RelSample,
) -> Result<SceneGraph4D> {
    let rels = relations(net, cfg, icfg, &s.tubes, s.graph.vocabulary.predicates())
        .map_err(ModelError::tensor("relation inference"))?;
    Ok(with_relations(s.graph.clone(), rels))
}

/// R@K and mR@K (paper protocol, K = 20, 50, 100) of the model on `samples`.
pub fn evaluate_rel(
    net: &RelNet,
    cfg: &RelConfig,
    icfg: &RelInferConfig,
    samples: &[RelSample],
) -> Result<psg4d_eval::Report> {
    let ks = vec![20, 50, 100];
    let mut partial = psg4d_eval::Partial::new(psg4d_eval::Protocol::Psg4d, ks.clone());
    for s in samples {
        let pred = predict(net, cfg, icfg, s)?;
        let (records, _) =
            psg4d_eval::evaluate_video(psg4d_eval::Protocol::Psg4d, &ks, &s.gt, Some(&pred))?;
        partial.videos.push(s.gt.video_id.clone());
        partial.records.extend(records);
        if partial.predicate_groups.is_empty() {
            partial.predicate_groups = s.gt.vocabulary.predicate_groups();
        }
    }
    Ok(partial.report())
}

/// `R@K` of a report (percent), 0 when absent.
pub fn recall(report: &psg4d_eval::Report, k: usize) -> f64 {
    report.recall_at(k, "").map_or(0.0, |r| r.0)
}

/// Mean `R@K` as in [`recall`].
pub fn mean_recall(report: &psg4d_eval::Report, k: usize) -> f64 {
    report.recall_at(k, "").map_or(0.0, |r| r.1)
}

/// The relation model's validation numbers in each line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelVal {
    #[serde(rename = "val_R@20")]
    pub r20: f64,
    #[serde(rename = "val_R@50")]
    pub r50: f64,
    #[serde(rename = "val_R@100")]
    pub r100: f64,
    #[serde(rename = "val_mR@20")]
    pub mr20: f64,
}

/// A metrics line of a relation run.
pub type RelMetrics = EpochMetrics<RelVal>;

/// One optimisation step of the relation model: one video.
struct RelStep<'a> {
    net: RelNet,
    cfg: &'a RelConfig,
    tcfg: &'a RelTrainConfig,
    train: &'a [RelSample],
    val: &'a [RelSample],
}

impl engine::Step for RelStep<'_> {
    type Val = RelVal;
    type Loader = engine::InMemory;

    fn loader(&self) -> engine::InMemory {
        engine::InMemory
    }

    fn samples(&self) -> usize {
        self.train.len()
    }

    fn val_items(&self) -> usize {
        self.val.len()
    }

    fn loss(
        &mut self,
        batch: &[usize],
        _loaded: (),
        rng: &mut Rng,
        _step: u64,
    ) -> Result<Option<Tensor>> {
        let mut pick = |n: usize| rng.below(n);
        sample_loss(
            &self.net,
            self.cfg,
            self.tcfg,
            &self.train[batch[0]],
            &mut pick,
        )
        .map_err(ModelError::tensor("forward"))
    }

    fn describe(&self, _index: usize, batch: &[usize]) -> String {
        format!("video {}", self.train[batch[0]].gt.video_id)
    }

    fn validate(&mut self) -> Result<RelVal> {
        let r = evaluate_rel(&self.net, self.cfg, &self.tcfg.infer, self.val)?;
        Ok(RelVal {
            r20: recall(&r, 20),
            r50: recall(&r, 50),
            r100: recall(&r, 100),
            mr20: mean_recall(&r, 20),
        })
    }
}

/// Trains into `out`. `extra` is merged into the run's `config.json`
/// (e.g. the stage-1 model and the vocabulary). Returns the last epoch's
/// metrics (`None` when no epoch was left to run).
#[allow(clippy::too_many_arguments)]
pub fn train_rel(
    train: &[RelSample],
    val: &[RelSample],
    cfg: &RelConfig,
    tcfg: &RelTrainConfig,
    extra: Value,
    out: &Path,
    resume: bool,
    stop_after: Option<usize>,
    dev: &Device,
    report: &mut dyn FnMut(Event<RelVal>),
) -> Result<Option<RelMetrics>> {
    tcfg.optim.check(false)?;
    let mut config = json!({"format": "psg4d-rel-run", "version": 1, "model": cfg, "train": tcfg});
    if let (Some(c), Value::Object(e)) = (config.as_object_mut(), extra) {
        c.extend(e);
    }
    let (net, mut vm) = build(cfg, tcfg.optim.seed, dev)?;
    let run = engine::Run {
        out,
        config: &config,
        resume,
        stop_after,
        shuffle_seed: tcfg.optim.seed ^ 0x5e1,
    };
    let step = || {
        Ok(RelStep {
            net,
            cfg,
            tcfg,
            train,
            val,
        })
    };
    engine::fit(&mut vm, &tcfg.optim, &run, step, report)
}

/// The relation model's shape and training settings for a stage-1 model
/// (`seg`) and a vocabulary: the defaults, then the config file's "model"
/// and "train" sections over them (see [`crate::config_file`]), then
/// `variant` and `epochs`. The model's sizes must fit the data and stage 1.
pub fn resolve_configs(
    seg: &dyn crate::tubes::TubeMaker,
    vocab: &psg4d_core::Vocabulary,
    config: Option<&Path>,
    variant: super::RelVariant,
    epochs: Option<usize>,
) -> Result<(RelConfig, RelTrainConfig)> {
    let mut cfg = RelConfig::new(
        variant,
        seg.embed_dim(),
        vocab.num_categories(),
        vocab.predicates().len(),
    );
    cfg.depth_scale = seg.depth_scale();
    let mut tcfg = RelTrainConfig::default();
    if let Some(p) = config {
        let file = crate::config_file::read(p)?;
        cfg = crate::config_file::section(p, &file, "model", &cfg)?;
        cfg.variant = variant;
        tcfg = crate::config_file::section(p, &file, "train", &tcfg)?;
    }
    for (what, have, want) in [
        ("num_classes", cfg.num_classes, vocab.num_categories()),
        (
            "num_predicates",
            cfg.num_predicates,
            vocab.predicates().len(),
        ),
        ("embed_dim", cfg.embed_dim, seg.embed_dim()),
    ] {
        if have != want {
            return Err(ModelError::Mismatch(format!(
                "model.{what} is {have} but the data and stage-1 model need {want}"
            )));
        }
    }
    if let Some(e) = epochs {
        tcfg.optim.epochs = e;
    }
    Ok((cfg, tcfg))
}
