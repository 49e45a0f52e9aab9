//! `psg4d train seg` and `psg4d segment` on a tiny simulated set: a run
//! folder with config, weights, optimiser state and metrics; `--resume`
//! continues exactly; segmenting writes tracks and feature tubes.

use crate::common::{psg4d, s};

/// `videos` simulated `hoi` videos of `frames` frames at 96×64 into `out`.
fn simulate_hoi(out: &std::path::Path, videos: u32, frames: u32, seed: u64) {
    let (v, f, sd) = (videos.to_string(), frames.to_string(), seed.to_string());
    let (code, _, err) = psg4d(&[
        "simulate",
        "--preset",
        "hoi",
        "--videos",
        &v,
        "--frames",
        &f,
        "--size",
        "96x64",
        "--seed",
        &sd,
        "--out",
        s(out),
    ]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn train_resume_and_segment() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("hoi");
    simulate_hoi(&data, 3, 6, 2);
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

/// `psg4d train seg --data DATA --out OUT --config CFG EXTRA…`.
fn train_seg(
    data: &std::path::Path,
    out: &std::path::Path,
    cfg: &std::path::Path,
    extra: &[&str],
) -> (i32, String, String) {
    let mut args = vec![
        "train",
        "seg",
        "--data",
        s(data),
        "--out",
        s(out),
        "--config",
        s(cfg),
    ];
    args.extend_from_slice(extra);
    psg4d(&args)
}

/// A tiny stage-1 config (partial: the rest comes from the defaults).
fn tiny_seg_config(epochs: usize) -> serde_json::Value {
    serde_json::json!({
        "model": {"name": "tiny", "width": 0.125, "hidden_dim": 32, "num_queries": 8, "decoder_layers": 2,
                  "heads": 2, "ffn_dim": 32, "input_size": [64, 96]},
        "train": {"epochs": epochs, "batch_size": 2, "warmup_steps": 2, "seed": 3, "frame_stride": 2, "val_videos": 1}
    })
}

fn lines(path: &std::path::Path) -> usize {
    std::fs::read_to_string(path).unwrap().lines().count()
}

#[test]
fn train_pipeline_train_rel_and_bench_table() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("hoi");
    simulate_hoi(&data, 7, 8, 4);
    let seg_cfg = d.path().join("seg.json");
    std::fs::write(&seg_cfg, tiny_seg_config(1).to_string()).unwrap();
    // A relation config as a base and an override of it.
    let rel_base = d.path().join("rel_base.json");
    std::fs::write(
        &rel_base,
        r#"{"model": {"hidden": 16, "heads": 2, "ffn_dim": 32}, "train": {"epochs": 3, "warmup_steps": 1}}"#,
    )
    .unwrap();
    let rel_cfg = d.path().join("rel.json");
    std::fs::write(
        &rel_cfg,
        r#"{"base": "rel_base.json", "train": {"epochs": 2}}"#,
    )
    .unwrap();

    // train pipeline: stage 1 into OUT/seg, then the relation model into OUT.
    let p = d.path().join("pipeline");
    let (code, out, err) = psg4d(&[
        "train",
        "pipeline",
        "--data",
        s(&data),
        "--out",
        s(&p),
        "--seg-config",
        s(&seg_cfg),
        "--rel-config",
        s(&rel_cfg),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains(&format!(
            "trained into {}: {{\"epoch\":0,",
            p.join("seg").display()
        )),
        "{out}"
    );
    assert!(
        out.lines()
            .last()
            .unwrap()
            .starts_with(&format!("trained into {} in ", p.display())),
        "{out}"
    );
    assert_eq!(
        (
            lines(&p.join("seg/metrics.jsonl")),
            lines(&p.join("metrics.jsonl"))
        ),
        (1, 2)
    );
    let rel: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p.join("config.json")).unwrap()).unwrap();
    assert_eq!(rel["format"], "psg4d-rel-run");
    assert_eq!(
        (
            rel["model"]["hidden"].as_u64(),
            rel["model"]["heads"].as_u64()
        ),
        (Some(16), Some(2))
    );
    assert_eq!(
        (
            rel["train"]["epochs"].as_u64(),
            rel["train"]["warmup_steps"].as_u64()
        ),
        (Some(2), Some(1))
    );

    // train rel on ground-truth tubes from that stage 1, into another folder.
    let r = d.path().join("rel_gt");
    let (code, out, err) = psg4d(&[
        "train",
        "rel",
        "--seg",
        s(&p.join("seg")),
        "--data",
        s(&data),
        "--out",
        s(&r),
        "--config",
        s(&rel_cfg),
        "--tubes",
        "ground-truth",
        "--variant",
        "no-temporal",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.starts_with("5 training videos, 1 validation videos, 10 steps"),
        "{out}"
    );
    assert_eq!(
        std::fs::read(r.join("seg/model.safetensors")).unwrap(),
        std::fs::read(p.join("seg/model.safetensors")).unwrap()
    );
    let rc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(r.join("config.json")).unwrap()).unwrap();
    assert_eq!(
        (rc["model"]["variant"].as_str(), rc["tubes"].as_str()),
        (Some("no-temporal"), Some("ground-truth"))
    );
    // A stage-1 folder where a relation model is needed is refused by name.
    let (code, _, err) = psg4d(&[
        "infer",
        "--model",
        s(&p.join("seg")),
        "--video",
        s(&data),
        "--id",
        "hoi_0000",
        "--out",
        s(&d.path().join("g.json")),
    ]);
    assert_eq!(code, 2);
    assert_eq!(
        err.trim(),
        format!(
            "error: {}: format: expected \"psg4d-rel-run\", found \"psg4d-seg-run\" (a stage-1 model where a relation model is needed)",
            p.join("seg/config.json").display()
        )
    );

    // bench table, rows 7 and 7*: trained, scored on the test split.
    let b = d.path().join("table");
    let seg = p.join("seg");
    let table_of = |rows: &str, extra: &[&str]| {
        let mut args = vec![
            "bench",
            "table",
            "--data",
            s(&data),
            "--seg",
            s(&seg),
            "--config",
            s(&rel_cfg),
            "--rows",
            rows,
            "--out",
            s(&b),
        ];
        args.extend_from_slice(extra);
        psg4d(&args)
    };
    let bench = || table_of("7,7*,6", &[]);
    let (code, out, err) = bench();
    assert_eq!(code, 0, "{err}");
    assert!(
        out.starts_with("PSG4DFormer/d: no --seg-no-depth model given; row left out\n"),
        "{out}"
    );
    let table = std::fs::read_to_string(b.join("table.md")).unwrap();
    let rows: Vec<&str> = table.lines().collect();
    assert_eq!(rows.len(), 4, "{table}");
    assert_eq!(
        rows[0],
        "| # | method | R/mR@20 | R/mR@50 | R/mR@100 | R@20 static / temporal | stage-1 ceiling R | training |"
    );
    assert!(rows[2].starts_with("| 7 | PSG4DFormer | "), "{table}");
    assert!(
        rows[3].starts_with("| 7* | PSG4DFormer, ground-truth tubes | "),
        "{table}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(b.join("table.json")).unwrap()).unwrap();
    let row = |i: usize| &json["rows"][i];
    assert_eq!(
        (row(0)["row"].as_str(), row(1)["row"].as_str()),
        (Some("7"), Some("7*"))
    );
    // Ground-truth tubes reach every ground-truth relation.
    assert_eq!(row(1)["stage1_ceiling_R"].as_f64(), Some(100.0));
    assert!(rows[3].contains(" | 100.00 | "), "{table}");
    assert_eq!(
        (
            row(0)["epochs"].as_u64(),
            lines(&b.join("row7/metrics.jsonl"))
        ),
        (Some(2), 2)
    );
    // The table's R@20 is the report's, rounded to two decimals.
    let r20 = row(0)["report"]["recall"]["20"]["R"]
        .as_f64()
        .expect("R@20 in the report");
    assert!(
        rows[2].starts_with(&format!("| 7 | PSG4DFormer | {r20:.2} / ")),
        "{table} {r20}"
    );
    // A second run only scores again: the same weights, the same table.
    let weights = std::fs::read(b.join("row7/model.safetensors")).unwrap();
    let (code, _, err) = bench();
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        std::fs::read(b.join("row7/model.safetensors")).unwrap(),
        weights
    );
    assert_eq!(std::fs::read_to_string(b.join("table.md")).unwrap(), table);

    // Scored on another dataset's test split: the rows are not retrained.
    let sim = |preset: &str, seed: &str, out: &std::path::Path| {
        let (code, _, err) = psg4d(&[
            "simulate",
            "--preset",
            preset,
            "--videos",
            "2",
            "--frames",
            "8",
            "--size",
            "96x64",
            "--seed",
            seed,
            "--split",
            "test",
            "--out",
            s(out),
        ]);
        assert_eq!(code, 0, "{err}");
    };
    let other = d.path().join("held out");
    sim("hoi", "11", &other);
    let held = |test: &std::path::Path| table_of("7", &["--test-data", s(test)]);
    let (code, out, err) = held(&other);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains(&format!("{} on 2 test videos", other.display())),
        "{out}"
    );
    assert_eq!(
        std::fs::read(b.join("row7/model.safetensors")).unwrap(),
        weights
    );
    assert_eq!(std::fs::read_to_string(b.join("table.md")).unwrap(), table);
    let held_md = std::fs::read_to_string(b.join("table.held_out.md")).unwrap();
    assert_eq!(held_md.lines().count(), 3, "{held_md}");
    assert!(held_md
        .lines()
        .nth(2)
        .unwrap()
        .starts_with("| 7 | PSG4DFormer | "));
    let hj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(b.join("table.held_out.json")).unwrap())
            .unwrap();
    assert_eq!(hj["test_data"], s(&other));
    assert_eq!(
        hj["test_videos"],
        serde_json::json!(["hoi_test_0000", "hoi_test_0001"])
    );
    assert!(b
        .join("cache/seg/predicted/held_out/hoi_test_0000.json")
        .is_file());
    // Test data with another vocabulary is refused.
    let gta = d.path().join("gta");
    sim("gta", "3", &gta);
    let (code, _, err) = held(&gta);
    assert_eq!(code, 2);
    assert_eq!(
        err.trim(),
        format!(
            "error: {}: the test data's vocabulary differs from the training data's ({})",
            gta.display(),
            data.display()
        )
    );
}

#[test]
fn point_supervised_training_runs_and_resumes_exactly() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("hoi");
    simulate_hoi(&data, 3, 6, 2);
    let mut cfg = tiny_seg_config(2);
    // The name before "sampled": still read, written as "sampled".
    cfg["train"]["mask_targets"] = "points".into();
    // Streamed frames with repeat-factor sampling and scale-jitter crops,
    // each batch as two parts on two threads.
    cfg["train"]["repeat_threshold"] = 0.5.into();
    cfg["train"]["crop_scale"] = serde_json::json!([0.5, 2.0]);
    cfg["train"]["batch_splits"] = 2.into();
    let cfg_path = d.path().join("points.json");
    std::fs::write(&cfg_path, cfg.to_string()).unwrap();
    let train = |out: &std::path::Path, extra: &[&str]| {
        let (code, out, err) = train_seg(&data, out, &cfg_path, extra);
        assert_eq!(code, 0, "{err}");
        out
    };
    let full = d.path().join("full");
    let out = train(&full, &[]);
    assert!(out.contains("\nepoch 1: loss "), "{out}");
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(full.join("config.json")).unwrap()).unwrap();
    assert_eq!(saved["train"]["mask_targets"], "sampled");
    assert_eq!(saved["train"]["crop_scale"], serde_json::json!([0.5, 2.0]));
    assert_eq!(saved["train"]["batch_splits"], 2);
    let sampling: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(full.join("sampling.json")).unwrap())
            .unwrap();
    // 2 training videos (one is validation), frames 0, 2 and 4 of each.
    assert_eq!(sampling["frames"], 6);
    assert_eq!(sampling["categories"][0]["category"], "hand");
    assert!(
        sampling["draws_per_epoch"].as_u64().unwrap() >= 6,
        "{sampling}"
    );
    let losses: Vec<f64> = std::fs::read_to_string(full.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["loss"]
                .as_f64()
                .unwrap()
        })
        .collect();
    assert!(
        losses.len() == 2 && losses.iter().all(|l| l.is_finite()),
        "{losses:?}"
    );
    // Importance sampling, the order and the crops draw from seeded
    // streams, and the parts' gradients and batch-norm statistics are
    // combined in a fixed order: a resumed run is exact.
    let part = d.path().join("part");
    train(&part, &["--stop-after", "1"]);
    train(&part, &["--resume"]);
    assert_eq!(
        std::fs::read(part.join("model.safetensors")).unwrap(),
        std::fs::read(full.join("model.safetensors")).unwrap()
    );
    // The default (cell targets) is not written into configs.
    let cells = d.path().join("cells");
    std::fs::write(&cfg_path, tiny_seg_config(1).to_string()).unwrap();
    train(&cells, &[]);
    let saved = std::fs::read_to_string(cells.join("config.json")).unwrap();
    assert!(!saved.contains("mask_targets"), "{saved}");
}

#[test]
fn init_starts_from_a_models_weights_and_refuses_another_architecture() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("hoi");
    simulate_hoi(&data, 3, 4, 5);
    let write = |name: &str, cfg: &serde_json::Value| {
        let p = d.path().join(name);
        std::fs::write(&p, cfg.to_string()).unwrap();
        p
    };
    let train = |out: &std::path::Path, cfg: &std::path::Path, extra: &[&str]| {
        let (code, _, err) = train_seg(&data, out, cfg, extra);
        (code, err)
    };
    let base = write("base.json", &tiny_seg_config(1));
    let first = d.path().join("first");
    let (code, err) = train(&first, &base, &[]);
    assert_eq!(code, 0, "{err}");
    // With a zero learning rate, fine-tuning keeps the loaded weights
    // (batch norm's running statistics still move).
    let mut frozen = tiny_seg_config(1);
    frozen["train"]["lr"] = 0.0.into();
    let frozen = write("frozen.json", &frozen);
    let second = d.path().join("second");
    let (code, err) = train(&second, &frozen, &["--init", s(&first)]);
    assert_eq!(code, 0, "{err}");
    let (a, b) = (
        tensors(&first.join("model.safetensors")),
        tensors(&second.join("model.safetensors")),
    );
    assert_eq!(a.len(), b.len());
    let learned: Vec<_> = a.keys().filter(|k| !k.contains(".running_")).collect();
    assert!(learned.len() > 50, "{}", learned.len());
    for k in learned {
        assert!(a[k] == b[k], "{k} changed");
    }
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(second.join("config.json")).unwrap())
            .unwrap();
    assert_eq!(saved["init"], s(&first));
    let mut wider = tiny_seg_config(1);
    wider["model"]["hidden_dim"] = 48.into();
    let wider = write("wider.json", &wider);
    let (code, err) = train(&d.path().join("third"), &wider, &["--init", s(&first)]);
    assert_eq!(code, 2);
    assert_eq!(
        err.trim(),
        format!(
            "error: {}: model: --init needs the architecture being trained; differs in hidden_dim 48 here, 32 there",
            first.join("config.json").display()
        )
    );
}

/// Each tensor's bytes in a safetensors file, by name.
fn tensors(path: &std::path::Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let data = &bytes[8 + n..];
    header
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| *k != "__metadata__")
        .map(|(k, v)| {
            let o = &v["data_offsets"];
            let (lo, hi) = (
                o[0].as_u64().unwrap() as usize,
                o[1].as_u64().unwrap() as usize,
            );
            (k.clone(), data[lo..hi].to_vec())
        })
        .collect()
}
