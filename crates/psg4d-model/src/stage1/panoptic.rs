//! Mask2Former panoptic inference: per query a class score (no-object
//! excluded), masks weighted by score, each pixel to the best query, a
//! segment kept when it keeps most of its own mask; stuff of one class
//! merged. Segments carry their query embedding for the tracker.

use crate::stage1::data::resize_nearest;
use crate::stage1::model::SegOutput;
use candle_core::{IndexOp, Result, D};

/// How the mask branch's low-resolution logits (a quarter of the input
/// size) are brought to the frame's size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MaskUpsample {
    /// Each frame pixel takes its nearest mask cell (blocky edges: a cell
    /// is 4 × 3.75 pixels for a 256×320 input and a 320×240 frame). What
    /// every model trained before this option existed was scored with;
    /// a model configuration without the field reads as this.
    Nearest,
    /// Bilinear interpolation of the logits (half-pixel centres), then the
    /// sigmoid, as Mask2Former's own inference does: edges fall between
    /// cells, which matters most for small segments.
    Bilinear,
}

impl MaskUpsample {
    fn legacy() -> Self {
        MaskUpsample::Nearest
    }
}

/// Post-processing thresholds.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PanopticConfig {
    /// Lowest class score a query needs.
    pub score: f32,
    /// Fraction of a query's own mask it must keep after assignment.
    pub overlap: f32,
    /// Mask logits to the frame's size (nearest when a configuration
    /// written before this field existed leaves it out).
    #[serde(default = "MaskUpsample::legacy")]
    pub upsample: MaskUpsample,
}

impl Default for PanopticConfig {
    fn default() -> Self {
        PanopticConfig {
            score: 0.5,
            overlap: 0.8,
            upsample: MaskUpsample::Bilinear,
        }
    }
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

/// One segment of one frame at output resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct PanopticSegment {
    pub class: usize,
    pub score: f32,
    /// Row-major `H×W`.
    pub mask: Vec<bool>,
    pub embedding: Vec<f32>,
}

/// Segments of image `b` of a batch, at `out_h × out_w`. `is_stuff(class)`
/// says which classes merge.
pub fn panoptic(
    out: &SegOutput,
    b: usize,
    out_h: usize,
    out_w: usize,
    cfg: &PanopticConfig,
    is_stuff: &dyn Fn(usize) -> bool,
) -> Result<Vec<PanopticSegment>> {
    let (class, masks) = out.predictions.last().expect("at least one prediction");
    let probs: Vec<Vec<f32>> = candle_nn::ops::softmax(&class.i(b)?, D::Minus1)?.to_vec2()?;
    let logits = masks.i(b)?;
    let (q, h, w) = logits.dims3()?;
    // Nearest keeps the probabilities computed as before this option
    // existed, bit for bit; bilinear interpolates the logits.
    let cells: Vec<Vec<f32>> = match cfg.upsample {
        MaskUpsample::Nearest => candle_nn::ops::sigmoid(&logits)?,
        MaskUpsample::Bilinear => logits,
    }
    .reshape((q, h * w))?
    .to_vec2()?;
    let emb: Vec<Vec<f32>> = out.queries.i(b)?.to_vec2()?;
    let k = probs[0].len() - 1;
    let mut keep = Vec::new();
    for (qi, p) in probs.iter().enumerate() {
        let (label, score) =
            p[..k]
                .iter()
                .enumerate()
                .fold((0, f32::MIN), |a, (i, &v)| if v > a.1 { (i, v) } else { a });
        if score >= cfg.score && score > p[k] {
            keep.push((qi, label, score));
        }
    }
    if keep.is_empty() {
        return Ok(Vec::new());
    }
    let sigmoid = |v: f32| 1.0 / (1.0 + (-v).exp());
    let up: Vec<Vec<f32>> = keep
        .iter()
        .map(|&(qi, _, _)| match cfg.upsample {
            MaskUpsample::Nearest => resize_nearest(&cells[qi], (h, w), (out_h, out_w)),
            MaskUpsample::Bilinear => {
                let mut m = resize_bilinear(&cells[qi], (h, w), (out_h, out_w));
                m.iter_mut().for_each(|v| *v = sigmoid(*v));
                m
            }
        })
        .collect();
    let n = out_h * out_w;
    let mut owner = vec![usize::MAX; n];
    for (i, o) in owner.iter_mut().enumerate() {
        let mut best = (usize::MAX, 0f32);
        for (j, &(_, _, s)) in keep.iter().enumerate() {
            let v = s * up[j][i];
            if v > best.1 {
                best = (j, v);
            }
        }
        *o = best.0;
    }
    let mut segs: Vec<PanopticSegment> = Vec::new();
    let mut stuff_at: std::collections::HashMap<usize, usize> = std::collections::HashMap::new();
    for (j, &(qi, label, score)) in keep.iter().enumerate() {
        let own: usize = up[j].iter().filter(|&&v| v >= 0.5).count();
        let mask: Vec<bool> = (0..n).map(|i| owner[i] == j && up[j][i] >= 0.5).collect();
        let area = mask.iter().filter(|&&x| x).count();
        if own == 0 || area == 0 || (area as f32) < cfg.overlap * own as f32 {
            continue;
        }
        if is_stuff(label) {
            if let Some(&si) = stuff_at.get(&label) {
                let s: &mut PanopticSegment = &mut segs[si];
                for (a, b) in s.mask.iter_mut().zip(&mask) {
                    *a |= *b;
                }
                s.score = s.score.max(score);
                continue;
            }
            stuff_at.insert(label, segs.len());
        }
        segs.push(PanopticSegment {
            class: label,
            score,
            mask,
            embedding: emb[qi].clone(),
        });
    }
    Ok(segs)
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

    /// A configuration written before the field existed reads as nearest
    /// (the scores on its card were measured so); new ones are bilinear.
    #[test]
    fn configurations_without_the_field_keep_nearest() {
        let old: PanopticConfig =
            serde_json::from_str(r#"{"score": 0.5, "overlap": 0.8}"#).unwrap();
        assert_eq!(old.upsample, MaskUpsample::Nearest);
        assert_eq!(PanopticConfig::default().upsample, MaskUpsample::Bilinear);
        assert_eq!(
            serde_json::to_value(PanopticConfig::default()).unwrap()["upsample"],
            "bilinear"
        );
    }
}
