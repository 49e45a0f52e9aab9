//! `psg4d simulate` end to end: byte-identical reruns in every layout,
//! outputs the readers accept, resuming, the robot-demo scene, bad options.

use crate::common::{psg4d, s, tree};
use std::collections::BTreeMap;
use std::path::Path;

fn simulate(args: &[&str], out: &Path) -> (i32, String, String) {
    let mut a = vec!["simulate"];
    a.extend_from_slice(args);
    a.extend_from_slice(&["--out", s(out)]);
    psg4d(&a)
}

#[test]
fn same_options_same_bytes_in_every_layout() {
    let d = tempfile::tempdir().unwrap();
    for (preset, layout, videos, frames) in [
        ("hoi", "native", "4", "48"),
        ("gta", "native", "4", "48"),
        ("hoi", "gta", "2", "12"),
        ("hoi", "hoi", "2", "12"),
        ("gta", "gta", "2", "12"),
        ("gta", "hoi", "2", "12"),
    ] {
        let opts = [
            "--preset", preset, "--videos", videos, "--frames", frames, "--size", "160x120",
            "--seed", "1", "--layout", layout,
        ];
        let (a, b) = (
            d.path().join(format!("{preset}-{layout}-a")),
            d.path().join(format!("{preset}-{layout}-b")),
        );
        let (code, out, err) = simulate(&opts, &a);
        assert_eq!(code, 0, "{err}");
        assert!(
            out.starts_with(&format!("simulated {videos} videos (0 already finished)")),
            "{out}"
        );
        assert_eq!(simulate(&opts, &b).0, 0);
        let (ta, tb) = (tree(&a), tree(&b));
        assert!(ta.len() > 10);
        assert_eq!(
            ta.keys().collect::<Vec<_>>(),
            tb.keys().collect::<Vec<_>>(),
            "{preset} {layout}"
        );
        for (k, v) in &ta {
            assert!(tb[k] == *v, "{preset} {layout}: {k} differs between runs");
        }
        let (code, out, err) = psg4d(&["validate", s(&a)]);
        assert_eq!(code, 0, "{preset} {layout}: {out}{err}");
        assert!(out.ends_with(": valid\n"), "{out}");
        let (code, out, _) = psg4d(&["info", s(&a)]);
        assert_eq!(code, 0);
        assert!(
            out.contains(&format!(
                "videos: {videos}   frames: {}",
                videos.parse::<u32>().unwrap() * frames.parse::<u32>().unwrap()
            )),
            "{out}"
        );
    }
    // Another seed, other bytes; the split is by video (70/15/15 of 4 videos: 2/1/1).
    let c = d.path().join("seed2");
    assert_eq!(
        simulate(
            &[
                "--preset", "hoi", "--videos", "2", "--frames", "12", "--size", "160x120",
                "--seed", "2", "--layout", "hoi"
            ],
            &c
        )
        .0,
        0
    );
    assert_ne!(tree(&c), tree(&d.path().join("hoi-hoi-a")));
    let ds: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path().join("hoi-native-a/dataset.json")).unwrap())
            .unwrap();
    assert_eq!(
        ds["splits"]["train"],
        serde_json::json!(["hoi_train_0000", "hoi_train_0001"])
    );
    assert_eq!(ds["splits"]["val"], serde_json::json!(["hoi_val_0000"]));
    assert_eq!(ds["splits"]["test"], serde_json::json!(["hoi_test_0000"]));
}

#[test]
fn resumes_finished_videos_and_refuses_other_options() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("sim");
    let opts = [
        "--preset", "gta", "--videos", "3", "--frames", "10", "--size", "96x64", "--seed", "5",
        "--split", "val",
    ];
    assert_eq!(simulate(&opts, &out).0, 0);
    let before = tree(&out);
    std::fs::remove_file(out.join("gta_val_0001/scene_graph.json")).unwrap();
    std::fs::remove_file(out.join("gta_val_0001/rgb/000004.png")).unwrap();
    let (code, text, _) = simulate(&opts, &out);
    assert_eq!(code, 0);
    assert!(
        text.starts_with("simulated 1 videos (2 already finished)"),
        "{text}"
    );
    assert!(
        tree(&out) == before,
        "a resumed run must rebuild exactly the same tree"
    );
    let (code, _, err) = simulate(
        &[
            "--preset", "gta", "--videos", "3", "--frames", "11", "--size", "96x64", "--seed", "5",
            "--split", "val",
        ],
        &out,
    );
    assert_eq!(code, 2);
    assert_eq!(
        err,
        format!("error: {}: holds a simulation with different options; resume with the same options or choose another --out\n", out.join("simulate.json").display())
    );
    let run: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("simulate.json")).unwrap()).unwrap();
    assert_eq!(run["config"]["frames"], 10);
    assert_eq!(run["metrics"]["videos"], 3);
    assert_eq!(run["metrics"]["frames"], 30);
    // The default generator is v2, and the run file says so.
    assert_eq!(run["config"]["scenes"], "v2");
}

#[test]
fn v2_is_the_default_and_a_run_file_without_scenes_resumes_as_v1() {
    let d = tempfile::tempdir().unwrap();
    let opts = [
        "--preset", "hoi", "--videos", "2", "--frames", "3", "--size", "64x48", "--seed", "4",
    ];
    let with = |extra: &[&str], name: &str| {
        let out = d.path().join(name);
        let mut a = opts.to_vec();
        a.extend_from_slice(extra);
        let (code, _, err) = simulate(&a, &out);
        assert_eq!(code, 0, "{err}");
        out
    };
    let (plain, v2, v1) = (
        with(&[], "plain"),
        with(&["--scenes", "v2"], "v2"),
        with(&["--scenes", "v1"], "v1"),
    );
    assert!(tree(&plain) == tree(&v2), "no --scenes is --scenes v2");
    assert!(tree(&plain) != tree(&v1));
    // v1's run file has no "scenes" (as before v2 existed): resuming it
    // without --scenes is another generator's run, and is refused; with
    // --scenes v1 it resumes.
    let run = std::fs::read_to_string(v1.join("simulate.json")).unwrap();
    assert!(!run.contains("scenes"), "{run}");
    let (code, _, err) = simulate(&opts, &v1);
    assert_eq!(code, 2);
    assert!(
        err.contains("holds a simulation with different options"),
        "{err}"
    );
    let mut a = opts.to_vec();
    a.extend_from_slice(&["--scenes", "v1"]);
    let (code, text, err) = simulate(&a, &v1);
    assert_eq!(code, 0, "{err}");
    assert!(
        text.starts_with("simulated 0 videos (2 already finished)"),
        "{text}"
    );
}

#[test]
fn robot_demo_scene_drinks_drops_and_walks_away() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("demo");
    let (code, _, err) = simulate(
        &[
            "--preset",
            "gta",
            "--scene",
            "drink-drop",
            "--videos",
            "1",
            "--frames",
            "60",
            "--size",
            "160x120",
            "--split",
            "test",
        ],
        &out,
    );
    assert_eq!(code, 0, "{err}");
    let g: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("gta_test_0000/scene_graph.json")).unwrap())
            .unwrap();
    let cat: BTreeMap<u64, String> = g["entities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["id"].as_u64().unwrap(),
                e["category"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let rels: Vec<(String, String, String, u64)> = g["relations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                cat[&r["subject"].as_u64().unwrap()].clone(),
                r["predicate"].as_str().unwrap().to_string(),
                cat[&r["object"].as_u64().unwrap()].clone(),
                r["spans"][0][0].as_u64().unwrap(),
            )
        })
        .collect();
    let first = |s: &str, p: &str, o: &str| {
        rels.iter()
            .find(|r| r.0 == s && r.1 == p && r.2 == o)
            .map(|r| r.3)
    };
    let drink = first("person", "drinking from", "bottle").expect("drinking from");
    let drop = first("person", "dropping", "bottle").expect("dropping");
    let away = first("person", "walking away from", "bottle").expect("walking away from");
    assert!(drink < drop && drop < away, "{rels:?}");
    assert!(first("bottle", "on", "floor").is_some(), "{rels:?}");
    assert!(first("person", "holding", "bottle").is_some_and(|t| t <= drink));
}

/// `--shutter` blurs the written colour and nothing else: the depth and
/// the scene graph are byte for byte those of the sharp run, and the run
/// file records the shutter (so a resume with another one is refused).
#[test]
fn the_shutter_changes_the_colour_frames_only() {
    let d = tempfile::tempdir().unwrap();
    let opts = [
        "--preset", "hoi", "--videos", "1", "--frames", "6", "--size", "64x48", "--seed", "3",
        "--split", "train", "--sensor", "stereo",
    ];
    let (sharp, blurred) = (d.path().join("sharp"), d.path().join("blurred"));
    assert_eq!(simulate(&opts, &sharp).0, 0);
    let mut with = opts.to_vec();
    with.extend_from_slice(&["--shutter", "0.03"]);
    assert_eq!(simulate(&with, &blurred).0, 0);
    let (a, b) = (tree(&sharp), tree(&blurred));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    let differ: Vec<&String> = a.keys().filter(|k| a[*k] != b[*k]).collect();
    assert!(differ.contains(&&"simulate.json".to_string()), "{differ:?}");
    let frames: Vec<&&String> = differ.iter().filter(|k| k.contains("/rgb/")).collect();
    assert_eq!(frames.len(), 6, "every colour frame blurs: {differ:?}");
    assert_eq!(
        differ.len(),
        7,
        "only the colour frames and the run file: {differ:?}"
    );
    let run: serde_json::Value =
        serde_json::from_slice(&std::fs::read(blurred.join("simulate.json")).unwrap()).unwrap();
    assert_eq!(run["config"]["sensor"]["colour"]["shutter"], 0.03);
    let (code, _, err) = simulate(&opts, &blurred);
    assert_eq!(code, 2);
    assert!(
        err.contains("holds a simulation with different options"),
        "{err}"
    );
}

/// `--sensor ideal,mixed` keeps exact depth in some videos: their depth
/// is byte for byte that of an `--sensor ideal` run, the others' is not,
/// and the run file lists the mix with `null` for exact depth.
#[test]
fn a_sensor_mix_with_ideal_writes_exact_depth_for_some_videos() {
    let d = tempfile::tempdir().unwrap();
    let opts = [
        "--preset", "hoi", "--videos", "8", "--frames", "2", "--size", "32x24", "--seed", "3",
        "--split", "train",
    ];
    let (exact, mix) = (d.path().join("exact"), d.path().join("mix"));
    let mut a = opts.to_vec();
    a.extend_from_slice(&["--sensor", "ideal"]);
    assert_eq!(simulate(&a, &exact).0, 0);
    let mut b = opts.to_vec();
    b.extend_from_slice(&["--sensor", "ideal,mixed"]);
    let (code, said, _) = simulate(&b, &mix);
    assert_eq!(code, 0);
    let (ta, tb) = (tree(&exact), tree(&mix));
    let depth: Vec<&String> = ta.keys().filter(|k| k.contains("/depth/")).collect();
    assert_eq!(depth.len(), 16, "{:?}", ta.keys().collect::<Vec<_>>());
    let same = depth.iter().filter(|k| ta[**k] == tb[**k]).count();
    assert!(
        (2..=14).contains(&same) && same % 2 == 0,
        "{same} of 16 depth frames exact"
    );
    // It says how many videos got each model.
    let line = said
        .lines()
        .find(|l| l.starts_with("sensors per video: "))
        .unwrap_or_else(|| panic!("{said}"));
    assert!(
        line.starts_with(&format!(
            "sensors per video: train 8: ideal {}, structured-light ",
            same / 2
        )),
        "{line}"
    );
    let counts: usize = line
        .split(", ")
        .map(|p| p.rsplit(' ').next().unwrap().parse::<usize>().unwrap())
        .sum();
    assert_eq!(counts, 8, "{line}");
    let run: serde_json::Value =
        serde_json::from_slice(&std::fs::read(mix.join("simulate.json")).unwrap()).unwrap();
    let sensors = run["config"]["sensors"].as_array().unwrap();
    assert_eq!(sensors.len(), 4);
    assert!(sensors[0].is_null());
    assert_eq!(sensors[2]["max_range"], 10.0);
}

#[test]
fn bad_options_stop_before_any_work() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("x");
    let cases: [(&[&str], &str); 10] = [
        (
            &["--preset", "hoi", "--size", "0x120"],
            "error: --size: expected WxH between 16x16 and 4096x4096, got 0x120\n",
        ),
        (
            &["--preset", "hoi", "--size", "big"],
            "error: --size: expected WIDTHxHEIGHT such as 320x240, got \"big\"\n",
        ),
        (
            &["--preset", "hoi", "--frames", "0"],
            "error: --frames: expected at least 2 frames, got 0\n",
        ),
        (
            &["--preset", "hoi", "--videos", "0"],
            "error: --videos: expected at least 1 video\n",
        ),
        (
            &["--preset", "hoi", "--fps=-5"],
            "error: --fps: expected a frame rate in (0, 240], got -5\n",
        ),
        (
            &["--preset", "hoi", "--fps=NaN"],
            "error: --fps: expected a frame rate in (0, 240], got NaN\n",
        ),
        (
            &["--preset", "hoi", "--scene", "drink-drop"],
            "error: --scene drink-drop: needs --preset gta\n",
        ),
        (
            &["--preset", "hoi", "--shutter", "0.02"],
            "error: --shutter: needs a --sensor with a colour camera (structured-light, stereo, tof or mixed); no --sensor has none\n",
        ),
        (
            &["--preset", "hoi", "--sensor", "ideal", "--shutter", "0.02"],
            "error: --shutter: needs a --sensor with a colour camera (structured-light, stereo, tof or mixed); --sensor ideal has none\n",
        ),
        (
            &["--preset", "hoi", "--sensor", "mixed", "--shutter", "0.1"],
            "error: --shutter: expected 0 to one frame interval (1/15 s), got 0.1 s\n",
        ),
    ];
    for (args, want) in cases {
        let (code, _, err) = simulate(args, &out);
        assert_eq!(code, 2, "{args:?}");
        assert_eq!(err, want, "{args:?}");
        assert!(!out.exists(), "{args:?} must not create the output");
    }
    let (code, _, err) = simulate(&["--preset", "city"], &out);
    assert_eq!(code, 2);
    assert!(
        err.contains("invalid value 'city' for '--preset <PRESET>'"),
        "{err}"
    );
    let (code, _, err) = simulate(&["--preset", "hoi", "--sensor", "ideal,lidar"], &out);
    assert_eq!(code, 2);
    assert!(
        err.contains("invalid value 'ideal,lidar' for '--sensor <KIND[,KIND…]>': expected ideal, structured-light, stereo, tof, mixed or a comma-separated list of them, got \"lidar\""),
        "{err}"
    );
    assert!(!out.exists());
}
