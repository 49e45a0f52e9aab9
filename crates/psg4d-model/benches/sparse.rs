//! Sparse 3-D convolution on a 54 k-site scene, measured in one run:
//! `cargo bench -p psg4d-model --bench sparse`
//!
//! The scene is a room corner voxelised at 2 cm: a 3 m × 3 m floor, two
//! 2 m walls, a table top and two boxes, surfaces one voxel thick (what
//! depth gives). For the layers of a sparse U-Net (sub-manifold 3³ at
//! three widths, a strided 2³ down and an inverse 2³ up), single
//! precision:
//!
//! - rule-book construction;
//! - forward, and forward + backward (the input and weight gradients,
//!   `sparse_conv_grads`, what autograd calls);
//! - effective GFLOP/s, counting only the multiply-adds of active pairs
//!   (`2 · pairs · cin · cout` forward, twice that backward), and its
//!   fraction of this machine's GEMM throughput, measured first;
//! - the dense lower bound for the same active sites: one im2col GEMM,
//!   `n_out × (volume · cin)` by `(volume · cin) × cout`, timed here, which
//!   is what a dense convolution would cost if it only visited the output
//!   sites (and treated every inactive neighbour as a zero).
//!
//! Each layer is timed with the GEMM per offset and, where the CPU has
//! AVX-512, with the register kernels the op uses by default for 16 and 32
//! output channels (`sparse::simd`).
//!
//! `PSG4D_BENCH_REPS` sets the repetitions (default 5);
//! `PSG4D_BENCH_LAYER=strided` (any part of a layer's name) times only the
//! layers whose name contains it, e.g. under `perf record`.

#[path = "common/timing.rs"]
mod timing;

use candle_core::{Device, Tensor};
use psg4d_kernels::sparse::{sparse_conv, sparse_conv_grads, Coord, Rulebook, Sites};
use psg4d_kernels::{with_kernels, Kernels};
use std::sync::Arc;
use std::time::Instant;
use timing::{gemm_ceiling, gemm_seconds, median, reps};

fn room() -> Vec<Coord> {
    let mut s = Vec::new();
    let mut add = |x: i32, y: i32, z: i32| s.push([0, x, y, z]);
    for x in 0..150 {
        for y in 0..150 {
            add(x, y, 0); // floor
        }
    }
    for y in 0..150 {
        for z in 1..100 {
            add(0, y, z); // wall
        }
    }
    for x in 1..150 {
        for z in 1..100 {
            add(x, 0, z); // wall
        }
    }
    for x in 60..100 {
        for y in 60..100 {
            add(x, y, 38); // table top
        }
    }
    // Two boxes, their five visible faces.
    for (x0, y0, e) in [(20, 100, 20), (110, 20, 15)] {
        for a in 0..e {
            for b in 0..e {
                add(x0 + a, y0 + b, e); // top
                add(x0, y0 + a, 1 + b); // sides
                add(x0 + e - 1, y0 + a, 1 + b);
                add(x0 + a, y0, 1 + b);
                add(x0 + a, y0 + e - 1, 1 + b);
            }
        }
    }
    s.sort_unstable();
    s.dedup();
    s
}

fn rand(dims: &[usize], seed: u64) -> Tensor {
    let mut rng = psg4d_core::Rng::new(seed);
    let n: usize = dims.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.range(-1.0, 1.0) as f32).collect();
    Tensor::from_vec(v, dims, &Device::Cpu).unwrap()
}

fn layer(name: &str, rules: &Arc<Rulebook>, cin: usize, cout: usize, ceiling: f64, kernel: &str) {
    let v = rules.volume();
    let x = rand(&[rules.n_in(), cin], 1);
    let w = (rand(&[v, cin, cout], 2) * 0.1).unwrap();
    let g = rand(&[rules.n_out(), cout], 3);
    let fwd = median(reps(), || {
        sparse_conv(&x, &w, rules).unwrap();
    });
    let bwd = median(reps(), || {
        sparse_conv_grads(&x, &w, &g, rules).unwrap();
    });
    let both = fwd + bwd;
    let flops = 2.0 * (rules.pair_count() * cin * cout) as f64;
    let gf = |f: f64, s: f64| f / s / 1e9;
    let dense = gemm_seconds(rules.n_out(), v * cin, cout);
    println!(
        "| {name} | {kernel} | {} → {} | {cin} → {cout} | {:.1} % | {:.2} | {:.1} ({:.0} %) | {:.2} | {:.1} ({:.0} %) | {:.2} | {:.2} |",
        rules.n_in(),
        rules.n_out(),
        100.0 * rules.pair_count() as f64 / (rules.n_out() * v) as f64,
        fwd * 1e3,
        gf(flops, fwd),
        100.0 * gf(flops, fwd) / ceiling,
        both * 1e3,
        gf(3.0 * flops, both),
        100.0 * gf(3.0 * flops, both) / ceiling,
        dense * 1e3,
        fwd / dense,
    );
}

fn main() {
    psg4d_model::kernels::retain_freed_memory();
    let ceiling = gemm_ceiling();
    println!(
        "GEMM ceiling (1024³, f32, {} threads): {ceiling:.1} GFLOP/s\n",
        rayon::current_num_threads()
    );
    let coords = room();
    let t0 = Instant::now();
    let sites = Sites::new(coords).unwrap();
    let sub = sites.submanifold(3, 1).unwrap().shared();
    let build_sub = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let (coarse, down) = sites.downsample(2).unwrap();
    let build_down = t1.elapsed().as_secs_f64();
    let sub2 = coarse.submanifold(3, 1).unwrap().shared();
    let up = down.transposed().shared();
    let down = down.shared();
    println!(
        "scene: {} sites at full resolution, {} at 1/2; rule books: sub-manifold 3³ {:.1} ms ({} pairs), strided 2³ {:.1} ms\n",
        sites.len(),
        coarse.len(),
        build_sub * 1e3,
        sub.pair_count(),
        build_down * 1e3
    );
    println!("| layer | kernel | sites in → out | channels | pairs / (out · volume) | forward ms | forward GFLOP/s (of ceiling) | fwd + bwd ms | fwd + bwd GFLOP/s (of ceiling) | dense im2col GEMM ms | forward / dense |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    let layers: [(&str, &Arc<Rulebook>, usize, usize); 5] = [
        ("sub-manifold 3³", &sub, 16, 16),
        ("sub-manifold 3³", &sub, 32, 32),
        ("strided 2³ down", &down, 16, 32),
        ("sub-manifold 3³ at 1/2", &sub2, 64, 64),
        ("inverse 2³ up", &up, 32, 16),
    ];
    let simd = psg4d_model::sparse::simd::available(16);
    let only = std::env::var("PSG4D_BENCH_LAYER").unwrap_or_default();
    for (name, rules, cin, cout) in layers {
        if !name.contains(only.as_str()) {
            continue;
        }
        // The GEMM per offset, then (where this CPU has AVX-512) the
        // register kernels of `sparse::simd`, which the op uses by default
        // for 16 and 32 output channels.
        let gemm = Kernels {
            simd: false,
            ..Kernels::FAST
        };
        with_kernels(gemm, || {
            layer(name, rules, cin, cout, ceiling, "GEMM per offset")
        });
        if simd && cout <= 32 {
            layer(name, rules, cin, cout, ceiling, "AVX-512 rows");
        }
    }
}
