//! The simulator tests, one binary.

mod raster;
