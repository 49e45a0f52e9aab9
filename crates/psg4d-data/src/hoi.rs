//! The PSG4D-HOI layout (HOI4D frames + `psg4d_hoi.json`), read as published.
//!
//! Where the layout leaves a detail open the reader accepts the reasonable
//! variants and records which one it found in [`Dataset::notes`]:
//! masks in `2Dseg/` or `2Dseg/mask/`, frame files with any zero padding,
//! RGB as `.jpg` or `.png`, a vocabulary from `objects` or from
//! `categories.json`, entities from `object` lists or from the mask values.

use crate::arrays::{expect_shape, ids_from_npy, npz_member, npz_names, read_npy_floats};
use crate::error::{DataError, Result};
use crate::frame::{read_png16, read_rgb, Camera, DepthMap, PanopticMap, RgbImage};
use crate::gta::{as_id, check_graph, vocabulary, Meta, ObjectEntry, Objects};
use crate::native::read_json;
use crate::tubes::fill_tubes;
use crate::video::{Dataset, Layout, Video};
use psg4d_core::{Entity, MaskTube, Modality, Relation, SceneGraph4D, Span, Vocabulary};
use psg4d_geometry::{Intrinsics, IDENTITY};
use serde::Deserialize;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Annotation file name of the layout.
pub const ANNOTATION_FILE: &str = "psg4d_hoi.json";
/// Class-id → name file of the layout.
pub const CATEGORIES_FILE: &str = "categories.json";

#[derive(Debug, Clone, Deserialize)]
struct HoiMeta {
    #[serde(flatten)]
    base: Meta,
    #[serde(default)]
    camera: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
struct VideoEntry {
    video_id: String,
    meta: HoiMeta,
    #[serde(default)]
    object: Option<Vec<ObjectEntry>>,
    #[serde(default)]
    relations: Vec<Value>,
}

#[derive(Debug, Clone, Deserialize)]
struct Annotation {
    #[serde(default)]
    objects: Option<Objects>,
    #[serde(default)]
    relations: Option<Vec<String>>,
    #[serde(default)]
    split: BTreeMap<String, Vec<String>>,
    data: Vec<VideoEntry>,
}

/// A PSG4D-HOI dataset.
pub struct HoiDataset {
    root: PathBuf,
    vocabulary: Vocabulary,
    categories: BTreeMap<u32, String>,
    splits: BTreeMap<String, Vec<String>>,
    videos: Vec<VideoEntry>,
    notes: Mutex<Vec<String>>,
}

impl HoiDataset {
    /// Reads `psg4d_hoi.json` and `categories.json`; frames are read on demand.
    pub fn open(root: &Path) -> Result<Self> {
        let path = root.join(ANNOTATION_FILE);
        let ann: Annotation = read_json(&path)?;
        let cat_path = root.join(CATEGORIES_FILE);
        let raw: BTreeMap<String, String> = read_json(&cat_path)?;
        let mut categories = BTreeMap::new();
        for (k, v) in raw {
            let id: u32 = k.parse().map_err(|_| {
                DataError::invalid(&cat_path, format!("key {k:?}: expected a numeric class id"))
            })?;
            if id >= 1000 {
                return Err(DataError::invalid(
                    &cat_path,
                    format!("key {k:?}: class ids must be below 1000 (mask value % 1000)"),
                ));
            }
            categories.insert(id, v);
        }
        let mut notes = Vec::new();
        let objects = match ann.objects {
            Some(o) => o,
            None => {
                notes.push(format!("{ANNOTATION_FILE} has no \"objects\": categories.json names used as thing classes, in class-id order"));
                Objects {
                    thing: categories.values().cloned().collect(),
                    stuff: Vec::new(),
                }
            }
        };
        let predicates = match ann.relations {
            Some(p) => p,
            None => {
                notes.push(format!("{ANNOTATION_FILE} has no \"relations\" list: predicates collected from the videos in order of appearance"));
                let mut seen = Vec::new();
                for v in &ann.data {
                    for r in &v.relations {
                        if let Some(p) = r.get(2).and_then(Value::as_str) {
                            if !seen.iter().any(|s: &String| s == p) {
                                seen.push(p.to_string());
                            }
                        }
                    }
                }
                seen
            }
        };
        let vocabulary = vocabulary(&objects, &predicates, &mut notes);
        let mut seen = BTreeSet::new();
        for (i, v) in ann.data.iter().enumerate() {
            if !seen.insert(v.video_id.clone()) {
                return Err(DataError::invalid(
                    &path,
                    format!("data[{i}].video_id: duplicate video id {:?}", v.video_id),
                ));
            }
        }
        Ok(Self {
            root: root.to_path_buf(),
            vocabulary,
            categories,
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

    fn open_video(&self, v: &VideoEntry) -> Result<HoiVideo> {
        let (video, note) = HoiVideo::open(&self.root, v)?;
        if let Some(n) = note {
            let mut notes = self.notes.lock().unwrap();
            if !notes.contains(&n) {
                notes.push(n);
            }
        }
        Ok(video)
    }

    /// Category of mask value `m` by the `m % 1000` rule.
    fn class_of(&self, m: u32) -> Option<&str> {
        self.categories.get(&(m % 1000)).map(String::as_str)
    }
}

impl Dataset for HoiDataset {
    fn layout(&self) -> Layout {
        Layout::Hoi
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
        Ok(Box::new(self.open_video(v)?))
    }
    fn scene_graph(&self, id: &str, tubes: bool) -> Result<SceneGraph4D> {
        let (index, v) = self.entry(id)?;
        let path = self.root.join(ANNOTATION_FILE);
        let m = &v.meta.base;
        let mut g = SceneGraph4D::new(
            id,
            m.num_frames,
            m.height,
            m.width,
            Modality::Rgbd,
            self.vocabulary.clone(),
        );
        g.fps = m.fps;
        let video = if tubes || v.object.is_none() {
            Some(self.open_video(v)?)
        } else {
            None
        };
        match &v.object {
            Some(objects) => {
                for (k, o) in objects.iter().enumerate() {
                    if let Some(class) = self.class_of(o.object_id) {
                        if class != o.category {
                            return Err(DataError::invalid(
                                &path,
                                format!(
                                    "data[{index}].object[{k}]: object {} has category {:?}, but its mask value gives class {} = {class:?} in {CATEGORIES_FILE}",
                                    o.object_id, o.category, o.object_id % 1000
                                ),
                            ));
                        }
                    }
                    g.entities
                        .push(Entity::new(o.object_id, &o.category, MaskTube::new()));
                }
            }
            None => {
                // Entities are the mask values found in the video.
                let video = video.as_ref().expect("opened above");
                let mut ids = BTreeSet::new();
                for t in 0..video.num_frames() {
                    ids.extend(video.panoptic(t)?.ids.into_iter().filter(|&i| i != 0));
                }
                for mval in ids {
                    let class = self.class_of(mval).ok_or_else(|| {
                        DataError::invalid(
                            &self.root.join(CATEGORIES_FILE),
                            format!(
                                "no class {} for mask value {mval} in video {id}",
                                mval % 1000
                            ),
                        )
                    })?;
                    g.entities.push(Entity::new(mval, class, MaskTube::new()));
                }
                self.notes.lock().unwrap().push(format!("video {id}: no \"object\" list; entities taken from mask values (class = value % 1000)"));
            }
        }
        for (k, r) in v.relations.iter().enumerate() {
            let bad = || {
                DataError::invalid(
                    &path,
                    format!("data[{index}].relations[{k}]: expected [subject_id, object_id, \"predicate\", start, end], found {r}"),
                )
            };
            let a = r.as_array().filter(|a| a.len() == 5).ok_or_else(bad)?;
            let (Some(s), Some(o), Some(p), Some(start), Some(end)) = (
                as_id(&a[0]),
                as_id(&a[1]),
                a[2].as_str(),
                as_id(&a[3]),
                as_id(&a[4]),
            ) else {
                return Err(bad());
            };
            g.relations
                .push(Relation::new(s, o, p, vec![Span::new(start, end)]));
        }
        check_graph(&g, &path, index)?;
        if tubes {
            let unknown = fill_tubes(&mut g, video.as_ref().expect("opened above"))?;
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

/// Frame files of one folder, by numeric stem.
fn scan_frames(dir: &Path, exts: &[&str]) -> Result<BTreeMap<u32, PathBuf>> {
    let mut out = BTreeMap::new();
    let entries = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    for e in entries {
        let e = e.map_err(|e| DataError::io(dir, e))?;
        let p = e.path();
        let (Some(stem), Some(ext)) = (
            p.file_stem().and_then(|s| s.to_str()),
            p.extension().and_then(|s| s.to_str()),
        ) else {
            continue;
        };
        if !exts.contains(&ext) {
            continue;
        }
        if let Ok(t) = stem.parse::<u32>() {
            if let Some(prev) = out.insert(t, p.clone()) {
                return Err(DataError::invalid(
                    &p,
                    format!("frame {t} is also stored as {}", prev.display()),
                ));
            }
        }
    }
    Ok(out)
}

/// One PSG4D-HOI video.
pub struct HoiVideo {
    id: String,
    meta: Meta,
    masks: BTreeMap<u32, PathBuf>,
    mask_dir: PathBuf,
    depth: BTreeMap<u32, PathBuf>,
    depth_dir: PathBuf,
    rgb: BTreeMap<u32, PathBuf>,
    rgb_dir: PathBuf,
    intrinsics: Intrinsics,
}

impl HoiVideo {
    fn open(root: &Path, v: &VideoEntry) -> Result<(Self, Option<String>)> {
        let id = &v.video_id;
        let ann = root.join("HOI4D_annotations").join(id).join("2Dseg");
        let nested = ann.join("mask");
        let (mask_dir, variant) = if nested.is_dir() {
            (nested, "2Dseg/mask/")
        } else {
            (ann, "2Dseg/")
        };
        let masks = scan_frames(&mask_dir, &["npz"])?;
        let depth_dir = root.join("HOI4D_depth_video").join(id);
        let depth = scan_frames(&depth_dir, &["png"])?;
        let rgb_dir = root.join("videos").join(id);
        let rgb = scan_frames(&rgb_dir, &["jpg", "jpeg", "png"])?;
        let camera = v
            .meta
            .camera
            .clone()
            .unwrap_or_else(|| id.split('/').next().unwrap_or(id).to_string());
        let kpath = root.join("camera_params").join(&camera).join("intrin.npy");
        let k = read_npy_floats(&kpath)?;
        expect_shape(&k, &[3, 3], &kpath, "intrinsics")?;
        if k.data.iter().any(|x| !x.is_finite()) || k.data[0] <= 0.0 || k.data[4] <= 0.0 {
            return Err(DataError::invalid(
                &kpath,
                format!(
                    "intrinsics: expected finite values with positive fx, fy, found {:?}",
                    k.data
                ),
            ));
        }
        let m = &v.meta.base;
        let km = [
            [k.data[0], k.data[1], k.data[2]],
            [k.data[3], k.data[4], k.data[5]],
            [k.data[6], k.data[7], k.data[8]],
        ];
        let digits = masks
            .values()
            .next()
            .and_then(|p| p.file_stem())
            .map(|s| s.len())
            .unwrap_or(0);
        let note = Some(format!(
            "masks found under {variant} with {digits}-digit frame names"
        ));
        Ok((
            Self {
                id: id.clone(),
                meta: m.clone(),
                masks,
                mask_dir,
                depth,
                depth_dir,
                rgb,
                rgb_dir,
                intrinsics: Intrinsics::from_matrix(km, m.width, m.height),
            },
            note,
        ))
    }

    fn file<'a>(
        &self,
        files: &'a BTreeMap<u32, PathBuf>,
        dir: &Path,
        t: u32,
        what: &str,
    ) -> Result<&'a PathBuf> {
        if t >= self.meta.num_frames {
            return Err(DataError::invalid(
                dir,
                format!("frame {t} outside [0, {})", self.meta.num_frames),
            ));
        }
        files.get(&t).ok_or_else(|| {
            DataError::invalid(
                dir,
                format!(
                    "missing {what} file for frame {t} (the video has {} frames)",
                    self.meta.num_frames
                ),
            )
        })
    }
}

impl Video for HoiVideo {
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
            self.file(&self.rgb, &self.rgb_dir, t, "RGB")?,
            self.meta.width,
            self.meta.height,
        )
    }
    fn depth(&self, t: u32) -> Result<DepthMap> {
        let p = self.file(&self.depth, &self.depth_dir, t, "depth")?;
        let raw = read_png16(p, self.meta.width, self.meta.height, "depth")?;
        Ok(DepthMap {
            width: self.meta.width,
            height: self.meta.height,
            metres: raw.into_iter().map(|d| d as f32 / 1000.0).collect(),
        })
    }
    fn camera(&self, _t: u32) -> Result<Camera> {
        // HOI4D ships intrinsics only; poses stay in the camera frame.
        Ok(Camera {
            intrinsics: self.intrinsics,
            camera_to_world: IDENTITY,
        })
    }
    fn panoptic(&self, t: u32) -> Result<PanopticMap> {
        let p = self.file(&self.masks, &self.mask_dir, t, "mask")?;
        let bytes = npz_member(p, "array")?.ok_or_else(|| {
            let found = npz_names(p).map(|n| n.join(", ")).unwrap_or_default();
            DataError::invalid(p, format!("missing array \"array\" (found: {found})"))
        })?;
        let a = ids_from_npy(&bytes, &p.join("array.npy"))?;
        let (h, w) = self.size();
        expect_shape(&a, &[h as u64, w as u64], p, "array")?;
        Ok(PanopticMap {
            width: w,
            height: h,
            ids: a.data,
        })
    }
}
