//! Backbones.

pub mod resnet;
