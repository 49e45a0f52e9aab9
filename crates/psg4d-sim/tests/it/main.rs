//! The simulator tests, one binary.

mod benchmark;
mod raster;
mod scenes;
