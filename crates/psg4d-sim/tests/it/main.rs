//! The simulator tests, one binary.

mod benchmark;
mod raster;
mod robot;
mod scenes;
