//! R@K / mR@K under the paper protocol (docs/formats.md §3.1), the OpenPVSG
//! protocol (§3.2) and the PSG4D repository's own VidVRD-style evaluator
//! (§3.4, with mAP).

use psg4d_core::span::normalize_spans;
use psg4d_core::{temporal_iou, Entity, Mask, MaskTube, Relation, SceneGraph4D};
use serde::{Deserialize, Serialize};
use serde_json::{json, Map, Value};
use std::collections::{BTreeMap, HashMap};

/// Which scoring rules to apply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// The paper's: vIoU > 0.5 on both tubes, soft recall by temporal IoU.
    Psg4d,
    /// OpenPVSG's test script: per-frame hits, weak hits, an index walk.
    Pvsg,
    /// The PSG4D repository's `metric.py` (VidVRD style): span-restricted
    /// vIoU, greedy one-to-one matching in score order, per-video top K, mAP.
    Vidvrd,
}

impl Protocol {
    /// The K values a protocol reports when none are given.
    pub fn default_k(self) -> Vec<usize> {
        match self {
            Protocol::Psg4d | Protocol::Pvsg => vec![20, 50, 100],
            Protocol::Vidvrd => vec![10, 20, 50],
        }
    }
}

impl std::fmt::Display for Protocol {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(match self {
            Protocol::Psg4d => "psg4d",
            Protocol::Pvsg => "pvsg",
            Protocol::Vidvrd => "vidvrd",
        })
    }
}

pub use crate::error::EvalError;

/// What one ground-truth relation scored at each K (aligned with `Partial::k`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtRecord {
    pub video: String,
    pub index: u32,
    pub predicate: String,
    /// Paper: best temporal IoU among matches; PVSG: soft hit score.
    pub soft: Vec<f64>,
    /// Paper: some match with tIoU ≥ 0.5; PVSG: a hit (iou ≥ 0.5).
    pub hit: Vec<bool>,
    /// PVSG only: number of weak hits (iou ≥ 0.1), not stopped by the walk.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub weak: Vec<u32>,
    /// PVSG only: sum of `iou` over weak hits.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub soft_weak: Vec<f64>,
    /// VidVRD only: 0-based rank, among the video's predictions sorted by
    /// score, of the prediction the greedy matching gave this ground truth.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rank: Option<u32>,
}

/// Ranks predicted relations: by score, highest first, ties and missing
/// scores keeping file order. Returns the order and whether the file was
/// out of order (callers say so).
pub fn rank_relations(relations: &[Relation]) -> (Vec<usize>, bool) {
    let mut order: Vec<usize> = (0..relations.len()).collect();
    let key = |i: usize| relations[i].score.unwrap_or(f64::NEG_INFINITY);
    let sorted = order.windows(2).all(|w| key(w[0]) >= key(w[1]));
    if !sorted && relations.iter().all(|r| r.score.is_some()) {
        order.sort_by(|&a, &b| key(b).total_cmp(&key(a)));
        return (order, true);
    }
    (order, false)
}

fn is_present(m: Option<&Mask>) -> bool {
    m.is_some_and(|m| m.area() > 0)
}

/// Frames where both tubes are non-empty and their IoU is at least 0.5.
fn good_frames(p: &MaskTube, g: &MaskTube) -> Result<Vec<u32>, String> {
    let mut out = Vec::new();
    for (f, pm) in p.iter() {
        if pm.area() == 0 {
            continue;
        }
        if let Some(gm) = g.get(f) {
            if gm.area() > 0 && pm.iou(gm).map_err(|e| e.to_string())? >= 0.5 {
                out.push(f);
            }
        }
    }
    Ok(out)
}

fn frame_set(spans: &[psg4d_core::Span], num_frames: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for (s, e) in normalize_spans(spans) {
        out.extend((s as u32)..(e.min(num_frames as u64) as u32));
    }
    out
}

fn contains(sorted: &[u32], f: u32) -> bool {
    sorted.binary_search(&f).is_ok()
}

fn set_iou(a: &[u32], b: &[u32]) -> f64 {
    let inter = a.iter().filter(|f| contains(b, **f)).count();
    let union = a.len() + b.len() - inter;
    if union == 0 {
        0.0
    } else {
        inter as f64 / union as f64
    }
}

fn check_pair(gt: &SceneGraph4D, pred: &SceneGraph4D) -> Result<(), String> {
    if pred.modality != gt.modality {
        return Err(format!(
            "prediction modality {:?} differs from the ground truth's {:?}",
            pred.modality, gt.modality
        ));
    }
    if (pred.height, pred.width) != (gt.height, gt.width) {
        return Err(format!(
            "prediction masks are {}x{} (height x width) but the ground truth's are {}x{}",
            pred.height, pred.width, gt.height, gt.width
        ));
    }
    let problems = psg4d_core::validate(pred);
    if !problems.is_empty() {
        let list: Vec<String> = problems.iter().map(|p| p.to_string()).collect();
        return Err(format!("invalid prediction: {}", list.join("; ")));
    }
    Ok(())
}

/// Scores every ground-truth relation of one video at each K. `pred = None`
/// (no prediction for the video) scores zero everywhere. Returns the records
/// and warnings (e.g. predictions that were not in rank order).
pub fn evaluate_video(
    protocol: Protocol,
    ks: &[usize],
    gt: &SceneGraph4D,
    pred: Option<&SceneGraph4D>,
) -> Result<(Vec<GtRecord>, Vec<String>), EvalError> {
    let err = |message: String| EvalError::Video {
        video: gt.video_id.clone(),
        message,
    };
    let mut warnings = Vec::new();
    let empty = gt.empty_like();
    let pred = match pred {
        Some(p) => {
            check_pair(gt, p).map_err(err)?;
            p
        }
        None => &empty,
    };
    let (order, resorted) = rank_relations(&pred.relations);
    let scored = pred.relations.iter().filter(|r| r.score.is_some()).count();
    if scored > 0 && scored < pred.relations.len() {
        warnings.push(format!(
            "video {}: {} of {} predicted relations have no score; ranked in file order",
            gt.video_id,
            pred.relations.len() - scored,
            pred.relations.len()
        ));
    }
    if resorted {
        warnings.push(format!(
            "video {}: predicted relations were not sorted by score; sorted them (stable)",
            gt.video_id
        ));
    }
    let kmax = ks.iter().copied().max().unwrap_or(0);
    let pent: HashMap<u32, &Entity> = pred.entities.iter().map(|e| (e.id, e)).collect();
    let gent: HashMap<u32, &Entity> = gt.entities.iter().map(|e| (e.id, e)).collect();
    let gt_problems = psg4d_core::validate(gt);
    if !gt_problems.is_empty() {
        return Err(err(format!("invalid ground truth: {}", gt_problems[0])));
    }
    let mut viou_ok: HashMap<(u32, u32), bool> = HashMap::new();
    let mut good: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
    let mut records = Vec::with_capacity(gt.relations.len());
    for (gi, g) in gt.relations.iter().enumerate() {
        let (gs, go) = (gent[&g.subject], gent[&g.object]);
        let n = ks.len();
        let mut rec = GtRecord {
            video: gt.video_id.clone(),
            index: gi as u32,
            predicate: g.predicate.clone(),
            soft: vec![0.0; n],
            hit: vec![false; n],
            weak: Vec::new(),
            soft_weak: Vec::new(),
            rank: None,
        };
        match protocol {
            // Matched for the whole video below.
            Protocol::Vidvrd => {}
            Protocol::Psg4d => {
                for (rank, &pi) in order.iter().take(kmax).enumerate() {
                    let r = &pred.relations[pi];
                    if r.predicate != g.predicate {
                        continue;
                    }
                    let (ps, po) = (pent[&r.subject], pent[&r.object]);
                    if ps.category != gs.category || po.category != go.category {
                        continue;
                    }
                    let mut ok = |p: &Entity, q: &Entity| -> Result<bool, EvalError> {
                        if let Some(&v) = viou_ok.get(&(p.id, q.id)) {
                            return Ok(v);
                        }
                        let v = p.tube.volume_iou(&q.tube).map_err(|e| err(e.to_string()))? > 0.5;
                        viou_ok.insert((p.id, q.id), v);
                        Ok(v)
                    };
                    if !ok(ps, gs)? || !ok(po, go)? {
                        continue;
                    }
                    let t = temporal_iou(&r.spans, &g.spans);
                    for (ki, &k) in ks.iter().enumerate() {
                        if rank < k {
                            rec.soft[ki] = rec.soft[ki].max(t);
                            rec.hit[ki] |= t >= 0.5;
                        }
                    }
                }
            }
            Protocol::Pvsg => {
                rec.weak = vec![0; n];
                rec.soft_weak = vec![0.0; n];
                let frames = frame_set(&g.spans, gt.num_frames);
                let gt_real: Vec<u32> = frames
                    .iter()
                    .copied()
                    .filter(|&f| is_present(gs.tube.get(f)) && is_present(go.tube.get(f)))
                    .collect();
                for (idx, &pi) in order.iter().enumerate() {
                    if idx >= kmax {
                        break;
                    }
                    let r = &pred.relations[pi];
                    let (ps, po) = (pent[&r.subject], pent[&r.object]);
                    if ps.tube.is_void() || po.tube.is_void() {
                        continue;
                    }
                    if ps.category != gs.category
                        || po.category != go.category
                        || r.predicate != g.predicate
                    {
                        continue;
                    }
                    let mut frames_ok = |p: &Entity, q: &Entity| -> Result<Vec<u32>, EvalError> {
                        if let Some(v) = good.get(&(p.id, q.id)) {
                            return Ok(v.clone());
                        }
                        let v = good_frames(&p.tube, &q.tube).map_err(err)?;
                        good.insert((p.id, q.id), v.clone());
                        Ok(v)
                    };
                    let (s_ok, o_ok) = (frames_ok(ps, gs)?, frames_ok(po, go)?);
                    let hit: Vec<u32> = frames
                        .iter()
                        .copied()
                        .filter(|&f| contains(&s_ok, f) && contains(&o_ok, f))
                        .collect();
                    let pspan = frame_set(&r.spans, u32::MAX);
                    let hit_in_span: Vec<u32> = hit
                        .iter()
                        .copied()
                        .filter(|&f| contains(&pspan, f))
                        .collect();
                    let iou = set_iou(&hit_in_span, &gt_real);
                    if iou >= 0.1 {
                        for (ki, &k) in ks.iter().enumerate() {
                            if idx < k {
                                rec.weak[ki] += 1;
                                rec.soft_weak[ki] += iou;
                            }
                        }
                    }
                    if iou >= 0.5 {
                        for (ki, &k) in ks.iter().enumerate() {
                            if idx < k {
                                rec.hit[ki] = true;
                                rec.soft[ki] = iou;
                            }
                        }
                        break;
                    }
                }
            }
        }
        records.push(rec);
    }
    if protocol == Protocol::Vidvrd {
        vidvrd_match(ks, gt, pred, &gent, &pent, &order, &mut records).map_err(err)?;
    }
    Ok((records, warnings))
}

/// vIoU of two tubes restricted to the frames where each relation holds
/// (§3.4): the intersection counts frames in both span sets, the union is
/// the ground-truth tube on its spans plus the predicted tube on its spans
/// minus the intersection; 0 when the union is empty.
fn span_viou(
    g: &MaskTube,
    g_frames: &[u32],
    p: &MaskTube,
    p_frames: &[u32],
) -> Result<f64, String> {
    let on = |t: &MaskTube, frames: &[u32]| -> u64 {
        t.iter()
            .filter(|(f, _)| contains(frames, *f))
            .map(|(_, m)| m.area())
            .sum()
    };
    let mut inter = 0u64;
    for (f, gm) in g.iter() {
        if contains(g_frames, f) && contains(p_frames, f) {
            if let Some(pm) = p.get(f) {
                inter += gm.intersection_area(pm).map_err(|e| e.to_string())?;
            }
        }
    }
    let union = on(g, g_frames) + on(p, p_frames) - inter;
    Ok(if union == 0 {
        0.0
    } else {
        inter as f64 / union as f64
    })
}

/// The greedy one-to-one matching of `metric.py`: every prediction in rank
/// order takes the unmatched ground truth of the same (subject category,
/// object category, predicate) with the largest `min(vIoU subject, vIoU
/// object) ≥ 0.5` (the first on ties); hits at K are the matches made by
/// the top K predictions.
fn vidvrd_match(
    ks: &[usize],
    gt: &SceneGraph4D,
    pred: &SceneGraph4D,
    gent: &HashMap<u32, &Entity>,
    pent: &HashMap<u32, &Entity>,
    order: &[usize],
    records: &mut [GtRecord],
) -> Result<(), String> {
    let g_frames: Vec<Vec<u32>> = gt
        .relations
        .iter()
        .map(|g| frame_set(&g.spans, gt.num_frames))
        .collect();
    let mut matched = vec![false; gt.relations.len()];
    for (rank, &pi) in order.iter().enumerate() {
        let r = &pred.relations[pi];
        let (ps, po) = (pent[&r.subject], pent[&r.object]);
        let p_frames = frame_set(&r.spans, u32::MAX);
        let mut best: Option<(usize, f64)> = None;
        for (gi, g) in gt.relations.iter().enumerate() {
            let (gs, go) = (gent[&g.subject], gent[&g.object]);
            if matched[gi]
                || g.predicate != r.predicate
                || gs.category != ps.category
                || go.category != po.category
            {
                continue;
            }
            let s = span_viou(&gs.tube, &g_frames[gi], &ps.tube, &p_frames)?;
            let o = span_viou(&go.tube, &g_frames[gi], &po.tube, &p_frames)?;
            let ov = s.min(o);
            if ov >= 0.5 && best.is_none_or(|(_, b)| ov > b) {
                best = Some((gi, ov));
            }
        }
        if let Some((gi, _)) = best {
            matched[gi] = true;
            let rec = &mut records[gi];
            rec.rank = Some(rank as u32);
            for (ki, &k) in ks.iter().enumerate() {
                let hit = rank < k;
                rec.hit[ki] = hit;
                rec.soft[ki] = hit as u8 as f64;
            }
        }
    }
    Ok(())
}

/// VOC average precision (all-point interpolation) of one video from the
/// ranks of its true positives and its number of ground truths: precision
/// at each hit, made monotone from the right, times the recall step.
pub fn voc_ap(hit_ranks: &[u32], ground_truths: usize) -> f64 {
    if ground_truths == 0 {
        return 0.0;
    }
    let mut ranks = hit_ranks.to_vec();
    ranks.sort_unstable();
    let precision: Vec<f64> = ranks
        .iter()
        .enumerate()
        .map(|(i, &r)| (i + 1) as f64 / (r + 1) as f64)
        .collect();
    let mut ap = 0.0;
    let mut running = 0.0f64;
    for p in precision.iter().rev() {
        running = running.max(*p);
        ap += running;
    }
    ap / ground_truths as f64
}

/// Per-ground-truth records of one run or shard, mergeable exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Partial {
    pub format: String,
    pub protocol: Protocol,
    pub k: Vec<usize>,
    /// Ground-truth videos evaluated.
    pub videos: Vec<String>,
    /// Ground-truth videos that had no prediction (scored zero).
    pub missing_predictions: Vec<String>,
    /// Predictions whose video is not in the ground truth.
    pub unknown_predictions: Vec<String>,
    pub warnings: Vec<String>,
    pub records: Vec<GtRecord>,
    /// Stage-1 counts per video (§3.3).
    #[serde(default)]
    pub stage1: Vec<crate::stage1::VideoStage1>,
    #[serde(default)]
    pub inputs: Map<String, Value>,
    /// Predicate groups of the ground truth's vocabulary (for recall by
    /// group; empty when it has none).
    #[serde(default)]
    pub predicate_groups: BTreeMap<String, Vec<String>>,
}

/// The `format` tag of partial-count files.
pub const PARTIAL_FORMAT: &str = "psg4d-eval-partial";

impl Partial {
    /// An empty partial for a protocol and K list.
    pub fn new(protocol: Protocol, k: Vec<usize>) -> Self {
        Partial {
            format: PARTIAL_FORMAT.into(),
            protocol,
            k,
            videos: Vec::new(),
            missing_predictions: Vec::new(),
            unknown_predictions: Vec::new(),
            warnings: Vec::new(),
            records: Vec::new(),
            stage1: Vec::new(),
            inputs: Map::new(),
            predicate_groups: BTreeMap::new(),
        }
    }

    /// Combines shards; they must share protocol and K and cover disjoint videos.
    pub fn merge(parts: Vec<Partial>) -> Result<Partial, EvalError> {
        let mut iter = parts.into_iter();
        let mut out = iter
            .next()
            .ok_or_else(|| EvalError::Merge("no partial results to merge".into()))?;
        for p in iter {
            if p.protocol != out.protocol || p.k != out.k {
                return Err(EvalError::Merge(format!(
                    "cannot merge protocol {} K {:?} with protocol {} K {:?}",
                    p.protocol, p.k, out.protocol, out.k
                )));
            }
            out.videos.extend(p.videos);
            out.missing_predictions.extend(p.missing_predictions);
            out.unknown_predictions.extend(p.unknown_predictions);
            out.warnings.extend(p.warnings);
            out.records.extend(p.records);
            out.stage1.extend(p.stage1);
            for (k, v) in p.inputs {
                out.inputs.entry(k).or_insert(v);
            }
            if out.predicate_groups.is_empty() {
                out.predicate_groups = p.predicate_groups;
            } else if !p.predicate_groups.is_empty() && p.predicate_groups != out.predicate_groups {
                return Err(EvalError::Merge(
                    "cannot merge partial results whose vocabularies group predicates differently"
                        .into(),
                ));
            }
        }
        let mut seen = std::collections::HashSet::new();
        for v in &out.videos {
            if !seen.insert(v) {
                return Err(EvalError::Merge(format!(
                    "video {v} appears in more than one partial result"
                )));
            }
        }
        out.unknown_predictions.sort();
        out.unknown_predictions.dedup();
        out.unknown_predictions.retain(|v| !seen.contains(v));
        Ok(out)
    }

    /// Final numbers; records are summed in (video, index) order so any
    /// split into shards, in any order, gives identical results.
    pub fn report(&self) -> Report {
        let mut recs: Vec<&GtRecord> = self.records.iter().collect();
        recs.sort_by(|a, b| a.video.cmp(&b.video).then(a.index.cmp(&b.index)));
        let mut videos = self.videos.clone();
        videos.sort();
        let mut missing = self.missing_predictions.clone();
        missing.sort();
        let mut s1: Vec<&crate::stage1::VideoStage1> = self.stage1.iter().collect();
        s1.sort_by(|a, b| a.video.cmp(&b.video));
        let stage1 = (!s1.is_empty()).then(|| crate::stage1::Stage1Summary::from_videos(s1));
        Report {
            stage1,
            protocol: self.protocol,
            k: self.k.clone(),
            records: recs.into_iter().cloned().collect(),
            videos,
            missing_predictions: missing,
            unknown_predictions: self.unknown_predictions.clone(),
            warnings: self.warnings.clone(),
            inputs: self.inputs.clone(),
            predicate_groups: self.predicate_groups.clone(),
        }
    }
}

/// Final numbers of an evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    pub protocol: Protocol,
    pub k: Vec<usize>,
    records: Vec<GtRecord>,
    pub videos: Vec<String>,
    pub missing_predictions: Vec<String>,
    pub unknown_predictions: Vec<String>,
    pub warnings: Vec<String>,
    pub inputs: Map<String, Value>,
    /// Stage-1 metrics, when the run computed them.
    pub stage1: Option<crate::stage1::Stage1Summary>,
    /// Predicate groups of the ground truth's vocabulary.
    pub predicate_groups: BTreeMap<String, Vec<String>>,
}

/// `(R, mR, predicate → (ground truths, R))`, in percent.
type Recall = (f64, f64, BTreeMap<String, (usize, f64)>);

/// Mean and per-predicate mean (percent) of a per-record value.
fn recall(records: &[GtRecord], value: impl Fn(&GtRecord) -> f64) -> Recall {
    let mut per: BTreeMap<String, (usize, f64)> = BTreeMap::new();
    let mut total = 0.0;
    for r in records {
        let v = value(r);
        total += v;
        let e = per.entry(r.predicate.clone()).or_default();
        e.0 += 1;
        e.1 += v;
    }
    if records.is_empty() {
        return (0.0, 0.0, per);
    }
    let r = 100.0 * total / records.len() as f64;
    let mut sum = 0.0;
    for (_, (n, s)) in per.iter_mut() {
        *s = 100.0 * *s / *n as f64;
        sum += *s;
    }
    let mr = sum / per.len() as f64;
    (r, mr, per)
}

impl Report {
    /// Number of ground-truth relations.
    pub fn ground_truth_relations(&self) -> usize {
        self.records.len()
    }

    fn metrics(&self, ki: usize) -> Vec<(&'static str, Recall)> {
        let rs = &self.records;
        match self.protocol {
            Protocol::Psg4d => vec![
                ("", recall(rs, |r| r.soft[ki])),
                ("_strict", recall(rs, |r| r.hit[ki] as u8 as f64)),
            ],
            Protocol::Pvsg => vec![
                ("", recall(rs, |r| r.hit[ki] as u8 as f64)),
                ("_weak", recall(rs, |r| r.weak[ki] as f64)),
                ("_soft", recall(rs, |r| r.soft[ki])),
                ("_soft_weak", recall(rs, |r| r.soft_weak[ki])),
            ],
            Protocol::Vidvrd => vec![("", recall(rs, |r| r.hit[ki] as u8 as f64))],
        }
    }

    /// VidVRD only: mean over videos with ground truth of each video's VOC
    /// AP (percent), and the number of such videos.
    pub fn mean_ap(&self) -> Option<(f64, usize)> {
        if self.protocol != Protocol::Vidvrd {
            return None;
        }
        let mut per: BTreeMap<&str, (Vec<u32>, usize)> = BTreeMap::new();
        for r in &self.records {
            let e = per.entry(&r.video).or_default();
            e.1 += 1;
            e.0.extend(r.rank);
        }
        if per.is_empty() {
            return Some((0.0, 0));
        }
        let sum: f64 = per.values().map(|(ranks, n)| voc_ap(ranks, *n)).sum();
        Some((100.0 * sum / per.len() as f64, per.len()))
    }

    /// `(ground truths, R, mR)` at `k` over the relations whose predicate
    /// is in `group` (the primary variant: soft recall for the paper's
    /// protocol, hits for OpenPVSG's); `None` for an unknown K or group.
    pub fn group_recall_at(&self, k: usize, group: &str) -> Option<(usize, f64, f64)> {
        let ki = self.k.iter().position(|&x| x == k)?;
        let members = self.predicate_groups.get(group)?;
        let recs: Vec<GtRecord> = self
            .records
            .iter()
            .filter(|r| members.contains(&r.predicate))
            .cloned()
            .collect();
        let (r, mr, _) = match self.protocol {
            Protocol::Psg4d => recall(&recs, |r| r.soft[ki]),
            Protocol::Pvsg | Protocol::Vidvrd => recall(&recs, |r| r.hit[ki] as u8 as f64),
        };
        Some((recs.len(), r, mr))
    }

    /// `(R, mR)` at `k` for the variant suffix (`""`, `"_strict"`, `"_weak"`,
    /// `"_soft"`, `"_soft_weak"`), in percent.
    pub fn recall_at(&self, k: usize, variant: &str) -> Option<(f64, f64)> {
        let ki = self.k.iter().position(|&x| x == k)?;
        self.metrics(ki)
            .into_iter()
            .find(|(v, _)| *v == variant)
            .map(|(_, (r, mr, _))| (r, mr))
    }

    /// The documented JSON shape (percentages, unrounded).
    pub fn to_json(&self) -> Value {
        let mut recall_obj = Map::new();
        let mut per_obj = Map::new();
        for (ki, k) in self.k.iter().enumerate() {
            let mut m = Map::new();
            let metrics = self.metrics(ki);
            for (suffix, (r, mr, _)) in &metrics {
                m.insert(format!("R{suffix}"), json!(r));
                m.insert(format!("mR{suffix}"), json!(mr));
            }
            recall_obj.insert(k.to_string(), Value::Object(m));
            let mut preds = Map::new();
            let (_, (_, _, primary)) = &metrics[0];
            for (p, (n, v)) in primary {
                let mut e = Map::new();
                e.insert("gt".into(), json!(n));
                e.insert("R".into(), json!(v));
                for (suffix, (_, _, per)) in metrics.iter().skip(1) {
                    e.insert(format!("R{suffix}"), json!(per[p].1));
                }
                preds.insert(p.clone(), Value::Object(e));
            }
            per_obj.insert(k.to_string(), Value::Object(preds));
        }
        let mut out = json!({
            "protocol": self.protocol,
            "k": self.k,
            "recall": recall_obj,
            "per_predicate": per_obj,
            "videos": self.videos.len(),
            "ground_truth_relations": self.records.len(),
            "missing_predictions": self.missing_predictions,
            "unknown_predictions": self.unknown_predictions,
            "warnings": self.warnings,
            "inputs": self.inputs,
        });
        if !self.predicate_groups.is_empty() {
            let mut groups = Map::new();
            for k in &self.k {
                let mut m = Map::new();
                for g in self.predicate_groups.keys() {
                    let (n, r, mr) = self.group_recall_at(*k, g).expect("known K and group");
                    m.insert(g.clone(), json!({"gt": n, "R": r, "mR": mr}));
                }
                groups.insert(k.to_string(), Value::Object(m));
            }
            out["per_group"] = Value::Object(groups);
            out["predicate_groups"] = json!(self.predicate_groups);
        }
        if let Some((map, videos)) = self.mean_ap() {
            let hits: Map<String, Value> = self
                .k
                .iter()
                .enumerate()
                .map(|(ki, k)| {
                    let n = self.records.iter().filter(|r| r.hit[ki]).count();
                    (k.to_string(), json!(n))
                })
                .collect();
            out["vidvrd"] = json!({
                "mAP": map,
                "videos_with_ground_truth": videos,
                "hits": hits,
            });
        }
        if let Some(s1) = &self.stage1 {
            out["stage1"] = s1.to_json();
        }
        out
    }

    /// A human-readable table: recall per K, then per predicate sorted by
    /// ground-truth count (rare predicates last, visible).
    pub fn table(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "protocol: {}   videos: {}   ground-truth relations: {}",
            self.protocol,
            self.videos.len(),
            self.records.len()
        );
        if self.protocol == Protocol::Pvsg {
            let _ = writeln!(s, "note: as in OpenPVSG, weak hits are not stopped by the walk, so R_weak can exceed 100");
        }
        if let Some((map, videos)) = self.mean_ap() {
            let _ = writeln!(
                s,
                "mAP {map:.2} (mean of per-video VOC AP over {videos} videos with ground truth; hits are one-to-one, so R is a plain recall)"
            );
        }
        let variants: Vec<&str> = self.metrics(0).iter().map(|(v, _)| *v).collect();
        let mut header = format!("{:>6}", "K");
        for v in &variants {
            let _ = write!(header, " {:>13} {:>13}", format!("R{v}"), format!("mR{v}"));
        }
        let _ = writeln!(s, "{header}");
        for (ki, k) in self.k.iter().enumerate() {
            let mut line = format!("{k:>6}");
            for (_, (r, mr, _)) in self.metrics(ki) {
                let _ = write!(line, " {r:>13.2} {mr:>13.2}");
            }
            let _ = writeln!(s, "{line}");
        }
        if !self.k.is_empty() {
            let _ = writeln!(
                s,
                "per predicate (R{}):",
                match self.protocol {
                    Protocol::Psg4d => ", soft",
                    Protocol::Pvsg | Protocol::Vidvrd => ", hits",
                }
            );
            let (_, (_, _, per)) = self.metrics(0).remove(0);
            let mut rows: Vec<(String, usize)> =
                per.iter().map(|(p, (n, _))| (p.clone(), *n)).collect();
            rows.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            let mut header = format!("  {:<24} {:>6}", "predicate", "gt");
            for k in &self.k {
                let _ = write!(header, " {:>8}", format!("@{k}"));
            }
            let _ = writeln!(s, "{header}");
            let per_k: Vec<BTreeMap<String, (usize, f64)>> = (0..self.k.len())
                .map(|ki| self.metrics(ki).remove(0).1 .2)
                .collect();
            for (p, n) in rows {
                let mut line = format!("  {p:<24} {n:>6}");
                for pk in &per_k {
                    let _ = write!(line, " {:>8.2}", pk[&p].1);
                }
                let _ = writeln!(s, "{line}");
            }
        }
        if !self.predicate_groups.is_empty() && !self.k.is_empty() {
            let _ = writeln!(s, "per predicate group (R / mR):");
            for g in self.predicate_groups.keys() {
                let mut line = String::new();
                let mut gt = 0;
                for k in &self.k {
                    let (n, r, mr) = self.group_recall_at(*k, g).expect("known K and group");
                    gt = n;
                    let _ = write!(line, "  @{k} {r:.2} / {mr:.2}");
                }
                let _ = writeln!(s, "  {g:<12} gt {gt:>5}{line}");
            }
        }
        if let Some(s1) = &self.stage1 {
            s.push_str(&s1.table());
        }
        for v in &self.missing_predictions {
            let _ = writeln!(
                s,
                "warning: no prediction for ground-truth video {v} (scored zero)"
            );
        }
        for v in &self.unknown_predictions {
            let _ = writeln!(
                s,
                "warning: prediction for video {v}, which is not in the ground truth (ignored)"
            );
        }
        for w in &self.warnings {
            let _ = writeln!(s, "warning: {w}");
        }
        s
    }
}

/// For each predicted relation, the best temporal IoU with a ground-truth
/// relation it matches under the paper's rule (same predicate, same
/// subject and object categories, both tubes with vIoU > 0.5), or `None`
/// when it matches none. For showing which predictions are right.
pub fn prediction_matches(gt: &SceneGraph4D, pred: &SceneGraph4D) -> Vec<Option<f64>> {
    let viou = |a: &Entity, b: &Entity| a.tube.volume_iou(&b.tube).unwrap_or(0.0);
    pred.relations
        .iter()
        .map(|r| {
            let (ps, po) = (pred.entity(r.subject)?, pred.entity(r.object)?);
            gt.relations
                .iter()
                .filter(|g| g.predicate == r.predicate)
                .filter_map(|g| {
                    let (gs, go) = (gt.entity(g.subject)?, gt.entity(g.object)?);
                    (gs.category == ps.category
                        && go.category == po.category
                        && viou(ps, gs) > 0.5
                        && viou(po, go) > 0.5)
                        .then(|| temporal_iou(&r.spans, &g.spans))
                })
                .max_by(|a, b| a.total_cmp(b))
        })
        .collect()
}

/// How many of `gt`'s relations (of all of them) have both their subject
/// and their object found in `pred`: a tube of the same category with
/// vIoU > 0.5. No ranking of `pred`'s relations can recall more under the
/// paper's rule.
pub fn reachable_relations(gt: &SceneGraph4D, pred: &SceneGraph4D) -> (usize, usize) {
    let found = |id: u32| {
        gt.entity(id).is_some_and(|g| {
            pred.entities.iter().any(|p| {
                p.category == g.category && p.tube.volume_iou(&g.tube).unwrap_or(0.0) > 0.5
            })
        })
    };
    let ok = gt
        .relations
        .iter()
        .filter(|r| found(r.subject) && found(r.object))
        .count();
    (ok, gt.relations.len())
}
