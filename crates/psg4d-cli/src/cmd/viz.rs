//! `psg4d viz`: masks, labels and a relation timeline as PNG frames and a
//! GIF, and/or a Rerun recording.

use super::open_any_video;
use crate::args::VizArgs;
use crate::progress::Bar;
use anyhow::{bail, Context, Result};
use psg4d_data::Progress;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub fn run(a: VizArgs) -> Result<ExitCode> {
    viz_cmd(
        &a.video,
        a.id.as_deref(),
        &a.bag,
        a.graph.as_deref(),
        a.rows,
        a.every,
        a.out.as_deref(),
        a.rerun.as_deref(),
    )
}

/// `psg4d viz`: PNG frames and a GIF into `out`, and/or a Rerun recording.
#[allow(clippy::too_many_arguments)]
fn viz_cmd(
    video: &Path,
    id: Option<&str>,
    bag: &crate::args::BagArgs,
    graph: Option<&Path>,
    rows: usize,
    every: u32,
    out: Option<&Path>,
    rerun: Option<&Path>,
) -> Result<ExitCode> {
    crate::rrd::check(rerun)?;
    if every == 0 {
        bail!("--every: expected at least 1");
    }
    if let Some(out) = out {
        viz(video, id, bag, graph, rows, every, out)?;
    }
    if let Some(path) = rerun {
        let (vid, ground_truth) = open_any_video(video, id, bag)?;
        let g = match graph {
            Some(p) => psg4d_core::read_scene_graph(p)?,
            None => ground_truth(true)?,
        };
        crate::rrd::write(path, vid.as_ref(), &g, every)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Draws a video and its graph into `out`; returns the GIF's path.
pub fn viz(
    video: &Path,
    id: Option<&str>,
    bag: &crate::args::BagArgs,
    graph: Option<&Path>,
    rows: usize,
    every: u32,
    out: &Path,
) -> Result<PathBuf> {
    if every == 0 {
        bail!("--every: expected at least 1");
    }
    let (vid, ground_truth) = open_any_video(video, id, bag)?;
    let g = match graph {
        Some(p) => psg4d_core::read_scene_graph(p)?,
        None => ground_truth(true)?,
    };
    let opts = psg4d_viz::VizOptions {
        rows,
        ..Default::default()
    };
    let frames_dir = out.join("frames");
    std::fs::create_dir_all(&frames_dir).with_context(|| format!("{}", frames_dir.display()))?;
    let n = vid.num_frames().min(g.num_frames);
    let bar = Bar::new(n.div_ceil(every) as u64, "viz");
    let mut shown = Vec::new();
    for t in (0..n).step_by(every as usize) {
        let rgb = vid.rgb(t)?;
        let img = psg4d_viz::render_frame(&rgb, &g, t, &opts)?;
        let p = frames_dir.join(format!("{t:06}.png"));
        psg4d_data::frame::write_rgb(&p, &img)?;
        shown.push(img);
        bar.frame();
    }
    bar.0.finish_and_clear();
    let gif = out.join("preview.gif");
    psg4d_viz::write_gif(&gif, &shown, vid.fps().unwrap_or(10.0) / every as f64)?;
    println!(
        "wrote {} frames to {} and {}",
        shown.len(),
        frames_dir.display(),
        gif.display()
    );
    Ok(gif)
}
