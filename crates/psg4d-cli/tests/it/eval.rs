//! `psg4d eval` end to end: a perfect prediction, shards that merge exactly,
//! missing and unknown videos reported.

use crate::common::{psg4d, s};
use psg4d_data::fixtures;

#[test]
fn perfect_predictions_shards_and_merge() {
    let d = tempfile::tempdir().unwrap();
    let gta = d.path().join("gta");
    psg4d_data::fixtures::write_gta(&gta).unwrap();
    let native = d.path().join("native");
    assert_eq!(
        psg4d(&["convert", "--from", "gta", s(&gta), "--out", s(&native)]).0,
        0
    );
    // Predictions: the ground truth with scores, one file per video, plus a stray video.
    let pred = d.path().join("pred");
    std::fs::create_dir_all(&pred).unwrap();
    for vid in psg4d_data::fixtures::GTA_VIDEOS {
        let text = std::fs::read_to_string(native.join(vid).join("scene_graph.json")).unwrap();
        let mut g: serde_json::Value = serde_json::from_str(&text).unwrap();
        for (i, r) in g["relations"]
            .as_array_mut()
            .unwrap()
            .iter_mut()
            .enumerate()
        {
            r["score"] = (0.9 - 0.1 * i as f64).into();
        }
        std::fs::write(
            pred.join(format!("{vid}.json")),
            serde_json::to_string(&g).unwrap(),
        )
        .unwrap();
    }
    let mut stray: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(pred.join("ah_3b_mcs_5.json")).unwrap())
            .unwrap();
    stray["video_id"] = "zz_stray".into();
    std::fs::write(
        pred.join("zz_stray.json"),
        serde_json::to_string(&stray).unwrap(),
    )
    .unwrap();

    for gt in [&gta, &native] {
        let json = d.path().join("r.json");
        let (code, out, err) = psg4d(&[
            "eval",
            "--gt",
            s(gt),
            "--pred",
            s(&pred),
            "--json",
            s(&json),
        ]);
        assert_eq!(code, 0, "{err}");
        assert!(
            out.starts_with("protocol: psg4d   videos: 2   ground-truth relations: 6\n"),
            "{out}"
        );
        assert!(
            out.contains("    20        100.00        100.00        100.00        100.00\n"),
            "{out}"
        );
        assert!(out.contains("warning: prediction for video zz_stray, which is not in the ground truth (ignored)"), "{out}");
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(v["protocol"], "psg4d");
        assert_eq!(v["k"], serde_json::json!([20, 50, 100]));
        assert_eq!(v["recall"]["50"]["mR_strict"], 100.0);
        assert_eq!(v["per_predicate"]["20"]["holding"]["gt"], 2);
        assert_eq!(v["ground_truth_relations"], 6);
        assert_eq!(v["videos"], 2);
        // Copied tubes: every stage-1 figure is perfect.
        assert!(
            out.contains("  all          100.00   100.00   100.00   100.00   100.00   100.00\n"),
            "{out}"
        );
        assert_eq!(v["stage1"]["pq"]["things"]["PQ"], 100.0);
        assert_eq!(v["stage1"]["vpq"]["stuff"]["PQ"], 100.0);
        assert_eq!(v["stage1"]["tracks"]["IDF1"], 100.0);
        assert_eq!(v["stage1"]["tracks"]["id_switches"], 0);
    }

    // Remove one prediction: that video scores zero and is reported.
    std::fs::remove_file(pred.join("bh_1a_tst_2.json")).unwrap();
    let single = d.path().join("single.json");
    let (code, out, _) = psg4d(&[
        "eval",
        "--gt",
        s(&native),
        "--pred",
        s(&pred),
        "--protocol",
        "pvsg",
        "--k",
        "1,3",
        "--json",
        s(&single),
    ]);
    assert_eq!(code, 0);
    assert!(
        out.contains("warning: no prediction for ground-truth video bh_1a_tst_2 (scored zero)"),
        "{out}"
    );
    let one: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&single).unwrap()).unwrap();
    assert_eq!(one["recall"]["3"]["R"], 50.0);

    // The PSG4D repository's metric.py: K defaults to 10, 20, 50; the
    // present video's AP is 100, the missing one's 0.
    let vid = d.path().join("vidvrd.json");
    let (code, out, err) = psg4d(&[
        "eval",
        "--gt",
        s(&native),
        "--pred",
        s(&pred),
        "--protocol",
        "vidvrd",
        "--json",
        s(&vid),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.starts_with("protocol: vidvrd   videos: 2   ground-truth relations: 6\nmAP 50.00 (mean of per-video VOC AP over 2 videos with ground truth"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&vid).unwrap()).unwrap();
    assert_eq!(v["k"], serde_json::json!([10, 20, 50]));
    assert_eq!(v["recall"]["10"]["R"], 50.0);
    assert_eq!(v["vidvrd"]["mAP"], 50.0);
    assert_eq!(v["vidvrd"]["hits"]["10"], 3);

    let mut parts = Vec::new();
    for i in 0..2 {
        let part = d.path().join(format!("part{i}.json"));
        let shard = format!("{i}/2");
        let (code, out, err) = psg4d(&[
            "eval",
            "--gt",
            s(&native),
            "--pred",
            s(&pred),
            "--protocol",
            "pvsg",
            "--k",
            "1,3",
            "--shard",
            &shard,
            "--partial",
            s(&part),
        ]);
        assert_eq!(code, 0, "{err}");
        assert!(
            out.starts_with(&format!("shard {i}/2: 1 videos, 3 ground-truth relations")),
            "{out}"
        );
        parts.push(part);
    }
    let merged = d.path().join("merged.json");
    let (code, _, err) = psg4d(&[
        "eval",
        "merge",
        s(&parts[1]),
        s(&parts[0]),
        "--json",
        s(&merged),
    ]);
    assert_eq!(code, 0, "{err}");
    let two: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&merged).unwrap()).unwrap();
    assert_eq!(one["recall"], two["recall"]);
    assert_eq!(one["per_predicate"], two["per_predicate"]);
    assert_eq!(one["missing_predictions"], two["missing_predictions"]);
    assert_eq!(one["unknown_predictions"], two["unknown_predictions"]);
    assert_eq!(one["stage1"], two["stage1"]);
    // The missing video's entities are all false negatives.
    assert!(one["stage1"]["pq"]["all"]["PQ"].as_f64().unwrap() < 100.0);
    let (code, _, err) = psg4d(&["eval", "merge", s(&parts[0]), s(&parts[0])]);
    assert_eq!(code, 2);
    assert_eq!(
        err,
        "error: video ah_3b_mcs_5 appears in more than one partial result\n"
    );
}

#[test]
fn bad_eval_inputs() {
    let d = tempfile::tempdir().unwrap();
    let gta = d.path().join("gta");
    psg4d_data::fixtures::write_gta(&gta).unwrap();
    let pred = d.path().join("p.json");
    std::fs::write(&pred, r#"{"format":"psg4d-scene-graph","version":1,"video_id":"ah_3b_mcs_5","num_frames":5,"height":8,"width":12,"modality":"rgbd","vocabulary":{"thing":["person"],"stuff":[],"predicates":["holding"]},"entities":[],"relations":[{"subject":1,"object":2,"predicate":"holding","score":NaN,"spans":[[0,1]]}]}"#).unwrap();
    let (code, _, err) = psg4d(&["eval", "--gt", s(&gta), "--pred", s(&pred)]);
    assert_eq!(code, 2);
    assert!(err.contains("(the file holds NaN or Infinity, which JSON cannot represent: scores must be finite numbers)"), "{err}");
    std::fs::write(
        &pred,
        std::fs::read_to_string(&pred)
            .unwrap()
            .replace("NaN", "0.5"),
    )
    .unwrap();
    let (code, _, err) = psg4d(&["eval", "--gt", s(&gta), "--pred", s(&pred)]);
    assert_eq!(code, 2);
    assert_eq!(err, "error: video ah_3b_mcs_5: invalid prediction: $.relations[0].subject: no entity has id 1; $.relations[0].object: no entity has id 2\n");
    let (code, _, err) = psg4d(&[
        "eval",
        "--gt",
        s(&gta),
        "--pred",
        s(&pred),
        "--shard",
        "2/2",
        "--partial",
        "x",
    ]);
    assert_eq!(
        (code, err.as_str()),
        (2, "error: --shard \"2/2\": expected 0 <= i < n\n")
    );
}

#[test]
fn lenient_ground_truth_in_eval() {
    let d = tempfile::tempdir().unwrap();
    let src = d.path().join("HOI");
    fixtures::write_hoi_official(&src).unwrap();
    // The predicate list leaves out "next to": strict reading stops.
    let ann = src.join("psg4d_hoi.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&ann).unwrap()).unwrap();
    v["relations"] = serde_json::json!(["picking up", "holding", "on"]);
    std::fs::write(&ann, serde_json::to_string(&v).unwrap()).unwrap();
    let native = d.path().join("native");
    let (code, _, err) = psg4d(&["convert", "--from", "hoi", s(&src), "--out", s(&native)]);
    assert_eq!(code, 2);
    let strict = format!(
        "error: {}: data[0] (video {}): 1 problem(s) (paths in the scene-graph form):\n  $.relations[3].predicate: \"next to\" is not in the vocabulary's predicates\n",
        ann.display(),
        fixtures::HOI_VIDEOS[0]
    );
    assert_eq!(err, strict);
    let (code, out, err) = psg4d(&[
        "convert",
        "--from",
        "hoi",
        s(&src),
        "--out",
        s(&native),
        "--lenient",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("  2 relations with a predicate outside the vocabulary\n"),
        "{out}"
    );
    // The converted dataset keeps what was skipped.
    let ds: serde_json::Value =
        serde_json::from_slice(&std::fs::read(native.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(
        ds["skipped"][0],
        format!(
            "{}: data[0].relations[3]: predicate \"next to\" is not in the vocabulary; relation skipped",
            ann.display()
        )
    );
    // Its graphs as predictions, scored against the lenient ground truth.
    let (code, out, err) = psg4d(&["eval", "--gt", s(&src), "--pred", s(&native), "--lenient"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.starts_with("--lenient skipped 2 defect(s); strict reading would have stopped at the first\n  2 relations with a predicate outside the vocabulary\n"),
        "{out}"
    );
    assert!(
        out.contains("protocol: psg4d   videos: 2   ground-truth relations: 6\n"),
        "{out}"
    );
    let (code, _, err) = psg4d(&["eval", "--gt", s(&src), "--pred", s(&native)]);
    assert_eq!(code, 2, "{err}");
    assert_eq!(err, strict);
}
