//! Hand-computed cases for every rule of docs/formats.md §3.1, §3.2 and §3.4.
//! Masks are 1×10 pixel rows, so every IoU is a small fraction.

use psg4d_core::{Entity, Mask, MaskTube, Modality, Relation, Rle, SceneGraph4D, Span, Vocabulary};
use psg4d_eval::{evaluate_video, Partial, Protocol, Report};
use std::ops::Range;

fn row(px: Range<u32>) -> Mask {
    let bits: Vec<u8> = (0..10).map(|x| px.contains(&x) as u8).collect();
    Mask::Pixels(Rle::encode_row_major(1, 10, &bits).unwrap())
}

/// A tube with the same pixel range on every listed frame.
fn tube(frames: Range<u32>, px: Range<u32>) -> MaskTube {
    let mut t = MaskTube::new();
    for f in frames {
        t.push(f, row(px.clone())).unwrap();
    }
    t
}

type Rel<'a> = (u32, u32, &'a str, &'a [(u32, u32)], Option<f64>);

fn graph(entities: Vec<(u32, &str, MaskTube)>, relations: &[Rel]) -> SceneGraph4D {
    let vocab = Vocabulary::from_strs(
        &["person", "bottle", "cup"],
        &["floor"],
        &["holding", "on", "drinking from"],
    );
    let mut g = SceneGraph4D::new("v", 10, 1, 10, Modality::Rgbd, vocab);
    for (id, cat, t) in entities {
        g.entities.push(Entity::new(id, cat, t));
    }
    for &(s, o, p, spans, score) in relations {
        let mut r = Relation::new(
            s,
            o,
            p,
            spans.iter().map(|&(a, b)| Span::new(a, b)).collect(),
        );
        r.score = score;
        g.relations.push(r);
    }
    g
}

fn gt_basic() -> SceneGraph4D {
    graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[(1, 2, "holding", &[(0, 9)], None)],
    )
}

fn report(protocol: Protocol, ks: &[usize], gt: &SceneGraph4D, pred: &SceneGraph4D) -> Report {
    let (records, warnings) = evaluate_video(protocol, ks, gt, Some(pred)).unwrap();
    let mut p = Partial::new(protocol, ks.to_vec());
    p.videos.push(gt.video_id.clone());
    p.records = records;
    p.warnings = warnings;
    p.report()
}

fn r(rep: &Report, k: usize, variant: &str) -> (f64, f64) {
    rep.recall_at(k, variant).unwrap()
}

#[test]
fn perfect_prediction_gives_100() {
    let gt = gt_basic();
    let mut pred = gt.clone();
    pred.relations[0].score = Some(0.9);
    for protocol in [Protocol::Psg4d, Protocol::Pvsg] {
        let rep = report(protocol, &[20, 50, 100], &gt, &pred);
        for k in [20, 50, 100] {
            assert_eq!(r(&rep, k, ""), (100.0, 100.0), "{protocol} @{k}");
        }
    }
}

#[test]
fn category_mismatch_is_no_match() {
    let gt = gt_basic();
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "cup", tube(0..10, 6..8)),
        ],
        &[(1, 2, "holding", &[(0, 9)], Some(1.0))],
    );
    assert_eq!(
        r(&report(Protocol::Psg4d, &[20], &gt, &pred), 20, ""),
        (0.0, 0.0)
    );
    assert_eq!(
        r(&report(Protocol::Pvsg, &[20], &gt, &pred), 20, "_weak"),
        (0.0, 0.0)
    );
}

#[test]
fn volume_iou_of_exactly_half_is_not_a_match() {
    let gt = gt_basic();
    // Subject covers 2 of the 4 ground-truth pixels on every frame: vIoU = 0.5.
    let half = graph(
        vec![
            (1, "person", tube(0..10, 0..2)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[(1, 2, "holding", &[(0, 9)], Some(1.0))],
    );
    assert_eq!(
        r(&report(Protocol::Psg4d, &[20], &gt, &half), 20, ""),
        (0.0, 0.0)
    );
    // 3 of 4: vIoU = 0.75, a match.
    let three = graph(
        vec![
            (1, "person", tube(0..10, 0..3)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[(1, 2, "holding", &[(0, 9)], Some(1.0))],
    );
    assert_eq!(
        r(&report(Protocol::Psg4d, &[20], &gt, &three), 20, ""),
        (100.0, 100.0)
    );
    // OpenPVSG's per-frame rule is IoU >= 0.5, so exactly half is a hit there.
    assert_eq!(
        r(&report(Protocol::Pvsg, &[20], &gt, &half), 20, ""),
        (100.0, 100.0)
    );
}

#[test]
fn prediction_outside_top_k_is_not_counted() {
    let gt = gt_basic();
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[
            (2, 1, "on", &[(0, 9)], Some(0.9)),
            (1, 2, "holding", &[(0, 4)], Some(0.8)),
        ],
    );
    let rep = report(Protocol::Psg4d, &[1, 2], &gt, &pred);
    assert_eq!(r(&rep, 1, ""), (0.0, 0.0));
    // tIoU of [0,4] with [0,9] = 5/10.
    assert_eq!(r(&rep, 2, ""), (50.0, 50.0));
    assert_eq!(r(&rep, 2, "_strict"), (100.0, 100.0));
}

#[test]
fn best_of_two_matches_counts_once() {
    let gt = gt_basic();
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[
            (1, 2, "holding", &[(0, 1)], Some(0.9)),
            (1, 2, "holding", &[(0, 3)], Some(0.8)),
        ],
    );
    let rep = report(Protocol::Psg4d, &[20], &gt, &pred);
    // 2/10 and 4/10: the best, 0.4, counts; strict needs 0.5.
    assert_eq!(r(&rep, 20, "").0, 40.0);
    assert_eq!(r(&rep, 20, "_strict"), (0.0, 0.0));
    assert_eq!(rep.ground_truth_relations(), 1);
}

#[test]
fn predicates_without_ground_truth_are_left_out_of_mr() {
    let gt = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
            (3, "floor", tube(0..10, 9..10)),
        ],
        &[
            (1, 2, "holding", &[(0, 9)], None),
            (1, 2, "holding", &[(0, 4)], None),
            (2, 3, "on", &[(0, 9)], None),
        ],
    );
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
            (3, "floor", tube(0..10, 9..10)),
        ],
        &[
            (1, 2, "holding", &[(5, 9)], Some(0.9)),
            (2, 3, "on", &[(0, 9)], Some(0.8)),
            (1, 2, "drinking from", &[(0, 9)], Some(0.1)),
        ],
    );
    let rep = report(Protocol::Psg4d, &[20], &gt, &pred);
    // holding: [5,9] vs [0,9] = 0.5, vs [0,4] = 0; on: 1. R = 1.5/3; mR = mean(25, 100).
    assert_eq!(r(&rep, 20, ""), (50.0, 62.5));
    let json = rep.to_json();
    assert_eq!(json["per_predicate"]["20"]["holding"]["gt"], 2);
    assert_eq!(json["per_predicate"]["20"]["holding"]["R"], 25.0);
    assert!(json["per_predicate"]["20"].get("drinking from").is_none());
}

#[test]
fn multi_span_relations_use_frame_sets() {
    let gt = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[(1, 2, "holding", &[(0, 1), (4, 5)], None)],
    );
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[(1, 2, "holding", &[(0, 5)], Some(1.0))],
    );
    let rep = report(Protocol::Psg4d, &[20], &gt, &pred);
    assert_eq!(r(&rep, 20, "").0, 100.0 * (4.0 / 6.0));
    // PVSG: frames of the ground truth are {0,1,4,5}, all hit and in the predicted span.
    assert_eq!(
        r(&report(Protocol::Pvsg, &[20], &gt, &pred), 20, "_soft").0,
        100.0
    );
}

#[test]
fn empty_tubes_never_match() {
    let gt = gt_basic();
    let pred = graph(
        vec![
            (1, "person", MaskTube::new()),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[(1, 2, "holding", &[(0, 9)], Some(1.0))],
    );
    assert_eq!(
        r(&report(Protocol::Psg4d, &[20], &gt, &pred), 20, ""),
        (0.0, 0.0)
    );
    assert_eq!(
        r(&report(Protocol::Pvsg, &[20], &gt, &pred), 20, "_weak"),
        (0.0, 0.0)
    );
    // Both ground truth and prediction empty: the union is empty, vIoU = 0.
    let gt_empty = graph(
        vec![
            (1, "person", MaskTube::new()),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[(1, 2, "holding", &[(0, 9)], None)],
    );
    assert_eq!(
        r(&report(Protocol::Psg4d, &[20], &gt_empty, &pred), 20, ""),
        (0.0, 0.0)
    );
}

#[test]
fn pvsg_walk_counts_every_prediction_index() {
    let gt = gt_basic();
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
            (3, "cup", tube(0..10, 8..9)),
        ],
        &[
            (1, 3, "holding", &[(0, 9)], Some(0.9)),
            (1, 2, "holding", &[(0, 9)], Some(0.8)),
        ],
    );
    let rep = report(Protocol::Pvsg, &[1, 2], &gt, &pred);
    assert_eq!(r(&rep, 1, ""), (0.0, 0.0));
    assert_eq!(r(&rep, 2, ""), (100.0, 100.0));
}

#[test]
fn pvsg_gt_real_needs_both_ground_truth_masks() {
    // The bottle is only visible on frames 0..5: gt_real = {0..4}.
    let gt = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..5, 6..8)),
        ],
        &[(1, 2, "holding", &[(0, 9)], None)],
    );
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[(1, 2, "holding", &[(0, 9)], Some(1.0))],
    );
    // hit = {0..4} (frames 5..9 have no ground-truth bottle); iou = 5/5.
    let rep = report(Protocol::Pvsg, &[20], &gt, &pred);
    assert_eq!(r(&rep, 20, "_soft").0, 100.0);
    // The paper protocol: vIoU of the bottle = 10/20 = 0.5, not a match.
    assert_eq!(
        r(&report(Protocol::Psg4d, &[20], &gt, &pred), 20, "").0,
        0.0
    );
}

#[test]
fn pvsg_iou_uses_hits_inside_the_predicted_span() {
    let gt = gt_basic();
    // Predicted span covers frames 0..=3 only: iou = 4/10, a weak hit only.
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[(1, 2, "holding", &[(0, 3)], Some(1.0))],
    );
    let rep = report(Protocol::Pvsg, &[20], &gt, &pred);
    assert_eq!(r(&rep, 20, ""), (0.0, 0.0));
    assert_eq!(r(&rep, 20, "_weak"), (100.0, 100.0));
    assert_eq!(r(&rep, 20, "_soft_weak").0, 40.0);
    assert_eq!(r(&rep, 20, "_soft"), (0.0, 0.0));
}

#[test]
fn pvsg_weak_hits_are_not_stopped_by_the_walk() {
    let gt = gt_basic();
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[
            (1, 2, "holding", &[(0, 2)], Some(0.9)),
            (1, 2, "holding", &[(0, 3)], Some(0.8)),
            (1, 2, "holding", &[(0, 6)], Some(0.7)),
            (1, 2, "holding", &[(0, 9)], Some(0.6)),
        ],
    );
    let rep = report(Protocol::Pvsg, &[2, 20], &gt, &pred);
    // @2: two weak hits (0.3, 0.4), no hit.
    assert_eq!(r(&rep, 2, "_weak").0, 200.0);
    assert!((r(&rep, 2, "_soft_weak").0 - 70.0).abs() < 1e-9);
    assert_eq!(r(&rep, 2, "").0, 0.0);
    // @20: the third (0.7) is a hit and stops the walk; the fourth (1.0) is never seen.
    assert_eq!(r(&rep, 20, "").0, 100.0);
    assert!((r(&rep, 20, "_soft").0 - 70.0).abs() < 1e-9);
    assert_eq!(r(&rep, 20, "_weak").0, 300.0);
    assert!((r(&rep, 20, "_soft_weak").0 - 140.0).abs() < 1e-9);
}

#[test]
fn unsorted_predictions_are_sorted_stably_with_a_warning() {
    let gt = gt_basic();
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[
            (2, 1, "on", &[(0, 9)], Some(0.1)),
            (1, 2, "holding", &[(0, 9)], Some(0.8)),
        ],
    );
    let (records, warnings) = evaluate_video(Protocol::Psg4d, &[1], &gt, Some(&pred)).unwrap();
    assert_eq!(records[0].soft, vec![1.0]);
    assert_eq!(
        warnings,
        vec!["video v: predicted relations were not sorted by score; sorted them (stable)"]
    );
}

#[test]
fn partly_scored_predictions_keep_file_order_with_a_warning() {
    let gt = gt_basic();
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[
            (2, 1, "on", &[(0, 9)], None),
            (1, 2, "holding", &[(0, 9)], Some(0.8)),
        ],
    );
    let (records, warnings) = evaluate_video(Protocol::Psg4d, &[1], &gt, Some(&pred)).unwrap();
    assert_eq!(records[0].soft, vec![0.0]);
    assert_eq!(
        warnings,
        vec!["video v: 1 of 2 predicted relations have no score; ranked in file order"]
    );
}

#[test]
fn structural_problems_stop_the_run() {
    let gt = gt_basic();
    let mut pred = gt.clone();
    pred.relations[0].object = 9;
    let err = evaluate_video(Protocol::Psg4d, &[20], &gt, Some(&pred)).unwrap_err();
    assert_eq!(
        err.to_string(),
        "video v: invalid prediction: $.relations[0].object: no entity has id 9"
    );
    let mut pred = gt.clone();
    pred.width = 20;
    let err = evaluate_video(Protocol::Psg4d, &[20], &gt, Some(&pred)).unwrap_err();
    assert_eq!(
        err.to_string(),
        "video v: prediction masks are 1x20 (height x width) but the ground truth's are 1x10"
    );
}

#[test]
fn missing_prediction_scores_zero() {
    let gt = gt_basic();
    let (records, _) = evaluate_video(Protocol::Psg4d, &[20], &gt, None).unwrap();
    assert_eq!(records.len(), 1);
    assert_eq!(records[0].soft, vec![0.0]);
}

#[test]
fn point_tubes_are_scored_like_pixel_tubes() {
    use psg4d_core::PointMask;
    let pts = |frames: Range<u32>, idx: &[u32]| {
        let mut t = MaskTube::new();
        for f in frames {
            t.push(f, Mask::Points(PointMask::from_unsorted(idx.to_vec())))
                .unwrap();
        }
        t
    };
    let mut gt = graph(
        vec![
            (1, "person", pts(0..10, &[0, 1, 2, 3])),
            (2, "bottle", pts(0..10, &[7, 8])),
        ],
        &[(1, 2, "holding", &[(0, 9)], None)],
    );
    gt.modality = Modality::Points;
    let mut pred = graph(
        vec![
            (1, "person", pts(0..10, &[0, 1, 2])),
            (2, "bottle", pts(0..10, &[7, 8, 9])),
        ],
        &[(1, 2, "holding", &[(0, 4)], Some(1.0))],
    );
    pred.modality = Modality::Points;
    // vIoU 3/4 and 2/3 both exceed 0.5; tIoU = 5/10.
    assert_eq!(
        r(&report(Protocol::Psg4d, &[20], &gt, &pred), 20, ""),
        (50.0, 50.0)
    );
    // Per-frame IoUs 0.75 and 0.67 are hits on frames 0..=4 of the span: iou = 5/10.
    assert_eq!(
        r(&report(Protocol::Pvsg, &[20], &gt, &pred), 20, "_soft_weak"),
        (50.0, 50.0)
    );
}

#[test]
fn prediction_matches_names_the_right_predictions_and_their_tiou() {
    let gt = gt_basic();
    // 1: right, frames 0–4 of 0–9 (tIoU 0.5); 2: wrong predicate; 3: the
    // subject tube covers too little (vIoU 2/4 = 0.5, not > 0.5); 4: wrong category.
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
            (3, "person", tube(0..10, 0..2)),
            (4, "cup", tube(0..10, 6..8)),
        ],
        &[
            (1, 2, "holding", &[(0, 4)], Some(0.9)),
            (1, 2, "on", &[(0, 9)], Some(0.8)),
            (3, 2, "holding", &[(0, 9)], Some(0.7)),
            (1, 4, "holding", &[(0, 9)], Some(0.6)),
        ],
    );
    assert_eq!(
        psg4d_eval::prediction_matches(&gt, &pred),
        vec![Some(0.5), None, None, None]
    );
    // Both entities are found (1 and 2), so the one relation is reachable;
    // without entity 2 (only the cup-4 and person-3 decoys) it is not.
    assert_eq!(psg4d_eval::reachable_relations(&gt, &pred), (1, 1));
    let mut without = pred.clone();
    without.entities.retain(|e| e.id != 2);
    assert_eq!(psg4d_eval::reachable_relations(&gt, &without), (0, 1));
}

/// Recall by predicate group: the relations of a group's predicates only,
/// with that group's mean over predicates; groups travel through a
/// shard merge.
#[test]
fn recall_by_predicate_group() {
    let rels: &[Rel] = &[
        (1, 2, "holding", &[(0, 9)], None),
        (1, 2, "drinking from", &[(0, 4)], None),
        (2, 3, "on", &[(0, 9)], None),
    ];
    let ents = || {
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
            (3, "floor", tube(0..10, 8..10)),
        ]
    };
    let mut gt = graph(ents(), rels);
    gt.vocabulary.set_predicate_groups(&[
        ("static", &["holding", "on"]),
        ("temporal", &["drinking from"]),
    ]);
    // Predicted: holding (exact) and drinking from over frames 0..9 (tIoU 5/10).
    let pred = graph(
        ents(),
        &[
            (1, 2, "holding", &[(0, 9)], Some(0.9)),
            (1, 2, "drinking from", &[(0, 9)], Some(0.8)),
        ],
    );
    let (records, warnings) = evaluate_video(Protocol::Psg4d, &[20], &gt, Some(&pred)).unwrap();
    let mut p = Partial::new(Protocol::Psg4d, vec![20]);
    p.videos.push(gt.video_id.clone());
    p.records = records;
    p.warnings = warnings;
    p.predicate_groups = gt.vocabulary.predicate_groups();
    // Through a merge with an empty shard of the same protocol.
    let p = Partial::merge(vec![Partial::new(Protocol::Psg4d, vec![20]), p]).unwrap();
    let rep = p.report();
    // static: holding 1.0, on 0.0 → R 50, mR 50; temporal: drinking from 0.5.
    assert_eq!(rep.group_recall_at(20, "static"), Some((2, 50.0, 50.0)));
    assert_eq!(rep.group_recall_at(20, "temporal"), Some((1, 50.0, 50.0)));
    assert_eq!(rep.group_recall_at(20, "nope"), None);
    let j = rep.to_json();
    assert_eq!(j["per_group"]["20"]["temporal"]["gt"], 1);
    assert!(
        rep.table()
            .contains("  temporal     gt     1  @20 50.00 / 50.00\n"),
        "{}",
        rep.table()
    );
    // Shards with different groups do not merge.
    let mut other = Partial::new(Protocol::Psg4d, vec![20]);
    other.predicate_groups.insert("x".into(), vec!["on".into()]);
    let mut one = Partial::new(Protocol::Psg4d, vec![20]);
    one.predicate_groups.insert("y".into(), vec!["on".into()]);
    let e = Partial::merge(vec![one, other]).unwrap_err().to_string();
    assert!(e.contains("group predicates differently"), "{e}");
}

// ---- §3.4: the PSG4D repository's metric.py (--protocol vidvrd) ----

fn vidvrd(ks: &[usize], gt: &SceneGraph4D, pred: &SceneGraph4D) -> Report {
    report(Protocol::Vidvrd, ks, gt, pred)
}

/// Ground truths matched by the top `k` predictions, from the JSON report.
fn hits(rep: &Report, k: usize) -> u64 {
    rep.to_json()["vidvrd"]["hits"][k.to_string()]
        .as_u64()
        .unwrap_or_else(|| panic!("no vidvrd hits at K = {k}"))
}

/// Subject and object on every frame; the ground truth holds on 0–4.
fn gt_span_0_4() -> SceneGraph4D {
    graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[(1, 2, "holding", &[(0, 4)], None)],
    )
}

#[test]
fn vidvrd_viou_is_restricted_to_each_relations_spans() {
    let gt = gt_span_0_4();
    // Same tubes, predicted span 2–6: both tubes on their spans have 5
    // frames (person 5×4 = 20 px, bottle 5×2 = 10 px), frames 2–4 are in
    // both: person 12 / (20 + 20 − 12) = 0.4286 < 0.5, so no match.
    let mut pred = gt.clone();
    pred.relations[0].spans = vec![Span::new(2, 6)];
    pred.relations[0].score = Some(1.0);
    let rep = vidvrd(&[10], &gt, &pred);
    assert_eq!(hits(&rep, 10), 0);
    assert_eq!(r(&rep, 10, ""), (0.0, 0.0));
    // Span 1–5: 16 / (20 + 20 − 16) = 0.667 on both tubes: a hit.
    pred.relations[0].spans = vec![Span::new(1, 5)];
    let rep = vidvrd(&[10], &gt, &pred);
    assert_eq!(hits(&rep, 10), 1);
    assert_eq!(r(&rep, 10, ""), (100.0, 100.0));
    // Outside the spans the tubes do not count: a predicted person that
    // is wrong on frames 5–9 still matches a 0–4 prediction exactly.
    let pred = graph(
        vec![
            (
                1,
                "person",
                tube(0..5, 0..4)
                    .iter()
                    .chain(tube(5..10, 5..9).iter())
                    .fold(MaskTube::new(), |mut t, (f, m)| {
                        t.push(f, m.clone()).unwrap();
                        t
                    }),
            ),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[(1, 2, "holding", &[(0, 4)], Some(1.0))],
    );
    assert_eq!(hits(&vidvrd(&[10], &gt, &pred), 10), 1);
    // The paper's rule reads whole tubes: the person's vIoU is
    // 20 / (40 + 20 + 20 − 20) = 0.333, no match.
    assert_eq!(
        r(&report(Protocol::Psg4d, &[10], &gt, &pred), 10, ""),
        (0.0, 0.0)
    );
}

#[test]
fn vidvrd_takes_the_smaller_of_subject_and_object_viou() {
    let gt = gt_span_0_4();
    // Person exact (1.0), bottle shifted by one pixel: 5 / (10 + 10 − 5)
    // = 0.333 on the spans, so min = 0.333: no match.
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 7..9)),
        ],
        &[(1, 2, "holding", &[(0, 4)], Some(1.0))],
    );
    assert_eq!(hits(&vidvrd(&[10], &gt, &pred), 10), 0);
    // Category and predicate must agree too.
    let mut wrong = gt.clone();
    wrong.relations[0].predicate = "on".into();
    wrong.relations[0].score = Some(1.0);
    assert_eq!(hits(&vidvrd(&[10], &gt, &wrong), 10), 0);
}

/// Two ground truths of one triplet: A on frames 0–4, B on 5–9.
fn gt_two_holdings() -> SceneGraph4D {
    graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[
            (1, 2, "holding", &[(0, 4)], None),
            (1, 2, "holding", &[(5, 9)], None),
        ],
    )
}

#[test]
fn vidvrd_matches_greedily_one_to_one_in_score_order() {
    let gt = gt_two_holdings();
    // Listed out of order; ranked by score: 0.9 (span 0–5), 0.8 (0–5), 0.7 (3–9).
    // 0.9 against A: 5 frames in both / (5 + 6 − 5) = 0.833; against B:
    // 1 / (5 + 6 − 1) = 0.1. It takes A. 0.8 (the same span) finds only
    // B unmatched, 0.1 < 0.5: a false positive. 0.7 against B: 5 / (5 + 7
    // − 5) = 0.714: takes B.
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[
            (1, 2, "holding", &[(3, 9)], Some(0.7)),
            (1, 2, "holding", &[(0, 5)], Some(0.9)),
            (1, 2, "holding", &[(0, 5)], Some(0.8)),
        ],
    );
    let rep = vidvrd(&[1, 2, 3], &gt, &pred);
    assert_eq!((hits(&rep, 1), hits(&rep, 2), hits(&rep, 3)), (1, 1, 2));
    assert_eq!(r(&rep, 1, "").0, 50.0);
    assert_eq!(r(&rep, 3, "").0, 100.0);
    // AP: hits at ranks 0 and 2, precision 1/1 and 2/3: (1 + 2/3) / 2.
    let (map, videos) = rep.mean_ap().unwrap();
    assert_eq!(videos, 1);
    assert!(
        (map - 100.0 * (1.0 + 2.0 / 3.0) / 2.0).abs() < 1e-12,
        "{map}"
    );
    assert_eq!(rep.to_json()["vidvrd"]["mAP"].as_f64().unwrap(), map);
}

#[test]
fn vidvrd_takes_the_ground_truth_with_the_largest_overlap_and_the_first_on_ties() {
    let gt = gt_two_holdings();
    // Span 2–9: A 3 / (5 + 8 − 3) = 0.3, B 5 / (5 + 8 − 5) = 0.625: B,
    // though A comes first in the file.
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[(1, 2, "holding", &[(2, 9)], Some(0.9))],
    );
    let (records, _) = evaluate_video(Protocol::Vidvrd, &[10], &gt, Some(&pred)).unwrap();
    assert_eq!(
        records.iter().map(|r| r.rank).collect::<Vec<_>>(),
        vec![None, Some(0)]
    );
    // Two ground truths with the same spans tie at 1.0: the first is taken.
    let twins = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[
            (1, 2, "holding", &[(0, 4)], None),
            (1, 2, "holding", &[(0, 4)], None),
        ],
    );
    let mut one = twins.clone();
    one.relations.truncate(1);
    one.relations[0].score = Some(1.0);
    let (records, _) = evaluate_video(Protocol::Vidvrd, &[10], &twins, Some(&one)).unwrap();
    assert_eq!(
        records.iter().map(|r| r.rank).collect::<Vec<_>>(),
        vec![Some(0), None]
    );
}

#[test]
fn vidvrd_map_averages_per_video_ap_over_videos_with_ground_truth() {
    // Video "v": two ground truths, hits at ranks 1 and 2 (after a false
    // positive): precision 1/2 and 2/3, made monotone: 2/3 and 2/3, AP 2/3.
    let gt = gt_two_holdings();
    let pred = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[
            (1, 2, "on", &[(0, 4)], Some(0.9)),
            (1, 2, "holding", &[(0, 4)], Some(0.8)),
            (1, 2, "holding", &[(5, 9)], Some(0.7)),
        ],
    );
    let (mut records, _) = evaluate_video(Protocol::Vidvrd, &[1, 10], &gt, Some(&pred)).unwrap();
    // Video "w": one ground truth, no prediction: AP 0. Video "x": no
    // ground truth: not in the mean.
    let mut w = gt_basic();
    w.video_id = "w".into();
    let (more, _) = evaluate_video(Protocol::Vidvrd, &[1, 10], &w, None).unwrap();
    records.extend(more);
    let mut x = gt_basic();
    x.video_id = "x".into();
    x.relations.clear();
    let (none, _) = evaluate_video(Protocol::Vidvrd, &[1, 10], &x, Some(&x)).unwrap();
    assert!(none.is_empty());
    let mut p = Partial::new(Protocol::Vidvrd, vec![1, 10]);
    p.videos = vec!["v".into(), "w".into(), "x".into()];
    p.records = records;
    let rep = p.report();
    let (map, videos) = rep.mean_ap().unwrap();
    assert_eq!(videos, 2);
    assert!(
        (map - 100.0 * (2.0 / 3.0 + 0.0) / 2.0).abs() < 1e-12,
        "{map}"
    );
    // R@K pools hits over videos: at K = 1 "v"'s first prediction is the
    // false positive: 0 of 3; at K = 10 both of "v": 2 of 3.
    assert_eq!(r(&rep, 1, "").0, 0.0);
    assert!((r(&rep, 10, "").0 - 200.0 / 3.0).abs() < 1e-12);
    assert!(rep
        .table()
        .contains("mAP 33.33 (mean of per-video VOC AP over 2 videos with ground truth"));
}

#[test]
fn vidvrd_spans_are_zero_based_and_inclusive() {
    // A one-frame relation at frame 0 predicted at frame 0 is exact; at
    // frame 1 it shares no frame (a 1-based shift would be this error).
    let gt = graph(
        vec![
            (1, "person", tube(0..10, 0..4)),
            (2, "bottle", tube(0..10, 6..8)),
        ],
        &[(1, 2, "holding", &[(0, 0)], None)],
    );
    let mut pred = gt.clone();
    pred.relations[0].score = Some(1.0);
    assert_eq!(hits(&vidvrd(&[10], &gt, &pred), 10), 1);
    pred.relations[0].spans = vec![Span::new(1, 1)];
    assert_eq!(hits(&vidvrd(&[10], &gt, &pred), 10), 0);
    assert_eq!(Protocol::Vidvrd.default_k(), vec![10, 20, 50]);
}
