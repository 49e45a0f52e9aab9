//! Sparse 3-D convolution on voxelised point clouds: active sites and
//! rule books (`coords`), gather → GEMM → scatter-add with both gradients
//! (`conv`) and its single-precision register kernels (`simd`). The layers
//! built on them live in psg4d-model (`sparse::nn`).

pub mod conv;
pub mod coords;
pub mod simd;

pub use conv::{sparse_conv, sparse_conv_candle, sparse_conv_grads};
pub use coords::{Coord, Rulebook, Sites, SparseError, NONE};

#[cfg(test)]
mod tests;
