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

/// The live loop on `video` with the run's settings: the frame rate from
/// `--fps` or the source (`missing` says what to do without either), the
/// bridge, and the per-frame and per-window lines on stderr.
fn play(
    a: &RunArgs,
    p: &psg4d_model::pipeline::Pipeline,
    window_s: f64,
    video: &dyn Video,
    missing: &dyn Fn() -> String,
    wait: &mut dyn FnMut(u32) -> Option<StreamEnd>,
) -> Result<crate::drive::Summary> {
    let fps = match a.fps.or(video.fps()) {
        Some(f) if f.is_finite() && f > 0.0 => f,
        Some(f) => bail!("--fps: expected a positive frame rate, got {f}"),
        None => bail!("{}", missing()),
    };
    let settings = crate::drive::Settings {
        fps,
        window_frames: ((window_s * fps).round() as u32).max(1),
        graphs: a.graphs.as_deref(),
    };
    crate::drive::drive(
        p,
        video,
        wait,
        &settings,
        Bridge::new(&a.opts.bridge(&a.llm_model, window_s))?,
        &mut |f| eprintln!("frame {}: {:.1} ms, {} tube frames held", f.t, f.ms, f.held),
        &mut |t| eprintln!("{t}"),
    )
}

pub fn run(a: RunArgs) -> Result<ExitCode> {
    let window_s = parse_seconds(&a.window, "--window")?;
    let idle = Duration::from_secs_f64(parse_seconds(&a.idle, "--idle")?);
    let p = psg4d_model::pipeline::Pipeline::load(&a.model, &super::device())?;
    if psg4d_data::ros::is_bag(&a.source) {
        return replay(&a, &p, window_s);
    }
    if a.realtime {
        bail!(
            "--realtime: only for a recording (a folder source arrives at the camera's own pace)"
        );
    }
    let video = StreamVideo::open(&a.source, idle)?;
    let missing = || {
        format!(
            "{}: fps: camera.json has no frame rate; give --fps",
            a.source.join("camera.json").display()
        )
    };
    let sum = play(&a, &p, window_s, &video, &missing, &mut |t| {
        video.wait(t, idle, Duration::from_millis(10))
    })?;
    eprintln!(
        "stream ended ({}) after {} frames; per-frame latency mean {:.1} ms, max {:.1} ms",
        match sum.end {
            StreamEnd::Marker => "END marker",
            StreamEnd::Timeout => "no frame within --idle",
            StreamEnd::Recording => "end of the recording",
        },
        sum.frames,
        sum.mean_ms,
        sum.max_ms
    );
    eprintln!("{}", sum.bridge);
    Ok(ExitCode::SUCCESS)
}

/// Plays a recording through the live loop: as fast as possible, or with
/// `--realtime` each frame released at its header stamp's offset from the
/// first.
fn replay(a: &RunArgs, p: &psg4d_model::pipeline::Pipeline, window_s: f64) -> Result<ExitCode> {
    let video = super::open_bag_video(&a.source, &a.bag)?;
    let missing = || {
        format!(
            "{}: one frame only, no frame rate from its stamps; give --fps",
            a.source.display()
        )
    };
    let n = video.num_frames();
    let t0 = video.stamp_ns(0).unwrap_or(0);
    let start = std::time::Instant::now();
    let realtime = a.realtime;
    let sum = play(a, p, window_s, &video, &missing, &mut |t| {
        if t >= n {
            return Some(StreamEnd::Recording);
        }
        if realtime {
            let due = Duration::from_nanos(
                video.stamp_ns(t).unwrap_or(t0).saturating_sub(t0).max(0) as u64,
            );
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        None
    })?;
    eprintln!(
        "recording ended after {} frames ({}); per-frame latency mean {:.1} ms, max {:.1} ms; wall {:.1} s",
        sum.frames,
        if realtime { "at the recorded rate" } else { "as fast as possible" },
        sum.mean_ms,
        sum.max_ms,
        start.elapsed().as_secs_f64()
    );
    eprintln!("{}", sum.bridge);
    Ok(ExitCode::SUCCESS)
}
