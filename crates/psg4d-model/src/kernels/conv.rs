//! 2-D convolution (NCHW, groups 1) as our own op: im2col and one GEMM per
//! image forward; backward as two GEMMs, `dW = Σ dY·colᵀ` and
//! `dX = col2im(Wᵀ·dY)`.
//!
//! Why not candle's: on CPU its input gradient is a transposed convolution
//! computed as one scalar dot product per output pixel, its weight gradient
//! a convolution whose kernel is the whole output map (together about 75 %
//! of a `cpu_small` training step), and it derives the transposed
//! convolution's output padding from the height alone, so a stride-2
//! convolution over a map whose height and width differ in parity gets a
//! gradient of the wrong width (training at 240×320 failed with `shape
//! mismatch in add, lhs: [4, 64, 15, 20], rhs: [4, 64, 15, 19]`).
//!
//! Work is spread over the images of the batch when there are at least as
//! many images as threads, else over the rows of each GEMM. A 1×1
//! convolution with stride 1 and no padding skips im2col.

use candle_core::{
    backend::BackendStorage, CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Result, Shape,
    Tensor,
};
use rayon::prelude::*;

/// Stride, padding and dilation, the same along both axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvParams {
    pub stride: usize,
    pub padding: usize,
    pub dilation: usize,
}

impl Default for ConvParams {
    fn default() -> Self {
        ConvParams {
            stride: 1,
            padding: 0,
            dilation: 1,
        }
    }
}

/// Sizes of one convolution.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Geom {
    pub(crate) b: usize,
    cin: usize,
    h: usize,
    w: usize,
    pub(crate) cout: usize,
    kh: usize,
    kw: usize,
    oh: usize,
    ow: usize,
    p: ConvParams,
}

impl Geom {
    pub(crate) fn new(x: &[usize], k: &[usize], p: ConvParams) -> Result<Geom> {
        let (&[b, cin, h, w], &[cout, kcin, kh, kw]) = (x, k) else {
            candle_core::bail!(
                "conv2d: expected a B×C×H×W input and an O×C×kh×kw kernel, got {x:?} and {k:?}"
            );
        };
        if cin != kcin {
            candle_core::bail!("conv2d: input has {cin} channels, kernel expects {kcin}");
        }
        if p.stride == 0 || p.dilation == 0 {
            candle_core::bail!("conv2d: stride and dilation must be positive, got {p:?}");
        }
        let out = |n: usize, k: usize| -> Result<usize> {
            let span = p.dilation * (k - 1) + 1;
            if n + 2 * p.padding < span {
                candle_core::bail!(
                    "conv2d: input {x:?} with padding {} is smaller than the kernel {k:?}",
                    p.padding
                );
            }
            Ok((n + 2 * p.padding - span) / p.stride + 1)
        };
        Ok(Geom {
            b,
            cin,
            h,
            w,
            cout,
            kh,
            kw,
            oh: out(h, kh)?,
            ow: out(w, kw)?,
            p,
        })
    }

    /// Rows of the column matrix: `cin·kh·kw`.
    fn ckk(&self) -> usize {
        self.cin * self.kh * self.kw
    }

    /// Output pixels per image.
    pub(crate) fn ohw(&self) -> usize {
        self.oh * self.ow
    }

    /// The output's shape.
    pub(crate) fn out_dims(&self) -> [usize; 4] {
        [self.b, self.cout, self.oh, self.ow]
    }

    /// That `dims` is this convolution's output shape (of a gradient).
    fn check_output(&self, dims: &[usize]) -> Result<()> {
        let want = [self.b, self.cout, self.oh, self.ow];
        if dims != want {
            candle_core::bail!("conv2d backward: output gradient {dims:?}, expected {want:?}");
        }
        Ok(())
    }

    fn pointwise(&self) -> bool {
        self.kh == 1 && self.kw == 1 && self.p.stride == 1 && self.p.padding == 0
    }

    /// The outputs `lo..hi` along an axis of `n` inputs whose source
    /// under kernel tap `k` is inside, and the source of output `lo`.
    #[inline]
    fn span(&self, k: usize, n: usize, outs: usize) -> (usize, usize, usize) {
        let (s, off) = (self.p.stride, k * self.p.dilation);
        let lo = self.p.padding.saturating_sub(off).div_ceil(s);
        // Largest o with o·s + off − p ≤ n − 1.
        let top = n + self.p.padding;
        let hi = if top > off {
            ((top - off - 1) / s + 1).min(outs)
        } else {
            0
        };
        let lo = lo.min(hi);
        (lo, hi, (lo * s + off).saturating_sub(self.p.padding))
    }
}

/// Element types the kernels run on.
pub trait Float: Copy + Default + Send + Sync + 'static + std::ops::AddAssign + PartialOrd {
    const ONE: Self;
    fn storage(v: Vec<Self>) -> CpuStorage;
    /// The elements of a storage of this type.
    fn elements(s: &CpuStorage) -> Option<&[Self]>;
    /// The elements of a storage of this type, to write.
    fn elements_mut(s: &mut CpuStorage) -> Option<&mut [Self]>;
    /// A CPU tensor of these values.
    fn tensor(v: Vec<Self>, dims: &[usize]) -> Result<Tensor>;
    fn of_f64(v: f64) -> Self;
    /// Runs `f` on this thread's column buffer, which keeps its size
    /// between convolutions (so it is not allocated and zeroed again for
    /// every layer of every frame); a fresh buffer when the thread's is in
    /// use further up the stack.
    fn with_scratch<R>(f: impl FnOnce(&mut Vec<Self>) -> R) -> R;
}

macro_rules! scratch {
    ($t:ty) => {
        fn with_scratch<R>(f: impl FnOnce(&mut Vec<$t>) -> R) -> R {
            thread_local! {
                static COL: std::cell::RefCell<Vec<$t>> = const { std::cell::RefCell::new(Vec::new()) };
            }
            COL.with(|c| match c.try_borrow_mut() {
                Ok(mut col) => f(&mut col),
                Err(_) => f(&mut Vec::new()),
            })
        }
    };
}

impl Float for f32 {
    const ONE: f32 = 1.0;
    fn storage(v: Vec<f32>) -> CpuStorage {
        CpuStorage::F32(v)
    }
    fn tensor(v: Vec<f32>, dims: &[usize]) -> Result<Tensor> {
        Tensor::from_vec(v, dims, &candle_core::Device::Cpu)
    }
    fn elements(s: &CpuStorage) -> Option<&[f32]> {
        match s {
            CpuStorage::F32(v) => Some(v),
            _ => None,
        }
    }
    fn elements_mut(s: &mut CpuStorage) -> Option<&mut [f32]> {
        match s {
            CpuStorage::F32(v) => Some(v),
            _ => None,
        }
    }
    fn of_f64(v: f64) -> f32 {
        v as f32
    }
    scratch!(f32);
}

impl Float for f64 {
    const ONE: f64 = 1.0;
    fn storage(v: Vec<f64>) -> CpuStorage {
        CpuStorage::F64(v)
    }
    fn tensor(v: Vec<f64>, dims: &[usize]) -> Result<Tensor> {
        Tensor::from_vec(v, dims, &candle_core::Device::Cpu)
    }
    fn elements(s: &CpuStorage) -> Option<&[f64]> {
        match s {
            CpuStorage::F64(v) => Some(v),
            _ => None,
        }
    }
    fn elements_mut(s: &mut CpuStorage) -> Option<&mut [f64]> {
        match s {
            CpuStorage::F64(v) => Some(v),
            _ => None,
        }
    }
    fn of_f64(v: f64) -> f64 {
        v
    }
    scratch!(f64);
}

/// Column-matrix elements per tile (256 KiB of f32): a tile's block of
/// the column matrix is written by im2col and read by its GEMM while it is
/// still in this core's L2 cache, instead of the whole matrix (up to
/// 12 MB for the 7×7 stem) going out to memory and back.
#[cfg(not(test))]
const TILE_ELEMS: usize = 1 << 16;
/// This crate's unit tests use small tiles, so that the small shapes they
/// check against candle, PyTorch and finite differences span many tiles.
#[cfg(test)]
const TILE_ELEMS: usize = 1 << 9;

/// Multiply-adds below which a convolution (or a GEMM of the inference
/// kernels) stays on one thread.
pub(crate) const PAR_MIN_MACS: usize = 1 << 20;

/// PyTorch's ReLU: `v` where it is > 0, else 0 (NaN included).
#[inline]
pub(crate) fn relu<T: Float>(v: T) -> T {
    if v.partial_cmp(&T::default()) == Some(std::cmp::Ordering::Greater) {
        v
    } else {
        T::default()
    }
}

impl Geom {
    /// Output rows per tile: as many as keep the tile's columns within
    /// [`TILE_ELEMS`], at least one. It depends on the shape only, never on
    /// the number of threads, so every result has the same bits on any
    /// number of threads.
    fn tile_rows(&self) -> usize {
        (TILE_ELEMS / (self.ckk() * self.ow).max(1)).clamp(1, self.oh.max(1))
    }

    /// Tiles per image.
    fn tiles(&self) -> usize {
        self.oh.div_ceil(self.tile_rows())
    }

    /// Tile `t`'s output rows.
    fn tile(&self, t: usize) -> (usize, usize) {
        let r = self.tile_rows();
        (t * r, ((t + 1) * r).min(self.oh))
    }

    /// The backward passes' tiles: four times as many rows (up to 1 MiB
    /// of columns), since each of their GEMMs also packs the whole kernel
    /// or reads and writes the whole kernel gradient.
    fn back_tiles(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        let r = (4 * self.tile_rows()).min(self.oh.max(1));
        (0..self.oh.div_ceil(r)).map(move |t| (t * r, ((t + 1) * r).min(self.oh)))
    }

    fn macs(&self) -> usize {
        self.b * self.cout * self.ohw() * self.ckk()
    }
}

/// The column matrix of output rows `y0..y1` of one image `x` (`cin×h×w`)
/// into `col` (`ckk × (y1 − y0)·ow`).
fn im2col_rows<T: Float>(x: &[T], g: &Geom, (y0, y1): (usize, usize), col: &mut [T]) {
    let rows = g.kh * g.kw * (y1 - y0) * g.ow;
    for (c, dst) in col[..g.cin * rows].chunks_mut(rows).enumerate() {
        im2col_channel(x, g, c, (y0, y1), dst);
    }
}

/// Input channel `c`'s `kh·kw` rows of the column matrix, for output rows
/// `y0..y1`.
fn im2col_channel<T: Float>(x: &[T], g: &Geom, c: usize, (y0, y1): (usize, usize), rows: &mut [T]) {
    let (n, s) = ((y1 - y0) * g.ow, g.p.stride);
    let plane = &x[c * g.h * g.w..(c + 1) * g.h * g.w];
    // Splitting rows by phase pays when several taps read each phase row.
    if s > 1 && g.kw > s {
        return im2col_channel_strided(plane, g, (y0, y1), rows);
    }
    for ki in 0..g.kh {
        let (ylo, yhi, iy0) = g.span(ki, g.h, g.oh);
        let (lo, hi) = (ylo.clamp(y0, y1), yhi.clamp(y0, y1));
        for kj in 0..g.kw {
            let (xlo, xhi, x0) = g.span(kj, g.w, g.ow);
            let row = (ki * g.kw + kj) * n;
            let dst = &mut rows[row..row + n];
            dst[..(lo - y0) * g.ow].fill(T::default());
            dst[(hi - y0) * g.ow..].fill(T::default());
            for oy in lo..hi {
                let iy = iy0 + (oy - ylo) * s;
                let d = &mut dst[(oy - y0) * g.ow..(oy - y0 + 1) * g.ow];
                let src = &plane[iy * g.w..(iy + 1) * g.w];
                d[..xlo].fill(T::default());
                d[xhi..].fill(T::default());
                if s == 1 {
                    d[xlo..xhi].copy_from_slice(&src[x0..x0 + (xhi - xlo)]);
                } else {
                    for (v, &x) in d[xlo..xhi].iter_mut().zip(src[x0..].iter().step_by(s)) {
                        *v = x;
                    }
                }
            }
        }
    }
}

/// [`im2col_channel`] for a stride `s > 1`: the input rows the tile reads
/// are first split by column phase (`x mod s`), so that every tap's row
/// is a contiguous copy instead of a gather of every `s`-th element.
fn im2col_channel_strided<T: Float>(
    plane: &[T],
    g: &Geom,
    (y0, y1): (usize, usize),
    rows: &mut [T],
) {
    let (n, s) = ((y1 - y0) * g.ow, g.p.stride);
    // Input rows read by output rows y0..y1 over all kernel rows.
    let first = (y0 * s).saturating_sub(g.p.padding).min(g.h);
    let last = ((y1 - 1) * s + (g.kh - 1) * g.p.dilation + 1)
        .saturating_sub(g.p.padding)
        .min(g.h);
    let wq = g.w.div_ceil(s);
    let mut phases = vec![T::default(); (last - first) * s * wq];
    for (iy, dst) in (first..last).zip(phases.chunks_exact_mut(s * wq)) {
        let src = &plane[iy * g.w..(iy + 1) * g.w];
        for (r, ph) in dst.chunks_exact_mut(wq).enumerate() {
            for (d, &v) in ph.iter_mut().zip(src.iter().skip(r).step_by(s)) {
                *d = v;
            }
        }
    }
    for ki in 0..g.kh {
        let (ylo, yhi, iy0) = g.span(ki, g.h, g.oh);
        let (lo, hi) = (ylo.clamp(y0, y1), yhi.clamp(y0, y1));
        for kj in 0..g.kw {
            let (xlo, xhi, x0) = g.span(kj, g.w, g.ow);
            let (r, j0) = (x0 % s, x0 / s);
            let row = (ki * g.kw + kj) * n;
            let dst = &mut rows[row..row + n];
            dst[..(lo - y0) * g.ow].fill(T::default());
            dst[(hi - y0) * g.ow..].fill(T::default());
            for oy in lo..hi {
                let iy = iy0 + (oy - ylo) * s;
                let d = &mut dst[(oy - y0) * g.ow..(oy - y0 + 1) * g.ow];
                let ph = &phases[((iy - first) * s + r) * wq..][..wq];
                d[..xlo].fill(T::default());
                d[xhi..].fill(T::default());
                d[xlo..xhi].copy_from_slice(&ph[j0..j0 + (xhi - xlo)]);
            }
        }
    }
}

/// Adds the column block of output rows `y0..y1` (`ckk × (y1 − y0)·ow`)
/// back into `dx` (one image, `cin×h×w`).
fn col2im_rows<T: Float>(col: &[T], g: &Geom, (y0, y1): (usize, usize), dx: &mut [T]) {
    let (n, s) = ((y1 - y0) * g.ow, g.p.stride);
    for c in 0..g.cin {
        let plane = &mut dx[c * g.h * g.w..(c + 1) * g.h * g.w];
        for ki in 0..g.kh {
            let (ylo, yhi, iy0) = g.span(ki, g.h, g.oh);
            let (lo, hi) = (ylo.clamp(y0, y1), yhi.clamp(y0, y1));
            for kj in 0..g.kw {
                let (xlo, xhi, x0) = g.span(kj, g.w, g.ow);
                let row = ((c * g.kh + ki) * g.kw + kj) * n;
                let src = &col[row..row + n];
                for oy in lo..hi {
                    let iy = iy0 + (oy - ylo) * s;
                    let r = (oy - y0) * g.ow;
                    let sr = &src[r + xlo..r + xhi];
                    let d = &mut plane[iy * g.w + x0..(iy + 1) * g.w];
                    if s == 1 {
                        // Contiguous: a plain zip, which vectorises.
                        for (v, &x) in d[..sr.len()].iter_mut().zip(sr) {
                            *v += x;
                        }
                    } else {
                        for (v, &x) in d.iter_mut().step_by(s).zip(sr) {
                            *v += x;
                        }
                    }
                }
            }
        }
    }
}

/// A row-major or transposed view of a matrix for [`matmul`].
#[derive(Clone, Copy)]
pub(crate) struct Mat<T> {
    ptr: *const T,
    rs: isize,
    cs: isize,
}

impl<T> Mat<T> {
    pub(crate) fn rows(s: &[T], cols: usize) -> Self {
        Mat {
            ptr: s.as_ptr(),
            rs: cols as isize,
            cs: 1,
        }
    }
    /// The transpose of the row-major `s` with `cols` columns.
    pub(crate) fn transposed(s: &[T], cols: usize) -> Self {
        Mat {
            ptr: s.as_ptr(),
            rs: 1,
            cs: cols as isize,
        }
    }
    /// The matrix at `s` whose element `(i, j)` is `s[i·rs + j·cs]` (the
    /// caller's `m`, `n` or `k` must keep it inside `s`).
    pub(crate) fn strided(s: &[T], rs: usize, cs: usize) -> Self {
        Mat {
            ptr: s.as_ptr(),
            rs: rs as isize,
            cs: cs as isize,
        }
    }
    /// The columns `from..` of the row-major `s` whose rows are `stride`
    /// long.
    fn columns_from(s: &[T], stride: usize, from: usize) -> Self {
        Mat {
            ptr: s[from..].as_ptr(),
            rs: stride as isize,
            cs: 1,
        }
    }
}

impl<T> Mat<T> {
    /// This matrix transposed.
    fn t(self) -> Self {
        Mat {
            ptr: self.ptr,
            rs: self.cs,
            cs: self.rs,
        }
    }
}

/// A pointer that tiles writing disjoint parts of one output share.
#[derive(Clone, Copy)]
pub(crate) struct Shared<T>(pub(crate) *mut T);
// SAFETY: only used to write disjoint elements from different threads.
unsafe impl<T> Send for Shared<T> {}
unsafe impl<T> Sync for Shared<T> {}

impl<T> Shared<T> {
    /// The element `i` places on. (A method, so that closures capture the
    /// whole `Shared`, not its raw pointer.)
    ///
    /// # Safety
    /// `i` must be inside the allocation.
    pub(crate) unsafe fn at(self, i: usize) -> *mut T {
        unsafe { self.0.add(i) }
    }
}

/// `dst (m×n, row-major) = [dst +] lhs (m×k) · rhs (k×n)`.
pub(crate) fn matmul<T: Float>(
    dst: &mut [T],
    (m, n, k): (usize, usize, usize),
    lhs: Mat<T>,
    rhs: Mat<T>,
    accumulate: bool,
    threads: usize,
) {
    assert!(dst.len() >= m * n);
    // SAFETY: `dst` holds m×n elements with rows n apart.
    unsafe {
        matmul_to(
            dst.as_mut_ptr(),
            n,
            (m, n, k),
            lhs,
            rhs,
            accumulate,
            threads,
        )
    }
}

/// [`matmul`] into `m` rows of `n` elements, `rs` apart, from `dst`.
///
/// # Safety
/// `dst` must be valid for writes of those elements, and no other thread
/// may touch them meanwhile.
pub(crate) unsafe fn matmul_to<T: Float>(
    dst: *mut T,
    rs: usize,
    (m, n, k): (usize, usize, usize),
    lhs: Mat<T>,
    rhs: Mat<T>,
    accumulate: bool,
    threads: usize,
) {
    let par = if threads > 1 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: the caller vouches for `dst`; `lhs` and `rhs` point into
    // slices that the callers size as m×k and k×n under the given strides.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            rs as isize,
            accumulate,
            lhs.ptr,
            lhs.cs,
            lhs.rs,
            rhs.ptr,
            rhs.cs,
            rhs.rs,
            T::ONE,
            T::ONE,
            false,
            false,
            false,
            par,
        )
    }
}

pub(crate) fn threads() -> usize {
    rayon::current_num_threads().max(1)
}

/// `(images at a time, GEMM threads)`: images in parallel when there are
/// enough of them, else every thread on each GEMM.
fn split(b: usize) -> (usize, usize) {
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
fn each_image<T: Float>(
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
fn each_item<T: Float>(n: usize, parallel: bool, f: impl Fn(usize, &mut Vec<T>) + Sync) {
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
fn tile_columns<T: Float>(xb: &[T], g: &Geom, rows: (usize, usize), col: &mut Vec<T>) -> Mat<T> {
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
pub(crate) struct Epilogue<'a> {
    bias: Option<&'a [f64]>,
    relu: bool,
}

/// One GEMM per tile of output rows of each image (im2col of just that
/// tile, so its columns stay in cache), the tiles over the threads, the
/// bias, the residual `skip` (the output's shape) and the ReLU applied to
/// each tile as it is finished, in that order.
pub(crate) fn forward<T: Float>(
    x: &[T],
    k: &[T],
    g: &Geom,
    epi: &Epilogue,
    skip: Option<&[T]>,
) -> Vec<T> {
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
pub(crate) fn backward_input<T: Float>(dy: &[T], k: &[T], g: &Geom) -> Vec<T> {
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
const KERNEL_GRAD_GROUP: usize = 2;

/// `dW = Σ_b Σ_tiles dY_tile · col_tileᵀ`: the images in fixed groups of
/// [`KERNEL_GRAD_GROUP`], each group's sum accumulated in order on one
/// thread, the groups' sums added in order (the same bits on any number
/// of threads).
pub(crate) fn backward_kernel<T: Float>(x: &[T], dy: &[T], g: &Geom) -> Vec<T> {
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
pub(crate) fn dispatch(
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
            super::contiguous(a, l1, name)?,
            super::contiguous(b, l2, name)?,
        ))),
        (CpuStorage::F64(a), CpuStorage::F64(b)) => Ok(f64::storage(f64f(
            super::contiguous(a, l1, name)?,
            super::contiguous(b, l2, name)?,
        ))),
        _ => candle_core::bail!(
            "{name}: expected two f32 or two f64 tensors, got {:?} and {:?}",
            s1.dtype(),
            s2.dtype()
        ),
    }
}

/// No bias, no ReLU.
pub(crate) const NONE: Epilogue<'static> = Epilogue {
    bias: None,
    relu: false,
};

/// The forward op: `(input, kernel) → output`.
struct Conv2dOp(ConvParams);

/// Inference only (no backward): `(input, kernel) → relu?(output + bias)`
/// in one pass over the output.
struct Conv2dEvalOp {
    p: ConvParams,
    bias: Option<Vec<f64>>,
    relu: bool,
}

impl Conv2dEvalOp {
    fn epilogue(&self) -> Epilogue<'_> {
        Epilogue {
            bias: self.bias.as_deref(),
            relu: self.relu,
        }
    }
}

impl CustomOp2 for Conv2dEvalOp {
    fn name(&self) -> &'static str {
        "psg4d-conv2d-eval"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        run_forward(self.name(), (s1, l1), (s2, l2), self.p, &self.epilogue())
    }
}

/// Inference with a residual (no backward): `(input, kernel, skip) →
/// relu?(output + bias + skip)` in one pass over the output.
struct Conv2dEvalResidualOp(Conv2dEvalOp);

impl CustomOp3 for Conv2dEvalResidualOp {
    fn name(&self) -> &'static str {
        "psg4d-conv2d-eval-residual"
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
        let g = Geom::new(l1.dims(), l2.dims(), self.0.p)?;
        if self.0.bias.as_ref().is_some_and(|b| b.len() != g.cout) {
            candle_core::bail!("{name}: a bias per output channel ({}) expected", g.cout);
        }
        if l3.dims() != g.out_dims() {
            candle_core::bail!(
                "{name}: residual {:?}, expected the output's shape {:?}",
                l3.dims(),
                g.out_dims()
            );
        }
        let epi = self.0.epilogue();
        let out = super::dispatch3(
            name,
            (s1, l1),
            (s2, l2),
            (s3, l3),
            |x, k, r| forward(x, k, &g, &epi, Some(r)),
            |x, k, r| forward(x, k, &g, &epi, Some(r)),
        )?;
        Ok((out, Shape::from(&g.out_dims())))
    }
}

/// The forward pass of both ops on candle's storages.
fn run_forward(
    name: &str,
    (s1, l1): (&CpuStorage, &Layout),
    (s2, l2): (&CpuStorage, &Layout),
    p: ConvParams,
    epi: &Epilogue,
) -> Result<(CpuStorage, Shape)> {
    let g = Geom::new(l1.dims(), l2.dims(), p)?;
    if epi.bias.is_some_and(|b| b.len() != g.cout) {
        candle_core::bail!("{name}: a bias per output channel ({}) expected", g.cout);
    }
    let out = dispatch(
        name,
        s1,
        l1,
        s2,
        l2,
        |x, k| forward(x, k, &g, epi, None),
        |x, k| forward(x, k, &g, epi, None),
    )?;
    Ok((out, Shape::from((g.b, g.cout, g.oh, g.ow))))
}

impl CustomOp2 for Conv2dOp {
    fn name(&self) -> &'static str {
        "psg4d-conv2d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        run_forward(self.name(), (s1, l1), (s2, l2), self.0, &NONE)
    }

    fn bwd(
        &self,
        x: &Tensor,
        k: &Tensor,
        _res: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        grads(self.0, x, k, &dy.contiguous()?)
    }
}

/// `(dX, dW)` of a convolution from its output's gradient (contiguous),
/// each only where the graph needs it: an input image or a frozen kernel
/// (no variable behind it) gets none, which skips that GEMM (and the
/// col2im of the input gradient) and candle's accumulation of it.
fn grads(
    p: ConvParams,
    x: &Tensor,
    k: &Tensor,
    dy: &Tensor,
) -> Result<(Option<Tensor>, Option<Tensor>)> {
    let dx = if x.track_op() {
        Some(dy.apply_op2_no_bwd(
            k,
            &InputGrad {
                p,
                x_dims: x.dims().to_vec(),
            },
        )?)
    } else {
        None
    };
    let dk = if k.track_op() {
        Some(x.apply_op2_no_bwd(
            dy,
            &KernelGrad {
                p,
                k_dims: k.dims().to_vec(),
            },
        )?)
    } else {
        None
    };
    Ok((dx, dk))
}

/// The forward op with a bias: `(input, kernel, bias) → output + bias`,
/// the bias added in the output pass (no broadcast node, so no separate
/// pass forward and no reduction and gradient copy backward).
struct Conv2dBiasOp(ConvParams);

impl CustomOp3 for Conv2dBiasOp {
    fn name(&self) -> &'static str {
        "psg4d-conv2d-bias"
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
        let bias: Vec<f64> = match s3 {
            CpuStorage::F32(v) => super::contiguous(v, l3, self.name())?
                .iter()
                .map(|&b| b as f64)
                .collect(),
            CpuStorage::F64(v) => super::contiguous(v, l3, self.name())?.to_vec(),
            _ => candle_core::bail!("{}: expected an f32 or f64 bias", self.name()),
        };
        let epi = Epilogue {
            bias: Some(&bias),
            relu: false,
        };
        run_forward(self.name(), (s1, l1), (s2, l2), self.0, &epi)
    }

    fn bwd(
        &self,
        x: &Tensor,
        k: &Tensor,
        bias: &Tensor,
        _res: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let dy = dy.contiguous()?;
        let (dx, dk) = grads(self.0, x, k, &dy)?;
        let db = if bias.track_op() {
            Some(dy.apply_op1_no_bwd(&BiasGrad)?)
        } else {
            None
        };
        Ok((dx, dk, db))
    }
}

/// `dY (B×C×H×W) → dBias (C)`: each channel's sum (in f64), over channels
/// in parallel.
struct BiasGrad;

fn channel_sums<T: super::norm::Real>(dy: &[T], dims: &[usize]) -> Vec<T> {
    let (b, c) = (dims[0], dims[1]);
    let hw: usize = dims[2..].iter().product();
    (0..c)
        .into_par_iter()
        .map(|ch| {
            let mut s = 0f64;
            for bi in 0..b {
                for &v in &dy[(bi * c + ch) * hw..(bi * c + ch + 1) * hw] {
                    s += v.to_f64();
                }
            }
            T::of_f64(s)
        })
        .collect()
}

impl CustomOp1 for BiasGrad {
    fn name(&self) -> &'static str {
        "psg4d-conv2d-bias-grad"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let dims = l.dims();
        if dims.len() < 2 {
            candle_core::bail!("{}: expected B×C×…, got {dims:?}", self.name());
        }
        let out = match s {
            CpuStorage::F32(v) => {
                f32::storage(channel_sums(super::contiguous(v, l, self.name())?, dims))
            }
            CpuStorage::F64(v) => {
                f64::storage(channel_sums(super::contiguous(v, l, self.name())?, dims))
            }
            _ => candle_core::bail!("{}: expected f32 or f64", self.name()),
        };
        Ok((out, Shape::from(dims[1])))
    }
}

/// `(dY, kernel) → dX`.
struct InputGrad {
    p: ConvParams,
    x_dims: Vec<usize>,
}

impl CustomOp2 for InputGrad {
    fn name(&self) -> &'static str {
        "psg4d-conv2d-input-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = Geom::new(&self.x_dims, l2.dims(), self.p)?;
        g.check_output(l1.dims())?;
        let out = dispatch(
            self.name(),
            s1,
            l1,
            s2,
            l2,
            |dy, k| backward_input(dy, k, &g),
            |dy, k| backward_input(dy, k, &g),
        )?;
        Ok((out, Shape::from(self.x_dims.clone())))
    }
}

/// `(input, dY) → dW`.
struct KernelGrad {
    p: ConvParams,
    k_dims: Vec<usize>,
}

impl CustomOp2 for KernelGrad {
    fn name(&self) -> &'static str {
        "psg4d-conv2d-kernel-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = Geom::new(l1.dims(), &self.k_dims, self.p)?;
        g.check_output(l2.dims())?;
        let out = dispatch(
            self.name(),
            s1,
            l1,
            s2,
            l2,
            |x, dy| backward_kernel(x, dy, &g),
            |x, dy| backward_kernel(x, dy, &g),
        )?;
        Ok((out, Shape::from(self.k_dims.clone())))
    }
}

static USE_CANDLE: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Routes every [`conv2d`] of this process through candle's convolution
/// instead of ours: the baseline of `benches/kernels.rs` and of the
/// comparison tests, measured in the same process.
pub fn use_candle_convolution(yes: bool) {
    USE_CANDLE.store(yes, std::sync::atomic::Ordering::SeqCst);
}

/// `x: B×C×H×W`, `kernel: O×C×kh×kw` → `B×O×H'×W'`, differentiable in
/// both. CPU tensors of f32 or f64 run our kernels; anything else falls
/// back to candle's convolution.
pub fn conv2d(x: &Tensor, kernel: &Tensor, p: ConvParams) -> Result<Tensor> {
    if !ours(x) {
        return x.conv2d(kernel, p.padding, p.stride, p.dilation, 1);
    }
    x.contiguous()?
        .apply_op2(&kernel.contiguous()?, Conv2dOp(p))
}

/// `conv2d(x, kernel) + bias` (one bias per output channel) as one
/// differentiable op, with exactly the values of the two separate steps.
pub fn conv2d_bias(x: &Tensor, kernel: &Tensor, bias: &Tensor, p: ConvParams) -> Result<Tensor> {
    if !ours(x) || bias.dtype() != x.dtype() {
        let y = conv2d(x, kernel, p)?;
        return y.broadcast_add(&bias.reshape((1, bias.dim(0)?, 1, 1))?);
    }
    x.contiguous()?
        .apply_op3(&kernel.contiguous()?, &bias.contiguous()?, Conv2dBiasOp(p))
}

/// Whether our kernels run on `x` (CPU, f32 or f64, not switched off).
pub(crate) fn ours(x: &Tensor) -> bool {
    x.device().is_cpu()
        && matches!(x.dtype(), candle_core::DType::F32 | candle_core::DType::F64)
        && !USE_CANDLE.load(std::sync::atomic::Ordering::Relaxed)
}

/// `relu?(conv2d(x, kernel) + bias)` for inference: one op, no autograd,
/// exactly the values of the three separate steps.
pub fn conv2d_eval(
    x: &Tensor,
    kernel: &Tensor,
    bias: Option<&Tensor>,
    p: ConvParams,
    relu: bool,
) -> Result<Tensor> {
    conv2d_eval_residual(x, kernel, bias, None, p, relu)
}

/// `relu?(y + skip)` from differentiable ops: the end of the layers whose
/// inference runs in one pass.
pub(crate) fn add_relu(y: Tensor, skip: Option<&Tensor>, relu: bool) -> Result<Tensor> {
    let y = match skip {
        Some(s) => (y + s)?,
        None => y,
    };
    if relu {
        y.relu()
    } else {
        Ok(y)
    }
}

/// `relu?(conv2d(x, kernel) + bias + skip)` for inference: one op, no
/// autograd, exactly the values of the separate steps in that order.
pub fn conv2d_eval_residual(
    x: &Tensor,
    kernel: &Tensor,
    bias: Option<&Tensor>,
    skip: Option<&Tensor>,
    p: ConvParams,
    relu: bool,
) -> Result<Tensor> {
    if !ours(x) {
        let y = conv2d(x, kernel, p)?;
        let y = match bias {
            Some(b) => y.broadcast_add(&b.reshape((1, b.dim(0)?, 1, 1))?)?,
            None => y,
        };
        return add_relu(y, skip, relu);
    }
    let bias = match bias {
        Some(b) => Some(b.to_dtype(candle_core::DType::F64)?.to_vec1::<f64>()?),
        None => None,
    };
    let op = Conv2dEvalOp { p, bias, relu };
    let (x, kernel) = (x.contiguous()?, kernel.contiguous()?);
    match skip {
        Some(s) => x.apply_op3_no_bwd(&kernel, &s.contiguous()?, &Conv2dEvalResidualOp(op)),
        None => x.apply_op2_no_bwd(&kernel, &op),
    }
}

/// A convolution layer with the state-dict names of `nn.Conv2d`
/// (`weight`, `bias`), running on [`conv2d`].
#[derive(Debug, Clone)]
pub struct Conv2d {
    weight: Tensor,
    bias: Option<Tensor>,
    params: ConvParams,
}

impl Conv2d {
    pub fn new(weight: Tensor, bias: Option<Tensor>, params: ConvParams) -> Self {
        Conv2d {
            weight,
            bias,
            params,
        }
    }

    pub fn weight(&self) -> &Tensor {
        &self.weight
    }

    pub fn params(&self) -> ConvParams {
        self.params
    }
}

impl Conv2d {
    /// `relu?(conv(x) + bias + skip)`: in one pass over the output when
    /// nothing needs a gradient (inference on plain weights), else from
    /// the differentiable ops; the same values either way.
    pub fn forward_then(&self, x: &Tensor, skip: Option<&Tensor>, relu: bool) -> Result<Tensor> {
        let mut ts = vec![x, &self.weight];
        ts.extend(self.bias.as_ref());
        ts.extend(skip);
        if super::inference(&ts) {
            return conv2d_eval_residual(
                x,
                &self.weight,
                self.bias.as_ref(),
                skip,
                self.params,
                relu,
            );
        }
        add_relu(candle_core::Module::forward(self, x)?, skip, relu)
    }
}

impl candle_core::Module for Conv2d {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match &self.bias {
            Some(b) => conv2d_bias(x, &self.weight, b, self.params),
            None => conv2d(x, &self.weight, self.params),
        }
    }
}

/// A [`Conv2d`] whose variables come from `vb` (`weight`, and `bias` when
/// `bias` is set), with candle's default initial values (replaced by
/// [`crate::init::seeded_init`] for training).
pub fn conv2d_layer(
    cin: usize,
    cout: usize,
    k: usize,
    params: ConvParams,
    bias: bool,
    vb: candle_nn::VarBuilder,
) -> Result<Conv2d> {
    let fan_in = (cin * k * k) as f64;
    let bound = 1.0 / fan_in.sqrt();
    let weight = vb.get_with_hints(
        (cout, cin, k, k),
        "weight",
        candle_nn::init::DEFAULT_KAIMING_NORMAL,
    )?;
    let bias = if bias {
        Some(vb.get_with_hints(
            cout,
            "bias",
            candle_nn::Init::Uniform {
                lo: -bound,
                up: bound,
            },
        )?)
    } else {
        None
    };
    Ok(Conv2d::new(weight, bias, params))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testing::{check_gradient, max_diff, vec};
    use candle_core::{Device, Var};

    fn rand(dims: &[usize], seed: u64) -> Tensor {
        crate::kernels::testing::rand(dims, seed, -1.0, 1.0)
    }

    /// `(input dims, kernel dims, params)`: odd sizes, strides 1 and 2,
    /// padding 0, 1 and 3, 1×1, 3×3 and 7×7 kernels, batch 1 and 4, and
    /// heights and widths of different parity.
    fn cases() -> Vec<([usize; 4], [usize; 4], ConvParams)> {
        let p = |stride, padding| ConvParams {
            stride,
            padding,
            dilation: 1,
        };
        vec![
            ([1, 3, 7, 9], [4, 3, 3, 3], p(1, 1)),
            ([4, 2, 8, 5], [3, 2, 3, 3], p(2, 1)),
            ([2, 3, 15, 20], [5, 3, 3, 3], p(2, 1)),
            ([1, 2, 13, 11], [2, 2, 7, 7], p(2, 3)),
            ([4, 5, 6, 7], [3, 5, 1, 1], p(1, 0)),
            ([2, 4, 15, 20], [3, 4, 1, 1], p(2, 0)),
            ([1, 3, 9, 8], [2, 3, 3, 3], p(1, 0)),
            (
                [1, 2, 9, 10],
                [2, 2, 3, 3],
                ConvParams {
                    stride: 1,
                    padding: 2,
                    dilation: 2,
                },
            ),
        ]
    }

    /// The fused inference op gives exactly (bit for bit, f32 and f64) the
    /// values of convolution, bias add and ReLU as three steps.
    #[test]
    fn fused_bias_and_relu_equal_the_three_steps() {
        for (i, (xd, kd, p)) in cases().into_iter().enumerate() {
            let x = rand(&xd, 10 + i as u64);
            let k = rand(&kd, 20 + i as u64);
            let b = rand(&[kd[0]], 30 + i as u64);
            for dt in [candle_core::DType::F64, candle_core::DType::F32] {
                let (x, k, b) = (
                    x.to_dtype(dt).unwrap(),
                    k.to_dtype(dt).unwrap(),
                    b.to_dtype(dt).unwrap(),
                );
                let y = conv2d(&x, &k, p).unwrap();
                let y = y
                    .broadcast_add(&b.reshape((1, kd[0], 1, 1)).unwrap())
                    .unwrap();
                let v = |t: &Tensor| vec(&t.to_dtype(candle_core::DType::F64).unwrap());
                for relu in [false, true] {
                    let want = if relu { y.relu().unwrap() } else { y.clone() };
                    let got = conv2d_eval(&x, &k, Some(&b), p, relu).unwrap();
                    assert_eq!(got.dims(), want.dims(), "case {i}");
                    assert_eq!(v(&got), v(&want), "case {i}, {dt:?}, relu {relu}");
                }
                let plain = conv2d_eval(&x, &k, None, p, false).unwrap();
                assert_eq!(v(&plain), v(&conv2d(&x, &k, p).unwrap()), "case {i}");
                // A residual block's end: conv + bias, + skip, ReLU.
                let skip = rand(y.dims(), 40 + i as u64).to_dtype(dt).unwrap();
                let want = (&y + &skip).unwrap().relu().unwrap();
                let got = conv2d_eval_residual(&x, &k, Some(&b), Some(&skip), p, true).unwrap();
                assert_eq!(v(&got), v(&want), "case {i}, {dt:?}, residual");
            }
        }
    }

    #[test]
    fn a_residual_of_the_wrong_shape_is_an_error() {
        let (x, k) = (rand(&[1, 3, 8, 8], 1), rand(&[4, 3, 3, 3], 2));
        let p = ConvParams {
            padding: 1,
            ..Default::default()
        };
        let skip = rand(&[1, 4, 8, 7], 3);
        let e = conv2d_eval_residual(&x, &k, None, Some(&skip), p, true).unwrap_err();
        assert!(
            e.to_string().contains(
                "psg4d-conv2d-eval-residual: residual [1, 4, 8, 7], expected the output's shape [1, 4, 8, 8]"
            ),
            "{e}"
        );
    }

    /// The op with a bias gives exactly the values of convolution then
    /// bias add, and the same three gradients (the bias's summed in
    /// another order: within 1e-12 in f64, 1e-4 relative in f32).
    #[test]
    fn conv_with_bias_equals_the_two_steps_forward_and_backward() {
        for (i, (xd, kd, p)) in cases().into_iter().enumerate() {
            for dt in [candle_core::DType::F64, candle_core::DType::F32] {
                let var = |d: &[usize], seed| {
                    Var::from_tensor(&rand(d, seed).to_dtype(dt).unwrap()).unwrap()
                };
                let (x, k, b) = (
                    var(&xd, 40 + i as u64),
                    var(&kd, 50 + i as u64),
                    var(&[kd[0]], 60),
                );
                let two = conv2d(x.as_tensor(), k.as_tensor(), p)
                    .unwrap()
                    .broadcast_add(&b.as_tensor().reshape((1, kd[0], 1, 1)).unwrap())
                    .unwrap();
                let one = conv2d_bias(x.as_tensor(), k.as_tensor(), b.as_tensor(), p).unwrap();
                let v = |t: &Tensor| vec(&t.to_dtype(candle_core::DType::F64).unwrap());
                assert_eq!(v(&one), v(&two), "case {i}, {dt:?}");
                let r = rand(one.dims(), 70 + i as u64).to_dtype(dt).unwrap();
                let g1 = (one * &r).unwrap().sum_all().unwrap().backward().unwrap();
                let g2 = (two * &r).unwrap().sum_all().unwrap().backward().unwrap();
                for (which, w) in [("input", &x), ("kernel", &k)] {
                    let (a, c) = (v(g1.get(w).unwrap()), v(g2.get(w).unwrap()));
                    assert_eq!(a, c, "case {i}, {dt:?}, {which} gradient");
                }
                let (a, c) = (v(g1.get(&b).unwrap()), v(g2.get(&b).unwrap()));
                let scale = c.iter().fold(1.0f64, |m, x| m.max(x.abs()));
                let tol = if dt == candle_core::DType::F64 {
                    1e-12
                } else {
                    1e-4
                };
                let d = max_diff(&a, &c);
                assert!(
                    d <= tol * scale,
                    "case {i}, {dt:?}: bias gradient off by {d}"
                );
            }
        }
    }

    /// An input without a variable behind it (an image) gets no gradient,
    /// and the kernel's and bias's are the same as when it has one.
    #[test]
    fn no_input_gradient_for_an_input_image() {
        let (xd, kd, p) = cases()[3];
        let x = rand(&xd, 80);
        let k = Var::from_tensor(&rand(&kd, 81)).unwrap();
        let b = Var::from_tensor(&rand(&[kd[0]], 82)).unwrap();
        let r = rand(conv2d(&x, k.as_tensor(), p).unwrap().dims(), 83);
        let run = |x: &Tensor| {
            let y = conv2d_bias(x, k.as_tensor(), b.as_tensor(), p).unwrap();
            (y * &r).unwrap().sum_all().unwrap().backward().unwrap()
        };
        let plain = run(&x);
        assert!(plain.get(&x).is_none());
        let xv = Var::from_tensor(&x).unwrap();
        let tracked = run(xv.as_tensor());
        assert_eq!(tracked.get(&xv).unwrap().dims(), &xd);
        for w in [k.as_tensor(), b.as_tensor()] {
            assert_eq!(vec(plain.get(w).unwrap()), vec(tracked.get(w).unwrap()));
        }
    }

    #[test]
    fn forward_matches_candles_convolution() {
        for (i, (xd, kd, p)) in cases().into_iter().enumerate() {
            let (x, k) = (rand(&xd, i as u64), rand(&kd, 100 + i as u64));
            let ours = conv2d(&x, &k, p).unwrap();
            let theirs = x.conv2d(&k, p.padding, p.stride, p.dilation, 1).unwrap();
            assert_eq!(ours.dims(), theirs.dims(), "case {i}");
            let d = max_diff(&vec(&ours), &vec(&theirs));
            assert!(d < 1e-12, "case {i}: max difference {d}");
            // f32 as well.
            let (xf, kf) = (
                x.to_dtype(candle_core::DType::F32).unwrap(),
                k.to_dtype(candle_core::DType::F32).unwrap(),
            );
            let of: Vec<f32> = conv2d(&xf, &kf, p)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            let d = of
                .iter()
                .zip(vec(&theirs))
                .map(|(a, b)| (*a as f64 - b).abs())
                .fold(0.0, f64::max);
            assert!(d < 1e-5, "case {i} f32: max difference {d}");
        }
    }

    /// One image large enough to be split into tiles over the threads
    /// (inference's case): the same values as candle's convolution, and
    /// the fused epilogue the same bits as the steps.
    #[test]
    fn a_single_large_image_split_over_threads_is_exact() {
        let p = ConvParams {
            stride: 1,
            padding: 1,
            dilation: 1,
        };
        let (x, k, b) = (
            rand(&[1, 3, 96, 70], 7),
            rand(&[8, 3, 3, 3], 8),
            rand(&[8], 9),
        );
        let g = Geom::new(x.dims(), k.dims(), p).unwrap();
        assert!(g.macs() >= PAR_MIN_MACS && g.tiles() > 8, "{}", g.tiles());
        let ours = conv2d(&x, &k, p).unwrap();
        let theirs = x.conv2d(&k, 1, 1, 1, 1).unwrap();
        assert!(max_diff(&vec(&ours), &vec(&theirs)) < 1e-12);
        let want = ours
            .broadcast_add(&b.reshape((1, 8, 1, 1)).unwrap())
            .unwrap()
            .relu()
            .unwrap();
        let got = conv2d_eval(&x, &k, Some(&b), p, true).unwrap();
        assert_eq!(vec(&got), vec(&want));
    }

    /// The tiles depend on the shape alone: the output and both gradients
    /// have the same bits on one thread as on three, in f32.
    #[test]
    fn results_do_not_depend_on_the_number_of_threads() {
        let p = ConvParams {
            stride: 2,
            padding: 3,
            dilation: 1,
        };
        let f32s =
            |dims: &[usize], seed| rand(dims, seed).to_dtype(candle_core::DType::F32).unwrap();
        let (x, k) = (
            Var::from_tensor(&f32s(&[2, 3, 61, 47], 11)).unwrap(),
            Var::from_tensor(&f32s(&[6, 3, 7, 7], 12)).unwrap(),
        );
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let y = conv2d(x.as_tensor(), k.as_tensor(), p).unwrap();
                let r = f32s(y.dims(), 13);
                let g = (&y * &r).unwrap().sum_all().unwrap().backward().unwrap();
                let bits = crate::kernels::testing::f32_bits;
                [bits(&y), bits(g.get(&x).unwrap()), bits(g.get(&k).unwrap())]
            })
        };
        let g = Geom::new(&[2, 3, 61, 47], &[6, 3, 7, 7], p).unwrap();
        assert!(g.tiles() > 4);
        assert_eq!(run(1), run(3));
    }

    /// Central differences of `Σ conv(x, k) ⊙ r` against both gradients.
    #[test]
    fn gradients_match_finite_differences() {
        for (i, (xd, kd, p)) in cases().into_iter().enumerate() {
            let x = Var::from_tensor(&rand(&xd, i as u64)).unwrap();
            let k = Var::from_tensor(&rand(&kd, 100 + i as u64)).unwrap();
            let y = conv2d(x.as_tensor(), k.as_tensor(), p).unwrap();
            let r = rand(y.dims(), 200 + i as u64);
            let loss = |x: &Tensor, k: &Tensor| -> f64 {
                (conv2d(x, k, p).unwrap() * &r)
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .to_scalar()
                    .unwrap()
            };
            let grads = (y * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let (gx, gk) = (vec(grads.get(&x).unwrap()), vec(grads.get(&k).unwrap()));
            assert_eq!(
                grads.get(&x).unwrap().dims(),
                &xd,
                "case {i}: input gradient shape"
            );
            for (which, var, g) in [("input", &x, &gx), ("kernel", &k, &gk)] {
                let base = vec(var.as_tensor());
                // Every element for small tensors, a stride through big ones.
                let step = (base.len() / 40).max(1);
                check_gradient(
                    &format!("case {i} {which}"),
                    &base,
                    g,
                    (1e-5, 1e-7, step),
                    |v| {
                        let t = Tensor::from_vec(v, var.dims(), &Device::Cpu).unwrap();
                        if which == "input" {
                            loss(&t, k.as_tensor())
                        } else {
                            loss(x.as_tensor(), &t)
                        }
                    },
                );
            }
        }
    }

    /// Where candle's backward is right (same parity of height and width),
    /// both give the same gradients; at 15×20 with stride 2 candle's fails
    /// and ours does not.
    #[test]
    fn gradients_match_candles_where_candles_are_right_and_fix_the_parity_bug() {
        let p = ConvParams {
            stride: 2,
            padding: 1,
            dilation: 1,
        };
        let grads_of = |xd: [usize; 4], ours: bool| {
            let x = Var::from_tensor(&rand(&xd, 1)).unwrap();
            let k = Var::from_tensor(&rand(&[3, xd[1], 3, 3], 2)).unwrap();
            let y = if ours {
                conv2d(x.as_tensor(), k.as_tensor(), p)
            } else {
                x.as_tensor().conv2d(k.as_tensor(), 1, 2, 1, 1)
            }?;
            let r = rand(y.dims(), 3);
            let g = (y * &r)?.sum_all()?.backward()?;
            Ok::<_, candle_core::Error>((vec(g.get(&x).unwrap()), vec(g.get(&k).unwrap())))
        };
        let (ax, ak) = grads_of([2, 4, 16, 20], true).unwrap();
        let (bx, bk) = grads_of([2, 4, 16, 20], false).unwrap();
        assert!(max_diff(&ax, &bx) < 1e-12);
        assert!(max_diff(&ak, &bk) < 1e-12);
        let err = grads_of([2, 4, 15, 20], false).unwrap_err().to_string();
        assert!(err.contains("shape mismatch"), "{err}");
        let (gx, _) = grads_of([2, 4, 15, 20], true).unwrap();
        assert_eq!(gx.len(), 2 * 4 * 15 * 20);
    }

    #[test]
    fn bad_shapes_are_errors_not_panics() {
        let x = rand(&[1, 3, 4, 4], 0);
        let e = conv2d(&x, &rand(&[2, 2, 3, 3], 1), ConvParams::default()).unwrap_err();
        assert!(
            e.to_string()
                .contains("conv2d: input has 3 channels, kernel expects 2"),
            "{e}"
        );
        let e = conv2d(&x, &rand(&[2, 3, 7, 7], 1), ConvParams::default()).unwrap_err();
        assert!(e.to_string().contains("smaller than the kernel"), "{e}");
    }
}
