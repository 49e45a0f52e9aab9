//! `psg4d simulate`.

use crate::args::{OutLayoutArg, PresetArg, SceneArg, SimArgs};
use crate::progress::Bar;
use anyhow::{bail, Result};
use std::process::ExitCode;

pub fn run(a: SimArgs) -> Result<ExitCode> {
    simulate(a)
}

fn parse_size(s: &str) -> Result<(u32, u32)> {
    let bad = || anyhow::anyhow!("--size: expected WIDTHxHEIGHT such as 320x240, got {s:?}");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    ))
}

fn simulate(a: SimArgs) -> Result<ExitCode> {
    use psg4d_sim::{write::OutLayout, Preset, SimConfig};
    let (width, height) = parse_size(&a.size)?;
    let preset = match a.preset {
        PresetArg::Hoi => Preset::Hoi,
        PresetArg::Gta => Preset::Gta,
    };
    let layout = match a.layout {
        OutLayoutArg::Native => OutLayout::Native,
        OutLayoutArg::Gta => OutLayout::Gta,
        OutLayoutArg::Hoi => OutLayout::Hoi,
    };
    if let Some(name) = &a.benchmark {
        return benchmark(name, preset, &a.out);
    }
    let splits = psg4d_sim::split_fractions(a.split);
    let mut cfg = SimConfig {
        preset,
        videos: a.videos,
        frames: a.frames,
        width,
        height,
        fps: a.fps,
        seed: a.seed,
        splits,
        scene: a.scene.map(SceneArg::scene),
        scene_every: a.scene_every,
        sensor: match &a.sensor {
            Some(s) => s.choice.sensor,
            None => a
                .sensor_noise
                .then(|| psg4d_sim::sensor::default_model(preset)),
        },
        sensors: match &a.sensor {
            Some(s) => s.choice.sensors.clone(),
            None => Vec::new(),
        },
        scenes: a.scenes.into(),
    };
    if let Some(shutter) = a.shutter {
        if !cfg.set_shutter(shutter) {
            bail!(
                "--shutter: needs a --sensor with a colour camera (structured-light, stereo, tof or mixed); {} has none",
                match &a.sensor {
                    Some(s) => format!("--sensor {}", s.text),
                    None if a.sensor_noise => "--sensor-noise".into(),
                    None => "no --sensor".into(),
                }
            );
        }
    }
    if let Err(e) = cfg.check() {
        bail!("{e}");
    }
    let bar = Bar::new(a.videos as u64 * a.frames as u64, "simulate");
    let report = psg4d_sim::simulate(&cfg, layout, &a.out, &bar)?;
    bar.0.finish_and_clear();
    println!(
        "simulated {} videos ({} already finished) into {}; options and counts in {}",
        report.generated,
        report.skipped,
        a.out.display(),
        a.out.join(psg4d_sim::write::RUN_FILE).display()
    );
    let counts = cfg.sensor_counts();
    if !counts.is_empty() {
        let splits: Vec<String> = counts
            .iter()
            .map(|(split, row)| {
                let total: usize = row.iter().map(|r| r.1).sum();
                let each: Vec<String> = row.iter().map(|(n, c)| format!("{n} {c}")).collect();
                format!("{split} {total}: {}", each.join(", "))
            })
            .collect();
        println!("sensors per video: {}", splits.join("; "));
    }
    Ok(ExitCode::SUCCESS)
}

fn benchmark(name: &str, preset: psg4d_sim::Preset, out: &std::path::Path) -> Result<ExitCode> {
    use psg4d_sim::benchmark as b;
    if name != b::NAME {
        bail!("--benchmark: expected {}, got {name:?}", b::NAME);
    }
    let total: u64 = b::SETS
        .iter()
        .map(|s| {
            let c = b::config(preset, s);
            c.videos as u64 * c.frames as u64
        })
        .sum();
    let bar = Bar::new(total, "benchmark");
    let written = b::write(preset, out, &bar);
    bar.0.finish_and_clear();
    let written = written?;
    for w in &written {
        println!(
            "{:<26} {} videos ({} already there)  sha256 {}  {}",
            w.set.name,
            w.report.generated + w.report.skipped,
            w.report.skipped,
            &w.digest[..16],
            w.set.what
        );
    }
    println!(
        "wrote {} ({}) into {}; manifest {}",
        b::NAME,
        preset.name(),
        out.display(),
        out.join(b::MANIFEST).display()
    );
    Ok(ExitCode::SUCCESS)
}
