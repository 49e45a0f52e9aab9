//! PSG4DFormer on candle: stage 1 for RGB-D (dual ResNet, SA-Gate,
//! Mask2Former; `stage1`) and for point clouds (a DKNet-style sparse
//! U-Net; `points`), the query-embedding tracker (`tracker`), stage 2
//! (the spatial-temporal relation model, its heads and the 3DSGG baseline;
//! `relation`), the training engine both stages share (`engine`), the
//! whole pipeline at inference, offline and online (`pipeline`), and the
//! paper's Table 2 (`bench`). The only crate that depends on the tensor
//! library (`candle`).
//!
//! Building blocks: `backbone` (ResNet and torchvision import), `sa_gate`,
//! `mask2former` (pixel decoders, transformer decoder, matcher,
//! criterion), `nn` (attention, layer norm, MLP), `init` (seeded reference
//! initialisation), `kernels` (our CPU convolution, batch norm and max
//! pool with backward) and `sparse` (sparse 3-D convolution on voxelised
//! point clouds, for the point-cloud stage 1).

pub mod backbone;
pub mod bench;
pub mod cloud;
pub mod config_file;
pub mod engine;
pub mod error;
pub mod init;
pub mod mask2former;
pub mod nn;
pub mod pipeline;
pub mod relation;
pub mod sa_gate;
pub mod sparse;
pub mod stage1;
pub mod tracker;
pub mod tubes;

/// The CPU kernels the layers are built from (the `psg4d-kernels` crate).
pub use psg4d_kernels as kernels;

/// The device models load onto and run on (candle's; CPU runs our
/// kernels, any other device candle's ops).
pub use candle_core::Device;
pub use error::{ModelError, Result};
pub use tracker::{tracks_graph, Segment, TrackOut, Tracker, TrackerConfig};

#[cfg(test)]
mod layer_tests;
