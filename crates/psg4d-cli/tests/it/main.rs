//! The command-line tests, one binary: each module drives the `psg4d`
//! binary (and some library calls) on real files.

#[path = "../common/mod.rs"]
mod common;

mod agent;
mod calibrate;
mod cli;
mod coverage;
mod eval;
mod kill;
mod models;
mod pipeline;
mod points;
mod simulate;
mod train;
