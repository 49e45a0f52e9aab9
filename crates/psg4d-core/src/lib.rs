//! The PSG-4D representation (`ARCHITECTURE.md`): scene graphs of entities with
//! 4D mask tubes and categories, relations with predicates and time spans,
//! COCO-compatible RLE masks, tube measures and the native JSON schema,
//! and the project's seeded random generator ([`Rng`]).
//!
//! This crate holds data and exact measures only; it does not read images,
//! datasets or tensors (see `psg4d-data` and `psg4d-model`).

pub mod assign;
pub mod error;
pub mod graph;
pub mod io;
pub mod points;
pub mod rle;
pub mod rng;
pub mod schema;
pub mod span;
pub mod tube;
pub mod vocab;

pub use error::{MaskError, RleError, SchemaError};
pub use graph::{Entity, Modality, Relation, SceneGraph4D, SPAN_SCORES};
pub use points::PointMask;
pub use rle::Rle;
pub use rng::Rng;
pub use schema::{parse_scene_graph, read_scene_graph, validate, write_scene_graph, Problem};
pub use span::{temporal_iou, Span};
pub use tube::{Mask, MaskTube, TubeError};
pub use vocab::Vocabulary;
