//! HOTA (Luiten et al., IJCV 2021) with its parts DetA, AssA and LocA, by
//! the definitions of the TrackEval implementation: at each localisation
//! threshold α = 0.05, 0.10, …, 0.95 predictions are matched to ground
//! truth frame by frame (Hungarian on similarity weighted by the two
//! tracks' overall alignment), DetA = TP / (TP + FN + FP), AssA the mean over
//! true positives of the Jaccard overlap of the matched tracks' matches,
//! HOTA_α = √(DetA_α · AssA_α), and HOTA their mean over α. Videos combine
//! by summing TP, FN and FP and weighting AssA and LocA by TP.
//!
//! The similarity here is mask IoU ([`graph_frames`]); [`sequence`] takes
//! any.

use psg4d_core::assign::hungarian;
use psg4d_core::SceneGraph4D;

/// The 19 localisation thresholds, as TrackEval spaces them.
pub fn alphas() -> Vec<f64> {
    (0..19).map(|k| 0.05 + k as f64 * 0.05).collect()
}

/// One frame's detections: ground-truth and predicted track ids (indices
/// into the video's id lists) and their similarities, row-major
/// `gt × pred`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    pub gt: Vec<usize>,
    pub pred: Vec<usize>,
    pub similarity: Vec<f64>,
}

/// A video's HOTA counts at every threshold.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Counts {
    pub tp: Vec<f64>,
    #[serde(rename = "fn")]
    pub fn_: Vec<f64>,
    pub fp: Vec<f64>,
    pub ass_a: Vec<f64>,
    pub ass_re: Vec<f64>,
    pub ass_pr: Vec<f64>,
    pub loc_a: Vec<f64>,
}

/// HOTA and its parts (fractions, averaged over the thresholds).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Scores {
    pub hota: f64,
    pub det_a: f64,
    pub ass_a: f64,
    pub loc_a: f64,
    pub det_re: f64,
    pub det_pr: f64,
    pub ass_re: f64,
    pub ass_pr: f64,
}

/// The HOTA counts of one video of `n_gt` ground-truth and `n_pred`
/// predicted tracks.
pub fn sequence(frames: &[Frame], n_gt: usize, n_pred: usize) -> Counts {
    let al = alphas();
    let na = al.len();
    let mut c = Counts {
        tp: vec![0.0; na],
        fn_: vec![0.0; na],
        fp: vec![0.0; na],
        ass_a: vec![0.0; na],
        ass_re: vec![0.0; na],
        ass_pr: vec![0.0; na],
        loc_a: vec![0.0; na],
    };
    let (gt_dets, pred_dets): (usize, usize) = frames
        .iter()
        .fold((0, 0), |(g, p), f| (g + f.gt.len(), p + f.pred.len()));
    if pred_dets == 0 || gt_dets == 0 {
        c.fn_ = vec![gt_dets as f64; na];
        c.fp = vec![pred_dets as f64; na];
        c.loc_a = vec![1.0; na];
        return c;
    }
    // Overall alignment of every (gt, pred) pair of tracks: their summed
    // per-frame similarity, each normalised by the frame's competing
    // similarities, over the union of their frames.
    let mut potential = vec![0.0; n_gt * n_pred];
    let (mut gt_count, mut pred_count) = (vec![0.0; n_gt], vec![0.0; n_pred]);
    for f in frames {
        let (g, p) = (f.gt.len(), f.pred.len());
        let row: Vec<f64> = (0..g)
            .map(|i| f.similarity[i * p..(i + 1) * p].iter().sum())
            .collect();
        let col: Vec<f64> = (0..p)
            .map(|j| (0..g).map(|i| f.similarity[i * p + j]).sum())
            .collect();
        for i in 0..g {
            for j in 0..p {
                let s = f.similarity[i * p + j];
                let denom = col[j] + row[i] - s;
                if denom > f64::EPSILON {
                    potential[f.gt[i] * n_pred + f.pred[j]] += s / denom;
                }
            }
        }
        f.gt.iter().for_each(|&i| gt_count[i] += 1.0);
        f.pred.iter().for_each(|&j| pred_count[j] += 1.0);
    }
    let align: Vec<f64> = (0..n_gt * n_pred)
        .map(|k| {
            let (i, j) = (k / n_pred, k % n_pred);
            potential[k] / (gt_count[i] + pred_count[j] - potential[k])
        })
        .collect();
    let mut matches = vec![vec![0.0; n_gt * n_pred]; na];
    for f in frames {
        let (g, p) = (f.gt.len(), f.pred.len());
        if g == 0 || p == 0 {
            for a in 0..na {
                c.fp[a] += p as f64;
                c.fn_[a] += g as f64;
            }
            continue;
        }
        // Maximise Σ alignment · similarity (Hungarian on a square cost).
        let n = g.max(p);
        let mut cost = vec![vec![0i64; n]; n];
        for i in 0..g {
            for j in 0..p {
                let score = align[f.gt[i] * n_pred + f.pred[j]] * f.similarity[i * p + j];
                cost[i][j] = -(score * 1e12).round() as i64;
            }
        }
        let assign = hungarian(&cost);
        let pairs: Vec<(usize, usize)> = assign
            .iter()
            .enumerate()
            .filter(|&(i, &j)| i < g && j < p)
            .map(|(i, &j)| (i, j))
            .collect();
        for (a, &alpha) in al.iter().enumerate() {
            let mut tp = 0usize;
            for &(i, j) in &pairs {
                let s = f.similarity[i * p + j];
                if s >= alpha - f64::EPSILON {
                    tp += 1;
                    c.loc_a[a] += s;
                    matches[a][f.gt[i] * n_pred + f.pred[j]] += 1.0;
                }
            }
            c.tp[a] += tp as f64;
            c.fn_[a] += (g - tp) as f64;
            c.fp[a] += (p - tp) as f64;
        }
    }
    for (a, counts) in matches.iter().enumerate() {
        let (mut aa, mut re, mut pr) = (0.0, 0.0, 0.0);
        for (k, &m) in counts.iter().enumerate() {
            if m == 0.0 {
                continue;
            }
            let (i, j) = (k / n_pred, k % n_pred);
            aa += m * m / (gt_count[i] + pred_count[j] - m).max(1.0);
            re += m * m / gt_count[i].max(1.0);
            pr += m * m / pred_count[j].max(1.0);
        }
        let tp = c.tp[a].max(1.0);
        c.ass_a[a] = aa / tp;
        c.ass_re[a] = re / tp;
        c.ass_pr[a] = pr / tp;
        c.loc_a[a] = c.loc_a[a].max(1e-10) / c.tp[a].max(1e-10);
    }
    c
}

/// The scores of videos' counts together: TP, FN and FP summed, AssA,
/// AssRe, AssPr and LocA weighted by TP, each threshold's HOTA from those,
/// then the mean over thresholds.
pub fn combine(videos: &[Counts]) -> Scores {
    let na = alphas().len();
    let mut s = Scores::default();
    for a in 0..na {
        let sum = |f: &dyn Fn(&Counts) -> f64| videos.iter().map(f).sum::<f64>();
        let (tp, fn_, fp) = (sum(&|c| c.tp[a]), sum(&|c| c.fn_[a]), sum(&|c| c.fp[a]));
        let weighted = |f: &dyn Fn(&Counts) -> f64| sum(&|c| f(c) * c.tp[a]) / tp.max(1.0);
        let (ass_a, ass_re, ass_pr) = (
            weighted(&|c| c.ass_a[a]),
            weighted(&|c| c.ass_re[a]),
            weighted(&|c| c.ass_pr[a]),
        );
        let loc_a = sum(&|c| c.loc_a[a] * c.tp[a]).max(1e-10) / tp.max(1e-10);
        let det_re = tp / (tp + fn_).max(1.0);
        let det_pr = tp / (tp + fp).max(1.0);
        let det_a = tp / (tp + fn_ + fp).max(1.0);
        s.hota += (det_a * ass_a).sqrt();
        s.det_a += det_a;
        s.ass_a += ass_a;
        s.loc_a += loc_a;
        s.det_re += det_re;
        s.det_pr += det_pr;
        s.ass_re += ass_re;
        s.ass_pr += ass_pr;
    }
    let n = na as f64;
    Scores {
        hota: s.hota / n,
        det_a: s.det_a / n,
        ass_a: s.ass_a / n,
        loc_a: s.loc_a / n,
        det_re: s.det_re / n,
        det_pr: s.det_pr / n,
        ass_re: s.ass_re / n,
        ass_pr: s.ass_pr / n,
    }
}

/// The frames of a prediction against ground truth for [`sequence`]:
/// every thing entity a track, similarity the mask IoU per frame. Returns
/// the frames and the numbers of ground-truth and predicted tracks.
pub fn graph_frames(gt: &SceneGraph4D, pred: &SceneGraph4D) -> (Vec<Frame>, usize, usize) {
    let things = |g: &SceneGraph4D| -> Vec<usize> {
        (0..g.entities.len())
            .filter(|&k| g.vocabulary.is_thing(&g.entities[k].category))
            .collect()
    };
    let (tg, tp) = (things(gt), things(pred));
    let n_frames = gt.num_frames.max(pred.num_frames);
    let mut frames = Vec::with_capacity(n_frames as usize);
    for t in 0..n_frames {
        let present = |g: &SceneGraph4D, ids: &[usize]| -> Vec<usize> {
            (0..ids.len())
                .filter(|&k| g.entities[ids[k]].tube.get(t).is_some())
                .collect()
        };
        let (g, p) = (present(gt, &tg), present(pred, &tp));
        let mut similarity = Vec::with_capacity(g.len() * p.len());
        for &i in &g {
            let mg = gt.entities[tg[i]].tube.get(t).expect("present");
            for &j in &p {
                let mp = pred.entities[tp[j]].tube.get(t).expect("present");
                similarity.push(mg.iou(mp).unwrap_or(0.0));
            }
        }
        frames.push(Frame {
            gt: g,
            pred: p,
            similarity,
        });
    }
    (frames, tg.len(), tp.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(gt: &[usize], pred: &[usize], sim: &[f64]) -> Frame {
        Frame {
            gt: gt.to_vec(),
            pred: pred.to_vec(),
            similarity: sim.to_vec(),
        }
    }

    /// Perfect tracking of one object: every part is 1.
    #[test]
    fn perfect_tracking_scores_one() {
        let f: Vec<Frame> = (0..5).map(|_| frame(&[0], &[0], &[1.0])).collect();
        let s = combine(&[sequence(&f, 1, 1)]);
        assert_eq!((s.hota, s.det_a, s.ass_a, s.loc_a), (1.0, 1.0, 1.0, 1.0));
    }

    /// One object tracked by two ids, each for half of its 4 frames, at
    /// IoU 1: DetA 1, and each match's tracks share 2 of 4 + 2 − 2 = 4
    /// detections, so AssA = 0.5 and HOTA = √0.5.
    #[test]
    fn an_identity_switch_halves_association() {
        let f = vec![
            frame(&[0], &[0], &[1.0]),
            frame(&[0], &[0], &[1.0]),
            frame(&[0], &[1], &[1.0]),
            frame(&[0], &[1], &[1.0]),
        ];
        let s = combine(&[sequence(&f, 1, 2)]);
        assert_eq!(s.det_a, 1.0);
        assert!((s.ass_a - 0.5).abs() < 1e-12, "{}", s.ass_a);
        assert!((s.hota - 0.5f64.sqrt()).abs() < 1e-12, "{}", s.hota);
    }

    /// A detection at IoU 0.5 is a true positive for the 10 thresholds up
    /// to 0.5 and a miss plus a false positive above: DetA is 10/19 · 1 +
    /// 9/19 · 0, LocA 0.5.
    #[test]
    fn localisation_thresholds_split_matches() {
        let f = vec![frame(&[0], &[0], &[0.5])];
        let s = combine(&[sequence(&f, 1, 1)]);
        assert!((s.det_a - 10.0 / 19.0).abs() < 1e-12, "{}", s.det_a);
        assert!(
            (s.loc_a - (10.0 * 0.5 + 9.0 * 1.0) / 19.0).abs() < 1e-9,
            "{}",
            s.loc_a
        );
        assert!((s.hota - 10.0 / 19.0).abs() < 1e-12, "{}", s.hota);
    }

    /// No prediction: everything missed.
    #[test]
    fn nothing_predicted_scores_zero() {
        let f = vec![frame(&[0], &[], &[])];
        let s = combine(&[sequence(&f, 1, 0)]);
        assert_eq!((s.hota, s.det_a, s.ass_a), (0.0, 0.0, 0.0));
    }
}
