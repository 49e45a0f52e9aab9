//! The loop of `psg4d run`, apart from its arguments: frames in order from
//! a source, stage 1 and the tracker frame by frame, the relation model
//! over each window as it closes, and the robot bridge on each window's
//! graph. `benches/run.rs` includes this file, so the long-stream memory
//! benchmark drives exactly this code.

use anyhow::{Context, Result};
use psg4d_agent::{Bridge, Session, Window};
use psg4d_data::stream::StreamEnd;
use psg4d_data::Video;
use psg4d_model::pipeline::{Online, Pipeline, WindowGraph};
use std::path::Path;
use std::time::Instant;

/// A stream's settings.
pub struct Settings<'a> {
    /// Frame rate.
    pub fps: f64,
    /// Window length, frames.
    pub window_frames: u32,
    /// Also write each window's scene graph here (`window_<k>.json`).
    pub graphs: Option<&'a Path>,
}

/// One frame done: its number, its latency (stage 1, tracking, and the
/// relation model when the frame closes a window) and the tube frames the
/// tracker holds after it.
pub struct FrameDone {
    pub t: u32,
    pub ms: f64,
    pub held: usize,
}

/// Hears of every frame after the tracker and of every closed window
/// after the bridge (the results published or recorded); the defaults do
/// nothing.
pub trait Observer {
    fn frame(&mut self, _video: &dyn Video, _t: u32, _online: &Online) -> Result<()> {
        Ok(())
    }
    fn window(&mut self, _wg: &WindowGraph, _action: &psg4d_agent::ActionOut) -> Result<()> {
        Ok(())
    }
}

/// An observer that does nothing (`benches/run.rs`, which includes this
/// file).
#[allow(dead_code)]
pub struct Quiet;

impl Observer for Quiet {}

/// How a stream went.
pub struct Summary {
    pub end: StreamEnd,
    pub frames: u32,
    pub mean_ms: f64,
    pub max_ms: f64,
    /// The bridge's closing line (windows, who chose the actions).
    pub bridge: String,
}

/// Runs a stream to its end. `wait(t)` blocks until frame `t` of `video`
/// is ready (`None`) or says why the stream ended; `frame_done` hears of
/// every frame, `say` gets every window's update text.
#[allow(clippy::too_many_arguments)]
pub fn drive(
    p: &Pipeline,
    video: &dyn Video,
    wait: &mut dyn FnMut(u32) -> Option<StreamEnd>,
    s: &Settings,
    mut bridge: Bridge,
    frame_done: &mut dyn FnMut(&FrameDone),
    say: &mut dyn FnMut(&str),
    observer: &mut dyn Observer,
) -> Result<Summary> {
    if let Some(d) = s.graphs {
        std::fs::create_dir_all(d).with_context(|| format!("{}", d.display()))?;
    }
    let mut online = Online::new(p, s.window_frames, video.id())?;
    let mut session = Session::new();
    // Only the window count: actions go to the sink as they are chosen,
    // and the bridge tallies who chose them.
    let mut windows = 0usize;
    let (mut t, mut lat_sum, mut lat_max) = (0u32, 0f64, 0f64);
    let end = loop {
        if let Some(why) = wait(t) {
            break why;
        }
        let t0 = Instant::now();
        let closed = online.frame(video, t)?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        lat_sum += ms;
        lat_max = lat_max.max(ms);
        frame_done(&FrameDone {
            t,
            ms,
            held: online.held_frames(),
        });
        observer.frame(video, t, &online)?;
        if let Some(wg) = &closed {
            window(&mut bridge, &mut session, wg, s, windows, say, observer)?;
            windows += 1;
        }
        t += 1;
    };
    if let Some(wg) = online.finish(video, t)? {
        window(&mut bridge, &mut session, &wg, s, windows, say, observer)?;
    }
    Ok(Summary {
        end,
        frames: t,
        mean_ms: lat_sum / t.max(1) as f64,
        max_ms: lat_max,
        bridge: bridge.finish()?,
    })
}

fn window(
    bridge: &mut Bridge,
    session: &mut Session,
    wg: &WindowGraph,
    s: &Settings,
    index: usize,
    say: &mut dyn FnMut(&str),
    observer: &mut dyn Observer,
) -> Result<()> {
    if let Some(d) = s.graphs {
        psg4d_core::write_scene_graph(&d.join(format!("window_{index}.json")), &wg.graph)?;
    }
    let w = Window {
        index,
        start: wg.start as f64 / s.fps,
        end: wg.end as f64 / s.fps,
    };
    let action = bridge.window(session, &wg.graph, s.fps, &w, say)?;
    observer.window(wg, &action)
}
