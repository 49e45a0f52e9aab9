//! The transformer decoder's inference ops (no backward):
//!
//! - [`attention`]: multi-head attention as one op (scores, additive
//!   mask, softmax and the weighted sum of values, per query row), without
//!   the heads' transposed copies or the `B×H×Q×S` score tensors that the
//!   differentiable path builds from about a dozen candle ops. Values
//!   agree with that path to float rounding (test): the dot products add
//!   in a different order than candle's GEMM.
//! - [`linear`]: a linear layer as one op (GEMM, bias, ReLU).
//! - [`layer_norm`]: a layer norm over the last dimension as one op, with
//!   the bits of the eight candle ops it replaces.
//! - [`pooled_attention_mask`]: Mask2Former's attention mask from the
//!   previous layer's mask logits in one pass, with exactly the ops'
//!   values.

use crate::scalar::Float;
use candle_core::{CpuStorage, CustomOp3, DType, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

/// `(q, k, v)` → attention output, `heads` heads, with an optional
/// additive mask `B×1×Q×S` (or `B×1×1×S`, one row of key weights for every
/// query) carried by the op.
struct AttentionOp {
    heads: usize,
    mask: Option<Tensor>,
}

fn dims3(l: &Layout, what: &str) -> Result<[usize; 3]> {
    match *l.dims() {
        [a, b, c] => Ok([a, b, c]),
        ref d => candle_core::bail!("attention: expected {what} as B×N×D, got {d:?}"),
    }
}

/// The attention of queries `q` (`B×Q×D`) over keys `k` and values `v`
/// (`B×S×D`), `heads` heads of `D / heads`: per image and head, the
/// scores `Q_h·K_hᵀ` as one GEMM on strided views (no copies of the
/// heads), each row's softmax, and `P·V_h` as a second GEMM written into
/// the head's columns of the output. The image-heads run over the threads,
/// each GEMM on one.
fn run<T: Float>(
    q: &[T],
    k: &[T],
    v: &[T],
    mask: Option<(&[T], bool)>,
    (b, nq, ns, d, heads): (usize, usize, usize, usize, usize),
) -> Vec<T> {
    use super::conv::{matmul_to, Mat, Shared};
    let dh = d / heads;
    // candle's `att / √dh`: an affine map by 1/√dh.
    let scale = T::of_f64(1.0 / (dh as f64).sqrt());
    let mut out = vec![T::default(); b * nq * d];
    if nq == 0 || ns == 0 || dh == 0 {
        return out;
    }
    let dst = Shared(out.as_mut_ptr());
    (0..b * heads).into_par_iter().for_each(|bh| {
        let (bi, h) = (bh / heads, bh % heads);
        let qh = &q[bi * nq * d + h * dh..];
        let kh = &k[bi * ns * d + h * dh..];
        let vh = &v[bi * ns * d + h * dh..];
        let mut p = vec![T::default(); nq * ns];
        // SAFETY: `p` holds nq×ns elements; the views stay inside `q`
        // and `k` (rows `d` apart, `dh` columns from the head's offset).
        unsafe {
            matmul_to(
                p.as_mut_ptr(),
                ns,
                (nq, ns, dh),
                Mat::strided(qh, d, 1),
                Mat::strided(kh, 1, d),
                false,
                1,
            )
        };
        for (qi, row) in p.chunks_exact_mut(ns).enumerate() {
            // A mask per query row, or one row of keys for all queries.
            let m = mask.map(|(m, rows)| match rows {
                true => &m[(bi * nq + qi) * ns..][..ns],
                false => &m[bi * ns..][..ns],
            });
            match m {
                Some(m) => {
                    for (x, &mj) in row.iter_mut().zip(m) {
                        *x = (*x * scale + T::default()) + mj;
                    }
                }
                None => {
                    for x in row.iter_mut() {
                        *x = *x * scale + T::default();
                    }
                }
            }
            let inv = softmax_weights(row);
            for x in row.iter_mut() {
                *x = *x * inv;
            }
        }
        // SAFETY: this image-head alone writes its nq rows × dh columns
        // of `out` (rows `d` apart from its offset); `vh` stays inside
        // `v`.
        unsafe {
            matmul_to(
                dst.at(bi * nq * d + h * dh),
                d,
                (nq, dh, ns),
                Mat::rows(&p, ns),
                Mat::strided(vh, d, 1),
                false,
                1,
            )
        };
    });
    out
}

/// Lanes of the softmax's maximum and sum: eight independent partial
/// results, so both loops vectorise (a single running maximum or sum is
/// a serial chain).
const LANES: usize = 8;

/// `s ← e^(s − max s)` and `1 / Σ s`: a row's unnormalised softmax
/// weights and their normaliser.
fn softmax_weights<T: Float>(s: &mut [T]) -> T {
    let mut max = [T::NEG_INFINITY; LANES];
    let mut chunks = s.chunks_exact(LANES);
    for c in &mut chunks {
        for (m, &x) in max.iter_mut().zip(c) {
            if x > *m {
                *m = x;
            }
        }
    }
    let mut top = T::NEG_INFINITY;
    for &x in max.iter().chain(chunks.remainder()) {
        if x > top {
            top = x;
        }
    }
    let mut sum = [T::default(); LANES];
    let mut chunks = s.chunks_exact_mut(LANES);
    for c in &mut chunks {
        for (a, x) in sum.iter_mut().zip(c) {
            *x = (*x - top).exp_vectorisable();
            *a += *x;
        }
    }
    let mut total = T::default();
    for x in chunks.into_remainder() {
        *x = (*x - top).exp_vectorisable();
        total += *x;
    }
    for a in sum {
        total += a;
    }
    T::ONE / total
}

impl CustomOp3 for AttentionOp {
    fn name(&self) -> &'static str {
        "psg4d-attention"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let name = self.name();
        let [b, nq, d] = dims3(l1, "queries")?;
        let [kb, ns, kd] = dims3(l2, "keys")?;
        if (kb, kd) != (b, d) || l3.dims() != l2.dims() || d % self.heads != 0 {
            candle_core::bail!(
                "{name}: queries {:?}, keys {:?} and values {:?} do not fit {} heads",
                l1.dims(),
                l2.dims(),
                l3.dims(),
                self.heads
            );
        }
        let mask = match &self.mask {
            Some(m) => {
                let rows = m.dims() == [b, 1, nq, ns];
                if !rows && m.dims() != [b, 1, 1, ns] {
                    candle_core::bail!(
                        "{name}: mask {:?}, expected {:?} or {:?}",
                        m.dims(),
                        [b, 1, nq, ns],
                        [b, 1, 1, ns]
                    );
                }
                Some((super::carried(m, s1)?, rows))
            }
            None => None,
        };
        let sizes = (b, nq, ns, d, self.heads);
        let out = super::dispatch3(
            name,
            (s1, l1),
            (s2, l2),
            (s3, l3),
            |q, k, v| {
                run(
                    q,
                    k,
                    v,
                    mask.as_ref().map(|(m, r)| (m.0.as_slice(), *r)),
                    sizes,
                )
            },
            |q, k, v| {
                run(
                    q,
                    k,
                    v,
                    mask.as_ref().map(|(m, r)| (m.1.as_slice(), *r)),
                    sizes,
                )
            },
        )?;
        Ok((out, Shape::from((b, nq, d))))
    }
}

/// Attention of projected queries `q` (`B×Q×D`) over projected keys and
/// values (`B×S×D`), `heads` heads, with an optional additive mask
/// `B×1×Q×S` or `B×1×1×S`; `B×Q×D` before the output projection.
/// Inference only.
pub fn attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    mask: Option<&Tensor>,
    heads: usize,
) -> Result<Tensor> {
    let mask = mask.cloned();
    q.contiguous()?.apply_op3_no_bwd(
        &k.contiguous()?,
        &v.contiguous()?,
        &AttentionOp { heads, mask },
    )
}

/// `relu?(x·Wᵀ + b)` over the last dimension for inference: `(x, W, b)`.
struct LinearOp {
    relu: bool,
}

impl CustomOp3 for LinearOp {
    fn name(&self) -> &'static str {
        "psg4d-linear"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let name = self.name();
        let dims = l1.dims();
        let (&din, lead) = dims
            .split_last()
            .ok_or_else(|| candle_core::Error::Msg(format!("{name}: a scalar input")))?;
        let (dout, wdin) = match *l2.dims() {
            [o, i] => (o, i),
            ref d => candle_core::bail!("{name}: expected an out×in weight, got {d:?}"),
        };
        if wdin != din || l3.dims() != [dout] {
            candle_core::bail!(
                "{name}: input {dims:?}, weight {:?} and bias {:?} do not fit",
                l2.dims(),
                l3.dims()
            );
        }
        let m: usize = lead.iter().product();
        let relu = self.relu;
        fn run<T: Float>(
            x: &[T],
            w: &[T],
            b: &[T],
            (m, din, dout): (usize, usize, usize),
            relu: bool,
        ) -> Vec<T> {
            let mut y = vec![T::default(); m * dout];
            let threads = if m * din * dout >= super::conv::PAR_MIN_MACS {
                super::conv::threads()
            } else {
                1
            };
            super::conv::matmul(
                &mut y,
                (m, dout, din),
                super::conv::Mat::rows(x, din),
                super::conv::Mat::transposed(w, din),
                false,
                threads,
            );
            for row in y.chunks_exact_mut(dout) {
                for (v, &bias) in row.iter_mut().zip(b) {
                    *v += bias;
                    if relu {
                        *v = super::conv::relu(*v);
                    }
                }
            }
            y
        }
        let sizes = (m, din, dout);
        let out = super::dispatch3(
            name,
            (s1, l1),
            (s2, l2),
            (s3, l3),
            |x, w, b| run(x, w, b, sizes, relu),
            |x, w, b| run(x, w, b, sizes, relu),
        )?;
        let mut shape = lead.to_vec();
        shape.push(dout);
        Ok((out, Shape::from(shape)))
    }
}

/// `relu?(layer(x))` for a linear layer with a bias: one op when nothing
/// needs a gradient (inference on plain weights), else candle's layer.
pub fn linear(layer: &candle_nn::Linear, x: &Tensor, relu: bool) -> Result<Tensor> {
    let w = layer.weight();
    match layer.bias() {
        Some(b) if super::inference(&[x, w, b]) => {
            x.contiguous()?
                .apply_op3_no_bwd(&w.contiguous()?, &b.contiguous()?, &LinearOp { relu })
        }
        _ => super::conv::add_relu(candle_core::Module::forward(layer, x)?, None, relu),
    }
}

/// Layer norm over the last dimension for inference: `(x, γ, β)`, ε
/// `1e-5`.
struct LayerNormOp;

impl CustomOp3 for LayerNormOp {
    fn name(&self) -> &'static str {
        "psg4d-layer-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let name = self.name();
        let d = match l1.dims().last() {
            Some(&d) if d > 0 => d,
            _ => candle_core::bail!("{name}: expected a last dimension, got {:?}", l1.dims()),
        };
        if l2.dims() != [d] || l3.dims() != [d] {
            candle_core::bail!(
                "{name}: input {:?}, weight {:?} and bias {:?} do not fit",
                l1.dims(),
                l2.dims(),
                l3.dims()
            );
        }
        /// Per row, candle's `mean_keepdim` (a sum in order, times `1/d`
        /// as an affine map), the centred row, its mean square the same
        /// way, `√(var·1 + ε)`, the quotient, `·γ`, `+β`.
        fn run<T: Float>(x: &[T], g: &[T], b: &[T], d: usize) -> Vec<T> {
            let z = T::default();
            let inv = T::of_f64(1.0 / d as f64);
            let eps = T::of_f64(1e-5);
            let mut y = vec![T::default(); x.len()];
            for (x, y) in x.chunks_exact(d).zip(y.chunks_exact_mut(d)) {
                let mut s = T::default();
                for &v in x {
                    s += v;
                }
                let mean = s * inv + z;
                let mut q = T::default();
                for (o, &v) in y.iter_mut().zip(x) {
                    *o = v - mean;
                    q += *o * *o;
                }
                let den = ((q * inv + z) * T::ONE + eps).sqrt();
                for ((o, &g), &b) in y.iter_mut().zip(g).zip(b) {
                    *o = *o / den * g + b;
                }
            }
            y
        }
        let out = super::dispatch3(
            name,
            (s1, l1),
            (s2, l2),
            (s3, l3),
            |x, g, b| run(x, g, b, d),
            |x, g, b| run(x, g, b, d),
        )?;
        Ok((out, l1.shape().clone()))
    }
}

/// Layer norm of `x` over its last dimension with weight `γ` and bias
/// `β` as one op when nothing needs a gradient; `None` otherwise (the
/// caller runs the differentiable ops).
pub fn layer_norm(x: &Tensor, gamma: &Tensor, beta: &Tensor) -> Result<Option<Tensor>> {
    if !super::inference(&[x, gamma, beta]) {
        return Ok(None);
    }
    x.contiguous()?
        .apply_op3_no_bwd(&gamma.contiguous()?, &beta.contiguous()?, &LayerNormOp)
        .map(Some)
}

/// Mask2Former's additive attention mask from mask logits `B×Q×MH×MW`
/// (no gradient flows into it): each logit map average-pooled to `h×w`
/// as candle's `avg_pool2d` does (the same sums, so the same signs), a
/// cell kept where the pooled logit is ≥ 0 and the cell is `valid`; a
/// query that keeps nothing keeps every valid cell. `0` where kept, else
/// `−1e4`; `B×1×Q×(h·w)`.
struct MaskPoolOp {
    h: usize,
    w: usize,
    valid: Option<Vec<bool>>,
}

impl candle_core::CustomOp1 for MaskPoolOp {
    fn name(&self) -> &'static str {
        "psg4d-attention-mask"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let name = self.name();
        let [b, q, mh, mw] = super::dims4(l, name)?;
        let (h, w) = (self.h, self.w);
        if h == 0 || w == 0 || mh % h != 0 || mw % w != 0 {
            candle_core::bail!("{name}: {mh}×{mw} masks do not pool evenly to {h}×{w}");
        }
        if self.valid.as_ref().is_some_and(|v| v.len() != h * w) {
            candle_core::bail!("{name}: a validity flag per {h}×{w} cell expected");
        }
        let (kh, kw) = (mh / h, mw / w);
        let valid = self.valid.as_deref();
        fn run<T: Float>(
            x: &[T],
            (mh, mw, h, w, kh, kw): (usize, usize, usize, usize, usize, usize),
            valid: Option<&[bool]>,
        ) -> Vec<T> {
            let scale = T::of_f64(1.0 / (kh * kw) as f64);
            let off = T::of_f64(-1e4);
            let mut out = vec![T::default(); x.len() / (mh * mw) * h * w];
            out.par_chunks_mut(h * w).enumerate().for_each(|(pl, o)| {
                let src = &x[pl * mh * mw..(pl + 1) * mh * mw];
                let mut keep = vec![false; h * w];
                for (i, k) in keep.iter_mut().enumerate() {
                    let (y, xo) = (i / w, i % w);
                    let mut sum = T::default();
                    for m in 0..kh {
                        for n in 0..kw {
                            sum += src[(y * kh + m) * mw + xo * kw + n];
                        }
                    }
                    let pooled = sum * scale;
                    *k = pooled >= T::default() && valid.is_none_or(|v| v[i]);
                }
                let any = keep.iter().any(|&k| k);
                for (i, v) in o.iter_mut().enumerate() {
                    let kept = if any {
                        keep[i]
                    } else {
                        valid.is_none_or(|v| v[i])
                    };
                    *v = if kept { T::default() } else { off };
                }
            });
            out
        }
        let sizes = (mh, mw, h, w, kh, kw);
        let out = super::dispatch1(
            name,
            (s, l),
            |x| run(x, sizes, valid),
            |x| run(x, sizes, valid),
        )?;
        Ok((out, Shape::from((b, 1, q, h * w))))
    }
}

/// Additive attention mask from mask logits resized to `h×w`: −1e4
/// where the previous mask is below 0.5, none for queries masked
/// everywhere. `valid`: where the level's cells hold the image rather
/// than padding (`1×1×h·w`, 1 or 0); padding is never attended to.
pub fn attention_mask(
    masks: &Tensor,
    h: usize,
    w: usize,
    valid: Option<&Tensor>,
) -> Result<Tensor> {
    let m = masks.detach();
    let (_, _, mh, mw) = m.dims4()?;
    // On our CPU kernels, when the masks pool evenly: one pass with
    // exactly these values (no gradient flows here in any case).
    if mh % h == 0 && mw % w == 0 && crate::conv::ours(&m) {
        let flags = match valid {
            Some(v) => Some(
                v.flatten_all()?
                    .to_dtype(DType::F32)?
                    .to_vec1::<f32>()?
                    .iter()
                    .map(|&x| x > 0.0)
                    .collect(),
            ),
            None => None,
        };
        return pooled_attention_mask(&m, h, w, flags);
    }
    attention_mask_candle(&m, h, w, valid)
}

/// [`attention_mask`] from candle's ops (any device; the values of the
/// pooled kernel, test in psg4d-model).
pub fn attention_mask_candle(
    m: &Tensor,
    h: usize,
    w: usize,
    valid: Option<&Tensor>,
) -> Result<Tensor> {
    let (b, q, mh, mw) = m.dims4()?;
    let small = if mh % h == 0 && mw % w == 0 {
        m.avg_pool2d((mh / h, mw / w))?
    } else {
        m.interpolate2d(h, w)?
    };
    let keep = small
        .ge(0.0)?
        .to_dtype(DType::F32)?
        .reshape((b, q, h * w))?;
    let keep = match valid {
        Some(v) => keep.broadcast_mul(v)?,
        None => keep,
    };
    let any = keep.sum_keepdim(2)?.gt(0.0)?.to_dtype(DType::F32)?;
    // Where nothing is kept, keep everything (that is not padding).
    let keep = match valid {
        None => keep.broadcast_mul(&any)?.broadcast_add(&(1.0 - any)?)?,
        Some(v) => keep
            .broadcast_mul(&any)?
            .broadcast_add(&(1.0 - any)?.broadcast_mul(v)?)?,
    };
    ((keep - 1.0)? * 1e4)?.unsqueeze(1)
}

/// The attention mask of [`MaskPoolOp`] for logits `B×Q×MH×MW` whose size
/// pools evenly to `h×w`; `valid` (`h·w` flags) marks the cells that hold
/// the image rather than padding.
pub fn pooled_attention_mask(
    masks: &Tensor,
    h: usize,
    w: usize,
    valid: Option<Vec<bool>>,
) -> Result<Tensor> {
    masks
        .detach()
        .contiguous()?
        .apply_op1_no_bwd(&MaskPoolOp { h, w, valid })
}
