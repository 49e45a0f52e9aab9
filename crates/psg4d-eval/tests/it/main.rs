//! The evaluation tests, one binary: properties of the metrics, the
//! protocols' rules, stage-1 metrics.

mod properties;
mod rules;
mod stage1;
