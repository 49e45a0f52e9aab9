//! The core tests, one binary: properties of masks and spans, pycocotools
//! fixtures, the scene-graph schema.

mod properties;
mod pycocotools_fixtures;
mod schema;
