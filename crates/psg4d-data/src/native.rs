//! The native layout (`docs/formats.md` §2): what psg4d writes and reads fastest.

use crate::error::{DataError, Result};
use crate::frame::{
    read_png16, read_rgb, write_png16, write_rgb, Camera, DepthMap, PanopticMap, RgbImage,
};
use crate::video::{Dataset, Layout, Video};
use psg4d_core::io::write_atomic;
use psg4d_core::{read_scene_graph, write_scene_graph, SceneGraph4D, Vocabulary};
use psg4d_geometry::{Intrinsics, Mat4};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The `format` tag of `dataset.json`.
pub const DATASET_FORMAT: &str = "psg4d-dataset";

/// `dataset.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DatasetFile {
    pub format: String,
    pub version: u32,
    pub vocabulary: Vocabulary,
    #[serde(default)]
    pub splits: BTreeMap<String, Vec<String>>,
    pub videos: Vec<String>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// `<video>/camera.json`: intrinsics, per-frame camera-to-world poses
/// (+X right, +Y down, +Z forward), depth scale (metres per PNG unit), fps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraFile {
    pub intrinsics: Intrinsics,
    pub depth_scale: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fps: Option<f64>,
    pub camera_to_world: Vec<Mat4>,
}

impl CameraFile {
    /// Reads a `camera.json`, checking the depth scale.
    pub(crate) fn read(path: &Path) -> Result<Self> {
        let camera: CameraFile = read_json(path)?;
        if !(camera.depth_scale.is_finite() && camera.depth_scale > 0.0) {
            return Err(DataError::invalid(
                path,
                format!(
                    "depth_scale: expected a positive number, found {}",
                    camera.depth_scale
                ),
            ));
        }
        Ok(camera)
    }

    /// A 16-bit depth PNG of this camera's size, in metres.
    pub(crate) fn read_depth(&self, path: &Path) -> Result<DepthMap> {
        let (w, h) = (self.intrinsics.width, self.intrinsics.height);
        let raw = read_png16(path, w, h, "depth")?;
        let s = self.depth_scale as f32;
        Ok(DepthMap {
            width: w,
            height: h,
            metres: raw.into_iter().map(|d| d as f32 * s).collect(),
        })
    }
}

/// The folder name of a video id: ids of published datasets may hold `/`
/// (HOI4D paths), which becomes `__`.
pub fn video_dir_name(id: &str) -> String {
    id.replace('/', "__")
}

/// Frame file name: six-digit zero-padded index.
pub fn frame_name(t: u32, ext: &str) -> String {
    format!("{t:06}.{ext}")
}

/// Reads a JSON file (size-limited), naming the failing field on error.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = psg4d_core::io::read_limited(path, psg4d_core::io::max_json_bytes())
        .map_err(|e| DataError::io(path, e))?;
    let mut de = serde_json::Deserializer::from_slice(&bytes);
    serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let field = e.path().to_string();
        DataError::invalid(path, format!("at {field}: {}", e.into_inner()))
    })
}

/// Writes `value` as pretty JSON with a final newline, atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut bytes = serde_json::to_vec_pretty(value).expect("serialisable");
    bytes.push(b'\n');
    write_atomic(path, &bytes).map_err(|e| DataError::io(path, e))
}

/// A dataset in the native layout.
pub struct NativeDataset {
    root: PathBuf,
    file: DatasetFile,
}

impl NativeDataset {
    /// Opens `root/dataset.json`.
    pub fn open(root: &Path) -> Result<Self> {
        let path = root.join("dataset.json");
        let file: DatasetFile = read_json(&path)?;
        if file.format != DATASET_FORMAT {
            return Err(DataError::invalid(
                &path,
                format!(
                    "format: expected \"{DATASET_FORMAT}\", found {:?}",
                    file.format
                ),
            ));
        }
        if file.version != 1 {
            return Err(DataError::invalid(
                &path,
                format!("version: expected 1, found {}", file.version),
            ));
        }
        let mut seen = std::collections::HashSet::new();
        for (i, v) in file.videos.iter().enumerate() {
            if !seen.insert(v) {
                return Err(DataError::invalid(
                    &path,
                    format!("videos[{i}]: duplicate video id {v:?}"),
                ));
            }
            if let Some(why) = psg4d_core::io::unsafe_relative(&video_dir_name(v)) {
                return Err(DataError::invalid(
                    &path,
                    format!("videos[{i}]: {v:?} cannot name a folder inside the dataset ({why})"),
                ));
            }
        }
        for (split, ids) in &file.splits {
            for (i, v) in ids.iter().enumerate() {
                if !seen.contains(v) {
                    return Err(DataError::invalid(
                        &path,
                        format!("splits.{split}[{i}]: video {v:?} is not listed in videos"),
                    ));
                }
            }
        }
        Ok(Self {
            root: root.to_path_buf(),
            file,
        })
    }

    fn dir(&self, id: &str) -> Result<PathBuf> {
        if !self.file.videos.iter().any(|v| v == id) {
            return Err(DataError::invalid(
                &self.root.join("dataset.json"),
                format!("no video {id:?} in this dataset"),
            ));
        }
        Ok(self.root.join(video_dir_name(id)))
    }
}

impl Dataset for NativeDataset {
    fn layout(&self) -> Layout {
        Layout::Native
    }
    fn root(&self) -> &Path {
        &self.root
    }
    fn vocabulary(&self) -> &Vocabulary {
        &self.file.vocabulary
    }
    fn splits(&self) -> &BTreeMap<String, Vec<String>> {
        &self.file.splits
    }
    fn video_ids(&self) -> Vec<String> {
        self.file.videos.clone()
    }
    fn video(&self, id: &str) -> Result<Box<dyn Video>> {
        Ok(Box::new(NativeVideo::open(&self.dir(id)?, id)?))
    }
    fn scene_graph(&self, id: &str, tubes: bool) -> Result<SceneGraph4D> {
        let path = self.dir(id)?.join("scene_graph.json");
        let mut g = read_scene_graph(&path)?;
        if g.video_id != id {
            return Err(DataError::invalid(
                &path,
                format!(
                    "video_id: expected {id:?} (as listed in dataset.json), found {:?}",
                    g.video_id
                ),
            ));
        }
        if g.vocabulary != self.file.vocabulary {
            return Err(DataError::invalid(
                &path,
                "vocabulary: differs from the vocabulary in dataset.json",
            ));
        }
        if !tubes {
            for e in &mut g.entities {
                e.tube = Default::default();
                e.centroids = None;
            }
        }
        Ok(g)
    }
    fn notes(&self) -> Vec<String> {
        Vec::new()
    }
}

/// A video folder of the native layout.
pub struct NativeVideo {
    id: String,
    dir: PathBuf,
    camera: CameraFile,
}

impl NativeVideo {
    /// Opens `<dir>/camera.json`; frames are read on demand.
    pub fn open(dir: &Path, id: &str) -> Result<Self> {
        let camera = CameraFile::read(&dir.join("camera.json"))?;
        Ok(Self {
            id: id.to_string(),
            dir: dir.to_path_buf(),
            camera,
        })
    }

    fn frame(&self, kind: &str, t: u32) -> Result<PathBuf> {
        let p = self.dir.join(kind).join(frame_name(t, "png"));
        if t >= self.num_frames() {
            return Err(DataError::invalid(
                &p,
                format!("frame {t} outside [0, {})", self.num_frames()),
            ));
        }
        Ok(p)
    }
}

impl Video for NativeVideo {
    fn id(&self) -> &str {
        &self.id
    }
    fn num_frames(&self) -> u32 {
        self.camera.camera_to_world.len() as u32
    }
    fn size(&self) -> (u32, u32) {
        (self.camera.intrinsics.height, self.camera.intrinsics.width)
    }
    fn fps(&self) -> Option<f64> {
        self.camera.fps
    }
    fn rgb(&self, t: u32) -> Result<RgbImage> {
        let (h, w) = self.size();
        read_rgb(&self.frame("rgb", t)?, w, h)
    }
    fn depth(&self, t: u32) -> Result<DepthMap> {
        self.camera.read_depth(&self.frame("depth", t)?)
    }
    fn camera(&self, t: u32) -> Result<Camera> {
        let p = self.dir.join("camera.json");
        let pose = self.camera.camera_to_world.get(t as usize).ok_or_else(|| {
            DataError::invalid(&p, format!("frame {t} outside [0, {})", self.num_frames()))
        })?;
        Ok(Camera {
            intrinsics: self.camera.intrinsics,
            camera_to_world: *pose,
        })
    }
    fn panoptic(&self, t: u32) -> Result<PanopticMap> {
        let (h, w) = self.size();
        let raw = read_png16(&self.frame("panoptic", t)?, w, h, "panoptic")?;
        Ok(PanopticMap {
            width: w,
            height: h,
            ids: raw.into_iter().map(u32::from).collect(),
        })
    }
}

/// Counts of values the native layout could not store exactly.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WriteReport {
    /// Depth pixels beyond 65.535 m (the 16-bit millimetre range), written as missing.
    pub depth_out_of_range: u64,
}

/// Metric depth as the native layout's 16-bit millimetres (0 = none), and
/// how many pixels lay beyond 65.535 m (written as none).
pub fn depth_to_mm(depth: &DepthMap) -> (Vec<u16>, u64) {
    let mut out_of_range = 0;
    let mm = depth
        .metres
        .iter()
        .map(|&d| {
            let v = (d as f64 * 1000.0).round();
            if v.is_nan() || v <= 0.0 {
                0
            } else if v > 65535.0 {
                out_of_range += 1;
                0
            } else {
                v as u16
            }
        })
        .collect();
    (mm, out_of_range)
}

/// Writes one frame (RGB, depth, panoptic ids) into a native video folder.
pub fn write_frame(
    dir: &Path,
    t: u32,
    rgb: &RgbImage,
    depth: &DepthMap,
    panoptic: &PanopticMap,
) -> Result<WriteReport> {
    let mut report = WriteReport::default();
    write_rgb(&dir.join("rgb").join(frame_name(t, "png")), rgb)?;
    let (mm, out) = depth_to_mm(depth);
    report.depth_out_of_range += out;
    write_png16(
        &dir.join("depth").join(frame_name(t, "png")),
        depth.width,
        depth.height,
        mm,
    )?;
    let pan_path = dir.join("panoptic").join(frame_name(t, "png"));
    let mut ids = Vec::with_capacity(panoptic.ids.len());
    for &id in &panoptic.ids {
        ids.push(u16::try_from(id).map_err(|_| {
            DataError::invalid(
                &pan_path,
                format!("entity id {id} does not fit the 16-bit panoptic PNG (max 65535)"),
            )
        })?);
    }
    write_png16(&pan_path, panoptic.width, panoptic.height, ids)?;
    Ok(report)
}

/// Writes `camera.json` of a native video folder.
pub fn write_camera(dir: &Path, camera: &CameraFile) -> Result<()> {
    write_json(&dir.join("camera.json"), camera)
}

/// Writes `scene_graph.json` (validated, atomically); written last, so its
/// presence marks a finished video.
pub fn write_graph(dir: &Path, graph: &SceneGraph4D) -> Result<()> {
    Ok(write_scene_graph(&dir.join("scene_graph.json"), graph)?)
}

/// Writes `dataset.json`.
pub fn write_dataset_file(root: &Path, file: &DatasetFile) -> Result<()> {
    write_json(&root.join("dataset.json"), file)
}
