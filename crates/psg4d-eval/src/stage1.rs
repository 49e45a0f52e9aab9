//! Stage-1 metrics (`docs/formats.md` §3.3): per-frame panoptic quality, video
//! panoptic quality with tube IoU, and identity metrics for tracks.
//!
//! The rules, fixed here so the numbers can be reproduced:
//!
//! - **Per-frame PQ / SQ / RQ** follow the COCO panoptic evaluation
//!   (panopticapi) with every frame of every video treated as one image: a
//!   predicted and a ground-truth segment of the same category match when
//!   `IoU > 0.5`, where the union leaves out the part of the prediction that
//!   lies on ground-truth void (pixels no ground-truth entity covers). An
//!   unmatched prediction counts as a false positive unless more than half of
//!   it lies on void. Counts are summed over all frames per category;
//!   `PQ = ΣIoU / (TP + FP/2 + FN/2)`, `SQ = ΣIoU / TP`, `RQ = TP / (TP + FP/2 + FN/2)`,
//!   and the `all` / `things` / `stuff` figures are means over the categories
//!   with at least one TP, FP or FN.
//! - **VPQ** applies the same rules to whole tubes: intersections, areas and
//!   void overlaps are summed over the clip before the `> 0.5` test, so a
//!   tube matches only if it is right over the whole video.
//! - **Tracks** (thing entities only; a pair must share the category): a
//!   detection is a (entity, frame) with a non-empty mask, and a predicted
//!   detection covers a ground-truth one when their plain mask IoU is above
//!   0.5. IDF1 uses the one-to-one track assignment that maximises covered
//!   detections (Hungarian algorithm); ID switches and MOTA use the CLEAR MOT
//!   rule (a ground truth keeps last frame's partner while it still covers it,
//!   otherwise takes the best free one; a switch is a partner different from
//!   its previous one).
//! - Masks of one ground-truth frame may overlap; void is their union.
//!   Predicted masks may overlap too; each frame's matching is made one-to-one
//!   by taking candidate pairs in decreasing IoU (ties by entity order).
//! - A predicted entity of a category the ground-truth vocabulary lacks is a
//!   false positive of that category (classified by the prediction's
//!   vocabulary).
//! - **Recall** of a category is `TP / (TP + FN)` of the per-frame matching.
//! - **Size buckets** (thing segments only) use COCO's 32² and 96² pixel
//!   thresholds scaled from a 640×480 frame to the video's frame area: a
//!   segment is *small* below `area·32²/(640·480)`, *large* above
//!   `area·96²/(640·480)`, else *medium*. A match counts in the bucket of its
//!   ground truth, a missed ground truth in its own, an unmatched prediction
//!   in the bucket of its own area (COCO's area ranges do the same).

use crate::error::EvalError;
use psg4d_core::assign::hungarian;
use psg4d_core::{Mask, SceneGraph4D};
use serde::{Deserialize, Serialize};
use serde_json::{json, Map, Value};
use std::collections::{BTreeMap, HashMap};

/// Panoptic-quality counts of one category.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PqCounts {
    pub tp: u64,
    pub fp: u64,
    #[serde(rename = "fn")]
    pub fn_: u64,
    pub iou_sum: f64,
}

impl PqCounts {
    fn add(&mut self, o: &PqCounts) {
        self.tp += o.tp;
        self.fp += o.fp;
        self.fn_ += o.fn_;
        self.iou_sum += o.iou_sum;
    }

    fn is_empty(&self) -> bool {
        self.tp + self.fp + self.fn_ == 0
    }

    /// `(PQ, SQ, RQ)` as fractions.
    pub fn quality(&self) -> (f64, f64, f64) {
        let denom = self.tp as f64 + 0.5 * self.fp as f64 + 0.5 * self.fn_ as f64;
        if denom == 0.0 {
            return (0.0, 0.0, 0.0);
        }
        let sq = if self.tp == 0 {
            0.0
        } else {
            self.iou_sum / self.tp as f64
        };
        (self.iou_sum / denom, sq, self.tp as f64 / denom)
    }
}

/// Per-category counts, frame level and tube level.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CategoryCounts {
    pub thing: bool,
    pub frame: PqCounts,
    pub tube: PqCounts,
    /// Frame-level counts of thing segments by size: small, medium, large
    /// (absent in shard files written before they existed: zero).
    #[serde(default)]
    pub by_size: [PqCounts; 3],
}

/// Names of the size buckets, in [`CategoryCounts::by_size`] order.
pub const SIZE_BUCKETS: [&str; 3] = ["small", "medium", "large"];

/// The size bucket of a segment of `area` pixels in a `frame_area` frame.
pub fn size_bucket(area: u64, frame_area: u64) -> usize {
    let scale = frame_area as f64 / (640.0 * 480.0);
    let a = area as f64;
    if a < 32.0 * 32.0 * scale {
        0
    } else if a <= 96.0 * 96.0 * scale {
        1
    } else {
        2
    }
}

/// Identity counts of thing tracks.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackCounts {
    pub gt_tracks: u64,
    pub pred_tracks: u64,
    pub gt_detections: u64,
    pub pred_detections: u64,
    /// Detections covered under the best one-to-one track assignment.
    pub idtp: u64,
    /// Per-frame CLEAR MOT matches.
    pub matches: u64,
    pub id_switches: u64,
    /// CLEAR MOT fragmentations: times a ground-truth track goes from
    /// tracked to untracked and is tracked again later (absent in shard
    /// files written before they were counted: 0).
    #[serde(default)]
    pub fragmentations: u64,
}

impl TrackCounts {
    fn add(&mut self, o: &TrackCounts) {
        self.gt_tracks += o.gt_tracks;
        self.pred_tracks += o.pred_tracks;
        self.gt_detections += o.gt_detections;
        self.pred_detections += o.pred_detections;
        self.idtp += o.idtp;
        self.matches += o.matches;
        self.id_switches += o.id_switches;
        self.fragmentations += o.fragmentations;
    }
}

/// Stage-1 counts of one video; videos add up exactly.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct VideoStage1 {
    pub video: String,
    pub categories: BTreeMap<String, CategoryCounts>,
    pub tracks: TrackCounts,
    /// HOTA's counts of the thing tracks (absent in shard files written
    /// before HOTA existed; a summary with such a video has no HOTA).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hota: Option<crate::hota::Counts>,
}

/// Greedy one-to-one matching of candidate pairs `(iou, pred, gt)` above 0.5
/// in decreasing IoU, ties by (pred, gt) order.
fn match_pairs(
    mut cands: Vec<(f64, usize, usize)>,
    np: usize,
    ng: usize,
) -> Vec<(f64, usize, usize)> {
    cands.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let (mut pu, mut gu) = (vec![false; np], vec![false; ng]);
    let mut out = Vec::new();
    for (iou, p, g) in cands {
        if !pu[p] && !gu[g] {
            pu[p] = true;
            gu[g] = true;
            out.push((iou, p, g));
        }
    }
    out
}

/// Stage-1 counts of one video. `pred = None` makes every ground-truth
/// segment a false negative. The pair must already have passed the checks
/// of [`crate::evaluate_video`] (same size and modality).
pub fn stage1_video(
    gt: &SceneGraph4D,
    pred: Option<&SceneGraph4D>,
) -> Result<VideoStage1, EvalError> {
    let err = |message: String| EvalError::Video {
        video: gt.video_id.clone(),
        message,
    };
    let mut out = VideoStage1 {
        video: gt.video_id.clone(),
        ..Default::default()
    };
    let gents = &gt.entities;
    let pents: &[psg4d_core::Entity] = pred.map(|p| p.entities.as_slice()).unwrap_or(&[]);
    let pthing = |cat: &str| -> bool {
        if gt.vocabulary.category_index(cat).is_some() {
            gt.vocabulary.is_thing(cat)
        } else {
            pred.is_some_and(|p| p.vocabulary.is_thing(cat))
        }
    };
    for e in gents {
        out.categories
            .entry(e.category.clone())
            .or_insert_with(|| CategoryCounts {
                thing: gt.vocabulary.is_thing(&e.category),
                ..Default::default()
            });
    }
    for e in pents {
        out.categories
            .entry(e.category.clone())
            .or_insert_with(|| CategoryCounts {
                thing: pthing(&e.category),
                ..Default::default()
            });
    }
    let (np, ng) = (pents.len(), gents.len());
    // Same-category pairs, the only ones any metric looks at.
    let mut same: Vec<Vec<usize>> = vec![Vec::new(); np];
    for (pi, p) in pents.iter().enumerate() {
        for (gi, g) in gents.iter().enumerate() {
            if p.category == g.category {
                same[pi].push(gi);
            }
        }
    }
    let gthing: Vec<bool> = gents
        .iter()
        .map(|e| gt.vocabulary.is_thing(&e.category))
        .collect();
    let pth: Vec<bool> = pents.iter().map(|e| pthing(&e.category)).collect();
    let mut vol_p = vec![0u64; np];
    let mut void_p = vec![0u64; np];
    let mut vol_g = vec![0u64; ng];
    let mut tube_inter: HashMap<(usize, usize), u64> = HashMap::new();
    let mut idtp_pair: HashMap<(usize, usize), u64> = HashMap::new();
    let mut last_partner: Vec<Option<usize>> = vec![None; ng];
    let mut prev_match: Vec<Option<usize>> = vec![None; ng];
    // Per ground-truth track: tracked at some frame so far, and missed
    // since it was last tracked (a fragmentation if it is tracked again).
    let (mut was_tracked, mut missed_since) = (vec![false; ng], vec![false; ng]);
    let tracks = &mut out.tracks;
    tracks.gt_tracks = gents
        .iter()
        .zip(&gthing)
        .filter(|(e, &t)| t && !e.tube.is_void())
        .count() as u64;
    tracks.pred_tracks = pents
        .iter()
        .zip(&pth)
        .filter(|(e, &t)| t && !e.tube.is_void())
        .count() as u64;
    let mut frame_counts: BTreeMap<String, PqCounts> = BTreeMap::new();
    let mut size_counts: BTreeMap<String, [PqCounts; 3]> = BTreeMap::new();
    let frame_area = gt.width as u64 * gt.height as u64;
    let bucket = |a: u64| size_bucket(a, frame_area);
    let num_frames = gt.num_frames.max(pred.map_or(0, |p| p.num_frames));
    for f in 0..num_frames {
        let gm: Vec<(usize, &Mask, u64)> = gents
            .iter()
            .enumerate()
            .filter_map(|(i, e)| e.tube.get(f).map(|m| (i, m, m.area())))
            .filter(|t| t.2 > 0)
            .collect();
        let pm: Vec<(usize, &Mask, u64)> = pents
            .iter()
            .enumerate()
            .filter_map(|(i, e)| e.tube.get(f).map(|m| (i, m, m.area())))
            .filter(|t| t.2 > 0)
            .collect();
        if gm.is_empty() && pm.is_empty() {
            continue;
        }
        for &(gi, _, a) in &gm {
            vol_g[gi] += a;
            if gthing[gi] {
                tracks.gt_detections += 1;
            }
        }
        let mut gunion: Option<Mask> = None;
        if !pm.is_empty() {
            for &(_, m, _) in &gm {
                gunion = Some(match gunion {
                    None => m.clone(),
                    Some(u) => u.union(m).map_err(|e| err(e.to_string()))?,
                });
            }
        }
        let gpos: HashMap<usize, usize> = gm.iter().enumerate().map(|(k, t)| (t.0, k)).collect();
        let mut cands = Vec::new();
        let mut track_cands = Vec::new();
        let mut pvoid = vec![0u64; pm.len()];
        for (k, &(pi, m, a)) in pm.iter().enumerate() {
            let covered = match &gunion {
                Some(u) => m.intersection_area(u).map_err(|e| err(e.to_string()))?,
                None => 0,
            };
            pvoid[k] = a - covered;
            vol_p[pi] += a;
            void_p[pi] += pvoid[k];
            if pth[pi] {
                tracks.pred_detections += 1;
            }
            for &gi in &same[pi] {
                let Some(&gk) = gpos.get(&gi) else { continue };
                let (_, g, ga) = gm[gk];
                let inter = m.intersection_area(g).map_err(|e| err(e.to_string()))?;
                if inter == 0 {
                    continue;
                }
                *tube_inter.entry((pi, gi)).or_default() += inter;
                let union = a + ga - inter - pvoid[k];
                let iou = inter as f64 / union as f64;
                if iou > 0.5 {
                    cands.push((iou, k, gk));
                }
                if gthing[gi] {
                    let plain = inter as f64 / (a + ga - inter) as f64;
                    if plain > 0.5 {
                        *idtp_pair.entry((pi, gi)).or_default() += 1;
                        track_cands.push((plain, pi, gi));
                    }
                }
            }
        }
        // Per-frame panoptic matching.
        let matched = match_pairs(cands, pm.len(), gm.len());
        let (mut pu, mut gu) = (vec![false; pm.len()], vec![false; gm.len()]);
        for &(iou, k, gk) in &matched {
            pu[k] = true;
            gu[gk] = true;
            let (gi, _, ga) = gm[gk];
            let cat = &gents[gi].category;
            let c = frame_counts.entry(cat.clone()).or_default();
            c.tp += 1;
            c.iou_sum += iou;
            if gthing[gi] {
                let b = &mut size_counts.entry(cat.clone()).or_default()[bucket(ga)];
                b.tp += 1;
                b.iou_sum += iou;
            }
        }
        for (gk, &(gi, _, ga)) in gm.iter().enumerate() {
            if !gu[gk] {
                let cat = &gents[gi].category;
                frame_counts.entry(cat.clone()).or_default().fn_ += 1;
                if gthing[gi] {
                    size_counts.entry(cat.clone()).or_default()[bucket(ga)].fn_ += 1;
                }
            }
        }
        for (k, &(pi, _, a)) in pm.iter().enumerate() {
            if !pu[k] && 2 * pvoid[k] <= a {
                let cat = &pents[pi].category;
                frame_counts.entry(cat.clone()).or_default().fp += 1;
                if pth[pi] {
                    size_counts.entry(cat.clone()).or_default()[bucket(a)].fp += 1;
                }
            }
        }
        // CLEAR MOT: keep last frame's partners that still cover, then the best free ones.
        let covers: HashMap<(usize, usize), f64> = track_cands
            .iter()
            .map(|&(iou, p, g)| ((p, g), iou))
            .collect();
        let mut taken_p: Vec<bool> = vec![false; np];
        let mut now: Vec<Option<usize>> = vec![None; ng];
        for (gi, pm_prev) in prev_match.iter().enumerate() {
            if let Some(p) = *pm_prev {
                if covers.contains_key(&(p, gi)) {
                    now[gi] = Some(p);
                    taken_p[p] = true;
                }
            }
        }
        let mut rest: Vec<(f64, usize, usize)> = track_cands
            .iter()
            .copied()
            .filter(|&(_, p, g)| now[g].is_none() && !taken_p[p])
            .collect();
        rest.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        for (_, p, g) in rest {
            if now[g].is_none() && !taken_p[p] {
                now[g] = Some(p);
                taken_p[p] = true;
            }
        }
        for (gi, m) in now.iter().enumerate() {
            if let Some(p) = *m {
                tracks.matches += 1;
                if last_partner[gi].is_some_and(|q| q != p) {
                    tracks.id_switches += 1;
                }
                last_partner[gi] = Some(p);
            }
        }
        for &(gi, _, _) in &gm {
            if !gthing[gi] {
                continue;
            }
            if now[gi].is_some() {
                if missed_since[gi] {
                    tracks.fragmentations += 1;
                    missed_since[gi] = false;
                }
                was_tracked[gi] = true;
            } else if was_tracked[gi] {
                missed_since[gi] = true;
            }
        }
        prev_match = now;
    }
    // Tube-level (VPQ) matching.
    let mut cands = Vec::new();
    for (&(pi, gi), &inter) in &tube_inter {
        let union = vol_p[pi] + vol_g[gi] - inter - void_p[pi];
        let iou = inter as f64 / union as f64;
        if iou > 0.5 {
            cands.push((iou, pi, gi));
        }
    }
    let matched = match_pairs(cands, np, ng);
    let (mut pu, mut gu) = (vec![false; np], vec![false; ng]);
    let mut tube_counts: BTreeMap<String, PqCounts> = BTreeMap::new();
    for &(iou, pi, gi) in &matched {
        pu[pi] = true;
        gu[gi] = true;
        let c = tube_counts.entry(gents[gi].category.clone()).or_default();
        c.tp += 1;
        c.iou_sum += iou;
    }
    for gi in 0..ng {
        if !gu[gi] && vol_g[gi] > 0 {
            tube_counts
                .entry(gents[gi].category.clone())
                .or_default()
                .fn_ += 1;
        }
    }
    for pi in 0..np {
        if !pu[pi] && vol_p[pi] > 0 && 2 * void_p[pi] <= vol_p[pi] {
            tube_counts
                .entry(pents[pi].category.clone())
                .or_default()
                .fp += 1;
        }
    }
    for (cat, c) in frame_counts {
        out.categories.get_mut(&cat).expect("category listed").frame = c;
    }
    for (cat, c) in tube_counts {
        out.categories.get_mut(&cat).expect("category listed").tube = c;
    }
    for (cat, c) in size_counts {
        out.categories
            .get_mut(&cat)
            .expect("category listed")
            .by_size = c;
    }
    // IDF1: best one-to-one track assignment.
    let gt_tr: Vec<usize> = (0..ng).filter(|&g| gthing[g]).collect();
    let pr_tr: Vec<usize> = (0..np).filter(|&p| pth[p]).collect();
    let n = gt_tr.len().max(pr_tr.len());
    if n > 0 && !idtp_pair.is_empty() {
        let mut cost = vec![vec![0i64; n]; n];
        for (r, &p) in pr_tr.iter().enumerate() {
            for (c, &g) in gt_tr.iter().enumerate() {
                cost[r][c] = -(idtp_pair.get(&(p, g)).copied().unwrap_or(0) as i64);
            }
        }
        let assign = hungarian(&cost);
        out.tracks.idtp = assign
            .iter()
            .enumerate()
            .map(|(r, &c)| (-cost[r][c]) as u64)
            .sum();
    }
    let empty = gt.empty_like();
    let (frames, n_gt, n_pred) = crate::hota::graph_frames(gt, pred.unwrap_or(&empty));
    out.hota = Some(crate::hota::sequence(&frames, n_gt, n_pred));
    Ok(out)
}

fn pct(x: f64) -> f64 {
    100.0 * x
}

/// Means of PQ/SQ/RQ (percent) over the non-empty categories of a group.
/// Mean panoptic quality over the categories of a group that have any
/// segment (percent).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Quality {
    pub pq: f64,
    pub sq: f64,
    pub rq: f64,
    /// Categories the means are over.
    pub categories: usize,
}

impl Quality {
    fn to_json(self) -> Value {
        json!({"PQ": self.pq, "SQ": self.sq, "RQ": self.rq, "categories": self.categories})
    }
}

/// [`Quality`] of all categories, of the thing and of the stuff ones.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Levels {
    pub all: Quality,
    pub things: Quality,
    pub stuff: Quality,
}

fn group(counts: &[&PqCounts]) -> Quality {
    let live: Vec<(f64, f64, f64)> = counts
        .iter()
        .filter(|c| !c.is_empty())
        .map(|c| c.quality())
        .collect();
    let n = live.len();
    let mean = |f: fn(&(f64, f64, f64)) -> f64| {
        if n == 0 {
            0.0
        } else {
            pct(live.iter().map(f).sum::<f64>() / n as f64)
        }
    };
    Quality {
        pq: mean(|q| q.0),
        sq: mean(|q| q.1),
        rq: mean(|q| q.2),
        categories: n,
    }
}

/// `TP / (TP + FN)` as a fraction (0 without ground truth).
fn recall(c: &PqCounts) -> f64 {
    let n = c.tp + c.fn_;
    if n == 0 {
        0.0
    } else {
        c.tp as f64 / n as f64
    }
}

fn levels_json(l: Levels) -> Value {
    json!({"all": l.all.to_json(), "things": l.things.to_json(), "stuff": l.stuff.to_json()})
}

fn size_json(b: &[PqCounts; 3]) -> Value {
    let mut m = Map::new();
    for (name, c) in SIZE_BUCKETS.iter().zip(b) {
        let (pq, sq, _) = c.quality();
        m.insert(
            name.to_string(),
            json!({"PQ": pct(pq), "SQ": pct(sq), "recall": pct(recall(c)), "tp": c.tp, "fp": c.fp, "fn": c.fn_}),
        );
    }
    Value::Object(m)
}

/// Stage-1 numbers summed over videos (in the given order; callers sort).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stage1Summary {
    pub categories: BTreeMap<String, CategoryCounts>,
    pub tracks: TrackCounts,
    pub videos: usize,
    /// HOTA of the thing tracks over the videos (`None` when a video's
    /// counts lack it).
    pub hota: Option<crate::hota::Scores>,
}

impl Stage1Summary {
    /// Adds up per-video counts.
    pub fn from_videos<'a>(videos: impl IntoIterator<Item = &'a VideoStage1>) -> Self {
        let mut s = Stage1Summary::default();
        let mut hota = Some(Vec::new());
        for v in videos {
            s.videos += 1;
            match (&mut hota, &v.hota) {
                (Some(all), Some(c)) => all.push(c.clone()),
                _ => hota = None,
            }
            for (cat, c) in &v.categories {
                let e = s
                    .categories
                    .entry(cat.clone())
                    .or_insert_with(|| CategoryCounts {
                        thing: c.thing,
                        ..Default::default()
                    });
                e.frame.add(&c.frame);
                e.tube.add(&c.tube);
                for (a, b) in e.by_size.iter_mut().zip(&c.by_size) {
                    a.add(b);
                }
            }
            s.tracks.add(&v.tracks);
        }
        s.hota = hota.map(|all| crate::hota::combine(&all));
        s
    }

    fn level(&self, pick: fn(&CategoryCounts) -> &PqCounts) -> Levels {
        let of = |keep: fn(&CategoryCounts) -> bool| {
            let counts: Vec<&PqCounts> = self
                .categories
                .values()
                .filter(|c| keep(c))
                .map(pick)
                .collect();
            group(&counts)
        };
        Levels {
            all: of(|_| true),
            things: of(|c| c.thing),
            stuff: of(|c| !c.thing),
        }
    }

    /// Frame-level panoptic quality (PQ, SQ, RQ).
    pub fn pq(&self) -> Levels {
        self.level(|c| &c.frame)
    }

    /// Tube-level panoptic quality (VPQ, VSQ, VRQ).
    pub fn vpq(&self) -> Levels {
        self.level(|c| &c.tube)
    }

    /// Thing segments of all categories together, by size bucket.
    fn things_by_size(&self) -> [PqCounts; 3] {
        let mut sizes: [PqCounts; 3] = Default::default();
        for c in self.categories.values().filter(|c| c.thing) {
            for (a, b) in sizes.iter_mut().zip(&c.by_size) {
                a.add(b);
            }
        }
        sizes
    }

    /// Recall of thing instances over all frames and thing categories
    /// (percent; 0 without thing ground truth).
    pub fn thing_recall(&self) -> f64 {
        let (tp, all) = self
            .categories
            .values()
            .filter(|c| c.thing)
            .fold((0, 0), |(tp, all), c| {
                (tp + c.frame.tp, all + c.frame.tp + c.frame.fn_)
            });
        pct(tp as f64 / all.max(1) as f64)
    }

    /// `(IDF1, IDP, IDR, MOTA)` in percent.
    pub fn identity(&self) -> (f64, f64, f64, f64) {
        let t = &self.tracks;
        let ratio = |a: u64, b: u64| {
            if b == 0 {
                0.0
            } else {
                pct(a as f64 / b as f64)
            }
        };
        let idf1 = ratio(2 * t.idtp, t.gt_detections + t.pred_detections);
        let idp = ratio(t.idtp, t.pred_detections);
        let idr = ratio(t.idtp, t.gt_detections);
        let mota = if t.gt_detections == 0 {
            0.0
        } else {
            let misses = t.gt_detections - t.matches;
            let fps = t.pred_detections - t.matches;
            pct(1.0 - (misses + fps + t.id_switches) as f64 / t.gt_detections as f64)
        };
        (idf1, idp, idr, mota)
    }

    /// The JSON of the `stage1` report key (percentages, unrounded).
    pub fn to_json(&self) -> Value {
        let mut per = Map::new();
        for (cat, c) in &self.categories {
            let (pq, sq, rq) = c.frame.quality();
            let (vpq, vsq, vrq) = c.tube.quality();
            let mut entry = json!({
                "thing": c.thing,
                "PQ": pct(pq), "SQ": pct(sq), "RQ": pct(rq),
                "recall": pct(recall(&c.frame)),
                "tp": c.frame.tp, "fp": c.frame.fp, "fn": c.frame.fn_,
                "VPQ": pct(vpq), "VSQ": pct(vsq), "VRQ": pct(vrq),
                "tube_tp": c.tube.tp, "tube_fp": c.tube.fp, "tube_fn": c.tube.fn_,
            });
            if c.thing {
                entry["by_size"] = size_json(&c.by_size);
            }
            per.insert(cat.clone(), entry);
        }
        let sizes = self.things_by_size();
        let (idf1, idp, idr, mota) = self.identity();
        let t = &self.tracks;
        let mut tracks = json!({
            "IDF1": idf1, "IDP": idp, "IDR": idr, "MOTA": mota,
            "id_switches": t.id_switches, "fragmentations": t.fragmentations,
            "gt_tracks": t.gt_tracks, "pred_tracks": t.pred_tracks,
            "gt_detections": t.gt_detections, "pred_detections": t.pred_detections,
            "idtp": t.idtp, "matches": t.matches,
        });
        if let Some(h) = &self.hota {
            for (k, v) in [
                ("HOTA", h.hota),
                ("DetA", h.det_a),
                ("AssA", h.ass_a),
                ("LocA", h.loc_a),
            ] {
                tracks[k] = json!(pct(v));
            }
        }
        json!({
            "pq": levels_json(self.pq()),
            "vpq": levels_json(self.vpq()),
            "tracks": tracks,
            "per_category": per,
            "things_by_size": size_json(&sizes),
        })
    }

    /// Human-readable lines for the report table.
    pub fn table(&self) -> String {
        use std::fmt::Write;
        let j = self.to_json();
        let mut s = String::new();
        let _ = writeln!(s, "stage 1 (segmentation and tracking):");
        let _ = writeln!(
            s,
            "  {:<10} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
            "", "PQ", "SQ", "RQ", "VPQ", "VSQ", "VRQ"
        );
        for g in ["all", "things", "stuff"] {
            let f = &j["pq"][g];
            let v = &j["vpq"][g];
            let num = |x: &Value| x.as_f64().unwrap_or(0.0);
            let _ = writeln!(
                s,
                "  {:<10} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2}",
                g,
                num(&f["PQ"]),
                num(&f["SQ"]),
                num(&f["RQ"]),
                num(&v["PQ"]),
                num(&v["SQ"]),
                num(&v["RQ"])
            );
        }
        let (idf1, _, _, mota) = self.identity();
        let hota = self
            .hota
            .map(|h| {
                format!(
                    "HOTA {:.2} (DetA {:.2}, AssA {:.2})  ",
                    pct(h.hota),
                    pct(h.det_a),
                    pct(h.ass_a)
                )
            })
            .unwrap_or_default();
        let _ = writeln!(
            s,
            "  tracks: {hota}IDF1 {:.2}  MOTA {:.2}  ID switches {}  fragmentations {}  ({} ground-truth / {} predicted thing tracks)",
            idf1,
            mota,
            self.tracks.id_switches,
            self.tracks.fragmentations,
            self.tracks.gt_tracks,
            self.tracks.pred_tracks
        );
        s.push_str(&self.category_table());
        s
    }

    /// Per-category lines (things first, then stuff, each by name) and
    /// thing recall by size.
    pub fn category_table(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "  {:<16} {:>6} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7}",
            "category", "kind", "recall", "PQ", "SQ", "RQ", "gt", "pred"
        );
        let mut rows: Vec<(&String, &CategoryCounts)> = self.categories.iter().collect();
        rows.sort_by_key(|(name, c)| (!c.thing, name.as_str()));
        for (name, c) in rows {
            let (pq, sq, rq) = c.frame.quality();
            let f = &c.frame;
            let _ = writeln!(
                s,
                "  {:<16} {:>6} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>7} {:>7}",
                name,
                if c.thing { "thing" } else { "stuff" },
                pct(recall(f)),
                pct(pq),
                pct(sq),
                pct(rq),
                f.tp + f.fn_,
                f.tp + f.fp
            );
        }
        let sizes = self.things_by_size();
        let parts: Vec<String> = SIZE_BUCKETS
            .iter()
            .zip(&sizes)
            .map(|(n, c)| format!("{n} {:.2} % of {}", pct(recall(c)), c.tp + c.fn_))
            .collect();
        let _ = writeln!(s, "  thing recall by size: {}", parts.join(", "));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quality_of_counts() {
        let c = PqCounts {
            tp: 2,
            fp: 1,
            fn_: 1,
            iou_sum: 1.5,
        };
        assert_eq!(c.quality(), (0.5, 0.75, 2.0 / 3.0));
        assert_eq!(PqCounts::default().quality(), (0.0, 0.0, 0.0));
    }
}
