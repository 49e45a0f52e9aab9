//! Our CPU ops with forward and backward, where candle's are slow or wrong
//! for this model (measured in `benches/kernels.rs`).

pub mod attention;
pub mod conv;
pub mod fused;
pub mod gate;
pub mod norm;
pub mod pool;
pub mod resize;

pub use conv::{conv2d, Conv2d, ConvParams};

/// Element arithmetic of the inference kernels (`gate`, `attention`): f32
/// and f64, with the operations candle's own CPU ops use.
pub(crate) trait Arith:
    conv::Float
    + std::ops::Mul<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::Add<Output = Self>
{
    const HALF: Self;
    const NEG_INFINITY: Self;
    fn exp(self) -> Self;
}

impl Arith for f32 {
    const HALF: f32 = 0.5;
    const NEG_INFINITY: f32 = f32::NEG_INFINITY;
    fn exp(self) -> f32 {
        f32::exp(self)
    }
}

impl Arith for f64 {
    const HALF: f64 = 0.5;
    const NEG_INFINITY: f64 = f64::NEG_INFINITY;
    fn exp(self) -> f64 {
        f64::exp(self)
    }
}

/// The elements of a contiguous operand (our ops make their inputs
/// contiguous before they run).
pub(crate) fn contiguous<'a, T>(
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
pub(crate) fn dims4(l: &candle_core::Layout, op: &str) -> candle_core::Result<[usize; 4]> {
    match *l.dims() {
        [b, c, h, w] => Ok([b, c, h, w]),
        ref d => candle_core::bail!("{op}: expected B×C×H×W, got {d:?}"),
    }
}

/// Runs `f` on three contiguous operands of one type, f32 or f64.
pub(crate) fn dispatch3(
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

/// Helpers of the model's gradient tests.
#[cfg(test)]
pub(crate) mod testing {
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
}
