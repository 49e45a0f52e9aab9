//! Physical consistency: relations that cannot all be true are resolved
//! before a graph reaches the planner or the model. A relation model scores
//! each predicate on its own, so it can say that a person holds a bottle
//! while the bottle lies on the floor, or that the bottle was dropped while
//! the person goes on holding it. Four rules, applied in this order:
//!
//! 0. **Nobody walks away from what they hold.** Frames where `p walking
//!    away from o` holds are removed from `p`'s held relations of `o`.
//! 1. **Held or on the floor, not both.** An object held (`holding`,
//!    `carrying`, `drinking from`) is not at the same time `on` a floor
//!    (`floor`, `ground`, `grass`). Where a held relation and an on-floor
//!    relation of the same object share frames, the one with the lower
//!    score loses those frames; on equal or missing scores the held one is
//!    kept. When both relations carry a score per span (`"span_scores"`,
//!    written by relation models with `span_scores` on), the two spans
//!    that share the frames are weighed, not the whole relations: a
//!    confident holding is not cut by a floor relation whose score comes
//!    from other frames.
//! 2. **A drop ends a holding.** `p dropping o` (or `throwing`) stands only
//!    where `p` held `o` before: a held span of the same pair must start
//!    before the drop and end no earlier than [`Rules::tolerance`] seconds
//!    before it starts and no later than that after it ends (so the object
//!    was let go around the drop). A drop with no earlier holding, or one
//!    that the person goes on holding through for longer, is removed.
//! 3. **Held, then on the floor, means dropped.** When a held span of `p`
//!    and `o` ends at frame `e` and `o` is on a floor from frame `f`, with
//!    `e < f ≤ e + 1 + tolerance`, the floor span lasting the tolerance at
//!    least (or running to the end), no `putting down` of `o` by `p` and no
//!    release of `o` by `p` around it, `p dropping o` is added over the
//!    frames before `f`: from `e + 1`, or earlier when that is shorter than
//!    a fall from a hand's height (`√(2 · 1 m / g)` = 0.45 s; the model's
//!    holding often runs on into the fall), to `f − 1`. A thing goes from a hand to the floor by being put down
//!    or by falling, and the model saw no putting down. The inferred relation scores the lower of the two
//!    it comes from and carries `"inferred": "held, then on the floor"`.
//!
//! Each change is reported as a [`Fix`], so the transcript says what was
//! removed and why.

use crate::window::entity_name;
use psg4d_core::{Relation, SceneGraph4D, Span};
use serde::Serialize;

/// The predicate and category lists the rules read.
#[derive(Debug, Clone, PartialEq)]
pub struct Rules {
    /// Predicates meaning the subject holds the object.
    pub held: Vec<String>,
    /// Predicates meaning the subject let go of the object.
    pub release: Vec<String>,
    /// The resting predicate and the categories of floors.
    pub on: String,
    pub floors: Vec<String>,
    /// Seconds between a holding's end and a drop that still count as one
    /// event.
    pub tolerance: f64,
    /// Predicates meaning the subject moves away from the object.
    pub away: Vec<String>,
    /// Predicates meaning the subject put the object down on purpose.
    pub put_down: Vec<String>,
    /// Metres an inferred drop falls (a hand's height): the inferred
    /// `dropping` lasts at least the fall's `√(2h/g)` seconds.
    pub fall_height: f64,
}

impl Default for Rules {
    fn default() -> Self {
        let v = |l: &[&str]| l.iter().map(|s| s.to_string()).collect();
        Rules {
            held: v(&["holding", "carrying", "drinking from"]),
            release: v(&["dropping", "throwing"]),
            on: "on".into(),
            floors: v(&["floor", "ground", "grass"]),
            tolerance: 1.0,
            away: v(&["walking away from"]),
            put_down: v(&["putting down"]),
            fall_height: 1.0,
        }
    }
}

/// One change to the graph.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fix {
    /// `held or on the floor` or `a drop ends a holding`.
    pub rule: String,
    /// The relation changed, with entity names.
    pub relation: String,
    /// The frames removed (inclusive), or added when `added`.
    pub frames: Span,
    pub added: bool,
    /// Why, in words.
    pub why: String,
}

/// Frames of `spans` as a sorted set of inclusive ranges minus `cut`.
fn subtract(spans: &[Span], cut: Span) -> Vec<Span> {
    let mut out = Vec::new();
    for s in spans {
        if s.end < cut.start || s.start > cut.end {
            out.push(*s);
            continue;
        }
        if s.start < cut.start {
            out.push(Span::new(s.start, cut.start - 1));
        }
        if s.end > cut.end {
            out.push(Span::new(cut.end + 1, s.end));
        }
    }
    out
}

fn overlap(a: Span, b: Span) -> Option<Span> {
    let (s, e) = (a.start.max(b.start), a.end.min(b.end));
    (s <= e).then(|| Span::new(s, e))
}

fn name(g: &SceneGraph4D, r: &Relation) -> String {
    let n = |id: u32| {
        g.entity(id)
            .map(entity_name)
            .unwrap_or_else(|| format!("?-{id}"))
    };
    format!("{} {} {}", n(r.subject), r.predicate, n(r.object))
}

/// The graph with the rules applied (relations left without frames
/// removed), and what changed, in order.
pub fn resolve(g: &SceneGraph4D, rules: &Rules, fps: f64) -> (SceneGraph4D, Vec<Fix>) {
    let mut out = g.clone();
    let mut fixes = Vec::new();
    let category = |id: u32| g.entity(id).map(|e| e.category.as_str());
    let is = |list: &[String], p: &str| list.iter().any(|x| x == p);
    let score = |r: &Relation| r.score.unwrap_or(f64::INFINITY);
    // Each relation's spans and per-span scores as they came: the rules
    // only ever cut spans, so every span later lies inside one of these.
    let given: Vec<(Vec<Span>, Option<Vec<f64>>)> = g
        .relations
        .iter()
        .map(|r| (r.spans.clone(), r.span_scores()))
        .collect();
    let span_score = |i: usize, s: Span| -> Option<f64> {
        let (spans, scores) = &given[i];
        let j = spans
            .iter()
            .position(|x| x.start <= s.start && s.end <= x.end)?;
        scores.as_ref().map(|v| v[j])
    };
    let rels = &mut out.relations;
    // 0. Nobody walks away from what they hold.
    for a in 0..rels.len() {
        if !is(&rules.away, &rels[a].predicate) {
            continue;
        }
        let (p, o, away) = (rels[a].subject, rels[a].object, rels[a].spans.clone());
        for h in 0..rels.len() {
            if rels[h].subject != p || rels[h].object != o || !is(&rules.held, &rels[h].predicate) {
                continue;
            }
            for w in &away {
                let before = rels[h].spans.clone();
                for cut in before.iter().filter_map(|b| overlap(*b, *w)) {
                    fixes.push(Fix {
                        rule: "nobody walks away from what they hold".into(),
                        relation: name(g, &rels[h]),
                        frames: cut,
                        added: false,
                        why: format!("{} in these frames", name(g, &rels[a])),
                    });
                }
                rels[h].spans = subtract(&before, *w);
            }
        }
    }
    // 1. Held or on the floor.
    for h in 0..rels.len() {
        if !is(&rules.held, &rels[h].predicate) {
            continue;
        }
        for f in 0..rels.len() {
            let rf = &rels[f];
            if rf.predicate != rules.on
                || rf.subject != rels[h].object
                || !category(rf.object).is_some_and(|c| is(&rules.floors, c))
            {
                continue;
            }
            let (held_spans, floor_spans) = (rels[h].spans.clone(), rels[f].spans.clone());
            for a in &held_spans {
                for b in &floor_spans {
                    let Some(o) = overlap(*a, *b) else { continue };
                    // The spans' own scores when both have them, else the
                    // relations'.
                    let (sh, sf, by_span) = match (span_score(h, *a), span_score(f, *b)) {
                        (Some(x), Some(y)) => (x, y, true),
                        _ => (score(&rels[h]), score(&rels[f]), false),
                    };
                    let (keep_held, lose) = if sh >= sf { (true, f) } else { (false, h) };
                    let before = rels[lose].spans.clone();
                    rels[lose].spans = subtract(&before, o);
                    if rels[lose].spans != before {
                        let why = format!(
                            "{} and {} share these frames; the {} one scores lower{}",
                            name(g, &rels[h]),
                            name(g, &rels[f]),
                            if keep_held { "on-floor" } else { "held" },
                            if by_span {
                                format!(" there ({:.2} against {:.2})", sh.min(sf), sh.max(sf))
                            } else {
                                String::new()
                            }
                        );
                        fixes.push(Fix {
                            rule: "held or on the floor".into(),
                            relation: name(g, &rels[lose]),
                            frames: o,
                            added: false,
                            why,
                        });
                    }
                }
            }
        }
    }
    // 2. A drop ends a holding.
    let tol = (rules.tolerance * fps).round() as i64;
    for d in 0..rels.len() {
        if !is(&rules.release, &rels[d].predicate) {
            continue;
        }
        let (p, o) = (rels[d].subject, rels[d].object);
        let held: Vec<Span> = rels
            .iter()
            .filter(|r| r.subject == p && r.object == o && is(&rules.held, &r.predicate))
            .flat_map(|r| r.spans.iter().copied())
            .collect();
        let spans = rels[d].spans.clone();
        let mut kept = Vec::new();
        for s in spans {
            let ends_near = |h: &Span| {
                h.start < s.start
                    && h.end as i64 >= s.start as i64 - tol
                    && h.end as i64 <= s.end as i64 + tol
            };
            if held.iter().any(ends_near) {
                kept.push(s);
                continue;
            }
            let why = match held.iter().find(|h| h.start < s.start && h.end > s.end) {
                Some(h) => format!(
                    "held through frames {}–{}, past the drop by more than {} s",
                    h.start, h.end, rules.tolerance
                ),
                None => "nothing held it before".to_string(),
            };
            fixes.push(Fix {
                rule: "a drop ends a holding".into(),
                relation: name(g, &rels[d]),
                frames: s,
                added: false,
                why,
            });
        }
        rels[d].spans = kept;
    }
    // Per-span scores follow the spans that are left.
    for (i, r) in rels.iter_mut().enumerate() {
        if given[i].1.is_none() {
            continue;
        }
        let v: Vec<f64> = r
            .spans
            .iter()
            .map(|s| span_score(i, *s).unwrap_or(0.0))
            .collect();
        r.extra.insert(psg4d_core::SPAN_SCORES.into(), v.into());
    }
    rels.retain(|r| !r.spans.is_empty());
    // 3. Held, then on the floor, means dropped.
    let mut inferred: Vec<Relation> = Vec::new();
    for h in rels.iter().filter(|r| is(&rules.held, &r.predicate)) {
        let (p, o) = (h.subject, h.object);
        let near = |r: &Relation, lo: i64, hi: i64| {
            r.subject == p
                && r.object == o
                && (is(&rules.put_down, &r.predicate) || is(&rules.release, &r.predicate))
                && r.spans
                    .iter()
                    .any(|s| s.end as i64 >= lo && s.start as i64 <= hi)
        };
        for hs in &h.spans {
            let e = hs.end;
            let floor = rels
                .iter()
                .filter(|f| {
                    f.predicate == rules.on
                        && f.subject == o
                        && category(f.object).is_some_and(|c| is(&rules.floors, c))
                })
                .flat_map(|f| f.spans.iter().map(move |s| (s, f)))
                // A thing that fell stays down: the floor span lasts the
                // tolerance at least, or runs to the graph's last frame.
                .filter(|(s, _)| (s.end - s.start + 1) as i64 >= tol || s.end + 1 >= g.num_frames)
                .map(|(s, f)| (s.start, f))
                .filter(|(start, _)| *start > e && (*start as i64) <= e as i64 + 1 + tol)
                .min_by_key(|(start, _)| *start);
            let Some((f, fr)) = floor else { continue };
            if rels.iter().any(|r| near(r, e as i64 - tol, f as i64 + tol))
                || inferred
                    .iter()
                    .any(|r| near(r, e as i64 - tol, f as i64 + tol))
            {
                continue;
            }
            // The fall ends as the floor span starts and lasts at least
            // as long as a fall from a hand's height (the model's holding
            // often runs on into the fall).
            let fall = ((2.0 * rules.fall_height / 9.81).sqrt() * fps).ceil() as u32;
            let span = Span::new((e + 1).min(f.saturating_sub(fall.max(1))), f - 1);
            let mut r = Relation::new(p, o, rules.release[0].clone(), vec![span]);
            r.score = match (h.score, fr.score) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            };
            r.extra.insert(
                "inferred".into(),
                serde_json::Value::String("held, then on the floor".into()),
            );
            fixes.push(Fix {
                rule: "held, then on the floor, means dropped".into(),
                relation: name(g, &r),
                frames: span,
                added: true,
                why: format!(
                    "{} ends at frame {e}, {} starts at frame {f}, and nothing put it down",
                    name(g, h),
                    name(g, fr)
                ),
            });
            inferred.push(r);
        }
    }
    rels.extend(inferred);
    (out, fixes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use psg4d_core::{Entity, MaskTube, Modality, Vocabulary};

    fn graph(rels: Vec<Relation>) -> SceneGraph4D {
        let v = Vocabulary::from_strs(
            &["person", "bottle"],
            &["floor"],
            &["holding", "on", "dropping"],
        );
        let mut g = SceneGraph4D::new("v", 100, 4, 4, Modality::Rgbd, v);
        for (id, c) in [(1, "person"), (2, "bottle"), (3, "floor")] {
            g.entities.push(Entity::new(id, c, MaskTube::new()));
        }
        g.relations = rels;
        g
    }

    fn rel(s: u32, p: &str, o: u32, score: Option<f64>, spans: &[[u32; 2]]) -> Relation {
        let mut r = Relation::new(s, o, p, spans.iter().map(|&x| x.into()).collect());
        r.score = score;
        r
    }

    fn spans(g: &SceneGraph4D) -> Vec<(String, Vec<[u32; 2]>)> {
        g.relations
            .iter()
            .map(|r| {
                (
                    r.predicate.clone(),
                    r.spans.iter().map(|s| [s.start, s.end]).collect(),
                )
            })
            .collect()
    }

    #[test]
    fn a_held_object_is_not_on_the_floor_in_the_same_frames() {
        // Held 0–68 (score 0.9), "on floor" 9–44 (0.4) and 80–99 (after
        // the drop): the overlap goes, the later span stays.
        let g = graph(vec![
            rel(1, "holding", 2, Some(0.9), &[[0, 68]]),
            rel(2, "on", 3, Some(0.4), &[[9, 44], [80, 99]]),
        ]);
        let (r, fixes) = resolve(&g, &Rules::default(), 15.0);
        // (Held until 68, on the floor from 80: a drop is inferred, rule 3.)
        assert_eq!(
            spans(&r),
            vec![
                ("holding".into(), vec![[0, 68]]),
                ("on".into(), vec![[80, 99]]),
                ("dropping".into(), vec![[69, 79]])
            ]
        );
        assert_eq!(fixes.len(), 2);
        assert_eq!(fixes[0].relation, "bottle-2 on floor-3");
        assert_eq!(fixes[0].frames, Span::new(9, 44));
        assert!(!fixes[0].added && fixes[1].added);
        // The other way round when the floor relation scores higher.
        let g = graph(vec![
            rel(1, "holding", 2, Some(0.3), &[[0, 68]]),
            rel(2, "on", 3, Some(0.8), &[[60, 99]]),
        ]);
        let (r, _) = resolve(&g, &Rules::default(), 15.0);
        assert_eq!(
            spans(&r),
            vec![
                ("holding".into(), vec![[0, 59]]),
                ("on".into(), vec![[60, 99]]),
                ("dropping".into(), vec![[53, 59]])
            ]
        );
    }

    #[test]
    fn with_a_score_per_span_the_spans_that_share_frames_are_weighed() {
        // The model's "on floor" scores 0.65 as a whole, but its stretch
        // while the bottle is held (91–116) is weak and its landing
        // (127–149) confident; the holding (0.59 as a whole) is confident
        // over 0–116.
        let with = |r: Relation, v: &[f64]| {
            let mut r = r;
            r.extra
                .insert(psg4d_core::SPAN_SCORES.into(), serde_json::json!(v));
            r
        };
        let held = rel(1, "holding", 2, Some(0.59), &[[0, 116]]);
        let floor = rel(2, "on", 3, Some(0.65), &[[91, 116], [127, 149]]);
        // Without per-span scores the floor relation wins the overlap, and
        // the inferred drop comes at frames 84–90, long before the fall.
        let (r, _) = resolve(
            &graph(vec![held.clone(), floor.clone()]),
            &Rules::default(),
            15.0,
        );
        assert_eq!(
            spans(&r),
            vec![
                ("holding".into(), vec![[0, 90]]),
                ("on".into(), vec![[91, 116], [127, 149]]),
                ("dropping".into(), vec![[84, 90]])
            ]
        );
        let g = graph(vec![with(held, &[0.59]), with(floor, &[0.31, 0.83])]);
        let (r, fixes) = resolve(&g, &Rules::default(), 15.0);
        assert_eq!(
            spans(&r),
            vec![
                ("holding".into(), vec![[0, 116]]),
                ("on".into(), vec![[127, 149]]),
                ("dropping".into(), vec![[117, 126]])
            ]
        );
        // The scores follow the spans that are left; the inferred drop has
        // none of its own.
        assert_eq!(r.relations[0].span_scores(), Some(vec![0.59]));
        assert_eq!(r.relations[1].span_scores(), Some(vec![0.83]));
        assert_eq!(r.relations[2].span_scores(), None);
        assert_eq!(fixes[0].frames, Span::new(91, 116));
        assert_eq!(
            fixes[0].why,
            "person-1 holding bottle-2 and bottle-2 on floor-3 share these frames; the on-floor one scores lower there (0.31 against 0.59)"
        );
        // Per-span scores on one side only: the relations' scores decide.
        let g = graph(vec![
            rel(1, "holding", 2, Some(0.59), &[[0, 116]]),
            with(
                rel(2, "on", 3, Some(0.65), &[[91, 116], [127, 149]]),
                &[0.31, 0.83],
            ),
        ]);
        let (r, _) = resolve(&g, &Rules::default(), 15.0);
        assert_eq!(spans(&r)[0], ("holding".into(), vec![[0, 90]]));
    }

    #[test]
    fn nobody_walks_away_from_what_they_hold() {
        let mut g = graph(vec![
            rel(1, "holding", 2, Some(0.7), &[[0, 99]]),
            rel(1, "walking away from", 2, Some(0.4), &[[70, 99]]),
        ]);
        g.vocabulary = Vocabulary::from_strs(
            &["person", "bottle"],
            &["floor"],
            &["holding", "walking away from"],
        );
        let (r, fixes) = resolve(&g, &Rules::default(), 15.0);
        assert_eq!(
            spans(&r),
            vec![
                ("holding".into(), vec![[0, 69]]),
                ("walking away from".into(), vec![[70, 99]])
            ]
        );
        assert_eq!(fixes[0].rule, "nobody walks away from what they hold");
        assert_eq!(fixes[0].frames, Span::new(70, 99));
    }

    #[test]
    fn held_then_on_the_floor_means_dropped_unless_put_down() {
        // Held to 100, on the floor from 105 to the end: a drop over the
        // 7 frames of a 1 m fall at 15 fps (√(2/9.81) s), ending at 104.
        let g = graph(vec![
            rel(1, "holding", 2, Some(0.8), &[[0, 100]]),
            rel(2, "on", 3, Some(0.6), &[[105, 149]]),
        ]);
        let mut g150 = g.clone();
        g150.num_frames = 150;
        let (r, fixes) = resolve(&g150, &Rules::default(), 15.0);
        let d = r
            .relations
            .iter()
            .find(|r| r.predicate == "dropping")
            .unwrap();
        assert_eq!(
            (d.subject, d.object, d.spans.clone()),
            (1, 2, vec![Span::new(98, 104)])
        );
        assert_eq!(d.score, Some(0.6));
        assert_eq!(d.extra["inferred"], "held, then on the floor");
        assert_eq!(
            fixes[0].why,
            "person-1 holding bottle-2 ends at frame 100, bottle-2 on floor-3 starts at frame 105, and nothing put it down"
        );
        // Put down on purpose: no drop.
        let mut put = g150.clone();
        put.relations
            .push(rel(1, "putting down", 2, Some(0.5), &[[96, 103]]));
        let (r, _) = resolve(&put, &Rules::default(), 15.0);
        assert!(r.relations.iter().all(|r| r.predicate != "dropping"));
        // On the floor for 4 frames only, mid-video: noise, no drop.
        let blip = graph(vec![
            rel(1, "holding", 2, Some(0.8), &[[0, 60]]),
            rel(2, "on", 3, Some(0.6), &[[65, 68]]),
        ]);
        let (r, fixes) = resolve(&blip, &Rules::default(), 15.0);
        assert!(r.relations.iter().all(|r| r.predicate != "dropping"));
        assert!(fixes.is_empty());
    }

    #[test]
    fn a_drop_needs_an_earlier_holding_that_ends_with_it() {
        // Held 0–68; drops at 9–11 and 28–34 (held long after: removed)
        // and 66–70 (the holding ends there: kept); a drop of something
        // never held is removed too.
        let g = graph(vec![
            rel(1, "holding", 2, Some(0.9), &[[0, 68]]),
            rel(1, "dropping", 2, Some(0.5), &[[9, 11], [28, 34], [66, 70]]),
            rel(1, "dropping", 3, Some(0.5), &[[40, 42]]),
        ]);
        let (r, fixes) = resolve(&g, &Rules::default(), 15.0);
        assert_eq!(
            spans(&r),
            vec![
                ("holding".into(), vec![[0, 68]]),
                ("dropping".into(), vec![[66, 70]])
            ]
        );
        let why: Vec<(&str, [u32; 2], &str)> = fixes
            .iter()
            .map(|f| {
                (
                    f.relation.as_str(),
                    [f.frames.start, f.frames.end],
                    f.why.as_str(),
                )
            })
            .collect();
        assert_eq!(
            why,
            vec![
                (
                    "person-1 dropping bottle-2",
                    [9, 11],
                    "held through frames 0–68, past the drop by more than 1 s"
                ),
                (
                    "person-1 dropping bottle-2",
                    [28, 34],
                    "held through frames 0–68, past the drop by more than 1 s"
                ),
                (
                    "person-1 dropping floor-3",
                    [40, 42],
                    "nothing held it before"
                ),
            ]
        );
    }

    #[test]
    fn a_consistent_graph_is_left_as_it_is() {
        let g = graph(vec![
            rel(1, "holding", 2, None, &[[0, 60]]),
            rel(1, "dropping", 2, None, &[[58, 64]]),
            rel(2, "on", 3, None, &[[66, 99]]),
        ]);
        let (r, fixes) = resolve(&g, &Rules::default(), 15.0);
        assert_eq!(r, g);
        assert!(fixes.is_empty());
    }
}
