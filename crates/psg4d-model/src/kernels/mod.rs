//! Our CPU ops with forward and backward, where candle's are slow or wrong
//! for this model (measured in `benches/kernels.rs`).

pub mod conv;
pub mod norm;
pub mod pool;

pub use conv::{conv2d, Conv2d, ConvParams};
