//! The PSG4D-GTA layout (SAIL-VOS 3D frames + `sailvos3d.json`), read as published.

use crate::arrays::{
    expect_shape, floats_from_npy, npz_member, npz_names, read_npy_floats, read_npy_ids,
};
use crate::error::{DataError, Result};
use crate::frame::{read_rgb, Camera, DepthMap, PanopticMap, RgbImage};
use crate::native::read_json;
use crate::tubes::fill_tubes;
use crate::video::{Dataset, Layout, Video};
use psg4d_core::{Entity, MaskTube, Modality, Relation, SceneGraph4D, Span, Vocabulary};
use psg4d_geometry::{invert, mat_mul, sailvos, Mat4};
use serde::Deserialize;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Annotation file name of the layout.
pub const ANNOTATION_FILE: &str = "sailvos3d.json";

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct Objects {
    pub thing: Vec<String>,
    pub stuff: Vec<String>,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct Meta {
    pub num_frames: u32,
    pub width: u32,
    pub height: u32,
    #[serde(default)]
    pub fps: Option<f64>,
}

#[derive(Debug, Clone, Deserialize)]
pub(crate) struct ObjectEntry {
    pub object_id: u32,
    pub category: String,
}

#[derive(Debug, Clone, Deserialize)]
struct VideoEntry {
    video_id: String,
    meta: Meta,
    object: Vec<ObjectEntry>,
    #[serde(default)]
    relations: Vec<Value>,
}

#[derive(Debug, Clone, Deserialize)]
struct Annotation {
    objects: Objects,
    relations: Vec<String>,
    #[serde(default)]
    split: BTreeMap<String, Vec<String>>,
    data: Vec<VideoEntry>,
}

/// Parses a span value: `[start, end]` or a list of such pairs.
pub(crate) fn parse_spans(v: &Value) -> Option<Vec<Span>> {
    let pair = |v: &Value| -> Option<Span> {
        let a = v.as_array()?;
        if a.len() != 2 {
            return None;
        }
        Some(Span::new(
            u32::try_from(a[0].as_u64()?).ok()?,
            u32::try_from(a[1].as_u64()?).ok()?,
        ))
    };
    if let Some(s) = pair(v) {
        return Some(vec![s]);
    }
    let list = v.as_array()?;
    if list.is_empty() {
        return None;
    }
    list.iter().map(pair).collect()
}

pub(crate) fn as_id(v: &Value) -> Option<u32> {
    u32::try_from(v.as_u64()?).ok()
}

/// Builds the vocabulary, dropping repeated names (the published GTA lists
/// repeat some) and saying so in `notes`.
pub(crate) fn vocabulary(
    objects: &Objects,
    predicates: &[String],
    notes: &mut Vec<String>,
) -> Vocabulary {
    // Categories share one namespace (thing and stuff); predicates another.
    fn dedup(
        list: &[String],
        what: &str,
        seen: &mut std::collections::HashSet<String>,
        notes: &mut Vec<String>,
    ) -> Vec<String> {
        list.iter()
            .filter(|n| {
                let fresh = seen.insert(n.to_string());
                if !fresh {
                    notes.push(format!(
                        "vocabulary: {what} {n:?} repeated; later copy ignored"
                    ));
                }
                fresh
            })
            .cloned()
            .collect()
    }
    let mut categories = std::collections::HashSet::new();
    let thing = dedup(&objects.thing, "thing name", &mut categories, notes);
    let stuff = dedup(&objects.stuff, "stuff name", &mut categories, notes);
    let preds = dedup(predicates, "predicate", &mut Default::default(), notes);
    Vocabulary::new(thing, stuff, preds)
}

/// A PSG4D-GTA dataset.
pub struct GtaDataset {
    root: PathBuf,
    vocabulary: Vocabulary,
    splits: BTreeMap<String, Vec<String>>,
    videos: Vec<VideoEntry>,
    notes: Mutex<Vec<String>>,
}

impl GtaDataset {
    /// Reads `root/sailvos3d.json`; frames are read on demand.
    pub fn open(root: &Path) -> Result<Self> {
        let path = root.join(ANNOTATION_FILE);
        let ann: Annotation = read_json(&path)?;
        let mut notes = Vec::new();
        let vocabulary = vocabulary(&ann.objects, &ann.relations, &mut notes);
        let mut seen = std::collections::HashSet::new();
        for (i, v) in ann.data.iter().enumerate() {
            if !seen.insert(v.video_id.clone()) {
                return Err(DataError::invalid(
                    &path,
                    format!("data[{i}].video_id: duplicate video id {:?}", v.video_id),
                ));
            }
            if v.meta.width < 2 || v.meta.height < 2 {
                return Err(DataError::invalid(
                    &path,
                    format!(
                        "data[{i}].meta: expected width and height of at least 2, found {}x{}",
                        v.meta.width, v.meta.height
                    ),
                ));
            }
        }
        Ok(Self {
            root: root.to_path_buf(),
            vocabulary,
            splits: ann.split,
            videos: ann.data,
            notes: Mutex::new(notes),
        })
    }

    fn entry(&self, id: &str) -> Result<(usize, &VideoEntry)> {
        self.videos
            .iter()
            .enumerate()
            .find(|(_, v)| v.video_id == id)
            .ok_or_else(|| {
                DataError::invalid(
                    &self.root.join(ANNOTATION_FILE),
                    format!("no video {id:?} in data"),
                )
            })
    }

    fn graph_without_tubes(&self, index: usize, v: &VideoEntry) -> Result<SceneGraph4D> {
        let path = self.root.join(ANNOTATION_FILE);
        let mut g = SceneGraph4D::new(
            &v.video_id,
            v.meta.num_frames,
            v.meta.height,
            v.meta.width,
            Modality::Rgbd,
            self.vocabulary.clone(),
        );
        g.fps = v.meta.fps;
        for o in &v.object {
            g.entities
                .push(Entity::new(o.object_id, &o.category, MaskTube::new()));
        }
        for (k, r) in v.relations.iter().enumerate() {
            let bad = || {
                DataError::invalid(
                    &path,
                    format!("data[{index}].relations[{k}]: expected [subject_id, \"predicate\", object_id, [start, end] or [[start, end], ...]], found {r}"),
                )
            };
            let a = r.as_array().filter(|a| a.len() == 4).ok_or_else(bad)?;
            let (Some(s), Some(p), Some(o), Some(spans)) = (
                as_id(&a[0]),
                a[1].as_str(),
                as_id(&a[2]),
                parse_spans(&a[3]),
            ) else {
                return Err(bad());
            };
            g.relations.push(Relation::new(s, o, p, spans));
        }
        check_graph(&g, &path, index)?;
        Ok(g)
    }
}

/// Validates an annotation-built graph, naming the annotation entry.
pub(crate) fn check_graph(g: &SceneGraph4D, path: &Path, index: usize) -> Result<()> {
    let problems = psg4d_core::validate(g);
    if problems.is_empty() {
        return Ok(());
    }
    let list: Vec<String> = problems.iter().map(|p| format!("  {p}")).collect();
    Err(DataError::invalid(
        path,
        format!(
            "data[{index}] (video {}): {} problem(s) (paths in the scene-graph form):\n{}",
            g.video_id,
            problems.len(),
            list.join("\n")
        ),
    ))
}

impl Dataset for GtaDataset {
    fn layout(&self) -> Layout {
        Layout::Gta
    }
    fn root(&self) -> &Path {
        &self.root
    }
    fn vocabulary(&self) -> &Vocabulary {
        &self.vocabulary
    }
    fn splits(&self) -> &BTreeMap<String, Vec<String>> {
        &self.splits
    }
    fn video_ids(&self) -> Vec<String> {
        self.videos.iter().map(|v| v.video_id.clone()).collect()
    }
    fn video(&self, id: &str) -> Result<Box<dyn Video>> {
        let (_, v) = self.entry(id)?;
        Ok(Box::new(GtaVideo::new(&self.root, id, &v.meta)))
    }
    fn scene_graph(&self, id: &str, tubes: bool) -> Result<SceneGraph4D> {
        let (i, v) = self.entry(id)?;
        let mut g = self.graph_without_tubes(i, v)?;
        if tubes {
            let video = GtaVideo::new(&self.root, id, &v.meta);
            let unknown = fill_tubes(&mut g, &video)?;
            if let Some(s) = unknown.summary(id) {
                self.notes.lock().unwrap().push(s);
            }
        }
        Ok(g)
    }
    fn notes(&self) -> Vec<String> {
        self.notes.lock().unwrap().clone()
    }
}

/// One PSG4D-GTA video: BMP frames, NDC depth NPY, camera YAML, RAGE NPZ.
pub struct GtaVideo {
    root: PathBuf,
    id: String,
    meta: Meta,
}

/// Parses the world-to-camera rows `[r r r t]` from lines 6–8 of a
/// SAIL-VOS 3D camera YAML.
pub fn parse_camera_yaml(text: &str, path: &Path) -> Result<Mat4> {
    let lines: Vec<&str> = text.lines().collect();
    let mut m = psg4d_geometry::IDENTITY;
    for (row, m_row) in m.iter_mut().take(3).enumerate() {
        let n = 6 + row;
        let line = lines.get(n - 1).copied().unwrap_or("");
        let cleaned: String = line
            .chars()
            .map(|c| if matches!(c, ',' | '[' | ']') { ' ' } else { c })
            .collect();
        // Tokens are numbers, a YAML list dash, or a leading `key:`.
        let mut nums = Vec::new();
        let mut stray = false;
        for tok in cleaned.split_whitespace() {
            match tok.parse::<f64>() {
                Ok(v) => nums.push(v),
                Err(_) if tok == "-" || (tok.ends_with(':') && nums.is_empty()) => {}
                Err(_) => stray = true,
            }
        }
        let nums: Vec<f64> = if stray { Vec::new() } else { nums };
        if nums.len() != 4 || nums.iter().any(|v| !v.is_finite()) {
            return Err(DataError::invalid(
                path,
                format!(
                    "line {n}: expected a world-to-camera extrinsics row of 4 numbers [r r r t] (lines 6-8), found {:?}",
                    line.trim()
                ),
            ));
        }
        m_row.copy_from_slice(&nums);
    }
    Ok(m)
}

/// Flips camera axes between the engine's (+Y up, −Z forward) and the
/// native (+Y down, +Z forward) conventions.
const GL_TO_CV: Mat4 = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, -1.0, 0.0, 0.0],
    [0.0, 0.0, -1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

impl GtaVideo {
    fn new(root: &Path, id: &str, meta: &Meta) -> Self {
        Self {
            root: root.to_path_buf(),
            id: id.to_string(),
            meta: meta.clone(),
        }
    }

    fn path(&self, kind: &str, t: u32, ext: &str) -> Result<PathBuf> {
        let p = self
            .root
            .join(kind)
            .join(&self.id)
            .join(format!("{t:06}.{ext}"));
        if t >= self.meta.num_frames {
            return Err(DataError::invalid(
                &p,
                format!("frame {t} outside [0, {})", self.meta.num_frames),
            ));
        }
        Ok(p)
    }

    /// `(P, P_inv)` of frame `t`.
    pub fn matrices(&self, t: u32) -> Result<(Mat4, Mat4)> {
        let path = self.path("rage_matrices", t, "npz")?;
        let get = |name: &str| -> Result<Mat4> {
            let bytes = npz_member(&path, name)?.ok_or_else(|| {
                let found = npz_names(&path).map(|n| n.join(", ")).unwrap_or_default();
                DataError::invalid(
                    &path,
                    format!("missing array {name} (expected P and P_inv; found: {found})"),
                )
            })?;
            let member = path.join(format!("{name}.npy"));
            let a = floats_from_npy(&bytes, &member)?;
            expect_shape(&a, &[4, 4], &path, name)?;
            let mut m = [[0.0; 4]; 4];
            for (i, v) in a.data.iter().enumerate() {
                if !v.is_finite() {
                    return Err(DataError::invalid(
                        &path,
                        format!("{name}: non-finite value {v}"),
                    ));
                }
                m[i / 4][i % 4] = *v;
            }
            Ok(m)
        };
        Ok((get("P")?, get("P_inv")?))
    }
}

impl Video for GtaVideo {
    fn id(&self) -> &str {
        &self.id
    }
    fn num_frames(&self) -> u32 {
        self.meta.num_frames
    }
    fn size(&self) -> (u32, u32) {
        (self.meta.height, self.meta.width)
    }
    fn fps(&self) -> Option<f64> {
        self.meta.fps
    }
    fn rgb(&self, t: u32) -> Result<RgbImage> {
        read_rgb(
            &self.path("images", t, "bmp")?,
            self.meta.width,
            self.meta.height,
        )
    }
    fn depth(&self, t: u32) -> Result<DepthMap> {
        let path = self.path("depth", t, "npy")?;
        let (h, w) = self.size();
        let a = read_npy_floats(&path)?;
        expect_shape(&a, &[h as u64, w as u64], &path, "depth")?;
        let (_, p_inv) = self.matrices(t)?;
        let mut metres = Vec::with_capacity(a.data.len());
        for (i, &d) in a.data.iter().enumerate() {
            if !d.is_finite() {
                return Err(DataError::invalid(
                    &path,
                    format!(
                        "non-finite depth {d} at pixel ({}, {})",
                        i as u32 % w,
                        i as u32 / w
                    ),
                ));
            }
            let z = sailvos::metric_depth(
                &p_inv,
                (i as u32 % w) as f64,
                (i as u32 / w) as f64,
                d,
                w,
                h,
            );
            metres.push(if z.is_finite() && z > 0.0 {
                z as f32
            } else {
                0.0
            });
        }
        Ok(DepthMap {
            width: w,
            height: h,
            metres,
        })
    }
    fn camera(&self, t: u32) -> Result<Camera> {
        let path = self.path("camera", t, "yaml")?;
        let text = std::fs::read_to_string(&path).map_err(|e| DataError::io(&path, e))?;
        let w2c = parse_camera_yaml(&text, &path)?;
        let c2w_gl = invert(&w2c)
            .ok_or_else(|| DataError::invalid(&path, "extrinsics rows (lines 6-8) are singular"))?;
        let (p, _) = self.matrices(t)?;
        Ok(Camera {
            intrinsics: sailvos::intrinsics(&p, self.meta.width, self.meta.height),
            camera_to_world: mat_mul(&c2w_gl, &GL_TO_CV),
        })
    }
    fn projection(&self, t: u32) -> Result<psg4d_geometry::Projection> {
        let (p, p_inv) = self.matrices(t)?;
        Ok(psg4d_geometry::Projection::SailVos {
            p,
            p_inv,
            width: self.meta.width,
            height: self.meta.height,
        })
    }
    fn panoptic(&self, t: u32) -> Result<PanopticMap> {
        let mut path = self.path("masks", t, "npy")?;
        if !path.exists() {
            let things = self.path("visible", t, "npy")?;
            if things.exists() {
                path = things;
            }
        }
        let (h, w) = self.size();
        let a = read_npy_ids(&path)?;
        expect_shape(&a, &[h as u64, w as u64], &path, "panoptic mask")?;
        Ok(PanopticMap {
            width: w,
            height: h,
            ids: a.data,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_yaml_rows() {
        let text = "%YAML:1.0\n---\ncamera:\n  width: 4\n  extrinsics:\n  - [1, 0, 0, 0.5]\n  - [0, 1, 0, -2]\n  - [0, 0, 1, 3e-1]\n";
        let m = parse_camera_yaml(text, Path::new("c.yaml")).unwrap();
        assert_eq!(m[0], [1.0, 0.0, 0.0, 0.5]);
        assert_eq!(m[1], [0.0, 1.0, 0.0, -2.0]);
        assert_eq!(m[2], [0.0, 0.0, 1.0, 0.3]);
        let short = "a\nb\nc\nd\ne\n  - [1, 0, 0, 0.5]\n";
        assert_eq!(
            parse_camera_yaml(short, Path::new("c.yaml")).unwrap_err().to_string(),
            "c.yaml: line 7: expected a world-to-camera extrinsics row of 4 numbers [r r r t] (lines 6-8), found \"\""
        );
    }

    #[test]
    fn span_forms() {
        let v: Value = serde_json::from_str("[3, 9]").unwrap();
        assert_eq!(parse_spans(&v), Some(vec![Span::new(3, 9)]));
        let v: Value = serde_json::from_str("[[0, 1], [4, 5]]").unwrap();
        assert_eq!(
            parse_spans(&v),
            Some(vec![Span::new(0, 1), Span::new(4, 5)])
        );
        let v: Value = serde_json::from_str("[1, 2, 3]").unwrap();
        assert_eq!(parse_spans(&v), None);
    }
}
