//! Writes simulated videos in the native, PSG4D-GTA or PSG4D-HOI layout,
//! resumably: a finished video has its scene graph on disk (native:
//! `scene_graph.json`; GTA/HOI: `.sim/<video>.json`), and the dataset-level
//! files are written last from those graphs.

use super::world::SimEntity;
use super::{run_video, FrameOut, SimConfig, SimReport};
use psg4d_core::{read_scene_graph, write_scene_graph, SceneGraph4D};
use psg4d_data::arrays::{npy_bytes, write_npy, write_npz};
use psg4d_data::frame::{write_png16, write_rgb, DepthMap, PanopticMap, RgbImage};
use psg4d_data::native::{self, video_dir_name, CameraFile, DatasetFile, DATASET_FORMAT};
use psg4d_data::{DataError, Result};
use psg4d_geometry::{invert, mat_mul, sailvos, Mat4};
use rayon::prelude::*;
use serde_json::{json, Map, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Output layout of `psg4d simulate`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OutLayout {
    Native,
    Gta,
    Hoi,
}

/// The file recording a run's resolved options and, once finished, its metrics.
pub const RUN_FILE: &str = "simulate.json";

/// The video id of video `index` of `split`.
pub fn video_id(cfg: &SimConfig, layout: OutLayout, split: &str, index: usize) -> String {
    let base = format!("{}_{}_{:04}", cfg.preset.name(), split, index);
    match layout {
        // HOI4D-style path; the first component names the camera.
        OutLayout::Hoi => format!("{base}/H1/C1/N01/S1/s01/T1"),
        _ => base,
    }
}

fn cache_path(out: &Path, layout: OutLayout, id: &str) -> PathBuf {
    match layout {
        OutLayout::Native => out.join(video_dir_name(id)).join("scene_graph.json"),
        _ => out
            .join(".sim")
            .join(format!("{}.json", video_dir_name(id))),
    }
}

fn rgb_image(f: &super::raster::Frame) -> RgbImage {
    RgbImage::from_raw(f.width, f.height, f.rgb.clone()).expect("buffer matches size")
}

fn mat(t: &super::math::Transform) -> Mat4 {
    let r = &t.r;
    [
        [r[0][0], r[0][1], r[0][2], t.t[0]],
        [r[1][0], r[1][1], r[1][2], t.t[1]],
        [r[2][0], r[2][1], r[2][2], t.t[2]],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// Flip between camera conventions (+Y down, +Z forward) and (+Y up, −Z forward).
const FLIP: Mat4 = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, -1.0, 0.0, 0.0],
    [0.0, 0.0, -1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

/// HOI mask values: `instance × 1000 + class`, class = vocabulary index + 1.
fn hoi_values(cfg: &SimConfig, entities: &[SimEntity]) -> BTreeMap<u32, u32> {
    let vocab = cfg.preset.vocabulary();
    let mut count: BTreeMap<&str, u32> = BTreeMap::new();
    let mut out = BTreeMap::new();
    for e in entities {
        let c = vocab.category_index(&e.category).expect("preset category") as u32 + 1;
        let n = count.entry(&e.category).or_insert(0);
        *n += 1;
        out.insert(e.id, *n * 1000 + c);
    }
    out
}

fn write_frame(
    cfg: &SimConfig,
    layout: OutLayout,
    out: &Path,
    id: &str,
    f: &FrameOut,
    hoi: &BTreeMap<u32, u32>,
) -> Result<()> {
    let (w, h) = (cfg.width, cfg.height);
    let fr = f.frame;
    match layout {
        OutLayout::Native => {
            let dir = out.join(video_dir_name(id));
            native::write_frame(
                &dir,
                f.t,
                &rgb_image(fr),
                &DepthMap {
                    width: w,
                    height: h,
                    metres: f.depth.to_vec(),
                },
                &PanopticMap {
                    width: w,
                    height: h,
                    ids: fr.ids.clone(),
                },
            )?;
        }
        OutLayout::Gta => {
            let name = format!("{:06}", f.t);
            write_rgb(
                &out.join("images").join(id).join(format!("{name}.bmp")),
                &rgb_image(fr),
            )?;
            let p = gta_projection(cfg, f);
            let p_inv = invert(&p).expect("projection is invertible");
            let far = sailvos::stored_depth(0.0);
            let depth: Vec<f32> = f
                .depth
                .iter()
                .map(|&z| {
                    if z > 0.0 {
                        sailvos::stored_depth(
                            sailvos::camera_to_ndc(&p, [0.0, 0.0, -(z as f64)])[2],
                        ) as f32
                    } else {
                        far as f32
                    }
                })
                .collect();
            write_npy(
                &out.join("depth").join(id).join(format!("{name}.npy")),
                &[h as u64, w as u64],
                &depth,
            )?;
            let things: Vec<i32> = fr
                .ids
                .iter()
                .map(|&i| {
                    if i > 0 && f.entities[i as usize - 1].thing {
                        i as i32
                    } else {
                        0
                    }
                })
                .collect();
            write_npy(
                &out.join("visible").join(id).join(format!("{name}.npy")),
                &[h as u64, w as u64],
                &things,
            )?;
            let all: Vec<i32> = fr.ids.iter().map(|&i| i as i32).collect();
            write_npy(
                &out.join("masks").join(id).join(format!("{name}.npy")),
                &[h as u64, w as u64],
                &all,
            )?;
            let c2w_gl = mat_mul(&mat(&f.world.camera_to_world), &FLIP);
            let w2c_gl = invert(&c2w_gl).expect("rigid");
            let flat = |m: &Mat4| m.iter().flatten().copied().collect::<Vec<f64>>();
            write_npz(
                &out.join("rage_matrices")
                    .join(id)
                    .join(format!("{name}.npz")),
                &[
                    ("P", npy_bytes(&[4, 4], &flat(&p))),
                    ("P_inv", npy_bytes(&[4, 4], &flat(&p_inv))),
                    ("V", npy_bytes(&[4, 4], &flat(&w2c_gl))),
                ],
            )?;
            let row = |r: usize| {
                format!(
                    "  - [{:?}, {:?}, {:?}, {:?}]\n",
                    w2c_gl[r][0], w2c_gl[r][1], w2c_gl[r][2], w2c_gl[r][3]
                )
            };
            let yaml = format!(
                "%YAML:1.0\n---\ncamera:\n  frame: {}\n  extrinsics:\n{}{}{}",
                f.t,
                row(0),
                row(1),
                row(2)
            );
            let yp = out.join("camera").join(id).join(format!("{name}.yaml"));
            psg4d_core::io::write_atomic(&yp, yaml.as_bytes())
                .map_err(|e| DataError::io(&yp, e))?;
        }
        OutLayout::Hoi => {
            let name = format!("{:05}", f.t);
            let vals: Vec<i32> = fr
                .ids
                .iter()
                .map(|&i| if i == 0 { 0 } else { hoi[&i] as i32 })
                .collect();
            write_npz(
                &out.join("HOI4D_annotations")
                    .join(id)
                    .join("2Dseg")
                    .join(format!("{name}.npz")),
                &[("array", npy_bytes(&[h as u64, w as u64], &vals))],
            )?;
            let mm: Vec<u16> = f
                .depth
                .iter()
                .map(|&z| ((z as f64) * 1000.0).round().clamp(0.0, 65535.0) as u16)
                .collect();
            write_png16(
                &out.join("HOI4D_depth_video")
                    .join(id)
                    .join(format!("{name}.png")),
                w,
                h,
                mm,
            )?;
            write_rgb(
                &out.join("videos").join(id).join(format!("{name}.png")),
                &rgb_image(fr),
            )?;
        }
    }
    Ok(())
}

/// A SAIL-VOS projection whose NDC mapping (`x/(W−1)`) reproduces the
/// rendering camera exactly.
fn gta_projection(cfg: &SimConfig, f: &FrameOut) -> Mat4 {
    let k = f.world.view.intrinsics;
    let (w, h) = (cfg.width as f64, cfg.height as f64);
    sailvos::perspective(
        k.fx * w / (w - 1.0),
        k.fy * h / (h - 1.0),
        cfg.width,
        cfg.height,
        0.05,
        500.0,
    )
}

fn finish_video(
    cfg: &SimConfig,
    layout: OutLayout,
    out: &Path,
    id: &str,
    graph: &SceneGraph4D,
    cams: &[Mat4],
    intr: psg4d_geometry::Intrinsics,
) -> Result<()> {
    match layout {
        OutLayout::Native => {
            let dir = out.join(video_dir_name(id));
            native::write_camera(
                &dir,
                &CameraFile {
                    intrinsics: intr,
                    depth_scale: 0.001,
                    fps: Some(cfg.fps),
                    camera_to_world: cams.to_vec(),
                },
            )?;
        }
        OutLayout::Hoi => {
            let cam = id.split('/').next().expect("non-empty id");
            let k = [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0];
            write_npy(
                &out.join("camera_params").join(cam).join("intrin.npy"),
                &[3, 3],
                &k,
            )?;
        }
        OutLayout::Gta => {}
    }
    Ok(write_scene_graph(&cache_path(out, layout, id), graph)?)
}

fn run_json(cfg: &SimConfig, layout: OutLayout) -> Value {
    json!({"format": "psg4d-simulate", "version": 1, "layout": layout, "config": cfg})
}

/// The whole run (see [`super::simulate`]).
pub fn simulate(
    cfg: &SimConfig,
    layout: OutLayout,
    out: &Path,
    progress: &dyn psg4d_data::Progress,
) -> Result<SimReport> {
    let _claim = psg4d_core::io::claim_output(out)?;
    let run_path = out.join(RUN_FILE);
    let want = run_json(cfg, layout);
    if run_path.exists() {
        let have: Value = native::read_json(&run_path)?;
        // Compared as read back from text, the way `have` was: JSON's
        // reading of a float need not give back the last bit written.
        let read_back: Value = serde_json::from_str(&want.to_string()).unwrap_or(want.clone());
        if have.get("config") != read_back.get("config")
            || have.get("layout") != read_back.get("layout")
        {
            return Err(DataError::invalid(
                &run_path,
                "holds a simulation with different options; resume with the same options or choose another --out",
            ));
        }
    } else {
        native::write_json(&run_path, &want)?;
    }
    let plan = cfg.plan();
    let results: Vec<Result<bool>> = plan
        .par_iter()
        .map(|(split, index)| {
            let id = video_id(cfg, layout, split, *index);
            let done = cache_path(out, layout, &id);
            progress.start_video(&id, cfg.frames);
            if done.is_file() {
                for _ in 0..cfg.frames {
                    progress.frame();
                }
                return Ok(false);
            }
            let mut cams = Vec::with_capacity(cfg.frames as usize);
            let mut intr = None;
            let mut hoi = None;
            let graph = run_video(cfg, split, *index, &id, &mut |f| {
                if hoi.is_none() {
                    hoi = Some(hoi_values(cfg, f.entities));
                }
                cams.push(mat(&f.world.camera_to_world));
                intr = Some(f.world.view.intrinsics);
                write_frame(cfg, layout, out, &id, f, hoi.as_ref().expect("set"))?;
                progress.frame();
                Ok(())
            })?;
            let mut graph = graph;
            if layout == OutLayout::Hoi {
                // Entity ids become the layout's mask values.
                let map = hoi.expect("at least one frame");
                for e in graph.entities.iter_mut() {
                    e.id = map[&e.id];
                }
                for r in graph.relations.iter_mut() {
                    r.subject = map[&r.subject];
                    r.object = map[&r.object];
                }
            }
            finish_video(
                cfg,
                layout,
                out,
                &id,
                &graph,
                &cams,
                intr.expect("at least one frame"),
            )?;
            Ok(true)
        })
        .collect();
    let mut report = SimReport::default();
    for r in results {
        if r? {
            report.generated += 1;
        } else {
            report.skipped += 1;
        }
    }
    // Dataset-level files, from the finished graphs.
    let mut graphs = Vec::new();
    let mut splits: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for (split, index) in &plan {
        let id = video_id(cfg, layout, split, *index);
        graphs.push(read_scene_graph(&cache_path(out, layout, &id))?);
        splits.entry(split.clone()).or_default().push(id);
    }
    let vocab = cfg.preset.vocabulary();
    match layout {
        OutLayout::Native => native::write_dataset_file(
            out,
            &DatasetFile {
                format: DATASET_FORMAT.into(),
                version: 1,
                vocabulary: vocab.clone(),
                splits: splits.clone(),
                videos: graphs.iter().map(|g| g.video_id.clone()).collect(),
                extra: Map::new(),
            },
        )?,
        OutLayout::Gta => {
            let data: Vec<Value> = graphs
                .iter()
                .map(|g| {
                    json!({
                        "video_id": g.video_id,
                        "meta": {"num_frames": g.num_frames, "width": g.width, "height": g.height},
                        "object": g.entities.iter().map(|e| json!({"object_id": e.id, "category": e.category})).collect::<Vec<_>>(),
                        "relations": g.relations.iter().map(|r| json!([r.subject, r.predicate, r.object, r.spans.iter().map(|s| [s.start, s.end]).collect::<Vec<_>>()])).collect::<Vec<_>>(),
                    })
                })
                .collect();
            native::write_json(
                &out.join(psg4d_data::gta::ANNOTATION_FILE),
                &json!({"objects": {"thing": vocab.thing(), "stuff": vocab.stuff()}, "relations": vocab.predicates(), "split": splits, "data": data}),
            )?;
        }
        OutLayout::Hoi => {
            let data: Vec<Value> = graphs
                .iter()
                .map(|g| {
                    let mut rels = Vec::new();
                    for r in &g.relations {
                        for s in &r.spans {
                            rels.push(json!([r.subject, r.object, r.predicate, s.start, s.end]));
                        }
                    }
                    json!({
                        "video_id": g.video_id,
                        "meta": {"num_frames": g.num_frames, "width": g.width, "height": g.height, "fps": cfg.fps},
                        "object": g.entities.iter().map(|e| json!({"object_id": e.id, "category": e.category})).collect::<Vec<_>>(),
                        "relations": rels,
                    })
                })
                .collect();
            let cats: Map<String, Value> = (0..vocab.num_categories())
                .map(|i| {
                    (
                        (i + 1).to_string(),
                        Value::from(vocab.category_name(i).expect("index")),
                    )
                })
                .collect();
            native::write_json(
                &out.join(psg4d_data::hoi::CATEGORIES_FILE),
                &Value::Object(cats),
            )?;
            native::write_json(
                &out.join(psg4d_data::hoi::ANNOTATION_FILE),
                &json!({"objects": {"thing": vocab.thing(), "stuff": vocab.stuff()}, "relations": vocab.predicates(), "split": splits, "data": data}),
            )?;
        }
    }
    // Metrics next to the outputs.
    let mut per_pred: BTreeMap<&str, usize> = BTreeMap::new();
    let mut per_cat: BTreeMap<&str, usize> = BTreeMap::new();
    for g in &graphs {
        for r in &g.relations {
            *per_pred.entry(r.predicate.as_str()).or_default() += 1;
        }
        for e in &g.entities {
            *per_cat.entry(e.category.as_str()).or_default() += 1;
        }
    }
    let mut run = want;
    run["metrics"] = json!({
        "videos": graphs.len(),
        "frames": graphs.iter().map(|g| g.num_frames as u64).sum::<u64>(),
        "entities": graphs.iter().map(|g| g.entities.len()).sum::<usize>(),
        "relations": graphs.iter().map(|g| g.relations.len()).sum::<usize>(),
        "relations_per_predicate": per_pred,
        "entities_per_category": per_cat,
    });
    native::write_json(&run_path, &run)?;
    Ok(report)
}
