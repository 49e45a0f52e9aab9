//! Tests that measure the heap a reader takes (hostile files, fuzzing,
//! stage 1's streamed training frames).
//! They install a counting global allocator and read process-wide peaks,
//! so they live in their own binary, away from tests that would allocate
//! at the same time, and each holds [`serial`] while it runs.

#[path = "../common/mod.rs"]
mod common;

mod fuzz;
mod hostile;
mod loader;

#[global_allocator]
static ALLOC: common::Counting = common::Counting;

/// Held by each test of this binary for as long as it runs, so no other
/// test allocates while a peak is measured.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static ONE: std::sync::Mutex<()> = std::sync::Mutex::new(());
    ONE.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}
