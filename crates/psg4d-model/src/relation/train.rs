//! Training and evaluation of the relation model on stage-1 output:
//! samples (tubes with feature tubes, their graph, the ground truth), a
//! sigmoid focal loss on per-frame predicates where both objects are
//! present plus a binary loss on pair scores, AdamW with warm-up and
//! cosine decay, gradient clipping, atomic checkpoints every epoch, exact
//! resume, validation R@K (paper protocol) each epoch, and the resolved
//! config and metrics in the run folder.

use super::data::{object_tensors, pair_tensors, targets, Tubes};
use super::infer::{relations, with_relations, RelInferConfig};
use super::{RelConfig, RelNet};
use crate::optim::{learning_rate, AdamW};
use crate::train::{ctx, Checkpoint, Event, Res};
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use psg4d_core::SceneGraph4D;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::path::Path;

/// Optimisation settings of the relation model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelTrainConfig {
    pub epochs: usize,
    pub lr: f64,
    pub weight_decay: f64,
    pub warmup_steps: u64,
    pub clip: f64,
    pub seed: u64,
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

/// How a predicted tube pair is given a ground-truth relation for training.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Association {
    /// One-to-one with ground-truth entities by volume IoU ≥ 0.5 over the
    /// whole video (the paper's matching rule), then every relation of the
    /// matched pair.
    #[default]
    Video,
    /// Per relation span: a pair inherits a relation over a span when each
    /// tube's IoU with its ground-truth entity, summed over that span's
    /// frames, is ≥ 0.5 (as PSG4D's `metric.py` scores). A tube found only
    /// in part of the video still learns the relations of that part.
    Span,
}

impl Association {
    pub fn is_video(&self) -> bool {
        *self == Association::Video
    }
}

impl Default for RelTrainConfig {
    fn default() -> Self {
        RelTrainConfig {
            epochs: 30,
            lr: 1e-3,
            weight_decay: 0.01,
            warmup_steps: 50,
            clip: 1.0,
            seed: 0,
            negatives: 48,
            focal_gamma: 2.0,
            pair_weight: 1.0,
            association: Association::Video,
            infer: RelInferConfig::default(),
        }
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

/// The loss of one video (`None` when it has no pair to learn from).
pub fn sample_loss(
    net: &RelNet,
    cfg: &RelConfig,
    tcfg: &RelTrainConfig,
    s: &RelSample,
    pick: &mut dyn FnMut(usize) -> usize,
) -> candle_core::Result<Option<Tensor>> {
    let dev = &Device::Cpu;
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
) -> Res<SceneGraph4D> {
    let rels = relations(net, cfg, icfg, &s.tubes, s.graph.vocabulary.predicates())
        .map_err(ctx("relation inference"))?;
    Ok(with_relations(s.graph.clone(), rels))
}

/// R@K and mR@K (paper protocol, K = 20, 50, 100) of the model on `samples`.
pub fn evaluate_rel(
    net: &RelNet,
    cfg: &RelConfig,
    icfg: &RelInferConfig,
    samples: &[RelSample],
) -> Res<psg4d_eval::Report> {
    let ks = vec![20, 50, 100];
    let mut partial = psg4d_eval::Partial::new(psg4d_eval::Protocol::Psg4d, ks.clone());
    for s in samples {
        let pred = predict(net, cfg, icfg, s)?;
        let (records, _) =
            psg4d_eval::evaluate_video(psg4d_eval::Protocol::Psg4d, &ks, &s.gt, Some(&pred))
                .map_err(|e| e.to_string())?;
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

/// Builds a relation model and its variables (seeded).
pub fn build(cfg: &RelConfig, seed: u64) -> Res<(RelNet, VarMap)> {
    let vm = VarMap::new();
    let net = RelNet::new(cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))
        .map_err(ctx("building the relation model"))?;
    crate::init::seeded_init(&vm, seed).map_err(ctx("initialising"))?;
    Ok((net, vm))
}

/// Trains into `out`. `extra` is merged into the run's `config.json`
/// (e.g. the stage-1 model and the vocabulary). Returns the last epoch's metrics.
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
    report: &mut dyn FnMut(Event),
) -> Res<Value> {
    let mut config = json!({"format": "psg4d-rel-run", "version": 1, "model": cfg, "train": tcfg});
    if let (Some(c), Value::Object(e)) = (config.as_object_mut(), extra) {
        c.extend(e);
    }
    let (net, mut vm) = build(cfg, tcfg.seed)?;
    let mut opt = AdamW::new(
        vm.data()
            .lock()
            .expect("lock")
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect(),
        tcfg.weight_decay,
    );
    let ck = Checkpoint::open(out)?;
    let first_epoch = ck.start(&config, resume, &mut vm, &mut opt)?;
    let per_epoch = train.len() as u64;
    let total = per_epoch * tcfg.epochs as u64;
    report(Event::Loaded {
        train: train.len(),
        val: val.len(),
        steps: total,
    });
    let mut last = Value::Null;
    let last_epoch = stop_after.map_or(tcfg.epochs, |n| (first_epoch + n).min(tcfg.epochs));
    for epoch in first_epoch..last_epoch {
        let t0 = std::time::Instant::now();
        let mut rng = psg4d_core::Rng::derive(tcfg.seed ^ 0x5e1, epoch as u64);
        let mut order: Vec<usize> = (0..train.len()).collect();
        for i in (1..order.len()).rev() {
            order.swap(i, rng.below(i + 1));
        }
        let (mut sum, mut steps) = (0f64, 0u64);
        for &i in &order {
            let mut pick = |n: usize| rng.below(n);
            let Some(loss) =
                sample_loss(&net, cfg, tcfg, &train[i], &mut pick).map_err(ctx("forward"))?
            else {
                continue;
            };
            let lv = loss.to_scalar::<f32>().map_err(ctx("loss"))?;
            if !lv.is_finite() {
                return Err(format!(
                    "epoch {epoch}, video {}: the loss is {lv}; lower the learning rate",
                    train[i].gt.video_id
                ));
            }
            let grads = loss.backward().map_err(ctx("backward"))?;
            let lr = learning_rate(tcfg.lr, opt.step, tcfg.warmup_steps, total);
            opt.step(&grads, lr, tcfg.clip).map_err(ctx("optimiser"))?;
            sum += lv as f64;
            steps += 1;
            report(Event::Step {
                step: opt.step,
                loss: lv,
            });
        }
        let train_s = t0.elapsed().as_secs_f64();
        let r = evaluate_rel(&net, cfg, &tcfg.infer, val)?;
        let m = json!({
            "epoch": epoch, "step": opt.step, "loss": sum / steps.max(1) as f64,
            "val_R@20": recall(&r, 20), "val_R@50": recall(&r, 50), "val_R@100": recall(&r, 100),
            "val_mR@20": mean_recall(&r, 20),
            "train_seconds": train_s, "seconds": t0.elapsed().as_secs_f64(),
        });
        ck.save(epoch, &vm, &opt, &m)?;
        report(Event::Epoch(&m));
        last = m;
    }
    Ok(last)
}

/// A relation model from a run or model folder (`config.json` with
/// "model", `model.safetensors`).
pub fn load_rel(dir: &Path) -> Res<(RelNet, RelConfig, Value)> {
    let cp = dir.join("config.json");
    let text = std::fs::read_to_string(&cp).map_err(ctx(&cp.display().to_string()))?;
    let v: Value = serde_json::from_str(&text).map_err(ctx(&cp.display().to_string()))?;
    let cfg: RelConfig = serde_json::from_value(v.get("model").cloned().unwrap_or(Value::Null))
        .map_err(ctx(&format!("{}: model", cp.display())))?;
    let (net, mut vm) = build(&cfg, 0)?;
    let wp = dir.join("model.safetensors");
    crate::train::check_safetensors(&wp)?;
    vm.load(&wp)
        .map_err(|e| format!("{}: weights do not match config.json ({e})", wp.display()))?;
    Ok((net, cfg, v))
}
