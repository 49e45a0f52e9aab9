//! `psg4d agent` on the simulated robot-demo scene: the offline planner
//! picks up the dropped bottle; actions go to stdout, a file or a socket.

use crate::common::{psg4d, s};

fn lines(text: &str) -> Vec<serde_json::Value> {
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn the_robot_demo_scene_ends_with_picking_up_the_bottle() {
    let d = tempfile::tempdir().unwrap();
    let sim = d.path().join("robot");
    let (code, _, err) = psg4d(&[
        "simulate",
        "--preset",
        "gta",
        "--scene",
        "drink-drop",
        "--videos",
        "1",
        "--frames",
        "150",
        "--size",
        "160x120",
        "--split",
        "test",
        "--out",
        s(&sim),
    ]);
    assert_eq!(code, 0, "{err}");
    let video = sim.join("gta_test_0000");
    let (code, out, err) = psg4d(&["agent", "--graph", s(&video), "--window", "5s"]);
    assert_eq!(code, 0, "{err}");
    let acts = lines(&out);
    assert_eq!(acts.len(), 2, "{out}");
    assert_eq!(acts[0]["action"], "do_nothing");
    assert_eq!(acts[1]["action"], "pick_up_litter");
    assert_eq!(acts[1]["source"], "planner");
    assert_eq!(acts[1]["note"], "rule: litter on the floor");
    let target = acts[1]["target"].as_str().unwrap();
    assert!(target.starts_with("bottle-"), "{target}");
    // The action carries the relations its rule matched: someone dropping
    // the bottle, then the bottle on the floor, inside the window.
    let ev = acts[1]["evidence"].as_array().unwrap();
    assert_eq!(ev.len(), 2, "{ev:?}");
    let rel = |k: usize| ev[k]["relation"].as_str().unwrap().to_string();
    assert!(rel(0).ends_with(&format!(" dropping {target}")), "{ev:?}");
    assert!(rel(1).starts_with(&format!("{target} on ")), "{ev:?}");
    for e in ev {
        let (a, b) = (e["start_s"].as_f64().unwrap(), e["end_s"].as_f64().unwrap());
        assert!((5.0..=10.0).contains(&a) && a < b && b <= 10.0, "{e}");
    }
    assert!(
        acts[0].get("evidence").is_none(),
        "no rule fired, no evidence"
    );
    assert!(
        acts[1]["position"][0].as_f64().unwrap() > 1.0,
        "the bottle is ahead of the camera"
    );
    assert!(
        err.starts_with("In the past 5s, what I captured is: <from 0.0s to "),
        "{err}"
    );
    assert!(err.contains(&format!(" dropping {target}>")), "{err}");
    assert!(
        err.ends_with("2 windows, 0 actions chosen by the model, 2 by the offline planner\n"),
        "{err}"
    );

    // To a file (appended) and to a Unix socket.
    let file = d.path().join("actions.jsonl");
    assert_eq!(
        psg4d(&[
            "agent",
            "--graph",
            s(&video),
            "--window",
            "5s",
            "--emit",
            s(&file),
            "--transcript",
            s(&d.path().join("t.jsonl"))
        ])
        .0,
        0
    );
    assert_eq!(lines(&std::fs::read_to_string(&file).unwrap()), acts);
    let transcript = lines(&std::fs::read_to_string(d.path().join("t.jsonl")).unwrap());
    assert_eq!(transcript.len(), 2);
    assert_eq!(transcript[1]["step"], "emit");
    let sock = d.path().join("robot.sock");
    let listener = std::os::unix::net::UnixListener::bind(&sock).unwrap();
    let reader = std::thread::spawn(move || {
        use std::io::Read;
        let (mut c, _) = listener.accept().unwrap();
        let mut text = String::new();
        c.read_to_string(&mut text).unwrap();
        text
    });
    let emit = format!("unix:{}", sock.display());
    assert_eq!(
        psg4d(&[
            "agent",
            "--graph",
            s(&video),
            "--window",
            "5s",
            "--emit",
            &emit
        ])
        .0,
        0
    );
    assert_eq!(lines(&reader.join().unwrap()), acts);
}

#[test]
fn bad_agent_options() {
    let d = tempfile::tempdir().unwrap();
    let g = d.path().join("g.json");
    let sim = d.path().join("robot");
    assert_eq!(
        psg4d(&[
            "simulate",
            "--preset",
            "gta",
            "--scene",
            "drink-drop",
            "--videos",
            "1",
            "--frames",
            "20",
            "--size",
            "64x48",
            "--split",
            "test",
            "--out",
            s(&sim)
        ])
        .0,
        0
    );
    std::fs::copy(sim.join("gta_test_0000/scene_graph.json"), &g).unwrap();
    let run = |extra: &[&str]| {
        let mut a = vec!["agent", "--graph", s(&g)];
        a.extend_from_slice(extra);
        psg4d(&a)
    };
    assert_eq!(
        run(&["--window", "soon"]).2,
        "error: --window: expected a positive duration such as 30s, got \"soon\"\n"
    );
    std::env::remove_var("PSG4D_LLM_URL");
    assert_eq!(
        run(&["--planner", "llm"]).2,
        "error: --planner llm needs --llm-url URL or PSG4D_LLM_URL\n"
    );
    let bad = d.path().join("actions.json");
    std::fs::write(
        &bad,
        r#"{"format":"psg4d-actions","version":1,"actions":[]}"#,
    )
    .unwrap();
    assert_eq!(
        run(&["--actions", s(&bad)]).2,
        format!(
            "error: {}: actions: expected at least one action\n",
            bad.display()
        )
    );
    // Unreachable server: every window falls back to the planner, and says why.
    let (code, out, _) = run(&[
        "--planner",
        "llm",
        "--llm-url",
        "http://127.0.0.1:9/v1",
        "--retries",
        "0",
        "--timeout",
        "2",
    ]);
    assert_eq!(code, 0);
    for a in lines(&out) {
        assert_eq!(a["source"], "planner");
        assert!(
            a["note"]
                .as_str()
                .unwrap()
                .starts_with("model unavailable (cannot reach the model server"),
            "{a}"
        );
    }
}

#[test]
fn the_demo_prints_the_scene_graph_and_writes_a_gif() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("demo");
    let (code, text, err) = psg4d(&["demo", "--out", s(&out)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        text.contains("2. running the shipped PSG4DFormer"),
        "{text}"
    );
    // The shipped model finds the person and what it stands on, and the
    // demo marks that relation as matching the ground truth.
    assert!(
        text.lines().any(|l| l.trim_start().starts_with("✓ frames")
            && l.contains(": person-4 standing on floor-3 ")),
        "{text}"
    );
    // From the predicted graph alone, the robot sees the dropped bottle
    // on the floor in the second window and picks it up.
    assert!(
        text.contains("[0-5 s] In the past 5s")
            && text.contains("-> action: do_nothing (planner)\n"),
        "{text}"
    );
    assert!(
        text.contains("-> action: pick_up_litter bottle-2 (planner, rule: litter on the floor)"),
        "{text}"
    );
    // The bottle keeps one track through the drop. The model does not
    // predict the drop itself: the consistency rules deduce it from the
    // holding that ends and the bottle on the floor that follows, on the
    // frames of the true drop (118–124).
    assert!(
        text.contains("held, then on the floor, means dropped: frames 118–124 of person-4 dropping bottle-2 added"),
        "{text}"
    );
    assert!(
        text.contains("because: person-4 dropping bottle-2 (7.9–8.3 s, score 0.81; inferred: held, then on the floor)"),
        "{text}"
    );
    assert!(
        text.contains("on the simulator's ground-truth graph instead (a perfect stage 1) the offline planner chooses: [0-5 s] do_nothing, [5-10 s] pick_up_litter bottle-7"),
        "{text}"
    );
    // Stage 1 follows the bottle in the hand, and says how well.
    assert!(
        text.lines().any(|l| l
            .trim_start()
            .starts_with("✓ frames 0–117: person-4 holding bottle-2 ")),
        "{text}"
    );
    assert!(text.contains("volume IoU of their best predicted tube: person-6 0.89 (person-4), bottle-7 0.72 (bottle-2),"), "{text}");
    let pred = psg4d_core::read_scene_graph(&out.join("scene_graph.pred.json")).unwrap();
    assert!(pred.entities.iter().any(|e| e.category == "person"));
    // It finds the bottle on the floor after the drop (frames 125-149).
    assert!(
        pred.entities
            .iter()
            .any(|e| e.category == "bottle" && e.tube.len() >= 20),
        "{:?}",
        pred.entities
            .iter()
            .map(|e| (&e.category, e.tube.len()))
            .collect::<Vec<_>>()
    );
    let gif = out.join("viz/preview.gif");
    use image::AnimationDecoder;
    let dec = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
        std::fs::File::open(&gif).unwrap(),
    ))
    .unwrap();
    assert_eq!(dec.into_frames().count(), 75);
    assert_eq!(
        std::fs::read_dir(out.join("viz/frames")).unwrap().count(),
        75
    );
}

#[test]
fn viz_reads_any_layout_and_refuses_bad_options() {
    let d = tempfile::tempdir().unwrap();
    let hoi = d.path().join("hoi");
    assert_eq!(
        psg4d(&[
            "simulate",
            "--preset",
            "hoi",
            "--videos",
            "1",
            "--frames",
            "6",
            "--size",
            "64x48",
            "--split",
            "train",
            "--layout",
            "hoi",
            "--out",
            s(&hoi)
        ])
        .0,
        0
    );
    let out = d.path().join("viz");
    let (code, text, err) = psg4d(&[
        "viz",
        "--video",
        s(&hoi),
        "--id",
        "hoi_train_0000/H1/C1/N01/S1/s01/T1",
        "--every",
        "2",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(text.starts_with("wrote 3 frames to "), "{text}");
    let frame = image::open(out.join("frames/000004.png")).unwrap();
    assert_eq!(frame.width(), 64);
    assert!(frame.height() > 48, "the timeline panel is under the frame");
    let (code, _, err) = psg4d(&["viz", "--video", s(&hoi), "--out", s(&out)]);
    assert_eq!(code, 2);
    assert_eq!(
        err,
        format!(
            "error: {}: not a native video folder (no camera.json); give a dataset with --id ID\n",
            hoi.display()
        )
    );
    assert_eq!(
        psg4d(&[
            "viz",
            "--video",
            s(&hoi),
            "--id",
            "x",
            "--every",
            "0",
            "--out",
            s(&out)
        ])
        .2,
        "error: --every: expected at least 1\n"
    );
}

#[test]
fn the_robot_on_one_unseen_seed_of_each_robot_scene() {
    // Seed 901 of each robot scene through the shipped demo model, in the
    // debug build (`psg4d bench robot` with its five default seeds is the
    // full check; its table is in models/demo/README.md).
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("robot");
    let (code, text, err) = psg4d(&["bench", "robot", "--seeds", "901", "--out", s(&out)]);
    assert_eq!(code, 0, "{err}");
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("robot.json")).unwrap()).unwrap();
    let runs = j["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 1);
    assert_eq!(runs[0]["min_score"], 0.2, "the agent's default threshold");
    let videos = runs[0]["videos"].as_array().unwrap();
    let scenes: Vec<&str> = videos
        .iter()
        .map(|v| v["scene"].as_str().unwrap())
        .collect();
    assert_eq!(
        scenes,
        ["drink-drop", "drink-keep", "drink-table", "walk-by"]
    );
    // The negatives: the robot never picks anything up.
    for v in &videos[1..] {
        assert_eq!(v["right"], true, "{v}");
        assert_eq!(
            v["actions"],
            serde_json::json!(["[0-5 s] do_nothing", "[5-10 s] do_nothing"]),
            "{v}"
        );
    }
    // The drop: the robot picks up the bottle after the drop, on a
    // dropping relation within the true drop, and the bottle keeps one
    // track, at volume IoU 0.51 with the true bottle (0.47 before stage 1
    // upsampled its masks bilinearly; the judge asks for 0.5).
    let drop = &videos[0];
    assert_eq!(
        drop["actions"],
        serde_json::json!(["[0-5 s] do_nothing", "[5-10 s] pick_up_litter bottle-2"]),
        "{drop}"
    );
    assert_eq!(drop["bottle_tracks"], 1, "{drop}");
    let tiou = drop["drop_tiou"].as_f64().unwrap();
    assert!((0.5..=1.0).contains(&tiou), "{drop}");
    let viou = drop["bottle_viou"].as_f64().unwrap();
    assert!((0.5..0.55).contains(&viou), "{drop}");
    assert_eq!(drop["right"], true, "{drop}");
    assert!(
        text.contains("| 0.20 | 1 of 1 | 1 of 1 | 1 of 1 | 1 of 1 | 4 of 4 |"),
        "{text}"
    );
}
