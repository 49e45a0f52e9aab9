//! Sparse 3-D convolution as our own op: for each block of output rows and
//! each kernel offset, gather the input rows that feed it, one GEMM with
//! that offset's `cin × cout` weight, and add the result into the block.
//! Backward: the input gradient is the same gather → GEMM → add over the
//! rule book's reverse table with the weights transposed; the weight
//! gradient of offset `t` is `X[inputs of t]ᵀ · dY[outputs of t]`,
//! accumulated over chunks of its pairs. Blocks with many active entries
//! run one GEMM over their whole column matrix instead. Blocks of output rows (forward, input gradient) and
//! offsets (weight gradient) run in parallel; no two threads write the
//! same row.
//!
//! The weight is `volume × cin × cout` (offset `t` of the rule book, x
//! slowest). Submanifold, strided and inverse convolutions are the same op
//! over different rule books ([`super::Sites::submanifold`],
//! [`super::Sites::downsample`], [`super::Rulebook::transposed`]).

use super::coords::{Rulebook, NONE};
use super::simd;
use crate::conv::{dispatch, matmul, Float, Mat};
use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Tensor};
use rayon::prelude::*;
use std::sync::Arc;

/// Output rows per work item of the forward pass and the input gradient.
const BLOCK: usize = 256;

/// From this share of active (output, offset) entries in a block on, the
/// forward pass builds the block's whole column matrix (zeros for the
/// missing neighbours) and runs one GEMM with all offsets' weights,
/// instead of one small GEMM per offset: more multiply-adds, fewer and
/// larger GEMMs. Measured on `benches/sparse.rs`: the strided 2³ layer
/// (half its entries active) ran 2.6× slower than a dense GEMM over the
/// same sites per offset; sub-manifold layers (a third active) are faster
/// per offset.
const DENSE_BLOCK_SHARE: f64 = 0.45;

/// `out (rows × cout) = Σ_t gather(x, table[·, t]) · w_t`, where `x` has
/// `cin` columns and `w_t` is `cin × cout` row-major; with `transpose`,
/// `w_t` is stored `cout × cin` row-major and read as its transpose (the
/// input gradient, where the roles of the channel counts swap).
fn gather_gemm<T: Float>(
    x: &[T],
    cin: usize,
    w: &[T],
    cout: usize,
    table: &[u32],
    volume: usize,
    transpose: bool,
) -> Vec<T> {
    let rows = table.len() / volume.max(1);
    let wt = cin * cout;
    zeroed_blocks(
        rows * cout,
        BLOCK * cout,
        || (Vec::new(), Vec::new(), Vec::new()),
        |(sel, buf, tmp): &mut (Vec<usize>, Vec<T>, Vec<T>), b, block| {
            let r0 = b * BLOCK;
            let n = block.len() / cout;
            let entries = &table[r0 * volume..(r0 + n) * volume];
            let active = entries.iter().filter(|&&i| i != NONE).count();
            if !transpose && active as f64 >= DENSE_BLOCK_SHARE * entries.len() as f64 {
                // The block's column matrix, n × (volume · cin), times the
                // weight read as (volume · cin) × cout.
                let k = volume * cin;
                buf.clear();
                buf.resize(n * k, T::default());
                for (r, row) in buf.chunks_exact_mut(k).enumerate() {
                    for t in 0..volume {
                        let i = entries[r * volume + t];
                        if i != NONE {
                            let i = i as usize;
                            row[t * cin..(t + 1) * cin].copy_from_slice(&x[i * cin..(i + 1) * cin]);
                        }
                    }
                }
                matmul(
                    block,
                    (n, cout, k),
                    Mat::rows(buf, k),
                    Mat::rows(w, cout),
                    false,
                    1,
                );
                return;
            }
            for t in 0..volume {
                sel.clear();
                buf.clear();
                for r in 0..n {
                    let i = entries[r * volume + t];
                    if i != NONE {
                        sel.push(r);
                        let i = i as usize;
                        buf.extend_from_slice(&x[i * cin..(i + 1) * cin]);
                    }
                }
                let m = sel.len();
                if m == 0 {
                    continue;
                }
                let wk = &w[t * wt..(t + 1) * wt];
                let rhs = if transpose {
                    Mat::transposed(wk, cin)
                } else {
                    Mat::rows(wk, cout)
                };
                tmp.resize(m * cout, T::default());
                matmul(tmp, (m, cout, cin), Mat::rows(buf, cin), rhs, false, 1);
                for (j, &r) in sel.iter().enumerate() {
                    for (d, &v) in block[r * cout..(r + 1) * cout]
                        .iter_mut()
                        .zip(&tmp[j * cout..(j + 1) * cout])
                    {
                        *d += v;
                    }
                }
            }
        },
    )
}

/// Whether the kernels of [`simd`] run for `cout` output channels.
fn use_simd(cout: usize) -> bool {
    crate::kernels().simd && simd::available(cout)
}

/// Whether the forward pass (or input gradient) runs [`simd::pair_rows`]
/// (each offset's weight tile in registers over its pair list) rather than
/// [`simd::rows`]: for the 2³ rule books of strided and inverse layers,
/// where most (row, offset) entries are empty (`benches/sparse.rs`).
fn use_pair_kernel(volume: usize, cin: usize, cout: usize) -> bool {
    volume < 27 && simd::pairs_available(cin, cout)
}

/// The forward pass (or the input gradient, given transposed weights and
/// the reverse table) in single precision: [`simd::pair_rows`] or
/// [`simd::rows`] per block where they run, else [`gather_gemm`]. `pairs`
/// lists each offset's `(row of the result, row of x)` pairs, by the
/// first.
fn forward_f32(
    x: &[f32],
    cin: usize,
    w: &[f32],
    cout: usize,
    table: &[u32],
    pairs: &[Vec<(u32, u32)>],
) -> Vec<f32> {
    let volume = pairs.len();
    if !use_simd(cout) {
        return gather_gemm(x, cin, w, cout, table, volume, false);
    }
    let rows = table.len() / volume.max(1);
    let by_pairs = use_pair_kernel(volume, cin, cout);
    zeroed_blocks(
        rows * cout,
        BLOCK * cout,
        || (),
        |_, b, block| {
            let n = block.len() / cout;
            let r0 = b * BLOCK;
            if by_pairs {
                let cut: Vec<&[(u32, u32)]> = pairs
                    .iter()
                    .map(|p| {
                        let lo = p.partition_point(|q| (q.0 as usize) < r0);
                        let hi = p.partition_point(|q| (q.0 as usize) < r0 + n);
                        &p[lo..hi]
                    })
                    .collect();
                simd::pair_rows(block, r0, x, cin, w, &cut);
            } else {
                let entries = &table[r0 * volume..(r0 + n) * volume];
                simd::rows(block, x, cin, w, entries, volume);
            }
        },
    )
}

/// A vector of `len` zeros, each `chunk` of it zeroed and then handed to
/// `fill` (with its index, and scratch space made by `init` once per
/// rayon work split) on one of rayon's threads. Zeroing each block
/// on the thread that fills it, while it sits in that core's cache, saves
/// the serial memset (and page faults) of a zeroed allocation: on
/// `benches/sparse.rs` that memset was 13 % of the strided layer's `perf`
/// samples, and without it the strided and inverse forwards went from
/// 1.41 to 0.86 ms and from 1.21 to 0.71 ms.
fn zeroed_blocks<T: Float, S>(
    len: usize,
    chunk: usize,
    init: impl Fn() -> S + Sync + Send,
    fill: impl Fn(&mut S, usize, &mut [T]) + Sync + Send,
) -> Vec<T> {
    let mut out: Vec<T> = Vec::with_capacity(len);
    out.spare_capacity_mut()[..len]
        .par_chunks_mut(chunk.max(1))
        .enumerate()
        .for_each_init(init, |scratch, (b, block)| {
            for v in block.iter_mut() {
                v.write(T::default());
            }
            // SAFETY: every element of `block` was initialised just above,
            // and `MaybeUninit<T>` has the layout of `T`.
            let block = unsafe { &mut *(block as *mut [std::mem::MaybeUninit<T>] as *mut [T]) };
            fill(scratch, b, block);
        });
    // SAFETY: the chunks above cover the first `len` elements, and each
    // was initialised.
    unsafe { out.set_len(len) };
    out
}

/// The input gradient (`dy` with `cout` columns → `n_in × cin`) in single
/// precision: [`forward_f32`] over the reverse table with each offset's
/// weight transposed to `cout × cin`, else [`gather_gemm`].
fn input_grad_f32(dy: &[f32], cout: usize, w: &[f32], cin: usize, r: &Rulebook) -> Vec<f32> {
    if !use_simd(cin) {
        return gather_gemm(dy, cout, w, cin, r.in_nbr(), r.volume(), true);
    }
    let mut wt = vec![0f32; w.len()];
    for (src, dst) in w
        .chunks_exact(cin * cout)
        .zip(wt.chunks_exact_mut(cin * cout))
    {
        for a in 0..cin {
            for b in 0..cout {
                dst[b * cin + a] = src[a * cout + b];
            }
        }
    }
    forward_f32(dy, cout, &wt, cin, r.in_nbr(), r.rev_pairs())
}

/// The weight gradient in single precision: [`simd::weight_rows`] per
/// offset where it runs, else [`weight_grad`].
fn weight_grad_f32(x: &[f32], cin: usize, dy: &[f32], cout: usize, r: &Rulebook) -> Vec<f32> {
    if !use_simd(cout) {
        return weight_grad(x, cin, dy, cout, r);
    }
    let parts: Vec<Vec<f32>> = (0..r.volume())
        .into_par_iter()
        .map(|t| {
            let mut dw = vec![0f32; cin * cout];
            simd::weight_rows(&mut dw, x, cin, dy, r.pairs(t));
            dw
        })
        .collect();
    parts.concat()
}

/// `dW_t = X[inputs of t]ᵀ · dY[outputs of t]` for every offset.
fn weight_grad<T: Float>(x: &[T], cin: usize, dy: &[T], cout: usize, rules: &Rulebook) -> Vec<T> {
    let parts: Vec<Vec<T>> = (0..rules.volume())
        .into_par_iter()
        .map_init(
            || (Vec::new(), Vec::new()),
            |(a, g): &mut (Vec<T>, Vec<T>), t| {
                let pairs = rules.pairs(t);
                let mut dw = vec![T::default(); cin * cout];
                // In chunks, so the gathered rows stay in cache.
                for chunk in pairs.chunks(BLOCK) {
                    a.clear();
                    g.clear();
                    for &(o, i) in chunk {
                        let (o, i) = (o as usize, i as usize);
                        a.extend_from_slice(&x[i * cin..(i + 1) * cin]);
                        g.extend_from_slice(&dy[o * cout..(o + 1) * cout]);
                    }
                    matmul(
                        &mut dw,
                        (cin, cout, chunk.len()),
                        Mat::transposed(a, cin),
                        Mat::rows(g, cout),
                        true,
                        1,
                    );
                }
                dw
            },
        )
        .collect();
    parts.concat()
}

fn check(rules: &Rulebook, x: &[usize], w: &[usize], rows: usize, what: &str) -> Result<()> {
    let (&[n, cin], &[v, wcin, _]) = (x, w) else {
        candle_core::bail!(
            "{what}: expected an N×C feature matrix and a volume×Cin×Cout weight, got {x:?} and {w:?}"
        );
    };
    if n != rows || v != rules.volume() || wcin != cin {
        candle_core::bail!(
            "{what}: features {x:?} and weight {w:?} do not fit the rule book ({rows} rows, {} offsets)",
            rules.volume()
        );
    }
    Ok(())
}

/// The forward op: `(features n_in × cin, weight volume × cin × cout) →
/// n_out × cout`.
struct SparseConvOp(Arc<Rulebook>);

impl CustomOp2 for SparseConvOp {
    fn name(&self) -> &'static str {
        "psg4d-sparse-conv3d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let r = &self.0;
        check(r, l1.dims(), l2.dims(), r.n_in(), self.name())?;
        let (cin, cout) = (l2.dims()[1], l2.dims()[2]);
        let v = r.volume();
        let out = dispatch(
            self.name(),
            s1,
            l1,
            s2,
            l2,
            |x, w| forward_f32(x, cin, w, cout, r.out_nbr(), r.all_pairs()),
            |x, w| gather_gemm(x, cin, w, cout, r.out_nbr(), v, false),
        )?;
        Ok((out, Shape::from((r.n_out(), cout))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (dx, dw) = sparse_conv_grads(x, w, dy, &self.0)?;
        Ok((Some(dx), Some(dw)))
    }
}

/// `(dY n_out × cout, weight) → dX n_in × cin`.
struct InputGrad(Arc<Rulebook>);

impl CustomOp2 for InputGrad {
    fn name(&self) -> &'static str {
        "psg4d-sparse-conv3d-input-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let r = &self.0;
        let &[v, cin, cout] = l2.dims() else {
            candle_core::bail!("{}: weight {:?}", self.name(), l2.dims());
        };
        if l1.dims() != [r.n_out(), cout] || v != r.volume() {
            candle_core::bail!(
                "{}: output gradient {:?}, expected [{}, {cout}]",
                self.name(),
                l1.dims(),
                r.n_out()
            );
        }
        // Here the "input" has cout channels and the "output" cin.
        let out = dispatch(
            self.name(),
            s1,
            l1,
            s2,
            l2,
            |dy, w| input_grad_f32(dy, cout, w, cin, r),
            |dy, w| gather_gemm(dy, cout, w, cin, r.in_nbr(), v, true),
        )?;
        Ok((out, Shape::from((r.n_in(), cin))))
    }
}

/// `(features, dY) → dW`.
struct WeightGrad(Arc<Rulebook>, Vec<usize>);

impl CustomOp2 for WeightGrad {
    fn name(&self) -> &'static str {
        "psg4d-sparse-conv3d-weight-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let r = &self.0;
        check(r, l1.dims(), &self.1, r.n_in(), self.name())?;
        let (cin, cout) = (self.1[1], self.1[2]);
        if l2.dims() != [r.n_out(), cout] {
            candle_core::bail!(
                "{}: output gradient {:?}, expected [{}, {cout}]",
                self.name(),
                l2.dims(),
                r.n_out()
            );
        }
        let out = dispatch(
            self.name(),
            s1,
            l1,
            s2,
            l2,
            |x, dy| weight_grad_f32(x, cin, dy, cout, r),
            |x, dy| weight_grad(x, cin, dy, cout, r),
        )?;
        Ok((out, Shape::from(self.1.clone())))
    }
}

/// `features (n_in × cin)`, `weight (volume × cin × cout)` → `n_out ×
/// cout` under `rules`, differentiable in both. Our kernels on CPU tensors
/// of f32 or f64 ([`crate::conv::ours`]), else [`sparse_conv_candle`].
pub fn sparse_conv(features: &Tensor, weight: &Tensor, rules: &Arc<Rulebook>) -> Result<Tensor> {
    if !crate::conv::ours(features) {
        return sparse_conv_candle(features, weight, rules);
    }
    features
        .contiguous()?
        .apply_op2(&weight.contiguous()?, SparseConvOp(rules.clone()))
}

/// [`sparse_conv`] from candle's ops (any device, differentiable): per
/// kernel offset, the input rows of its pairs times the offset's weight,
/// added into the output rows. The same values up to the order of the
/// additions (test).
pub fn sparse_conv_candle(
    features: &Tensor,
    weight: &Tensor,
    rules: &Arc<Rulebook>,
) -> Result<Tensor> {
    let (dev, cout) = (features.device(), weight.dim(2)?);
    let mut out = Tensor::zeros((rules.n_out(), cout), features.dtype(), dev)?;
    for t in 0..rules.volume() {
        let pairs = rules.pairs(t);
        if pairs.is_empty() {
            continue;
        }
        let rows = |f: fn(&(u32, u32)) -> u32| {
            Tensor::from_vec(pairs.iter().map(f).collect::<Vec<u32>>(), pairs.len(), dev)
        };
        let (to, from) = (rows(|p| p.0)?, rows(|p| p.1)?);
        let y = features.index_select(&from, 0)?.matmul(&weight.get(t)?)?;
        out = out.index_add(&to, &y, 0)?;
    }
    Ok(out)
}

/// The gradients `(d features, d weight)` of [`sparse_conv`] for the
/// output gradient `dy` (`n_out × cout`): what its backward pass runs.
pub fn sparse_conv_grads(
    features: &Tensor,
    weight: &Tensor,
    dy: &Tensor,
    rules: &Arc<Rulebook>,
) -> Result<(Tensor, Tensor)> {
    let dy = dy.contiguous()?;
    let dx = dy.apply_op2_no_bwd(&weight.contiguous()?, &InputGrad(rules.clone()))?;
    let dw = features
        .contiguous()?
        .apply_op2_no_bwd(&dy, &WeightGrad(rules.clone(), weight.dims().to_vec()))?;
    Ok((dx, dw))
}
