//! Stage-1 inference speed, measured in one run:
//! `cargo bench -p psg4d-model --bench seg`
//!
//! `cpu_small()` on 320×240 RGB-D frames of a simulated `hoi` video
//! (resized to the model's input, panoptic output at 320×240, tracking),
//! frames per second with a per-part breakdown and peak heap; then one
//! forward pass of the paper-sized network (ResNet-101 dual, 100 queries,
//! 9 decoder layers at 480×640, the multi-scale deformable-attention pixel
//! decoder with 6 encoder layers), and the same with the light FPN.
//! Weights are random: speed does not depend on them.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use psg4d_model::stage1::config::{PixelDecoderKind, SegConfig};
use psg4d_model::stage1::data::inputs;
use psg4d_model::stage1::model::SegModel;
use psg4d_model::stage1::panoptic::{panoptic, PanopticConfig};
use psg4d_model::tracker::{Segment, Tracker, TrackerConfig};
use std::time::{Duration, Instant};

mod common;

#[global_allocator]
static A: common::Counting = common::Counting;

fn main() {
    psg4d_model::kernels::retain_freed_memory();
    let dev = Device::Cpu;
    let d = tempfile::tempdir().unwrap();
    let sim = psg4d_sim::SimConfig {
        preset: psg4d_sim::Preset::Hoi,
        videos: 1,
        frames: 60,
        width: 320,
        height: 240,
        fps: 15.0,
        seed: 5,
        splits: vec![("test".into(), 1.0)],
        scene: None,
        scene_every: None,
        sensor: None,
        sensors: Vec::new(),
        scenes: Default::default(),
    };
    psg4d_sim::simulate(
        &sim,
        psg4d_sim::write::OutLayout::Native,
        d.path(),
        &psg4d_data::Silent,
    )
    .unwrap();
    let ds = psg4d_data::open_dataset(d.path(), None).unwrap();
    let video = ds.video("hoi_test_0000").unwrap();
    let vocab = ds.vocabulary().clone();
    let cfg = SegConfig::cpu_small(vocab.num_categories());
    let vm = VarMap::new();
    let model = SegModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
    let pcfg = PanopticConfig {
        score: 0.0,
        overlap: 0.0,
        ..PanopticConfig::default()
    };
    let is_stuff = |c: usize| vocab.category_name(c).is_some_and(|n| vocab.is_stuff(n));
    let mut tracker = Tracker::new(TrackerConfig::default());
    let mut parts = [Duration::ZERO; 6];
    let base = common::reset_peak();
    let t_all = Instant::now();
    let n = video.num_frames();
    for t in 0..n {
        let t0 = Instant::now();
        let (rgb, depth) = inputs(video.as_ref(), t, &cfg).unwrap();
        let [h, w] = cfg.input_size;
        let r = Tensor::from_vec(rgb, (1, 3, h, w), &dev).unwrap();
        let dd = Tensor::from_vec(depth, (1, 2, h, w), &dev).unwrap();
        parts[0] += t0.elapsed();
        let (out, p) = model.forward_profiled(&r, &dd).unwrap();
        for k in 0..3 {
            parts[k + 1] += p[k];
        }
        let t1 = Instant::now();
        let segs = panoptic(&out, 0, 240, 320, &pcfg, &is_stuff).unwrap();
        parts[4] += t1.elapsed();
        let t2 = Instant::now();
        let segs: Vec<Segment> = segs
            .into_iter()
            .map(|s| Segment {
                mask: psg4d_core::Rle::encode_row_major(
                    240,
                    320,
                    &s.mask.iter().map(|&b| b as u8).collect::<Vec<_>>(),
                )
                .unwrap(),
                category: vocab.category_name(s.class).unwrap().to_string(),
                score: s.score,
                embedding: s.embedding,
                centroid: None,
            })
            .collect();
        tracker.step(t, segs);
        parts[5] += t2.elapsed();
    }
    let total = t_all.elapsed();
    let peak = common::peak_since(base);
    let names = [
        "read + resize",
        "backbones + SA-Gates",
        "pixel decoder",
        "transformer decoder",
        "post-processing",
        "tracker",
    ];
    println!("cpu_small() on {n} frames of 320x240 (input {:?}, {} threads): {:.1} frames/s, peak heap {:.0} MiB", cfg.input_size, rayon_threads(), n as f64 / total.as_secs_f64(), peak as f64 / 1048576.0);
    for (name, p) in names.iter().zip(parts) {
        println!(
            "  {name:<22} {:7.2} ms/frame",
            p.as_secs_f64() * 1e3 / n as f64
        );
    }
    for kind in [PixelDecoderKind::MsDeformAttn, PixelDecoderKind::Fpn] {
        let mut paper = SegConfig::paper(vocab.num_categories());
        paper.pixel_decoder = kind;
        let vm = VarMap::new();
        let big = SegModel::new(&paper, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
        let params: usize = vm.all_vars().iter().map(|v| v.elem_count()).sum();
        let [h, w] = paper.input_size;
        let r = Tensor::randn(0f32, 1.0, (1, 3, h, w), &dev).unwrap();
        let dd = Tensor::rand(0f32, 1.0, (1, 2, h, w), &dev).unwrap();
        let t0 = Instant::now();
        let (out, p) = big.forward_profiled(&r, &dd).unwrap();
        let s = t0.elapsed().as_secs_f64();
        assert_eq!(out.predictions.len(), 10);
        println!(
            "paper() with the {} pixel decoder ({:.1} M parameters) at {h}x{w}: {s:.2} s per frame (backbones {:.2} s, pixel decoder {:.2} s, transformer decoder {:.2} s)",
            match kind {
                PixelDecoderKind::MsDeformAttn => "deformable-attention",
                PixelDecoderKind::Fpn => "FPN",
            },
            params as f64 / 1e6,
            p[0].as_secs_f64(),
            p[1].as_secs_f64(),
            p[2].as_secs_f64()
        );
    }
}

fn rayon_threads() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}
