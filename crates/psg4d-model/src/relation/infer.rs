//! From per-frame predicate probabilities to ranked relations: frames at
//! or above a threshold (or, for a predicate that never reaches it, a
//! fraction of its own peak) form runs; with hysteresis (`low` < 1) a run
//! extends over neighbouring frames while they stay at or above `low` ×
//! that level, so a flickering probability gives one span instead of
//! pieces; gaps of at most `gap` frames are filled, runs shorter than
//! `min_len` are dropped; a triplet's score is
//! its pair's score times the mean probability over its spans' frames.
//! The `top` best triplets of a video are kept.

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

/// Ranked relations of one pair from its per-frame probabilities
/// (`probs[t][k]`, only frames in `valid`) and pair score.
pub fn pair_relations(
    probs: &[Vec<f32>],
    valid: &[bool],
    pair_score: f32,
    cfg: &RelInferConfig,
) -> Vec<(usize, Vec<Span>, f32)> {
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
        for s in &sp {
            for t in s.start..=s.end {
                if valid[t as usize] {
                    sum += probs[t as usize][k];
                    cnt += 1.0;
                }
            }
        }
        out.push((k, sp, pair_score * sum / cnt.max(1.0)));
    }
    out
}

/// Runs the relation model on one video's tubes and returns ranked
/// relations between the tubes' entity ids (predicates from `vocab`).
pub fn relations(
    net: &RelNet,
    cfg: &RelConfig,
    icfg: &RelInferConfig,
    tubes: &Tubes,
    predicates: &[String],
) -> Result<Vec<Relation>> {
    let dev = net.device();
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
    let (x, present) = object_tensors(tubes, cfg, dev)?;
    let (g, co) = pair_tensors(tubes, &pairs, dev)?;
    let out = net.forward(&x, &present, &pairs, &g)?;
    let pair_scores: Vec<f32> = match &out.pair_logits {
        Some(l) => candle_nn::ops::sigmoid(l)?.to_vec1()?,
        None => vec![1.0; pairs.len()],
    };
    let probs: Vec<Vec<Vec<f32>>> = candle_nn::ops::sigmoid(&out.frame_logits)?.to_vec3()?;
    let co: Vec<Vec<f32>> = co.to_vec2()?;
    let mut order: Vec<usize> = (0..pairs.len()).collect();
    if out.pair_logits.is_some() {
        // Keep the best-scored pairs; without a pair head (the baseline)
        // every candidate pair stays and the triplets' own scores decide.
        order.sort_by(|&a, &b| pair_scores[b].total_cmp(&pair_scores[a]).then(a.cmp(&b)));
        order.truncate(icfg.pairs);
    }
    let mut rels: Vec<Relation> = Vec::new();
    for &p in &order {
        let valid: Vec<bool> = co[p].iter().map(|&c| c > 0.5).collect();
        for (k, sp, score) in pair_relations(&probs[p], &valid, pair_scores[p], icfg) {
            let Some(name) = predicates.get(k) else {
                continue;
            };
            let mut r = Relation::new(
                tubes.objects[pairs[p].0].id,
                tubes.objects[pairs[p].1].id,
                name.clone(),
                sp,
            );
            r.score = Some(score as f64);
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
        assert_eq!(r[0].0, 0);
        assert_eq!(r[0].1, vec![Span::new(0, 1), Span::new(4, 5)]);
        let want = 0.5 * (0.9 + 0.5 + 0.8 + 0.7) / 4.0;
        assert!((r[0].2 - want).abs() < 1e-6, "{} vs {want}", r[0].2);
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
        assert_eq!(r[0].1, vec![Span::new(1, 3)]);
        assert!((r[0].2 - (0.4 + 0.3 + 0.25) / 3.0).abs() < 1e-6);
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
        assert_eq!(r[0].1, vec![Span::new(2, 2), Span::new(4, 4)]);
        let smooth = RelInferConfig { low: 0.6, ..cfg };
        let r = pair_relations(&probs, &valid, 1.0, &smooth);
        assert_eq!(r[0].1, vec![Span::new(1, 4)]);
    }
}
