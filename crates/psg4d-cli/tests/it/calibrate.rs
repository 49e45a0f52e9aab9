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
    let (code, _, err) = psg4d(&[
        "simulate",
        "--preset",
        preset,
        "--videos",
        "2",
        "--frames",
        "4",
        "--size",
        "160x120",
        "--seed",
        "8",
        "--split",
        "val",
        "--out",
        s(out),
    ]);
    assert_eq!(code, 0, "{err}");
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
        "  score overlap      PQ  things   stuff     VPQ    IDF1 thing recall"
    );
    assert_eq!(lines.len(), 4, "{out}");
    assert!(lines[2].starts_with("   0.50    0.80 "), "{out}");
    assert!(lines[2].contains("current"), "{out}");
    assert!(lines[3].starts_with("   0.90    0.80 "), "{out}");

    // --write stores the best pair; the weights are not touched.
    let copy = d.path().join("model");
    std::fs::create_dir(&copy).unwrap();
    for f in ["config.json", "model.safetensors"] {
        std::fs::copy(model().join(f), copy.join(f)).unwrap();
    }
    let (code, out, err) = psg4d(&[
        "calibrate",
        "--model",
        s(&copy),
        "--data",
        s(&data),
        "--scores",
        "0.9",
        "--overlaps",
        "0.7",
        "--write",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.ends_with(&format!(
            "wrote score 0.9 and overlap 0.7 into {} (were 0.5 and 0.8)\n",
            copy.join("config.json").display()
        )),
        "{out}"
    );
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(copy.join("config.json")).unwrap()).unwrap();
    let p = &cfg["train"]["panoptic"];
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
