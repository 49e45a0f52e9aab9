//! `psg4d run`: the service robot live. Frames are read as they arrive in
//! a source folder, stage 1 and the tracker run frame by frame, the
//! relation model runs over each window as it closes, and the bridge turns
//! each window's graph into an update, advice and one validated action.

use crate::{parse_seconds, AgentOpts};
use anyhow::{bail, Context, Result};
use psg4d_agent::Bridge;
use psg4d_data::stream::{StreamEnd, StreamVideo};
use psg4d_data::Video;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct RunArgs {
    /// A model folder for `psg4d infer` (relation run with seg/).
    #[arg(long)]
    pub model: PathBuf,
    /// The folder a camera fills: camera.json, rgb/NNNNNN.png, depth/NNNNNN.png, END at the end.
    #[arg(long)]
    pub source: PathBuf,
    /// Frame rate (default: camera.json's fps).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Window length, e.g. 30s.
    #[arg(long, default_value = "30s")]
    pub window: String,
    /// End the stream when no frame arrives for this long, e.g. 10s.
    #[arg(long, default_value = "10s")]
    pub idle: String,
    /// Model name sent to the LLM server.
    #[arg(long, default_value = "default")]
    pub llm_model: String,
    /// Also write each window's scene graph here (window_<k>.json).
    #[arg(long)]
    pub graphs: Option<PathBuf>,
    #[command(flatten)]
    pub opts: AgentOpts,
}

pub fn run(a: RunArgs) -> Result<ExitCode> {
    let window_s = parse_seconds(&a.window, "--window")?;
    let idle = Duration::from_secs_f64(parse_seconds(&a.idle, "--idle")?);
    let p = psg4d_model::pipeline::Pipeline::load(&a.model).map_err(anyhow::Error::msg)?;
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
    let mut bridge = Bridge::new(&a.opts.bridge(&a.llm_model, window_s))?;
    if let Some(d) = &a.graphs {
        std::fs::create_dir_all(d).with_context(|| format!("{}", d.display()))?;
    }
    let mut online = psg4d_model::pipeline::Online::new(&p, window_frames, video.id());
    let mut session = psg4d_agent::Session::new();
    let mut outs = Vec::new();
    let (mut t, mut lat_sum, mut lat_max) = (0u32, 0f64, 0f64);
    let end = loop {
        if let Some(why) = video.wait(t, idle, Duration::from_millis(10)) {
            break why;
        }
        let t0 = Instant::now();
        let closed = online.frame(&video, t).map_err(anyhow::Error::msg)?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        lat_sum += ms;
        lat_max = lat_max.max(ms);
        eprintln!(
            "frame {t}: {ms:.1} ms, {} tube frames held",
            online.held_frames()
        );
        if let Some(wg) = closed {
            outs.push(window(&mut bridge, &mut session, &wg, fps, outs.len(), &a)?);
        }
        t += 1;
    };
    if let Some(wg) = online.finish(&video, t).map_err(anyhow::Error::msg)? {
        outs.push(window(&mut bridge, &mut session, &wg, fps, outs.len(), &a)?);
    }
    eprintln!(
        "stream ended ({}) after {t} frames; per-frame latency mean {:.1} ms, max {:.1} ms",
        match end {
            StreamEnd::Marker => "END marker",
            StreamEnd::Timeout => "no frame within --idle",
        },
        lat_sum / t.max(1) as f64,
        lat_max
    );
    eprintln!("{}", bridge.finish(&outs)?);
    Ok(ExitCode::SUCCESS)
}

fn window(
    bridge: &mut Bridge,
    session: &mut psg4d_agent::Session,
    wg: &psg4d_model::pipeline::WindowGraph,
    fps: f64,
    index: usize,
    a: &RunArgs,
) -> Result<psg4d_agent::ActionOut> {
    if let Some(d) = &a.graphs {
        psg4d_core::write_scene_graph(&d.join(format!("window_{index}.json")), &wg.graph)?;
    }
    let w = psg4d_agent::Window {
        index,
        start: wg.start as f64 / fps,
        end: wg.end as f64 / fps,
    };
    Ok(bridge.window(session, &wg.graph, fps, &w, &mut |t| eprintln!("{t}"))?)
}
