//! The cloud stage 1, the point-cloud segmenter (issue 16): a DKNet-style segmenter on sparse
//! voxels (`model.rs`), frames as voxelised clouds with targets
//! (`data.rs`), its losses and training (`train.rs`), and inference with
//! tracking into point-modality scene graphs (`infer.rs`), and the
//! relation model's view of it (`stage.rs`).

pub mod config;
pub mod data;
pub mod infer;
pub mod model;
pub mod stage;
pub mod train;

pub use config::{CandidateConfig, CloudConfig};
pub use infer::{
    cloud_segments, segment_cloud_frames, segment_cloud_video, CloudFrames, CloudSegment,
};
pub use model::{Batch, CloudModel, CloudOut};
pub use stage::{load_cloud_model, CloudSettings, CloudStage1};
pub use train::{
    evaluate_cloud, evaluate_cloud_trackers, train_cloud, ClassWeights, CloudTrainConfig, CloudVal,
};
