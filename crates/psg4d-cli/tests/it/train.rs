//! `psg4d train seg` and `psg4d segment` on a tiny simulated set: a run
//! folder with config, weights, optimiser state and metrics; `--resume`
//! continues exactly; segmenting writes tracks and feature tubes.

use crate::common::{psg4d, s};

#[test]
fn train_resume_and_segment() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("hoi");
    assert_eq!(
        psg4d(&[
            "simulate",
            "--preset",
            "hoi",
            "--videos",
            "3",
            "--frames",
            "6",
            "--size",
            "96x64",
            "--seed",
            "2",
            "--out",
            s(&data)
        ])
        .0,
        0
    );
    let vocab = 20; // hoi: 17 things + 3 stuff
    let cfg = serde_json::json!({
        "model": {"name": "tiny", "depth": "R18", "width": 0.125, "use_depth": true, "pixel_decoder": "fpn", "encoder_layers": 0,
                  "hidden_dim": 32, "num_queries": 8, "decoder_layers": 2, "heads": 2, "ffn_dim": 32, "num_classes": vocab,
                  "input_size": [64, 96], "max_depth": 4.0},
        "train": {"epochs": 2, "batch_size": 2, "lr": 0.001, "weight_decay": 0.05, "warmup_steps": 2, "clip": 1.0, "seed": 3,
                  "frame_stride": 2, "val_videos": 1, "panoptic": {"score": 0.5, "overlap": 0.8},
                  "tracker": {"embed_weight": 0.5, "gate": 0.6, "start_score": 0.5, "max_age": 5, "momentum": 0.8}}
    });
    let cfg_path = d.path().join("cfg.json");
    std::fs::write(&cfg_path, cfg.to_string()).unwrap();
    let full = d.path().join("full");
    let (code, out, err) = psg4d(&[
        "train",
        "seg",
        "--data",
        s(&data),
        "--out",
        s(&full),
        "--config",
        s(&cfg_path),
    ]);
    assert_eq!(code, 0, "{err}");
    // An epoch line each (also without a terminal), then where it went.
    assert!(
        out.starts_with("6 training frames, 1 validation videos, 6 steps\nepoch 0: loss "),
        "{out}"
    );
    assert!(out.contains("\nepoch 1: loss "), "{out}");
    assert!(
        out.lines()
            .last()
            .unwrap()
            .starts_with(&format!("trained into {}", full.display())),
        "{out}"
    );
    for f in [
        "config.json",
        "model.safetensors",
        "optim.safetensors",
        "state.json",
        "metrics.jsonl",
    ] {
        assert!(full.join(f).is_file(), "{f}");
    }
    let metrics: Vec<serde_json::Value> = std::fs::read_to_string(full.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(metrics.len(), 2);
    assert!(metrics
        .iter()
        .all(|m| m["loss"].as_f64().unwrap().is_finite() && m["val_pq"].is_f64()));

    // Stop after epoch 0, then --resume for epoch 1: the same bytes as the straight two-epoch run.
    let part = d.path().join("part");
    assert_eq!(
        psg4d(&[
            "train",
            "seg",
            "--data",
            s(&data),
            "--out",
            s(&part),
            "--config",
            s(&cfg_path),
            "--stop-after",
            "1"
        ])
        .0,
        0
    );
    let st: serde_json::Value =
        serde_json::from_slice(&std::fs::read(part.join("state.json")).unwrap()).unwrap();
    assert_eq!(st["epoch"], 0);
    let (code, _, err) = psg4d(&[
        "train",
        "seg",
        "--data",
        s(&data),
        "--out",
        s(&part),
        "--config",
        s(&cfg_path),
        "--resume",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        std::fs::read(part.join("model.safetensors")).unwrap()
            == std::fs::read(full.join("model.safetensors")).unwrap(),
        "resume must continue exactly"
    );
    assert!(
        std::fs::read(part.join("optim.safetensors")).unwrap()
            == std::fs::read(full.join("optim.safetensors")).unwrap()
    );
    // Other options cannot resume the run.
    let mut other = cfg.clone();
    other["train"]["lr"] = 0.01.into();
    let other_path = d.path().join("other.json");
    std::fs::write(&other_path, other.to_string()).unwrap();
    let (code, _, err) = psg4d(&[
        "train",
        "seg",
        "--data",
        s(&data),
        "--out",
        s(&part),
        "--config",
        s(&other_path),
        "--resume",
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains("the run was started with other options"),
        "{err}"
    );

    // Segment a video with the trained model.
    let seg = d.path().join("seg");
    let (code, out, err) = psg4d(&[
        "segment",
        "--model",
        s(&full),
        "--video",
        s(&data.join("hoi_train_0000")),
        "--out",
        s(&seg),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.starts_with("6 frames in "), "{out}");
    assert_eq!(psg4d(&["validate", s(&seg.join("scene_graph.json"))]).0, 0);
    // A config that does not match the weights is refused.
    let bad = d.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::copy(
        full.join("model.safetensors"),
        bad.join("model.safetensors"),
    )
    .unwrap();
    let mut c: serde_json::Value =
        serde_json::from_slice(&std::fs::read(full.join("config.json")).unwrap()).unwrap();
    c["model"]["hidden_dim"] = 48.into();
    std::fs::write(bad.join("config.json"), c.to_string()).unwrap();
    let (code, _, err) = psg4d(&[
        "segment",
        "--model",
        s(&bad),
        "--video",
        s(&data.join("hoi_train_0000")),
        "--out",
        s(&seg),
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("weights do not match config.json"), "{err}");
}
