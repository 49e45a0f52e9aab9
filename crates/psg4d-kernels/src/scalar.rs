//! The one scalar trait of the kernels: f32 and f64 with their storage,
//! arithmetic and the functions batch norm, attention and the optimiser
//! need.

use candle_core::{CpuStorage, Result, Tensor};

/// Element types the kernels run on (f32 and f64): storage access, the
/// arithmetic and the few functions the statistics and softmax need.
pub trait Float:
    Copy
    + Default
    + Send
    + Sync
    + 'static
    + std::ops::AddAssign
    + PartialOrd
    + std::ops::Mul<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::Add<Output = Self>
{
    const HALF: Self;
    const NEG_INFINITY: Self;
    fn to_f64(self) -> f64;
    fn exp(self) -> Self;
    fn sqrt(self) -> Self;
    /// `eˣ` in straight-line arithmetic the compiler vectorises (f32:
    /// [`exp_f32`]; f64: the library's `exp`). Not bit-equal to `exp`.
    fn exp_vectorisable(self) -> Self;
    const ONE: Self;
    fn storage(v: Vec<Self>) -> CpuStorage;
    /// The elements of a storage of this type.
    fn elements(s: &CpuStorage) -> Option<&[Self]>;
    /// The elements of a storage of this type, to write.
    fn elements_mut(s: &mut CpuStorage) -> Option<&mut [Self]>;
    /// A CPU tensor of these values.
    fn tensor(v: Vec<Self>, dims: &[usize]) -> Result<Tensor>;
    fn of_f64(v: f64) -> Self;
    /// Runs `f` on this thread's column buffer, which keeps its size
    /// between convolutions (so it is not allocated and zeroed again for
    /// every layer of every frame); a fresh buffer when the thread's is in
    /// use further up the stack.
    fn with_scratch<R>(f: impl FnOnce(&mut Vec<Self>) -> R) -> R;
}

macro_rules! scratch {
    ($t:ty) => {
        fn with_scratch<R>(f: impl FnOnce(&mut Vec<$t>) -> R) -> R {
            thread_local! {
                static COL: std::cell::RefCell<Vec<$t>> = const { std::cell::RefCell::new(Vec::new()) };
            }
            COL.with(|c| match c.try_borrow_mut() {
                Ok(mut col) => f(&mut col),
                Err(_) => f(&mut Vec::new()),
            })
        }
    };
}

impl Float for f32 {
    const HALF: f32 = 0.5;
    const NEG_INFINITY: f32 = f32::NEG_INFINITY;
    fn to_f64(self) -> f64 {
        self as f64
    }
    fn exp(self) -> f32 {
        f32::exp(self)
    }
    fn sqrt(self) -> f32 {
        f32::sqrt(self)
    }
    fn exp_vectorisable(self) -> f32 {
        exp_f32(self)
    }
    const ONE: f32 = 1.0;
    fn storage(v: Vec<f32>) -> CpuStorage {
        CpuStorage::F32(v)
    }
    fn tensor(v: Vec<f32>, dims: &[usize]) -> Result<Tensor> {
        Tensor::from_vec(v, dims, &candle_core::Device::Cpu)
    }
    fn elements(s: &CpuStorage) -> Option<&[f32]> {
        match s {
            CpuStorage::F32(v) => Some(v),
            _ => None,
        }
    }
    fn elements_mut(s: &mut CpuStorage) -> Option<&mut [f32]> {
        match s {
            CpuStorage::F32(v) => Some(v),
            _ => None,
        }
    }
    fn of_f64(v: f64) -> f32 {
        v as f32
    }
    scratch!(f32);
}

impl Float for f64 {
    const HALF: f64 = 0.5;
    const NEG_INFINITY: f64 = f64::NEG_INFINITY;
    fn to_f64(self) -> f64 {
        self
    }
    fn exp(self) -> f64 {
        f64::exp(self)
    }
    fn sqrt(self) -> f64 {
        f64::sqrt(self)
    }
    fn exp_vectorisable(self) -> f64 {
        f64::exp(self)
    }
    const ONE: f64 = 1.0;
    fn storage(v: Vec<f64>) -> CpuStorage {
        CpuStorage::F64(v)
    }
    fn tensor(v: Vec<f64>, dims: &[usize]) -> Result<Tensor> {
        Tensor::from_vec(v, dims, &candle_core::Device::Cpu)
    }
    fn elements(s: &CpuStorage) -> Option<&[f64]> {
        match s {
            CpuStorage::F64(v) => Some(v),
            _ => None,
        }
    }
    fn elements_mut(s: &mut CpuStorage) -> Option<&mut [f64]> {
        match s {
            CpuStorage::F64(v) => Some(v),
            _ => None,
        }
    }
    fn of_f64(v: f64) -> f64 {
        v
    }
    scratch!(f64);
}

/// `eˣ` for f32 without branches or calls, so loops over slices
/// vectorise: `x = n·ln 2 + r` with `n` rounded to nearest and `|r| ≤
/// ln 2 / 2`, Cephes' degree-6 polynomial for `eʳ`, and `2ⁿ` built in
/// the exponent bits. Relative error below 2e-7 (measured 8.0e-8) against
/// f64's `exp` where the result is a normal number (test); 0 below `x = −87.34`
/// (where `eˣ` falls under f32's smallest normal, 1.2e-38), `e^88.38`
/// (not ∞) above `x = 88.38`, NaN for NaN. The attention's softmax
/// takes it at `x ≤ 0`.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    const LO: f32 = -87.336_54;
    const HI: f32 = 88.376_26;
    let xc = x.clamp(LO, HI);
    let n = (xc * std::f32::consts::LOG2_E + 12_582_912.0) - 12_582_912.0;
    let r = xc - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let p = ((((1.987_569_1e-4 * r + 1.398_2e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 0.5;
    let y = p * (r * r) + r + 1.0;
    let e = y * f32::from_bits(((n as i32 + 127) as u32) << 23);
    if x < LO {
        0.0
    } else {
        e
    }
}
