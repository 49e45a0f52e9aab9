//! From per-frame predicate probabilities to ranked relations: frames at
//! or above a threshold (or, for a predicate that never reaches it, a
//! fraction of its own peak) form runs; with hysteresis (`low` < 1) a run
//! extends over neighbouring frames while they stay at or above `low` ×
//! that level, so a flickering probability gives one span instead of
//! pieces; gaps of at most `gap` frames are filled, runs shorter than
//! `min_len` are dropped; a triplet's score is
//! its pair's score times the mean probability over its spans' frames,
//! and with `span_scores` each span's own score (the same over that span's
//! frames alone) goes beside it. The `top` best triplets of a video are
//! kept.

use super::tokens::{co_occurring, object_tensors, pair_tensors, Tubes};
use super::{RelConfig, RelNet};
use candle_core::Result;
use psg4d_core::{Relation, SceneGraph4D, Span};
use serde::{Deserialize, Serialize};

/// Span and ranking settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelInferConfig {
    /// Lowest per-frame probability that counts a frame in.
    pub threshold: f32,
    /// Longest gap (frames) filled inside a span.
    pub gap: u32,
    /// Shortest span kept (frames).
    pub min_len: u32,
    /// Pairs kept per video by pair score.
    pub pairs: usize,
    /// Triplets kept per video.
    pub top: usize,
    /// For a predicate that never reaches `threshold` on a pair, frames at
    /// or above this fraction of its own peak form its spans instead, so
    /// every pair still offers its likeliest predicates (ranked by their
    /// low scores below the confident ones), which fills the top K for
    /// recall benchmarks (`psg4d bench table` uses 0.5). 0, the default,
    /// drops such predicates: the graph a user or a robot gets holds only
    /// confident relations.
    #[serde(default = "default_relative")]
    pub relative: f32,
    /// Hysteresis: a run that reached the level extends while frames stay
    /// at or above `low` × the level. 1 (the default) turns it off.
    #[serde(default = "default_low")]
    pub low: f32,
    /// Per-predicate offsets added to the frame logits before the sigmoid
    /// (in vocabulary order; empty, the default: none). `psg4d calibrate
    /// --rel-tau` fits them on validation videos from each predicate's
    /// share of the training relations ([`prior_bias`]), so rare predicates
    /// reach the threshold and the top K more often (logit adjustment;
    /// docs/agent.md §7).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub bias: Vec<f32>,
    /// Write each span's own score beside the relation's, as
    /// `"span_scores"` (one per span, in span order): the pair's score times
    /// the mean probability over that span's frames. The consistency rules
    /// then weigh two relations that share frames by the spans that share
    /// them, not by the whole relations (a confident holding with one weak
    /// stretch, a floor relation with a few confident frames). Off by
    /// default: graphs keep their bytes.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub span_scores: bool,
}

/// Logit adjustment: `-τ · (ln π_k − max_j ln π_j)` for predicate counts
/// `counts` (one added to each, so an unseen predicate has a finite
/// share). Measured from the most frequent predicate, every offset is ≥ 0:
/// the frequent predicates keep their spans and scores, the rarer ones are
/// raised (centring on the mean instead lowered the frequent ones under the
/// threshold and lost more recall than it gained, docs/agent.md §7).
/// τ = 0 gives zeros.
pub fn prior_bias(counts: &[usize], tau: f32) -> Vec<f32> {
    let total: f64 = counts.iter().map(|&c| c as f64 + 1.0).sum();
    let logs: Vec<f64> = counts
        .iter()
        .map(|&c| ((c as f64 + 1.0) / total).ln())
        .collect();
    let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    logs.iter()
        .map(|l| (tau as f64 * (top - l)) as f32)
        .collect()
}

fn default_relative() -> f32 {
    0.0
}

fn default_low() -> f32 {
    1.0
}

/// Frames at or above `level`, grown over neighbours at or above `low`
/// (hysteresis: every kept frame is connected to a frame above `level`
/// through frames above `low`).
pub fn hysteresis(p: &[f32], valid: &[bool], level: f32, low: f32) -> Vec<bool> {
    let high: Vec<bool> = (0..p.len()).map(|t| valid[t] && p[t] >= level).collect();
    if low >= level {
        return high;
    }
    let weak: Vec<bool> = (0..p.len()).map(|t| valid[t] && p[t] >= low).collect();
    let mut on = high.clone();
    let mut t = 0;
    while t < p.len() {
        if !weak[t] {
            t += 1;
            continue;
        }
        // A run of weak frames: on if it holds a high one.
        let start = t;
        while t < p.len() && weak[t] {
            t += 1;
        }
        if high[start..t].iter().any(|&h| h) {
            on[start..t].iter_mut().for_each(|v| *v = true);
        }
    }
    on
}

impl Default for RelInferConfig {
    fn default() -> Self {
        RelInferConfig {
            threshold: 0.3,
            gap: 2,
            min_len: 2,
            pairs: 100,
            top: 100,
            relative: default_relative(),
            low: default_low(),
            bias: Vec::new(),
            span_scores: false,
        }
    }
}

/// Spans of the frames where `on[t]` holds, after gap filling and dropping
/// short runs.
pub fn spans(on: &[bool], gap: u32, min_len: u32) -> Vec<Span> {
    let mut runs: Vec<(u32, u32)> = Vec::new();
    for (t, &v) in on.iter().enumerate() {
        if !v {
            continue;
        }
        let t = t as u32;
        match runs.last_mut() {
            Some(r) if t - r.1 - 1 <= gap => r.1 = t,
            _ => runs.push((t, t)),
        }
    }
    runs.into_iter()
        .filter(|r| r.1 - r.0 + 1 >= min_len)
        .map(|r| Span::new(r.0, r.1))
        .collect()
}

/// One pair's relation of predicate `k`: its spans, its score, and each
/// span's own score (the pair's score times the mean probability over the
/// span's valid frames).
#[derive(Debug, Clone, PartialEq)]
pub struct PairRelation {
    pub k: usize,
    pub spans: Vec<Span>,
    pub score: f32,
    pub span_scores: Vec<f32>,
}

/// Ranked relations of one pair from its per-frame probabilities
/// (`probs[t][k]`, only frames in `valid`) and pair score.
pub fn pair_relations(
    probs: &[Vec<f32>],
    valid: &[bool],
    pair_score: f32,
    cfg: &RelInferConfig,
) -> Vec<PairRelation> {
    let k_n = probs.first().map_or(0, |p| p.len());
    let mut out = Vec::new();
    for k in 0..k_n {
        let peak = (0..probs.len())
            .filter(|&t| valid[t])
            .map(|t| probs[t][k])
            .fold(0f32, f32::max);
        let level = if peak >= cfg.threshold {
            cfg.threshold
        } else if cfg.relative > 0.0 && peak > 0.0 {
            cfg.relative * peak
        } else {
            continue;
        };
        let pk: Vec<f32> = probs.iter().map(|p| p[k]).collect();
        let on = hysteresis(&pk, valid, level, cfg.low * level);
        let mut sp = spans(&on, cfg.gap, cfg.min_len);
        if sp.is_empty() {
            // Only short runs: keep them rather than nothing.
            sp = spans(&on, cfg.gap, 1);
        }
        if sp.is_empty() {
            continue;
        }
        let (mut sum, mut cnt) = (0f32, 0f32);
        let mut span_scores = Vec::with_capacity(sp.len());
        for s in &sp {
            let (mut s_sum, mut s_cnt) = (0f32, 0f32);
            for t in s.start..=s.end {
                if valid[t as usize] {
                    s_sum += probs[t as usize][k];
                    s_cnt += 1.0;
                }
            }
            sum += s_sum;
            cnt += s_cnt;
            span_scores.push(pair_score * s_sum / s_cnt.max(1.0));
        }
        out.push(PairRelation {
            k,
            spans: sp,
            score: pair_score * sum / cnt.max(1.0),
            span_scores,
        });
    }
    out
}

/// Pair-frames the relation model scores at once at inference: the pair
/// tensors of a batch (features `3 × hidden` wide and the heads' hidden
/// layers) stay within a few tens of MB however many pairs and frames a
/// window holds. A 30 s window of 32 objects is 450 frames × up to 400
/// pairs, 180 000 pair-frames, which at once took 2.2 GB.
pub const BATCH_PAIR_FRAMES: usize = 8192;

/// Runs the relation model on one video's tubes and returns ranked
/// relations between the tubes' entity ids (predicates from `vocab`).
pub fn relations(
    net: &RelNet,
    cfg: &RelConfig,
    icfg: &RelInferConfig,
    tubes: &Tubes,
    predicates: &[String],
) -> Result<Vec<Relation>> {
    relations_batched(net, cfg, icfg, tubes, predicates, BATCH_PAIR_FRAMES)
}

/// Per-pair scores and per-frame predicate probabilities of `pairs`
/// (`probs[p][t][k]`), about `batch` pair-frames at a time. PSG4DFormer
/// encodes the tokens once and scores the pairs in batches (its heads see
/// one pair at a time); the 3DSGG baseline's graph is per frame, so it
/// runs on every pair over batches of frames. Either way the triplets and
/// spans are those of one pass over everything; scores agree to f32
/// rounding (a test checks both).
#[allow(clippy::type_complexity)]
fn score_pairs(
    net: &RelNet,
    cfg: &RelConfig,
    tubes: &Tubes,
    pairs: &[(usize, usize)],
    batch: usize,
    bias: &[f32],
) -> Result<(Option<Vec<f32>>, Vec<Vec<Vec<f32>>>)> {
    let dev = net.device();
    let t_n = tubes.num_frames;
    let (x, present) = object_tensors(tubes, cfg, dev)?;
    let bias = match bias {
        [] => None,
        b if b.len() == cfg.num_predicates => {
            Some(candle_core::Tensor::from_slice(b, (1, 1, b.len()), dev)?)
        }
        b => candle_core::bail!(
            "infer.bias: expected {} per-predicate offsets, got {}",
            cfg.num_predicates,
            b.len()
        ),
    };
    let sigmoid3 = |l: &candle_core::Tensor| -> Result<Vec<Vec<Vec<f32>>>> {
        match &bias {
            Some(b) => candle_nn::ops::sigmoid(&l.broadcast_add(b)?)?.to_vec3(),
            None => candle_nn::ops::sigmoid(l)?.to_vec3(),
        }
    };
    match net {
        RelNet::Former(m) => {
            let h = m.encode(&x, &present)?;
            let per = (batch / t_n.max(1)).max(1);
            let (mut scores, mut probs) = (Vec::with_capacity(pairs.len()), Vec::new());
            for chunk in pairs.chunks(per) {
                let (g, _) = pair_tensors(tubes, chunk, dev)?;
                let out = m.heads(&h, chunk, &g)?;
                if let Some(l) = &out.pair_logits {
                    scores.extend(candle_nn::ops::sigmoid(l)?.to_vec1::<f32>()?);
                }
                probs.extend(sigmoid3(&out.frame_logits)?);
            }
            Ok((Some(scores), probs))
        }
        RelNet::Sgg3d(m) => {
            let (g, _) = pair_tensors(tubes, pairs, dev)?;
            let per = (batch / pairs.len().max(1)).max(1);
            let mut probs: Vec<Vec<Vec<f32>>> = vec![Vec::with_capacity(t_n); pairs.len()];
            let mut t0 = 0;
            while t0 < t_n {
                let len = per.min(t_n - t0);
                let out = m.forward(
                    &x.narrow(1, t0, len)?,
                    &present.narrow(1, t0, len)?,
                    pairs,
                    &g.narrow(1, t0, len)?,
                )?;
                for (p, rows) in probs.iter_mut().zip(sigmoid3(&out.frame_logits)?) {
                    p.extend(rows);
                }
                t0 += len;
            }
            Ok((None, probs))
        }
    }
}

/// [`relations`] with the batch size of the model's pass given
/// (pair-frames, at least one pair or one frame per batch).
fn relations_batched(
    net: &RelNet,
    cfg: &RelConfig,
    icfg: &RelInferConfig,
    tubes: &Tubes,
    predicates: &[String],
    batch: usize,
) -> Result<Vec<Relation>> {
    let mut pairs = co_occurring(tubes);
    if pairs.is_empty() {
        return Ok(Vec::new());
    }
    // Candidate pairs for the baseline (no pair head): by object scores.
    let prior = |p: &(usize, usize)| tubes.objects[p.0].score * tubes.objects[p.1].score;
    let cap = icfg.pairs.max(1) * 4;
    if pairs.len() > cap {
        pairs.sort_by(|a, b| prior(b).total_cmp(&prior(a)).then(a.cmp(b)));
        pairs.truncate(cap);
    }
    let (head, probs) = score_pairs(net, cfg, tubes, &pairs, batch, &icfg.bias)?;
    let has_head = head.is_some();
    let pair_scores = head.unwrap_or_else(|| vec![1.0; pairs.len()]);
    let mut order: Vec<usize> = (0..pairs.len()).collect();
    if has_head {
        // Keep the best-scored pairs; without a pair head (the baseline)
        // every candidate pair stays and the triplets' own scores decide.
        order.sort_by(|&a, &b| pair_scores[b].total_cmp(&pair_scores[a]).then(a.cmp(&b)));
        order.truncate(icfg.pairs);
    }
    let mut rels: Vec<Relation> = Vec::new();
    for &p in &order {
        let (a, b) = (&tubes.objects[pairs[p].0], &tubes.objects[pairs[p].1]);
        let valid: Vec<bool> = (0..tubes.num_frames)
            .map(|t| a.present[t] && b.present[t])
            .collect();
        for pr in pair_relations(&probs[p], &valid, pair_scores[p], icfg) {
            let Some(name) = predicates.get(pr.k) else {
                continue;
            };
            let mut r = Relation::new(
                tubes.objects[pairs[p].0].id,
                tubes.objects[pairs[p].1].id,
                name.clone(),
                pr.spans,
            );
            r.score = Some(pr.score as f64);
            if icfg.span_scores {
                r.extra.insert(
                    psg4d_core::SPAN_SCORES.into(),
                    pr.span_scores.iter().map(|&x| x as f64).collect(),
                );
            }
            rels.push(r);
        }
    }
    rels.sort_by(|a, b| {
        b.score
            .unwrap_or(0.0)
            .total_cmp(&a.score.unwrap_or(0.0))
            .then(a.subject.cmp(&b.subject))
            .then(a.object.cmp(&b.object))
            .then(a.predicate.cmp(&b.predicate))
    });
    rels.truncate(icfg.top);
    Ok(rels)
}

/// The graph with its relations replaced by the model's.
pub fn with_relations(mut graph: SceneGraph4D, rels: Vec<Relation>) -> SceneGraph4D {
    graph.relations = rels;
    graph
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_fill_short_gaps_and_drop_short_runs() {
        let on = |s: &str| s.chars().map(|c| c == '1').collect::<Vec<_>>();
        assert_eq!(
            spans(&on("0110011100001"), 2, 2),
            vec![Span::new(1, 7)],
            "a gap of 2 is filled; the lone frame 12 is too short"
        );
        assert_eq!(
            spans(&on("0110001110"), 2, 2),
            vec![Span::new(1, 2), Span::new(6, 8)]
        );
        assert_eq!(spans(&on("1111"), 0, 5), vec![]);
        assert_eq!(spans(&on("1"), 0, 1), vec![Span::new(0, 0)]);
    }

    #[test]
    fn a_triplet_scores_pair_score_times_mean_probability_over_its_spans() {
        // Frames 0..5, one predicate; frame 2 is not co-present.
        let probs = vec![
            vec![0.9],
            vec![0.5],
            vec![0.99],
            vec![0.1],
            vec![0.8],
            vec![0.7],
        ];
        let valid = [true, true, false, true, true, true];
        let cfg = RelInferConfig {
            threshold: 0.5,
            gap: 0,
            min_len: 2,
            relative: 0.5,
            ..Default::default()
        };
        let r = pair_relations(&probs, &valid, 0.5, &cfg);
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].k, 0);
        assert_eq!(r[0].spans, vec![Span::new(0, 1), Span::new(4, 5)]);
        let want = 0.5 * (0.9 + 0.5 + 0.8 + 0.7) / 4.0;
        assert!((r[0].score - want).abs() < 1e-6, "{} vs {want}", r[0].score);
        // Each span's own: frames 0–1 and 4–5 (frame 2 is not valid).
        let each = [0.5 * (0.9 + 0.5) / 2.0, 0.5 * (0.8 + 0.7) / 2.0];
        assert_eq!(r[0].span_scores.len(), 2);
        for (a, b) in r[0].span_scores.iter().zip(each) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
        // Never confident: frames at half the peak (0.2 of 0.4) instead;
        // with `relative` 0 the predicate is dropped.
        let weak = vec![
            vec![0.1],
            vec![0.4],
            vec![0.3],
            vec![0.25],
            vec![0.1],
            vec![0.2],
        ];
        let valid = [true; 6];
        let r = pair_relations(&weak, &valid, 1.0, &cfg);
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].spans, vec![Span::new(1, 3)]);
        assert!((r[0].score - (0.4 + 0.3 + 0.25) / 3.0).abs() < 1e-6);
        assert_eq!(r[0].span_scores, vec![r[0].score]);
        let strict = RelInferConfig {
            relative: 0.0,
            ..cfg.clone()
        };
        assert!(pair_relations(&weak, &valid, 1.0, &strict).is_empty());
    }

    #[test]
    fn hysteresis_joins_a_flickering_run_and_ignores_weak_runs() {
        let p = [0.1, 0.35, 0.6, 0.4, 0.55, 0.2, 0.42, 0.44, 0.1];
        let valid = [true; 9];
        let bits = |v: Vec<bool>| {
            v.iter()
                .map(|&b| if b { '1' } else { '0' })
                .collect::<String>()
        };
        // Without hysteresis: frames 2 and 4 only.
        assert_eq!(bits(hysteresis(&p, &valid, 0.5, 0.5)), "001010000");
        // Low 0.3: frames 1..4 join the high frames 2 and 4; 6..7 are weak
        // but hold no high frame.
        assert_eq!(bits(hysteresis(&p, &valid, 0.5, 0.3)), "011110000");
        // An invalid frame cuts the run.
        let mut v = valid;
        v[3] = false;
        assert_eq!(bits(hysteresis(&p, &v, 0.5, 0.3)), "011010000");
        // Through pair_relations: one span instead of two.
        let probs: Vec<Vec<f32>> = p.iter().map(|&x| vec![x]).collect();
        let cfg = RelInferConfig {
            threshold: 0.5,
            gap: 0,
            min_len: 1,
            ..Default::default()
        };
        let r = pair_relations(&probs, &valid, 1.0, &cfg);
        assert_eq!(r[0].spans, vec![Span::new(2, 2), Span::new(4, 4)]);
        let smooth = RelInferConfig { low: 0.6, ..cfg };
        let r = pair_relations(&probs, &valid, 1.0, &smooth);
        assert_eq!(r[0].spans, vec![Span::new(1, 4)]);
    }
    /// Random tubes: objects entering and leaving, random features and
    /// geometry (a seeded stream, so the case is fixed).
    fn random_tubes(n: usize, t_n: usize, cfg: &RelConfig, seed: u64) -> Tubes {
        use super::super::tokens::{TubeObject, GEOM};
        let mut rng = psg4d_core::Rng::new(seed);
        let objects = (0..n)
            .map(|i| {
                let (a, b) = (rng.below(t_n / 2), t_n / 2 + rng.below(t_n / 2));
                let present: Vec<bool> = (0..t_n).map(|t| t >= a && t <= b).collect();
                let features = (0..t_n * cfg.embed_dim)
                    .map(|k| {
                        if present[k / cfg.embed_dim] {
                            rng.f() as f32 - 0.5
                        } else {
                            0.0
                        }
                    })
                    .collect();
                let geom = (0..t_n)
                    .map(|t| {
                        let mut g = [0f32; GEOM];
                        if present[t] {
                            g.iter_mut().for_each(|v| *v = rng.f() as f32);
                        }
                        g
                    })
                    .collect();
                TubeObject {
                    id: 10 + i as u32,
                    class: i % cfg.num_classes,
                    score: 0.5 + 0.5 * rng.f() as f32,
                    present,
                    features,
                    geom,
                }
            })
            .collect();
        Tubes {
            num_frames: t_n,
            embed_dim: cfg.embed_dim,
            objects,
        }
    }

    /// Five predicates and the recall settings (every predicate of every
    /// pair offered, no top-K cut) the model tests below score with.
    fn five_predicates() -> (Vec<String>, RelInferConfig) {
        let predicates = (0..5).map(|k| format!("p{k}")).collect();
        let icfg = RelInferConfig {
            relative: 0.5,
            top: 10_000,
            ..Default::default()
        };
        (predicates, icfg)
    }

    #[test]
    fn batched_relations_equal_one_pass() {
        use super::super::{build, RelVariant};
        let dev = candle_core::Device::Cpu;
        let (predicates, icfg) = five_predicates();
        // The triplets with their spans, and the scores beside them.
        type Key = (u32, u32, String, Vec<Span>);
        let split = |mut r: Vec<Relation>| -> (Vec<Key>, Vec<f64>) {
            r.sort_by(|a, b| {
                (a.subject, a.object, &a.predicate).cmp(&(b.subject, b.object, &b.predicate))
            });
            r.into_iter()
                .map(|r| {
                    (
                        (r.subject, r.object, r.predicate, r.spans),
                        r.score.unwrap(),
                    )
                })
                .unzip()
        };
        for variant in [RelVariant::Full, RelVariant::NoTemporal, RelVariant::Sgg3d] {
            let cfg = RelConfig::new(variant, 12, 4, predicates.len());
            let (net, _vm) = build(&cfg, 7, &dev).unwrap();
            let tubes = random_tubes(7, 23, &cfg, 3);
            let once =
                relations_batched(&net, &cfg, &icfg, &tubes, &predicates, usize::MAX).unwrap();
            assert!(once.len() > 20, "{variant:?}: {} relations", once.len());
            let (keys, scores) = split(once);
            // One pair (PSG4DFormer) or one frame (3DSGG) per batch, and
            // batches that do not divide the pairs or frames evenly. The
            // matrix products' blocking follows their row count, so scores
            // may differ in the last bits of an f32; nothing else may.
            for batch in [1, 50, 23 * 5] {
                let b = relations_batched(&net, &cfg, &icfg, &tubes, &predicates, batch).unwrap();
                let (k, s) = split(b);
                assert_eq!(k, keys, "{variant:?}, batch {batch}");
                for (x, y) in s.iter().zip(&scores) {
                    assert!(
                        (x - y).abs() <= 1e-6 * y.abs(),
                        "{variant:?}, batch {batch}: {x} vs {y}"
                    );
                }
            }
        }
    }

    #[test]
    fn prior_bias_by_hand() {
        // Counts 9, 0, 2 → shares 10/15, 1/15, 3/15 (one added to each),
        // measured from the most frequent.
        let b = prior_bias(&[9, 0, 2], 0.5);
        let l = [(10f64 / 15.0).ln(), (1f64 / 15.0).ln(), (3f64 / 15.0).ln()];
        for k in 0..3 {
            assert_eq!(b[k], (-0.5 * (l[k] - l[0])) as f32);
        }
        // The frequent predicate is left alone, the rare one raised most.
        assert_eq!(b[0], 0.0);
        assert!(b[1] > b[2] && b[2] > 0.0);
        assert_eq!(prior_bias(&[9, 0, 2], 0.0), vec![0.0; 3]);
    }

    #[test]
    fn bias_shifts_the_logits_of_its_predicate() {
        use super::super::{build, RelVariant};
        let dev = candle_core::Device::Cpu;
        let (predicates, icfg) = five_predicates();
        let cfg = RelConfig::new(RelVariant::Full, 12, 4, predicates.len());
        let (net, _vm) = build(&cfg, 7, &dev).unwrap();
        let tubes = random_tubes(7, 23, &cfg, 3);
        let pairs = co_occurring(&tubes);
        let (_, plain) = score_pairs(&net, &cfg, &tubes, &pairs, usize::MAX, &[]).unwrap();
        let bias = [0.0, 1.5, 0.0, -2.0, 0.0];
        let (_, shifted) = score_pairs(&net, &cfg, &tubes, &pairs, usize::MAX, &bias).unwrap();
        let logit = |p: f32| (p / (1.0 - p)).ln();
        let sigmoid = |z: f32| 1.0 / (1.0 + (-z).exp());
        for (a, b) in plain.iter().flatten().zip(shifted.iter().flatten()) {
            for k in 0..5 {
                let want = sigmoid(logit(a[k]) + bias[k]);
                assert!((b[k] - want).abs() < 1e-5, "{} vs {want}", b[k]);
            }
        }
        // Zeros change nothing; a wrong length is refused by name.
        let zeros = RelInferConfig {
            bias: vec![0.0; 5],
            ..icfg.clone()
        };
        let once = relations(&net, &cfg, &icfg, &tubes, &predicates).unwrap();
        assert_eq!(
            relations(&net, &cfg, &zeros, &tubes, &predicates).unwrap(),
            once
        );
        let short = RelInferConfig {
            bias: vec![0.0; 4],
            ..icfg
        };
        let err = relations(&net, &cfg, &short, &tubes, &predicates).unwrap_err();
        assert!(
            err.to_string()
                .contains("infer.bias: expected 5 per-predicate offsets, got 4"),
            "{err}"
        );
    }
}
