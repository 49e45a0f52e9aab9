//! `psg4d.simulate`: the `SimConfig` that `psg4d simulate` builds from its
//! options, run by the same `psg4d_sim::simulate`, so the same
//! arguments give the same bytes as the CLI.

use crate::{data_error, value_error};
use psg4d_sim::{self as sim, write::OutLayout, Preset, Scene, SimConfig};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use std::path::PathBuf;

/// `WIDTHxHEIGHT`, with the CLI's message.
fn parse_size(s: &str) -> PyResult<(u32, u32)> {
    let bad = || {
        value_error(format!(
            "--size: expected WIDTHxHEIGHT such as 320x240, got {s:?}"
        ))
    };
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    ))
}

fn size_arg(size: &Bound<'_, PyAny>) -> PyResult<(u32, u32)> {
    if let Ok(s) = size.cast::<PyString>() {
        return parse_size(&s.to_cow()?);
    }
    size.extract::<(u32, u32)>().map_err(|_| {
        value_error(
            "size: expected \"WIDTHxHEIGHT\" such as \"320x240\" or a (width, height) tuple",
        )
    })
}

/// `simulate(preset, videos=8, frames=96, size="320x240", seed=0, out=None,
/// layout="native", *, fps=15.0, split=None, scene=None, scene_every=None,
/// sensor_noise=False, sensor=None, shutter=None, scenes="v2")`: writes a synthetic RGB-D
/// dataset into `out` exactly as `psg4d simulate` with the same options
/// (resumable; the same options give byte-identical files). `preset`:
/// "hoi" or "gta"; `layout`: "native", "gta" or "hoi"; `size`: "WxH" or
/// (w, h); `split`: put every video in this split instead of 70/15/15
/// train/val/test; `scene`: "drink-drop", "drink-keep", "drink-table", "walk-by" or "robot" (all four in turn); `sensor`: "ideal",
/// "structured-light", "stereo", "tof", "mixed" (one of the three
/// realistic models per video) or a comma-separated mix such as
/// "ideal,mixed" (not with `sensor_noise`); `shutter`: the
/// colour camera's shutter time in seconds (motion blur; needs a realistic
/// `sensor`); `scenes`: "v2" (the default, as for `psg4d simulate`),
/// "v1" (the first generator), "v2-compositions" or "v2-appearance". Returns `{"generated", "skipped", "out",
/// "run_file"}`.
#[pyfunction]
#[pyo3(signature = (
    preset, videos = 8, frames = 96, size = None, seed = 0, out = None, layout = "native",
    *, fps = 15.0, split = None, scene = None, scene_every = None, sensor_noise = false,
    sensor = None, shutter = None, scenes = "v2"
))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
    py: Python<'py>,
    preset: &str,
    videos: usize,
    frames: u32,
    size: Option<&Bound<'py, PyAny>>,
    seed: u64,
    out: Option<PathBuf>,
    layout: &str,
    fps: f64,
    split: Option<String>,
    scene: Option<&str>,
    scene_every: Option<usize>,
    sensor_noise: bool,
    sensor: Option<&str>,
    shutter: Option<f64>,
    scenes: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let out = out.ok_or_else(|| value_error("out: the destination folder is required"))?;
    let preset = match preset {
        "hoi" => Preset::Hoi,
        "gta" => Preset::Gta,
        _ => {
            return Err(value_error(format!(
                "preset: expected \"hoi\" or \"gta\", got {preset:?}"
            )))
        }
    };
    let layout = match layout {
        "native" => OutLayout::Native,
        "gta" => OutLayout::Gta,
        "hoi" => OutLayout::Hoi,
        _ => {
            return Err(value_error(format!(
                "layout: expected \"native\", \"gta\" or \"hoi\", got {layout:?}"
            )))
        }
    };
    let scene = match scene {
        None => None,
        Some(s) => Some(Scene::from_name(s).ok_or_else(|| {
            value_error(format!(
                "scene: expected one of {}, got {s:?}",
                Scene::ALL
                    .into_iter()
                    .chain([Scene::Robot])
                    .map(|s| format!("{:?}", s.name()))
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })?),
    };
    let scenes = sim::Scenes::from_name(scenes).map_err(value_error)?;
    let (sensor, sensors) = match (sensor, sensor_noise) {
        (Some(_), true) => {
            return Err(value_error(
                "sensor: give either sensor or sensor_noise, not both",
            ))
        }
        (None, noise) => (
            noise.then(|| sim::sensor::default_model(preset)),
            Vec::new(),
        ),
        (Some(spec), false) => {
            let c =
                sim::sensor::parse_choice(spec).map_err(|e| value_error(format!("sensor: {e}")))?;
            (c.sensor, c.sensors)
        }
    };
    let (width, height) = match size {
        Some(s) => size_arg(s)?,
        None => parse_size("320x240")?,
    };
    let splits = sim::split_fractions(split);
    let mut cfg = SimConfig {
        preset,
        videos,
        frames,
        width,
        height,
        fps,
        seed,
        splits,
        scene,
        scene_every,
        sensor,
        sensors,
        scenes,
    };
    if let Some(seconds) = shutter {
        if !cfg.set_shutter(seconds) {
            return Err(value_error(
                "shutter: needs a sensor with a colour camera (\"structured-light\", \"stereo\", \"tof\" or \"mixed\")",
            ));
        }
    }
    cfg.check().map_err(value_error)?;
    let report = py
        .detach(|| sim::simulate(&cfg, layout, &out, &psg4d_data::Silent))
        .map_err(data_error)?;
    let d = PyDict::new(py);
    d.set_item("generated", report.generated)?;
    d.set_item("skipped", report.skipped)?;
    d.set_item("out", out.display().to_string())?;
    d.set_item(
        "run_file",
        out.join(sim::write::RUN_FILE).display().to_string(),
    )?;
    Ok(d)
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    Ok(())
}
