//! Backbones.

pub mod import;
pub mod resnet;
