//! The relation model's heads, on `[h_subject, h_object, embedded relative
//! geometry]` per frame: a pair score from those features pooled over the
//! frames where both objects are present, and a light fully-connected
//! frame-level predicate classifier (multi-label).

use super::RelConfig;
use crate::nn::Mlp;
use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

/// Scores a pair: masked mean over frames, then an MLP to one logit.
pub struct PairHead {
    mlp: Mlp,
}

impl PairHead {
    pub fn new(cfg: &RelConfig, vb: VarBuilder) -> Result<Self> {
        let d = 3 * cfg.hidden;
        Ok(PairHead {
            mlp: Mlp::new(&[d, cfg.hidden, 1], vb.pp("mlp"))?,
        })
    }

    /// `f: P×T×F`, `co: P×T×1` (1 where both are present) → `P` logits.
    pub fn forward(&self, f: &Tensor, co: &Tensor) -> Result<Tensor> {
        let sum = f.broadcast_mul(co)?.sum(1)?;
        let n = (co.sum(1)? + 1e-6)?;
        self.mlp.forward(&sum.broadcast_div(&n)?)?.squeeze(1)
    }
}

/// Per-frame predicate logits `P×T×K` from the pair's frame features.
pub struct PredicateHead {
    mlp: Mlp,
}

impl PredicateHead {
    pub fn new(cfg: &RelConfig, vb: VarBuilder) -> Result<Self> {
        let d = 3 * cfg.hidden;
        Ok(PredicateHead {
            mlp: Mlp::new(&[d, cfg.hidden, cfg.num_predicates], vb.pp("mlp"))?,
        })
    }

    pub fn forward(&self, f: &Tensor) -> Result<Tensor> {
        self.mlp.forward(f)
    }
}
