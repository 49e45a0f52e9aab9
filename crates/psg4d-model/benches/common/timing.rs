//! Timing helpers shared by the kernel benchmarks (`kernels.rs`,
//! `sparse.rs`).

use std::time::Instant;

/// Repetitions per measurement: `PSG4D_BENCH_REPS`, default 5.
pub fn reps() -> usize {
    std::env::var("PSG4D_BENCH_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5)
}

/// Median seconds of `n` runs of `f` after one warm-up run.
pub fn median(n: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..n)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(|a, b| a.partial_cmp(b).unwrap());
    t[n / 2]
}

/// Median seconds of one single-precision GEMM `m × k` by `k × n` on
/// all threads.
pub fn gemm_seconds(m: usize, k: usize, n: usize) -> f64 {
    let a = vec![1.0f32; m * k];
    let b = vec![0.5f32; k * n];
    let mut c = vec![0f32; m * n];
    let threads = rayon::current_num_threads();
    median(reps(), || unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            false,
            a.as_ptr(),
            1,
            k as isize,
            b.as_ptr(),
            1,
            n as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::Rayon(threads),
        )
    })
}

/// This machine's single-precision GEMM throughput in GFLOP/s (1024³, all
/// threads): the ceiling kernels are compared with.
pub fn gemm_ceiling() -> f64 {
    let n = 1024;
    2.0 * (n * n * n) as f64 / gemm_seconds(n, n, n) / 1e9
}
