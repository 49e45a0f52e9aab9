//! ResNet-18/34 (basic blocks) and ResNet-50/101 (bottlenecks) with a width
//! multiplier; variable names follow torchvision's state dict (`conv1`,
//! `bn1`, `layer1.0.conv1`, `layer1.0.downsample.0`, …) so published
//! weights map by name.

use crate::nn::ConvBn;
use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone)]
struct Block {
    convs: Vec<ConvBn>,
    downsample: Option<ConvBn>,
}

impl Block {
    fn new(
        cin: usize,
        planes: usize,
        stride: usize,
        bottleneck: bool,
        vb: VarBuilder,
    ) -> Result<Self> {
        let exp = if bottleneck { 4 } else { 1 };
        let mut convs = Vec::new();
        if bottleneck {
            convs.push(ConvBn::new(
                cin,
                planes,
                1,
                1,
                true,
                vb.pp("conv1"),
                vb.pp("bn1"),
            )?);
            convs.push(ConvBn::new(
                planes,
                planes,
                3,
                stride,
                true,
                vb.pp("conv2"),
                vb.pp("bn2"),
            )?);
            convs.push(ConvBn::new(
                planes,
                planes * exp,
                1,
                1,
                false,
                vb.pp("conv3"),
                vb.pp("bn3"),
            )?);
        } else {
            convs.push(ConvBn::new(
                cin,
                planes,
                3,
                stride,
                true,
                vb.pp("conv1"),
                vb.pp("bn1"),
            )?);
            convs.push(ConvBn::new(
                planes,
                planes,
                3,
                1,
                false,
                vb.pp("conv2"),
                vb.pp("bn2"),
            )?);
        }
        let downsample = if stride != 1 || cin != planes * exp {
            Some(ConvBn::new(
                cin,
                planes * exp,
                1,
                stride,
                false,
                vb.pp("downsample.0"),
                vb.pp("downsample.1"),
            )?)
        } else {
            None
        };
        Ok(Block { convs, downsample })
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let skip = match &self.downsample {
            Some(d) => d.forward_t(x, train)?,
            None => x.clone(),
        };
        let (last, first) = self.convs.split_last().expect("a block has convolutions");
        let mut y = x.clone();
        for c in first {
            y = c.forward_t(&y, train)?;
        }
        last.forward_residual(&y, &skip, train)
    }
}

/// torchvision's stem pool (3×3, stride 2, padding 1).
pub fn max_pool_3x3_s2(x: &Tensor) -> Result<Tensor> {
    crate::kernels::pool::max_pool2d(x, 3, 2, 1)
}

/// Which ResNet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ResNetDepth {
    R18,
    R34,
    R50,
    R101,
}

impl ResNetDepth {
    /// Blocks per stage.
    pub fn blocks(self) -> [usize; 4] {
        match self {
            ResNetDepth::R18 => [2, 2, 2, 2],
            ResNetDepth::R34 | ResNetDepth::R50 => [3, 4, 6, 3],
            ResNetDepth::R101 => [3, 4, 23, 3],
        }
    }
    /// Bottleneck blocks (expansion 4) or basic blocks.
    pub fn bottleneck(self) -> bool {
        matches!(self, ResNetDepth::R50 | ResNetDepth::R101)
    }
}

/// A ResNet's shape: its depth and a channel multiplier (1.0 =
/// torchvision's widths).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ResNetConfig {
    pub depth: ResNetDepth,
    pub width: f64,
}

impl ResNetConfig {
    /// Output channels of each block of stage `stage` (0..4).
    pub fn stage_channels(&self, stage: usize) -> usize {
        let c = self.planes(stage);
        if self.depth.bottleneck() {
            c * 4
        } else {
            c
        }
    }

    /// Stem channels.
    pub fn stem_channels(&self) -> usize {
        ((64.0 * self.width).round() as usize).max(8)
    }

    /// Inner width of the blocks of stage `stage`.
    fn planes(&self, stage: usize) -> usize {
        ((([64, 128, 256, 512][stage]) as f64 * self.width).round() as usize).max(8)
    }
}

/// A ResNet trunk: the stem, then four stages returned separately so
/// fusion can happen between them.
#[derive(Debug, Clone)]
pub struct ResNet {
    stem: ConvBn,
    stages: Vec<Vec<Block>>,
}

impl ResNet {
    /// `in_channels`: 3 for RGB, 1 for depth.
    pub fn new(cfg: &ResNetConfig, in_channels: usize, vb: VarBuilder) -> Result<Self> {
        let stem_c = cfg.stem_channels();
        let stem = ConvBn::new(
            in_channels,
            stem_c,
            7,
            2,
            true,
            vb.pp("conv1"),
            vb.pp("bn1"),
        )?;
        let depth: ResNetDepth = cfg.depth;
        let mut cin = stem_c;
        let mut stages = Vec::new();
        for (s, &n) in depth.blocks().iter().enumerate() {
            let planes = cfg.planes(s);
            let mut blocks = Vec::new();
            for b in 0..n {
                let stride = if b == 0 && s > 0 { 2 } else { 1 };
                let blk = Block::new(
                    cin,
                    planes,
                    stride,
                    depth.bottleneck(),
                    vb.pp(format!("layer{}.{b}", s + 1)),
                )?;
                cin = cfg.stage_channels(s);
                blocks.push(blk);
            }
            stages.push(blocks);
        }
        Ok(ResNet { stem, stages })
    }

    /// Stem + max pool: 1/4 resolution.
    pub fn stem(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let y = self.stem.forward_t(x, train)?;
        max_pool_3x3_s2(&y)
    }

    /// Stage `s` (0–3).
    pub fn stage(&self, s: usize, x: &Tensor, train: bool) -> Result<Tensor> {
        let mut y = x.clone();
        for b in &self.stages[s] {
            y = b.forward_t(&y, train)?;
        }
        Ok(y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn stem_pool_matches_a_direct_max_pool() {
        let dev = Device::Cpu;
        let x = Tensor::randn(0f32, 1.0, (1, 2, 7, 8), &dev).unwrap();
        let got = max_pool_3x3_s2(&x).unwrap();
        assert_eq!(got.dims(), &[1, 2, 4, 4]);
        let v: Vec<Vec<Vec<f32>>> = x.squeeze(0).unwrap().to_vec3().unwrap();
        let g: Vec<Vec<Vec<f32>>> = got.squeeze(0).unwrap().to_vec3().unwrap();
        for c in 0..2 {
            for oy in 0..4 {
                for ox in 0..4 {
                    let mut m = f32::NEG_INFINITY;
                    for y in (2 * oy as i64 - 1)..=(2 * oy as i64 + 1) {
                        for xx in (2 * ox as i64 - 1)..=(2 * ox as i64 + 1) {
                            if y >= 0 && xx >= 0 && y < 7 && xx < 8 {
                                m = m.max(v[c][y as usize][xx as usize]);
                            }
                        }
                    }
                    assert_eq!(g[c][oy][ox], m);
                }
            }
        }
    }
}
