//! The light FPN pixel decoder: lateral 1×1 convolutions of the fused
//! backbone maps, a top-down path with nearest 2× upsampling, 3×3 output
//! convolutions; returns the three coarse scales (1/32, 1/16, 1/8) for the
//! transformer decoder and per-pixel embeddings at 1/4.

use crate::nn::conv;
use candle_core::{Module, Result, Tensor};
use candle_nn::{Conv2d, VarBuilder};

#[derive(Debug, Clone)]
pub struct FpnDecoder {
    lateral: Vec<Conv2d>,
    output: Vec<Conv2d>,
    mask_features: Conv2d,
}

impl FpnDecoder {
    /// `channels`: of the 1/4, 1/8, 1/16, 1/32 inputs.
    pub fn new(channels: [usize; 4], dim: usize, vb: VarBuilder) -> Result<Self> {
        let lateral = (0..4)
            .map(|i| conv(channels[i], dim, 1, vb.pp(format!("lateral.{i}"))))
            .collect::<Result<_>>()?;
        let output = (0..4)
            .map(|i| conv(dim, dim, 3, vb.pp(format!("output.{i}"))))
            .collect::<Result<_>>()?;
        Ok(FpnDecoder {
            lateral,
            output,
            mask_features: conv(dim, dim, 1, vb.pp("mask_features"))?,
        })
    }

    /// `feats`: [1/4, 1/8, 1/16, 1/32]. Returns `([1/32, 1/16, 1/8], mask_features at 1/4)`.
    pub fn forward(&self, feats: &[Tensor; 4]) -> Result<(Vec<Tensor>, Tensor)> {
        let mut outs: Vec<Tensor> = vec![Tensor::zeros(1, feats[0].dtype(), feats[0].device())?; 4];
        let mut top = self.lateral[3].forward(&feats[3])?;
        outs[3] = self.output[3].forward(&top)?.relu()?;
        for i in (0..3).rev() {
            let lat = self.lateral[i].forward(&feats[i])?;
            let (h, w) = (lat.dim(2)?, lat.dim(3)?);
            let up = top.upsample_nearest2d(top.dim(2)? * 2, top.dim(3)? * 2)?;
            let up = if (up.dim(2)?, up.dim(3)?) != (h, w) {
                up.narrow(2, 0, h)?.narrow(3, 0, w)?
            } else {
                up
            };
            top = (lat + up)?;
            outs[i] = self.output[i].forward(&top)?.relu()?;
        }
        let mask = self.mask_features.forward(&outs[0])?;
        Ok((
            vec![outs[3].clone(), outs[2].clone(), outs[1].clone()],
            mask,
        ))
    }
}
