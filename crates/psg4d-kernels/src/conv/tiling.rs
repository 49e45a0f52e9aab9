//! The convolution's passes over cache-sized tiles of output rows:
//! forward (with a fused bias, residual and ReLU epilogue), the input
//! gradient and the kernel gradient, spread over images or GEMM rows.

use super::*;
use candle_core::{backend::BackendStorage, CpuStorage, Layout, Result};
use rayon::prelude::*;

/// `(images at a time, GEMM threads)`: images in parallel when there are
/// enough of them, else every thread on each GEMM.
pub(super) fn split(b: usize) -> (usize, usize) {
    let t = threads();
    if b >= t {
        (t, 1)
    } else {
        (1, t)
    }
}

/// Runs `f(image index, its output chunk, a scratch buffer)` over the
/// `chunk`-sized pieces of `out`, in parallel when `parallel`; each thread
/// keeps one scratch buffer.
pub(super) fn each_image<T: Float>(
    out: &mut [T],
    chunk: usize,
    parallel: bool,
    f: impl Fn((usize, &mut [T]), &mut Vec<T>) + Sync,
) {
    if parallel {
        out.par_chunks_mut(chunk)
            .enumerate()
            .for_each(|item| T::with_scratch(|col| f(item, col)));
    } else {
        T::with_scratch(|col| {
            for item in out.chunks_mut(chunk).enumerate() {
                f(item, col);
            }
        });
    }
}

/// Runs `f(item)` for `0..n`, over the threads when `parallel`, each
/// call with this thread's scratch buffer.
pub(super) fn each_item<T: Float>(n: usize, parallel: bool, f: impl Fn(usize, &mut Vec<T>) + Sync) {
    if parallel && n > 1 && threads() > 1 {
        (0..n)
            .into_par_iter()
            .for_each(|i| T::with_scratch(|col| f(i, col)));
    } else {
        T::with_scratch(|col| (0..n).for_each(|i| f(i, col)));
    }
}

/// The right-hand side of tile `rows`' GEMM (`ckk × (y1 − y0)·ow`): the
/// image itself for a pointwise convolution, else its im2col block in
/// `col`.
pub(super) fn tile_columns<T: Float>(
    xb: &[T],
    g: &Geom,
    rows: (usize, usize),
    col: &mut Vec<T>,
) -> Mat<T> {
    if g.pointwise() {
        return Mat::columns_from(xb, g.ohw(), rows.0 * g.ow);
    }
    let n = (rows.1 - rows.0) * g.ow;
    if col.len() < g.ckk() * n {
        col.resize(g.ckk() * n, T::default());
    }
    im2col_rows(xb, g, rows, col);
    Mat::rows(col, n)
}

/// What [`forward`] applies to each image's output in place: a bias per
/// output channel, then a ReLU.
pub struct Epilogue<'a> {
    pub bias: Option<&'a [f64]>,
    pub relu: bool,
}

/// One GEMM per tile of output rows of each image (im2col of just that
/// tile, so its columns stay in cache), the tiles over the threads, the
/// bias, the residual `skip` (the output's shape) and the ReLU applied to
/// each tile as it is finished, in that order.
pub fn forward<T: Float>(x: &[T], k: &[T], g: &Geom, epi: &Epilogue, skip: Option<&[T]>) -> Vec<T> {
    let (ckk, ohw, chw) = (g.ckk(), g.ohw(), g.cin * g.h * g.w);
    let mut out = vec![T::default(); g.b * g.cout * ohw];
    let bias: Option<Vec<T>> = epi.bias.map(|b| b.iter().map(|&v| T::of_f64(v)).collect());
    let tiles = g.tiles();
    let dst = Shared(out.as_mut_ptr());
    each_item(g.b * tiles, g.macs() >= PAR_MIN_MACS, |item, col| {
        let (bi, rows) = (item / tiles, g.tile(item % tiles));
        let (p0, n) = (rows.0 * g.ow, (rows.1 - rows.0) * g.ow);
        let rhs = tile_columns(&x[bi * chw..(bi + 1) * chw], g, rows, col);
        let base = bi * g.cout * ohw + p0;
        // SAFETY: tile `item` writes only columns `p0..p0 + n` of image
        // `bi`'s `cout` rows, which no other tile touches.
        unsafe {
            matmul_to(
                dst.at(base),
                ohw,
                (g.cout, n, ckk),
                Mat::rows(k, ckk),
                rhs,
                false,
                1,
            );
        }
        if bias.is_some() || epi.relu || skip.is_some() {
            for c in 0..g.cout {
                let at = base + c * ohw;
                // SAFETY: as above, one row's piece of this tile.
                let row = unsafe { std::slice::from_raw_parts_mut(dst.at(at), n) };
                let b = bias.as_ref().map(|b| b[c]);
                let sk = skip.map(|s| &s[at..at + n]);
                for (j, v) in row.iter_mut().enumerate() {
                    if let Some(b) = b {
                        *v += b;
                    }
                    if let Some(s) = sk {
                        *v += s[j];
                    }
                    if epi.relu {
                        *v = relu(*v);
                    }
                }
            }
        }
    });
    out
}

/// `dX = col2im(Wᵀ·dY)` for every image, tile by tile (the tiles of one
/// image add into overlapping input rows, so they run in order).
pub fn backward_input<T: Float>(dy: &[T], k: &[T], g: &Geom) -> Vec<T> {
    let (ckk, ohw, chw) = (g.ckk(), g.ohw(), g.cin * g.h * g.w);
    let mut dx = vec![T::default(); g.b * chw];
    let (par_images, gemm_threads) = split(g.b);
    each_image(&mut dx, chw, par_images > 1, |(bi, d), col| {
        let lhs = Mat::transposed(k, ckk);
        let dyb = &dy[bi * g.cout * ohw..(bi + 1) * g.cout * ohw];
        if g.pointwise() {
            let rhs = Mat::rows(dyb, ohw);
            return matmul(d, (ckk, ohw, g.cout), lhs, rhs, false, gemm_threads);
        }
        for rows in g.back_tiles() {
            let n = (rows.1 - rows.0) * g.ow;
            if col.len() < ckk * n {
                col.resize(ckk * n, T::default());
            }
            let rhs = Mat::columns_from(dyb, ohw, rows.0 * g.ow);
            matmul(col, (ckk, n, g.cout), lhs, rhs, false, gemm_threads);
            col2im_rows(col, g, rows, d);
        }
    });
    dx
}

/// Images per partial sum of [`backward_kernel`]: a fixed number, so the
/// order of the additions (and the bits) does not depend on the threads.
pub(super) const KERNEL_GRAD_GROUP: usize = 2;

/// `dW = Σ_b Σ_tiles dY_tile · col_tileᵀ`: the images in fixed groups of
/// [`KERNEL_GRAD_GROUP`], each group's sum accumulated in order on one
/// thread, the groups' sums added in order (the same bits on any number
/// of threads).
pub fn backward_kernel<T: Float>(x: &[T], dy: &[T], g: &Geom) -> Vec<T> {
    let (ckk, ohw, chw) = (g.ckk(), g.ohw(), g.cin * g.h * g.w);
    let groups = g.b.div_ceil(KERNEL_GRAD_GROUP);
    let gemm_threads = if groups >= threads() { 1 } else { threads() };
    let group = |gi: usize, col: &mut Vec<T>| {
        let mut dw = vec![T::default(); g.cout * ckk];
        let mut first = true;
        for bi in gi * KERNEL_GRAD_GROUP..((gi + 1) * KERNEL_GRAD_GROUP).min(g.b) {
            let xb = &x[bi * chw..(bi + 1) * chw];
            let dyb = &dy[bi * g.cout * ohw..(bi + 1) * g.cout * ohw];
            for rows in g.back_tiles() {
                let (p0, n) = (rows.0 * g.ow, (rows.1 - rows.0) * g.ow);
                let cols = tile_columns(xb, g, rows, col);
                matmul(
                    &mut dw,
                    (g.cout, ckk, n),
                    Mat::columns_from(dyb, ohw, p0),
                    cols.t(),
                    !first,
                    gemm_threads,
                );
                first = false;
            }
        }
        dw
    };
    let parts: Vec<Vec<T>> = if groups > 1 && gemm_threads == 1 {
        (0..groups)
            .into_par_iter()
            .map(|gi| T::with_scratch(|col| group(gi, col)))
            .collect()
    } else {
        T::with_scratch(|col| (0..groups).map(|gi| group(gi, col)).collect())
    };
    let mut it = parts.into_iter();
    let Some(mut dw) = it.next() else {
        return vec![T::default(); g.cout * ckk];
    };
    for p in it {
        for (a, b) in dw.iter_mut().zip(p) {
            *a += b;
        }
    }
    dw
}

/// Runs `f` on the two operands as f32 or f64 slices.
pub fn dispatch(
    name: &str,
    s1: &CpuStorage,
    l1: &Layout,
    s2: &CpuStorage,
    l2: &Layout,
    f32f: impl FnOnce(&[f32], &[f32]) -> Vec<f32>,
    f64f: impl FnOnce(&[f64], &[f64]) -> Vec<f64>,
) -> Result<CpuStorage> {
    match (s1, s2) {
        (CpuStorage::F32(a), CpuStorage::F32(b)) => Ok(f32::storage(f32f(
            crate::contiguous(a, l1, name)?,
            crate::contiguous(b, l2, name)?,
        ))),
        (CpuStorage::F64(a), CpuStorage::F64(b)) => Ok(f64::storage(f64f(
            crate::contiguous(a, l1, name)?,
            crate::contiguous(b, l2, name)?,
        ))),
        _ => candle_core::bail!(
            "{name}: expected two f32 or two f64 tensors, got {:?} and {:?}",
            s1.dtype(),
            s2.dtype()
        ),
    }
}

/// No bias, no ReLU.
pub const NONE: Epilogue<'static> = Epilogue {
    bias: None,
    relu: false,
};
