//! Datasets as users have them: readers for the published PSG4D-GTA and
//! PSG4D-HOI layouts, the native layout's reader and writer, a lazy
//! per-frame [`Video`] abstraction, conversion between layouts, and small
//! fixture datasets for tests.
//!
//! Not for tensors or models (`psg4d-model`) nor scoring (`psg4d-eval`).

pub mod arrays;
pub mod convert;
pub mod dataset;
pub mod doctor;
pub mod error;
pub mod fixtures;
pub mod frame;
pub mod graphs;
pub mod gta;
pub mod hoi;
pub mod lenient;
pub mod native;
pub mod points;
pub mod ros;
pub mod splits;
pub mod stats;
pub mod stream;
pub mod tubes;
pub mod video;

pub use convert::{convert_to_native, ConvertReport, Progress, Silent};
pub use dataset::{detect_layout, open_dataset, open_dataset_with};
pub use error::{DataError, Result};
pub use frame::{Camera, DepthMap, PanopticMap};
pub use lenient::ReadOptions;
pub use video::{Dataset, Layout, Video};
