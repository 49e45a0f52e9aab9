//! The spatial and temporal transformer encoders of PSG4DFormer's relation
//! model. Tokens are `N × T` (objects × frames). The spatial encoder runs
//! per frame across the objects present at that frame; the temporal
//! encoder runs per object along its tube with a sine frame encoding.
//! Absent tokens are masked out as keys in both.

use super::heads::{PairHead, PredicateHead};
use super::{RelConfig, RelOutput, RelVariant};
use crate::nn::{Attention, LayerNorm, Mlp};
use candle_core::{Module, Result, Tensor, D};
use candle_nn::{Linear, VarBuilder};

/// A pre-norm transformer encoder layer: self-attention then an FFN, each
/// with a residual.
#[derive(Debug, Clone)]
pub struct EncoderLayer {
    norm1: LayerNorm,
    attn: Attention,
    norm2: LayerNorm,
    ffn: Mlp,
}

impl EncoderLayer {
    pub fn new(dim: usize, heads: usize, ffn: usize, vb: VarBuilder) -> Result<Self> {
        Ok(EncoderLayer {
            norm1: LayerNorm::new(dim, vb.pp("norm1"))?,
            attn: Attention::new(dim, heads, vb.pp("self_attn"))?,
            norm2: LayerNorm::new(dim, vb.pp("norm2"))?,
            ffn: Mlp::new(&[dim, ffn, dim], vb.pp("ffn"))?,
        })
    }

    /// `x: B×L×d`, `pos`: added to queries and keys (broadcastable to `x`),
    /// `key_mask: B×L` with 1 for real tokens.
    pub fn forward(&self, x: &Tensor, pos: Option<&Tensor>, key_mask: &Tensor) -> Result<Tensor> {
        let (b, l, _) = x.dims3()?;
        let add = ((key_mask - 1.0)? * 1e9)?.reshape((b, 1, 1, l))?;
        let h = self.norm1.forward(x)?;
        let qk = match pos {
            Some(p) => h.broadcast_add(p)?,
            None => h.clone(),
        };
        let x = (x + self.attn.forward(&qk, &qk, &h, Some(&add))?)?;
        let y = self.ffn.forward(&self.norm2.forward(&x)?)?;
        x + y
    }
}

/// A 1-D sine encoding of frame indices, `T × dim`.
pub fn frame_position(t_n: usize, dim: usize, dev: &candle_core::Device) -> Result<Tensor> {
    let mut v = vec![0f32; t_n * dim];
    for t in 0..t_n {
        for i in 0..dim / 2 {
            let f = (t as f32) / 10000f32.powf(2.0 * i as f32 / dim as f32);
            v[t * dim + 2 * i] = f.sin();
            v[t * dim + 2 * i + 1] = f.cos();
        }
    }
    Tensor::from_vec(v, (t_n, dim), dev)
}

/// PSG4DFormer's relation model (`/t` when `temporal` is empty).
pub struct Psg4dFormerRel {
    input: Linear,
    input_norm: LayerNorm,
    spatial: Vec<EncoderLayer>,
    temporal: Vec<EncoderLayer>,
    geom_embed: Mlp,
    pair: PairHead,
    predicate: PredicateHead,
    hidden: usize,
}

impl Psg4dFormerRel {
    /// The device of its variables.
    pub fn device(&self) -> &candle_core::Device {
        self.input.weight().device()
    }

    pub fn new(cfg: &RelConfig, vb: VarBuilder) -> Result<Self> {
        let d = cfg.hidden;
        let layers = |n: usize, name: &str| {
            (0..n)
                .map(|i| {
                    EncoderLayer::new(
                        d,
                        cfg.heads,
                        cfg.ffn_dim,
                        vb.pp(format!("{name}.layers.{i}")),
                    )
                })
                .collect::<Result<Vec<_>>>()
        };
        let temporal = if cfg.variant == RelVariant::NoTemporal {
            Vec::new()
        } else {
            layers(cfg.temporal_layers, "temporal_encoder")?
        };
        Ok(Psg4dFormerRel {
            input: candle_nn::linear(cfg.input_dim(), d, vb.pp("input_proj"))?,
            input_norm: LayerNorm::new(d, vb.pp("input_norm"))?,
            spatial: layers(cfg.spatial_layers, "spatial_encoder")?,
            temporal,
            geom_embed: Mlp::new(
                &[super::tokens::PAIR_GEOM, d, d],
                vb.pp("pair_geometry_embed"),
            )?,
            pair: PairHead::new(cfg, vb.pp("pair_head"))?,
            predicate: PredicateHead::new(cfg, vb.pp("predicate_head"))?,
            hidden: d,
        })
    }

    /// Encoded tokens `N×T×d`.
    pub fn encode(&self, x: &Tensor, present: &Tensor) -> Result<Tensor> {
        let (_, t_n, _) = x.dims3()?;
        let mut h = self.input_norm.forward(&self.input.forward(x)?)?;
        // Spatial: frames are the batch, objects the sequence.
        let mut s = h.transpose(0, 1)?.contiguous()?;
        let pt = present.t()?.contiguous()?;
        for l in &self.spatial {
            s = l.forward(&s, None, &pt)?;
        }
        h = s.transpose(0, 1)?.contiguous()?;
        if !self.temporal.is_empty() {
            let pos = frame_position(t_n, self.hidden, x.device())?.unsqueeze(0)?;
            for l in &self.temporal {
                h = l.forward(&h, Some(&pos), present)?;
            }
        }
        Ok(h)
    }

    pub fn forward(
        &self,
        x: &Tensor,
        present: &Tensor,
        pairs: &[(usize, usize)],
        pair_geom: &Tensor,
    ) -> Result<RelOutput> {
        let h = self.encode(x, present)?;
        self.heads(&h, pairs, pair_geom)
    }

    /// The pair and predicate heads on encoded tokens `h: N×T×d` for
    /// `pairs` and their geometry `P×T×G`. Each pair is scored on its own,
    /// so the pairs can be taken in batches (inference does).
    pub fn heads(
        &self,
        h: &Tensor,
        pairs: &[(usize, usize)],
        pair_geom: &Tensor,
    ) -> Result<RelOutput> {
        let co = pair_geom.narrow(D::Minus1, super::tokens::PAIR_GEOM - 1, 1)?;
        let g = self.geom_embed.forward(pair_geom)?.broadcast_mul(&co)?;
        let f = pair_features(h, pairs, &g)?;
        Ok(RelOutput {
            pair_logits: Some(self.pair.forward(&f, &co)?),
            frame_logits: self.predicate.forward(&f)?,
        })
    }
}

/// `[h_subject, h_object, embedded pair geometry]` per pair and frame: `P×T×3d`.
pub fn pair_features(h: &Tensor, pairs: &[(usize, usize)], pair_geom: &Tensor) -> Result<Tensor> {
    let dev = h.device();
    let s: Vec<u32> = pairs.iter().map(|p| p.0 as u32).collect();
    let o: Vec<u32> = pairs.iter().map(|p| p.1 as u32).collect();
    let hs = h.index_select(&Tensor::new(s.as_slice(), dev)?, 0)?;
    let ho = h.index_select(&Tensor::new(o.as_slice(), dev)?, 0)?;
    Tensor::cat(&[&hs, &ho, pair_geom], D::Minus1)
}
