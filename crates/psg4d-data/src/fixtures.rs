//! Tiny datasets in the published layouts, written from a known scene, for
//! tests of readers, converters and commands. The scene is drawn from
//! rectangles, so every mask, depth and relation is known exactly.

use crate::arrays::{npy_bytes, write_npy, write_npz};
use crate::error::Result;
use crate::frame::{write_png16, write_rgb, RgbImage};
use crate::native::write_json;
use psg4d_geometry::{invert, sailvos};
use serde_json::json;
use std::path::{Path, PathBuf};

/// Frames of each fixture video.
pub const FRAMES: u32 = 5;
/// Width of fixture frames.
pub const WIDTH: u32 = 12;
/// Height of fixture frames.
pub const HEIGHT: u32 = 8;

/// Entity ids per pixel of fixture frame `t` for an id scheme
/// `(person, bottle, floor, wall)`; video `v` shifts the person.
pub fn labels(t: u32, v: u32, ids: [u32; 4]) -> Vec<u32> {
    let [person, bottle, floor, wall] = ids;
    let mut out = vec![0; (WIDTH * HEIGHT) as usize];
    for y in 0..HEIGHT {
        for x in 0..WIDTH {
            let mut id = if y >= 6 {
                floor
            } else if y < 2 {
                wall
            } else {
                0
            };
            let px = t + v;
            if (px..px + 3).contains(&x) && (1..6).contains(&y) {
                id = person;
            }
            // The bottle appears from frame 1 on, beside the person.
            if t >= 1 && x == (px + 4).min(WIDTH - 1) && (4..6).contains(&y) {
                id = bottle;
            }
            out[(y * WIDTH + x) as usize] = id;
        }
    }
    out
}

/// Metric depth of fixture pixel row `y`: a plane tilting away, 2.0–2.7 m.
pub fn depth_at(y: u32) -> f64 {
    2.0 + 0.1 * y as f64
}

fn rgb(labels: &[u32]) -> RgbImage {
    RgbImage::from_fn(WIDTH, HEIGHT, |x, y| {
        let l = labels[(y * WIDTH + x) as usize];
        image::Rgb([(l * 37 % 256) as u8, (l * 91 % 256) as u8, (x * 20) as u8])
    })
}

/// Video ids of the GTA fixture.
pub const GTA_VIDEOS: [&str; 2] = ["ah_3b_mcs_5", "bh_1a_tst_2"];
/// Ids of (person, bottle, floor, wall) in the GTA fixture.
pub const GTA_IDS: [u32; 4] = [3, 7, 1, 2];

/// Writes a PSG4D-GTA dataset of two videos under `root`.
pub fn write_gta(root: &Path) -> Result<()> {
    let (w, h) = (WIDTH, HEIGHT);
    let p = sailvos::perspective(10.0, 10.0, w, h, 0.1, 100.0);
    let p_inv = invert(&p).expect("invertible");
    let flat = |m: &psg4d_geometry::Mat4| m.iter().flatten().copied().collect::<Vec<f64>>();
    for (v, vid) in GTA_VIDEOS.iter().enumerate() {
        for t in 0..FRAMES {
            let name = format!("{t:06}");
            let lab = labels(t, v as u32, GTA_IDS);
            write_rgb(
                &root.join("images").join(vid).join(format!("{name}.bmp")),
                &rgb(&lab),
            )?;
            let depth: Vec<f32> = (0..h * w)
                .map(|i| {
                    let z = depth_at(i / w);
                    sailvos::stored_depth(sailvos::camera_to_ndc(&p, [0.0, 0.0, -z])[2]) as f32
                })
                .collect();
            write_npy(
                &root.join("depth").join(vid).join(format!("{name}.npy")),
                &[h as u64, w as u64],
                &depth,
            )?;
            let things: Vec<i32> = lab
                .iter()
                .map(|&l| {
                    if l == GTA_IDS[0] || l == GTA_IDS[1] {
                        l as i32
                    } else {
                        0
                    }
                })
                .collect();
            write_npy(
                &root.join("visible").join(vid).join(format!("{name}.npy")),
                &[h as u64, w as u64],
                &things,
            )?;
            let merged: Vec<i32> = lab.iter().map(|&l| l as i32).collect();
            write_npy(
                &root.join("masks").join(vid).join(format!("{name}.npy")),
                &[h as u64, w as u64],
                &merged,
            )?;
            write_npz(
                &root
                    .join("rage_matrices")
                    .join(vid)
                    .join(format!("{name}.npz")),
                &[
                    ("P", npy_bytes(&[4, 4], &flat(&p))),
                    ("P_inv", npy_bytes(&[4, 4], &flat(&p_inv))),
                    ("V", npy_bytes(&[4, 4], &flat(&psg4d_geometry::IDENTITY))),
                ],
            )?;
            let yaml = format!(
                "%YAML:1.0\n---\ncamera:\n  frame: {t}\n  extrinsics:\n  - [1.0, 0.0, 0.0, {:.1}]\n  - [0.0, 1.0, 0.0, 0.0]\n  - [0.0, 0.0, 1.0, -1.5]\n",
                -0.1 * t as f64
            );
            let yp = root.join("camera").join(vid).join(format!("{name}.yaml"));
            psg4d_core::io::write_atomic(&yp, yaml.as_bytes())
                .map_err(|e| crate::DataError::io(&yp, e))?;
        }
    }
    let [person, bottle, floor, wall] = GTA_IDS;
    let video = |vid: &str| {
        json!({
            "video_id": vid,
            "meta": {"num_frames": FRAMES, "width": w, "height": h},
            "object": [
                {"object_id": person, "category": "person"},
                {"object_id": bottle, "category": "bottle"},
                {"object_id": floor, "category": "floor"},
                {"object_id": wall, "category": "wall"}
            ],
            "relations": [
                [person, "holding", bottle, [1, 3]],
                [bottle, "on", floor, [[1, 1], [4, 4]]],
                [person, "standing on", floor, [0, 4]]
            ]
        })
    };
    write_json(
        &root.join(crate::gta::ANNOTATION_FILE),
        &json!({
            "objects": {"thing": ["person", "bottle", "chair", "chair"], "stuff": ["floor", "wall", "sky"]},
            "relations": ["holding", "on", "standing on", "walking on"],
            "split": {"train": [GTA_VIDEOS[0]], "val": [GTA_VIDEOS[1]]},
            "data": [video(GTA_VIDEOS[0]), video(GTA_VIDEOS[1])]
        }),
    )
}

/// Video ids of the HOI fixture (HOI4D-style paths).
pub const HOI_VIDEOS: [&str; 2] = [
    "ZY20210800001/H1/C5/N19/S100/s02/T1",
    "ZY20210800002/H2/C5/N07/S41/s01/T2",
];
/// Mask values of (hand, bottle, floor, table) in the HOI fixture:
/// `instance * 1000 + class`.
pub const HOI_IDS: [u32; 4] = [1001, 1005, 2003, 1004];

/// Writes what both HOI trees share: each video's camera intrinsics and,
/// per frame, the mask `mask` writes (given the video's path,
/// the frame's 5-digit name and its labels), depth in millimetres and RGB
/// at the paths it returns; then `categories.json`.
fn write_hoi_common(
    root: &Path,
    mask: impl Fn(&str, &str, &[u32]) -> Result<(PathBuf, PathBuf)>,
) -> Result<()> {
    let (w, h) = (WIDTH, HEIGHT);
    for (v, path) in HOI_VIDEOS.iter().enumerate() {
        let camera = path.split('/').next().unwrap();
        let k = [9.0f64, 0.0, 5.5, 0.0, 9.5, 3.5, 0.0, 0.0, 1.0];
        write_npy(
            &root.join("camera_params").join(camera).join("intrin.npy"),
            &[3, 3],
            &k,
        )?;
        for t in 0..FRAMES {
            let lab = labels(t, v as u32, HOI_IDS);
            let name = format!("{t:05}");
            let (depth, color) = mask(path, &name, &lab)?;
            let mm: Vec<u16> = (0..h * w)
                .map(|i| (depth_at(i / w) * 1000.0).round() as u16)
                .collect();
            write_png16(&depth, w, h, mm)?;
            write_rgb(&color, &rgb(&lab))?;
        }
    }
    write_json(
        &root.join(crate::hoi::CATEGORIES_FILE),
        &json!({"1": "hand", "3": "floor", "4": "table", "5": "bottle", "6": "mug"}),
    )
}

/// Writes a PSG4D-HOI dataset of two videos under `root`.
pub fn write_hoi(root: &Path) -> Result<()> {
    let (w, h) = (WIDTH, HEIGHT);
    write_hoi_common(root, |vid, name, lab| {
        let arr: Vec<i32> = lab.iter().map(|&l| l as i32).collect();
        write_npz(
            &root
                .join("HOI4D_annotations")
                .join(vid)
                .join("2Dseg")
                .join(format!("{name}.npz")),
            &[("array", npy_bytes(&[h as u64, w as u64], &arr))],
        )?;
        Ok((
            root.join("HOI4D_depth_video")
                .join(vid)
                .join(format!("{name}.png")),
            root.join("videos").join(vid).join(format!("{name}.png")),
        ))
    })?;
    let [hand, bottle, floor, table] = HOI_IDS;
    let video = |vid: &str| {
        json!({
            "video_id": vid,
            "meta": {"num_frames": FRAMES, "width": w, "height": h, "fps": 15.0},
            "object": [
                {"object_id": hand, "category": "hand"},
                {"object_id": bottle, "category": "bottle"},
                {"object_id": floor, "category": "floor"},
                {"object_id": table, "category": "table"}
            ],
            "relations": [
                [hand, bottle, "picking up", 1, 2],
                [hand, bottle, "holding", 2, 4],
                [bottle, table, "on", 1, 1]
            ]
        })
    };
    write_json(
        &root.join(crate::hoi::ANNOTATION_FILE),
        &json!({
            "objects": {"thing": ["hand", "bottle", "mug"], "stuff": ["floor", "table"]},
            "relations": ["picking up", "holding", "on", "next to"],
            "split": {"train": [HOI_VIDEOS[0]], "test": [HOI_VIDEOS[1]]},
            "data": [video(HOI_VIDEOS[0]), video(HOI_VIDEOS[1])]
        }),
    )
}

/// Entity ids (`object_id`, what relations name) of (hand, bottle, floor,
/// table) in the official-layout HOI fixture; their pixels hold
/// [`HOI_IDS`] (`mask_id`), so the two differ as in a real download.
pub const HOI_OBJECT_IDS: [u32; 4] = [1, 2, 3, 4];

/// Writes a PSG4D-HOI dataset of two videos under `root` in the tree the
/// PSG4D code reads: `HOI4D_release/<path>/align_rgb/00000.jpg` and
/// `align_depth/00000.png`, masks at `HOI4D_mask/<path>/mask/00000.npz`
/// stored transposed (W×H) with `mask_id` values, objects with `mask_id`
/// and `object_id` and no category, relations by `object_id`, no `meta`,
/// no vocabulary lists and no splits. The second video is named by a
/// short id that `hoi4d_id.json` maps to its HOI4D path.
pub fn write_hoi_official(root: &Path) -> Result<()> {
    let (w, h) = (WIDTH, HEIGHT);
    write_hoi_common(root, |path, name, lab| {
        // array[x][y] = pixel (x, y): the image is array.T.
        let mut transposed = vec![0i32; (w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                transposed[(x * h + y) as usize] = lab[(y * w + x) as usize] as i32;
            }
        }
        write_npz(
            &root
                .join("HOI4D_mask")
                .join(path)
                .join("mask")
                .join(format!("{name}.npz")),
            &[("array", npy_bytes(&[w as u64, h as u64], &transposed))],
        )?;
        let release = root.join("HOI4D_release").join(path);
        Ok((
            release.join("align_depth").join(format!("{name}.png")),
            release.join("align_rgb").join(format!("{name}.jpg")),
        ))
    })?;
    write_json(
        &root.join(crate::hoi::ID_FILE),
        &json!({"hoi-2": HOI_VIDEOS[1]}),
    )?;
    let [hand, bottle, floor, table] = HOI_OBJECT_IDS;
    let objects: Vec<_> = HOI_OBJECT_IDS
        .iter()
        .zip(HOI_IDS)
        .map(|(o, m)| json!({"mask_id": m, "object_id": o}))
        .collect();
    let video = |vid: &str| {
        json!({
            "video_id": vid,
            "object": objects,
            "relations": [
                [hand, bottle, "picking up", 1, 2],
                [hand, bottle, "holding", 2, 4],
                [bottle, table, "on", 1, 1],
                [hand, floor, "next to", 0, 4]
            ]
        })
    };
    write_json(
        &root.join(crate::hoi::ANNOTATION_FILE),
        &json!({"data": [video(HOI_VIDEOS[0]), video("hoi-2")]}),
    )
}
