//! Stage 2 of PSG4DFormer: the relation model over feature tubes.
//!
//! Per video the tracker's tubes become an `N × T` grid of per-frame
//! object tokens (query embedding, category, box, 3D centroid); a spatial
//! transformer encoder attends across the objects present at each frame,
//! a temporal one along each object's tube (`spatial_temporal`); ordered
//! pairs that co-occur are scored and a light classifier gives multi-label
//! per-frame predicate logits (`heads`). Training pairs come from volume-IoU
//! association of predicted and ground-truth tubes (`targets`); both
//! training and inference build their input tensors with `tokens`, and
//! inference turns per-frame probabilities into spans and ranked triplets
//! (`infer`). [`load_rel`] reads a trained model without the trainer.
//! `/t` drops the temporal encoder; the 3DSGG baseline is `sgg3d`.
//! Training samples are built and cached by `samples`.

pub mod heads;
pub mod infer;
pub mod samples;
pub mod sgg3d;
pub mod spatial_temporal;
pub mod targets;
pub mod tokens;
pub mod train;

use crate::engine;
use crate::error::{ModelError, Result};
use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::Path;

/// Which relation model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RelVariant {
    /// PSG4DFormer: spatial and temporal encoders.
    Full,
    /// PSG4DFormer/t: the temporal encoder removed.
    NoTemporal,
    /// The 3DSGG baseline (Wald et al. 2020): a graph network per frame.
    Sgg3d,
}

/// The relation model's shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelConfig {
    pub variant: RelVariant,
    /// Width of the stage-1 query embeddings.
    pub embed_dim: usize,
    pub num_classes: usize,
    pub num_predicates: usize,
    pub hidden: usize,
    pub heads: usize,
    pub ffn_dim: usize,
    pub spatial_layers: usize,
    pub temporal_layers: usize,
    /// Message-passing rounds of the 3DSGG baseline.
    pub gnn_rounds: usize,
    /// Objects kept per video (highest tracker score first).
    pub max_objects: usize,
    /// Metres that map to 1 in the geometry features.
    pub depth_scale: f64,
}

impl RelConfig {
    /// The paper's shape (2 + 2 encoder layers) at a CPU-friendly width.
    pub fn new(
        variant: RelVariant,
        embed_dim: usize,
        num_classes: usize,
        num_predicates: usize,
    ) -> Self {
        RelConfig {
            variant,
            embed_dim,
            num_classes,
            num_predicates,
            hidden: 64,
            heads: 4,
            ffn_dim: 128,
            spatial_layers: 2,
            temporal_layers: 2,
            gnn_rounds: 2,
            max_objects: 32,
            depth_scale: 10.0,
        }
    }

    /// Width of one object token before the input projection.
    pub fn input_dim(&self) -> usize {
        self.embed_dim + self.num_classes + tokens::GEOM
    }
}

/// Either relation model behind one interface.
pub enum RelNet {
    Former(spatial_temporal::Psg4dFormerRel),
    Sgg3d(sgg3d::Sgg3d),
}

/// What a relation model gives for a set of pairs.
pub struct RelOutput {
    /// `P` pair logits (`None` for the baseline, which has no pair head).
    pub pair_logits: Option<candle_core::Tensor>,
    /// `P × T × K` per-frame predicate logits.
    pub frame_logits: candle_core::Tensor,
}

impl RelNet {
    /// The device of its variables (its inputs go there).
    pub fn device(&self) -> &Device {
        match self {
            RelNet::Former(m) => m.device(),
            RelNet::Sgg3d(m) => m.device(),
        }
    }

    pub fn new(cfg: &RelConfig, vb: candle_nn::VarBuilder) -> candle_core::Result<Self> {
        Ok(match cfg.variant {
            RelVariant::Sgg3d => RelNet::Sgg3d(sgg3d::Sgg3d::new(cfg, vb)?),
            _ => RelNet::Former(spatial_temporal::Psg4dFormerRel::new(cfg, vb)?),
        })
    }

    /// `x: N×T×D` tokens, `present: N×T` (0/1), `pairs` (subject, object)
    /// indices, `pair_geom: P×T×G`.
    pub fn forward(
        &self,
        x: &candle_core::Tensor,
        present: &candle_core::Tensor,
        pairs: &[(usize, usize)],
        pair_geom: &candle_core::Tensor,
    ) -> candle_core::Result<RelOutput> {
        match self {
            RelNet::Former(m) => m.forward(x, present, pairs, pair_geom),
            RelNet::Sgg3d(m) => m.forward(x, present, pairs, pair_geom),
        }
    }
}

/// Builds a relation model and its variables (seeded).
pub fn build(cfg: &RelConfig, seed: u64, dev: &Device) -> Result<(RelNet, VarMap)> {
    let vm = VarMap::new();
    let net = RelNet::new(cfg, VarBuilder::from_varmap(&vm, DType::F32, dev))
        .map_err(ModelError::tensor("building the relation model"))?;
    crate::init::seeded_init(&vm, seed).map_err(ModelError::tensor("initialising"))?;
    Ok((net, vm))
}

/// A relation model from a run or model folder (`config.json` with
/// "model", `model.safetensors`), for inference: the weights are plain
/// tensors, not trainable variables, so no autograd graph is built and the
/// CPU's fused attention and linear kernels run (with variables, the
/// encoders fell back to candle's ops, whose `B×heads×T×T` score tensors
/// took most of a 30 s window's memory).
pub fn load_rel(dir: &Path, dev: &Device) -> Result<(RelNet, RelConfig, Value)> {
    let run = engine::RunFolder::expect(dir, engine::RunKind::Rel)?;
    let cfg: RelConfig = run.section("model")?;
    let wp = run.weights();
    engine::check_safetensors(&wp)?;
    let bytes = std::fs::read(&wp).map_err(ModelError::io(&wp))?;
    let vb = VarBuilder::from_buffered_safetensors(bytes, DType::F32, dev)
        .map_err(ModelError::tensor(wp.display().to_string()))?;
    let net = RelNet::new(&cfg, vb)
        .map_err(|e| ModelError::invalid(&wp, format!("weights do not match config.json ({e})")))?;
    Ok((net, cfg, run.config))
}
