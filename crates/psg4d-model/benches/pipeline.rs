//! Whole-pipeline speed, measured in one run:
//! `cargo bench -p psg4d-model --bench pipeline`
//!
//! The shipped demo model (`models/demo`: stage 1 + relation model) on the
//! simulated robot-demo scene at 160×120 and at 320×240: what `psg4d
//! infer` does (stage 1, tracking, 3D centroids, relation model, ranking),
//! frames per second, the relation model's share, and peak heap. Then the
//! online mode (`psg4d run`) on a 3× longer stream, to show its memory
//! does not grow with the stream's length.

use psg4d_data::Video;
use psg4d_model::pipeline::{Online, Pipeline};
use psg4d_model::tubes::TubeMaker;
use psg4d_sim::{self as sim, write::OutLayout, Preset, Scene, SimConfig};
use std::path::Path;
use std::time::Instant;

mod common;

#[global_allocator]
static A: common::Counting = common::Counting;

fn video(dir: &Path, w: u32, h: u32, frames: u32) -> psg4d_data::native::NativeVideo {
    let cfg = SimConfig {
        preset: Preset::Gta,
        videos: 1,
        frames,
        width: w,
        height: h,
        fps: 15.0,
        seed: 0,
        splits: vec![("demo".into(), 1.0)],
        scene: Some(Scene::DrinkDrop),
        scene_every: None,
        sensor: None,
        sensors: Vec::new(),
        scenes: Default::default(),
    };
    sim::simulate(&cfg, OutLayout::Native, dir, &psg4d_data::Silent).unwrap();
    psg4d_data::native::NativeVideo::open(&dir.join("gta_demo_0000"), "gta_demo_0000").unwrap()
}

fn main() {
    psg4d_model::kernels::retain_freed_memory();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/demo");
    let p = Pipeline::load(&root, &candle_core::Device::Cpu).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    println!(
        "models/demo, {} threads",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    for (w, h) in [(160, 120), (320, 240)] {
        let v = video(&tmp.path().join(format!("{w}x{h}")), w, h, 150);
        let base = common::reset_peak();
        let t0 = Instant::now();
        let (g, tracks) = p.stage1.track(&v, &p.vocab, &mut |_| {}).unwrap();
        let s1 = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let tb = psg4d_model::relation::tokens::tubes(&g, &tracks, &p.rel_cfg);
        let rels = psg4d_model::relation::infer::relations(
            &p.rel,
            &p.rel_cfg,
            &p.infer,
            &tb,
            p.vocab.predicates(),
        )
        .unwrap();
        let s2 = t1.elapsed().as_secs_f64();
        let peak = common::peak_since(base);
        let n = v.num_frames() as f64;
        println!(
            "psg4d infer at {w}x{h}: {:.1} frames/s over {n} frames ({:.2} s stage 1 + tracking, {:.3} s relation model; {} entities, {} relations), peak heap {:.0} MiB",
            n / (s1 + s2),
            s1,
            s2,
            g.entities.len(),
            rels.len(),
            peak as f64 / 1048576.0
        );
    }
    // A 30 s window closing (450 frames at 15 fps) with 400 candidate
    // pairs: the relation model's time and peak heap, and how much of it is
    // encoding the objects (temporal attention over 450 frames).
    {
        use candle_core::Tensor;
        let dev = candle_core::Device::Cpu;
        let (n, t, pairs_n) = (21usize, 450usize, 400usize);
        let d = p.rel_cfg.input_dim();
        let pg = psg4d_model::relation::tokens::PAIR_GEOM;
        let xs: Vec<f32> = (0..n * t * d)
            .map(|i| ((i * 53 % 97) as f32 / 48.0) - 1.0)
            .collect();
        let x = Tensor::from_vec(xs, (n, t, d), &dev).unwrap();
        let present = Tensor::ones((n, t), candle_core::DType::F32, &dev).unwrap();
        let pairs: Vec<(usize, usize)> = (0..n)
            .flat_map(|a| (0..n).filter(move |&b| b != a).map(move |b| (a, b)))
            .take(pairs_n)
            .collect();
        let gs: Vec<f32> = (0..pairs_n * t * pg)
            .map(|i| {
                if i % pg == pg - 1 {
                    1.0
                } else {
                    ((i * 37 % 101) as f32 / 50.0) - 1.0
                }
            })
            .collect();
        let g = Tensor::from_vec(gs, (pairs_n, t, pg), &dev).unwrap();
        if let psg4d_model::relation::RelNet::Former(m) = &p.rel {
            let base = common::reset_peak();
            let t0 = Instant::now();
            let h = m.encode(&x, &present).unwrap();
            println!(
                "30 s window close: encoding the {n} objects alone: {:.2} s, peak heap {:.0} MiB ({:?})",
                t0.elapsed().as_secs_f64(),
                common::peak_since(base) as f64 / 1048576.0,
                h.dims()
            );
        }
        let base = common::reset_peak();
        let t0 = Instant::now();
        p.rel.forward(&x, &present, &pairs, &g).unwrap();
        println!(
            "30 s window close (relation model, {pairs_n} pairs x {t} frames): {:.2} s, peak heap {:.0} MiB",
            t0.elapsed().as_secs_f64(),
            common::peak_since(base) as f64 / 1048576.0
        );
    }
    // Online: memory over a short and a 3x longer stream.
    for frames in [150, 450] {
        let v = video(
            &tmp.path().join(format!("online{frames}")),
            160,
            120,
            frames,
        );
        let base = common::reset_peak();
        let mut online = Online::new(&p, 75, v.id()).unwrap();
        let t0 = Instant::now();
        let mut held = 0;
        for t in 0..v.num_frames() {
            online.frame(&v, t).unwrap();
            held = held.max(online.held_frames());
        }
        online.finish(&v, v.num_frames()).unwrap();
        println!(
            "psg4d run (online, 5 s windows) over {frames} frames at 160x120: {:.1} frames/s, peak heap {:.0} MiB, at most {held} tube frames held",
            frames as f64 / t0.elapsed().as_secs_f64(),
            common::peak_since(base) as f64 / 1048576.0
        );
    }
}
