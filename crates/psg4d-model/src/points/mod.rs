//! The point-cloud stage 1 (issue 16): a DKNet-style segmenter on sparse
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

pub use config::{CandidateConfig, PointSegConfig};
pub use infer::{cloud_segments, segment_points_video, PointSegment};
pub use model::{Batch, PointOut, PointSegModel};
pub use stage::PointStage1;
pub use train::{
    evaluate_points, load_point_model, train_points, ClassWeights, PointTrainConfig, PointVal,
};
