//! The evaluation tests, one binary: properties of the metrics, the
//! protocols' rules, stage-1 metrics.

mod hota;
mod properties;
mod rules;
mod stage1;
