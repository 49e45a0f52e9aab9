//! A recording written as a native video folder (`rgb/`, `depth/` in
//! 16-bit millimetres, `camera.json`), with `recording.json` saying which
//! topics it came from and each frame's header stamp. Every file is
//! written atomically and `camera.json` last: a rerun after a crash skips
//! the frames already there and finishes the rest.

use super::video::BagVideo;
use crate::convert::Progress;
use crate::error::{DataError, Result};
use crate::native::{frame_name, write_camera, CameraFile};
use crate::video::Video;
use std::path::Path;

/// What converting did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BagConvertReport {
    pub written: u32,
    /// Frames found already written (a resumed conversion).
    pub skipped: u32,
    /// Whether the folder was already complete.
    pub finished_before: bool,
    /// Depth pixels beyond 65.535 m, written as missing.
    pub depth_out_of_range: u64,
}

/// Converts `v` into the native video folder `out`.
pub fn convert_bag(v: &BagVideo, out: &Path, progress: &dyn Progress) -> Result<BagConvertReport> {
    let _claim = psg4d_core::io::claim_output(out)?;
    let mut r = BagConvertReport::default();
    let cam_path = out.join("camera.json");
    let n = v.num_frames();
    if let Ok(bytes) = std::fs::read(&cam_path) {
        if let Ok(c) = serde_json::from_slice::<CameraFile>(&bytes) {
            if c.camera_to_world.len() == n as usize {
                r.finished_before = true;
                r.skipped = n;
                return Ok(r);
            }
        }
    }
    for sub in ["rgb", "depth"] {
        let d = out.join(sub);
        std::fs::create_dir_all(&d).map_err(|e| DataError::io(&d, e))?;
    }
    progress.start_video(v.id(), n);
    for t in 0..n {
        let (rp, dp) = (
            out.join("rgb").join(frame_name(t, "png")),
            out.join("depth").join(frame_name(t, "png")),
        );
        if rp.is_file() && dp.is_file() {
            r.skipped += 1;
            progress.frame();
            continue;
        }
        let rgb = v.rgb(t)?;
        let depth = v.depth(t)?;
        let (mm, out) = crate::native::depth_to_mm(&depth);
        r.depth_out_of_range += out;
        crate::frame::write_rgb(&rp, &rgb)?;
        crate::frame::write_png16(&dp, depth.width, depth.height, mm)?;
        r.written += 1;
        progress.frame();
    }
    let stamps: Vec<i64> = (0..n).filter_map(|t| v.stamp_ns(t)).collect();
    let rec = serde_json::json!({
        "source": v.bag().path().display().to_string(),
        "format": v.bag().format(),
        "rgb_topic": v.choice.rgb,
        "depth_topic": v.choice.depth,
        "info_topic": v.choice.info,
        "pairs": v.pairing.pairs,
        "colour_without_depth": v.pairing.colour_alone,
        "depth_without_colour": v.pairing.depth_alone,
        "notes": v.notes,
        "stamps_ns": stamps,
    });
    let rp = out.join("recording.json");
    let text =
        serde_json::to_string_pretty(&rec).map_err(|e| DataError::invalid(&rp, e.to_string()))?;
    psg4d_core::io::write_atomic(&rp, format!("{text}\n").as_bytes())
        .map_err(|e| DataError::io(&rp, e))?;
    let cam = v.camera(0)?;
    write_camera(
        out,
        &CameraFile {
            intrinsics: cam.intrinsics,
            depth_scale: 0.001,
            fps: v.fps(),
            camera_to_world: (0..n)
                .map(|t| v.camera(t).map(|c| c.camera_to_world))
                .collect::<Result<_>>()?,
        },
    )?;
    Ok(r)
}
