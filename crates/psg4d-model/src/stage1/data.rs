//! Training frames from any dataset the readers support: RGB and depth
//! resized to the model's input, panoptic targets at mask resolution (1/4),
//! and augmentation (horizontal flip, colour jitter, depth noise).

use crate::stage1::config::SegConfig;
use candle_core::{Device, Result as CResult, Tensor};
use psg4d_data::{Dataset, Video};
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
    let mut x = vec![0f32; 3 * h * w];
    for (i, p) in small.pixels().enumerate() {
        for c in 0..3 {
            x[c * h * w + i] = (p[c] as f32 / 255.0 - MEAN[c]) / STD[c];
        }
    }
    let d = video.depth(t)?;
    let dn = resize_nearest(&d.metres, (d.height as usize, d.width as usize), (h, w));
    let mut dx = vec![0f32; 2 * h * w];
    for (i, &z) in dn.iter().enumerate() {
        if z > 0.0 {
            dx[i] = (z / cfg.max_depth as f32).min(1.0);
            dx[h * w + i] = 1.0;
        }
    }
    Ok((x, dx))
}

/// Frames `0, stride, 2·stride, …` of the given videos, with targets: at
/// mask resolution, each segment covering at least 2 cells; or, with
/// `full`, at the input's resolution, every segment with a pixel.
pub fn load(
    ds: &dyn Dataset,
    ids: &[String],
    stride: u32,
    cfg: &SegConfig,
    full: bool,
) -> psg4d_data::Result<Vec<Sample>> {
    let vocab = ds.vocabulary().clone();
    let [mh, mw] = if full {
        cfg.input_size
    } else {
        cfg.mask_size()
    };
    let min_cells = if full { 1 } else { 2 };
    let mut out = Vec::new();
    for id in ids {
        let video = ds.video(id)?;
        let g = ds.scene_graph(id, false)?;
        let class: HashMap<u32, usize> = g
            .entities
            .iter()
            .filter_map(|e| vocab.category_index(&e.category).map(|c| (e.id, c)))
            .collect();
        for t in (0..video.num_frames()).step_by(stride.max(1) as usize) {
            let (rgb, depth) = inputs(video.as_ref(), t, cfg)?;
            let pan = video.panoptic(t)?;
            let small = resize_nearest(
                &pan.ids,
                (pan.height as usize, pan.width as usize),
                (mh, mw),
            );
            let mut counts: std::collections::BTreeMap<u32, usize> =
                std::collections::BTreeMap::new();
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
            out.push(Sample {
                rgb,
                depth,
                labels,
                masks,
                mask_size: [mh, mw],
                ids: eids,
            });
        }
    }
    Ok(out)
}

/// Flips a `C×H×W` buffer left–right.
fn flip(buf: &mut [f32], c: usize, h: usize, w: usize) {
    for k in 0..c {
        for y in 0..h {
            buf[(k * h + y) * w..(k * h + y + 1) * w].reverse();
        }
    }
}

/// An augmented copy: flip with probability ½, brightness/contrast jitter,
/// relative depth noise. `r` gives uniforms in `[0, 1)`.
pub fn augment(s: &Sample, cfg: &SegConfig, r: &mut dyn FnMut() -> f32) -> Sample {
    let [h, w] = cfg.input_size;
    let mut a = s.clone();
    if r() < 0.5 {
        flip(&mut a.rgb, 3, h, w);
        flip(&mut a.depth, 2, h, w);
        let [mh, mw] = s.mask_size;
        flip(&mut a.masks, s.labels.len(), mh, mw);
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
