//! The point-cloud segmenter, after DKNet (Wu et al., ECCV 2022): a sparse
//! 3-D U-Net over voxels; per site, semantic logits, an offset to its
//! instance's centroid, a centroid heat map and features for the dynamic
//! kernels; per instance candidate, a kernel generated from the
//! candidate's features, which a small mask head applies to every site of
//! its frame together with the site's position relative to the candidate.
//!
//! Simplifications against DKNet (also in `docs/results.md`): one residual-
//! free block of two sub-manifold convolutions per level (DKNet: a deeper
//! U-Net of residual blocks); the mask head is `(F + 3) → H → 1` from one
//! linear kernel generator (DKNet: three dynamic layers, and candidates
//! merged by a learnt aggregation); candidate merging is by mask overlap
//! (`infer.rs`).

use super::config::CloudConfig;
use crate::sparse::{ConvBnRelu, Coord, Sites};
use candle_core::{Device, Result, Tensor, D};
use candle_nn::{linear, Linear, Module, VarBuilder};

/// Scale of relative positions fed to the mask head (metres).
const REL_SCALE: f64 = 0.5;

/// The network's outputs over the sites of a batch.
pub struct CloudOut {
    /// `n × widths[0]`: the decoder's last features.
    pub feats: Tensor,
    /// `n × classes`.
    pub sem: Tensor,
    /// `n × 3`: predicted centroid minus site position (metres).
    pub offset: Tensor,
    /// `n`: heat-map logits.
    pub heat: Tensor,
    /// `n × F`: what the dynamic kernels read.
    pub kfeat: Tensor,
}

/// A batch of frames as one sparse tensor: frame `b`'s sites have batch
/// index `b` and rows `starts[b]..starts[b + 1]`.
pub struct Batch {
    pub sites: Sites,
    /// `n × 6`: colour − 0.5, position / 2.
    pub input: Tensor,
    /// `n × 3` positions in metres.
    pub positions: Tensor,
    pub starts: Vec<usize>,
}

impl Batch {
    /// `(coords, features 6 per site)` of each frame.
    pub fn new(frames: &[(&[Coord], &[f32])], dev: &Device) -> crate::Result<Batch> {
        let mut coords = Vec::new();
        let mut input = Vec::new();
        let mut pos = Vec::new();
        let mut starts = vec![0];
        for (b, (c, f)) in frames.iter().enumerate() {
            coords.extend(c.iter().map(|s| [b as i32, s[1], s[2], s[3]]));
            for row in f.chunks_exact(6) {
                input.extend([row[0] - 0.5, row[1] - 0.5, row[2] - 0.5]);
                input.extend([row[3] / 2.0, row[4] / 2.0, row[5] / 2.0]);
                pos.extend_from_slice(&row[3..6]);
            }
            starts.push(coords.len());
        }
        let n = coords.len();
        let input =
            Tensor::from_vec(input, (n, 6), dev).map_err(crate::ModelError::tensor("batch"))?;
        let positions =
            Tensor::from_vec(pos, (n, 3), dev).map_err(crate::ModelError::tensor("batch"))?;
        Ok(Batch {
            sites: Sites::new(coords)?,
            input,
            positions,
            starts,
        })
    }
}

struct Level {
    a: ConvBnRelu,
    b: ConvBnRelu,
}

/// DKNet-style point segmenter.
pub struct CloudModel {
    pub cfg: CloudConfig,
    stem: ConvBnRelu,
    enc: Vec<Level>,
    down: Vec<ConvBnRelu>,
    up: Vec<ConvBnRelu>,
    dec: Vec<ConvBnRelu>,
    sem: Linear,
    off: (Linear, Linear),
    heat: (Linear, Linear),
    kfeat: Linear,
    kgen: Linear,
    /// Where its variables live.
    device: Device,
}

impl CloudModel {
    /// The device of its variables.
    pub fn device(&self) -> &Device {
        &self.device
    }

    pub fn new(cfg: &CloudConfig, vb: VarBuilder) -> Result<CloudModel> {
        cfg.validate().map_err(candle_core::Error::msg)?;
        let w = &cfg.widths;
        let u = vb.pp("unet");
        let stem = ConvBnRelu::new(6, w[0], 27, u.pp("stem"))?;
        let mut enc = Vec::new();
        let (mut down, mut up, mut dec) = (Vec::new(), Vec::new(), Vec::new());
        for (l, &c) in w.iter().enumerate() {
            let p = u.pp(format!("enc.{l}"));
            enc.push(Level {
                a: ConvBnRelu::new(c, c, 27, p.pp("a"))?,
                b: ConvBnRelu::new(c, c, 27, p.pp("b"))?,
            });
            if l + 1 < w.len() {
                down.push(ConvBnRelu::new(c, w[l + 1], 8, u.pp(format!("down.{l}")))?);
                up.push(ConvBnRelu::new(w[l + 1], c, 8, u.pp(format!("up.{l}")))?);
                dec.push(ConvBnRelu::new(2 * c, c, 27, u.pp(format!("dec.{l}")))?);
            }
        }
        let c0 = w[0];
        let h = vb.pp("heads");
        Ok(CloudModel {
            device: vb.device().clone(),
            cfg: cfg.clone(),
            stem,
            enc,
            down,
            up,
            dec,
            sem: linear(c0, cfg.num_classes, h.pp("semantic"))?,
            off: (
                linear(c0, c0, h.pp("offset.0"))?,
                linear(c0, 3, h.pp("offset.1"))?,
            ),
            heat: (
                linear(c0, c0, h.pp("heat.0"))?,
                linear(c0, 1, h.pp("heat.1"))?,
            ),
            kfeat: linear(c0, cfg.kernel_features, h.pp("kernel_features"))?,
            kgen: linear(c0, cfg.kernel_params(), h.pp("kernel_generator"))?,
        })
    }

    pub fn forward_t(&self, batch: &Batch, train: bool) -> crate::Result<CloudOut> {
        let e = crate::ModelError::tensor("point forward");
        let levels = self.cfg.widths.len();
        // Sites and rule books of every level.
        let mut sites = vec![batch.sites.clone()];
        let mut sub = vec![batch.sites.submanifold(3, 1)?.shared()];
        let mut downs = Vec::new();
        for _ in 1..levels {
            let (coarse, r) = sites.last().expect("a level").downsample(2)?;
            sub.push(coarse.submanifold(3, 1)?.shared());
            downs.push(r.shared());
            sites.push(coarse);
        }
        let run = || -> Result<CloudOut> {
            let mut x = self.stem.forward_t(&batch.input, &sub[0], train)?;
            let mut skips = Vec::new();
            for l in 0..levels {
                let lv = &self.enc[l];
                x =
                    lv.b.forward_t(&lv.a.forward_t(&x, &sub[l], train)?, &sub[l], train)?;
                if l + 1 < levels {
                    skips.push(x.clone());
                    x = self.down[l].forward_t(&x, &downs[l], train)?;
                }
            }
            for l in (0..levels - 1).rev() {
                let upr = std::sync::Arc::new(downs[l].transposed());
                let y = self.up[l].forward_t(&x, &upr, train)?;
                x = self.dec[l].forward_t(&Tensor::cat(&[&skips[l], &y], 1)?, &sub[l], train)?;
            }
            let sem = self.sem.forward(&x)?;
            let offset = self.off.1.forward(&self.off.0.forward(&x)?.relu()?)?;
            let heat = self
                .heat
                .1
                .forward(&self.heat.0.forward(&x)?.relu()?)?
                .squeeze(1)?;
            let kfeat = self.kfeat.forward(&x)?;
            Ok(CloudOut {
                feats: x,
                sem,
                offset,
                heat,
                kfeat,
            })
        };
        run().map_err(e)
    }

    /// Mask logits `k × m` of the candidates at rows `cands` over the rows
    /// `range` of their frame (every candidate must lie in that frame).
    pub fn masks(
        &self,
        out: &CloudOut,
        positions: &Tensor,
        cands: &[u32],
        range: std::ops::Range<usize>,
    ) -> Result<Tensor> {
        let (f, h) = (self.cfg.kernel_features, self.cfg.mask_hidden);
        let k = cands.len();
        let m = range.len();
        let dev = out.feats.device();
        let idx = Tensor::new(cands, dev)?;
        let params = self.kgen.forward(&out.feats.index_select(&idx, 0)?)?; // k × P
        let mut at = 0;
        let mut take = |n: usize, shape: (usize, usize, usize)| -> Result<Tensor> {
            let t = params.narrow(1, at, n)?.reshape(shape)?;
            at += n;
            Ok(t)
        };
        let w1 = take((f + 3) * h, (k, f + 3, h))?;
        let b1 = take(h, (k, 1, h))?;
        let w2 = take(h, (k, h, 1))?;
        let b2 = take(1, (k, 1, 1))?;
        let feats = out.kfeat.narrow(0, range.start, m)?; // m × F
        let pos = positions.narrow(0, range.start, m)?; // m × 3
        let cpos = positions.index_select(&idx, 0)?; // k × 3
        let rel = ((pos.unsqueeze(0)?.broadcast_sub(&cpos.unsqueeze(1)?))? / REL_SCALE)?; // k × m × 3
        let x = Tensor::cat(
            &[
                &feats.unsqueeze(0)?.broadcast_as((k, m, f))?.contiguous()?,
                &rel,
            ],
            D::Minus1,
        )?;
        let hid = x.matmul(&w1)?.broadcast_add(&b1)?.relu()?;
        hid.matmul(&w2)?.broadcast_add(&b2)?.squeeze(2)
    }
}
