//! psg4d's CPU kernels on candle, in the spirit of candle-core under
//! candle-nn: the ops where candle's are slow or wrong for psg4d's models
//! (measured in psg4d-model's `benches/kernels.rs` and `benches/sparse.rs`),
//! each with forward and backward.
//!
//! - dense: convolution (`conv`: im2col, tiling, the op, the layer),
//!   batch norm (`norm`), convolution + batch norm (+ residual, ReLU) as
//!   one op (`fused`), max pooling (`pool`), nearest resize (`resize`),
//!   the SA-Gate's mixing (`gate`), attention, layer norm and linear
//!   layers for inference (`attention`);
//! - sparse 3-D convolution over rule books (`sparse`);
//! - the optimiser's in-place AdamW update (`optim`);
//! - what they share: one scalar trait (`scalar`), the GEMM dispatch
//!   (`gemm`), the allocator tuning ([`retain_freed_memory`]).
//!
//! **The device seam.** Every op runs our kernel on a CPU tensor of f32 or
//! f64 and candle's own ops on any other tensor (a CUDA or Metal device,
//! another dtype), so a model built on these ops runs wherever candle
//! does. Each op's candle path is public (`*_candle`, or a [`Kernels`]
//! choice) and tested on CPU against the fast path.

pub mod attention;
pub mod conv;
pub mod fused;
pub mod gate;
pub mod gemm;
pub mod norm;
pub mod optim;

pub mod pool;
pub mod resize;
pub mod scalar;
pub mod sparse;

pub use conv::{conv2d, Conv2d, ConvParams};
pub use scalar::Float;

/// Which implementation the ops of this crate run, for the ops called on
/// the current thread (see [`with_kernels`]). Our kernels only ever run on
/// CPU tensors of f32 or f64; everything else takes candle's ops whatever
/// the choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kernels {
    /// Our kernels where they apply; `false`: candle's own ops everywhere
    /// (the path a non-CPU device takes).
    pub ours: bool,
    /// Convolution + batch norm (+ residual, ReLU) as one op in training;
    /// `false`: the layers compose the separate ops.
    pub fused: bool,
    /// The single-precision register kernels of sparse convolution;
    /// `false`: its GEMM path.
    pub simd: bool,
}

impl Kernels {
    /// Every fast path (the default).
    pub const FAST: Kernels = Kernels {
        ours: true,
        fused: true,
        simd: true,
    };
    /// Our kernels, each layer from separate ops.
    pub const SEPARATE: Kernels = Kernels {
        ours: true,
        fused: false,
        simd: true,
    };
    /// candle's ops only, as on a device our kernels do not cover.
    pub const CANDLE: Kernels = Kernels {
        ours: false,
        fused: false,
        simd: false,
    };
}

thread_local! {
    static CHOSEN: std::cell::Cell<Kernels> = const { std::cell::Cell::new(Kernels::FAST) };
}

/// Runs `f` with the ops it calls on this thread taking `k`'s paths, then
/// restores the previous choice (also when `f` panics). For benchmarks and
/// tests that time or compare a path against another in one process;
/// other threads (and the default everywhere) keep [`Kernels::FAST`].
pub fn with_kernels<R>(k: Kernels, f: impl FnOnce() -> R) -> R {
    struct Restore(Kernels);
    impl Drop for Restore {
        fn drop(&mut self) {
            CHOSEN.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(CHOSEN.with(|c| c.replace(k)));
    f()
}

/// The choice in force on this thread.
pub fn kernels() -> Kernels {
    CHOSEN.with(|c| c.get())
}

/// Tells the C allocator to keep freed memory for the next allocation
/// instead of handing it back to the kernel (glibc on Linux; elsewhere
/// nothing). A frame or training step allocates and frees the same
/// tensor-sized blocks (up to a few MB each) again and again; by default
/// glibc serves the larger ones with fresh `mmap`s and trims the heap,
/// so every frame faults its pages in again: about 2 100 page faults per
/// 240×320 inference frame, against none once warm with this setting
/// (`perf stat -e page-faults` on the kernels bench's `infer:240x320`
/// profile at two repetition counts). Blocks up to 32 MB
/// come from the heap, and up to 1 GB of freed heap is kept. Call it
/// first in `main`, before any thread starts; the `psg4d` binary and the
/// benchmarks do. `PSG4D_MALLOC=default` leaves the allocator alone (to
/// measure the difference).
pub fn retain_freed_memory() {
    if std::env::var("PSG4D_MALLOC").is_ok_and(|v| v == "default") {
        return;
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` only sets allocator parameters; called before
    // other threads allocate.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
    }
}

/// Whether the inference-only kernels may run on these tensors: none of
/// them needs a gradient (plain weights, as a model loaded from a file
/// has, and inputs computed from such), and the first is one our CPU
/// kernels take.
pub fn inference(ts: &[&candle_core::Tensor]) -> bool {
    ts.iter().all(|t| !t.track_op()) && ts.first().is_some_and(|t| conv::ours(t))
}

/// The elements of a contiguous operand (our ops make their inputs
/// contiguous before they run).
pub fn contiguous<'a, T>(
    v: &'a [T],
    l: &candle_core::Layout,
    op: &str,
) -> candle_core::Result<&'a [T]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("{op}: inputs must be contiguous"),
    }
}

/// The `B×C×H×W` sizes of an operand of `op`.
pub fn dims4(l: &candle_core::Layout, op: &str) -> candle_core::Result<[usize; 4]> {
    match *l.dims() {
        [b, c, h, w] => Ok([b, c, h, w]),
        ref d => candle_core::bail!("{op}: expected B×C×H×W, got {d:?}"),
    }
}

/// Runs `f` on one contiguous operand, f32 or f64.
pub fn dispatch1(
    op: &str,
    (s, l): (&candle_core::CpuStorage, &candle_core::Layout),
    f32f: impl FnOnce(&[f32]) -> Vec<f32>,
    f64f: impl FnOnce(&[f64]) -> Vec<f64>,
) -> candle_core::Result<candle_core::CpuStorage> {
    use candle_core::CpuStorage as S;
    match s {
        S::F32(v) => Ok(S::F32(f32f(contiguous(v, l, op)?))),
        S::F64(v) => Ok(S::F64(f64f(contiguous(v, l, op)?))),
        _ => candle_core::bail!("{op}: expected f32 or f64"),
    }
}

/// The values of a tensor an op carries besides its operands, in the
/// element type of the operand `like` (the other vector stays empty).
pub fn carried(
    t: &candle_core::Tensor,
    like: &candle_core::CpuStorage,
) -> candle_core::Result<(Vec<f32>, Vec<f64>)> {
    use candle_core::DType;
    let t = t.flatten_all()?;
    Ok(match like {
        candle_core::CpuStorage::F32(_) => (t.to_dtype(DType::F32)?.to_vec1()?, Vec::new()),
        _ => (Vec::new(), t.to_dtype(DType::F64)?.to_vec1()?),
    })
}

/// Runs `f` on three contiguous operands of one type, f32 or f64.
pub fn dispatch3(
    op: &str,
    (s1, l1): (&candle_core::CpuStorage, &candle_core::Layout),
    (s2, l2): (&candle_core::CpuStorage, &candle_core::Layout),
    (s3, l3): (&candle_core::CpuStorage, &candle_core::Layout),
    f32f: impl FnOnce(&[f32], &[f32], &[f32]) -> Vec<f32>,
    f64f: impl FnOnce(&[f64], &[f64], &[f64]) -> Vec<f64>,
) -> candle_core::Result<candle_core::CpuStorage> {
    use candle_core::{backend::BackendStorage, CpuStorage as S};
    match (s1, s2, s3) {
        (S::F32(a), S::F32(b), S::F32(c)) => Ok(S::F32(f32f(
            contiguous(a, l1, op)?,
            contiguous(b, l2, op)?,
            contiguous(c, l3, op)?,
        ))),
        (S::F64(a), S::F64(b), S::F64(c)) => Ok(S::F64(f64f(
            contiguous(a, l1, op)?,
            contiguous(b, l2, op)?,
            contiguous(c, l3, op)?,
        ))),
        _ => candle_core::bail!(
            "{op}: expected three f32 or three f64 tensors, got {:?}, {:?} and {:?}",
            s1.dtype(),
            s2.dtype(),
            s3.dtype()
        ),
    }
}

/// Helpers of gradient and comparison tests (this crate's, and with the
/// `testing` feature its dependents').
#[cfg(any(test, feature = "testing"))]
pub mod testing {
    use candle_core::{Device, Tensor};

    /// Seeded uniform values in `[lo, hi)` as an f64 tensor.
    pub fn rand(dims: &[usize], seed: u64, lo: f64, hi: f64) -> Tensor {
        let mut rng = psg4d_core::Rng::new(seed);
        let n: usize = dims.iter().product();
        let v: Vec<f64> = (0..n).map(|_| rng.range(lo, hi)).collect();
        Tensor::from_vec(v, dims, &Device::Cpu).unwrap()
    }

    pub fn vec(t: &Tensor) -> Vec<f64> {
        t.flatten_all().unwrap().to_vec1().unwrap()
    }

    /// The bits of an f32 tensor's values, for bit-for-bit comparisons.
    pub fn f32_bits(t: &Tensor) -> Vec<u32> {
        let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// Checks `analytic`, the gradient of `f` at `base`, against central
    /// differences of step `eps` at every `stride`-th element, to `tol`
    /// relative to `1 + |numeric|`. `f` gets the perturbed values.
    pub fn check_gradient(
        what: &str,
        base: &[f64],
        analytic: &[f64],
        (eps, tol, stride): (f64, f64, usize),
        f: impl Fn(Vec<f64>) -> f64,
    ) {
        assert_eq!(base.len(), analytic.len(), "{what}: gradient size");
        for e in (0..base.len()).step_by(stride.max(1)) {
            let at = |d: f64| {
                let mut v = base.to_vec();
                v[e] += d;
                f(v)
            };
            let num = (at(eps) - at(-eps)) / (2.0 * eps);
            assert!(
                (num - analytic[e]).abs() < tol * (1.0 + num.abs()),
                "{what} element {e}: analytic {} numeric {num}",
                analytic[e]
            );
        }
    }

    /// The variables of `vm` as plain tensors of type `dt`: a layer built
    /// from them runs the inference kernels, as one loaded from a file.
    pub fn plain(vm: &candle_nn::VarMap, dt: candle_core::DType) -> candle_nn::VarBuilder<'static> {
        let map = vm
            .data()
            .lock()
            .unwrap()
            .iter()
            .map(|(n, v)| (n.clone(), v.as_tensor().detach()))
            .collect();
        candle_nn::VarBuilder::from_tensors(map, dt, &Device::Cpu)
    }

    /// The largest absolute difference of two tensors of one shape.
    pub fn tensor_diff(a: &Tensor, b: &Tensor) -> f64 {
        assert_eq!(a.dims(), b.dims());
        max_diff(
            &vec(&a.to_dtype(candle_core::DType::F64).unwrap()),
            &vec(&b.to_dtype(candle_core::DType::F64).unwrap()),
        )
    }

    pub fn max_diff(a: &[f64], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }

    /// Sites of an `[X, Y, Z]` grid, each occupied with probability `p`.
    pub fn random_sites(dims: [usize; 3], p: f64, seed: u64) -> Vec<crate::sparse::Coord> {
        let mut rng = psg4d_core::Rng::new(seed);
        let mut out = Vec::new();
        for x in 0..dims[0] {
            for y in 0..dims[1] {
                for z in 0..dims[2] {
                    if rng.range(0.0, 1.0) < p {
                        out.push([0, x as i32, y as i32, z as i32]);
                    }
                }
            }
        }
        out
    }
}
