//! Our CPU ops with forward and backward, where candle's are slow or wrong
//! for this model (measured in `benches/kernels.rs`).

pub mod conv;
pub mod norm;
pub mod pool;

pub use conv::{conv2d, Conv2d, ConvParams};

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

/// Helpers of the kernels' tests.
#[cfg(test)]
mod testing {
    use candle_core::{Device, Tensor};

    /// Seeded uniform values in `[lo, hi)` as an f64 tensor.
    pub fn rand(dims: &[usize], seed: u64, lo: f64, hi: f64) -> Tensor {
        let mut rng = psg4d_data::sim::math::Rng::new(seed);
        let n: usize = dims.iter().product();
        let v: Vec<f64> = (0..n).map(|_| rng.range(lo, hi)).collect();
        Tensor::from_vec(v, dims, &Device::Cpu).unwrap()
    }

    pub fn vec(t: &Tensor) -> Vec<f64> {
        t.flatten_all().unwrap().to_vec1().unwrap()
    }

    pub fn max_diff(a: &[f64], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }
}
