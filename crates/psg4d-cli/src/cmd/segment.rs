//! `psg4d segment`: stage 1 and tracking on a video.

use super::open_video;
use crate::args::SegmentArgs;
use crate::progress::Bar;
use anyhow::{bail, Context, Result};
use psg4d_data::Progress;
use psg4d_model::tubes::TubeMaker;
use std::path::Path;
use std::process::ExitCode;

pub fn run(a: SegmentArgs) -> Result<ExitCode> {
    segment(&a.model, &a.video, a.id.as_deref(), &a.out)
}

/// Stage 1 and tracking with an RGB-D or a point-cloud model; a point
/// model's tubes index each frame's cloud (as `psg4d points --max-depth`
/// with the model's depth limit makes it).
fn segment(model: &Path, video: &Path, id: Option<&str>, out: &Path) -> Result<ExitCode> {
    let stage1 = psg4d_model::pipeline::FrontEnd::load(model, &super::device())?;
    let (vid, vocab) = video_and_vocabulary(video, id, stage1.num_classes(), out)?;
    let bar = Bar::new(vid.num_frames() as u64, "segment");
    let t0 = std::time::Instant::now();
    let (g, tracks) = stage1.track(vid.as_ref(), &vocab, &mut |_| bar.frame())?;
    bar.0.finish_and_clear();
    psg4d_core::write_scene_graph(&out.join("scene_graph.json"), &g)?;
    psg4d_model::tubes::save_features(&out.join("features.safetensors"), &tracks)?;
    let what = if g.modality == psg4d_core::Modality::Points {
        format!("point tracks (max depth {} m)", stage1.depth_scale())
    } else {
        "tracks".to_string()
    };
    println!(
        "{} frames in {:.1} s: {} {what}; scene graph and feature tubes in {}",
        vid.num_frames(),
        t0.elapsed().as_secs_f64(),
        tracks.len(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// The video, and the vocabulary of its ground truth, which must have the
/// model's `classes` categories; creates `out`.
fn video_and_vocabulary(
    video: &Path,
    id: Option<&str>,
    classes: usize,
    out: &Path,
) -> Result<(Box<dyn psg4d_data::Video>, psg4d_core::Vocabulary)> {
    let (vid, ground_truth) = open_video(video, id)?;
    let vocab = ground_truth(false)
        .with_context(|| {
            format!(
                "{}: no ground truth to take the vocabulary from",
                video.display()
            )
        })?
        .vocabulary;
    if vocab.num_categories() != classes {
        bail!(
            "the model predicts {classes} categories but the video's vocabulary has {}",
            vocab.num_categories()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("{}", out.display()))?;
    Ok((vid, vocab))
}
