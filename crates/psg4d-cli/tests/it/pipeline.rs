//! The whole pipeline with the shipped demo model: `psg4d infer` on a
//! simulated video, its bad inputs, and `psg4d run` on a folder that is
//! filled while it runs.

use crate::common::{psg4d, s};
use std::path::{Path, PathBuf};

fn model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/demo")
}

/// A drink-drop video at `w`×`h` with `frames` frames; returns its folder.
fn scene(dir: &Path, w: u32, h: u32, frames: u32) -> PathBuf {
    let (code, _, err) = psg4d(&[
        "simulate",
        "--preset",
        "gta",
        "--scene",
        "drink-drop",
        "--videos",
        "1",
        "--frames",
        &frames.to_string(),
        "--size",
        &format!("{w}x{h}"),
        "--split",
        "test",
        "--out",
        s(dir),
    ]);
    assert_eq!(code, 0, "{err}");
    dir.join("gta_test_0000")
}

/// Copies a model folder (config and weights of both stages).
fn copy_model(dst: &Path) {
    for sub in ["", "seg"] {
        std::fs::create_dir_all(dst.join(sub)).unwrap();
        for f in ["config.json", "model.safetensors"] {
            std::fs::copy(model().join(sub).join(f), dst.join(sub).join(f)).unwrap();
        }
    }
}

#[test]
fn infer_writes_a_ranked_scene_graph_with_centroids() {
    let d = tempfile::tempdir().unwrap();
    let video = scene(&d.path().join("sim"), 160, 120, 48);
    let pred = d.path().join("pred.json");
    let (code, out, err) = psg4d(&[
        "infer",
        "--model",
        s(&model()),
        "--video",
        s(&video),
        "--out",
        s(&pred),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("48 frames in"), "{out}");
    let g = psg4d_core::read_scene_graph(&pred).unwrap();
    assert!(psg4d_core::schema::validate(&g).is_empty());
    assert_eq!((g.num_frames, g.width, g.height), (48, 160, 120));
    assert!(!g.entities.is_empty());
    for e in &g.entities {
        let c = e.centroids.as_ref().expect("centroids from depth");
        assert_eq!(c.len(), e.tube.len());
        assert!(e.score.is_some());
    }
    assert!(!g.relations.is_empty() && g.relations.len() <= 100);
    let scores: Vec<f64> = g.relations.iter().map(|r| r.score.unwrap()).collect();
    assert!(scores.windows(2).all(|w| w[0] >= w[1]), "{scores:?}");
    // Re-running gives the same bytes.
    let again = d.path().join("again.json");
    let (code, _, err) = psg4d(&[
        "infer",
        "--model",
        s(&model()),
        "--video",
        s(&video),
        "--out",
        s(&again),
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        std::fs::read(&pred).unwrap(),
        std::fs::read(&again).unwrap()
    );
}

#[test]
fn infer_handles_bad_models_and_odd_videos_with_clear_messages() {
    let d = tempfile::tempdir().unwrap();
    let video = scene(&d.path().join("sim"), 320, 240, 6);
    let pred = d.path().join("pred.json");
    // A different video size: resized, and said so.
    let (code, _, err) = psg4d(&[
        "infer",
        "--model",
        s(&model()),
        "--video",
        s(&video),
        "--out",
        s(&pred),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("note: the video is 320x240; frames are resized to the model's 320x256 input and masks come back at 320x240"),
        "{err}"
    );
    // A config that does not match the weights.
    let bad = d.path().join("bad");
    copy_model(&bad);
    let cp = bad.join("config.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cp).unwrap()).unwrap();
    v["model"]["hidden"] = serde_json::json!(48);
    std::fs::write(&cp, v.to_string()).unwrap();
    let (code, _, err) = psg4d(&[
        "infer",
        "--model",
        s(&bad),
        "--video",
        s(&video),
        "--out",
        s(&pred),
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains(&format!(
            "{}: weights do not match config.json",
            bad.join("model.safetensors").display()
        )),
        "{err}"
    );
    // Not a model folder.
    let (code, _, err) = psg4d(&[
        "infer",
        "--model",
        s(d.path()),
        "--video",
        s(&video),
        "--out",
        s(&pred),
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains(&d.path().join("config.json").display().to_string()),
        "{err}"
    );
    // An empty video.
    let empty = d.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let mut cam: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(video.join("camera.json")).unwrap()).unwrap();
    cam["camera_to_world"] = serde_json::json!([]);
    std::fs::write(empty.join("camera.json"), cam.to_string()).unwrap();
    let (code, _, err) = psg4d(&[
        "infer",
        "--model",
        s(&model()),
        "--video",
        s(&empty),
        "--out",
        s(&pred),
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains(&format!("{}: the video has no frames", empty.display())),
        "{err}"
    );
    // Nothing detected (no segment passes a score of 1.01): an empty graph, not an error.
    let blind = d.path().join("blind");
    copy_model(&blind);
    let sp = blind.join("seg/config.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sp).unwrap()).unwrap();
    v["train"]["panoptic"]["score"] = serde_json::json!(1.01);
    std::fs::write(&sp, v.to_string()).unwrap();
    let (code, out, err) = psg4d(&[
        "infer",
        "--model",
        s(&blind),
        "--video",
        s(&video),
        "--out",
        s(&pred),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("no entity was detected: the graph is empty"),
        "{out}"
    );
    let g = psg4d_core::read_scene_graph(&pred).unwrap();
    assert!(g.entities.is_empty() && g.relations.is_empty());
}

#[test]
fn run_follows_a_folder_being_filled_and_emits_one_valid_action_per_window() {
    let d = tempfile::tempdir().unwrap();
    let video = scene(&d.path().join("sim"), 160, 120, 60);
    let src = d.path().join("live");
    std::fs::create_dir_all(src.join("rgb")).unwrap();
    std::fs::create_dir_all(src.join("depth")).unwrap();
    let actions = d.path().join("actions.jsonl");
    let graphs = d.path().join("graphs");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_psg4d"))
        .args([
            "run",
            "--model",
            s(&model()),
            "--source",
            s(&src),
            "--window",
            "2s",
            "--idle",
            "20s",
            "--emit",
            s(&actions),
            "--graphs",
            s(&graphs),
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The "camera": camera.json, then frames one by one (written, then
    // renamed into place), then the END marker.
    std::thread::sleep(std::time::Duration::from_millis(200));
    std::fs::copy(video.join("camera.json"), src.join("camera.json")).unwrap();
    for t in 0..60 {
        for kind in ["rgb", "depth"] {
            let name = format!("{t:06}.png");
            let tmp = src.join(kind).join(format!(".{name}.tmp"));
            std::fs::copy(video.join(kind).join(&name), &tmp).unwrap();
            std::fs::rename(&tmp, src.join(kind).join(&name)).unwrap();
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    std::fs::write(src.join("END"), b"").unwrap();
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("stream ended (END marker) after 60 frames"),
        "{err}"
    );
    assert_eq!(
        err.lines()
            .filter(|l| l.starts_with("frame ") && l.contains(" ms, "))
            .count(),
        60,
        "a latency line per frame: {err}"
    );
    // 60 frames at 15 fps in 2 s windows: 30 + 30 frames.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&actions)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2);
    let list = psg4d_agent::ActionList::default_list();
    for (k, a) in lines.iter().enumerate() {
        assert_eq!(a["window"], k);
        assert!(list.get(a["action"].as_str().unwrap()).is_some(), "{a}");
        assert_eq!(a["source"], "planner");
    }
    assert_eq!(
        (lines[1]["start_s"].as_f64(), lines[1]["end_s"].as_f64()),
        (Some(2.0), Some(4.0))
    );
    // Each window's graph holds only that window's frames; ids carry over.
    let g0 = psg4d_core::read_scene_graph(&graphs.join("window_0.json")).unwrap();
    let g1 = psg4d_core::read_scene_graph(&graphs.join("window_1.json")).unwrap();
    assert!(g0
        .entities
        .iter()
        .all(|e| e.tube.frames().iter().all(|&f| f < 30)));
    assert!(g1
        .entities
        .iter()
        .all(|e| e.tube.frames().iter().all(|&f| (30..60).contains(&f))));
    assert!(g1
        .relations
        .iter()
        .all(|r| r.spans.iter().all(|sp| sp.start >= 30 && sp.end < 60)));
    let ids0: Vec<u32> = g0.entities.iter().map(|e| e.id).collect();
    assert!(
        g1.entities.iter().any(|e| ids0.contains(&e.id)),
        "a track carries its id across windows"
    );
}

#[test]
fn run_ends_on_idle_and_refuses_a_folder_without_a_camera() {
    let d = tempfile::tempdir().unwrap();
    let src = d.path().join("nothing");
    std::fs::create_dir_all(&src).unwrap();
    let (code, _, err) = psg4d(&[
        "run",
        "--model",
        s(&model()),
        "--source",
        s(&src),
        "--idle",
        "0.3s",
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains(&format!(
            "{}: no camera.json after 0.3 s",
            src.join("camera.json").display()
        )),
        "{err}"
    );
    let video = scene(&d.path().join("sim"), 160, 120, 4);
    let (code, out, err) = psg4d(&[
        "run",
        "--model",
        s(&model()),
        "--source",
        s(&video),
        "--idle",
        "0.5s",
        "--window",
        "30s",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("stream ended (no frame within --idle) after 4 frames"),
        "{err}"
    );
    assert_eq!(out.lines().count(), 1, "one (partial) window: {out}");
}
