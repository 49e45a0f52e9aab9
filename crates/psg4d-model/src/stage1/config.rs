//! Stage-1 configurations: `paper()` (the paper's size) and `cpu_small()`
//! (what trains on a 2-core CPU here). Serde structs, saved beside weights.

use serde::{Deserialize, Serialize};

pub use crate::backbone::resnet::{ResNetConfig, ResNetDepth};

/// The pixel decoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PixelDecoderKind {
    /// A light FPN (top-down, lateral 1×1, 3×3 output convs).
    Fpn,
    /// Multi-scale deformable attention encoder (the paper's setting).
    MsDeformAttn,
}

/// The whole stage-1 network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegConfig {
    pub name: String,
    pub depth: ResNetDepth,
    /// Channel multiplier of the backbone (1.0 = torchvision widths).
    pub width: f64,
    /// RGB-D with the depth branch and SA-Gates; false = the `/d` variant.
    pub use_depth: bool,
    pub pixel_decoder: PixelDecoderKind,
    /// Deformable encoder layers (paper: 6), when that decoder is used.
    pub encoder_layers: usize,
    pub hidden_dim: usize,
    pub num_queries: usize,
    pub decoder_layers: usize,
    pub heads: usize,
    pub ffn_dim: usize,
    /// Categories (things then stuff) — from the dataset's vocabulary.
    pub num_classes: usize,
    /// Training/inference frame size (height, width): any size; the
    /// network pads frames at the bottom and right to multiples of 32 inside
    /// (five stride-2 stages; detectron2's `size_divisibility`).
    pub input_size: [usize; 2],
    /// Depth is divided by this before the network (metres).
    pub max_depth: f64,
}

impl SegConfig {
    /// The paper's: dual ResNet-101, 100 queries, 9 decoder layers, 6
    /// deformable encoder layers.
    pub fn paper(num_classes: usize) -> Self {
        SegConfig {
            name: "paper".into(),
            depth: ResNetDepth::R101,
            width: 1.0,
            use_depth: true,
            pixel_decoder: PixelDecoderKind::MsDeformAttn,
            encoder_layers: 6,
            hidden_dim: 256,
            num_queries: 100,
            decoder_layers: 9,
            heads: 8,
            ffn_dim: 2048,
            num_classes,
            input_size: [480, 640],
            max_depth: 10.0,
        }
    }

    /// Small enough to train on two CPU cores.
    pub fn cpu_small(num_classes: usize) -> Self {
        SegConfig {
            name: "cpu_small".into(),
            depth: ResNetDepth::R18,
            width: 0.25,
            use_depth: true,
            pixel_decoder: PixelDecoderKind::Fpn,
            encoder_layers: 0,
            hidden_dim: 64,
            num_queries: 24,
            decoder_layers: 3,
            heads: 4,
            ffn_dim: 128,
            num_classes,
            input_size: [128, 160],
            max_depth: 4.0,
        }
    }

    /// Mask logits and targets: 1/4 of the input, rounded up.
    pub fn mask_size(&self) -> [usize; 2] {
        self.input_size.map(|s| s.div_ceil(4))
    }

    /// The `/d` variant of this config (RGB only).
    pub fn without_depth(&self) -> Self {
        SegConfig {
            use_depth: false,
            name: format!("{}-no-depth", self.name),
            ..self.clone()
        }
    }

    /// Channels of a backbone stage (0–3) output.
    pub fn stage_channels(&self, stage: usize) -> usize {
        self.resnet().stage_channels(stage)
    }

    /// Stem channels.
    pub fn stem_channels(&self) -> usize {
        self.resnet().stem_channels()
    }

    /// The shape of each ResNet branch.
    pub fn resnet(&self) -> ResNetConfig {
        ResNetConfig {
            depth: self.depth,
            width: self.width,
        }
    }
}
