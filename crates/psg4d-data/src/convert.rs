//! Conversion of any readable layout into the native layout, resumable.

use crate::error::Result;
use crate::native::{
    video_dir_name, write_camera, write_dataset_file, write_frame, write_graph, CameraFile,
    DatasetFile, DATASET_FORMAT,
};
use crate::tubes::{add_frame, clear_unknown, entity_index, UnknownIds};
use crate::video::Dataset;
use psg4d_core::parse_scene_graph;
use std::path::Path;

/// Progress callbacks for long jobs (a CLI draws bars with them).
pub trait Progress: Sync {
    /// A video with `frames` frames starts.
    fn start_video(&self, _id: &str, _frames: u32) {}
    /// One frame finished.
    fn frame(&self) {}
}

/// No progress output.
pub struct Silent;
impl Progress for Silent {}

/// What a conversion did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ConvertReport {
    pub converted: Vec<String>,
    /// Videos already finished by an earlier run, left as they were.
    pub skipped: Vec<String>,
    /// Depth pixels beyond the 16-bit millimetre range, written as missing.
    pub depth_out_of_range: u64,
    /// What the reader decided or found (variants, unknown ids).
    pub notes: Vec<String>,
}

/// Whether `dir` holds a finished native video for `id`.
fn finished(dir: &Path, id: &str) -> bool {
    let p = dir.join("scene_graph.json");
    std::fs::read(&p)
        .ok()
        .and_then(|b| parse_scene_graph(&b, &p).ok())
        .is_some_and(|g| g.video_id == id)
}

/// Total frames of the videos, for sizing a progress bar.
pub fn total_frames(src: &dyn Dataset, ids: &[String]) -> Result<u64> {
    let mut n = 0u64;
    for id in ids {
        n += src.video(id)?.num_frames() as u64;
    }
    Ok(n)
}

/// What `--lenient` skipped, kept in `dataset.json` (key `"skipped"`) so
/// the converted dataset says what it lacks.
fn skipped_extra(src: &dyn Dataset) -> serde_json::Map<String, serde_json::Value> {
    let mut extra = serde_json::Map::new();
    let skipped: Vec<String> = src.skipped().iter().map(|s| s.to_string()).collect();
    if !skipped.is_empty() {
        extra.insert("skipped".into(), skipped.into());
    }
    extra
}

/// Converts every video of `src` into a native dataset at `dst`. Each file
/// is written atomically and `scene_graph.json` last, so a rerun after a
/// crash skips finished videos and redoes the one in progress.
pub fn convert_to_native(
    src: &dyn Dataset,
    dst: &Path,
    progress: &dyn Progress,
) -> Result<ConvertReport> {
    let _claim = psg4d_core::io::claim_output(dst)?;
    let mut report = ConvertReport::default();
    let ids = src.video_ids();
    for id in &ids {
        let dir = dst.join(video_dir_name(id));
        if finished(&dir, id) {
            report.skipped.push(id.clone());
            continue;
        }
        let video = src.video(id)?;
        let mut graph = src.scene_graph(id, false)?;
        let index = entity_index(&graph);
        let mut unknown = UnknownIds::default();
        progress.start_video(id, video.num_frames());
        let mut poses = Vec::with_capacity(video.num_frames() as usize);
        let mut intrinsics = None;
        for t in 0..video.num_frames() {
            let rgb = video.rgb(t)?;
            let depth = video.depth(t)?;
            let mut pan = video.panoptic(t)?;
            let cam = video.camera(t)?;
            intrinsics.get_or_insert(cam.intrinsics);
            poses.push(cam.camera_to_world);
            add_frame(&mut graph, &index, t, &pan, &mut unknown)?;
            clear_unknown(&mut pan, &index);
            report.depth_out_of_range +=
                write_frame(&dir, t, &rgb, &depth, &pan)?.depth_out_of_range;
            progress.frame();
        }
        let (h, w) = video.size();
        let intrinsics = intrinsics.unwrap_or(psg4d_geometry::Intrinsics {
            fx: 1.0,
            fy: 1.0,
            cx: 0.0,
            cy: 0.0,
            width: w,
            height: h,
        });
        write_camera(
            &dir,
            &CameraFile {
                intrinsics,
                depth_scale: 0.001,
                fps: video.fps(),
                camera_to_world: poses,
            },
        )?;
        if graph.fps.is_none() {
            graph.fps = video.fps();
        }
        write_graph(&dir, &graph)?;
        unknown.merge(video.void_ids());
        if let Some(s) = unknown.summary(id) {
            report.notes.push(s);
        }
        report.converted.push(id.clone());
    }
    write_dataset_file(
        dst,
        &DatasetFile {
            format: DATASET_FORMAT.to_string(),
            version: 1,
            vocabulary: src.vocabulary().clone(),
            splits: src.splits().clone(),
            videos: ids,
            extra: skipped_extra(src),
        },
    )?;
    let mut notes = src.notes();
    notes.append(&mut report.notes);
    report.notes = notes;
    Ok(report)
}
