//! The optimisation settings every trainer shares ([`OptimConfig`]), the
//! learning-rate schedule, and the optimiser (AdamW, from
//! `psg4d-kernels`, with its in-place CPU update and candle fallback).

pub use psg4d_kernels::optim::AdamW;
use serde::{Deserialize, Serialize};

/// The optimisation settings every trainer has, written flat in a
/// config's "train" section (`"epochs"`, `"lr"`, … beside the trainer's
/// own fields). The relation model takes one video per step and has no
/// `batch_size`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimConfig {
    pub epochs: usize,
    /// Samples per optimiser step (stage 1: frames; the relation model:
    /// unset, one video).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub batch_size: Option<usize>,
    /// Peak learning rate (linear warm-up, then cosine decay).
    pub lr: f64,
    /// AdamW's decoupled weight decay.
    pub weight_decay: f64,
    pub warmup_steps: u64,
    /// Global gradient-norm clip.
    pub clip: f64,
    /// Seed of initialisation, shuffles and draws.
    pub seed: u64,
}

impl OptimConfig {
    /// Refuses settings that cannot train, naming the field: with
    /// `batched`, `batch_size` must be at least 1; without, absent.
    pub fn check(&self, batched: bool) -> crate::error::Result<()> {
        use crate::error::ModelError;
        match (batched, self.batch_size) {
            (true, None) => Err(ModelError::Input(
                "train.batch_size: missing (samples per optimiser step)".into(),
            )),
            (true, Some(0)) => Err(ModelError::Input(
                "train.batch_size: expected at least 1, got 0".into(),
            )),
            (false, Some(n)) => Err(ModelError::Input(format!(
                "train.batch_size: the relation model takes one video per step; remove it (got {n})"
            ))),
            _ => Ok(()),
        }
    }
}

/// Linear warm-up to `base` over `warmup` steps, then cosine decay to 5%.
pub fn learning_rate(base: f64, step: u64, warmup: u64, total: u64) -> f64 {
    if step < warmup {
        return base * (step + 1) as f64 / warmup as f64;
    }
    let p = ((step - warmup) as f64 / (total.saturating_sub(warmup)).max(1) as f64).min(1.0);
    base * (0.05 + 0.95 * 0.5 * (1.0 + (std::f64::consts::PI * p).cos()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warm_up_then_cosine_decay_to_five_percent() {
        assert!((learning_rate(1.0, 0, 10, 100) - 0.1).abs() < 1e-12);
        assert!((learning_rate(1.0, 100, 10, 100) - 0.05).abs() < 1e-12);
    }
}
