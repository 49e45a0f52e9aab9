//! Helpers shared by the binary's tests.

use std::path::Path;
use std::process::Command;

/// Runs `psg4d` with `args`: (exit code, stdout, stderr).
pub fn psg4d(args: &[&str]) -> (i32, String, String) {
    psg4d_env(args, &[])
}

/// Runs `psg4d` with `args` and extra environment variables.
#[allow(dead_code)]
pub fn psg4d_env(args: &[&str], env: &[(&str, &str)]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_psg4d"))
        .args(args)
        .envs(env.iter().copied())
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

/// A path as `&str`.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}
