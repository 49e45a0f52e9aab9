//! Hand-computed cases for every rule of docs/formats.md §3.1 and §3.2.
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
