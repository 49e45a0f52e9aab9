//! Training targets of the relation model: predicted tubes are associated
//! with ground-truth tubes by volume IoU (Hungarian, IoU ≥ 0.5; or per
//! relation span, [`Association`]), each ground-truth relation gives its
//! spans to the matched pair as per-frame targets, every other co-occurring
//! pair is a negative.

use super::tokens::{co_occurring, Tubes};
use psg4d_core::{assign::hungarian, SceneGraph4D};
use serde::{Deserialize, Serialize};

/// How a predicted tube pair is given a ground-truth relation for training.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Association {
    /// One-to-one with ground-truth entities by volume IoU ≥ 0.5 over the
    /// whole video (the paper's matching rule), then every relation of the
    /// matched pair.
    #[default]
    Video,
    /// Per relation span: a pair inherits a relation over a span when each
    /// tube's IoU with its ground-truth entity, summed over that span's
    /// frames, is ≥ 0.5 (as PSG4D's `metric.py` scores). A tube found only
    /// in part of the video still learns the relations of that part.
    Span,
}

impl Association {
    pub fn is_video(&self) -> bool {
        *self == Association::Video
    }
}

/// For each predicted entity (by index in `pred.entities`), the index of
/// the ground-truth entity it is associated with: one-to-one, maximising
/// total volume IoU, kept when IoU ≥ `min_iou`.
pub fn associate(pred: &SceneGraph4D, gt: &SceneGraph4D, min_iou: f64) -> Vec<Option<usize>> {
    let (np, ng) = (pred.entities.len(), gt.entities.len());
    let n = np.max(ng);
    let mut out = vec![None; np];
    if np == 0 || ng == 0 {
        return out;
    }
    let mut iou = vec![vec![0f64; ng]; np];
    let mut cost = vec![vec![0i64; n]; n];
    for (i, p) in pred.entities.iter().enumerate() {
        for (j, g) in gt.entities.iter().enumerate() {
            iou[i][j] = p.tube.volume_iou(&g.tube).unwrap_or(0.0);
            cost[i][j] = -(iou[i][j] * 1e9).round() as i64;
        }
    }
    for (i, &j) in hungarian(&cost).iter().enumerate() {
        if i < np && j < ng && iou[i][j] >= min_iou {
            out[i] = Some(j);
        }
    }
    out
}

/// Training targets of one video.
#[derive(Debug, Clone, PartialEq)]
pub struct Targets {
    pub pairs: Vec<(usize, usize)>,
    /// 1 for pairs with at least one ground-truth relation.
    pub pair_labels: Vec<f32>,
    /// `P × T × K` per-frame predicate labels.
    pub frame_labels: Vec<f32>,
}

/// IoU of two tubes summed over frames `start..=end`: Σ|a∩b| / Σ|a∪b|
/// (0 when neither is present there).
pub fn span_iou(a: &psg4d_core::MaskTube, b: &psg4d_core::MaskTube, start: u32, end: u32) -> f64 {
    let (mut inter, mut union) = (0u64, 0u64);
    let frames = |t: &psg4d_core::MaskTube| {
        t.frames()
            .iter()
            .copied()
            .filter(|&f| f >= start && f <= end)
            .collect::<std::collections::BTreeSet<u32>>()
    };
    for f in frames(a).union(&frames(b)) {
        let (ma, mb) = (a.get(*f), b.get(*f));
        let (aa, ab) = (ma.map_or(0, |m| m.area()), mb.map_or(0, |m| m.area()));
        let i = match (ma, mb) {
            (Some(x), Some(y)) => x.intersection_area(y).unwrap_or(0),
            _ => 0,
        };
        inter += i;
        union += aa + ab - i;
    }
    if union == 0 {
        0.0
    } else {
        inter as f64 / union as f64
    }
}

/// Targets for `tubes` (built from `pred`): every positive pair, and up to
/// `negatives` other co-occurring pairs drawn with `pick(n)` (an index in
/// `0..n`). Positives come from the ground truth by `assoc`.
#[allow(clippy::too_many_arguments)]
pub fn targets(
    tubes: &Tubes,
    pred: &SceneGraph4D,
    gt: &SceneGraph4D,
    num_predicates: usize,
    negatives: usize,
    assoc: Association,
    pick: &mut dyn FnMut(usize) -> usize,
) -> Targets {
    let t_n = tubes.num_frames;
    // The predicted entity of each tube object.
    let entity: Vec<Option<usize>> = tubes
        .objects
        .iter()
        .map(|o| pred.entities.iter().position(|e| e.id == o.id))
        .collect();
    // Ground-truth relation spans, with their predicate index.
    let mut spans: Vec<(u32, u32, usize, u32, u32)> = Vec::new();
    for r in &gt.relations {
        let Some(k) = gt.vocabulary.predicate_index(&r.predicate) else {
            continue;
        };
        if k >= num_predicates {
            continue;
        }
        for sp in &r.spans {
            spans.push((r.subject, r.object, k, sp.start, sp.end));
        }
    }
    // For each tube object, the spans (index into `spans`) it may stand
    // in as subject and as object.
    let (mut as_subject, mut as_object) = (
        vec![Vec::new(); tubes.objects.len()],
        vec![Vec::new(); tubes.objects.len()],
    );
    match assoc {
        Association::Video => {
            let matched = associate(pred, gt, 0.5);
            for (i, e) in entity.iter().enumerate() {
                let Some(g) = e.and_then(|k| matched[k]).map(|j| gt.entities[j].id) else {
                    continue;
                };
                for (q, sp) in spans.iter().enumerate() {
                    if sp.0 == g {
                        as_subject[i].push(q);
                    }
                    if sp.1 == g {
                        as_object[i].push(q);
                    }
                }
            }
        }
        Association::Span => {
            let tube_of = |id: u32| gt.entities.iter().find(|e| e.id == id).map(|e| &e.tube);
            for (i, e) in entity.iter().enumerate() {
                let Some(k) = *e else { continue };
                let mine = &pred.entities[k].tube;
                for (q, &(s, o, _, a, b)) in spans.iter().enumerate() {
                    let hit = |id: u32| tube_of(id).is_some_and(|t| span_iou(mine, t, a, b) >= 0.5);
                    if hit(s) {
                        as_subject[i].push(q);
                    }
                    if hit(o) {
                        as_object[i].push(q);
                    }
                }
            }
        }
    }
    let mut pos: Vec<((usize, usize), Vec<f32>)> = Vec::new();
    let mut neg = Vec::new();
    for (i, j) in co_occurring(tubes) {
        let mut lab = vec![0f32; t_n * num_predicates];
        let mut any = false;
        for q in as_subject[i].iter().filter(|q| as_object[j].contains(q)) {
            let (_, _, k, a, b) = spans[*q];
            for t in a..=b.min(t_n.saturating_sub(1) as u32) {
                lab[t as usize * num_predicates + k] = 1.0;
                any = true;
            }
        }
        if any {
            pos.push(((i, j), lab));
        } else {
            neg.push((i, j));
        }
    }
    // Seeded partial shuffle for the negatives kept.
    let keep = negatives.min(neg.len());
    for k in 0..keep {
        let r = k + pick(neg.len() - k);
        neg.swap(k, r);
    }
    neg.truncate(keep);
    let mut out = Targets {
        pairs: Vec::new(),
        pair_labels: Vec::new(),
        frame_labels: Vec::new(),
    };
    for (p, lab) in pos {
        out.pairs.push(p);
        out.pair_labels.push(1.0);
        out.frame_labels.extend(lab);
    }
    for p in neg {
        out.pairs.push(p);
        out.pair_labels.push(0.0);
        out.frame_labels
            .extend(std::iter::repeat_n(0.0, t_n * num_predicates));
    }
    out
}
