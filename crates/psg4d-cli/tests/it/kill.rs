//! `kill -9` at any moment loses nothing: `simulate`, `convert`, `points`,
//! `train seg` and `train rel` run as child processes, are SIGKILLed at
//! seeded random moments and resumed until they finish. After every kill no
//! file under its final name may be partial (it equals the uninterrupted
//! run's file, or is a checkpoint file that parses whole); after every
//! finished trial the tree equals the uninterrupted run's, temporary files
//! included (there must be none). Wall-clock fields (`*seconds`) in
//! `metrics.jsonl` are the only bytes allowed to differ.
//!
//! `PSG4D_KILLS` sets the kills per command (default 50).

use crate::common::{psg4d, s, tree};
use psg4d_core::Rng;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// `metrics.jsonl` without its wall-clock fields.
fn without_seconds(bytes: &[u8]) -> Vec<serde_json::Value> {
    std::str::from_utf8(bytes)
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            v.as_object_mut()
                .unwrap()
                .retain(|k, _| !k.ends_with("seconds"));
            v
        })
        .collect()
}

fn same(rel: &str, a: &[u8], b: &[u8]) -> bool {
    if rel.ends_with("metrics.jsonl") {
        without_seconds(a) == without_seconds(b)
    } else {
        a == b
    }
}

/// Whether `bytes` is a whole file of its kind (for files that change during a run).
fn whole(rel: &str, bytes: &[u8]) -> bool {
    if rel.ends_with(".jsonl") {
        return bytes.ends_with(b"\n")
            && std::str::from_utf8(bytes).is_ok_and(|t| {
                t.lines()
                    .all(|l| serde_json::from_str::<serde_json::Value>(l).is_ok())
            });
    }
    if rel.ends_with(".json") {
        return serde_json::from_slice::<serde_json::Value>(bytes).is_ok();
    }
    if rel.ends_with(".safetensors") {
        // 8-byte header length, JSON header, then exactly the data it describes.
        let Some(n) = bytes
            .get(..8)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap()))
        else {
            return false;
        };
        let Some(header) = bytes.get(8..8 + n as usize) else {
            return false;
        };
        let Ok(serde_json::Value::Object(h)) = serde_json::from_slice(header) else {
            return false;
        };
        let end = h
            .iter()
            .filter(|(k, _)| *k != "__metadata__")
            .map(|(_, v)| v["data_offsets"][1].as_u64().unwrap_or(u64::MAX))
            .max()
            .unwrap_or(0);
        return bytes.len() as u64 == 8 + n + end;
    }
    false
}

/// A writer's temporary file or a checkpoint's pending file: allowed while
/// a run is stopped, never after it finished.
fn in_flight(rel: &str) -> bool {
    let name = rel.rsplit('/').next().unwrap();
    psg4d_core::io::is_temp_name(name) || (name.starts_with('.') && name.contains(".epoch-"))
}

struct Case<'a> {
    name: &'a str,
    args: Vec<String>,
    /// Appended when resuming.
    resume: &'a [&'a str],
    /// Files that change during a run (checked to be whole instead of final).
    evolving: &'a [&'a str],
}

struct Outcome {
    kills: usize,
    trials: usize,
    straight_s: f64,
}

fn run_case(case: &Case, work: &Path, kills_wanted: usize, seed: u64) -> Outcome {
    let bin = env!("CARGO_BIN_EXE_psg4d");
    let with_out = |out: &Path, resume: bool| {
        let mut a: Vec<String> = case.args.clone();
        a.push("--out".into());
        a.push(s(out).into());
        if resume {
            a.extend(case.resume.iter().map(|x| x.to_string()));
        }
        a
    };
    let straight = work.join(format!("{}-straight", case.name));
    let t0 = Instant::now();
    let a = with_out(&straight, false);
    let (code, _, err) = psg4d(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, 0, "{}: {err}", case.name);
    let straight_s = t0.elapsed().as_secs_f64();
    let want = tree(&straight);
    let mut rng = Rng::new(seed);
    let (mut kills, mut trials) = (0, 0);
    while kills < kills_wanted {
        trials += 1;
        let dir = work.join(format!("{}-trial{trials}", case.name));
        let mut resume = false;
        loop {
            let mut child = Command::new(bin)
                .args(with_out(&dir, resume))
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap();
            resume = true;
            // A moment in the straight run's duration; the last go of a trial runs to the end.
            let finish = kills >= kills_wanted;
            let at = Duration::from_secs_f64(rng.f() * straight_s);
            let start = Instant::now();
            let status = loop {
                if let Some(st) = child.try_wait().unwrap() {
                    break Some(st);
                }
                if !finish && start.elapsed() >= at {
                    child.kill().unwrap(); // SIGKILL
                    child.wait().unwrap();
                    break None;
                }
                std::thread::sleep(Duration::from_millis(2));
            };
            match status {
                Some(st) => {
                    assert!(st.success(), "{} trial {trials}: exit {st}", case.name);
                    break;
                }
                None => {
                    kills += 1;
                    // Nothing partial under a final name.
                    for (rel, bytes) in tree(&dir) {
                        if in_flight(&rel) {
                            continue;
                        }
                        let ok = match want.get(&rel) {
                            Some(w) if same(&rel, w, &bytes) => true,
                            _ => {
                                let name = rel.rsplit('/').next().unwrap();
                                case.evolving.contains(&name) && whole(&rel, &bytes)
                            }
                        };
                        assert!(
                            ok,
                            "{} trial {trials}, kill {kills} at {at:?}: {rel} is not a whole file",
                            case.name
                        );
                    }
                }
            }
        }
        let got = tree(&dir);
        let keys: Vec<&String> = got.keys().collect();
        assert_eq!(
            keys,
            want.keys().collect::<Vec<_>>(),
            "{} trial {trials}: other files than the straight run's",
            case.name
        );
        for (rel, bytes) in &got {
            assert!(
                same(rel, &want[rel], bytes),
                "{} trial {trials}: {rel} differs from the straight run's",
                case.name
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
    Outcome {
        kills,
        trials,
        straight_s,
    }
}

fn strings(a: &[&str]) -> Vec<String> {
    a.iter().map(|x| x.to_string()).collect()
}

#[test]
fn kill_nine_at_any_moment_then_resume() {
    let kills: usize = std::env::var("PSG4D_KILLS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(50);
    let d = tempfile::tempdir().unwrap();
    let w = d.path();
    // Inputs: a GTA-layout set to convert, a native HOI set, a larger
    // video for point clouds, a stage-1 run.
    let gta = w.join("gta-src");
    let hoi = w.join("hoi");
    let big = w.join("big");
    for (out, extra) in [
        (
            &big,
            &[
                "--preset", "gta", "--videos", "1", "--split", "train", "--frames", "40", "--size",
                "320x240", "--seed", "4",
            ][..],
        ),
        (
            &gta,
            &[
                "--preset", "gta", "--layout", "gta", "--videos", "4", "--frames", "12", "--size",
                "96x72", "--seed", "8",
            ][..],
        ),
        (
            &hoi,
            &[
                "--preset", "hoi", "--videos", "3", "--frames", "6", "--size", "96x64", "--seed",
                "2",
            ][..],
        ),
    ] {
        let mut a = vec!["simulate"];
        a.extend_from_slice(extra);
        a.extend_from_slice(&["--out", s(out)]);
        assert_eq!(psg4d(&a).0, 0);
    }
    let cfg = serde_json::json!({
        "model": {"name": "tiny", "depth": "R18", "width": 0.125, "use_depth": true, "pixel_decoder": "fpn", "encoder_layers": 0,
                  "hidden_dim": 32, "num_queries": 8, "decoder_layers": 2, "heads": 2, "ffn_dim": 32, "num_classes": 20,
                  "input_size": [64, 96], "max_depth": 4.0},
        "train": {"epochs": 3, "batch_size": 2, "lr": 0.001, "weight_decay": 0.05, "warmup_steps": 2, "clip": 1.0, "seed": 3,
                  "frame_stride": 2, "val_videos": 1, "panoptic": {"score": 0.5, "overlap": 0.8},
                  "tracker": {"embed_weight": 0.5, "gate": 0.6, "start_score": 0.5, "max_age": 5, "momentum": 0.8}}
    });
    let cfg_path = w.join("seg.json");
    std::fs::write(&cfg_path, cfg.to_string()).unwrap();
    let seg = w.join("seg-run");
    let (code, _, err) = psg4d(&[
        "train",
        "seg",
        "--data",
        s(&hoi),
        "--out",
        s(&seg),
        "--config",
        s(&cfg_path),
    ]);
    assert_eq!(code, 0, "{err}");
    let checkpoint: &[&str] = &[
        "model.safetensors",
        "optim.safetensors",
        "state.json",
        "metrics.jsonl",
    ];
    let cases = [
        Case {
            name: "simulate",
            args: strings(&[
                "simulate", "--preset", "gta", "--videos", "6", "--frames", "24", "--size",
                "96x72", "--seed", "8",
            ]),
            resume: &[],
            evolving: &["simulate.json"],
        },
        Case {
            name: "convert",
            args: strings(&["convert", "--from", "gta", s(&gta)]),
            resume: &[],
            evolving: &[],
        },
        Case {
            name: "points",
            args: strings(&["points", s(&big), "--video", "gta_train_0000"]),
            resume: &[],
            evolving: &[],
        },
        Case {
            name: "train seg",
            args: strings(&["train", "seg", "--data", s(&hoi), "--config", s(&cfg_path)]),
            resume: &["--resume"],
            evolving: checkpoint,
        },
        Case {
            name: "train rel",
            args: strings(&[
                "train",
                "rel",
                "--seg",
                s(&seg),
                "--data",
                s(&hoi),
                "--epochs",
                "6",
                "--tubes",
                "ground-truth",
            ]),
            resume: &["--resume"],
            evolving: checkpoint,
        },
    ];
    let mut lines = Vec::new();
    for (i, case) in cases.iter().enumerate() {
        let t0 = Instant::now();
        let o = run_case(case, w, kills, 17 + i as u64);
        lines.push(format!(
            "{}: {} kills survived in {} trials, 0 differences (uninterrupted run {:.2} s, harness {:.0} s)",
            case.name,
            o.kills,
            o.trials,
            o.straight_s,
            t0.elapsed().as_secs_f64()
        ));
        assert!(o.kills >= kills);
    }
    println!("{}", lines.join("\n"));
}

#[test]
fn a_second_writer_into_the_same_folder_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("sim");
    let bin = env!("CARGO_BIN_EXE_psg4d");
    let args = [
        "simulate",
        "--preset",
        "gta",
        "--videos",
        "6",
        "--frames",
        "200",
        "--size",
        "96x72",
        "--seed",
        "8",
        "--out",
        s(&out),
    ];
    let mut first = Command::new(bin)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait until the first has claimed the folder (its run file exists).
    let t0 = Instant::now();
    while !out.join("simulate.json").is_file() {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "simulate never started"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let (code, _, err) = psg4d(&args);
    first.kill().unwrap();
    first.wait().unwrap();
    assert_eq!(code, 2);
    assert_eq!(
        err,
        format!("error: {}: another psg4d process is writing into this folder (it is locked); wait for it to finish or choose another output folder\n", out.display())
    );
}

#[test]
fn simulate_and_convert_refuse_a_link_out_of_the_output_folder() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("sim");
    let elsewhere = d.path().join("elsewhere");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::create_dir_all(&elsewhere).unwrap();
    let link: PathBuf = out.join("gta_train_0000");
    std::os::unix::fs::symlink(&elsewhere, &link).unwrap();
    let want = format!(
        "error: {}: a symbolic link to {}, which is not inside the output folder {}; psg4d does not write through it (remove the link or choose another output folder)\n",
        link.display(),
        elsewhere.display(),
        out.display()
    );
    let (code, _, err) = psg4d(&[
        "simulate",
        "--preset",
        "gta",
        "--videos",
        "2",
        "--frames",
        "2",
        "--size",
        "32x24",
        "--seed",
        "1",
        "--out",
        s(&out),
    ]);
    assert_eq!((code, err.as_str()), (2, want.as_str()));
    assert_eq!(std::fs::read_dir(&elsewhere).unwrap().count(), 0);

    let src = d.path().join("src");
    assert_eq!(
        psg4d(&[
            "simulate",
            "--preset",
            "gta",
            "--layout",
            "gta",
            "--videos",
            "1",
            "--frames",
            "2",
            "--size",
            "32x24",
            "--seed",
            "1",
            "--out",
            s(&src),
        ])
        .0,
        0
    );
    let conv = d.path().join("conv");
    std::fs::create_dir_all(&conv).unwrap();
    let link = conv.join("gta_train_0000");
    std::os::unix::fs::symlink(&elsewhere, &link).unwrap();
    let (code, _, err) = psg4d(&["convert", "--from", "gta", s(&src), "--out", s(&conv)]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.starts_with(&format!("error: {}: a symbolic link to", link.display())),
        "{err}"
    );
    assert_eq!(std::fs::read_dir(&elsewhere).unwrap().count(), 0);
}
