//! Simulator and point-cloud throughput, measured in one run:
//! `cargo bench -p psg4d-sim --bench sim`
//!
//! - Rendering: frames per second of 320×240 scenes with the world update,
//!   RGB, depth and panoptic masks (run-length encoded), parallel over videos
//!   on all cores — the work `psg4d simulate` does per frame before writing
//!   files; the whole command including PNG/NPY writing is timed too.
//! - Point clouds: back-projecting a rendered 320×240 RGB-D frame with labels
//!   against a plain memory copy of the same number of output bytes
//!   (19 bytes per point: xyz f32, rgb u8, label u32), single-threaded.

use psg4d_core::Rle;
use psg4d_geometry::{back_project, Projection};
use psg4d_sim::raster::{render, Frame};
use psg4d_sim::write::OutLayout;
use psg4d_sim::{Preset, Scenario, SimConfig};
use rayon::prelude::*;
use std::hint::black_box;
use std::time::Instant;

fn config(preset: Preset, videos: usize, frames: u32) -> SimConfig {
    SimConfig {
        preset,
        videos,
        frames,
        width: 320,
        height: 240,
        fps: 15.0,
        seed: 1,
        splits: vec![("train".into(), 1.0)],
        scene: None,
        scene_every: None,
        sensor: None,
        sensors: Vec::new(),
        scenes: Default::default(),
    }
}

/// Frames per second of world update + render + mask encoding.
fn render_fps(preset: Preset, videos: usize, frames: u32) -> f64 {
    let cfg = config(preset, videos, frames);
    let t0 = Instant::now();
    let total: usize = (0..videos)
        .into_par_iter()
        .map(|v| {
            let mut sc = Scenario::new(&cfg, "train", v);
            let light = sc.light();
            let mut f = Frame::new(cfg.width, cfg.height);
            let mut runs = 0usize;
            for t in 0..frames {
                let wf = sc.frame(t);
                render(&wf.shapes, &wf.view, &light, &mut f);
                let masks = Rle::encode_labels(cfg.height, cfg.width, &f.ids).unwrap();
                runs += masks.values().map(|m| m.counts().len()).sum::<usize>();
            }
            black_box(runs);
            frames as usize
        })
        .sum();
    total as f64 / t0.elapsed().as_secs_f64()
}

fn main() {
    let threads = rayon::current_num_threads();
    let (videos, frames) = (8, 96);
    // Warm-up (page faults, lazily built meshes).
    render_fps(Preset::Hoi, 2, 8);
    let hoi = render_fps(Preset::Hoi, videos, frames);
    let gta = render_fps(Preset::Gta, videos, frames);
    println!("rendering 320x240 with depth and panoptic masks ({threads} threads, {videos} videos x {frames} frames):");
    println!("  hoi: {hoi:8.1} frames/s (target >= 200)");
    println!("  gta: {gta:8.1} frames/s");
    let dir = tempfile::tempdir().unwrap();
    let progress = psg4d_data::Silent;
    let t0 = Instant::now();
    psg4d_sim::simulate(
        &config(Preset::Hoi, videos, frames),
        OutLayout::Native,
        &dir.path().join("hoi"),
        &progress,
    )
    .unwrap();
    let full = (videos * frames as usize) as f64 / t0.elapsed().as_secs_f64();
    println!("  psg4d simulate --preset hoi, native layout, files written: {full:8.1} frames/s");

    // One rendered hoi frame as the point-cloud input.
    let cfg = config(Preset::Hoi, 1, 1);
    let mut sc = Scenario::new(&cfg, "train", 0);
    let wf = sc.frame(0);
    let mut f = Frame::new(320, 240);
    render(&wf.shapes, &wf.view, &sc.light(), &mut f);
    let proj = Projection::Pinhole(wf.view.intrinsics);
    let points = back_project(&proj, &f.depth, &f.rgb, &f.ids, 20.0, None)
        .unwrap()
        .len();
    let bytes = points * 19;
    let reps = 400;
    let t0 = Instant::now();
    for _ in 0..reps {
        let c = back_project(
            black_box(&proj),
            black_box(&f.depth),
            black_box(&f.rgb),
            black_box(&f.ids),
            20.0,
            None,
        )
        .unwrap();
        black_box(&c);
    }
    let convert = t0.elapsed().as_secs_f64() / reps as f64;
    let src = vec![7u8; bytes];
    let mut dst = vec![0u8; bytes];
    let t0 = Instant::now();
    for _ in 0..reps {
        dst.copy_from_slice(black_box(&src));
        black_box(&mut dst);
    }
    let copy = t0.elapsed().as_secs_f64() / reps as f64;
    println!(
        "point cloud of a 320x240 frame ({points} points, {:.2} MB out):",
        bytes as f64 / 1e6
    );
    println!(
        "  back-projection: {:8.1} us  ({:.2} GB/s)",
        convert * 1e6,
        bytes as f64 / convert / 1e9
    );
    println!(
        "  memcpy:          {:8.1} us  ({:.2} GB/s)",
        copy * 1e6,
        bytes as f64 / copy / 1e9
    );
    println!(
        "  speed as a fraction of memcpy: {:.2} (target >= 0.3)",
        copy / convert
    );
}
