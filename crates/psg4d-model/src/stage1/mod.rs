//! Stage 1 of PSG4DFormer for RGB-D: the dual ResNet with SA-Gates, the
//! pixel decoder and the Mask2Former transformer decoder (`model`), its
//! shape (`config`), frames and targets (`data`), panoptic
//! post-processing (`panoptic`) and its thresholds chosen on validation
//! videos (`calibrate`), training frames streamed from disk with
//! repeat-factor sampling (`stream`), training (`train`) and inference with tracking
//! into tubes (`segment`).

pub mod calibrate;
pub mod config;
pub mod data;
pub mod model;
pub mod panoptic;
pub mod segment;
pub mod stream;
pub mod train;

pub use config::SegConfig;
pub use model::{SegModel, SegOutput};
pub use panoptic::{MaskUpsample, PanopticConfig, PanopticSegment};
pub use segment::Stage1;
pub use train::{train_seg, MaskTargets, SegMetrics, SegRun, SegVal, TrainConfig};
