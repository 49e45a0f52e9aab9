//! Training frames from any dataset the readers support: RGB and depth
//! resized to the model's input (or cropped with scale jitter), panoptic
//! targets at mask resolution (1/4) or the input's, and augmentation
//! (horizontal flip, colour jitter, depth noise).

use crate::stage1::config::SegConfig;
use candle_core::{Device, Result as CResult, Tensor};
use psg4d_data::Video;
use std::collections::HashMap;

/// ImageNet mean and standard deviation (torchvision's normalisation).
pub const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// One frame ready for the network.
#[derive(Debug, Clone)]
pub struct Sample {
    /// `3×H×W`, normalised.
    pub rgb: Vec<f32>,
    /// `2×H×W`: depth / max_depth (clamped to 1), and validity.
    pub depth: Vec<f32>,
    /// Class index per target segment.
    pub labels: Vec<usize>,
    /// `M×h×w` binary masks at `mask_size`.
    pub masks: Vec<f32>,
    /// `[h, w]` of `masks`: 1/4 of the input ([`SegConfig::mask_size`]),
    /// or the input's own size for point supervision.
    pub mask_size: [usize; 2],
    /// Entity id per target (for evaluation).
    pub ids: Vec<u32>,
}

/// Nearest-neighbour resampling of a row-major map of size `(sh, sw)` to
/// `(dh, dw)` (height first, as `Video::size`).
pub fn resize_nearest<T: Copy>(
    src: &[T],
    (sh, sw): (usize, usize),
    (dh, dw): (usize, usize),
) -> Vec<T> {
    let mut out = Vec::with_capacity(dw * dh);
    for y in 0..dh {
        let sy = ((y as f64 + 0.5) * sh as f64 / dh as f64) as usize;
        for x in 0..dw {
            let sx = ((x as f64 + 0.5) * sw as f64 / dw as f64) as usize;
            out.push(src[sy.min(sh - 1) * sw + sx.min(sw - 1)]);
        }
    }
    out
}

/// `src` (`sh×sw`, row-major) resampled bilinearly to `dh×dw`, pixel
/// centres aligned (PyTorch's `interpolate(mode="bilinear",
/// align_corners=False)`): output pixel `x` samples source coordinate
/// `(x + 0.5)·sw/dw − 0.5`, clamped to the edge cells.
pub fn resize_bilinear(
    src: &[f32],
    (sh, sw): (usize, usize),
    (dh, dw): (usize, usize),
) -> Vec<f32> {
    let taps = |d: usize, s: usize| -> Vec<(usize, usize, f32)> {
        (0..d)
            .map(|x| {
                let c = ((x as f64 + 0.5) * s as f64 / d as f64 - 0.5).max(0.0);
                let i0 = (c.floor() as usize).min(s - 1);
                let i1 = (i0 + 1).min(s - 1);
                (i0, i1, (c - i0 as f64).min(1.0) as f32)
            })
            .collect()
    };
    let (ys, xs) = (taps(dh, sh), taps(dw, sw));
    let mut out = Vec::with_capacity(dh * dw);
    for &(y0, y1, fy) in &ys {
        let (r0, r1) = (&src[y0 * sw..(y0 + 1) * sw], &src[y1 * sw..(y1 + 1) * sw]);
        for &(x0, x1, fx) in &xs {
            let top = r0[x0] + fx * (r0[x1] - r0[x0]);
            let bottom = r1[x0] + fx * (r1[x1] - r1[x0]);
            out.push(top + fy * (bottom - top));
        }
    }
    out
}

/// An RGB image of the input's size, normalised, `3×H×W`.
fn normalised(small: &image::RgbImage) -> Vec<f32> {
    let (w, h) = small.dimensions();
    let n = (w * h) as usize;
    let mut x = vec![0f32; 3 * n];
    for (i, p) in small.pixels().enumerate() {
        for c in 0..3 {
            x[c * n + i] = (p[c] as f32 / 255.0 - MEAN[c]) / STD[c];
        }
    }
    x
}

/// The depth channels of metric depth (0 = missing): depth / max_depth
/// (clamped to 1), and validity.
fn depth_channels(metres: &[f32], max_depth: f64) -> Vec<f32> {
    let n = metres.len();
    let mut dx = vec![0f32; 2 * n];
    for (i, &z) in metres.iter().enumerate() {
        if z > 0.0 {
            dx[i] = (z / max_depth as f32).min(1.0);
            dx[n + i] = 1.0;
        }
    }
    dx
}

/// Network inputs of one frame (no targets).
pub fn inputs(
    video: &dyn Video,
    t: u32,
    cfg: &SegConfig,
) -> psg4d_data::Result<(Vec<f32>, Vec<f32>)> {
    let [h, w] = cfg.input_size;
    let rgb = video.rgb(t)?;
    let small = image::imageops::resize(
        &rgb,
        w as u32,
        h as u32,
        image::imageops::FilterType::Triangle,
    );
    let d = video.depth(t)?;
    let dn = resize_nearest(&d.metres, (d.height as usize, d.width as usize), (h, w));
    Ok((normalised(&small), depth_channels(&dn, cfg.max_depth)))
}

/// A training crop (scale jitter): the frame is resized to `scale` times
/// the input size, and the input-size window whose top-left corner is at
/// `offset` (row, column) of the resized frame is kept. An offset outside
/// `0..=resized − input` pads: mean colour, no depth, no segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crop {
    pub scale: f64,
    pub offset: [i64; 2],
}

impl Crop {
    /// A crop drawn as large-scale jitter does: scale uniform in
    /// `[lo, hi]`, the window uniform over the resized frame (or the frame
    /// uniform inside the window when it is smaller).
    pub fn draw(input: [usize; 2], [lo, hi]: [f64; 2], r: &mut dyn FnMut() -> f64) -> Crop {
        let scale = lo + (hi - lo) * r();
        let offset = [0, 1].map(|k| {
            let slack = (scale * input[k] as f64).round() as i64 - input[k] as i64;
            let u = r();
            if slack >= 0 {
                ((slack + 1) as f64 * u).floor().min(slack as f64) as i64
            } else {
                ((slack - 1) as f64 * u).ceil().max(slack as f64) as i64
            }
        });
        Crop { scale, offset }
    }

    /// The resized frame's `[height, width]`.
    pub fn resized(&self, input: [usize; 2]) -> [usize; 2] {
        input.map(|s| ((self.scale * s as f64).round() as usize).max(1))
    }

    /// The input-size window of a `C×rh×rw` map (channels `c`), `fill`
    /// where the window leaves the resized frame.
    fn window<T: Copy>(&self, src: &[T], c: usize, input: [usize; 2], fill: T) -> Vec<T> {
        let ([h, w], [rh, rw]) = (input, self.resized(input));
        let mut out = vec![fill; c * h * w];
        for k in 0..c {
            for y in 0..h {
                let sy = y as i64 + self.offset[0];
                if sy < 0 || sy >= rh as i64 {
                    continue;
                }
                for x in 0..w {
                    let sx = x as i64 + self.offset[1];
                    if sx >= 0 && sx < rw as i64 {
                        out[(k * h + y) * w + x] = src[(k * rh + sy as usize) * rw + sx as usize];
                    }
                }
            }
        }
        out
    }
}

pub use crate::tubes::class_map;

/// Frame `t` of a video with its targets: at mask resolution, each
/// segment covering at least 2 cells; or, with `full`, at the input's
/// resolution, every segment with a pixel. `crop` (training only) crops
/// and rescales it first.
pub fn frame_sample(
    video: &dyn Video,
    class: &HashMap<u32, usize>,
    t: u32,
    cfg: &SegConfig,
    full: bool,
    crop: Option<Crop>,
) -> psg4d_data::Result<Sample> {
    let [mh, mw] = if full {
        cfg.input_size
    } else {
        cfg.mask_size()
    };
    let min_cells = if full { 1 } else { 2 };
    let pan = video.panoptic(t)?;
    let native = (pan.height as usize, pan.width as usize);
    let (rgb, depth, small) = match crop {
        None => {
            let (rgb, depth) = inputs(video, t, cfg)?;
            (rgb, depth, resize_nearest(&pan.ids, native, (mh, mw)))
        }
        Some(crop) => {
            let input = cfg.input_size;
            let [rh, rw] = crop.resized(input);
            let img = image::imageops::resize(
                &video.rgb(t)?,
                rw as u32,
                rh as u32,
                image::imageops::FilterType::Triangle,
            );
            let rgb = crop.window(&normalised(&img), 3, input, 0.0);
            let d = video.depth(t)?;
            let dn = resize_nearest(&d.metres, (d.height as usize, d.width as usize), (rh, rw));
            let depth = crop.window(&depth_channels(&dn, cfg.max_depth), 2, input, 0.0);
            let ids = crop.window(&resize_nearest(&pan.ids, native, (rh, rw)), 1, input, 0);
            let small = if full {
                ids
            } else {
                resize_nearest(&ids, (input[0], input[1]), (mh, mw))
            };
            (rgb, depth, small)
        }
    };
    let mut counts: std::collections::BTreeMap<u32, usize> = std::collections::BTreeMap::new();
    for &v in &small {
        if v != 0 {
            *counts.entry(v).or_default() += 1;
        }
    }
    let (mut labels, mut masks, mut eids) = (Vec::new(), Vec::new(), Vec::new());
    for (&eid, &n) in &counts {
        let Some(&c) = class.get(&eid) else { continue };
        if n < min_cells {
            continue;
        }
        labels.push(c);
        eids.push(eid);
        masks.extend(small.iter().map(|&v| (v == eid) as u8 as f32));
    }
    Ok(Sample {
        rgb,
        depth,
        labels,
        masks,
        mask_size: [mh, mw],
        ids: eids,
    })
}

/// Flips a `C×H×W` buffer left–right.
fn flip(buf: &mut [f32], c: usize, h: usize, w: usize) {
    for k in 0..c {
        for y in 0..h {
            buf[(k * h + y) * w..(k * h + y + 1) * w].reverse();
        }
    }
}

/// The sample augmented in place: flip with probability ½,
/// brightness/contrast jitter, relative depth noise. `r` gives uniforms in
/// `[0, 1)`.
pub fn augment(mut a: Sample, cfg: &SegConfig, r: &mut dyn FnMut() -> f32) -> Sample {
    let [h, w] = cfg.input_size;
    if r() < 0.5 {
        flip(&mut a.rgb, 3, h, w);
        flip(&mut a.depth, 2, h, w);
        let [mh, mw] = a.mask_size;
        flip(&mut a.masks, a.labels.len(), mh, mw);
    }
    let (gain, bias) = (0.8 + 0.4 * r(), 0.3 * (r() - 0.5));
    for v in a.rgb.iter_mut() {
        *v = *v * gain + bias;
    }
    for i in 0..h * w {
        if a.depth[h * w + i] > 0.0 {
            a.depth[i] = (a.depth[i] * (1.0 + 0.02 * (r() - 0.5))).min(1.0);
        }
    }
    a
}

/// Stacks samples into `(rgb B×3×H×W, depth B×2×H×W)` tensors.
pub fn batch(samples: &[&Sample], cfg: &SegConfig, dev: &Device) -> CResult<(Tensor, Tensor)> {
    let [h, w] = cfg.input_size;
    let b = samples.len();
    let rgb: Vec<f32> = samples.iter().flat_map(|s| s.rgb.iter().copied()).collect();
    let depth: Vec<f32> = samples
        .iter()
        .flat_map(|s| s.depth.iter().copied())
        .collect();
    Ok((
        Tensor::from_vec(rgb, (b, 3, h, w), dev)?,
        Tensor::from_vec(depth, (b, 2, h, w), dev)?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// PyTorch's `F.interpolate(x, size, mode="bilinear",
    /// align_corners=False)` on the same inputs (torch 2 on CPU, run once
    /// in a throw-away venv; its outputs pasted here): a 2×2 grid to 4×4,
    /// and a 3×5 grid to 7×4 (taller and narrower at once).
    #[test]
    fn bilinear_matches_half_pixel_interpolation() {
        let up = resize_bilinear(&[0.0, 1.0, 2.0, 3.0], (2, 2), (4, 4));
        assert_eq!(
            up,
            [
                0.0, 0.25, 0.75, 1.0, //
                0.5, 0.75, 1.25, 1.5, //
                1.5, 1.75, 2.25, 2.5, //
                2.0, 2.25, 2.75, 3.0,
            ]
        );
        let src = [
            0.5, -1.0, 2.0, 3.0, 0.0, //
            1.0, 1.0, -2.0, 0.25, 4.0, //
            3.0, 0.0, 1.0, -1.0, 2.0,
        ];
        #[rustfmt::skip]
        let torch: [f32; 28] = [
            0.3125, 0.125, 2.625, 0.375, //
            0.410_714_27, 0.089_285_72, 2.165_178_5, 0.825_892_87, //
            0.705_357_13, -0.017_857_194, 0.785_714_27, 2.178_571_5, //
            1.0, -0.125, -0.59375, 3.53125, //
            1.696_428_7, 0.089_285_73, -0.446_428_57, 2.714_285_6, //
            2.392_857_3, 0.303_571_46, -0.299_107_13, 1.897_321_2, //
            2.625, 0.375, -0.25, 1.625,
        ];
        let ours = resize_bilinear(&src, (3, 5), (7, 4));
        for (i, (a, b)) in ours.iter().zip(torch).enumerate() {
            assert!((a - b).abs() < 1e-6, "{i}: {a} vs torch {b}");
        }
        // Same size: the identity; one cell: a constant.
        let src = [4.0, -1.0, 2.5, 7.0, 0.0, 3.0];
        assert_eq!(resize_bilinear(&src, (2, 3), (2, 3)), src);
        assert_eq!(resize_bilinear(&[5.0], (1, 1), (2, 3)), [5.0; 6]);
    }
}
