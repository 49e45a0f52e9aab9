//! `psg4d doctor` and `psg4d prepare hoi`: for a folder that should hold
//! PSG4D-GTA or PSG4D-HOI, which layout it looks like, what is present,
//! and for each missing piece the step that produces it.

use crate::{gta, hoi};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// One piece of a layout: present, or missing with the step that makes it.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    pub ok: bool,
    /// What it is, with counts (`HOI4D_mask/<path>/mask: 1 of 2 videos`).
    pub what: String,
    /// For a missing piece: how to make it, and examples.
    pub fix: Vec<String>,
    /// Optional pieces do not make the folder unusable.
    pub optional: bool,
}

/// What the doctor found.
#[derive(Debug, Clone, PartialEq)]
pub struct Diagnosis {
    /// The layout it looks like, and why.
    pub looks_like: String,
    pub checks: Vec<Check>,
}

impl Diagnosis {
    /// Required pieces that are missing.
    pub fn missing(&self) -> usize {
        self.checks.iter().filter(|c| !c.ok && !c.optional).count()
    }

    /// The report as printed, one line per piece and its fix.
    pub fn lines(&self) -> Vec<String> {
        let mut out = vec![format!("looks like: {}", self.looks_like)];
        for c in &self.checks {
            let tag = match (c.ok, c.optional) {
                (true, _) => "ok      ",
                (false, false) => "MISSING ",
                (false, true) => "optional",
            };
            out.push(format!("  {tag} {}", c.what));
            for f in &c.fix {
                out.push(format!("           {f}"));
            }
        }
        out.push(match self.missing() {
            0 => "verdict: every required piece is present".to_string(),
            n => format!("verdict: {n} required piece(s) missing; convert and training stop at the first (missing frames alone can be skipped with --lenient)"),
        });
        out
    }
}

fn check(ok: bool, what: String, fix: Vec<String>) -> Check {
    Check {
        ok,
        what,
        fix: if ok { Vec::new() } else { fix },
        optional: false,
    }
}

/// Frame files in `dir`: numeric stems with one of `exts`.
pub fn count_frames(dir: &Path, exts: &[&str]) -> usize {
    std::fs::read_dir(dir).map_or(0, |d| {
        d.filter_map(|e| e.ok())
            .filter(|e| {
                let p = e.path();
                p.extension()
                    .and_then(|x| x.to_str())
                    .is_some_and(|x| exts.contains(&x))
                    && p.file_stem()
                        .and_then(|s| s.to_str())
                        .is_some_and(|s| s.parse::<u32>().is_ok())
            })
            .count()
    })
}

fn has_frames(dir: &Path, exts: &[&str]) -> bool {
    count_frames(dir, exts) > 0
}

/// RGB frame names of the HOI trees.
const RGB_EXTS: [&str; 3] = ["jpg", "jpeg", "png"];

/// Where the official tree keeps a video's RGB frames, and whether any are there.
fn hoi_rgb(root: &Path, path: &str) -> (PathBuf, bool) {
    let dir = root.join("HOI4D_release").join(path).join("align_rgb");
    let ok = has_frames(&dir, &RGB_EXTS);
    (dir, ok)
}

/// Where the official tree keeps a video's depth frames, and whether any
/// are there or in the unpacked `HOI4D_depth_video/<path>/align_depth`.
fn hoi_depth(root: &Path, path: &str) -> (PathBuf, bool) {
    let dir = root.join("HOI4D_release").join(path).join("align_depth");
    let unpacked = root
        .join("HOI4D_depth_video")
        .join(path)
        .join("align_depth");
    let ok = has_frames(&dir, &["png"]) || has_frames(&unpacked, &["png"]);
    (dir, ok)
}

/// `(video id, HOI4D path)` of every annotated video, short ids mapped
/// through `hoi4d_id.json` when it is there.
fn hoi_paths(root: &Path, videos: &[String]) -> crate::Result<Vec<(String, String)>> {
    let ids = root.join(hoi::ID_FILE);
    let map: std::collections::BTreeMap<String, String> = if ids.is_file() {
        crate::native::read_json(&ids)?
    } else {
        Default::default()
    };
    Ok(videos
        .iter()
        .map(|id| (id.clone(), map.get(id).cloned().unwrap_or(id.clone())))
        .collect())
}

/// Video ids (and HOI4D paths) named by an annotation file, if readable.
fn annotated_videos(path: &Path) -> Option<Vec<String>> {
    let v: Value = serde_json::from_slice(&std::fs::read(path).ok()?).ok()?;
    Some(
        v.get("data")?
            .as_array()?
            .iter()
            .filter_map(|e| e.get("video_id")?.as_str().map(String::from))
            .collect(),
    )
}

/// A piece every video needs: `what: {ok} of {n} videos`; when some lack
/// it, the `fix` lines, then the first videos that lack it.
fn per_video(
    what: &str,
    videos: &[String],
    present: impl Fn(&str) -> bool,
    mut fix: Vec<String>,
) -> Check {
    let missing: Vec<&String> = videos.iter().filter(|v| !present(v)).collect();
    if !missing.is_empty() {
        let list: Vec<&str> = missing.iter().take(3).map(|s| s.as_str()).collect();
        fix.push(format!(
            "missing for: {}{}",
            list.join(", "),
            if missing.len() > 3 {
                format!(" and {} more", missing.len() - 3)
            } else {
                String::new()
            }
        ));
    }
    let n = videos.len();
    check(
        missing.is_empty(),
        format!("{what}: {} of {n} videos", n - missing.len()),
        fix,
    )
}

/// The decode line `doctor` shows for a kind of frame.
fn decode_hint(source: &str, folder: &str, ext: &str) -> String {
    let dir = format!("HOI4D_release/<path>/{folder}");
    let args = decode_args(&Path::new(&dir).join(source), Path::new(&dir), ext);
    format!("decode {source}: {}", shell_line("ffmpeg", &args))
}

/// Where HOI4D ships a video's encoded RGB and depth, if present.
pub fn hoi_sources(root: &Path, path: &str) -> (Option<PathBuf>, Option<PathBuf>) {
    let base = root.join("HOI4D_release").join(path);
    let first = |c: [PathBuf; 2]| c.into_iter().find(|p| p.is_file());
    (
        first([base.join("align_rgb/image.mp4"), base.join("image.mp4")]),
        first([
            base.join("align_depth/depth_video.avi"),
            base.join("depth_video.avi"),
        ]),
    )
}

/// The ffmpeg arguments that decode `video` into numbered frames in `dir`
/// (`ext` jpg for RGB, png for 16-bit depth), as the official steps do.
pub fn decode_args(video: &Path, dir: &Path, ext: &str) -> Vec<String> {
    let mut args = vec![
        "-i".to_string(),
        video.display().to_string(),
        "-f".into(),
        "image2".into(),
        "-start_number".into(),
        "0".into(),
        "-vf".into(),
        format!("fps=fps={}", hoi::DECODE_FPS),
    ];
    if ext == "jpg" {
        args.extend(["-qscale:v".to_string(), "2".to_string()]);
    }
    args.push(dir.join(format!("%05d.{ext}")).display().to_string());
    args
}

/// A command line as a user would type it.
pub fn shell_line(program: &str, args: &[String]) -> String {
    let quote = |a: &String| {
        if a.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:%".contains(c))
        {
            a.clone()
        } else {
            format!("'{}'", a.replace('\'', "'\\''"))
        }
    };
    let mut s = program.to_string();
    for a in args {
        s.push(' ');
        s.push_str(&quote(a));
    }
    s
}

fn diagnose_hoi(root: &Path, annotation: Option<PathBuf>) -> Vec<Check> {
    let mut checks = Vec::new();
    let videos = annotation.as_deref().and_then(annotated_videos);
    checks.push(check(
        annotation.is_some(),
        match (&annotation, &videos) {
            (Some(p), Some(v)) => format!("{} ({} videos)", p.display(), v.len()),
            (Some(p), None) => format!(
                "{} (unreadable: run psg4d validate for the error)",
                p.display()
            ),
            (None, _) => format!(
                "{} (or {})",
                hoi::ANNOTATION_FILES[0],
                hoi::ANNOTATION_FILES[1]
            ),
        },
        vec![
            "the scene-graph annotations come with the PSG4D-HOI download from the PSG4D authors"
                .into(),
        ],
    ));
    let cats = root.join(hoi::CATEGORIES_FILE);
    checks.push(check(
        cats.is_file(),
        hoi::CATEGORIES_FILE.to_string(),
        vec!["class id -> name; it comes with the PSG4D-HOI annotations".into()],
    ));
    let ids = root.join(hoi::ID_FILE);
    checks.push(Check {
        ok: ids.is_file(),
        what: format!(
            "{} (short id -> HOI4D path; needed only when video ids are short)",
            hoi::ID_FILE
        ),
        fix: Vec::new(),
        optional: true,
    });
    let paths: Vec<String> = match &videos {
        Some(v) => match hoi_paths(root, v) {
            Ok(p) => p.into_iter().map(|(_, path)| path).collect(),
            Err(e) => {
                checks.push(check(
                    false,
                    format!("{} (unreadable: {e})", hoi::ID_FILE),
                    Vec::new(),
                ));
                return checks;
            }
        },
        None => Vec::new(),
    };
    if paths.is_empty() {
        return checks;
    }
    let readme = root.join("videos");
    let official =
        root.join("HOI4D_release").is_dir() || root.join("HOI4D_mask").is_dir() || !readme.is_dir();
    if official {
        checks.push(per_video(
            "HOI4D_release/<path>/align_rgb/00000.jpg",
            &paths,
            |p| hoi_rgb(root, p).1,
            vec![
                decode_hint("image.mp4", "align_rgb", "jpg"),
                "or run `psg4d prepare hoi <root>`, which does this for every video (HOI4D itself is a separate download)".into(),
            ],
        ));
        checks.push(per_video(
            "HOI4D_release/<path>/align_depth/00000.png",
            &paths,
            |p| hoi_depth(root, p).1,
            vec![
                decode_hint("depth_video.avi", "align_depth", "png"),
                "or run `psg4d prepare hoi <root>`".into(),
            ],
        ));
        checks.push(per_video(
            "HOI4D_mask/<path>/mask/00000.npz",
            &paths,
            |p| has_frames(&root.join("HOI4D_mask").join(p).join("mask"), &["npz"]),
            vec!["HOI4D_mask (and video_cut.json) come from the PSG4D authors' separate mask download; users report it is partial: --lenient skips frames it lacks".into()],
        ));
    } else {
        checks.push(per_video(
            "videos/<path>/00000.jpg",
            &paths,
            |p| has_frames(&readme.join(p), &RGB_EXTS),
            Vec::new(),
        ));
        checks.push(per_video(
            "HOI4D_depth_video/<path>/00000.png",
            &paths,
            |p| has_frames(&root.join("HOI4D_depth_video").join(p), &["png"]),
            Vec::new(),
        ));
        checks.push(per_video(
            "HOI4D_annotations/<path>/2Dseg/00000.npz",
            &paths,
            |p| {
                let a = root.join("HOI4D_annotations").join(p).join("2Dseg");
                has_frames(&a, &["npz"]) || has_frames(&a.join("mask"), &["npz"])
            },
            Vec::new(),
        ));
    }
    checks.push(per_video(
        "camera_params/<camera>/intrin.npy",
        &paths,
        |p| {
            let cam = p.split('/').next().unwrap_or(p);
            root.join("camera_params").join(cam).join("intrin.npy").is_file()
        },
        vec!["camera_params/<camera>/intrin.npy ships with HOI4D (<camera> is the path's first component)".into()],
    ));
    let lists = crate::splits::official_lists(root);
    checks.push(Check {
        ok: !lists.is_empty(),
        what: format!(
            "official split lists ({}; else --split-file, else the 70/15/15 rule)",
            crate::splits::OFFICIAL_LISTS[..2].join(", ")
        ),
        fix: Vec::new(),
        optional: true,
    });
    checks
}

fn diagnose_gta(root: &Path) -> Vec<Check> {
    let mut checks = Vec::new();
    let ann = root.join(gta::ANNOTATION_FILE);
    let videos = annotated_videos(&ann);
    checks.push(check(
        ann.is_file(),
        match &videos {
            Some(v) => format!("{} ({} videos)", gta::ANNOTATION_FILE, v.len()),
            None => gta::ANNOTATION_FILE.to_string(),
        },
        vec![
            "the scene-graph annotations come with the PSG4D-GTA download from the PSG4D authors"
                .into(),
        ],
    ));
    let Some(videos) = videos else {
        return checks;
    };
    for (kind, ext, fix) in [
        ("images", "bmp", "RGB frames of the SAIL-VOS 3D release"),
        ("depth", "npy", "depth of the SAIL-VOS 3D release"),
        ("camera", "yaml", "camera files of the SAIL-VOS 3D release"),
        (
            "rage_matrices",
            "npz",
            "projection matrices of the SAIL-VOS 3D release",
        ),
        (
            "visible",
            "npy",
            "instance masks of the SAIL-VOS 3D release",
        ),
    ] {
        checks.push(per_video(
            &format!("{kind}/<video>/000000.{ext}"),
            &videos,
            |v| has_frames(&root.join(kind).join(v), &[ext]),
            vec![fix.to_string()],
        ));
    }
    let mut masks = per_video(
        "masks/<video>/000000.npy (things over stuff)",
        &videos,
        |v| has_frames(&root.join("masks").join(v), &["npy"]),
        Vec::new(),
    );
    masks
        .what
        .push_str("; visible/ (things only) is read where it lacks a frame");
    masks.fix.clear();
    masks.optional = true;
    checks.push(masks);
    checks
}

/// Looks at `root` and says what it holds.
pub fn diagnose(root: &Path) -> Diagnosis {
    if root.join("dataset.json").is_file() {
        return Diagnosis {
            looks_like: "the native layout (dataset.json); run psg4d validate for a full check"
                .into(),
            checks: Vec::new(),
        };
    }
    let hoi_ann = hoi::annotation_path(root);
    let hoi_dirs: Vec<&str> = [
        "HOI4D_release",
        "HOI4D_mask",
        "camera_params",
        "HOI4D_annotations",
    ]
    .into_iter()
    .filter(|d| root.join(d).is_dir())
    .collect();
    let gta_dirs: Vec<&str> = ["images", "depth", "rage_matrices", "visible", "masks"]
        .into_iter()
        .filter(|d| root.join(d).is_dir())
        .collect();
    if root.join(gta::ANNOTATION_FILE).is_file()
        || (hoi_ann.is_none() && gta_dirs.len() > hoi_dirs.len())
    {
        return Diagnosis {
            looks_like: format!(
                "PSG4D-GTA (found: {})",
                found(
                    root.join(gta::ANNOTATION_FILE)
                        .is_file()
                        .then_some(gta::ANNOTATION_FILE),
                    &gta_dirs
                )
            ),
            checks: diagnose_gta(root),
        };
    }
    if hoi_ann.is_some() || !hoi_dirs.is_empty() {
        let name = hoi_ann
            .as_ref()
            .and_then(|p| p.file_name())
            .and_then(|n| n.to_str())
            .map(String::from);
        let tree = if root.join("videos").is_dir() && !root.join("HOI4D_release").is_dir() {
            "the dataset README's tree"
        } else {
            "the PSG4D code's tree"
        };
        return Diagnosis {
            looks_like: format!(
                "PSG4D-HOI, {tree} (found: {})",
                found(name.as_deref(), &hoi_dirs)
            ),
            checks: diagnose_hoi(root, hoi_ann),
        };
    }
    Diagnosis {
        looks_like: format!(
            "neither PSG4D-GTA nor PSG4D-HOI: no {}, {} or {} and none of their folders",
            gta::ANNOTATION_FILE,
            hoi::ANNOTATION_FILES[0],
            "dataset.json"
        ),
        checks: Vec::new(),
    }
}

fn found(file: Option<&str>, dirs: &[&str]) -> String {
    let mut all: Vec<String> = file.into_iter().map(String::from).collect();
    all.extend(dirs.iter().map(|d| format!("{d}/")));
    if all.is_empty() {
        "nothing yet".into()
    } else {
        all.join(", ")
    }
}

/// One decoding step of `prepare hoi`.
#[derive(Debug, Clone, PartialEq)]
pub struct Decode {
    pub video: PathBuf,
    pub dir: PathBuf,
    pub args: Vec<String>,
}

/// The ffmpeg steps that would give every annotated HOI video its frames:
/// for each video whose `align_rgb` or `align_depth` holds no frames but
/// whose `image.mp4` / `depth_video.avi` is there. Also returns the videos
/// that have neither frames nor a file to decode.
pub fn hoi_decodes(root: &Path) -> crate::Result<(Vec<Decode>, Vec<String>)> {
    let ann = hoi::annotation_path(root).ok_or_else(|| {
        crate::DataError::invalid(
            root,
            format!(
                "no PSG4D-HOI annotation file: expected {} (or {})",
                hoi::ANNOTATION_FILES[0],
                hoi::ANNOTATION_FILES[1]
            ),
        )
    })?;
    let videos = annotated_videos(&ann).ok_or_else(|| {
        crate::DataError::invalid(&ann, "expected {\"data\": [{\"video_id\": ...}, ...]}")
    })?;
    let mut steps = Vec::new();
    let mut lacking = Vec::new();
    for (id, path) in hoi_paths(root, &videos)? {
        let (rgb, depth) = hoi_sources(root, &path);
        for ((dir, present), src, ext) in [
            (hoi_rgb(root, &path), rgb, "jpg"),
            (hoi_depth(root, &path), depth, "png"),
        ] {
            if present {
                continue;
            }
            match src {
                Some(video) => steps.push(Decode {
                    args: decode_args(&video, &dir, ext),
                    video,
                    dir,
                }),
                None => lacking.push(format!(
                    "{id}: no frames in {} and nothing to decode",
                    dir.display()
                )),
            }
        }
    }
    Ok((steps, lacking))
}
