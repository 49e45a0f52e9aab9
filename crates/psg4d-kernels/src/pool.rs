//! Max pooling (`k×k`, stride, padding with −∞) with a backward pass that
//! sends each output's gradient to the first maximum of its window in
//! row-major order, as PyTorch's CPU kernel does. Planes run in parallel.
//!
//! It replaces the stem pool built from nine shifted full-resolution
//! `maximum`s and two `index_select`s (candle's own pool has no backward),
//! which with its backward took about a fifth of a `cpu_small` training
//! step.

use crate::scalar::Float;
use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

#[derive(Debug, Clone, Copy)]
struct Pool {
    k: usize,
    stride: usize,
    pad: usize,
}

impl Pool {
    fn out(&self, n: usize) -> Result<usize> {
        if n + 2 * self.pad < self.k || self.stride == 0 || self.pad >= self.k {
            candle_core::bail!(
                "max pool: size {n} with padding {} and kernel {}",
                self.pad,
                self.k
            );
        }
        Ok((n + 2 * self.pad - self.k) / self.stride + 1)
    }

    /// Flat index (in the plane) of the window's first maximum.
    fn argmax<T: Float>(&self, plane: &[T], (h, w): (usize, usize), oy: usize, ox: usize) -> usize {
        let (y0, x0) = (
            (oy * self.stride) as isize - self.pad as isize,
            (ox * self.stride) as isize - self.pad as isize,
        );
        let mut best = usize::MAX;
        let mut bv = T::default();
        for y in y0.max(0)..(y0 + self.k as isize).min(h as isize) {
            for x in x0.max(0)..(x0 + self.k as isize).min(w as isize) {
                let i = y as usize * w + x as usize;
                let v = plane[i];
                if best == usize::MAX || better(v, bv) {
                    best = i;
                    bv = v;
                    #[allow(clippy::eq_op)]
                    if v != v {
                        return i;
                    }
                }
            }
        }
        best
    }
}

fn slice<'a, T>(v: &'a [T], l: &Layout) -> Result<&'a [T]> {
    super::contiguous(v, l, "max pool")
}

/// The window of output `o` along an axis of `n`: `lo..hi`, never empty
/// (the padding is smaller than the kernel).
#[inline]
fn window(p: Pool, o: usize, n: usize) -> (usize, usize) {
    let start = (o * p.stride) as isize - p.pad as isize;
    (
        start.max(0) as usize,
        ((start + p.k as isize).max(0) as usize).min(n),
    )
}

/// Whether `v` holds a NaN: a pass without an early exit, which
/// vectorises (an `any` stops at the first NaN but compares one by one).
fn has_nan<T: Float>(v: &[T]) -> bool {
    #[allow(clippy::eq_op)]
    v.chunks(64)
        .any(|c| c.iter().fold(false, |a, &x| a | (x != x)))
}

/// `v` replaces the running maximum `b`: larger, or the first NaN.
#[inline]
fn better<T: Float>(v: T, b: T) -> bool {
    #[allow(clippy::eq_op)]
    let (v_nan, b_nan) = (v != v, b != b);
    !b_nan && (v > b || v_nan)
}

/// Each window's first maximum in row-major order. A plane without NaNs
/// takes two branch-free passes: the first maximum along each row's
/// windows, then the first of those down the rows (the same element, so
/// the same value, as scanning each window; a strict `>` keeps the first
/// of equal values, −0 before +0 included). A plane with a NaN scans each
/// window as the backward pass does (the first NaN wins).
fn forward<T: Float>(x: &[T], p: Pool, (h, w): (usize, usize), (oh, ow): (usize, usize)) -> Vec<T> {
    let mut y = vec![T::default(); x.len() / (h * w) * oh * ow];
    let xs: Vec<(usize, usize)> = (0..ow).map(|o| window(p, o, w)).collect();
    #[inline(always)]
    fn keep_first_max<T: Float>(b: T, e: T) -> T {
        if e > b {
            e
        } else {
            b
        }
    }
    y.par_chunks_mut(oh * ow).enumerate().for_each(|(pl, out)| {
        let plane = &x[pl * h * w..(pl + 1) * h * w];
        if has_nan(plane) {
            for (i, o) in out.iter_mut().enumerate() {
                *o = plane[p.argmax(plane, (h, w), i / ow, i % ow)];
            }
            return;
        }
        let mut rows = vec![T::default(); h * ow];
        // Along a row: the outputs whose windows lie inside run tap by tap
        // over the row split by column phase (contiguous, vectorised); the
        // others fold their clipped window.
        let (st, wq) = (p.stride, w.div_ceil(p.stride));
        let a = p.pad.div_ceil(st).min(ow);
        let b = if w + p.pad >= p.k {
            ((w + p.pad - p.k) / st + 1).min(ow)
        } else {
            0
        }
        .max(a);
        let mut phases = vec![T::default(); st * wq];
        for (src, dst) in plane.chunks_exact(w).zip(rows.chunks_exact_mut(ow)) {
            for (r, ph) in phases.chunks_exact_mut(wq).enumerate() {
                for (d, &v) in ph.iter_mut().zip(src.iter().skip(r).step_by(st)) {
                    *d = v;
                }
            }
            for kj in 0..p.k {
                // Input column ox·s − pad + kj = (ox + q)·s + r.
                let off = kj as isize - p.pad as isize;
                let (q, r) = (
                    off.div_euclid(st as isize),
                    off.rem_euclid(st as isize) as usize,
                );
                let from = (a as isize + q) as usize;
                let tap = &phases[r * wq + from..r * wq + from + (b - a)];
                let d = &mut dst[a..b];
                if kj == 0 {
                    d.copy_from_slice(tap);
                } else {
                    for (m, &e) in d.iter_mut().zip(tap) {
                        *m = keep_first_max(*m, e);
                    }
                }
            }
            for ox in (0..a).chain(b..ow) {
                let (lo, hi) = xs[ox];
                dst[ox] = src[lo + 1..hi]
                    .iter()
                    .fold(src[lo], |m, &e| keep_first_max(m, e));
            }
        }
        for (oy, o) in out.chunks_exact_mut(ow).enumerate() {
            let (lo, hi) = window(p, oy, h);
            o.copy_from_slice(&rows[lo * ow..(lo + 1) * ow]);
            for r in rows[(lo + 1) * ow..hi * ow].chunks_exact(ow) {
                for (b, &e) in o.iter_mut().zip(r) {
                    *b = keep_first_max(*b, e);
                }
            }
        }
    });
    y
}

fn backward<T: Float>(
    x: &[T],
    dy: &[T],
    p: Pool,
    (h, w): (usize, usize),
    (oh, ow): (usize, usize),
) -> Vec<T> {
    let mut dx = vec![T::default(); x.len()];
    dx.par_chunks_mut(h * w).enumerate().for_each(|(pl, d)| {
        let plane = &x[pl * h * w..(pl + 1) * h * w];
        let g = &dy[pl * oh * ow..(pl + 1) * oh * ow];
        if has_nan(plane) {
            for oy in 0..oh {
                for ox in 0..ow {
                    d[p.argmax(plane, (h, w), oy, ox)] += g[oy * ow + ox];
                }
            }
            return;
        }
        // Without NaNs: the first maximum by a strict `>`, selected without
        // branches (random data makes the comparisons unpredictable).
        let xs: Vec<(usize, usize)> = (0..ow).map(|o| window(p, o, w)).collect();
        for oy in 0..oh {
            let (ylo, yhi) = window(p, oy, h);
            for (ox, &(xlo, xhi)) in xs.iter().enumerate() {
                let (mut bi, mut bv) = (ylo * w + xlo, plane[ylo * w + xlo]);
                for y in ylo..yhi {
                    let start = y * w + xlo;
                    for (i, &v) in plane[start..y * w + xhi].iter().enumerate() {
                        let better = v > bv;
                        bi = if better { start + i } else { bi };
                        bv = if better { v } else { bv };
                    }
                }
                d[bi] += g[oy * ow + ox];
            }
        }
    });
    dx
}

struct MaxPoolOp(Pool);

impl CustomOp1 for MaxPoolOp {
    fn name(&self) -> &'static str {
        "psg4d-max-pool"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let [b, c, h, w] = super::dims4(l, "max pool")?;
        let (oh, ow) = (self.0.out(h)?, self.0.out(w)?);
        let y = match s {
            CpuStorage::F32(v) => CpuStorage::F32(forward(slice(v, l)?, self.0, (h, w), (oh, ow))),
            CpuStorage::F64(v) => CpuStorage::F64(forward(slice(v, l)?, self.0, (h, w), (oh, ow))),
            _ => candle_core::bail!("max pool: expected f32 or f64"),
        };
        Ok((y, Shape::from((b, c, oh, ow))))
    }

    fn bwd(&self, x: &Tensor, _res: &Tensor, dy: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(x.apply_op2_no_bwd(
            &dy.contiguous()?,
            &MaxPoolGrad(self.0),
        )?))
    }
}

struct MaxPoolGrad(Pool);

impl CustomOp2 for MaxPoolGrad {
    fn name(&self) -> &'static str {
        "psg4d-max-pool-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let [_, _, h, w] = super::dims4(l1, "max pool")?;
        let (oh, ow) = (self.0.out(h)?, self.0.out(w)?);
        let dx = match (s1, s2) {
            (CpuStorage::F32(x), CpuStorage::F32(g)) => CpuStorage::F32(backward(
                slice(x, l1)?,
                slice(g, l2)?,
                self.0,
                (h, w),
                (oh, ow),
            )),
            (CpuStorage::F64(x), CpuStorage::F64(g)) => CpuStorage::F64(backward(
                slice(x, l1)?,
                slice(g, l2)?,
                self.0,
                (h, w),
                (oh, ow),
            )),
            _ => candle_core::bail!("max pool backward: expected f32 or f64 tensors of one type"),
        };
        Ok((dx, l1.shape().clone()))
    }
}

/// `k×k` max pooling of `x: B×C×H×W` with `stride` and `pad` (−∞ padding).
/// Our kernel on CPU tensors of f32 or f64 ([`crate::conv::ours`]), else
/// [`max_pool2d_candle`].
pub fn max_pool2d(x: &Tensor, k: usize, stride: usize, pad: usize) -> Result<Tensor> {
    if !crate::conv::ours(x) {
        return max_pool2d_candle(x, k, stride, pad);
    }
    x.contiguous()?
        .apply_op1(MaxPoolOp(Pool { k, stride, pad }))
}

/// [`max_pool2d`] from candle's ops (any device, differentiable): −∞
/// borders, the maximum of the `k×k` shifted views, every `stride`-th row
/// and column of it. The same values and, without ties, the same gradient.
pub fn max_pool2d_candle(x: &Tensor, k: usize, stride: usize, pad: usize) -> Result<Tensor> {
    let mut x = x.clone();
    if pad > 0 {
        for dim in [2, 3] {
            let mut dims = x.dims().to_vec();
            dims[dim] = pad;
            let border = (Tensor::ones(dims, x.dtype(), x.device())? * f64::NEG_INFINITY)?;
            x = Tensor::cat(&[&border, &x, &border], dim)?;
        }
    }
    let (_, _, h, w) = x.dims4()?;
    if h < k || w < k || stride == 0 {
        candle_core::bail!("max pool: a {h}×{w} padded map is smaller than the {k}×{k} window");
    }
    let (oh, ow) = ((h - k) / stride + 1, (w - k) / stride + 1);
    let (sh, sw) = ((oh - 1) * stride + 1, (ow - 1) * stride + 1);
    let mut m: Option<Tensor> = None;
    for dy in 0..k {
        for dx in 0..k {
            let v = x.narrow(2, dy, sh)?.narrow(3, dx, sw)?;
            m = Some(match m {
                None => v,
                Some(a) => a.maximum(&v)?,
            });
        }
    }
    let m = m.expect("a window of at least one element");
    let every = |n: usize| {
        Tensor::from_vec(
            (0..n as u32).map(|i| i * stride as u32).collect::<Vec<_>>(),
            n,
            x.device(),
        )
    };
    m.index_select(&every(oh)?, 2)?.index_select(&every(ow)?, 3)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The candle path (any device) gives our kernel's values and, on
    /// inputs without ties, its gradient.
    #[test]
    fn the_candle_path_equals_the_kernel() {
        for (dims, k, s, pad) in [
            ([2, 3, 8, 10], 3, 2, 1),
            ([1, 2, 7, 9], 3, 2, 1),
            ([1, 1, 15, 20], 3, 2, 1),
            ([1, 1, 6, 6], 2, 2, 0),
        ] {
            let x =
                candle_core::Var::from_tensor(&crate::testing::rand(&dims, 5, -1.0, 1.0)).unwrap();
            let ours = max_pool2d(x.as_tensor(), k, s, pad).unwrap();
            let theirs = max_pool2d_candle(x.as_tensor(), k, s, pad).unwrap();
            let v = |t: &Tensor| crate::testing::vec(t);
            assert_eq!(v(&ours), v(&theirs), "{dims:?}");
            let r = crate::testing::rand(ours.dims(), 6, -1.0, 1.0);
            let ga = (&ours * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let gb = (&theirs * &r)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            assert_eq!(v(ga.get(&x).unwrap()), v(gb.get(&x).unwrap()), "{dims:?}");
        }
    }
    use candle_core::{Device, Var};

    /// The two-pass forward picks the element the backward's window scan
    /// picks, bit for bit, on inputs full of ties (−0 against +0) and NaNs,
    /// for several kernels, strides and paddings.
    #[test]
    fn forward_values_are_each_windows_first_maximum() {
        let mut rng = psg4d_core::Rng::new(4);
        let (h, w) = (9, 11);
        // Plane 0 has no NaN (the two-pass path), plane 1 has some.
        let mut x: Vec<f32> = (0..2 * h * w)
            .map(|_| [-0.0f32, 0.0, 1.0, -1.0][rng.below(4)])
            .collect();
        for i in [h * w + 3, h * w + 40, 2 * h * w - 1] {
            x[i] = f32::NAN;
        }
        for (k, stride, pad) in [(3, 2, 1), (2, 2, 0), (3, 1, 1), (5, 3, 2), (1, 1, 0)] {
            let p = Pool { k, stride, pad };
            let (oh, ow) = (p.out(h).unwrap(), p.out(w).unwrap());
            let y = forward(&x, p, (h, w), (oh, ow));
            for pl in 0..2 {
                let plane = &x[pl * h * w..(pl + 1) * h * w];
                for oy in 0..oh {
                    for ox in 0..ow {
                        let want = plane[p.argmax(plane, (h, w), oy, ox)];
                        let got = y[(pl * oh + oy) * ow + ox];
                        assert_eq!(
                            got.to_bits(),
                            want.to_bits(),
                            "k {k} s {stride} at {oy},{ox}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn a_tie_sends_the_gradient_to_the_first_maximum_only() {
        let dev = Device::Cpu;
        let x =
            Var::from_tensor(&Tensor::new(&[[[[1f64, 1.0], [1.0, 1.0]]]], &dev).unwrap()).unwrap();
        let y = max_pool2d(x.as_tensor(), 2, 2, 0).unwrap();
        let g = y.sum_all().unwrap().backward().unwrap();
        let g: Vec<f64> = g.get(&x).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(g, vec![1.0, 0.0, 0.0, 0.0]);
    }
}
