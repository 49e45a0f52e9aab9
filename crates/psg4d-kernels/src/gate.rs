//! The SA-Gate's per-pixel arithmetic for inference (no backward), each
//! part one pass instead of about a dozen candle ops, with exactly their
//! values (`sa_gate.rs` has the formulas):
//!
//! - [`cross_mix`]: `[r + d·a_d ; d + r·a_r]`, the gate convolution's input;
//! - [`gate_fuse`]: the two-way softmax of the gate logits, the fused map
//!   and both branches' next inputs.

use crate::scalar::Float;
use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

fn same(l: &Layout, want: &[usize], what: &str, op: &str) -> Result<()> {
    if l.dims() != want {
        candle_core::bail!("{op}: {what} {:?}, expected {want:?}", l.dims());
    }
    Ok(())
}

/// `(r, d, gates)`: the two maps (`B×C×H×W`) and the two channel gates
/// side by side (`2·B×C`, a_d's then a_r's).
struct CrossMix;

impl CustomOp3 for CrossMix {
    fn name(&self) -> &'static str {
        "psg4d-sa-gate-mix"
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
        let [b, c, h, w] = super::dims4(l1, name)?;
        same(l2, &[b, c, h, w], "depth map", name)?;
        same(l3, &[2 * b, c], "gates", name)?;
        fn run<T: Float>(r: &[T], d: &[T], gates: &[T], [b, c, h, w]: [usize; 4]) -> Vec<T> {
            let (hw, chw) = (h * w, c * h * w);
            let mut out = vec![T::default(); b * 2 * chw];
            // Output image i: [r_i + d_i·a_d ; d_i + r_i·a_r], channel by channel.
            out.par_chunks_mut(hw).enumerate().for_each(|(k, o)| {
                let (i, half, ch) = (k / (2 * c), (k / c) % 2, k % c);
                let (r, d) = (&r[(i * c + ch) * hw..][..hw], &d[(i * c + ch) * hw..][..hw]);
                let (own, other, a) = if half == 0 {
                    (r, d, gates[i * c + ch])
                } else {
                    (d, r, gates[(b + i) * c + ch])
                };
                for ((o, &x), &y) in o.iter_mut().zip(own).zip(other) {
                    *o = x + y * a;
                }
            });
            out
        }
        let dims = [b, c, h, w];
        let out = super::dispatch3(
            name,
            (s1, l1),
            (s2, l2),
            (s3, l3),
            |r, d, g| run(r, d, g, dims),
            |r, d, g| run(r, d, g, dims),
        )?;
        Ok((out, Shape::from((b, 2 * c, h, w))))
    }
}

/// `[r + d·a_d ; d + r·a_r]` along the channels (`B×2C×H×W`), for maps `r`,
/// `d` (`B×C×H×W`) and channel gates `a_r`, `a_d` (`B×C`).
pub fn cross_mix(r: &Tensor, d: &Tensor, a_r: &Tensor, a_d: &Tensor) -> Result<Tensor> {
    let gates = Tensor::cat(&[a_d, a_r], 0)?;
    r.contiguous()?
        .apply_op3_no_bwd(&d.contiguous()?, &gates.contiguous()?, &CrossMix)
}

/// `(r, d, mixed) → [fused ; r_next ; d_next]` (`3×B×C×H×W`), with the
/// gate logits (`B×2×H×W`) carried by the op.
struct GateFuse {
    logits: Tensor,
}

impl CustomOp3 for GateFuse {
    fn name(&self) -> &'static str {
        "psg4d-sa-gate-fuse"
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
        let [b, c, h, w] = super::dims4(l1, name)?;
        same(l2, &[b, c, h, w], "depth map", name)?;
        same(l3, &[b, 2 * c, h, w], "mixed maps", name)?;
        if self.logits.dims() != [b, 2, h, w] {
            candle_core::bail!(
                "{name}: gate logits {:?}, expected {:?}",
                self.logits.dims(),
                [b, 2, h, w]
            );
        }
        fn run<T: Float>(
            r: &[T],
            d: &[T],
            mixed: &[T],
            logits: &[T],
            [b, c, h, w]: [usize; 4],
        ) -> Vec<T> {
            let (hw, chw) = (h * w, c * h * w);
            // Each pixel's two gates, once per image (every channel and
            // output part uses them): candle's softmax over the two
            // logits, exp(x − max) / Σ.
            let mut gates = vec![(T::default(), T::default()); b * hw];
            gates.par_chunks_mut(hw).enumerate().for_each(|(i, g)| {
                let (l0, l1) = (
                    &logits[i * 2 * hw..][..hw],
                    &logits[(i * 2 + 1) * hw..][..hw],
                );
                for (p, gp) in g.iter_mut().enumerate() {
                    let (x0, x1) = (l0[p], l1[p]);
                    let m = if x1 > x0 { x1 } else { x0 };
                    let (e0, e1) = ((x0 - m).exp(), (x1 - m).exp());
                    let den = T::default() + e0 + e1;
                    *gp = (e0 / den, e1 / den);
                }
            });
            let mut out = vec![T::default(); 3 * b * chw];
            // Output plane k: part k / (b·c) (fused, r_next, d_next), image,
            // channel.
            out.par_chunks_mut(hw).enumerate().for_each(|(k, o)| {
                let (part, i, ch) = (k / (b * c), (k / c) % b, k % c);
                let r2 = &mixed[(i * 2 * c + ch) * hw..][..hw];
                let d2 = &mixed[(i * 2 * c + c + ch) * hw..][..hw];
                let g = &gates[i * hw..][..hw];
                let base = match part {
                    0 => None,
                    1 => Some(&r[(i * c + ch) * hw..][..hw]),
                    _ => Some(&d[(i * c + ch) * hw..][..hw]),
                };
                for p in 0..hw {
                    let (g0, g1) = g[p];
                    let f = r2[p] * g0 + d2[p] * g1;
                    o[p] = match base {
                        None => f,
                        // `(x + f) · 0.5` as candle's affine map: v·0.5 + 0.
                        Some(x) => (x[p] + f) * T::HALF + T::default(),
                    };
                }
            });
            out
        }
        let dims = [b, c, h, w];
        let (g32, g64) = super::carried(&self.logits, s1)?;
        let out = super::dispatch3(
            name,
            (s1, l1),
            (s2, l2),
            (s3, l3),
            |r, d, x| run(r, d, x, &g32, dims),
            |r, d, x| run(r, d, x, &g64, dims),
        )?;
        Ok((out, Shape::from((3, b, c, h, w))))
    }
}

/// `(fused, r_next, d_next)` from the maps `r`, `d`, the mixed maps of
/// [`cross_mix`] and the gate logits (`B×2×H×W`).
pub fn gate_fuse(
    r: &Tensor,
    d: &Tensor,
    mixed: &Tensor,
    logits: &Tensor,
) -> Result<(Tensor, Tensor, Tensor)> {
    let op = GateFuse {
        logits: logits.clone(),
    };
    let out = r
        .contiguous()?
        .apply_op3_no_bwd(&d.contiguous()?, &mixed.contiguous()?, &op)?;
    Ok((out.get(0)?, out.get(1)?, out.get(2)?))
}

/// The SA-Gate's per-pixel part, `(fused, r_next, d_next)`: each map
/// recalibrated by the other through its channel gate (`r' = r + a_d·d`,
/// `d' = d + a_r·r`; gates `B×C×1×1`), per-pixel gate logits from `gate`
/// (a 1×1 convolution over `[r'; d']`) soft-maxed into
/// `fused = g_r·r' + g_d·d'`, and `r_next = (r + fused)/2`,
/// `d_next = (d + fused)/2`. When nothing needs a gradient, on our CPU
/// kernels: two passes ([`cross_mix`], [`gate_fuse`]) with the same values;
/// otherwise candle's ops ([`sa_gate_mix_candle`]).
pub fn sa_gate_mix(
    r: &Tensor,
    d: &Tensor,
    a_r: &Tensor,
    a_d: &Tensor,
    gate: &crate::Conv2d,
) -> Result<(Tensor, Tensor, Tensor)> {
    if !crate::inference(&[r, d, a_r, a_d, gate.weight()]) {
        return sa_gate_mix_candle(r, d, a_r, a_d, gate);
    }
    let (b, c) = (r.dim(0)?, r.dim(1)?);
    let mixed = cross_mix(r, d, &a_r.reshape((b, c))?, &a_d.reshape((b, c))?)?;
    let logits = candle_core::Module::forward(gate, &mixed)?;
    gate_fuse(r, d, &mixed, &logits)
}

/// [`sa_gate_mix`] from candle's ops (differentiable, any device).
pub fn sa_gate_mix_candle(
    r: &Tensor,
    d: &Tensor,
    a_r: &Tensor,
    a_d: &Tensor,
    gate: &crate::Conv2d,
) -> Result<(Tensor, Tensor, Tensor)> {
    let r2 = (r + d.broadcast_mul(a_d)?)?;
    let d2 = (d + r.broadcast_mul(a_r)?)?;
    let logits = candle_core::Module::forward(gate, &Tensor::cat(&[&r2, &d2], 1)?)?;
    let g = candle_nn::ops::softmax(&logits, 1)?;
    let fused =
        (r2.broadcast_mul(&g.narrow(1, 0, 1)?)? + d2.broadcast_mul(&g.narrow(1, 1, 1)?)?)?;
    let rn = ((r + &fused)? * 0.5)?;
    let dn = ((d + &fused)? * 0.5)?;
    Ok((fused, rn, dn))
}
