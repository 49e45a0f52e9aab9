//! `psg4d eval`'s engine against a straightforward decode-every-mask
//! evaluator, on the same generated files, in one run:
//! `cargo bench -p psg4d-eval --bench eval`
//!
//! The set (defaults follow the issue; `PSG4D_BENCH_VIDEOS` / `PSG4D_BENCH_FRAMES`
//! shrink it): 50 videos × 300 frames at 640×480, 30 entities (moving
//! ellipses, each visible on a stretch of the video), 40 ground-truth and
//! 100 predicted relations per video. Both evaluators read and parse the JSON
//! files, go over videos in parallel (rayon) and must agree on every record.
//! Peak memory is the heap high-water mark of each phase, measured by a
//! counting allocator.

use psg4d_core::{
    read_scene_graph, write_scene_graph, Entity, Mask, MaskTube, Modality, Relation, Rle,
    SceneGraph4D, Span, Vocabulary,
};
use psg4d_eval::{evaluate_video, stage1_video, GtRecord, Protocol};
use rayon::prelude::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

struct Counting;
static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = System.alloc(l);
        if !p.is_null() {
            let now = CURRENT.fetch_add(l.size(), Ordering::Relaxed) + l.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l);
        CURRENT.fetch_sub(l.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

fn reset_peak() -> usize {
    let now = CURRENT.load(Ordering::Relaxed);
    PEAK.store(now, Ordering::Relaxed);
    now
}

fn mib(b: usize) -> f64 {
    b as f64 / (1024.0 * 1024.0)
}

const H: u32 = 480;
const W: u32 = 640;
const THINGS: [&str; 8] = [
    "person", "car", "bottle", "cup", "bag", "chair", "dog", "box",
];
const STUFF: [&str; 2] = ["floor", "wall"];
const PREDICATES: [&str; 10] = [
    "holding",
    "on",
    "next to",
    "looking at",
    "carrying",
    "sitting on",
    "in front of",
    "behind",
    "walking toward",
    "drinking from",
];

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn below(&mut self, n: usize) -> usize {
        ((self.next() * n as f64) as usize).min(n - 1)
    }
}

/// A filled ellipse as a column-major RLE, built from per-column runs.
fn ellipse(cx: f64, cy: f64, rx: f64, ry: f64) -> Rle {
    let mut ones = Vec::new();
    let x0 = (cx - rx).ceil().max(0.0) as u32;
    let x1 = ((cx + rx).floor() as i64).min(W as i64 - 1);
    for x in x0 as i64..=x1 {
        let t = (x as f64 - cx) / rx;
        let h = ry * (1.0 - t * t).max(0.0).sqrt();
        let y0 = (cy - h).ceil().max(0.0) as u64;
        let y1 = ((cy + h).floor() + 1.0).clamp(0.0, H as f64) as u64;
        if y1 > y0 {
            let base = x as u64 * H as u64;
            ones.push((base + y0, base + y1));
        }
    }
    Rle::from_intervals(H, W, &ones)
}

struct Track {
    start: u32,
    end: u32,
    c: (f64, f64),
    v: (f64, f64),
    r: (f64, f64),
}

fn tube(t: &Track, shift: (f64, f64), scale: f64) -> MaskTube {
    let mut out = MaskTube::new();
    for f in t.start..t.end {
        let k = (f - t.start) as f64;
        let cx = t.c.0 + t.v.0 * k + shift.0;
        let cy = t.c.1 + t.v.1 * k + shift.1;
        out.push(
            f,
            Mask::Pixels(ellipse(cx, cy, t.r.0 * scale, t.r.1 * scale)),
        )
        .unwrap();
    }
    out
}

fn video(i: usize, frames: u32) -> (SceneGraph4D, SceneGraph4D) {
    let mut rng = Lcg(0x5eed ^ (i as u64 * 7919));
    let vocab = Vocabulary::from_strs(&THINGS, &STUFF, &PREDICATES);
    let id = format!("bench_{i:03}");
    let mut gt = SceneGraph4D::new(&id, frames, H, W, Modality::Rgbd, vocab.clone());
    let mut pred = SceneGraph4D::new(&id, frames, H, W, Modality::Rgbd, vocab);
    let mut spans = Vec::new();
    for e in 0..30u32 {
        let len = frames / 3 + rng.below((frames / 2) as usize) as u32;
        let start = rng.below((frames - len + 1) as usize) as u32;
        let t = Track {
            start,
            end: start + len,
            c: (40.0 + rng.next() * 560.0, 40.0 + rng.next() * 400.0),
            v: ((rng.next() - 0.5) * 1.0, (rng.next() - 0.5) * 0.6),
            r: (15.0 + rng.next() * 60.0, 15.0 + rng.next() * 60.0),
        };
        let cat = if e < 26 {
            THINGS[rng.below(THINGS.len())]
        } else {
            STUFF[rng.below(STUFF.len())]
        };
        spans.push((start, start + len - 1));
        gt.entities
            .push(Entity::new(e + 1, cat, tube(&t, (0.0, 0.0), 1.0)));
        // One prediction in five is far off; the rest are close.
        let (shift, scale) = if rng.below(5) == 0 {
            ((30.0 + rng.next() * 20.0, 25.0), 0.6)
        } else {
            (
                (rng.next() * 6.0 - 3.0, rng.next() * 6.0 - 3.0),
                0.92 + rng.next() * 0.16,
            )
        };
        let mut p = Entity::new(e + 101, cat, tube(&t, shift, scale));
        p.score = Some(0.5 + 0.5 * rng.next());
        pred.entities.push(p);
    }
    let span_of = |a: usize, b: usize| -> Option<(u32, u32)> {
        let (s, e) = (spans[a].0.max(spans[b].0), spans[a].1.min(spans[b].1));
        (s <= e).then_some((s, e))
    };
    let mut triplets = Vec::new();
    while gt.relations.len() < 40 {
        let (a, b) = (rng.below(30), rng.below(30));
        let Some((s, e)) = (a != b).then(|| span_of(a, b)).flatten() else {
            continue;
        };
        let p = PREDICATES[rng.below(PREDICATES.len())];
        triplets.push((a, b, p, s, e));
        gt.relations.push(Relation::new(
            a as u32 + 1,
            b as u32 + 1,
            p,
            vec![Span::new(s, e)],
        ));
    }
    let mut rels = Vec::new();
    for _ in 0..100 {
        let r = if rng.below(2) == 0 {
            // A ground-truth triplet, its span trimmed or stretched.
            let (a, b, p, s, e) = triplets[rng.below(triplets.len())];
            let s2 = s.saturating_sub(rng.below(10) as u32);
            let e2 = (e + rng.below(10) as u32).min(frames - 1);
            Relation::new(a as u32 + 101, b as u32 + 101, p, vec![Span::new(s2, e2)])
        } else {
            let (a, b) = (rng.below(30), (rng.below(29) + 1) % 30);
            let (s, e) = span_of(a, b).unwrap_or((0, frames - 1));
            let p = PREDICATES[rng.below(PREDICATES.len())];
            Relation::new(a as u32 + 101, b as u32 + 101, p, vec![Span::new(s, e)])
        };
        rels.push((rng.next(), r));
    }
    rels.sort_by(|a, b| b.0.total_cmp(&a.0));
    for (score, mut r) in rels {
        r.score = Some(score);
        pred.relations.push(r);
    }
    (gt, pred)
}

/// Volume IoU by decoding both masks of every frame to full images.
fn dense_viou(a: &MaskTube, b: &MaskTube) -> f64 {
    let n = (H * W) as usize;
    let (mut inter, mut union) = (0u64, 0u64);
    let mut frames: Vec<u32> = a.frames().iter().chain(b.frames()).copied().collect();
    frames.sort_unstable();
    frames.dedup();
    let empty = vec![0u8; n];
    for f in frames {
        let da = a.get(f).map(decode).unwrap_or_else(|| empty.clone());
        let db = b.get(f).map(decode).unwrap_or_else(|| empty.clone());
        for (x, y) in da.iter().zip(&db) {
            inter += (x & y) as u64;
            union += (x | y) as u64;
        }
    }
    if union == 0 {
        0.0
    } else {
        inter as f64 / union as f64
    }
}

fn decode(m: &Mask) -> Vec<u8> {
    match m {
        Mask::Pixels(r) => r.decode_column_major(),
        Mask::Points(_) => unreachable!("the bench is pixel masks only"),
    }
}

/// The paper protocol (§3.1), written the obvious way: every candidate pair's
/// tubes are decoded and compared afresh.
fn naive_video(ks: &[usize], gt: &SceneGraph4D, pred: &SceneGraph4D) -> Vec<GtRecord> {
    let kmax = ks.iter().copied().max().unwrap_or(0);
    let ge = |id: u32| gt.entities.iter().find(|e| e.id == id).unwrap();
    let pe = |id: u32| pred.entities.iter().find(|e| e.id == id).unwrap();
    let mut out = Vec::new();
    for (gi, g) in gt.relations.iter().enumerate() {
        let (gs, go) = (ge(g.subject), ge(g.object));
        let mut rec = GtRecord {
            video: gt.video_id.clone(),
            index: gi as u32,
            predicate: g.predicate.clone(),
            soft: vec![0.0; ks.len()],
            hit: vec![false; ks.len()],
            weak: Vec::new(),
            soft_weak: Vec::new(),
            rank: None,
        };
        for (rank, r) in pred.relations.iter().take(kmax).enumerate() {
            let (ps, po) = (pe(r.subject), pe(r.object));
            if r.predicate != g.predicate
                || ps.category != gs.category
                || po.category != go.category
            {
                continue;
            }
            if dense_viou(&ps.tube, &gs.tube) <= 0.5 || dense_viou(&po.tube, &go.tube) <= 0.5 {
                continue;
            }
            let t = psg4d_core::temporal_iou(&r.spans, &g.spans);
            for (ki, &k) in ks.iter().enumerate() {
                if rank < k {
                    rec.soft[ki] = rec.soft[ki].max(t);
                    rec.hit[ki] |= t >= 0.5;
                }
            }
        }
        out.push(rec);
    }
    out
}

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn paths(dir: &Path, n: usize) -> Vec<(PathBuf, PathBuf)> {
    (0..n)
        .map(|i| {
            (
                dir.join(format!("gt/bench_{i:03}.json")),
                dir.join(format!("pred/bench_{i:03}.json")),
            )
        })
        .collect()
}

fn main() {
    let videos = env("PSG4D_BENCH_VIDEOS", 50);
    let frames = env("PSG4D_BENCH_FRAMES", 300) as u32;
    let ks = [20, 50, 100];
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("gt")).unwrap();
    std::fs::create_dir_all(dir.path().join("pred")).unwrap();
    let files = paths(dir.path(), videos);
    let t = Instant::now();
    files.par_iter().enumerate().for_each(|(i, (g, p))| {
        let (gt, pred) = video(i, frames);
        write_scene_graph(g, &gt).unwrap();
        write_scene_graph(p, &pred).unwrap();
    });
    let bytes: u64 = files
        .iter()
        .map(|(g, p)| std::fs::metadata(g).unwrap().len() + std::fs::metadata(p).unwrap().len())
        .sum();
    println!(
        "generated {videos} videos × {frames} frames at {W}×{H} ({:.1} MiB of JSON) in {:.1} s",
        bytes as f64 / 1048576.0,
        t.elapsed().as_secs_f64()
    );
    let threads = rayon::current_num_threads();

    let base = reset_peak();
    let t = Instant::now();
    let fast: Vec<Vec<GtRecord>> = files
        .par_iter()
        .map(|(g, p)| {
            let (gt, pred) = (read_scene_graph(g).unwrap(), read_scene_graph(p).unwrap());
            evaluate_video(Protocol::Psg4d, &ks, &gt, Some(&pred))
                .unwrap()
                .0
        })
        .collect();
    let fast_s = t.elapsed().as_secs_f64();
    let fast_peak = PEAK.load(Ordering::Relaxed) - base;

    let base = reset_peak();
    let t = Instant::now();
    let _s1: Vec<_> = files
        .par_iter()
        .map(|(g, p)| {
            let (gt, pred) = (read_scene_graph(g).unwrap(), read_scene_graph(p).unwrap());
            stage1_video(&gt, Some(&pred)).unwrap()
        })
        .collect();
    let s1_s = t.elapsed().as_secs_f64();
    let s1_peak = PEAK.load(Ordering::Relaxed) - base;

    let base = reset_peak();
    let t = Instant::now();
    let slow: Vec<Vec<GtRecord>> = files
        .par_iter()
        .map(|(g, p)| {
            let (gt, pred) = (read_scene_graph(g).unwrap(), read_scene_graph(p).unwrap());
            naive_video(&ks, &gt, &pred)
        })
        .collect();
    let slow_s = t.elapsed().as_secs_f64();
    let slow_peak = PEAK.load(Ordering::Relaxed) - base;

    assert_eq!(fast, slow, "the two evaluators disagree");
    let matched: usize = fast.iter().flatten().filter(|r| r.soft[2] > 0.0).count();
    let total: usize = fast.iter().map(Vec::len).sum();
    println!("{total} ground-truth relations, {matched} matched at K=100; both evaluators agree on every record ({threads} threads)");
    println!(
        "psg4d eval (R@K, RLE IoUs cached per pair): {fast_s:8.2} s   peak heap {:7.1} MiB",
        mib(fast_peak)
    );
    println!(
        "decode-every-mask evaluator:               {slow_s:8.2} s   peak heap {:7.1} MiB",
        mib(slow_peak)
    );
    println!("speed-up: {:.1}× (target ≥ 20×)", slow_s / fast_s);
    println!(
        "stage-1 metrics (PQ, VPQ, IDF1) alone:      {s1_s:8.2} s   peak heap {:7.1} MiB",
        mib(s1_peak)
    );
}
