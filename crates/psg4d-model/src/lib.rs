//! PSG4DFormer: backbones, SA-Gate, Mask2Former, point-cloud segmenter,
//! tracker, relation model, baselines, losses, training loops, checkpoints.
//!
//! Built so far: the query-embedding tracker (`tracker`). The networks
//! come with the stage-1 and stage-2 issues; this will be the only crate
//! that depends on the tensor library (`candle`).

pub mod backbone;
pub mod config;
pub mod mask2former;
pub mod nn;
pub mod sa_gate;
pub mod seg;
pub mod tracker;

pub use tracker::{tracks_graph, Segment, TrackOut, Tracker, TrackerConfig};
