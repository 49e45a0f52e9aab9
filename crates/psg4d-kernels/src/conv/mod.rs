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

mod im2col;
mod layer;
mod op;
mod tiling;

use im2col::*;
pub use layer::*;
pub use tiling::{backward_input, backward_kernel, dispatch, forward, Epilogue, NONE};

pub use crate::gemm::{matmul, matmul_to, threads, Mat, Shared};
pub use crate::scalar::Float;
use candle_core::Result;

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
pub struct Geom {
    pub b: usize,
    cin: usize,
    h: usize,
    w: usize,
    pub cout: usize,
    kh: usize,
    kw: usize,
    oh: usize,
    ow: usize,
    p: ConvParams,
}

impl Geom {
    pub fn new(x: &[usize], k: &[usize], p: ConvParams) -> Result<Geom> {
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
    pub fn ohw(&self) -> usize {
        self.oh * self.ow
    }

    /// The output's shape.
    pub fn out_dims(&self) -> [usize; 4] {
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
pub const PAR_MIN_MACS: usize = 1 << 20;

/// PyTorch's ReLU: `v` where it is > 0, else 0 (NaN included).
#[inline]
pub fn relu<T: Float>(v: T) -> T {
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

#[cfg(test)]
mod tests;
