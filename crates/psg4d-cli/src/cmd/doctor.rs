//! `psg4d doctor` and `psg4d prepare hoi`.

use crate::args::{DoctorArgs, PrepareHoiArgs};
use crate::progress::{say, Bar};
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub fn run(a: DoctorArgs) -> Result<ExitCode> {
    doctor(&a.path)
}

pub fn prepare(a: PrepareHoiArgs) -> Result<ExitCode> {
    prepare_hoi(&a.path, a.dry_run)
}

fn doctor(path: &Path) -> Result<ExitCode> {
    if !path.is_dir() {
        bail!("{}: not a folder", path.display());
    }
    let d = psg4d_data::doctor::diagnose(path);
    println!("psg4d doctor: {}", path.display());
    for line in d.lines() {
        println!("{line}");
    }
    Ok(if d.missing() == 0 && !d.checks.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// `program` on the PATH, if there.
fn on_path(program: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(program))
        .find(|p| p.is_file())
}

fn prepare_hoi(root: &Path, dry_run: bool) -> Result<ExitCode> {
    use psg4d_data::doctor::{hoi_decodes, shell_line};
    let (steps, lacking) = hoi_decodes(root)?;
    for l in &lacking {
        println!("warning: {l}");
    }
    if steps.is_empty() {
        println!("nothing to decode: every annotated video has its frames or nothing to decode them from");
        return Ok(if lacking.is_empty() {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(1)
        });
    }
    let ffmpeg = on_path("ffmpeg");
    let Some(ffmpeg) = ffmpeg.filter(|_| !dry_run) else {
        if !dry_run {
            println!(
                "ffmpeg is not on the PATH; run these {} command(s):",
                steps.len()
            );
        }
        for s in &steps {
            println!(
                "mkdir -p {} && {}",
                s.dir.display(),
                shell_line("ffmpeg", &s.args)
            );
        }
        return Ok(ExitCode::from(1));
    };
    let bar = Bar::new(steps.len() as u64, "decode");
    for s in &steps {
        std::fs::create_dir_all(&s.dir).with_context(|| format!("{}", s.dir.display()))?;
        let out = std::process::Command::new(&ffmpeg)
            .args(["-loglevel", "error", "-y"])
            .args(&s.args)
            .output()
            .with_context(|| format!("running {}", ffmpeg.display()))?;
        if !out.status.success() {
            bail!(
                "{}: ffmpeg failed ({}): {}",
                s.video.display(),
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        let frames = psg4d_data::doctor::count_frames(&s.dir, &["jpg", "png"]);
        if frames == 0 {
            bail!(
                "{}: ffmpeg wrote no frames into {}",
                s.video.display(),
                s.dir.display()
            );
        }
        say(
            &bar.0,
            format!(
                "decoded {} into {} frames in {}",
                s.video.display(),
                frames,
                s.dir.display()
            ),
        );
        bar.0.inc(1);
    }
    bar.0.finish_and_clear();
    println!(
        "decoded {} video(s); check with psg4d doctor {}",
        steps.len(),
        root.display()
    );
    Ok(if lacking.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
