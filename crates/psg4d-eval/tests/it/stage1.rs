//! Hand-computed stage-1 cases (docs/formats.md §3.3, rules in `stage1.rs`).
//! Masks are 1×10 pixel rows; pixels no ground-truth entity covers are void.

use psg4d_core::{Entity, Mask, MaskTube, Modality, Rle, SceneGraph4D, Vocabulary};
use psg4d_eval::{stage1_video, Stage1Summary};
use serde_json::Value;
use std::ops::Range;

fn row(px: Range<u32>) -> Mask {
    let bits: Vec<u8> = (0..10).map(|x| px.contains(&x) as u8).collect();
    Mask::Pixels(Rle::encode_row_major(1, 10, &bits).unwrap())
}

/// A tube from (frame, pixel range) pairs.
fn tube(frames: &[(u32, Range<u32>)]) -> MaskTube {
    let mut t = MaskTube::new();
    for (f, px) in frames {
        t.push(*f, row(px.clone())).unwrap();
    }
    t
}

fn graph(entities: Vec<(u32, &str, MaskTube)>) -> SceneGraph4D {
    let vocab = Vocabulary::from_strs(&["person", "bottle", "cup"], &["floor"], &["holding"]);
    let mut g = SceneGraph4D::new("v", 4, 1, 10, Modality::Rgbd, vocab);
    for (id, cat, t) in entities {
        g.entities.push(Entity::new(id, cat, t));
    }
    g
}

fn summary(gt: &SceneGraph4D, pred: Option<&SceneGraph4D>) -> Value {
    let v = stage1_video(gt, pred).unwrap();
    Stage1Summary::from_videos([&v]).to_json()
}

fn gt_scene() -> SceneGraph4D {
    graph(vec![
        (1, "person", tube(&[(0, 0..4), (1, 0..4)])),
        (2, "floor", tube(&[(0, 6..10), (1, 6..10)])),
    ])
}

#[test]
fn panoptic_quality_by_hand() {
    let gt = gt_scene();
    let pred = graph(vec![
        // Frame 0: IoU 3/4. Frame 1: pixels 1..6, two of them on void (4, 5),
        // so IoU = 3 / (5 + 4 - 3 - 2) = 3/4 as well.
        (7, "person", tube(&[(0, 0..3), (1, 1..6)])),
        // Exact on frame 0, missing on frame 1.
        (8, "floor", tube(&[(0, 6..10)])),
        // Entirely on void: not a false positive.
        (9, "cup", tube(&[(0, 4..6)])),
        // On the floor: a false positive.
        (10, "bottle", tube(&[(1, 7..9)])),
    ]);
    let j = summary(&gt, Some(&pred));
    let person = &j["per_category"]["person"];
    assert_eq!(person["PQ"], 75.0);
    assert_eq!(person["SQ"], 75.0);
    assert_eq!(person["RQ"], 100.0);
    assert_eq!(
        (
            person["tp"].as_u64(),
            person["fp"].as_u64(),
            person["fn"].as_u64()
        ),
        (Some(2), Some(0), Some(0))
    );
    let floor = &j["per_category"]["floor"];
    assert_eq!(floor["PQ"], 100.0 * (1.0 / 1.5));
    assert_eq!(floor["SQ"], 100.0);
    assert_eq!(
        (floor["tp"].as_u64(), floor["fn"].as_u64()),
        (Some(1), Some(1))
    );
    assert_eq!(j["per_category"]["cup"]["fp"], 0);
    assert_eq!(j["per_category"]["bottle"]["fp"], 1);
    // Means over non-empty categories (cup has no TP, FP or FN), BTreeMap order.
    assert_eq!(j["pq"]["things"]["PQ"], 100.0 * ((0.0 + 0.75) / 2.0));
    assert_eq!(j["pq"]["things"]["RQ"], 50.0);
    assert_eq!(j["pq"]["things"]["categories"], 2);
    assert_eq!(j["pq"]["stuff"]["PQ"], 100.0 * (1.0 / 1.5));
    assert_eq!(
        j["pq"]["all"]["PQ"],
        100.0 * ((0.0 + 1.0 / 1.5 + 0.75) / 3.0)
    );
    assert_eq!(j["pq"]["all"]["categories"], 3);

    // Tubes: person 6 / (8 + 8 - 6 - 2) = 0.75, a match; floor 4 / 8 = 0.5 is
    // not above 0.5, so one false positive and one false negative.
    assert_eq!(person["VPQ"], 75.0);
    assert_eq!(
        (
            floor["tube_tp"].as_u64(),
            floor["tube_fp"].as_u64(),
            floor["tube_fn"].as_u64()
        ),
        (Some(0), Some(1), Some(1))
    );
    assert_eq!(floor["VPQ"], 0.0);
    assert_eq!(j["vpq"]["all"]["PQ"], 25.0);
    assert_eq!(j["vpq"]["things"]["PQ"], 37.5);

    // Tracks: only the person is a ground-truth thing track; its frame-1 plain
    // IoU is 3/6 = 0.5, not above, so one covered detection of two.
    let t = &j["tracks"];
    assert_eq!(t["gt_detections"], 2);
    // Predicted thing detections: person ×2, cup, bottle.
    assert_eq!(t["pred_detections"], 4);
    assert_eq!(t["idtp"], 1);
}

#[test]
fn clear_mot_keeps_partners_and_idf1_takes_the_best_assignment() {
    let gt = graph(vec![(
        1,
        "person",
        tube(&[(0, 0..4), (1, 0..4), (2, 0..4)]),
    )]);
    // p1 covers all three frames (IoU 3/4); p2 overlaps it and is better on
    // frame 1 (IoU 1). CLEAR keeps p1 on frame 1: no switch.
    let pred = graph(vec![
        (5, "person", tube(&[(0, 0..3), (1, 0..3), (2, 0..3)])),
        (6, "person", tube(&[(1, 0..4)])),
    ]);
    let j = summary(&gt, Some(&pred));
    let t = &j["tracks"];
    assert_eq!(t["id_switches"], 0);
    assert_eq!(t["matches"], 3);
    assert_eq!(t["idtp"], 3);
    assert_eq!(t["IDF1"], 100.0 * (6.0 / 7.0));
    assert_eq!(t["MOTA"], 100.0 * (1.0 - 1.0 / 3.0));

    // Two fragments: one switch; the best single assignment covers 2 of 4.
    let gt = graph(vec![(
        1,
        "person",
        tube(&[(0, 0..4), (1, 0..4), (2, 0..4), (3, 0..4)]),
    )]);
    let pred = graph(vec![
        (5, "person", tube(&[(0, 0..4), (1, 0..4)])),
        (6, "person", tube(&[(2, 0..4), (3, 0..4)])),
    ]);
    let j = summary(&gt, Some(&pred));
    let t = &j["tracks"];
    assert_eq!(t["id_switches"], 1);
    assert_eq!(t["idtp"], 2);
    assert_eq!(t["IDF1"], 50.0);
    assert_eq!(t["MOTA"], 75.0);
    assert_eq!(t["gt_tracks"], 1);
    assert_eq!(t["pred_tracks"], 2);
    // Per frame every mask is exact: PQ 100, but the tubes are halves (IoU 0.5).
    assert_eq!(j["pq"]["all"]["PQ"], 100.0);
    assert_eq!(j["vpq"]["all"]["PQ"], 0.0);
}

#[test]
fn no_prediction_and_perfect_prediction() {
    let gt = gt_scene();
    let j = summary(&gt, None);
    assert_eq!(j["pq"]["all"]["PQ"], 0.0);
    assert_eq!(j["pq"]["all"]["categories"], 2);
    assert_eq!(j["per_category"]["person"]["fn"], 2);
    assert_eq!(j["per_category"]["floor"]["tube_fn"], 1);
    assert_eq!(j["tracks"]["IDF1"], 0.0);
    let j = summary(&gt, Some(&gt));
    for level in ["pq", "vpq"] {
        for g in ["all", "things", "stuff"] {
            assert_eq!(j[level][g]["PQ"], 100.0, "{level} {g}");
        }
    }
    assert_eq!(j["tracks"]["IDF1"], 100.0);
    assert_eq!(j["tracks"]["MOTA"], 100.0);
}

/// A 48×64 frame: COCO's thresholds scale to 32²·0.01 = 10.24 and
/// 96²·0.01 = 92.16 pixels.
fn rect(y: Range<u32>, x: Range<u32>) -> Mask {
    let mut bits = Vec::with_capacity(48 * 64);
    for r in 0..48u32 {
        for c in 0..64u32 {
            bits.push((y.contains(&r) && x.contains(&c)) as u8);
        }
    }
    Mask::Pixels(Rle::encode_row_major(48, 64, &bits).unwrap())
}

fn big_graph(entities: Vec<(u32, &str, Mask)>) -> SceneGraph4D {
    let vocab = Vocabulary::from_strs(&["person", "bottle", "cup"], &["floor"], &["holding"]);
    let mut g = SceneGraph4D::new("v", 1, 48, 64, Modality::Rgbd, vocab);
    for (id, cat, m) in entities {
        let mut t = MaskTube::new();
        t.push(0, m).unwrap();
        g.entities.push(Entity::new(id, cat, t));
    }
    g
}

#[test]
fn recall_and_size_buckets_by_hand() {
    assert_eq!(psg4d_eval::stage1::size_bucket(10, 48 * 64), 0);
    assert_eq!(psg4d_eval::stage1::size_bucket(11, 48 * 64), 1);
    assert_eq!(psg4d_eval::stage1::size_bucket(92, 48 * 64), 1);
    assert_eq!(psg4d_eval::stage1::size_bucket(93, 48 * 64), 2);
    let gt = big_graph(vec![
        (1, "bottle", rect(0..2, 0..4)),    // 8 px: small, found exactly
        (2, "bottle", rect(10..15, 0..10)), // 50 px: medium, missed
        (3, "person", rect(20..40, 0..10)), // 200 px: large
        (4, "floor", rect(40..48, 0..64)),  // stuff: no size bucket
    ]);
    let pred = big_graph(vec![
        (7, "bottle", rect(0..2, 0..4)),
        (8, "person", rect(20..36, 0..10)), // IoU 160/200 = 0.8
        (9, "cup", rect(20..23, 20..23)),   // 9 px on void: not counted
        (10, "cup", rect(36..39, 0..3)),    // 9 px on the person: a small FP
        (11, "floor", rect(40..48, 0..64)),
    ]);
    let j = summary(&gt, Some(&pred));
    let bottle = &j["per_category"]["bottle"];
    assert_eq!(bottle["recall"], 50.0);
    assert_eq!(bottle["by_size"]["small"]["tp"], 1);
    assert_eq!(bottle["by_size"]["medium"]["fn"], 1);
    assert_eq!(bottle["by_size"]["large"]["tp"], 0);
    assert_eq!(j["per_category"]["person"]["by_size"]["large"]["SQ"], 80.0);
    assert_eq!(j["per_category"]["cup"]["by_size"]["small"]["fp"], 1);
    assert!(j["per_category"]["floor"].get("by_size").is_none());
    let s = &j["things_by_size"];
    assert_eq!(
        (
            s["small"]["tp"].as_u64(),
            s["small"]["fp"].as_u64(),
            s["small"]["fn"].as_u64()
        ),
        (Some(1), Some(1), Some(0))
    );
    assert_eq!(s["small"]["PQ"], 100.0 * (1.0 / 1.5));
    assert_eq!(s["small"]["recall"], 100.0);
    assert_eq!(s["medium"]["recall"], 0.0);
    assert_eq!(s["large"]["recall"], 100.0);
    // The table lists things first, then stuff, and recall by size.
    let table =
        Stage1Summary::from_videos([&stage1_video(&gt, Some(&pred)).unwrap()]).category_table();
    let lines: Vec<&str> = table.lines().collect();
    assert!(lines[1].trim_start().starts_with("bottle"), "{table}");
    assert!(
        lines[1].contains("thing") && lines[1].contains("50.00"),
        "{table}"
    );
    assert!(
        lines[4].trim_start().starts_with("floor") && lines[4].contains("stuff"),
        "{table}"
    );
    assert_eq!(
        lines[5],
        "  thing recall by size: small 100.00 % of 1, medium 0.00 % of 1, large 100.00 % of 1"
    );
}

/// HOTA in the stage-1 summary: one person tracked exactly, but by two
/// ids, each for two of its four frames (DetA 100, AssA 50, HOTA √0.5),
/// and nothing predicted (HOTA 0).
#[test]
fn hota_of_an_identity_switch() {
    let gt = graph(vec![(
        1,
        "person",
        tube(&[(0, 0..4), (1, 0..4), (2, 0..4), (3, 0..4)]),
    )]);
    let pred = graph(vec![
        (7, "person", tube(&[(0, 0..4), (1, 0..4)])),
        (8, "person", tube(&[(2, 0..4), (3, 0..4)])),
    ]);
    let t = &summary(&gt, Some(&pred))["tracks"];
    assert_eq!(
        (t["DetA"].as_f64(), t["LocA"].as_f64()),
        (Some(100.0), Some(100.0))
    );
    assert!((t["AssA"].as_f64().unwrap() - 50.0).abs() < 1e-9, "{t}");
    assert!(
        (t["HOTA"].as_f64().unwrap() - 100.0 * 0.5f64.sqrt()).abs() < 1e-9,
        "{t}"
    );
    assert_eq!(summary(&gt, None)["tracks"]["HOTA"].as_f64(), Some(0.0));
    // A video counted before HOTA existed leaves it out of the summary.
    let mut old = stage1_video(&gt, Some(&pred)).unwrap();
    old.hota = None;
    assert!(Stage1Summary::from_videos([&old]).to_json()["tracks"]
        .get("HOTA")
        .is_none());
}

/// Fragmentations (CLEAR MOT): a person tracked on frames 0 and 3 but not
/// on 1 and 2 is one fragmentation; untracked at the end is none.
#[test]
fn fragmentations_count_resumed_tracks() {
    let gt = graph(vec![
        (
            1,
            "person",
            tube(&[(0, 0..4), (1, 0..4), (2, 0..4), (3, 0..4)]),
        ),
        (2, "bottle", tube(&[(0, 6..9), (1, 6..9), (2, 6..9)])),
    ]);
    let pred = graph(vec![
        (7, "person", tube(&[(0, 0..4), (3, 0..4)])),
        (8, "bottle", tube(&[(0, 6..9)])),
    ]);
    let t = &summary(&gt, Some(&pred))["tracks"];
    assert_eq!(t["fragmentations"], 1, "{t}");
    assert_eq!(t["id_switches"], 0, "{t}");
}
