//! `psg4d points`: PLY clouds and point tubes from any layout, agreeing
//! across layouts, and clear errors on bad options or bad depth files.

use crate::common::{psg4d, s};
use std::path::Path;

/// (vertex count, x y z entity per vertex) of a psg4d PLY.
fn read_ply(path: &Path) -> (usize, Vec<([f32; 3], i32)>) {
    let b = std::fs::read(path).unwrap();
    let end = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let header = std::str::from_utf8(&b[..end]).unwrap();
    let n: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .unwrap()
        .parse()
        .unwrap();
    let body = &b[end..];
    assert_eq!(body.len(), n * 19, "19 bytes per vertex");
    let f = |o: usize| f32::from_le_bytes(body[o..o + 4].try_into().unwrap());
    let pts = (0..n)
        .map(|i| {
            (
                [f(i * 19), f(i * 19 + 4), f(i * 19 + 8)],
                i32::from_le_bytes(body[i * 19 + 15..i * 19 + 19].try_into().unwrap()),
            )
        })
        .collect();
    (n, pts)
}

fn sim(layout: &str, out: &Path) {
    let (code, _, err) = psg4d(&[
        "simulate",
        "--preset",
        "hoi",
        "--videos",
        "1",
        "--frames",
        "4",
        "--size",
        "64x48",
        "--seed",
        "4",
        "--split",
        "train",
        "--layout",
        layout,
        "--out",
        s(out),
    ]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn clouds_and_point_tubes_agree_across_layouts() {
    let d = tempfile::tempdir().unwrap();
    let (native, gta) = (d.path().join("native"), d.path().join("gta"));
    sim("native", &native);
    sim("gta", &gta);
    let (pn, pg) = (d.path().join("pn"), d.path().join("pg"));
    let (code, out, err) = psg4d(&[
        "points",
        s(&native),
        "--video",
        "hoi_train_0000",
        "--frames",
        "1..3",
        "--out",
        s(&pn),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.starts_with("wrote 2 point clouds"), "{out}");
    assert_eq!(
        psg4d(&[
            "points",
            s(&gta),
            "--video",
            "hoi_train_0000",
            "--frames",
            "1..=2",
            "--out",
            s(&pg)
        ])
        .0,
        0
    );
    for t in [1, 2] {
        let (n1, a) = read_ply(&pn.join(format!("{t:06}.ply")));
        let (n2, b) = read_ply(&pg.join(format!("{t:06}.ply")));
        assert_eq!(n1, n2);
        assert_eq!(n1, 64 * 48, "every pixel of the table-top has depth");
        for (p, q) in a.iter().zip(&b) {
            // Native depth is whole millimetres; GTA's is exact NDC.
            for k in 0..3 {
                assert!((p.0[k] - q.0[k]).abs() < 2e-3, "{p:?} vs {q:?}");
            }
            assert_eq!(p.1, q.1, "same entity labels");
        }
    }
    // Point tubes: one index per labelled point, frames renumbered from 0.
    let g: serde_json::Value =
        serde_json::from_slice(&std::fs::read(pn.join("scene_graph.json")).unwrap()).unwrap();
    assert_eq!(g["modality"], "points");
    assert_eq!(g["num_frames"], 2);
    let (_, pts) = read_ply(&pn.join("000001.ply"));
    for e in g["entities"].as_array().unwrap() {
        let id = e["id"].as_i64().unwrap() as i32;
        let want: Vec<u64> = pts
            .iter()
            .enumerate()
            .filter(|(_, p)| p.1 == id)
            .map(|(i, _)| i as u64)
            .collect();
        let frames = e["tube"]["frames"].as_array().unwrap();
        if frames.first().and_then(|f| f.as_u64()) == Some(0) {
            let got: Vec<u64> = e["tube"]["masks"][0]
                .as_array()
                .map(|a| a.iter().map(|v| v.as_u64().unwrap()).collect())
                .unwrap_or_default();
            assert_eq!(got, want, "entity {id}");
        }
    }
    assert_eq!(psg4d(&["validate", s(&pn.join("scene_graph.json"))]).0, 0);
    // Max depth and voxels shrink the cloud.
    let pv = d.path().join("pv");
    assert_eq!(
        psg4d(&[
            "points",
            s(&native),
            "--video",
            "hoi_train_0000",
            "--frames",
            "0",
            "--max-depth",
            "1.2",
            "--voxel",
            "0.05",
            "--world",
            "--out",
            s(&pv)
        ])
        .0,
        0
    );
    let (nv, _) = read_ply(&pv.join("000000.ply"));
    assert!(nv > 0 && nv < 64 * 48 / 4, "{nv}");
}

#[test]
fn bad_options_and_bad_depth_files() {
    let d = tempfile::tempdir().unwrap();
    let gta = d.path().join("gta");
    sim("gta", &gta);
    let out = d.path().join("o");
    let run = |extra: &[&str]| {
        let mut a = vec![
            "points",
            s(&gta),
            "--video",
            "hoi_train_0000",
            "--out",
            s(&out),
        ];
        a.extend_from_slice(extra);
        psg4d(&a)
    };
    assert_eq!(
        run(&["--max-depth", "0"]).2,
        "error: --max-depth: expected a positive depth in metres, got 0\n"
    );
    assert_eq!(
        run(&["--voxel=-1"]).2,
        "error: --voxel: expected a positive voxel size in metres, got -1\n"
    );
    assert_eq!(
        run(&["--frames", "3..1"]).2,
        "error: --frames: 3..1 is not a non-empty range within the video's 4 frames (0..4)\n"
    );
    assert_eq!(
        run(&["--frames", "x"]).2,
        "error: --frames: expected a..b, a..=b or a frame index, got \"x\"\n"
    );
    let (code, _, err) = psg4d(&["points", s(&gta), "--video", "nope", "--out", s(&out)]);
    assert_eq!(code, 2);
    assert!(
        err.starts_with(&format!("error: {}: no video \"nope\"", gta.display())),
        "{err}"
    );
    // A NaN in a depth file mid-run: the error names the file and pixel.
    let depth = gta.join("depth/hoi_train_0000/000002.npy");
    let mut bytes = std::fs::read(&depth).unwrap();
    let n = bytes.len();
    bytes[n - 4..].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&depth, bytes).unwrap();
    let (code, _, err) = run(&[]);
    assert_eq!(code, 2);
    assert_eq!(
        err,
        format!(
            "error: {}: non-finite depth NaN at pixel (63, 47)\n",
            depth.display()
        )
    );
}

#[test]
fn official_filter_keeps_the_nearest_seventy_percent_and_every_tenth_point() {
    let d = tempfile::tempdir().unwrap();
    let gta = d.path().join("gta");
    sim("gta", &gta);
    let (all, off) = (d.path().join("all"), d.path().join("off"));
    let run = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "points",
            s(&gta),
            "--video",
            "hoi_train_0000",
            "--frames",
            "0",
        ];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", s(out)]);
        psg4d(&args)
    };
    assert_eq!(run(&all, &[]).0, 0);
    let (code, out, err) = run(&off, &["--filter", "official"]);
    assert_eq!(code, 0, "{err}");
    assert!(!out.contains("dropped"), "a table-top fits in 10 m: {out}");
    let (n, full) = read_ply(&all.join("000000.ply"));
    let (m, kept) = read_ply(&off.join("000000.ply"));
    // The kept points: the nearest 70 % by depth (camera z), then every
    // 10th in pixel order.
    let mut z: Vec<f32> = full.iter().map(|p| p.0[2]).collect();
    z.sort_by(|a, b| a.total_cmp(b));
    let thre = z[(n - 1) - n * 3 / 10];
    let want: Vec<&([f32; 3], i32)> = full.iter().filter(|p| p.0[2] <= thre).step_by(10).collect();
    assert_eq!(m, want.len());
    assert!(m > 0 && m < n / 10 + 1, "{m} of {n}");
    for (a, b) in kept.iter().zip(want) {
        assert_eq!(a, b);
    }
    let e = psg4d(&[
        "points",
        s(&gta),
        "--video",
        "hoi_train_0000",
        "--filter",
        "all",
        "--out",
        s(&off),
    ]);
    assert_ne!(e.0, 0);
    assert!(
        e.2.contains("invalid value 'all' for '--filter <FILTER>'"),
        "{}",
        e.2
    );
}

#[test]
fn point_models_segment_and_bad_point_options_are_clear_errors() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("data");
    sim("native", &data);
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
    // The shipped point model segments a video into point tubes.
    let out = d.path().join("seg");
    let (code, text, err) = psg4d(&[
        "segment",
        "--model",
        s(&models.join("hoi_cloud_160")),
        "--video",
        s(&data.join("hoi_train_0000")),
        "--out",
        s(&out),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(text.starts_with("4 frames in "), "{text}");
    assert!(text.contains("point tracks (max depth 4 m)"), "{text}");
    let g = psg4d_core::read_scene_graph(&out.join("scene_graph.json")).unwrap();
    assert_eq!(g.modality, psg4d_core::Modality::Points);
    // A voxel size of zero.
    let cfg = d.path().join("bad.json");
    std::fs::write(&cfg, r#"{"model": {"voxel_size": 0.0}}"#).unwrap();
    let (code, _, err) = psg4d(&[
        "train",
        "seg",
        "--modality",
        "cloud",
        "--data",
        s(&data),
        "--out",
        s(&d.path().join("run")),
        "--config",
        s(&cfg),
    ]);
    assert_ne!(code, 0);
    assert!(
        err.contains("point model config: voxel_size: expected a positive number of metres, got 0"),
        "{err}"
    );
    // A model of the wrong modality for the table.
    let rgbd = models.join("hoi_rgbd_160");
    let (code, _, err) = psg4d(&[
        "bench",
        "table",
        // The cloud model's name before: accepted, with a note.
        "--modality",
        "points",
        "--data",
        s(&data),
        "--seg",
        s(&rgbd),
        "--out",
        s(&d.path().join("t")),
    ]);
    assert_ne!(code, 0);
    assert!(
        err.starts_with("note: --modality points is now called --modality cloud\n"),
        "{err}"
    );
    assert!(
        err.contains(&format!(
            "--seg {}: a psg4d-seg-run model, but --modality cloud needs a psg4d-cloud-run model",
            rgbd.display()
        )),
        "{err}"
    );
}
