//! The PSG4D-GTA layout (SAIL-VOS 3D frames + `sailvos3d.json`), read as published.

use crate::arrays::{
    expect_shape, floats_from_npy, npy_limit, npz_member, npz_names, read_npy_floats, read_npy_ids,
};
use crate::error::{DataError, Result};
use crate::frame::{read_rgb, Camera, DepthMap, PanopticMap, RgbImage};
use crate::lenient::{drop_bad_relations, renumber_spans, ReadOptions, Skip, SkipKind, Skips};
use crate::native::read_json;
use crate::tubes::fill_tubes;
use crate::video::{Dataset, Layout, Notes, Video};
use psg4d_core::{Entity, MaskTube, Modality, Relation, SceneGraph4D, Span, Vocabulary};
use psg4d_geometry::{invert, mat_mul, sailvos, Mat4};
use serde::Deserialize;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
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
    options: ReadOptions,
    notes: Notes,
    skips: Skips,
}

impl GtaDataset {
    /// Reads `root/sailvos3d.json` (strictly); frames are read on demand.
    pub fn open(root: &Path) -> Result<Self> {
        Self::open_with(root, ReadOptions::default())
    }

    /// Reads the dataset with the given options.
    pub fn open_with(root: &Path, options: ReadOptions) -> Result<Self> {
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
            if let Some(why) = psg4d_core::io::unsafe_relative(&v.video_id) {
                return Err(DataError::invalid(
                    &path,
                    format!(
                        "data[{i}].video_id: {:?} cannot name a folder inside the dataset ({why})",
                        v.video_id
                    ),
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
            options,
            notes: Notes::new(notes),
            skips: Skips::default(),
        })
    }

    fn open_video(&self, id: &str, meta: &Meta) -> GtaVideo {
        GtaVideo::new(
            &self.root,
            id,
            meta,
            self.notes.clone(),
            self.options.lenient.then_some(&self.skips),
        )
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
        if self.options.lenient {
            drop_bad_relations(
                &mut g,
                &self.vocabulary,
                &path,
                |k| format!("data[{index}].relations[{k}]"),
                &self.skips,
            );
        }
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
        Ok(Box::new(self.open_video(id, &v.meta)))
    }
    fn scene_graph(&self, id: &str, tubes: bool) -> Result<SceneGraph4D> {
        let (i, v) = self.entry(id)?;
        let mut g = self.graph_without_tubes(i, v)?;
        let video = (tubes || self.options.lenient).then(|| self.open_video(id, &v.meta));
        if let Some(video) = &video {
            if video.kept.len() as u32 != v.meta.num_frames {
                let dropped = renumber_spans(&mut g, &video.kept);
                g.num_frames = video.kept.len() as u32;
                if dropped > 0 {
                    self.notes.push(format!("video {id}: {dropped} relation(s) held only on skipped frames and were dropped with them"));
                }
            }
        }
        check_graph(&g, &self.root.join(ANNOTATION_FILE), i)?;
        if tubes {
            let video = video.as_ref().expect("opened above");
            let unknown = fill_tubes(&mut g, video)?;
            if let Some(s) = unknown.summary(id) {
                self.notes.push(s);
            }
        }
        Ok(g)
    }
    fn notes(&self) -> Vec<String> {
        self.notes.list()
    }
    fn skipped(&self) -> Vec<Skip> {
        self.skips.list()
    }
}

/// One PSG4D-GTA video: BMP frames, NDC depth NPY, camera YAML, RAGE NPZ.
pub struct GtaVideo {
    root: PathBuf,
    id: String,
    meta: Meta,
    /// Original index of each frame read (all of them unless `--lenient`
    /// skipped frames with missing files).
    kept: Vec<u32>,
    notes: Notes,
    /// Frames whose `masks/` file is missing, read from `visible/`.
    fallback: Mutex<BTreeSet<u32>>,
}

/// What a SAIL-VOS 3D camera YAML gave.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraYaml {
    /// World-to-camera, in the engine's convention.
    pub world_to_camera: Mat4,
    /// The `K` matrix, when the file has one.
    pub k: Option<[[f64; 3]; 3]>,
    /// Where the extrinsics came from (`key Rt`, `lines 6-8`, ...).
    pub source: String,
}

fn numbers(line: &str) -> (Vec<f64>, bool) {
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
    (nums, stray)
}

fn indent(line: &str) -> usize {
    line.len() - line.trim_start().len()
}

/// The numbers of the YAML block under the key on line `at`: inline after
/// the colon, a `data:` list of an OpenCV matrix (possibly over several
/// lines), or `- [..]` rows below it. `None` when it holds no numbers.
fn block_numbers(lines: &[&str], at: usize) -> Option<Vec<f64>> {
    let head = lines[at];
    let rest = head.split_once(':').map(|(_, r)| r).unwrap_or("");
    let (inline, stray) = numbers(rest);
    if !inline.is_empty() && !stray {
        return Some(inline);
    }
    let base = indent(head);
    let mut out = Vec::new();
    let mut in_data = false;
    for line in &lines[at + 1..] {
        let t = line.trim_start();
        if t.is_empty() {
            continue;
        }
        // The block ends at a line indented no deeper than its key, except
        // the `- [..]` rows YAML allows at the key's own indentation.
        if indent(line) <= base && !t.starts_with('-') {
            break;
        }
        if let Some(data) = t.strip_prefix("data:") {
            in_data = true;
            out.extend(numbers(data).0);
        } else if in_data && !t.contains(':') {
            out.extend(numbers(t).0);
        } else if t.starts_with('-') {
            let (n, stray) = numbers(t);
            if stray {
                return None;
            }
            out.extend(n);
        } else if in_data {
            break;
        }
    }
    (!out.is_empty()).then_some(out)
}

/// Parses a SAIL-VOS 3D camera YAML: the world-to-camera extrinsics by key
/// (`Rt`, `extrinsic` or `extrinsics`: inline, an OpenCV matrix's `data`,
/// or rows `[r r r t]`), else from lines 6–8 as early loaders read them;
/// `K` when present.
pub fn parse_camera_yaml(text: &str, path: &Path) -> Result<CameraYaml> {
    let lines: Vec<&str> = text.lines().collect();
    let key_at = |names: &[&str]| {
        lines.iter().position(|l| {
            l.trim_start()
                .split_once(':')
                .is_some_and(|(k, _)| names.contains(&k.trim()))
        })
    };
    let k = match key_at(&["K"]) {
        Some(at) => {
            let n = block_numbers(&lines, at).unwrap_or_default();
            if n.len() != 9 || n.iter().any(|v| !v.is_finite()) {
                return Err(DataError::invalid(
                    path,
                    format!(
                        "K (line {}): expected 9 finite numbers (3x3), found {}",
                        at + 1,
                        n.len()
                    ),
                ));
            }
            Some([[n[0], n[1], n[2]], [n[3], n[4], n[5]], [n[6], n[7], n[8]]])
        }
        None => None,
    };
    let mut m = psg4d_geometry::IDENTITY;
    if let Some(at) = key_at(&["Rt", "extrinsic", "extrinsics"]) {
        let key = lines[at]
            .trim_start()
            .split_once(':')
            .map(|(k, _)| k.trim())
            .unwrap_or("");
        let n = block_numbers(&lines, at).unwrap_or_default();
        if !(n.len() == 12 || n.len() == 16) || n.iter().any(|v| !v.is_finite()) {
            return Err(DataError::invalid(
                path,
                format!(
                    "{key} (line {}): expected world-to-camera extrinsics of 12 numbers (3x4 [r r r t]) or 16 (4x4), found {}",
                    at + 1,
                    n.len()
                ),
            ));
        }
        for (r, row) in m.iter_mut().take(3).enumerate() {
            row.copy_from_slice(&n[4 * r..4 * r + 4]);
        }
        return Ok(CameraYaml {
            world_to_camera: m,
            k,
            source: format!("key {key}"),
        });
    }
    for (row, m_row) in m.iter_mut().take(3).enumerate() {
        let n = 6 + row;
        let line = lines.get(n - 1).copied().unwrap_or("");
        let (nums, stray) = numbers(line);
        let nums: Vec<f64> = if stray { Vec::new() } else { nums };
        if nums.len() != 4 || nums.iter().any(|v| !v.is_finite()) {
            return Err(DataError::invalid(
                path,
                format!(
                    "no Rt, extrinsic or extrinsics key, and line {n} is not an extrinsics row of 4 numbers [r r r t] (lines 6-8), found {:?}",
                    line.trim()
                ),
            ));
        }
        m_row.copy_from_slice(&nums);
    }
    Ok(CameraYaml {
        world_to_camera: m,
        k,
        source: "lines 6-8".into(),
    })
}

/// Flips camera axes between the engine's (+Y up, −Z forward) and the
/// native (+Y down, +Z forward) conventions.
const GL_TO_CV: Mat4 = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, -1.0, 0.0, 0.0],
    [0.0, 0.0, -1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

/// The per-frame files of a GTA frame, as (folder, extension).
const FRAME_FILES: [(&str, &str); 4] = [
    ("images", "bmp"),
    ("depth", "npy"),
    ("camera", "yaml"),
    ("rage_matrices", "npz"),
];

impl GtaVideo {
    fn new(root: &Path, id: &str, meta: &Meta, notes: Notes, lenient: Option<&Skips>) -> Self {
        let file =
            |kind: &str, t: u32, ext: &str| root.join(kind).join(id).join(format!("{t:06}.{ext}"));
        let kept = (0..meta.num_frames)
            .filter(|&t| {
                let Some(skips) = lenient else {
                    return true;
                };
                let mut missing: Vec<PathBuf> = FRAME_FILES
                    .iter()
                    .map(|(k, e)| file(k, t, e))
                    .filter(|p| !p.is_file())
                    .collect();
                let (m, v) = (file("masks", t, "npy"), file("visible", t, "npy"));
                if !m.is_file() && !v.is_file() {
                    missing.push(m);
                }
                for p in &missing {
                    skips.push(Skip {
                        kind: SkipKind::MissingFrame,
                        file: p.clone(),
                        field: format!("frame {t}"),
                        detail: format!(
                            "video {id} has no such file for frame {t} of {}; frame skipped, later frames renumbered",
                            meta.num_frames
                        ),
                    });
                }
                missing.is_empty()
            })
            .collect();
        Self {
            root: root.to_path_buf(),
            id: id.to_string(),
            meta: meta.clone(),
            kept,
            notes,
            fallback: Mutex::new(BTreeSet::new()),
        }
    }

    fn path(&self, kind: &str, t: u32, ext: &str) -> Result<PathBuf> {
        let original = self.kept.get(t as usize).copied().unwrap_or(t);
        let p = self
            .root
            .join(kind)
            .join(&self.id)
            .join(format!("{original:06}.{ext}"));
        if t as usize >= self.kept.len() {
            return Err(DataError::invalid(
                &p,
                format!("frame {t} outside [0, {})", self.kept.len()),
            ));
        }
        Ok(p)
    }

    /// `(P, P_inv)` of frame `t`.
    pub fn matrices(&self, t: u32) -> Result<(Mat4, Mat4)> {
        let path = self.path("rage_matrices", t, "npz")?;
        let get = |name: &str| -> Result<Mat4> {
            let bytes = npz_member(&path, name, npy_limit(16))?.ok_or_else(|| {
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
        self.kept.len() as u32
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
        let cam = parse_camera_yaml(&text, &path)?;
        let c2w_gl = invert(&cam.world_to_camera).ok_or_else(|| {
            DataError::invalid(&path, format!("extrinsics ({}) are singular", cam.source))
        })?;
        self.notes
            .push(format!("camera YAML extrinsics read from {}", cam.source));
        let intrinsics = match cam.k {
            Some(k) => {
                self.notes
                    .push("camera YAML has K: intrinsics taken from it".to_string());
                psg4d_geometry::Intrinsics::from_matrix(k, self.meta.width, self.meta.height)
            }
            None => {
                let (p, _) = self.matrices(t)?;
                sailvos::intrinsics(&p, self.meta.width, self.meta.height)
            }
        };
        Ok(Camera {
            intrinsics,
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
                let mut frames = self.fallback.lock().unwrap();
                frames.insert(self.kept[t as usize]);
                let list: Vec<String> = frames.iter().map(|f| f.to_string()).collect();
                let key = format!("video {}: masks/ has no file for frame", self.id);
                self.notes.set(
                    &key,
                    format!(
                        "{key}(s) {}; read visible/ instead (things only, stuff unlabelled there)",
                        list.join(", ")
                    ),
                );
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
        let c = parse_camera_yaml(text, Path::new("c.yaml")).unwrap();
        let m = c.world_to_camera;
        assert_eq!(m[0], [1.0, 0.0, 0.0, 0.5]);
        assert_eq!(m[1], [0.0, 1.0, 0.0, -2.0]);
        assert_eq!(m[2], [0.0, 0.0, 1.0, 0.3]);
        assert_eq!((c.source.as_str(), c.k), ("key extrinsics", None));
        // No key: lines 6-8, as early loaders read them.
        let bare = "%YAML:1.0\n---\ncamera:\n  width: 4\n  rows:\n  - [1, 0, 0, 0.5]\n  - [0, 1, 0, -2]\n  - [0, 0, 1, 3e-1]\n";
        let c = parse_camera_yaml(bare, Path::new("c.yaml")).unwrap();
        assert_eq!((c.world_to_camera, c.source.as_str()), (m, "lines 6-8"));
        let short = "a\nb\nc\nd\ne\n  - [1, 0, 0, 0.5]\n";
        assert_eq!(
            parse_camera_yaml(short, Path::new("c.yaml")).unwrap_err().to_string(),
            "c.yaml: no Rt, extrinsic or extrinsics key, and line 7 is not an extrinsics row of 4 numbers [r r r t] (lines 6-8), found \"\""
        );
    }

    #[test]
    fn camera_yaml_by_key_in_opencv_form() {
        // OpenCV FileStorage: keys in any order, data over several lines.
        let text = "%YAML:1.0\n---\nK: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 320., 0., 500.,\n       240., 0., 0., 1. ]\nRt: !!opencv-matrix\n   rows: 3\n   cols: 4\n   dt: d\n   data: [ 1., 0., 0., 0.5, 0., 1., 0., -2.,\n       0., 0., 1., 0.3 ]\n";
        let c = parse_camera_yaml(text, Path::new("c.yaml")).unwrap();
        assert_eq!(c.source, "key Rt");
        assert_eq!(c.world_to_camera[1], [0.0, 1.0, 0.0, -2.0]);
        assert_eq!(c.world_to_camera[2], [0.0, 0.0, 1.0, 0.3]);
        assert_eq!(
            c.k,
            Some([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
        );
        // Inline 4x4 under `extrinsic`.
        let text = "extrinsic: [1, 0, 0, 1, 0, 1, 0, 2, 0, 0, 1, 3, 0, 0, 0, 1]\n";
        let c = parse_camera_yaml(text, Path::new("c.yaml")).unwrap();
        assert_eq!(c.world_to_camera[2], [0.0, 0.0, 1.0, 3.0]);
        let bad = "Rt: [1, 0, 0]\n";
        assert_eq!(
            parse_camera_yaml(bad, Path::new("c.yaml")).unwrap_err().to_string(),
            "c.yaml: Rt (line 1): expected world-to-camera extrinsics of 12 numbers (3x4 [r r r t]) or 16 (4x4), found 3"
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
