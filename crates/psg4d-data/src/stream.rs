//! A video that is still being recorded: a folder in the native video
//! layout that a camera process fills frame by frame.
//!
//! `camera.json` gives intrinsics, depth scale and fps (its
//! `camera_to_world` list may be empty or short: missing poses read as
//! identity). Frame `t` is ready when both `rgb/<t>.png` and
//! `depth/<t>.png` exist (six-digit names, as in the native layout; a
//! writer should write to a temporary name and rename). The stream ends at
//! a file named `END`, or when no new frame arrives within the timeout.

use crate::error::{DataError, Result};
use crate::frame::{read_rgb, Camera, DepthMap, PanopticMap, RgbImage};
use crate::native::{frame_name, CameraFile};
use crate::video::Video;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// The name of the end-of-stream marker.
pub const END_MARKER: &str = "END";

/// Why waiting for a frame stopped without one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StreamEnd {
    /// The `END` marker appeared.
    Marker,
    /// No frame within the timeout.
    Timeout,
    /// A recording played to its last frame.
    Recording,
}

/// A growing native video folder.
pub struct StreamVideo {
    id: String,
    dir: PathBuf,
    camera: CameraFile,
    ready: AtomicU32,
}

impl StreamVideo {
    /// Opens `<dir>/camera.json` (waiting up to `timeout` for it to appear).
    pub fn open(dir: &Path, timeout: Duration) -> Result<Self> {
        let path = dir.join("camera.json");
        let t0 = Instant::now();
        while !path.is_file() {
            if t0.elapsed() >= timeout {
                return Err(DataError::invalid(
                    &path,
                    format!("no camera.json after {:.1} s", timeout.as_secs_f64()),
                ));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let camera = CameraFile::read(&path)?;
        Ok(StreamVideo {
            id: dir
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "stream".into()),
            dir: dir.to_path_buf(),
            camera,
            ready: AtomicU32::new(0),
        })
    }

    fn path(&self, kind: &str, t: u32) -> PathBuf {
        self.dir.join(kind).join(frame_name(t, "png"))
    }

    /// Waits until frame `t` is ready (`Ok(None)`), or says why the stream
    /// ended. Polls every `poll`.
    pub fn wait(&self, t: u32, timeout: Duration, poll: Duration) -> Option<StreamEnd> {
        let t0 = Instant::now();
        loop {
            if self.path("rgb", t).is_file() && self.path("depth", t).is_file() {
                self.ready.fetch_max(t + 1, Ordering::SeqCst);
                return None;
            }
            if self.dir.join(END_MARKER).exists() {
                // A frame finished just before the marker still counts.
                if self.path("rgb", t).is_file() && self.path("depth", t).is_file() {
                    continue;
                }
                return Some(StreamEnd::Marker);
            }
            if t0.elapsed() >= timeout {
                return Some(StreamEnd::Timeout);
            }
            std::thread::sleep(poll);
        }
    }

    fn check(&self, t: u32, kind: &str) -> Result<PathBuf> {
        let p = self.path(kind, t);
        if t >= self.num_frames() {
            return Err(DataError::invalid(
                &p,
                format!(
                    "frame {t} has not arrived yet ({} so far)",
                    self.num_frames()
                ),
            ));
        }
        Ok(p)
    }
}

impl Video for StreamVideo {
    fn id(&self) -> &str {
        &self.id
    }
    /// Frames that have arrived so far.
    fn num_frames(&self) -> u32 {
        self.ready.load(Ordering::SeqCst)
    }
    fn size(&self) -> (u32, u32) {
        (self.camera.intrinsics.height, self.camera.intrinsics.width)
    }
    fn fps(&self) -> Option<f64> {
        self.camera.fps
    }
    fn rgb(&self, t: u32) -> Result<RgbImage> {
        let (h, w) = self.size();
        read_rgb(&self.check(t, "rgb")?, w, h)
    }
    fn depth(&self, t: u32) -> Result<DepthMap> {
        self.camera.read_depth(&self.check(t, "depth")?)
    }
    fn camera(&self, t: u32) -> Result<Camera> {
        Ok(Camera {
            intrinsics: self.camera.intrinsics,
            camera_to_world: self
                .camera
                .camera_to_world
                .get(t as usize)
                .copied()
                .unwrap_or(psg4d_geometry::IDENTITY),
        })
    }
    fn panoptic(&self, t: u32) -> Result<PanopticMap> {
        Err(DataError::invalid(
            &self.path("panoptic", t),
            "a live stream has no ground-truth panoptic maps".to_string(),
        ))
    }
}
