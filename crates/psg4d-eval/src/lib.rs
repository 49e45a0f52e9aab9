//! Evaluation of PSG-4D predictions against ground truth (`docs/formats.md` §3):
//! R@K and mR@K under the paper protocol (volume-IoU matching, soft temporal
//! recall, strict variants) and the OpenPVSG protocol, and stage-1
//! panoptic metrics (PQ / SQ / RQ per frame, video PQ with tube IoU, IDF1,
//! ID switches and MOTA for tracks).
//!
//! Works on scene graphs (`psg4d-core`) one video at a time, so memory is
//! bounded by one video; per-ground-truth records make sharded runs merge
//! into exactly the numbers of a single run. Reading datasets is the
//! caller's job (`psg4d-data`), never this crate's.

pub mod error;
pub mod hota;
pub mod recall;
pub mod run;
pub mod stage1;

pub use recall::{
    evaluate_video, prediction_matches, rank_relations, reachable_relations, EvalError, GtRecord,
    Partial, Protocol, Report,
};
pub use run::{run, shard_ids, GraphStore, RunError, RunOptions};
pub use stage1::{stage1_video, Levels, Quality, Stage1Summary, VideoStage1};
