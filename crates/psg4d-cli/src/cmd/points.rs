//! `psg4d points`: RGB-D frames as coloured point clouds.

use crate::args::PointsArgs;
use crate::progress::Bar;
use anyhow::{bail, Result};
use psg4d_data::{open_dataset, Progress};
use std::path::Path;
use std::process::ExitCode;

pub fn run(a: PointsArgs) -> Result<ExitCode> {
    let filter = match a.filter {
        crate::args::FilterArg::None => psg4d_data::points::PointFilter::None,
        crate::args::FilterArg::Official => psg4d_data::points::PointFilter::Official,
    };
    if psg4d_data::ros::is_bag(&a.dataset) {
        if a.video.is_some() {
            bail!("--video: a recording is one video; leave --video out");
        }
        let v = super::open_bag_video(&a.dataset, &a.bag)?;
        let opts = psg4d_data::points::PointsOptions {
            frames: 0..0,
            max_depth: a.max_depth,
            voxel: a.voxel,
            world: a.world,
            filter,
        };
        return bag_points(&v, a.frames.as_deref(), opts, &a.out);
    }
    let Some(video) = a.video.as_deref() else {
        bail!(
            "--video: which video of {} (a dataset)?",
            a.dataset.display()
        );
    };
    points(
        &a.dataset,
        video,
        a.frames.as_deref(),
        a.max_depth,
        a.voxel,
        a.world,
        filter,
        &a.out,
    )
}

fn check_points_options(max_depth: f64, voxel: Option<f64>) -> Result<()> {
    if !(max_depth.is_finite() && max_depth > 0.0) {
        bail!("--max-depth: expected a positive depth in metres, got {max_depth}");
    }
    if let Some(v) = voxel {
        if !(v.is_finite() && v > 0.0) {
            bail!("--voxel: expected a positive voxel size in metres, got {v}");
        }
    }
    Ok(())
}

/// A recording's frames as PLY clouds (no ground truth, so no graph).
fn bag_points(
    v: &psg4d_data::ros::video::BagVideo,
    frames: Option<&str>,
    mut opts: psg4d_data::points::PointsOptions,
    out: &Path,
) -> Result<ExitCode> {
    use psg4d_data::Video;
    check_points_options(opts.max_depth, opts.voxel)?;
    let n = v.num_frames();
    opts.frames = match frames {
        Some(f) => parse_frames(f, n)?,
        None => 0..n,
    };
    let _claim = psg4d_core::io::claim_output(out)?;
    let bar = Bar::new(opts.frames.len() as u64, "points");
    let mut total = 0usize;
    for t in opts.frames.clone() {
        let cloud = psg4d_data::points::frame_cloud_unlabelled(v, t, &opts)?;
        let path = out.join(format!("{t:06}.ply"));
        psg4d_core::io::write_atomic(&path, &psg4d_geometry::ply_bytes(&cloud))
            .map_err(|e| psg4d_data::DataError::io(&path, e))?;
        total += cloud.len();
        bar.frame();
    }
    bar.0.finish_and_clear();
    println!(
        "wrote {} point clouds ({} points, {:.0} per frame) to {}",
        opts.frames.len(),
        total,
        total as f64 / opts.frames.len() as f64,
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn parse_frames(s: &str, n: u32) -> Result<std::ops::Range<u32>> {
    let bad = || anyhow::anyhow!("--frames: expected a..b, a..=b or a frame index, got {s:?}");
    let num = |x: &str| x.trim().parse::<u32>().map_err(|_| bad());
    let r = if let Some((a, b)) = s.split_once("..=") {
        num(a)?..num(b)?.checked_add(1).ok_or_else(bad)?
    } else if let Some((a, b)) = s.split_once("..") {
        num(a)?..num(b)?
    } else {
        let a = num(s)?;
        a..a + 1
    };
    if r.start >= r.end || r.end > n {
        bail!("--frames: {s} is not a non-empty range within the video's {n} frames (0..{n})");
    }
    Ok(r)
}

#[allow(clippy::too_many_arguments)]
fn points(
    dataset: &Path,
    video: &str,
    frames: Option<&str>,
    max_depth: f64,
    voxel: Option<f64>,
    world: bool,
    filter: psg4d_data::points::PointFilter,
    out: &Path,
) -> Result<ExitCode> {
    check_points_options(max_depth, voxel)?;
    let ds = open_dataset(dataset, None)?;
    if !ds.video_ids().iter().any(|v| v == video) {
        bail!(
            "{}: no video {video:?} (has {} videos, e.g. {:?})",
            dataset.display(),
            ds.video_ids().len(),
            ds.video_ids().first()
        );
    }
    let n = ds.video(video)?.num_frames();
    let range = match frames {
        Some(f) => parse_frames(f, n)?,
        None => 0..n,
    };
    let opts = psg4d_data::points::PointsOptions {
        frames: range.clone(),
        max_depth,
        voxel,
        world,
        filter,
    };
    let _claim = psg4d_core::io::claim_output(out)?;
    let bar = Bar::new(range.len() as u64, "points");
    let mut total = 0usize;
    let mut dropped = Vec::new();
    let graph = psg4d_data::points::point_video(ds.as_ref(), video, &opts, &mut |t, cloud| {
        let path = out.join(format!("{t:06}.ply"));
        psg4d_core::io::write_atomic(&path, &psg4d_geometry::ply_bytes(cloud))
            .map_err(|e| psg4d_data::DataError::io(&path, e))?;
        total += cloud.len();
        if cloud.is_empty() && filter == psg4d_data::points::PointFilter::Official {
            dropped.push(t);
        }
        bar.frame();
        Ok(())
    })?;
    bar.0.finish_and_clear();
    psg4d_core::write_scene_graph(&out.join("scene_graph.json"), &graph)?;
    println!(
        "wrote {} point clouds ({} points, {:.0} per frame) and a points-modality scene graph ({} entities, {} relations) to {}",
        range.len(),
        total,
        total as f64 / range.len() as f64,
        graph.entities.len(),
        graph.relations.len(),
        out.display()
    );
    if !dropped.is_empty() {
        println!(
            "--filter official dropped {} frames (world extent over 10 m; their clouds are empty): {:?}",
            dropped.len(),
            dropped
        );
    }
    Ok(ExitCode::SUCCESS)
}
