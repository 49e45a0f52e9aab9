//! `psg4d run` on long streams: peak heap and per-frame latency.
//!
//! `cargo bench -p psg4d-cli --bench run`
//! (after `--`: `--frames 1000,20000`, `--window 30s`, `--model DIR` or
//! `--untrained`, `--size 64x48`, `--source-frames 90`, `--per-window`;
//! without the `--bench` that `cargo bench` passes, as under `cargo test
//! --benches`, it is a smoke run of 40 and 80 frames in 1 s windows)
//!
//! Streams 1 000 and then 20 000 frames through the loop `psg4d run` uses
//! (`src/drive.rs`, included here: stage 1 and the tracker per frame, the
//! relation model per window, the bridge with the rule planner emitting
//! actions and a transcript into files) and prints each stream's peak heap
//! (a counting allocator) above the heap at its start and in all, the
//! peak so far at 1 000, 2 000, 5 000, 10 000, 20 000 frames, the ratio of
//! the two streams' peaks, and the median and p99 per-frame latency of the
//! first and the last 1 000 frames. `--per-window` adds each window's peak
//! over its frames and over the frame that closes it (the relation model).
//!
//! The long stream is not simulated to disk: a 90-frame simulated video
//! (the robot-demo scene, 64×48, 15 fps) is opened as a live source folder
//! ([`StreamVideo`]: its `wait` and its PNG readers serve every frame) and
//! looped, frame `t` being the folder's frame `t mod 90`; a 30 s window is
//! 5 loops, so every window sees the same frames and any growth from one
//! window to the next is the program's. The model is the shipped
//! `models/demo` with its stage 1 run at the frame size (64×48 instead of
//! 320×256: a fast model that still finds this scene's people, bottles and
//! floor and tracks them), or `--model DIR`, or with `--untrained` a seeded
//! untrained one with the tiny stage-1 shape of `tests/it/train.rs` (score
//! thresholds at 0 so that it finds segments at all; it finds about one).
//! A warm-up stream of one window and a frame runs first, so that one-time
//! allocations (thread pools, per-thread matrix scratch) fall outside the
//! measured streams; "in all" still counts them.

#[path = "../../psg4d-model/benches/common/mod.rs"]
mod common;
#[path = "../src/drive.rs"]
mod drive;

use psg4d_agent::{Bridge, BridgeOptions};
use psg4d_data::stream::{StreamEnd, StreamVideo};
use psg4d_data::Video;
use psg4d_model::pipeline::Pipeline;
use psg4d_sim::{self as sim, write::OutLayout, Preset, Scene, SimConfig};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

#[global_allocator]
static A: common::Counting = common::Counting;

const FPS: f64 = 15.0;
/// Frames at each end of a stream whose latencies are summarised.
const EDGE: usize = 1000;

/// A live source folder played in a loop up to `total` frames.
struct Looping<'a> {
    inner: &'a StreamVideo,
    n: u32,
    total: u32,
    ready: AtomicU32,
}

impl Looping<'_> {
    fn wait(&self, t: u32) -> Option<StreamEnd> {
        if t >= self.total {
            return Some(StreamEnd::Marker);
        }
        let why = self.inner.wait(
            t % self.n,
            Duration::from_secs(10),
            Duration::from_millis(1),
        );
        if why.is_none() {
            self.ready.fetch_max(t + 1, Ordering::SeqCst);
        }
        why
    }
}

impl Video for Looping<'_> {
    fn id(&self) -> &str {
        self.inner.id()
    }
    fn num_frames(&self) -> u32 {
        self.ready.load(Ordering::SeqCst)
    }
    fn size(&self) -> (u32, u32) {
        self.inner.size()
    }
    fn fps(&self) -> Option<f64> {
        self.inner.fps()
    }
    fn rgb(&self, t: u32) -> psg4d_data::Result<psg4d_data::frame::RgbImage> {
        self.inner.rgb(t % self.n)
    }
    fn depth(&self, t: u32) -> psg4d_data::Result<psg4d_data::frame::DepthMap> {
        self.inner.depth(t % self.n)
    }
    fn camera(&self, t: u32) -> psg4d_data::Result<psg4d_data::frame::Camera> {
        self.inner.camera(t % self.n)
    }
    fn panoptic(&self, t: u32) -> psg4d_data::Result<psg4d_data::frame::PanopticMap> {
        self.inner.panoptic(t % self.n)
    }
}

fn untrained_model(dir: &Path, vocab: &psg4d_core::Vocabulary, o: &Opts) {
    use psg4d_model::relation::{infer::RelInferConfig, RelConfig, RelVariant};
    use psg4d_model::stage1::config::{PixelDecoderKind, ResNetDepth, SegConfig};
    let classes = vocab.num_categories();
    let seg = SegConfig {
        name: "tiny".into(),
        depth: ResNetDepth::R18,
        width: 0.125,
        use_depth: true,
        pixel_decoder: PixelDecoderKind::Fpn,
        encoder_layers: 0,
        hidden_dim: 32,
        num_queries: 8,
        decoder_layers: 2,
        heads: 2,
        ffn_dim: 32,
        num_classes: classes,
        input_size: [o.height as usize, o.width as usize],
        max_depth: 4.0,
    };
    let mut settings = psg4d_model::stage1::TrainConfig::default();
    settings.panoptic.score = 0.0;
    settings.panoptic.overlap = 0.0;
    settings.tracker.start_score = 0.0;
    let rel = RelConfig::new(RelVariant::Full, 32, classes, vocab.predicates().len());
    psg4d_model::pipeline::write_untrained(
        dir,
        &seg,
        &settings,
        &rel,
        &RelInferConfig::default(),
        vocab,
        0,
        &psg4d_model::Device::Cpu,
    )
    .unwrap();
}

/// `models/demo` with its stage 1 run at the frame size.
fn small_demo(dir: &Path, o: &Opts) {
    let from = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/demo");
    for f in [
        "config.json",
        "model.safetensors",
        "seg/config.json",
        "seg/model.safetensors",
    ] {
        std::fs::create_dir_all(dir.join(f).parent().unwrap()).unwrap();
        std::fs::copy(from.join(f), dir.join(f)).unwrap();
    }
    let cp = dir.join("seg/config.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cp).unwrap()).unwrap();
    v["model"]["input_size"] = serde_json::json!([o.height, o.width]);
    std::fs::write(&cp, v.to_string()).unwrap();
}

fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q).round() as usize]
}

struct Run {
    /// Heap when the stream started.
    base: usize,
    peak: usize,
    checkpoints: Vec<(u32, usize)>,
    windows: Vec<(usize, usize)>,
    first: Vec<f64>,
    last: VecDeque<f64>,
    held: usize,
    summary: String,
}

fn stream(p: &Pipeline, src: &StreamVideo, frames: u32, o: &Opts, out: &Path) -> Run {
    let video = Looping {
        inner: src,
        n: o.source_frames,
        total: frames,
        ready: AtomicU32::new(0),
    };
    let opts = BridgeOptions {
        transcript: Some(out.join(format!("transcript_{frames}.jsonl"))),
        ..BridgeOptions::offline(
            &out.join(format!("actions_{frames}.jsonl"))
                .display()
                .to_string(),
            o.window_s,
        )
    };
    let window_frames = ((o.window_s * FPS).round() as u32).max(1);
    // Bounded records: the first and the last EDGE latencies.
    let mut first = Vec::with_capacity(EDGE);
    let mut last = VecDeque::with_capacity(EDGE);
    let mut checkpoints = Vec::with_capacity(16);
    let mut windows = Vec::with_capacity(if o.per_window { 4096 } else { 0 });
    let mut held = 0;
    // The peak restarts at each window's end when per-window peaks are
    // asked for; `top` keeps the stream's (absolute counter values).
    let base = common::reset_peak();
    let mut top = base;
    let mut frames_peak = 0;
    let bridge = Bridge::new(&opts).unwrap();
    let settings = drive::Settings {
        fps: FPS,
        window_frames,
        graphs: None,
    };
    let sum = drive::drive(
        p,
        &video,
        &mut |t| video.wait(t),
        &settings,
        bridge,
        &mut |f| {
            if first.len() < EDGE {
                first.push(f.ms);
            }
            if last.len() == EDGE {
                last.pop_front();
            }
            last.push_back(f.ms);
            held = held.max(f.held);
            let n = f.t + 1;
            let now = common::peak_since(0);
            if n == 1000 || n == 2000 || n == 5000 || n % 10000 == 0 {
                checkpoints.push((n, top.max(now) - base));
            }
            // Per window: the peak over its frames before the last, then
            // the peak of the frame that closes it (the relation model).
            if o.per_window && (n + 1) % window_frames == 0 {
                top = top.max(now);
                frames_peak = now - base;
                common::reset_peak();
            }
            if o.per_window && n % window_frames == 0 {
                top = top.max(now);
                windows.push((frames_peak, now - base));
                common::reset_peak();
            }
        },
        &mut |_| {},
        &mut drive::Quiet,
    )
    .unwrap();
    let peak = top.max(common::peak_since(0)) - base;
    Run {
        base,
        peak,
        checkpoints,
        windows,
        first,
        last,
        held,
        summary: format!(
            "{} frames ({:?}), latency mean {:.2} ms, max {:.1} ms; {}",
            sum.frames, sum.end, sum.mean_ms, sum.max_ms, sum.bridge
        ),
    }
}

fn mib(b: usize) -> f64 {
    b as f64 / 1048576.0
}

struct Opts {
    frames: Vec<u32>,
    window_s: f64,
    model: Option<PathBuf>,
    untrained: bool,
    width: u32,
    height: u32,
    source_frames: u32,
    per_window: bool,
}

fn opts() -> Opts {
    let mut o = Opts {
        frames: vec![1000, 20000],
        window_s: 30.0,
        model: None,
        untrained: false,
        width: 64,
        height: 48,
        source_frames: 90,
        per_window: false,
    };
    // `cargo bench` passes --bench; `cargo test --benches` does not, and
    // then a short smoke run only checks that the bench still works.
    if !std::env::args().any(|a| a == "--bench") {
        o.frames = vec![40, 80];
        o.window_s = 1.0;
    }
    let mut args = std::env::args().skip(1);
    let num = |v: Option<String>, what: &str| -> u32 {
        v.and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("{what}: expected a number"))
    };
    while let Some(a) = args.next() {
        match a.as_str() {
            "--frames" => {
                o.frames = args
                    .next()
                    .expect("--frames A,B")
                    .split(',')
                    .map(|x| num(Some(x.into()), "--frames"))
                    .collect()
            }
            "--window" => {
                let v = args.next().expect("--window SECONDS");
                o.window_s = v.trim_end_matches('s').parse().expect("--window: seconds");
            }
            "--model" => o.model = Some(args.next().expect("--model DIR").into()),
            "--untrained" => o.untrained = true,
            "--size" => {
                let v = args.next().expect("--size WxH");
                let (w, h) = v.split_once('x').expect("--size WxH");
                (o.width, o.height) =
                    (num(Some(w.into()), "--size"), num(Some(h.into()), "--size"));
            }
            "--source-frames" => o.source_frames = num(args.next(), "--source-frames"),
            "--per-window" => o.per_window = true,
            _ => {}
        }
    }
    o
}

fn main() {
    let o = opts();
    let tmp = tempfile::tempdir().unwrap();
    let cfg = SimConfig {
        preset: Preset::Gta,
        videos: 1,
        frames: o.source_frames,
        width: o.width,
        height: o.height,
        fps: FPS,
        seed: 0,
        splits: vec![("demo".into(), 1.0)],
        scene: Some(Scene::DrinkDrop),
        scene_every: None,
        sensor: None,
        sensors: Vec::new(),
        scenes: Default::default(),
    };
    let data = tmp.path().join("sim");
    sim::simulate(&cfg, OutLayout::Native, &data, &psg4d_data::Silent).unwrap();
    let vocab = psg4d_data::open_dataset(&data, None)
        .unwrap()
        .vocabulary()
        .clone();
    let model = o.model.clone().unwrap_or_else(|| {
        let d = tmp.path().join("model");
        if o.untrained {
            untrained_model(&d, &vocab, &o);
        } else {
            small_demo(&d, &o);
        }
        d
    });
    let p = Pipeline::load(&model, &psg4d_model::Device::Cpu).unwrap();
    let src = StreamVideo::open(&data.join("gta_demo_0000"), Duration::from_secs(1)).unwrap();
    println!(
        "psg4d run loop, {}x{} frames looped from {}, {} s windows at {FPS} fps, model {}, {} threads; heap with the model loaded {:.1} MiB",
        o.width,
        o.height,
        o.source_frames,
        o.window_s,
        if o.model.is_some() {
            model.display().to_string()
        } else if o.untrained {
            "untrained tiny".into()
        } else {
            format!("models/demo at {}x{}", o.width, o.height)
        },
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        mib(common::reset_peak())
    );
    let warm = stream(
        &p,
        &src,
        (o.window_s * FPS).round() as u32 + 1,
        &o,
        tmp.path(),
    );
    println!(
        "warm-up: {}; peak heap {:.2} MiB",
        warm.summary,
        mib(warm.peak)
    );
    let mut peaks = Vec::new();
    for &n in &o.frames {
        let r = stream(&p, &src, n, &o, tmp.path());
        let last: Vec<f64> = r.last.iter().copied().collect();
        println!(
            "{n:>6} frames: peak heap {:.2} MiB above the {:.2} MiB at its start ({:.2} MiB in all; so far at {}); at most {} tube frames held; first {} frames median {:.2} ms p99 {:.2} ms, last {} median {:.2} ms p99 {:.2} ms; {}",
            mib(r.peak),
            mib(r.base),
            mib(r.base + r.peak),
            r.checkpoints
                .iter()
                .map(|(k, b)| format!("{k}: {:.2}", mib(*b)))
                .collect::<Vec<_>>()
                .join(", "),
            r.held,
            r.first.len(),
            quantile(&r.first, 0.5),
            quantile(&r.first, 0.99),
            last.len(),
            quantile(&last, 0.5),
            quantile(&last, 0.99),
            r.summary
        );
        if o.per_window {
            println!(
                "        peak heap per window, MiB (its frames / the frame closing it): {}",
                r.windows
                    .iter()
                    .map(|(f, c)| format!("{:.1}/{:.1}", mib(*f), mib(*c)))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
        }
        peaks.push((n, r.peak, r.base + r.peak));
    }
    if let [(a, pa, aa), .., (b, pb, ab)] = peaks[..] {
        println!(
            "peak heap ratio {b}/{a} frames: {:.3} ({:+.1} %) above the start, {:.3} ({:+.1} %) in all",
            pb as f64 / pa as f64,
            (pb as f64 / pa as f64 - 1.0) * 100.0,
            ab as f64 / aa as f64,
            (ab as f64 / aa as f64 - 1.0) * 100.0
        );
    }
}
