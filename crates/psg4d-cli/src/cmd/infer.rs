//! `psg4d infer`: the whole pipeline on a video.

use super::open_any_video;
use crate::args::InferArgs;
use crate::progress::Bar;
use anyhow::{bail, Result};
use std::path::Path;
use std::process::ExitCode;

pub fn run(a: InferArgs) -> Result<ExitCode> {
    infer(
        &a.model,
        &a.video,
        a.id.as_deref(),
        &a.bag,
        &a.out,
        a.rerun.as_deref(),
        a.mcap.as_deref(),
    )
}

fn infer(
    model: &Path,
    video: &Path,
    id: Option<&str>,
    bag: &crate::args::BagArgs,
    out: &Path,
    rerun: Option<&Path>,
    mcap: Option<&Path>,
) -> Result<ExitCode> {
    crate::rrd::check(rerun)?;
    let p = psg4d_model::pipeline::Pipeline::load(model, &super::device())?;
    let input = p.stage1.input_size();
    if input.is_none() && rerun.is_some() {
        bail!("--rerun: recordings of point-modality graphs are not supported yet");
    }
    let (vid, _gt) = open_any_video(video, id, bag)?;
    let (h, w) = vid.size();
    if vid.num_frames() == 0 {
        bail!("{}: the video has no frames", video.display());
    }
    let entities = match input {
        Some([ih, iw]) => {
            if (h as usize, w as usize) != (ih, iw) {
                eprintln!(
                    "note: the video is {w}x{h}; frames are resized to the model's {iw}x{ih} input and masks come back at {w}x{h}"
                );
            }
            "entities"
        }
        None => "point entities",
    };
    let g = run_and_write(vid.as_ref(), out, entities, &mut |v, each| p.infer(v, each))?;
    if input.is_some() && g.entities.is_empty() {
        println!("no entity was detected: the graph is empty");
    }
    if let Some(path) = rerun {
        crate::rrd::write(path, vid.as_ref(), &g, 1)?;
    }
    if let Some(path) = mcap {
        if input.is_none() {
            bail!("--mcap: a point-modality graph has no panoptic images to write");
        }
        let world = bag.world_frame.as_deref();
        let w = psg4d_data::ros::results::write_results(path, vid.as_ref(), &g, world)?;
        println!(
            "wrote {} frames ({} messages) to {}",
            w.frames,
            w.messages,
            path.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

type InferFn<'a> = dyn FnMut(
        &dyn psg4d_data::Video,
        &mut dyn FnMut(u32),
    ) -> psg4d_model::Result<psg4d_core::SceneGraph4D>
    + 'a;

/// Runs `infer` with a progress bar, writes the graph to `out` and says
/// how fast it went and what it found (`entities` names them).
fn run_and_write(
    vid: &dyn psg4d_data::Video,
    out: &Path,
    entities: &str,
    infer: &mut InferFn,
) -> Result<psg4d_core::SceneGraph4D> {
    let bar = Bar::new(vid.num_frames() as u64, "infer");
    let t0 = std::time::Instant::now();
    let g = infer(vid, &mut |_| bar.0.inc(1))?;
    bar.0.finish_and_clear();
    let secs = t0.elapsed().as_secs_f64();
    psg4d_core::write_scene_graph(out, &g)?;
    println!(
        "{} frames in {secs:.1} s ({:.1} frames/s): {} {entities}, {} relations; written to {}",
        vid.num_frames(),
        vid.num_frames() as f64 / secs,
        g.entities.len(),
        g.relations.len(),
        out.display()
    );
    Ok(g)
}
