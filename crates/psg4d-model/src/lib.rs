//! PSG4DFormer: backbones, SA-Gate, Mask2Former, point-cloud segmenter,
//! tracker, relation model, baselines, losses, training loops, checkpoints.
//!
//! Built so far, for RGB-D: stage 1 — dual ResNet, SA-Gate, FPN and
//! multi-scale deformable-attention pixel decoders, the Mask2Former
//! transformer decoder, matcher and criterion, panoptic inference,
//! torchvision weight import, training with exact resume — the
//! query-embedding tracker; stage 2 — the spatial-temporal relation model,
//! its heads and the 3DSGG baseline, with training; and the whole pipeline
//! offline and online (`pipeline`). Still to come: the point-cloud
//! segmenter. The only crate that depends on the tensor library (`candle`).

pub mod backbone;
pub mod baselines;
pub mod config;
pub mod data;
pub mod infer;
pub mod init;
pub mod kernels;
pub mod mask2former;
pub mod nn;
pub mod optim;
pub mod pipeline;
pub mod relation;
pub mod sa_gate;
pub mod seg;
pub mod tracker;
pub mod train;

pub use tracker::{tracks_graph, Segment, TrackOut, Tracker, TrackerConfig};
