//! The simulator tests, one binary.

mod raster;
mod scenes;
