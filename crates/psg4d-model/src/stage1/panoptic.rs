//! Mask2Former panoptic inference: per query a class score (no-object
//! excluded), masks weighted by score, each pixel to the best query, a
//! segment kept when it keeps most of its own mask; stuff of one class
//! merged. Segments carry their query embedding for the tracker.

use crate::stage1::data::{resize_bilinear, resize_nearest};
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

    /// The name configurations and `calibrate --upsample` use.
    pub fn name(self) -> &'static str {
        match self {
            MaskUpsample::Nearest => "nearest",
            MaskUpsample::Bilinear => "bilinear",
        }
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
