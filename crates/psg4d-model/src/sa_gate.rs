//! SA-Gate (Chen et al., ECCV 2020): separation-and-aggregation fusion of
//! an RGB and a depth feature map.
//!
//! - Feature separation: the global context of both modalities (average
//!   pooled, concatenated) gives, through a small MLP, a channel gate for
//!   each modality; each branch is recalibrated by the *other* modality
//!   passed through its gate: `r' = r + a_d ⊙ d`, `d' = d + a_r ⊙ r`.
//! - Feature aggregation: a 1×1 convolution over `[r', d']` gives two
//!   per-pixel logits, soft-maxed into gates: `f = g_r ⊙ r' + g_d ⊙ d'`.
//! - The fused map goes to the head and back into both branches:
//!   `r_next = (r + f) / 2`, `d_next = (d + f) / 2`.

use crate::nn::Mlp;
use candle_core::{Module, Result, Tensor, D};
use candle_nn::{Conv2d, VarBuilder};

#[derive(Debug, Clone)]
pub struct SaGate {
    fc_rgb: Mlp,
    fc_depth: Mlp,
    gate: Conv2d,
}

impl SaGate {
    pub fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        let hidden = (c / 4).max(4);
        Ok(SaGate {
            fc_rgb: Mlp::new(&[2 * c, hidden, c], vb.pp("fsp_rgb"))?,
            fc_depth: Mlp::new(&[2 * c, hidden, c], vb.pp("fsp_depth"))?,
            gate: crate::nn::conv(2 * c, 2, 1, vb.pp("gate"))?,
        })
    }

    /// Returns `(rgb_next, depth_next, fused)`.
    pub fn forward(&self, r: &Tensor, d: &Tensor) -> Result<(Tensor, Tensor, Tensor)> {
        let ctx = Tensor::cat(
            &[
                r.mean_keepdim(D::Minus1)?.mean_keepdim(D::Minus2)?,
                d.mean_keepdim(D::Minus1)?.mean_keepdim(D::Minus2)?,
            ],
            1,
        )?;
        let ctx = ctx.flatten_from(1)?; // B × 2C
        let a_r = candle_nn::ops::sigmoid(&self.fc_rgb.forward(&ctx)?)?
            .unsqueeze(2)?
            .unsqueeze(3)?;
        let a_d = candle_nn::ops::sigmoid(&self.fc_depth.forward(&ctx)?)?
            .unsqueeze(2)?
            .unsqueeze(3)?;
        let r2 = (r + d.broadcast_mul(&a_d)?)?;
        let d2 = (d + r.broadcast_mul(&a_r)?)?;
        let logits = self.gate.forward(&Tensor::cat(&[&r2, &d2], 1)?)?;
        let g = candle_nn::ops::softmax(&logits, 1)?;
        let fused =
            (r2.broadcast_mul(&g.narrow(1, 0, 1)?)? + d2.broadcast_mul(&g.narrow(1, 1, 1)?)?)?;
        let rn = ((r + &fused)? * 0.5)?;
        let dn = ((d + &fused)? * 0.5)?;
        Ok((rn, dn, fused))
    }
}
