//! Baselines the paper compares against.

pub mod sgg3d;
