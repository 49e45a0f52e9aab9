//! Pixel decoders. Both return the three coarse scales (1/32, 1/16, 1/8)
//! for the transformer decoder and per-pixel embeddings at 1/4.
//!
//! - [`FpnDecoder`], the light option for CPU: lateral 1×1 convolutions of
//!   the fused backbone maps, a top-down path with nearest 2× upsampling,
//!   3×3 output convolutions.
//! - [`MsDeformDecoder`], the paper's: a multi-scale deformable-attention
//!   encoder over the 1/8–1/32 maps, then one FPN step to 1/4.

use super::ms_deform_attn::{reference_points, MsDeformAttn};
use crate::kernels::Conv2d;
use crate::nn::{conv, sine_position, LayerNorm, Mlp};
use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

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
        outs[3] = self.output[3].forward_then(&top, None, true)?;
        for i in (0..3).rev() {
            // lateral(feats[i]) + the 2× upsampled path (cropped to it).
            let (h, w) = (feats[i].dim(2)?, feats[i].dim(3)?);
            let up = crate::kernels::resize::nearest_2x(&top, h, w)?;
            top = self.lateral[i].forward_then(&feats[i], Some(&up), false)?;
            outs[i] = self.output[i].forward_then(&top, None, true)?;
        }
        let mask = self.mask_features.forward(&outs[0])?;
        Ok((
            vec![outs[3].clone(), outs[2].clone(), outs[1].clone()],
            mask,
        ))
    }
}

/// One deformable encoder layer: deformable self-attention over the
/// tokens of all levels, then an FFN; post-norm, as Deformable DETR.
#[derive(Debug, Clone)]
struct DeformEncoderLayer {
    attn: MsDeformAttn,
    norm1: LayerNorm,
    ffn: Mlp,
    norm2: LayerNorm,
}

/// Mask2Former's `MSDeformAttnPixelDecoder`: the 1/8, 1/16 and 1/32 maps
/// projected to `dim` (1×1 convolution and group norm), a level embedding
/// and sine positions added, `layers` deformable encoder layers over all
/// their tokens together, then an FPN step to 1/4 (lateral 1×1 of the 1/4
/// backbone map plus the upsampled 1/8 output, a 3×3 convolution) and the
/// 1×1 mask-feature projection.
#[derive(Debug, Clone)]
pub struct MsDeformDecoder {
    input_proj: Vec<(Conv2d, candle_nn::GroupNorm)>,
    level_embed: Tensor,
    layers: Vec<DeformEncoderLayer>,
    lateral: Conv2d,
    output: Conv2d,
    mask_features: Conv2d,
    dim: usize,
}

impl MsDeformDecoder {
    /// `channels`: of the 1/4, 1/8, 1/16, 1/32 inputs.
    pub fn new(
        channels: [usize; 4],
        dim: usize,
        heads: usize,
        ffn: usize,
        layers: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let groups = (1..=32).rev().find(|g| dim.is_multiple_of(*g)).unwrap_or(1);
        // Levels in the reference's order: 1/32, 1/16, 1/8.
        let input_proj = [3, 2, 1]
            .iter()
            .enumerate()
            .map(|(l, &s)| {
                Ok((
                    conv(channels[s], dim, 1, vb.pp(format!("input_proj.{l}.0")))?,
                    candle_nn::group_norm(groups, dim, 1e-5, vb.pp(format!("input_proj.{l}.1")))?,
                ))
            })
            .collect::<Result<_>>()?;
        let layers = (0..layers)
            .map(|i| {
                let vb = vb.pp(format!("transformer.encoder.layers.{i}"));
                Ok(DeformEncoderLayer {
                    attn: MsDeformAttn::new(dim, heads, 3, 4, vb.pp("self_attn"))?,
                    norm1: LayerNorm::new(dim, vb.pp("norm1"))?,
                    ffn: Mlp::new(&[dim, ffn, dim], vb.pp("ffn"))?,
                    norm2: LayerNorm::new(dim, vb.pp("norm2"))?,
                })
            })
            .collect::<Result<_>>()?;
        Ok(MsDeformDecoder {
            input_proj,
            level_embed: vb.get_with_hints(
                (3, dim),
                "transformer.level_embed",
                candle_nn::Init::Randn {
                    mean: 0.0,
                    stdev: 1.0,
                },
            )?,
            layers,
            lateral: conv(channels[0], dim, 1, vb.pp("adapter_1"))?,
            output: conv(dim, dim, 3, vb.pp("layer_1"))?,
            mask_features: conv(dim, dim, 1, vb.pp("mask_features"))?,
            dim,
        })
    }

    /// `feats`: [1/4, 1/8, 1/16, 1/32]. Returns `([1/32, 1/16, 1/8], mask_features at 1/4)`.
    pub fn forward(&self, feats: &[Tensor; 4]) -> Result<(Vec<Tensor>, Tensor)> {
        let dev = feats[0].device();
        let b = feats[0].dim(0)?;
        let d = self.dim;
        let mut shapes = Vec::new();
        let (mut src, mut pos) = (Vec::new(), Vec::new());
        for (l, &s) in [3usize, 2, 1].iter().enumerate() {
            let (c, g) = &self.input_proj[l];
            let x = g.forward(&c.forward(&feats[s])?)?;
            let (h, w) = (x.dim(2)?, x.dim(3)?);
            shapes.push((h, w));
            src.push(x.flatten_from(2)?.transpose(1, 2)?); // B×HW×D
            let p =
                sine_position(h, w, d, dev)?.broadcast_add(&self.level_embed.narrow(0, l, 1)?)?;
            pos.push(p.unsqueeze(0)?.broadcast_as((b, h * w, d))?);
        }
        let mut x = Tensor::cat(&src, 1)?.contiguous()?;
        let pos = Tensor::cat(&pos, 1)?.contiguous()?;
        let reference = reference_points(&shapes, dev)?
            .unsqueeze(0)?
            .broadcast_as((b, x.dim(1)?, 2))?
            .contiguous()?;
        for layer in &self.layers {
            let q = (&x + &pos)?;
            let a = layer.attn.forward(&q, &reference, &x, &shapes)?;
            x = layer.norm1.forward(&(x + a)?)?;
            let f = layer.ffn.forward(&x)?;
            x = layer.norm2.forward(&(x + f)?)?;
        }
        // Back to maps, 1/32, 1/16, 1/8.
        let mut maps = Vec::new();
        let mut start = 0;
        for &(h, w) in &shapes {
            maps.push(
                x.narrow(1, start, h * w)?
                    .transpose(1, 2)?
                    .reshape((b, d, h, w))?,
            );
            start += h * w;
        }
        let lat = self.lateral.forward(&feats[0])?;
        let (h4, w4) = (lat.dim(2)?, lat.dim(3)?);
        let up = maps[2].upsample_nearest2d(h4, w4)?;
        let y = self.output.forward(&(lat + up)?)?.relu()?;
        let mask = self.mask_features.forward(&y)?;
        Ok((maps, mask))
    }
}
