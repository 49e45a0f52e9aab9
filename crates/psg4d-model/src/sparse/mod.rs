//! Sparse 3-D convolution on voxelised point clouds, the building block of
//! the point-cloud stage 1 (DKNet's sparse U-Net; issue 16).
//!
//! A sparse tensor is a list of active sites ([`Sites`]: `(batch, x, y,
//! z)` and a hash map from site to row) and an `n × c` feature matrix.
//! A [`Rulebook`] says, for each output site and kernel offset, which input
//! row feeds it; [`sparse_conv`] is gather → GEMM → scatter-add over it,
//! with both gradients. Sub-manifold convolutions keep the sites
//! ([`Sites::submanifold`]), strided ones move one level coarser
//! ([`Sites::downsample`]), and inverse convolutions come back up over the
//! transposed rules ([`Rulebook::transposed`]).

pub mod nn;
pub mod voxelize;

pub use nn::{ConvBnRelu, SparseBatchNorm, SparseConv3d};
/// The kernels, from `psg4d-kernels`.
pub use psg4d_kernels::sparse::{conv, coords, simd};
pub use psg4d_kernels::sparse::{sparse_conv, sparse_conv_grads, Coord, Rulebook, Sites, NONE};
pub use voxelize::{voxelize, Voxels};

#[cfg(test)]
mod tests;
