//! Tests that measure the heap a reader takes (hostile files, fuzzing).
//! They install a counting global allocator and read process-wide peaks,
//! so they live in their own binary, away from tests that would allocate
//! at the same time.

#[path = "../common/mod.rs"]
mod common;

mod fuzz;
mod hostile;

#[global_allocator]
static ALLOC: common::Counting = common::Counting;
