//! Mask2Former's transformer decoder: N learnable queries; per layer a
//! masked cross-attention to one scale (round-robin 1/32, 1/16, 1/8; the
//! mask is the previous prediction, thresholded at 0.5), self-attention and
//! an FFN, post-norm; a class head (+1 no-object) and mask embeddings dotted
//! with the 1/4-scale per-pixel embeddings after every layer (deep
//! supervision).

use crate::nn::{sine_position, Attention, LayerNorm, Mlp};
use candle_core::{Module, Result, Tensor};
use candle_nn::{Linear, VarBuilder};

#[derive(Debug, Clone)]
struct Layer {
    cross: Attention,
    self_att: Attention,
    ffn: Mlp,
    norms: [LayerNorm; 3],
}

/// Class logits `B×Q×(K+1)` and mask logits `B×Q×H4×W4` of one layer.
pub type Prediction = (Tensor, Tensor);

#[derive(Debug, Clone)]
pub struct TransformerDecoder {
    query_feat: Tensor,
    query_pos: Tensor,
    level_embed: Tensor,
    layers: Vec<Layer>,
    norm: LayerNorm,
    class_head: Linear,
    mask_embed: Mlp,
    dim: usize,
}

impl TransformerDecoder {
    pub fn new(
        dim: usize,
        heads: usize,
        ffn: usize,
        layers: usize,
        queries: usize,
        classes: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let init = candle_nn::Init::Randn {
            mean: 0.0,
            stdev: 1.0,
        };
        Ok(TransformerDecoder {
            query_feat: vb.get_with_hints((queries, dim), "query_feat.weight", init)?,
            query_pos: vb.get_with_hints((queries, dim), "query_embed.weight", init)?,
            level_embed: vb.get_with_hints((3, dim), "level_embed.weight", init)?,
            layers: (0..layers)
                .map(|i| {
                    let v = vb.pp(format!("layers.{i}"));
                    Ok(Layer {
                        cross: Attention::new(dim, heads, v.pp("cross_attn"))?,
                        self_att: Attention::new(dim, heads, v.pp("self_attn"))?,
                        ffn: Mlp::new(&[dim, ffn, dim], v.pp("ffn"))?,
                        norms: [
                            LayerNorm::new(dim, v.pp("norm1"))?,
                            LayerNorm::new(dim, v.pp("norm2"))?,
                            LayerNorm::new(dim, v.pp("norm3"))?,
                        ],
                    })
                })
                .collect::<Result<_>>()?,
            norm: LayerNorm::new(dim, vb.pp("decoder_norm"))?,
            class_head: candle_nn::linear(dim, classes + 1, vb.pp("class_embed"))?,
            mask_embed: Mlp::new(&[dim, dim, dim, dim], vb.pp("mask_embed"))?,
            dim,
        })
    }

    fn predict(&self, q: &Tensor, mask_feat: &Tensor) -> Result<Prediction> {
        let o = self.norm.forward(q)?;
        let class = crate::kernels::attention::linear(&self.class_head, &o, false)?;
        let emb = self.mask_embed.forward(&o)?;
        let (b, c, h, w) = mask_feat.dims4()?;
        let masks =
            emb.matmul(&mask_feat.reshape((b, c, h * w))?)?
                .reshape((b, emb.dim(1)?, h, w))?;
        Ok((class, masks))
    }

    /// Decoder layer `i`: masked cross-attention to `src` (with positions
    /// `pos` and additive mask `mask`, `B×1×Q×S`), self-attention, FFN, each
    /// followed by a residual and a layer norm.
    pub fn layer_forward(
        &self,
        i: usize,
        q: &Tensor,
        qpos: &Tensor,
        src: &Tensor,
        pos: &Tensor,
        mask: &Tensor,
    ) -> Result<Tensor> {
        let l = &self.layers[i];
        let a = l
            .cross
            .forward(&(q + qpos)?, &(src + pos)?, src, Some(mask))?;
        let q = l.norms[0].forward(&(q + a)?)?;
        let qp = (&q + qpos)?;
        let a = l.self_att.forward(&qp, &qp, &q, None)?;
        let q = l.norms[1].forward(&(q + a)?)?;
        let f = l.ffn.forward(&q)?;
        l.norms[2].forward(&(q + f)?)
    }

    /// `scales`: the three coarse maps `B×D×h×w`; `mask_feat`: `B×D×H4×W4`
    /// of an input padded to `4·H4×4·W4` whose image is `image` (height,
    /// width). Returns every layer's prediction (the initial one first, at
    /// the padded size) and the final query embeddings `B×Q×D`.
    pub fn forward(
        &self,
        scales: &[Tensor],
        mask_feat: &Tensor,
        image: [usize; 2],
    ) -> Result<(Vec<Prediction>, Tensor)> {
        let (ph, pw) = (4 * mask_feat.dim(2)?, 4 * mask_feat.dim(3)?);
        let b = mask_feat.dim(0)?;
        let qn = self.query_feat.dim(0)?;
        let mut q = self
            .query_feat
            .unsqueeze(0)?
            .broadcast_as((b, qn, self.dim))?
            .contiguous()?;
        let qpos = self
            .query_pos
            .unsqueeze(0)?
            .broadcast_as((b, qn, self.dim))?
            .contiguous()?;
        let srcs: Vec<(Tensor, Tensor, usize, usize, Option<Tensor>)> = scales
            .iter()
            .enumerate()
            .map(|(lvl, s)| {
                let (_, d, h, w) = s.dims4()?;
                // The level embedding added in the map's own (contiguous)
                // layout, then transposed to tokens: the same values as
                // adding it to the tokens, without candle's strided path.
                let flat = s
                    .broadcast_add(&self.level_embed.get(lvl)?.reshape((1, d, 1, 1))?)?
                    .reshape((b, d, h * w))?
                    .transpose(1, 2)?
                    .contiguous()?;
                let pos = sine_position(h, w, d, s.device())?
                    .unsqueeze(0)?
                    .broadcast_as((b, h * w, d))?
                    .contiguous()?;
                // Cells whose top-left pixel lies in the image.
                let valid = if image == [ph, pw] {
                    None
                } else {
                    let (sy, sx) = (ph / h, pw / w);
                    let v: Vec<f32> = (0..h * w)
                        .map(|i| ((i / w) * sy < image[0] && (i % w) * sx < image[1]) as u8 as f32)
                        .collect();
                    Some(Tensor::from_vec(v, (1, 1, h * w), s.device())?)
                };
                Ok((flat, pos, h, w, valid))
            })
            .collect::<Result<_>>()?;
        let mut preds = vec![self.predict(&q, mask_feat)?];
        for i in 0..self.layers.len() {
            let (src, pos, h, w, valid) = &srcs[i % srcs.len()];
            let am = crate::kernels::attention::attention_mask(
                &preds.last().expect("initial").1,
                *h,
                *w,
                valid.as_ref(),
            )?;
            q = self.layer_forward(i, &q, &qpos, src, pos, &am)?;
            preds.push(self.predict(&q, mask_feat)?);
        }
        let out = self.norm.forward(&q)?;
        Ok((preds, out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    /// Padding cells get −1e4 always; a query whose mask misses every
    /// image cell attends to all image cells, never to padding.
    /// The one-pass mask equals the one from candle's ops, value for
    /// value: random logits (many near zero), a query that keeps nothing,
    /// with and without padding cells, at each level's pooling.
    #[test]
    fn the_pooled_mask_kernel_equals_the_ops() {
        let dev = Device::Cpu;
        let mut m = Tensor::randn(0f32, 1.0, (2, 5, 16, 20), &dev).unwrap();
        // Query 3 of image 1: negative everywhere.
        let neg = Tensor::full(-1f32, (1, 1, 16, 20), &dev).unwrap();
        m = m.slice_assign(&[1..2, 3..4, 0..16, 0..20], &neg).unwrap();
        for (h, w) in [(2, 2), (4, 5), (8, 10), (16, 20)] {
            let flags: Vec<f32> = (0..h * w).map(|i| ((i % w) + 1 < w) as u8 as f32).collect();
            let valid = Tensor::from_vec(flags, (1, 1, h * w), &dev).unwrap();
            for v in [None, Some(&valid)] {
                let fast = crate::kernels::attention::attention_mask(&m, h, w, v).unwrap();
                let ops = crate::kernels::attention::attention_mask_candle(&m, h, w, v).unwrap();
                assert_eq!(fast.dims(), ops.dims());
                let a: Vec<f32> = fast.flatten_all().unwrap().to_vec1().unwrap();
                let b: Vec<f32> = ops.flatten_all().unwrap().to_vec1().unwrap();
                assert_eq!(a, b, "{h}×{w}, valid {}", v.is_some());
            }
        }
    }

    #[test]
    fn attention_masks_keep_padding_out() {
        let dev = Device::Cpu;
        // One image, two queries, a 2×2 level; masks at 4×4 (2×2 pooling).
        let m = Tensor::new(
            &[[
                [
                    [1f32, 1., -1., -1.],
                    [1., 1., -1., -1.],
                    [-1., -1., 1., 1.],
                    [-1., -1., 1., 1.],
                ],
                [[-1f32; 4], [-1.; 4], [-1.; 4], [-1.; 4]],
            ]],
            &dev,
        )
        .unwrap();
        // The right column of cells is padding.
        let valid = Tensor::new(&[[[1f32, 0., 1., 0.]]], &dev).unwrap();
        let am = crate::kernels::attention::attention_mask(&m, 2, 2, Some(&valid)).unwrap();
        let v: Vec<f32> = am.flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(v, vec![0., -1e4, -1e4, -1e4, 0., -1e4, 0., -1e4]);
        let plain = crate::kernels::attention::attention_mask(&m, 2, 2, None).unwrap();
        let v: Vec<f32> = plain.flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(v, vec![0., -1e4, -1e4, 0., 0., 0., 0., 0.]);
    }
}
