//! Mutated real files fed to every reader: scene graphs, GTA and HOI
//! annotations, NPY, NPZ, PNG (8 and 16 bit), BMP, JPEG, safetensors, and
//! robot recordings (rosbag2 MCAP and SQLite3, ROS 1 bags).
//! Seeded mutations (bit flips, special bytes, truncation, deleted and
//! duplicated ranges, huge numbers); a reader may return any error but
//! must not panic, hang or take more heap than a fixed ceiling.
//!
//! CI runs `PSG4D_FUZZ_CASES` cases per reader (default 2000); the ignored
//! `fuzz_long` runs 10^6 cases in all:
//! `cargo test -p psg4d-cli --test heap fuzz -- --ignored --nocapture`.

use psg4d_core::{parse_scene_graph, validate, SceneGraph4D};
use psg4d_data::arrays::{ids_from_npy, npy_bytes, npy_limit, npz_member};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::common::peak;
use psg4d_core::Rng;

/// No mutated input of these few-kB files may make a reader take more.
const HEAP_CEILING: usize = 64 << 20;
/// Nor take longer than this for one case.
const TIME_CEILING: Duration = Duration::from_secs(10);

/// One to four seeded mutations of `seed`.
fn mutate(seed: &[u8], rng: &mut Rng) -> Vec<u8> {
    const SPECIAL: &[u8] = b"\x00\xff\x7f\x80\x01 9-\"[{},:.e";
    const HUGE: &[&[u8]] = &[
        b"99999999999999999999",
        b"4294967296",
        b"-1",
        b"1e308",
        b"NaN",
        b"65535",
        b"\xff\xff\xff\x7f",
    ];
    let mut b = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        let n = b.len();
        match rng.below(7) {
            0 if n > 0 => {
                let i = rng.below(n);
                b[i] ^= 1 << rng.below(8);
            }
            1 if n > 0 => {
                let i = rng.below(n);
                b[i] = SPECIAL[rng.below(SPECIAL.len())];
            }
            2 => b.truncate(rng.below(n + 1)),
            3 if n > 0 => {
                let i = rng.below(n);
                let j = (i + 1 + rng.below(64)).min(n);
                b.drain(i..j);
            }
            4 if n > 0 => {
                let i = rng.below(n);
                let j = (i + 1 + rng.below(256)).min(n);
                let copy = b[i..j].to_vec();
                let at = rng.below(n + 1);
                b.splice(at..at, copy);
            }
            5 => {
                let at = rng.below(n + 1);
                let h = HUGE[rng.below(HUGE.len())];
                let end = (at + rng.below(4)).min(n);
                b.splice(at..end, h.iter().copied());
            }
            _ if n > 0 => {
                // Overwrite 4 bytes with a little-endian extreme (binary headers).
                let i = rng.below(n);
                let v = [0u32, 1, 0x7fff_ffff, u32::MAX, 65_535][rng.below(5)].to_le_bytes();
                for (k, x) in v.iter().enumerate() {
                    if let Some(y) = b.get_mut(i + k) {
                        *y = *x;
                    }
                }
            }
            _ => {}
        }
    }
    b
}

type Reader<'a> = Box<dyn Fn(&[u8]) -> bool + 'a>;

/// A reader, the real file it starts from, and the name for the report.
struct Target<'a> {
    name: &'static str,
    seed: Vec<u8>,
    read: Reader<'a>,
}

fn graph_ok(g: &SceneGraph4D) {
    if validate(g).is_empty() {
        let _ = psg4d_eval::evaluate_video(psg4d_eval::Protocol::Psg4d, &[20], g, Some(g));
        let _ = psg4d_eval::evaluate_video(psg4d_eval::Protocol::Pvsg, &[20], g, Some(g));
    }
}

fn write(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).unwrap();
}

fn targets(root: &Path) -> Vec<Target<'static>> {
    let gta = root.join("gta");
    let hoi = root.join("hoi");
    let official = root.join("hoi-official");
    psg4d_data::fixtures::write_gta(&gta).unwrap();
    psg4d_data::fixtures::write_hoi(&hoi).unwrap();
    psg4d_data::fixtures::write_hoi_official(&official).unwrap();
    let ds = psg4d_data::open_dataset(&gta, None).unwrap();
    let id = ds.video_ids()[0].clone();
    let graph = ds.scene_graph(&id, true).unwrap();
    let (w, h) = (psg4d_data::fixtures::WIDTH, psg4d_data::fixtures::HEIGHT);
    let find = |dir: &Path, ext: &str| -> PathBuf {
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            let mut es: Vec<PathBuf> = std::fs::read_dir(&d)
                .unwrap()
                .map(|e| e.unwrap().path())
                .collect();
            es.sort();
            for p in es {
                if p.is_dir() {
                    stack.push(p);
                } else if p.extension().is_some_and(|e| e == ext) {
                    return p;
                }
            }
        }
        panic!("no .{ext} under {}", dir.display())
    };
    let scratch = root.join("scratch");
    std::fs::create_dir_all(&scratch).unwrap();
    let file = move |name: &str| scratch.join(name);
    let mut out: Vec<Target<'static>> = Vec::new();

    out.push(Target {
        name: "scene graph JSON",
        seed: psg4d_core::schema::to_json_bytes(&graph),
        read: Box::new(|b| {
            if let Ok(g) = parse_scene_graph(b, Path::new("g.json")) {
                graph_ok(&g);
            }
            true
        }),
    });
    // Annotations: the reader opens the dataset and reads every graph.
    for (name, root, ann) in [
        (
            "GTA annotation (sailvos3d.json)",
            gta.clone(),
            "sailvos3d.json",
        ),
        (
            "HOI annotation",
            hoi.clone(),
            psg4d_data::hoi::ANNOTATION_FILE,
        ),
        (
            "HOI official annotation",
            official.clone(),
            psg4d_data::hoi::ANNOTATION_FILE,
        ),
    ] {
        let path = root.join(ann);
        let seed = std::fs::read(&path).unwrap();
        out.push(Target {
            name,
            seed,
            read: Box::new(move |b| {
                write(&path, b);
                if let Ok(ds) = psg4d_data::open_dataset(&root, None) {
                    for id in ds.video_ids() {
                        if let Ok(g) = ds.scene_graph(&id, true) {
                            graph_ok(&g);
                        }
                    }
                }
                true
            }),
        });
    }
    let ids: Vec<u32> = (0..w * h).map(|i| i % 7 * 1000 + i % 3).collect();
    out.push(Target {
        name: "NPY",
        seed: npy_bytes(&[h as u64, w as u64], &ids),
        read: Box::new(|b| {
            let p = Path::new("a.npy");
            let _ = ids_from_npy(b, p);
            let _ = psg4d_data::arrays::floats_from_npy(b, p);
            true
        }),
    });
    let npz = find(&hoi.join("HOI4D_annotations"), "npz");
    let f = file("m.npz");
    out.push(Target {
        name: "NPZ",
        seed: std::fs::read(&npz).unwrap(),
        read: Box::new(move |b| {
            write(&f, b);
            if let Ok(Some(m)) = npz_member(&f, "array", npy_limit((w * h) as u64)) {
                let _ = ids_from_npy(&m, &f);
            }
            true
        }),
    });
    for (name, dir, ext, depth) in [
        ("PNG (8-bit RGB)", hoi.join("videos"), "png", false),
        (
            "PNG (16-bit depth)",
            hoi.join("HOI4D_depth_video"),
            "png",
            true,
        ),
        ("BMP", gta.join("images"), "bmp", false),
        ("JPEG", official.join("HOI4D_release"), "jpg", false),
    ] {
        let seed = std::fs::read(find(&dir, ext)).unwrap();
        let f = file(&format!("x.{ext}"));
        out.push(Target {
            name,
            seed,
            read: Box::new(move |b| {
                write(&f, b);
                if depth {
                    let _ = psg4d_data::frame::read_png16(&f, w, h, "depth");
                } else {
                    let _ = psg4d_data::frame::read_rgb(&f, w, h);
                }
                true
            }),
        });
    }
    // Robot recordings written by rosbags (crates/psg4d-data/tests/fixtures/ros):
    // the reader scans the file, chooses and pairs the streams, and decodes
    // every frame it found.
    let bags = Path::new(env!("CARGO_MANIFEST_DIR")).join("../psg4d-data/tests/fixtures/ros/bags");
    for (name, src, ext) in [
        ("rosbag2 MCAP (raw)", "mcap_raw/mcap_raw.mcap", "mcap"),
        (
            "rosbag2 MCAP (zstd chunks)",
            "mcap_zstd/mcap_zstd.mcap",
            "mcap",
        ),
        (
            "rosbag2 MCAP (JPEG, compressedDepth)",
            "mcap_jpeg/mcap_jpeg.mcap",
            "mcap",
        ),
        ("rosbag2 SQLite3", "sqlite_raw/sqlite_raw.db3", "db3"),
        ("ROS 1 bag (bz2 chunks)", "ros1_bz2.bag", "bag"),
        (
            "ROS 1 bag (lz4, PNG, compressedDepth)",
            "ros1_lz4.bag",
            "bag",
        ),
        // RealSense's layout: Depth Units, extrinsics, registration.
        ("RealSense bag (unaligned depth)", "realsense.bag", "bag"),
    ] {
        let f = file(&format!("r_{}.{ext}", name.len()));
        out.push(Target {
            name,
            seed: std::fs::read(bags.join(src)).unwrap(),
            read: Box::new(move |b| {
                use psg4d_data::Video;
                write(&f, b);
                let o = psg4d_data::ros::video::BagOptions::default();
                if let Ok(v) = psg4d_data::ros::video::BagVideo::open(&f, &o) {
                    for t in 0..v.num_frames() {
                        let _ = v.rgb(t);
                        let _ = v.depth(t);
                    }
                }
                true
            }),
        });
    }
    // Feature tubes as the relation stage caches them.
    let n = graph.num_frames as usize;
    let mut header = serde_json::Map::new();
    let mut at = 0usize;
    for e in &graph.entities {
        header.insert(
            format!("track_{}.features", e.id),
            serde_json::json!({"dtype": "F32", "shape": [n, 4], "data_offsets": [at, at + n * 16]}),
        );
        at += n * 16;
        header.insert(
            format!("track_{}.present", e.id),
            serde_json::json!({"dtype": "U8", "shape": [n], "data_offsets": [at, at + n]}),
        );
        at += n;
    }
    let h_text = serde_json::Value::Object(header).to_string();
    let mut st = (h_text.len() as u64).to_le_bytes().to_vec();
    st.extend_from_slice(h_text.as_bytes());
    st.extend((0..at).map(|i| (i % 251) as u8));
    let f = file("t.safetensors");
    out.push(Target {
        name: "safetensors",
        seed: st,
        read: Box::new(move |b| {
            write(&f, b);
            let _ = psg4d_model::tubes::load_features(&f, &graph);
            true
        }),
    });
    out
}

struct Tally {
    cases: usize,
    panics: Vec<String>,
    max_heap: usize,
    max_time: Duration,
}

fn fuzz(cases_per_target: usize, seed: u64) -> (Vec<(&'static str, Tally)>, Duration) {
    let d = tempfile::tempdir().unwrap();
    let ts = targets(d.path());
    // The unmutated files must read (else the mutations test nothing).
    for t in &ts {
        assert!((t.read)(&t.seed), "{}", t.name);
    }
    std::panic::set_hook(Box::new(|_| {}));
    let t0 = Instant::now();
    let mut out = Vec::new();
    for (k, t) in ts.iter().enumerate() {
        let mut rng = Rng::new(seed ^ ((k as u64 + 1) << 40));
        let mut tally = Tally {
            cases: 0,
            panics: Vec::new(),
            max_heap: 0,
            max_time: Duration::ZERO,
        };
        for case in 0..cases_per_target {
            let bytes = mutate(&t.seed, &mut rng);
            let start = Instant::now();
            let (r, heap) = peak(|| catch_unwind(AssertUnwindSafe(|| (t.read)(&bytes))));
            let took = start.elapsed();
            tally.max_heap = tally.max_heap.max(heap);
            tally.max_time = tally.max_time.max(took);
            tally.cases += 1;
            if r.is_err() || heap > HEAP_CEILING || took > TIME_CEILING {
                let kind = if r.is_err() { "panic" } else { "over" };
                let p = d.path().join(format!("{kind}-{k}-{case}.bin"));
                std::fs::write(&p, &bytes).unwrap();
                if r.is_err() {
                    tally.panics.push(format!("case {case}: {}", p.display()));
                }
            }
        }
        out.push((t.name, tally));
    }
    let _ = std::panic::take_hook();
    let took = t0.elapsed();
    let bad: Vec<String> = out
        .iter()
        .filter(|(_, t)| {
            !t.panics.is_empty() || t.max_heap > HEAP_CEILING || t.max_time > TIME_CEILING
        })
        .map(|(n, t)| {
            format!(
                "{n}: {} panics {:?}, max heap {}, max time {:?}",
                t.panics.len(),
                t.panics.iter().take(3).collect::<Vec<_>>(),
                t.max_heap,
                t.max_time
            )
        })
        .collect();
    if !bad.is_empty() {
        // Keep the inputs that failed for a look.
        let kept = d.keep();
        panic!("inputs under {}:\n{}", kept.display(), bad.join("\n"));
    }
    (out, took)
}

fn report(out: &[(&str, Tally)], took: Duration) {
    let total: usize = out.iter().map(|(_, t)| t.cases).sum();
    println!(
        "{total} mutated files in {:.1} s, 0 panics:",
        took.as_secs_f64()
    );
    for (n, t) in out {
        println!(
            "  {n:<34} {:>8} cases, max heap {:>9} bytes, slowest {:>7.2} ms",
            t.cases,
            t.max_heap,
            t.max_time.as_secs_f64() * 1e3
        );
    }
}

#[test]
fn mutated_files_never_panic() {
    let _one_at_a_time = crate::serial();
    let n = std::env::var("PSG4D_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2000);
    let (out, took) = fuzz(n, 0x5eed);
    report(&out, took);
}

#[test]
#[ignore = "10^6 cases; run by hand (see the file's docs)"]
fn fuzz_long() {
    let _one_at_a_time = crate::serial();
    let targets = 18;
    let (out, took) = fuzz(1_000_000usize.div_ceil(targets), 0x10_0000);
    report(&out, took);
}
