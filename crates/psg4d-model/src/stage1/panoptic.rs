//! Mask2Former panoptic inference: per query a class score (no-object
//! excluded), masks weighted by score, each pixel to the best query, a
//! segment kept when it keeps most of its own mask; stuff of one class
//! merged. Segments carry their query embedding for the tracker.

use crate::stage1::data::resize_nearest;
use crate::stage1::model::SegOutput;
use candle_core::{IndexOp, Result, D};

/// Post-processing thresholds.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PanopticConfig {
    /// Lowest class score a query needs.
    pub score: f32,
    /// Fraction of a query's own mask it must keep after assignment.
    pub overlap: f32,
}

impl Default for PanopticConfig {
    fn default() -> Self {
        PanopticConfig {
            score: 0.5,
            overlap: 0.8,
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
    let m = candle_nn::ops::sigmoid(&masks.i(b)?)?;
    let (q, h, w) = m.dims3()?;
    let mprob: Vec<Vec<f32>> = m.reshape((q, h * w))?.to_vec2()?;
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
    let up: Vec<Vec<f32>> = keep
        .iter()
        .map(|&(qi, _, _)| resize_nearest(&mprob[qi], (h, w), (out_h, out_w)))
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
