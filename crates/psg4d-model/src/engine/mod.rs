//! What both stages train with: the optimiser and schedule (`optim`), run
//! folders with atomic checkpoints and exact resume (`checkpoint`), their
//! checked `config.json` (`run_folder`), the one training loop over a
//! [`Step`] (`fit`), and batches split over threads (`split`).

pub mod checkpoint;
pub mod fit;
pub mod optim;
pub mod run_folder;
pub mod split;

pub use checkpoint::{check_safetensors, Checkpoint, TensorsInfo};
pub use fit::{
    fit, named_vars, prefetch, shuffled, value_and_grads, EpochMetrics, Event, Gradients, InMemory,
    Load, Run, Step, PREFETCH,
};
pub use optim::{learning_rate, AdamW, OptimConfig};
pub use run_folder::{RunFolder, RunKind};
pub use split::BatchSplit;

/// The seeded random stream of shuffles and augmentation draws.
pub use psg4d_core::Rng;
