//! `psg4d run`: the service robot live. Frames are read as they arrive in
//! a source folder, stage 1 and the tracker run frame by frame, the
//! relation model runs over each window as it closes, and the bridge turns
//! each window's graph into an update, advice and one validated action.

use crate::args::{parse_seconds, RunArgs};
use anyhow::{bail, Result};
use psg4d_agent::Bridge;
use psg4d_data::stream::{StreamEnd, StreamVideo};
use psg4d_data::Video;
use std::process::ExitCode;
use std::time::Duration;

pub fn run(a: RunArgs) -> Result<ExitCode> {
    let window_s = parse_seconds(&a.window, "--window")?;
    let idle = Duration::from_secs_f64(parse_seconds(&a.idle, "--idle")?);
    let p = psg4d_model::pipeline::Pipeline::load(&a.model, &super::device())?;
    let video = StreamVideo::open(&a.source, idle)?;
    let fps = match a.fps.or(video.fps()) {
        Some(f) if f.is_finite() && f > 0.0 => f,
        Some(f) => bail!("--fps: expected a positive frame rate, got {f}"),
        None => bail!(
            "{}: fps: camera.json has no frame rate; give --fps",
            a.source.join("camera.json").display()
        ),
    };
    let window_frames = ((window_s * fps).round() as u32).max(1);
    let bridge = Bridge::new(&a.opts.bridge(&a.llm_model, window_s))?;
    let settings = crate::drive::Settings {
        fps,
        window_frames,
        graphs: a.graphs.as_deref(),
    };
    let sum = crate::drive::drive(
        &p,
        &video,
        &mut |t| video.wait(t, idle, Duration::from_millis(10)),
        &settings,
        bridge,
        &mut |f| eprintln!("frame {}: {:.1} ms, {} tube frames held", f.t, f.ms, f.held),
        &mut |t| eprintln!("{t}"),
    )?;
    eprintln!(
        "stream ended ({}) after {} frames; per-frame latency mean {:.1} ms, max {:.1} ms",
        match sum.end {
            StreamEnd::Marker => "END marker",
            StreamEnd::Timeout => "no frame within --idle",
        },
        sum.frames,
        sum.mean_ms,
        sum.max_ms
    );
    eprintln!("{}", sum.bridge);
    Ok(ExitCode::SUCCESS)
}
