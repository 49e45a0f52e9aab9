//! Layers on a sparse tensor's feature matrix: sparse convolution with
//! PyTorch's default initialisation, batch norm over the active sites, and
//! the sub-manifold / strided / inverse variants a sparse U-Net is built
//! from.

use super::conv::sparse_conv;
use super::coords::Rulebook;
use crate::kernels::norm::BatchNorm2d;
use candle_core::{Result, Tensor};
use std::sync::Arc;

/// A sparse convolution's variables: `weight` (`volume × cin × cout`) and
/// an optional `bias` (`cout`).
#[derive(Debug, Clone)]
pub struct SparseConv3d {
    weight: Tensor,
    bias: Option<Tensor>,
}

impl SparseConv3d {
    /// Variables from `vb`, initialised as PyTorch initialises a
    /// convolution: U(±1/√fan_in), `fan_in = volume · cin`, for the weight
    /// and the bias alike.
    pub fn new(
        cin: usize,
        cout: usize,
        volume: usize,
        bias: bool,
        vb: candle_nn::VarBuilder,
    ) -> Result<Self> {
        let b = 1.0 / ((volume * cin) as f64).sqrt();
        let init = candle_nn::Init::Uniform { lo: -b, up: b };
        let weight = vb.get_with_hints((volume, cin, cout), "weight", init)?;
        let bias = if bias {
            Some(vb.get_with_hints(cout, "bias", init)?)
        } else {
            None
        };
        Ok(SparseConv3d { weight, bias })
    }

    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    /// `x` (`n_in × cin`) → `n_out × cout` under `rules`.
    pub fn forward(&self, x: &Tensor, rules: &Arc<Rulebook>) -> Result<Tensor> {
        let y = sparse_conv(x, &self.weight, rules)?;
        match &self.bias {
            Some(b) => y.broadcast_add(b),
            None => Ok(y),
        }
    }
}

/// Batch norm over the active sites of a feature matrix (`n × c`), with
/// PyTorch's `BatchNorm1d` names and semantics; it runs on our batch-norm
/// kernel, which sees the matrix as `n × c × 1 × 1`.
#[derive(Debug, Clone)]
pub struct SparseBatchNorm(BatchNorm2d);

impl SparseBatchNorm {
    pub fn new(c: usize, vb: candle_nn::VarBuilder) -> Result<Self> {
        Ok(SparseBatchNorm(BatchNorm2d::new(c, vb)?))
    }

    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let (n, c) = x.dims2()?;
        self.0
            .forward_t(&x.reshape((n, c, 1, 1))?, train)?
            .reshape((n, c))
    }
}

/// Convolution, batch norm, ReLU: the unit of the U-Net.
#[derive(Debug, Clone)]
pub struct ConvBnRelu {
    conv: SparseConv3d,
    bn: SparseBatchNorm,
}

impl ConvBnRelu {
    /// A bias-free convolution (batch norm follows) named `conv`, and `bn`.
    pub fn new(cin: usize, cout: usize, volume: usize, vb: candle_nn::VarBuilder) -> Result<Self> {
        Ok(ConvBnRelu {
            conv: SparseConv3d::new(cin, cout, volume, false, vb.pp("conv"))?,
            bn: SparseBatchNorm::new(cout, vb.pp("bn"))?,
        })
    }

    pub fn forward_t(&self, x: &Tensor, rules: &Arc<Rulebook>, train: bool) -> Result<Tensor> {
        self.bn
            .forward_t(&self.conv.forward(x, rules)?, train)?
            .relu()
    }
}
