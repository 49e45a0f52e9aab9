//! One module per subcommand; each has `run(args)`. Helpers more than one
//! command needs are here.

pub mod agent;
pub mod bench;
pub mod calibrate;
pub mod convert;
pub mod demo;
pub mod doctor;
pub mod eval;
pub mod infer;
pub mod info;
pub mod points;
pub mod robot;
pub mod run;
pub mod segment;
pub mod simulate;
pub mod train;
pub mod validate;
pub mod viz;

use anyhow::{bail, Result};
use psg4d_data::open_dataset;
use std::path::Path;

pub fn is_graph_file(path: &Path) -> bool {
    path.is_file() && path.extension().is_some_and(|e| e == "json")
}

pub fn print_notes(notes: &[String]) {
    for n in notes {
        println!("note: {n}");
    }
}

/// Reads a video's ground-truth scene graph (with or without tubes).
pub type GroundTruth = Box<dyn Fn(bool) -> Result<psg4d_core::SceneGraph4D>>;

/// A video given as a native video folder, or as a dataset folder and
/// `--id`, with a reader for its ground truth.
pub fn open_video(
    video: &Path,
    id: Option<&str>,
) -> Result<(Box<dyn psg4d_data::Video>, GroundTruth)> {
    open_any_video(video, id, &crate::args::BagArgs::default())
}

/// Opens a robot recording as a video, saying on stderr which topics it
/// reads and why, and what it noticed.
pub fn open_bag_video(
    path: &Path,
    bag: &crate::args::BagArgs,
) -> Result<psg4d_data::ros::video::BagVideo> {
    let v = psg4d_data::ros::video::BagVideo::open(path, &bag.options()?)?;
    for w in &v.choice.why {
        eprintln!("recording: {w}");
    }
    for n in &v.notes {
        eprintln!("note: {}: {n}", path.display());
    }
    Ok(v)
}

/// [`open_video`], and a robot recording (rosbag2 MCAP or SQLite3, ROS 1
/// bag) read with `bag`; a recording has no ground truth.
pub fn open_any_video(
    video: &Path,
    id: Option<&str>,
    bag: &crate::args::BagArgs,
) -> Result<(Box<dyn psg4d_data::Video>, GroundTruth)> {
    if psg4d_data::ros::is_bag(video) {
        if id.is_some() {
            bail!("--id: a recording is one video; leave --id out");
        }
        let v = open_bag_video(video, bag)?;
        let path = video.to_path_buf();
        return Ok((
            Box::new(v),
            Box::new(move |_| {
                bail!(
                    "{}: a recording has no ground-truth scene graph (give one with --graph)",
                    path.display()
                )
            }),
        ));
    }
    match id {
        Some(id) => {
            let ds = open_dataset(video, None)?;
            let vid = ds.video(id)?;
            let id = id.to_string();
            Ok((vid, Box::new(move |tubes| Ok(ds.scene_graph(&id, tubes)?))))
        }
        None => {
            if !video.join("camera.json").is_file() {
                bail!(
                    "{}: not a native video folder (no camera.json); give a dataset with --id ID",
                    video.display()
                );
            }
            let name = video
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let vid = psg4d_data::native::NativeVideo::open(video, &name)?;
            let path = video.join("scene_graph.json");
            Ok((
                Box::new(vid),
                Box::new(move |_| Ok(psg4d_core::read_scene_graph(&path)?)),
            ))
        }
    }
}

/// The device every command loads its models onto and runs them on: the
/// CPU (our kernels). The one place the CLI chooses it.
pub fn device() -> psg4d_model::Device {
    psg4d_model::Device::Cpu
}

/// Refuses a stage-1 model (from `model`) whose categories differ from the
/// dataset's (at `data`).
pub fn check_categories(
    stage1: &dyn psg4d_model::tubes::TubeMaker,
    model: &Path,
    ds: &dyn psg4d_data::Dataset,
    data: &Path,
) -> Result<()> {
    if stage1.num_classes() != ds.vocabulary().num_categories() {
        bail!(
            "{}: the stage-1 model predicts {} categories but {} has {}",
            model.display(),
            stage1.num_classes(),
            data.display(),
            ds.vocabulary().num_categories()
        );
    }
    Ok(())
}
