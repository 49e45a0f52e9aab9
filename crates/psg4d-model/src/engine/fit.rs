//! The one training loop of the crate: per epoch a seeded shuffle, one
//! optimiser step per batch (AdamW, warm-up and cosine decay, gradient
//! clipping), a non-finite loss as an error, validation, and a checkpoint
//! committed atomically — so a killed run resumes exactly. Each stage
//! supplies its batches, loss and validation through [`Step`]; what a
//! batch reads from disk is read by a [`Load`] on a second thread, at most
//! [`PREFETCH`] batches ahead, so memory stays bounded by a few batches
//! whatever the dataset's size.

use super::checkpoint::Checkpoint;
use super::optim::{learning_rate, AdamW, OptimConfig};
use super::Rng;
use crate::error::{ModelError, Result};
use candle_core::backprop::GradStore;
use candle_core::Tensor;
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::Path;

/// Batches read ahead of the optimiser by the loader thread.
pub const PREFETCH: usize = 2;

/// Reads what a batch needs (frames from disk, decoded) on the loader
/// thread; the optimiser's thread gets it with [`Step::loss`].
pub trait Load: Send {
    /// One batch's data.
    type Batch: Send;

    /// The data of batch number `index` of `epoch` (samples `batch`). A
    /// draw it makes must come from `(epoch, index)` alone, so a resumed
    /// run reads the same.
    fn load(&self, epoch: usize, index: usize, batch: &[usize]) -> Result<Self::Batch>;
}

/// The loader of a step whose samples are in memory: nothing to read.
pub struct InMemory;

impl Load for InMemory {
    type Batch = ();

    fn load(&self, _epoch: usize, _index: usize, _batch: &[usize]) -> Result<()> {
        Ok(())
    }
}

/// Reads `batches` of `epoch` with `loader` on a second thread, at most
/// [`PREFETCH`] ahead, and hands each to `consume` (with its number) in
/// order on this thread. The first error, of either, ends the epoch.
pub fn prefetch<L: Load>(
    loader: L,
    epoch: usize,
    batches: &[&[usize]],
    mut consume: impl FnMut(usize, L::Batch) -> Result<()>,
) -> Result<()> {
    std::thread::scope(|scope| {
        let (tx, rx) = std::sync::mpsc::sync_channel(PREFETCH);
        scope.spawn(move || {
            for (bi, batch) in batches.iter().enumerate() {
                // The receiver is gone once the epoch has stopped early.
                if tx.send(loader.load(epoch, bi, batch)).is_err() {
                    break;
                }
            }
        });
        for bi in 0..batches.len() {
            let loaded = rx.recv().map_err(|_| {
                ModelError::Input(format!(
                    "epoch {epoch}: the loader thread stopped before batch {bi}"
                ))
            })??;
            consume(bi, loaded)?;
        }
        Ok(())
    })
}

/// A uniform shuffle of `0..n` (Fisher–Yates on `rng`).
pub fn shuffled(n: usize, rng: &mut Rng) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..order.len()).rev() {
        order.swap(i, rng.below(i + 1));
    }
    order
}

/// What one stage trains: its samples, the loss of a batch and its
/// validation.
pub trait Step {
    /// Validation numbers written in each epoch's metrics line.
    type Val: Serialize;
    /// Reads batches on the loader thread.
    type Loader: Load;

    /// Training samples per epoch (the length of [`Step::order`]).
    fn samples(&self) -> usize;

    /// The loader, moved to the loader thread for one epoch.
    fn loader(&self) -> Self::Loader;

    /// The epoch's samples in order, `samples()` of them, drawn from the
    /// epoch's `rng`: a uniform shuffle unless the step samples otherwise.
    fn order(&self, rng: &mut Rng) -> Vec<usize> {
        shuffled(self.samples(), rng)
    }

    /// Validation items (videos), for the progress report.
    fn val_items(&self) -> usize;

    /// What loading left out or changed, in sentences for the user
    /// (reported with [`Event::Loaded`]); nothing by default.
    fn notes(&self) -> Vec<String> {
        Vec::new()
    }

    /// The loss of the batch of samples `batch` (from [`Step::order`]),
    /// whose data the loader read as `loaded`, or `None` when the batch
    /// offers nothing to learn (no step is taken). `rng` is the epoch's
    /// stream after the order; `step` the optimiser's step count before
    /// this batch.
    fn loss(
        &mut self,
        batch: &[usize],
        loaded: <Self::Loader as Load>::Batch,
        rng: &mut Rng,
        step: u64,
    ) -> Result<Option<Tensor>>;

    /// The batch's loss value and gradient, the gradient possibly in parts
    /// to be summed (a batch split over threads); `None` as for
    /// [`Step::loss`]. Default: [`Step::loss`], then one backward pass
    /// (none when the loss is not finite: the loop stops on it).
    fn loss_and_grads(
        &mut self,
        batch: &[usize],
        loaded: <Self::Loader as Load>::Batch,
        rng: &mut Rng,
        step: u64,
    ) -> Result<Option<Gradients>> {
        let Some(loss) = self.loss(batch, loaded, rng, step)? else {
            return Ok(None);
        };
        let (value, grads) = value_and_grads(&loss)?;
        Ok(Some(Gradients {
            loss: value,
            parts: grads.into_iter().collect(),
        }))
    }

    /// Names batch number `index` (samples `batch`) in an error message.
    fn describe(&self, index: usize, batch: &[usize]) -> String;

    /// Scores the model on the validation items.
    fn validate(&mut self) -> Result<Self::Val>;
}

/// One line of a run's `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics<V> {
    pub epoch: usize,
    /// Optimiser steps taken so far.
    pub step: u64,
    /// Mean training loss over the epoch's steps.
    pub loss: f64,
    #[serde(flatten)]
    pub val: V,
    pub train_seconds: f64,
    /// Training and validation.
    pub seconds: f64,
}

/// A loss's value and, when it is finite, its backward pass (the loop
/// stops on a loss that is not).
pub fn value_and_grads(loss: &Tensor) -> Result<(f32, Option<GradStore>)> {
    let value = loss
        .to_scalar::<f32>()
        .map_err(ModelError::tensor("loss"))?;
    if !value.is_finite() {
        return Ok((value, None));
    }
    let grads = loss.backward().map_err(ModelError::tensor("backward"))?;
    Ok((value, Some(grads)))
}

/// The variables of `vm` with their names, sorted by name.
pub fn named_vars(vm: &VarMap) -> Vec<(String, candle_core::Var)> {
    let mut vars: Vec<(String, candle_core::Var)> = vm
        .data()
        .lock()
        .expect("lock")
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    vars
}

/// A batch's loss value and its gradient as parts whose sum it is.
pub struct Gradients {
    pub loss: f32,
    pub parts: Vec<GradStore>,
}

/// What the loop reports to its caller (for progress bars).
pub enum Event<'a, V> {
    Loaded {
        train: usize,
        val: usize,
        steps: u64,
        /// [`Step::notes`]: what loading left out, for the user.
        notes: Vec<String>,
    },
    Step {
        step: u64,
        loss: f32,
    },
    Epoch(&'a EpochMetrics<V>),
}

/// Where and how long to train.
pub struct Run<'a> {
    /// The run folder (claimed for as long as training lasts).
    pub out: &'a Path,
    /// The resolved config written as `config.json`.
    pub config: &'a Value,
    /// Continue after the last finished epoch.
    pub resume: bool,
    /// End this invocation after that many epochs (the schedule still spans
    /// all of them).
    pub stop_after: Option<usize>,
    /// Seed of the per-epoch shuffle streams.
    pub shuffle_seed: u64,
}

/// Trains the variables of `vm` into `run.out`. `prepare` builds the step
/// (loads samples) once the run folder is claimed and the weights of a
/// resumed run are loaded. Returns the last epoch's metrics (`None` when
/// no epoch was left to run).
pub fn fit<S: Step>(
    vm: &mut VarMap,
    optim: &OptimConfig,
    run: &Run,
    prepare: impl FnOnce() -> Result<S>,
    report: &mut dyn FnMut(Event<S::Val>),
) -> Result<Option<EpochMetrics<S::Val>>> {
    let mut opt = AdamW::new(named_vars(vm), optim.weight_decay);
    let batch_size = optim.batch_size.unwrap_or(1);
    let ck = Checkpoint::open(run.out)?;
    let first_epoch = ck.start(run.config, run.resume, vm, &mut opt)?;
    let mut step = prepare()?;
    let n = step.samples();
    let per_epoch = n.div_ceil(batch_size) as u64;
    let total = per_epoch * optim.epochs as u64;
    report(Event::Loaded {
        train: n,
        val: step.val_items(),
        steps: total,
        notes: step.notes(),
    });
    let mut last = None;
    let last_epoch = run
        .stop_after
        .map_or(optim.epochs, |k| (first_epoch + k).min(optim.epochs));
    for epoch in first_epoch..last_epoch {
        let t0 = std::time::Instant::now();
        // An order (and whatever the step draws) per epoch: a resumed run
        // replays it exactly.
        let mut rng = Rng::derive(run.shuffle_seed, epoch as u64);
        let order = step.order(&mut rng);
        let batches: Vec<&[usize]> = order.chunks(batch_size).collect();
        let (mut sum, mut steps) = (0f64, 0u64);
        prefetch(step.loader(), epoch, &batches, |bi, loaded| {
            let batch = batches[bi];
            let Some(g) = step.loss_and_grads(batch, loaded, &mut rng, opt.step)? else {
                return Ok(());
            };
            let lv = g.loss;
            if !lv.is_finite() {
                return Err(ModelError::Diverged {
                    epoch,
                    at: step.describe(bi, batch),
                    loss: lv,
                });
            }
            let lr = learning_rate(optim.lr, opt.step, optim.warmup_steps, total);
            opt.step_parts(&g.parts, lr, optim.clip)
                .map_err(ModelError::tensor("optimiser"))?;
            sum += lv as f64;
            steps += 1;
            report(Event::Step {
                step: opt.step,
                loss: lv,
            });
            Ok(())
        })?;
        let train_seconds = t0.elapsed().as_secs_f64();
        let val = step.validate()?;
        let m = EpochMetrics {
            epoch,
            step: opt.step,
            loss: sum / steps.max(1) as f64,
            val,
            train_seconds,
            seconds: t0.elapsed().as_secs_f64(),
        };
        ck.save(epoch, vm, &opt, &m)?;
        report(Event::Epoch(&m));
        last = Some(m);
    }
    Ok(last)
}
