//! PSG4DFormer: backbones, SA-Gate, Mask2Former, point-cloud segmenter,
//! tracker, relation model, baselines, losses, training loops, checkpoints.
//!
//! Not built yet: a placeholder in the workspace map for the stage-1 and
//! stage-2 issues. It will be the only crate that depends on the tensor
//! library (`candle`); it has no such dependency until then.
