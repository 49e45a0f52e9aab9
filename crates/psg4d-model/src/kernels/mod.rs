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

    pub fn max_diff(a: &[f64], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }
}
