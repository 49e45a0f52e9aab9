//! PSG4DFormer: backbones, SA-Gate, Mask2Former, point-cloud segmenter,
//! tracker, relation model, baselines, losses, training loops, checkpoints.
//!
//! Built so far: stage 1 for RGB-D — dual ResNet, SA-Gate, an FPN pixel
//! decoder, the Mask2Former transformer decoder, matcher and criterion,
//! panoptic inference, training with exact resume — and the query-embedding
//! tracker. The deformable-attention pixel decoder, weight import and the
//! relation model are still to come. The only crate that depends on the
//! tensor library (`candle`).

pub mod backbone;
pub mod baselines;
pub mod config;
pub mod data;
pub mod infer;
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
