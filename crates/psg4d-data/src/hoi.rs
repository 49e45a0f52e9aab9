//! The PSG4D-HOI layout (HOI4D frames + `psg4d_hoi.json`).
//!
//! Two trees exist. The PSG4D code reads the **official** one:
//! `HOI4D_release/<path>/align_rgb/00000.jpg`, `…/align_depth/00000.png`,
//! `HOI4D_mask/<path>/mask/00000.npz` (stored transposed, W×H), objects
//! with `mask_id` (the pixel value) and `object_id` (what relations name),
//! no `meta`. The dataset's README draws the **README** tree:
//! `videos/<path>/`, `HOI4D_depth_video/<path>/`,
//! `HOI4D_annotations/<path>/2Dseg/[mask/]`, objects with `object_id` and
//! `category`, a `meta` block. Both are read; [`Dataset::notes`] says which
//! was found, and every other detail the reader had to decide.

use crate::arrays::{
    expect_shape, ids_from_npy, npy_limit, npz_member, npz_names, read_npy_floats,
};
use crate::error::{DataError, Result};
use crate::frame::{image_size, read_png16, read_rgb, Camera, DepthMap, PanopticMap, RgbImage};
use crate::gta::{as_id, check_graph, vocabulary, Objects};
use crate::lenient::{drop_bad_relations, renumber_spans, ReadOptions, Skip, SkipKind, Skips};
use crate::native::read_json;
use crate::tubes::{fill_tubes, UnknownIds};
use crate::video::{Dataset, Layout, Notes, Video};
use psg4d_core::{Entity, MaskTube, Modality, Relation, SceneGraph4D, Span, Vocabulary};
use psg4d_geometry::{Intrinsics, IDENTITY};
use serde::Deserialize;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Annotation file name of the layout (what psg4d writes).
pub const ANNOTATION_FILE: &str = "psg4d_hoi.json";
/// Annotation file names accepted, in the order looked for (the README
/// spells it `pag4d_hoi.json`).
pub const ANNOTATION_FILES: [&str; 2] = [ANNOTATION_FILE, "pag4d_hoi.json"];
/// Class-id → name file of the layout.
pub const CATEGORIES_FILE: &str = "categories.json";
/// Short id → HOI4D path file of the layout (optional).
pub const ID_FILE: &str = "hoi4d_id.json";
/// Frame rate at which the official steps decode HOI4D's videos.
pub const DECODE_FPS: f64 = 15.0;

/// The annotation file present under `root`, if any.
pub fn annotation_path(root: &Path) -> Option<PathBuf> {
    ANNOTATION_FILES
        .iter()
        .map(|n| root.join(n))
        .find(|p| p.is_file())
}

#[derive(Debug, Clone, Deserialize)]
struct HoiMeta {
    num_frames: u32,
    width: u32,
    height: u32,
    #[serde(default)]
    fps: Option<f64>,
    #[serde(default)]
    camera: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
struct ObjectEntry {
    object_id: u32,
    /// The value its pixels hold (official layout); `object_id` otherwise.
    #[serde(default)]
    mask_id: Option<u32>,
    /// The README layout names the class; the official one derives it
    /// from `mask_id % 1000`.
    #[serde(default)]
    category: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
struct VideoEntry {
    video_id: String,
    #[serde(default)]
    meta: Option<HoiMeta>,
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

/// Which of the two published trees a video's files follow.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tree {
    /// The PSG4D code's: `HOI4D_release/…/align_rgb`, `HOI4D_mask/…/mask`.
    Official,
    /// The dataset README's: `videos/…`, `HOI4D_annotations/…/2Dseg`.
    Readme,
}

/// A PSG4D-HOI dataset.
pub struct HoiDataset {
    root: PathBuf,
    annotation: PathBuf,
    vocabulary: Vocabulary,
    categories: BTreeMap<u32, String>,
    paths: BTreeMap<String, String>,
    splits: BTreeMap<String, Vec<String>>,
    videos: Vec<VideoEntry>,
    options: ReadOptions,
    notes: Notes,
    skips: Skips,
}

impl HoiDataset {
    /// Reads the annotation file and `categories.json` (strictly); frames
    /// are read on demand.
    pub fn open(root: &Path) -> Result<Self> {
        Self::open_with(root, ReadOptions::default())
    }

    /// Reads the dataset with the given options.
    pub fn open_with(root: &Path, options: ReadOptions) -> Result<Self> {
        let path = annotation_path(root).ok_or_else(|| {
            DataError::invalid(
                root,
                format!(
                    "no PSG4D-HOI annotation file: expected {} (or {})",
                    ANNOTATION_FILES[0], ANNOTATION_FILES[1]
                ),
            )
        })?;
        let ann: Annotation = read_json(&path)?;
        let file = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        let mut notes = Vec::new();
        if file != ANNOTATION_FILE {
            notes.push(format!(
                "annotations read from {file} (the README's spelling of {ANNOTATION_FILE})"
            ));
        }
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
        let id_path = root.join(ID_FILE);
        let paths: BTreeMap<String, String> = if id_path.is_file() {
            read_json(&id_path)?
        } else {
            BTreeMap::new()
        };
        let objects = match ann.objects {
            Some(o) => o,
            None => {
                notes.push(format!("{file} has no \"objects\": categories.json names used as thing classes, in class-id order"));
                Objects {
                    thing: categories.values().cloned().collect(),
                    stuff: Vec::new(),
                }
            }
        };
        let predicates = match ann.relations {
            Some(p) => p,
            None => {
                notes.push(format!("{file} has no \"relations\" list: predicates collected from the videos in order of appearance"));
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
            // Every name that becomes a path must stay inside the root.
            let named = [
                (&path, format!("data[{i}].video_id"), Some(&v.video_id)),
                (
                    &id_path,
                    format!("{:?}", v.video_id),
                    paths.get(&v.video_id),
                ),
                (
                    &path,
                    format!("data[{i}].meta.camera"),
                    v.meta.as_ref().and_then(|m| m.camera.as_ref()),
                ),
            ];
            for (file, field, name) in named {
                if let Some(why) = name.and_then(|n| psg4d_core::io::unsafe_relative(n)) {
                    return Err(DataError::invalid(
                        file,
                        format!(
                            "{field}: {:?} cannot name a folder inside the dataset ({why})",
                            name.expect("checked")
                        ),
                    ));
                }
            }
        }
        Ok(Self {
            root: root.to_path_buf(),
            annotation: path,
            vocabulary,
            categories,
            paths,
            splits: ann.split,
            videos: ann.data,
            options,
            notes: Notes::new(notes),
            skips: Skips::default(),
        })
    }

    fn entry(&self, id: &str) -> Result<(usize, &VideoEntry)> {
        self.videos
            .iter()
            .enumerate()
            .find(|(_, v)| v.video_id == id)
            .ok_or_else(|| DataError::invalid(&self.annotation, format!("no video {id:?} in data")))
    }

    /// The HOI4D path of a video: its id, or the path `hoi4d_id.json` gives
    /// for a short id.
    fn hoi4d_path<'a>(&'a self, id: &'a str) -> &'a str {
        self.paths.get(id).map(String::as_str).unwrap_or(id)
    }

    /// Category of mask value `m` by the `m % 1000` rule.
    fn class_of(&self, m: u32) -> Option<&str> {
        self.categories.get(&(m % 1000)).map(String::as_str)
    }

    /// `(entity id, category, mask value)` of each object entry, checked.
    fn objects(&self, index: usize, list: &[ObjectEntry]) -> Result<Vec<(u32, String, u32)>> {
        let mut out = Vec::with_capacity(list.len());
        let mut values = HashMap::new();
        for (k, o) in list.iter().enumerate() {
            let field = format!("data[{index}].object[{k}]");
            let value = o.mask_id.unwrap_or(o.object_id);
            if let Some(prev) = values.insert(value, k) {
                return Err(DataError::invalid(
                    &self.annotation,
                    format!("{field}: mask value {value} is also object[{prev}]'s"),
                ));
            }
            let rule = self.class_of(value);
            let category = match (&o.category, rule) {
                (Some(c), Some(r)) if c != r => {
                    return Err(DataError::invalid(
                        &self.annotation,
                        format!(
                            "{field}: object {} has category {c:?}, but its mask value gives class {} = {r:?} in {CATEGORIES_FILE}",
                            o.object_id, value % 1000
                        ),
                    ))
                }
                (Some(c), _) => c.clone(),
                (None, Some(r)) => r.to_string(),
                (None, None) => {
                    let what = if o.mask_id.is_some() { "mask_id" } else { "object_id" };
                    return Err(DataError::invalid(
                        &self.annotation,
                        format!(
                            "{field}: no \"category\", and class {} of {what} {value} (value % 1000) is not in {CATEGORIES_FILE}",
                            value % 1000
                        ),
                    ));
                }
            };
            out.push((o.object_id, category, value));
        }
        Ok(out)
    }

    /// Opens a video's frames; `remap` maps mask values to entity ids.
    fn open_video(&self, v: &VideoEntry, remap: Option<HashMap<u32, u32>>) -> Result<HoiVideo> {
        let path = self.hoi4d_path(&v.video_id).to_string();
        let (video, notes) = HoiVideo::open(
            &self.root,
            &v.video_id,
            &path,
            v.meta.as_ref(),
            remap,
            self.options.lenient.then_some(&self.skips),
        )?;
        for n in notes {
            self.notes.push(n);
        }
        Ok(video)
    }

    /// Mask value → entity id of a video with an object list.
    fn remap(&self, index: usize, v: &VideoEntry) -> Result<Option<HashMap<u32, u32>>> {
        Ok(match &v.object {
            Some(list) => Some(
                self.objects(index, list)?
                    .into_iter()
                    .map(|(id, _, value)| (value, id))
                    .collect(),
            ),
            None => None,
        })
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
        let (index, v) = self.entry(id)?;
        let remap = self.remap(index, v)?;
        Ok(Box::new(self.open_video(v, remap)?))
    }
    fn scene_graph(&self, id: &str, tubes: bool) -> Result<SceneGraph4D> {
        let (index, v) = self.entry(id)?;
        let path = &self.annotation;
        // Without meta the frame count and size come from the files.
        let video = if tubes || v.object.is_none() || v.meta.is_none() || self.options.lenient {
            Some(self.open_video(v, self.remap(index, v)?)?)
        } else {
            None
        };
        let (frames, height, width, fps) = match (&video, &v.meta) {
            (Some(video), _) => {
                let (h, w) = video.size();
                (video.num_frames(), h, w, video.fps())
            }
            (None, Some(m)) => (m.num_frames, m.height, m.width, m.fps),
            (None, None) => unreachable!("opened above"),
        };
        let mut g = SceneGraph4D::new(
            id,
            frames,
            height,
            width,
            Modality::Rgbd,
            self.vocabulary.clone(),
        );
        g.fps = fps;
        match &v.object {
            Some(list) => {
                for (eid, category, _) in self.objects(index, list)? {
                    g.entities.push(Entity::new(eid, category, MaskTube::new()));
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
                self.notes.push(format!("video {id}: no \"object\" list; entities taken from mask values (class = value % 1000)"));
            }
        }
        let original_frames = video.as_ref().map(|v| v.original_frames());
        // Spans are checked against the annotated length: the original
        // frame count before lenient skips.
        let annotated = original_frames.as_ref().map(|f| f.total).unwrap_or(frames);
        for (k, r) in v.relations.iter().enumerate() {
            let bad = || {
                DataError::invalid(
                    path,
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
        if self.options.lenient {
            g.num_frames = annotated;
            drop_bad_relations(
                &mut g,
                &self.vocabulary,
                path,
                |k| format!("data[{index}].relations[{k}]"),
                &self.skips,
            );
            if let Some(f) = &original_frames {
                if f.kept.len() as u32 != f.total {
                    let dropped = renumber_spans(&mut g, &f.kept);
                    if dropped > 0 {
                        self.notes.push(format!("video {id}: {dropped} relation(s) held only on skipped frames and were dropped with them"));
                    }
                }
            }
            g.num_frames = frames;
        }
        check_graph(&g, path, index)?;
        if tubes {
            let video = video.as_ref().expect("opened above");
            let unknown = fill_tubes(&mut g, video)?;
            let mut all = video.unknown();
            all.merge(unknown);
            if let Some(s) = all.summary(id) {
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

/// The frames a video kept out of those annotated.
pub struct FrameIndex {
    /// Frames the annotation covers (before skipping).
    pub total: u32,
    /// Original index of each kept frame, in order.
    pub kept: Vec<u32>,
}

/// Where each kind of frame file of a video lives.
struct Files {
    dir: PathBuf,
    by_frame: BTreeMap<u32, PathBuf>,
}

impl Files {
    fn scan(dir: PathBuf, exts: &[&str]) -> Result<Self> {
        let by_frame = scan_frames(&dir, exts)?;
        Ok(Self { dir, by_frame })
    }
}

/// The first of `candidates` that is a folder, or an error naming them all
/// and the step that makes them.
fn first_dir(candidates: &[PathBuf], what: &str, step: &str) -> Result<PathBuf> {
    if let Some(d) = candidates.iter().find(|d| d.is_dir()) {
        return Ok(d.clone());
    }
    let list: Vec<String> = candidates.iter().map(|d| d.display().to_string()).collect();
    Err(DataError::invalid(
        &candidates[0],
        format!(
            "no {what} folder: looked for {} ({step})",
            list.join(" and ")
        ),
    ))
}

/// One PSG4D-HOI video.
pub struct HoiVideo {
    id: String,
    num_frames: u32,
    height: u32,
    width: u32,
    fps: Option<f64>,
    frames: FrameIndex,
    masks: Files,
    depth: Files,
    rgb: Files,
    intrinsics: Intrinsics,
    /// Official masks are stored W×H.
    transposed: bool,
    /// Mask value → entity id; values outside it read as void.
    remap: Option<HashMap<u32, u32>>,
    /// Per frame read: void-read mask values and their pixels.
    unknown: Mutex<BTreeMap<u32, Vec<(u32, u64)>>>,
}

impl HoiVideo {
    fn open(
        root: &Path,
        id: &str,
        path: &str,
        meta: Option<&HoiMeta>,
        remap: Option<HashMap<u32, u32>>,
        lenient: Option<&Skips>,
    ) -> Result<(Self, Vec<String>)> {
        let mut notes = Vec::new();
        let official = root.join("HOI4D_release").join(path);
        let official_mask = root.join("HOI4D_mask").join(path);
        let tree = if official.is_dir() || official_mask.is_dir() {
            Tree::Official
        } else if root.join("videos").join(path).is_dir()
            || root.join("HOI4D_annotations").join(path).is_dir()
        {
            Tree::Readme
        } else {
            return Err(DataError::invalid(
                root,
                format!(
                    "video {id}: no frames: expected HOI4D_release/{path}/align_rgb/ (the PSG4D code's layout) or videos/{path}/ (the README's); run `psg4d doctor {}` for what is missing and how to make it",
                    root.display()
                ),
            ));
        };
        let (rgb_dir, depth_dir, mask_dir) = match tree {
            Tree::Official => {
                notes.push("layout: the PSG4D code's tree (HOI4D_release/<path>/align_rgb, align_depth; HOI4D_mask/<path>/mask, masks stored transposed)".to_string());
                let rgb = first_dir(
                    &[official.join("align_rgb")],
                    "RGB",
                    "decode image.mp4 with ffmpeg; see `psg4d prepare hoi`",
                )?;
                let depth = first_dir(
                    &[
                        official.join("align_depth"),
                        root.join("HOI4D_depth_video")
                            .join(path)
                            .join("align_depth"),
                    ],
                    "depth",
                    "decode depth_video.avi with ffmpeg; see `psg4d prepare hoi`",
                )?;
                let mask = first_dir(
                    &[official_mask.join("mask")],
                    "mask",
                    "HOI4D_mask comes from the PSG4D authors' separate download",
                )?;
                (rgb, depth, mask)
            }
            Tree::Readme => {
                notes.push("layout: the dataset README's tree (videos/, HOI4D_depth_video/, HOI4D_annotations/<path>/2Dseg)".to_string());
                let ann = root.join("HOI4D_annotations").join(path).join("2Dseg");
                let nested = ann.join("mask");
                let mask = if nested.is_dir() { nested } else { ann };
                (
                    root.join("videos").join(path),
                    root.join("HOI4D_depth_video").join(path),
                    mask,
                )
            }
        };
        let masks = Files::scan(mask_dir, &["npz"])?;
        let depth = Files::scan(depth_dir, &["png"])?;
        let rgb = Files::scan(rgb_dir, &["jpg", "jpeg", "png"])?;
        let camera = meta
            .and_then(|m| m.camera.clone())
            .unwrap_or_else(|| path.split('/').next().unwrap_or(path).to_string());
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
        let (total, width, height, fps) = match meta {
            Some(m) => (m.num_frames, m.width, m.height, m.fps),
            None => {
                let Some(((&last, _), first)) = rgb
                    .by_frame
                    .last_key_value()
                    .zip(rgb.by_frame.values().next())
                else {
                    return Err(DataError::invalid(
                        &rgb.dir,
                        "no RGB frames (expected 00000.jpg, 00001.jpg, …)",
                    ));
                };
                let (w, h) = image_size(first)?;
                notes.push(format!(
                    "no \"meta\": frame count and size taken from the RGB files ({id}: {} frames of {w}x{h}), {DECODE_FPS} fps assumed (the decoding rate)",
                    last + 1
                ));
                (last + 1, w, h, Some(DECODE_FPS))
            }
        };
        if width < 2 || height < 2 {
            return Err(DataError::invalid(
                &rgb.dir,
                format!("video {id}: expected frames of at least 2x2, found {width}x{height}"),
            ));
        }
        let digits = masks
            .by_frame
            .values()
            .next()
            .and_then(|p| p.file_stem())
            .map(|s| s.len())
            .unwrap_or(0);
        notes.push(format!(
            "masks found under {} with {digits}-digit frame names",
            match tree {
                Tree::Official => "HOI4D_mask/<path>/mask/",
                Tree::Readme if masks.dir.ends_with("mask") => "2Dseg/mask/",
                Tree::Readme => "2Dseg/",
            }
        ));
        // Strict reading keeps every frame; a missing file is an error when
        // the frame is read.
        let kept: Vec<u32> = match lenient {
            None => (0..total).collect(),
            Some(skips) => (0..total)
                .filter(|&t| {
                    let mut complete = true;
                    for (f, what) in [(&rgb, "RGB"), (&depth, "depth"), (&masks, "mask")] {
                        if !f.by_frame.contains_key(&t) {
                            complete = false;
                            skips.push(Skip {
                                kind: SkipKind::MissingFrame,
                                file: f.dir.clone(),
                                field: format!("frame {t}"),
                                detail: format!(
                                    "video {id} has no {what} file for frame {t} of {total}; frame skipped, later frames renumbered"
                                ),
                            });
                        }
                    }
                    complete
                })
                .collect(),
        };
        let km = [
            [k.data[0], k.data[1], k.data[2]],
            [k.data[3], k.data[4], k.data[5]],
            [k.data[6], k.data[7], k.data[8]],
        ];
        Ok((
            Self {
                id: id.to_string(),
                num_frames: kept.len() as u32,
                height,
                width,
                fps,
                frames: FrameIndex { total, kept },
                masks,
                depth,
                rgb,
                intrinsics: Intrinsics::from_matrix(km, width, height),
                transposed: tree == Tree::Official,
                remap,
                unknown: Mutex::new(BTreeMap::new()),
            },
            notes,
        ))
    }

    /// The frames kept out of those annotated.
    pub fn original_frames(&self) -> &FrameIndex {
        &self.frames
    }

    /// Mask values read as void because no object entry names them.
    fn unknown(&self) -> UnknownIds {
        let mut out = UnknownIds::default();
        for list in self.unknown.lock().unwrap().values() {
            for &(id, px) in list {
                let e = out.ids.entry(id).or_default();
                e.0 += px;
                e.1 += 1;
            }
        }
        out
    }

    fn file<'a>(&self, files: &'a Files, t: u32, what: &str) -> Result<&'a PathBuf> {
        if t >= self.num_frames {
            return Err(DataError::invalid(
                &files.dir,
                format!("frame {t} outside [0, {})", self.num_frames),
            ));
        }
        let original = self.frames.kept[t as usize];
        files.by_frame.get(&original).ok_or_else(|| {
            DataError::invalid(
                &files.dir,
                format!(
                    "missing {what} file for frame {original} (the video has {} frames); --lenient skips such frames",
                    self.frames.total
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
        self.num_frames
    }
    fn size(&self) -> (u32, u32) {
        (self.height, self.width)
    }
    fn fps(&self) -> Option<f64> {
        self.fps
    }
    fn rgb(&self, t: u32) -> Result<RgbImage> {
        read_rgb(self.file(&self.rgb, t, "RGB")?, self.width, self.height)
    }
    fn depth(&self, t: u32) -> Result<DepthMap> {
        let p = self.file(&self.depth, t, "depth")?;
        let raw = read_png16(p, self.width, self.height, "depth")?;
        Ok(DepthMap {
            width: self.width,
            height: self.height,
            metres: raw.into_iter().map(|d| d as f32 / 1000.0).collect(),
        })
    }
    fn void_ids(&self) -> UnknownIds {
        self.unknown()
    }
    fn camera(&self, _t: u32) -> Result<Camera> {
        // HOI4D ships intrinsics only; poses stay in the camera frame.
        Ok(Camera {
            intrinsics: self.intrinsics,
            camera_to_world: IDENTITY,
        })
    }
    fn panoptic(&self, t: u32) -> Result<PanopticMap> {
        let p = self.file(&self.masks, t, "mask")?;
        let (h, w) = self.size();
        let bytes = npz_member(p, "array", npy_limit(h as u64 * w as u64))?.ok_or_else(|| {
            let found = npz_names(p).map(|n| n.join(", ")).unwrap_or_default();
            DataError::invalid(p, format!("missing array \"array\" (found: {found})"))
        })?;
        let a = ids_from_npy(&bytes, &p.join("array.npy"))?;
        let (hu, wu) = (h as usize, w as usize);
        let ids = if self.transposed {
            expect_shape(
                &a,
                &[w as u64, h as u64],
                p,
                "array (the official layout stores masks transposed, width x height)",
            )?;
            // array[x][y] is pixel (x, y): the image is array.T.
            let mut out = vec![0u32; hu * wu];
            for x in 0..wu {
                for y in 0..hu {
                    out[y * wu + x] = a.data[x * hu + y];
                }
            }
            out
        } else {
            expect_shape(&a, &[h as u64, w as u64], p, "array")?;
            a.data
        };
        let ids = match &self.remap {
            None => ids,
            Some(remap) => {
                let mut unknown: BTreeMap<u32, u64> = BTreeMap::new();
                let out = ids
                    .into_iter()
                    .map(|v| match (v, remap.get(&v)) {
                        (0, _) => 0,
                        (_, Some(&id)) => id,
                        (_, None) => {
                            *unknown.entry(v).or_default() += 1;
                            0
                        }
                    })
                    .collect();
                self.unknown
                    .lock()
                    .unwrap()
                    .insert(t, unknown.into_iter().collect());
                out
            }
        };
        Ok(PanopticMap {
            width: w,
            height: h,
            ids,
        })
    }
}
