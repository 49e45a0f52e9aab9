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
    use psg4d_sim::{write::OutLayout, Preset, Scene, SimConfig};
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
    let splits = psg4d_sim::split_fractions(a.split);
    let cfg = SimConfig {
        preset,
        videos: a.videos,
        frames: a.frames,
        width,
        height,
        fps: a.fps,
        seed: a.seed,
        splits,
        scene: a.scene.map(|SceneArg::DrinkDrop| Scene::DrinkDrop),
        scene_every: a.scene_every,
        sensor: match a.sensor {
            Some(kind) => psg4d_sim::sensor::model_of(kind.into()),
            None => a
                .sensor_noise
                .then(|| psg4d_sim::sensor::default_model(preset)),
        },
        scenes: a.scenes.into(),
    };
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
    Ok(ExitCode::SUCCESS)
}
