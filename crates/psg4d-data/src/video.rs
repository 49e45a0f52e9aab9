//! The video and dataset abstractions every reader implements.

use crate::error::Result;
use crate::frame::{Camera, DepthMap, PanopticMap, RgbImage};
use psg4d_core::{SceneGraph4D, Vocabulary};
use std::collections::BTreeMap;
use std::path::Path;

/// One RGB-D video with lazy per-frame access: nothing is read until a frame
/// is asked for, so a 900-frame video is never held in memory whole.
pub trait Video: Send + Sync {
    /// The video's id in its dataset.
    fn id(&self) -> &str;
    /// Number of frames.
    fn num_frames(&self) -> u32;
    /// `(height, width)` in pixels.
    fn size(&self) -> (u32, u32);
    /// Frames per second, when the layout records it.
    fn fps(&self) -> Option<f64>;
    /// 8-bit RGB of frame `t`.
    fn rgb(&self, t: u32) -> Result<RgbImage>;
    /// Metric depth of frame `t` (0 = missing).
    fn depth(&self, t: u32) -> Result<DepthMap>;
    /// Camera of frame `t`.
    fn camera(&self, t: u32) -> Result<Camera>;
    /// Panoptic entity ids of frame `t` (0 = void).
    fn panoptic(&self, t: u32) -> Result<PanopticMap>;
    /// Mask values the reader read as void because the annotation names no
    /// entity for them, with their pixels and frames (over the frames read
    /// so far), so a caller can say so.
    fn void_ids(&self) -> crate::tubes::UnknownIds {
        crate::tubes::UnknownIds::default()
    }
    /// The capture time of frame `t` (nanoseconds since the epoch), when
    /// the source records one (a robot recording's header stamps).
    fn stamp_ns(&self, _t: u32) -> Option<i64> {
        None
    }
    /// How frame `t`'s pixels map to camera rays: pinhole intrinsics, or a
    /// layout's own convention (the SAIL-VOS NDC rule for PSG4D-GTA).
    fn projection(&self, t: u32) -> Result<psg4d_geometry::Projection> {
        Ok(psg4d_geometry::Projection::Pinhole(
            self.camera(t)?.intrinsics,
        ))
    }
}

/// Notes a dataset and its open videos share, each kept once, in order.
#[derive(Debug, Default, Clone)]
pub(crate) struct Notes(std::sync::Arc<std::sync::Mutex<Vec<String>>>);

impl Notes {
    pub(crate) fn new(list: Vec<String>) -> Self {
        Notes(std::sync::Arc::new(std::sync::Mutex::new(list)))
    }
    pub(crate) fn push(&self, n: String) {
        let mut list = self.0.lock().unwrap();
        if !list.contains(&n) {
            list.push(n);
        }
    }
    /// Replaces the note starting with `key` (or adds it).
    pub(crate) fn set(&self, key: &str, n: String) {
        let mut list = self.0.lock().unwrap();
        match list.iter_mut().find(|x| x.starts_with(key)) {
            Some(x) => *x = n,
            None => list.push(n),
        }
    }
    pub(crate) fn list(&self) -> Vec<String> {
        self.0.lock().unwrap().clone()
    }
}

/// Which on-disk layout a dataset uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    Native,
    Gta,
    Hoi,
}

impl std::fmt::Display for Layout {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(match self {
            Layout::Native => "native",
            Layout::Gta => "PSG4D-GTA",
            Layout::Hoi => "PSG4D-HOI",
        })
    }
}

/// A dataset in any supported layout.
pub trait Dataset: Send + Sync {
    /// Its layout.
    fn layout(&self) -> Layout;
    /// Its root folder.
    fn root(&self) -> &Path;
    /// The vocabulary from its annotation file.
    fn vocabulary(&self) -> &Vocabulary;
    /// Split name → video ids.
    fn splits(&self) -> &BTreeMap<String, Vec<String>>;
    /// All video ids, in annotation order.
    fn video_ids(&self) -> Vec<String>;
    /// Opens a video for lazy frame access.
    fn video(&self, id: &str) -> Result<Box<dyn Video>>;
    /// The ground-truth scene graph. With `tubes = false` entities carry
    /// empty tubes and no frame file is read (fast, for statistics).
    fn scene_graph(&self, id: &str, tubes: bool) -> Result<SceneGraph4D>;
    /// Which variants of the layout were found, and anything the reader
    /// had to decide (shown to the user, never silently applied).
    fn notes(&self) -> Vec<String>;
    /// What lenient reading skipped so far (empty when reading strictly).
    fn skipped(&self) -> Vec<crate::lenient::Skip> {
        Vec::new()
    }
}
