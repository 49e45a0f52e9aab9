//! `psg4d calibrate`: the threshold table, `--write` into the model folder,
//! and clear errors for a missing split, bad thresholds and a model of
//! other categories.

use crate::common::{psg4d, s};
use std::path::Path;

fn model() -> &'static Path {
    Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../models/hoi_rgbd_160"
    ))
}

fn sim(out: &Path, preset: &str) {
    simulate(out, preset, &["--videos", "2", "--split", "val"]);
}

/// Four-frame 160×120 videos of seed 8 (`extra`: how many, which split).
fn simulate(out: &Path, preset: &str, extra: &[&str]) {
    let mut args = vec![
        "simulate",
        "--preset",
        preset,
        "--frames",
        "4",
        "--size",
        "160x120",
        "--seed",
        "8",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    let (code, _, err) = psg4d(&args);
    assert_eq!(code, 0, "{err}");
}

/// A stage-1 model folder's config and weights copied into `to` (new).
fn copy_model(from: &Path, to: &Path) {
    std::fs::create_dir(to).unwrap();
    for f in ["config.json", "model.safetensors"] {
        std::fs::copy(from.join(f), to.join(f)).unwrap();
    }
}

/// The `config.json` of a model folder.
fn config_of(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap()
}

#[test]
fn calibrate_prints_the_grid_and_writes_the_best_pair() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("hoi");
    sim(&data, "hoi");
    let (code, out, err) = psg4d(&[
        "calibrate",
        "--model",
        s(model()),
        "--data",
        s(&data),
        "--scores",
        "0.5,0.9",
        "--overlaps",
        "0.8",
    ]);
    assert_eq!(code, 0, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(
        lines[0],
        format!("2 videos of split \"val\" of {}:", data.display())
    );
    assert_eq!(
        lines[1],
        "  score overlap upsample      PQ  things   stuff     VPQ    IDF1 thing recall"
    );
    assert_eq!(lines.len(), 4, "{out}");
    // The test model predates the upsampling option: nearest is its own.
    assert!(lines[2].starts_with("   0.50    0.80  nearest "), "{out}");
    assert!(lines[2].contains("current"), "{out}");
    assert!(lines[3].starts_with("   0.90    0.80  nearest "), "{out}");

    // --write stores the best pair; the weights are not touched.
    let copy = d.path().join("model");
    copy_model(model(), &copy);
    // `calibrate --model COPY --data DATA --scores 0.9 --overlaps 0.7 EXTRA…`
    let on_copy = |extra: &[&str]| {
        let mut args = vec![
            "calibrate",
            "--model",
            s(&copy),
            "--data",
            s(&data),
            "--scores",
            "0.9",
            "--overlaps",
            "0.7",
        ];
        args.extend_from_slice(extra);
        psg4d(&args)
    };
    let (code, out, err) = on_copy(&["--write"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.ends_with(&format!(
            "wrote score 0.9 and overlap 0.7 into {} (were 0.5 and 0.8)\n",
            copy.join("config.json").display()
        )),
        "{out}"
    );
    let cfg = config_of(&copy);
    let p = &cfg["train"]["panoptic"];
    assert_eq!(p["upsample"], "nearest");
    assert_eq!(
        (
            p["score"].as_f64().map(|x| x as f32),
            p["overlap"].as_f64().map(|x| x as f32)
        ),
        (Some(0.9), Some(0.7))
    );
    assert_eq!(
        std::fs::read(copy.join("model.safetensors")).unwrap(),
        std::fs::read(model().join("model.safetensors")).unwrap()
    );

    // --upsample tries both ways on the same network outputs, inner to
    // the thresholds; with one setting only, --write stores it.
    let (code, out, err) = on_copy(&["--upsample", "nearest,bilinear"]);
    assert_eq!(code, 0, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 4, "{out}");
    assert!(lines[2].starts_with("   0.90    0.70  nearest "), "{out}");
    assert!(lines[3].starts_with("   0.90    0.70 bilinear "), "{out}");
    let (code, out, err) = on_copy(&["--upsample", "bilinear", "--write"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.ends_with(&format!(
            "wrote mask upsampling bilinear into {} (was nearest)\n",
            copy.join("config.json").display()
        )),
        "{out}"
    );
    let cfg = config_of(&copy);
    assert_eq!(cfg["train"]["panoptic"]["upsample"], "bilinear");
}

/// A point-cloud model's tracker grid: one row per setting, scored on
/// points, and `--write` stores the best setting in the model's config.
#[test]
fn calibrate_scores_a_cloud_models_tracker_settings_and_writes_the_best() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("hoi");
    sim(&data, "hoi");
    let cloud = model().parent().unwrap().join("hoi_cloud_160");
    let copy = d.path().join("model");
    copy_model(&cloud, &copy);
    let on_copy = |extra: &[&str]| {
        let mut args = vec!["calibrate", "--model", s(&copy), "--data", s(&data)];
        args.extend_from_slice(extra);
        psg4d(&args)
    };
    let (code, out, err) = on_copy(&["--reid-window", "0,2", "--reid-cos", "0.6"]);
    assert_eq!(code, 0, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(
        lines[0],
        format!(
            "2 videos of split \"val\" of {} (tracker settings; a point-cloud model, scored on points):",
            data.display()
        )
    );
    assert_eq!(
        lines[1],
        "  window reid cos  speed    HOTA    IDF1  switches      PQ"
    );
    assert_eq!(lines.len(), 4, "{out}");
    assert!(lines[2].starts_with("    0.0s     0.60   20.0 "), "{out}");
    assert!(lines[3].starts_with("    2.0s     0.60   20.0 "), "{out}");
    assert!(lines[3].contains("current"), "{out}");
    // Four-frame videos give re-identification nothing to do: the two tie,
    // and a tie keeps the current setting.
    assert_eq!(
        lines[2].split_whitespace().nth(3),
        lines[3].split_whitespace().nth(3)
    );
    assert!(lines[3].ends_with("best, current"), "{out}");
    // The current setting scores what `calibrate` without a grid prints.
    let (code, plain, err) = on_copy(&[]);
    assert_eq!(code, 0, "{err}");
    let cols: Vec<&str> = lines[3].split_whitespace().collect();
    assert!(
        plain.contains(&format!("  PQ {}  ", cols[6]))
            && plain.contains(&format!("IDF1 {}  ", cols[4])),
        "{plain}\n{out}"
    );
    let (code, out, err) = on_copy(&["--reid-window", "1", "--write"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.ends_with(&format!(
            "wrote re-identification window 1 s, cosine 0.6 and speed 20 m/s into {}\n",
            copy.join("config.json").display()
        )),
        "{out}"
    );
    let cfg = config_of(&copy);
    assert_eq!(cfg["train"]["tracker"]["reid_window"], 1.0);
    assert_eq!(cfg["format"], "psg4d-cloud-run");
    let (code, out, err) = on_copy(&["--reid-window", "1"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.lines().nth(2).unwrap().ends_with("best, current"),
        "{out}"
    );
}

#[test]
fn calibrate_refuses_bad_splits_thresholds_and_categories() {
    let d = tempfile::tempdir().unwrap();
    let hoi = d.path().join("hoi");
    sim(&hoi, "hoi");
    let run = |extra: &[&str], data: &Path| {
        let mut args = vec!["calibrate", "--model", s(model()), "--data", s(data)];
        args.extend_from_slice(extra);
        let (code, _, err) = psg4d(&args);
        assert_eq!(code, 2, "{err}");
        err.trim().to_string()
    };
    assert_eq!(
        run(&["--split", "test"], &hoi),
        format!(
            "error: {}: splits: no videos in split \"test\" (has [\"val\"])",
            hoi.display()
        )
    );
    assert_eq!(
        run(&["--scores", "0,0.5"], &hoi),
        "error: scores: expected thresholds in (0, 1], found 0"
    );
    // Tracker mode checks its lists before any work.
    assert_eq!(
        run(&["--reid-cos", "0.5,2"], &hoi),
        "error: --reid-cos: expected values in [-1, 1], found 2"
    );
    assert_eq!(
        run(&["--max-speed=-1"], &hoi),
        "error: --max-speed: expected values in [0, 100], found -1"
    );
    let gta = d.path().join("gta");
    sim(&gta, "gta");
    assert_eq!(
        run(&[], &gta),
        format!(
            "error: {}: the stage-1 model predicts 20 categories but {} has 31",
            model().display(),
            gta.display()
        )
    );
}

/// The shipped `hoi` pipeline, copied (with its stage 1) so `--write` can
/// change the copy, and without the offsets it ships with, so that τ = 0
/// is the copy's current setting.
fn pipeline_copy(to: &Path) {
    let from = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/hoi"));
    for dir in ["", "seg"] {
        std::fs::create_dir_all(to.join(dir)).unwrap();
        for f in ["config.json", "model.safetensors"] {
            std::fs::copy(from.join(dir).join(f), to.join(dir).join(f)).unwrap();
        }
    }
    let path = to.join("config.json");
    let mut cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let infer = cfg["train"]["infer"].as_object_mut().unwrap();
    assert!(infer.remove("bias").is_some(), "models/hoi ships offsets");
    std::fs::write(&path, serde_json::to_string_pretty(&cfg).unwrap()).unwrap();
}

#[test]
fn calibrate_relation_offsets_on_val_and_writes_the_best() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("hoi");
    // 7 videos: 5 train (the predicate shares), 1 val, 1 test.
    simulate(&data, "hoi", &["--videos", "7", "--scenes", "v2"]);
    let model = d.path().join("model");
    pipeline_copy(&model);
    let json = d.path().join("trials.json");
    let (code, out, err) = psg4d(&[
        "calibrate",
        "--model",
        s(&model),
        "--data",
        s(&data),
        "--rel-tau",
        "0,1",
        "--json",
        s(&json),
        "--write",
    ]);
    assert_eq!(code, 0, "{err}");
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // The shares come from the train split's ground truth.
    let ds = psg4d_data::open_dataset(&data, None).unwrap();
    let predicates = ds.vocabulary().predicates().to_vec();
    let mut counts = vec![0usize; predicates.len()];
    for id in &ds.splits()["train"] {
        for r in ds.scene_graph(id, false).unwrap().relations {
            counts[predicates.iter().position(|p| *p == r.predicate).unwrap()] += 1;
        }
    }
    assert_eq!(t["train_counts"], serde_json::json!(counts));
    assert!(counts.iter().sum::<usize>() > 0);
    let want = psg4d_model::relation::infer::prior_bias(&counts, 1.0);
    let trials = t["trials"].as_array().unwrap();
    assert_eq!(trials[0]["bias"], serde_json::json!([]));
    assert_eq!(trials[1]["bias"], serde_json::json!(want));
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(
        lines[0],
        format!(
            "1 videos of split \"val\" of {} (predicate shares from 5 training videos, {} relations):",
            data.display(),
            counts.iter().sum::<usize>()
        )
    );
    assert_eq!(
        lines[1],
        "    tau    R@20   mR@20    R@50   mR@50 objective"
    );
    assert!(
        lines[2].starts_with("   0.00 ") && lines[2].contains("current"),
        "{out}"
    );
    assert!(lines[3].starts_with("   1.00 "), "{out}");
    // The best by the mean of R@20 and mR@20, the smaller tau on a tie.
    let obj = |i: usize| trials[i]["objective"].as_f64().unwrap();
    let best = if obj(1) > obj(0) { 1 } else { 0 };
    assert_eq!(t["best_tau"].as_f64(), Some(best as f64));
    let cfg = config_of(&model);
    if best == 1 {
        assert!(out.contains("wrote the offsets of tau 1 into"), "{out}");
        assert_eq!(cfg["train"]["infer"]["bias"], serde_json::json!(want));
        // The written offsets load, and infer runs with them.
        let video = data.join(ds.splits()["test"][0].as_str());
        let (code, _, err) = psg4d(&[
            "infer",
            "--model",
            s(&model),
            "--video",
            s(&video),
            "--out",
            s(&d.path().join("g.json")),
        ]);
        assert_eq!(code, 0, "{err}");
    } else {
        assert!(out.contains("the current offsets are the best"), "{out}");
        assert!(cfg["train"]["infer"].get("bias").is_none());
    }
}

#[test]
fn calibrate_relation_mode_refuses_bad_input() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("hoi");
    sim(&data, "hoi");
    // `calibrate --model MODEL --data DATA EXTRA…`: its error.
    let run = |model: &Path, extra: &[&str]| {
        let mut args = vec!["calibrate", "--model", s(model), "--data", s(&data)];
        args.extend_from_slice(extra);
        let (code, _, err) = psg4d(&args);
        assert_eq!(code, 2, "{err}");
        err.trim().to_string()
    };
    let rel = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/hoi"));
    assert_eq!(
        run(model(), &["--rel-tau", "0.5"]),
        format!(
            "error: {}: --rel-tau: expected a relation model folder (config.json with \"format\": \"psg4d-rel-run\"), found a stage-1 model",
            model().display()
        )
    );
    assert_eq!(
        run(rel, &[]),
        format!(
            "error: {}: a relation model: calibrate stage 1 with --model {}, or the relation model's predicate offsets with --rel-tau (for example --rel-tau 0,0.25,0.5,0.75,1)",
            rel.display(),
            rel.join("seg").display()
        )
    );
    assert_eq!(
        run(rel, &["--rel-tau", "0,6"]),
        "error: --rel-tau: expected values in [0, 5], found 6"
    );
    // One mode at a time: relation offsets or the tracker, never both.
    let both = run(rel, &["--rel-tau", "0.5", "--reid-window", "2"]);
    assert!(
        both.starts_with(
            "error: the argument '--rel-tau <REL_TAU>' cannot be used with '--reid-window <REID_WINDOW>'"
        ),
        "{both}"
    );
    // Offsets of the wrong length are refused when the model loads.
    let bad = d.path().join("bad");
    pipeline_copy(&bad);
    let path = bad.join("config.json");
    let mut cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    cfg["train"]["infer"]["bias"] = serde_json::json!([0.5, 0.0, 1.0]);
    std::fs::write(&path, serde_json::to_string(&cfg).unwrap()).unwrap();
    assert_eq!(
        run(&bad, &["--rel-tau", "0.5"]),
        format!(
            "error: {}: train.infer.bias: expected 15 per-predicate offsets (one per predicate), got 3",
            path.display()
        )
    );
    // This dataset has a val split only: no training relations to count.
    assert_eq!(
        run(rel, &["--rel-tau", "0.5"]),
        format!(
            "error: {}: splits: no \"train\" split to count the predicates on (has [\"val\"])",
            data.display()
        )
    );
}
