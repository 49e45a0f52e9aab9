//! A video and its scene graph as a [Rerun](https://rerun.io) recording
//! (`.rrd`, opened with `rerun out.rrd`). Feature `rerun`.
//!
//! Per frame (timeline `frame`, and `time` in seconds when the frame rate
//! is known):
//!
//! | entity path | archetype |
//! |---|---|
//! | `world` | `AnnotationContext` (static): class id → `category-id`, entity colour |
//! | `world/camera` | `Transform3D`: camera → world |
//! | `world/camera/image` | `Pinhole`: intrinsics (camera axes +X right, +Y down, +Z forward) |
//! | `world/camera/image/rgb` | `Image` (RGB) |
//! | `world/camera/image/panoptic` | `SegmentationImage`: class id per pixel (0 = void) |
//! | `world/camera/image/depth` | `DepthImage`: metres, `meter = 1` |
//! | `world/points` | `Points3D`: the labelled RGB-D cloud in world coordinates, coloured by entity |
//! | `world/tracks/<category-id>` | `LineStrips3D`: the entity's 3D centroid track so far |
//! | `world/tracks/<category-id>/centroid` | `Points3D`: its centroid at this frame |
//! | `relations/log` | `TextLog` at each span's first and last frame |
//! | `relations/timeline/<k> <subject> <predicate> <object>` | `Scalars`: `k + 0.8` while active, `k` otherwise |
//! | `relations/summary` | `TextDocument` (static): every relation and its spans |
//!
//! The panoptic image and the cloud's labels come from the graph's pixel
//! masks (what `render_frame` draws), or from the video's own panoptic
//! frames when the graph has none. The cloud is
//! [`psg4d_geometry::back_project`] (what `psg4d points` uses) at the
//! frame's projection and camera-to-world pose.

use crate::{entity_colour, VizError};
use psg4d_core::{Mask, SceneGraph4D};
use psg4d_data::Video;
use rerun::{EntityPath, EntityPathPart, RecordingStream};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// What goes into a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingOptions {
    /// Rerun application id (the name the viewer shows).
    pub application_id: String,
    /// Record every k-th frame (k ≥ 1).
    pub every: u32,
    /// Cloud points with depth below this (metres).
    pub max_depth: f64,
    /// Voxel edge for downsampling the cloud (metres), if any.
    pub voxel: Option<f64>,
}

impl Default for RecordingOptions {
    fn default() -> Self {
        RecordingOptions {
            application_id: "psg4d".into(),
            every: 1,
            max_depth: 1.0e6,
            voxel: None,
        }
    }
}

/// What a recording holds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordingSummary {
    /// Frames logged.
    pub frames: u32,
    /// Cloud points over all frames.
    pub points: usize,
    /// Entities with a centroid track.
    pub tracks: usize,
    /// Relations (timeline rows).
    pub relations: usize,
    /// Whether the panoptic image came from the graph's masks (else the video's).
    pub masks_from_graph: bool,
}

/// Entity path from unescaped parts (categories and predicates may hold
/// spaces or slashes).
fn path(parts: &[&str]) -> EntityPath {
    parts
        .iter()
        .map(|p| EntityPathPart::new(*p))
        .collect::<Vec<_>>()
        .into()
}

fn name(g: &SceneGraph4D, id: u32) -> String {
    match g.entity(id) {
        Some(e) => format!("{}-{}", e.category, e.id),
        None => format!("?-{id}"),
    }
}

/// Class ids (`u16` in Rerun) of panoptic ids: the id itself when every
/// graph id fits, else graph entities numbered 1.. in order.
struct Classes {
    identity: bool,
    map: HashMap<u32, u16>,
}

impl Classes {
    fn new(g: &SceneGraph4D) -> Self {
        let identity = g.entities.iter().all(|e| e.id <= u16::MAX as u32);
        let map = g
            .entities
            .iter()
            .enumerate()
            .map(|(k, e)| {
                let c = if identity {
                    e.id as u16
                } else {
                    (k + 1).min(u16::MAX as usize) as u16
                };
                (e.id, c)
            })
            .collect();
        Classes { identity, map }
    }

    fn of(&self, id: u32) -> u16 {
        match self.map.get(&id) {
            Some(&c) => c,
            None if self.identity && id <= u16::MAX as u32 => id as u16,
            None => 0,
        }
    }
}

fn rgba(c: [u8; 3]) -> rerun::Rgba32 {
    rerun::Rgba32::from_rgb(c[0], c[1], c[2])
}

/// Writes `video` with `g` as a Rerun recording at `out` (written beside
/// as `<out>.partial`, then renamed).
pub fn write_recording(
    out: &Path,
    video: &dyn Video,
    g: &SceneGraph4D,
    opts: &RecordingOptions,
) -> Result<RecordingSummary, VizError> {
    let werr = |message: String| VizError::Write {
        path: out.display().to_string(),
        message,
    };
    if opts.every == 0 {
        return Err(werr("every: expected at least 1".into()));
    }
    let (h, w) = video.size();
    if (h, w) != (g.height, g.width) {
        return Err(werr(format!(
            "video {} is {w}x{h} but the graph's masks are {}x{}",
            video.id(),
            g.width,
            g.height
        )));
    }
    let partial = PathBuf::from(format!("{}.partial", out.display()));
    let app = rerun::ApplicationId::try_new(opts.application_id.as_str())
        .map_err(|e| werr(format!("application id: {e}")))?;
    let rec = rerun::RecordingStreamBuilder::new(app)
        .save(&partial)
        .map_err(|e| werr(e.to_string()))?;
    if let Err(e) = layout().send(
        &rec,
        rerun::blueprint::BlueprintActivation {
            make_active: true,
            make_default: true,
        },
    ) {
        drop(rec);
        std::fs::remove_file(&partial).ok();
        return Err(werr(format!("blueprint: {e}")));
    }
    let summary = match log_all(&rec, video, g, opts) {
        Ok(s) => s,
        Err(e) => {
            drop(rec);
            std::fs::remove_file(&partial).ok();
            return Err(e);
        }
    };
    rec.flush_blocking().map_err(|e| werr(e.to_string()))?;
    // Dropping the last handle closes the file (footer included).
    drop(rec);
    std::fs::rename(&partial, out).map_err(|e| werr(e.to_string()))?;
    Ok(summary)
}

/// The viewer layout stored first in the recording: one large 3D view
/// (the cloud, the tracks and the camera with its image), beside it the
/// camera's image (colour with the panoptic overlay) above one timeline
/// of every relation. Without it the viewer's defaults give each relation
/// its own small plot and a thumbnail-sized 3D view.
pub fn layout() -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{
        Blueprint, Horizontal, Spatial2DView, Spatial3DView, TimeSeriesView, Vertical,
    };
    Blueprint::new(
        Horizontal::new([
            Spatial3DView::new("scene")
                .with_origin("world")
                .with_contents([
                    "+ /world/**",
                    "- /world/camera/image/depth",
                    "- /world/camera/image/panoptic",
                ])
                .into(),
            Vertical::new([
                Spatial2DView::new("camera")
                    .with_origin("world/camera/image")
                    .with_contents(["+ $origin/rgb", "+ $origin/panoptic"])
                    .into(),
                TimeSeriesView::new("relations")
                    .with_origin("relations/timeline")
                    .with_contents(["+ $origin/**"])
                    .into(),
            ])
            .with_row_shares([0.55, 0.45])
            .into(),
        ])
        .with_column_shares([0.62, 0.38]),
    )
    .with_auto_views(false)
    .with_auto_layout(false)
}

fn log_all(
    rec: &RecordingStream,
    video: &dyn Video,
    g: &SceneGraph4D,
    opts: &RecordingOptions,
) -> Result<RecordingSummary, VizError> {
    let rerr = |e: rerun::RecordingStreamError| VizError::Write {
        path: "recording".into(),
        message: e.to_string(),
    };
    let ferr = |frame: u32| {
        move |e: psg4d_data::DataError| VizError::Frame {
            frame,
            message: e.to_string(),
        }
    };
    let (h, w) = video.size();
    let n = video.num_frames().min(g.num_frames);
    let fps = video.fps().or(g.fps).filter(|f| f.is_finite() && *f > 0.0);
    let set_time = |t: u32| {
        rec.set_time_sequence("frame", t as i64);
        if let Some(fps) = fps {
            rec.set_duration_secs("time", t as f64 / fps);
        }
    };
    let classes = Classes::new(g);
    let masks_from_graph = g
        .entities
        .iter()
        .any(|e| e.tube.masks().iter().any(|m| matches!(m, Mask::Pixels(_))));

    // Static: class labels and colours, the relation list.
    let mut context: Vec<(u16, String, rerun::Rgba32)> =
        vec![(0, "void".into(), rerun::Rgba32::from_rgb(0, 0, 0))];
    for e in &g.entities {
        context.push((
            classes.of(e.id),
            format!("{}-{}", e.category, e.id),
            rgba(entity_colour(e.id)),
        ));
    }
    rec.log_static(
        "world",
        &rerun::AnnotationContext::new(
            context
                .iter()
                .map(|(c, l, col)| (*c, l.as_str(), *col))
                .collect::<Vec<_>>(),
        ),
    )
    .map_err(rerr)?;
    let mut md = format!(
        "# {}\n\n{} frames, {} entities, {} relations\n\n| subject | predicate | object | frames |\n|---|---|---|---|\n",
        g.video_id,
        g.num_frames,
        g.entities.len(),
        g.relations.len()
    );
    let labels: Vec<String> = g
        .relations
        .iter()
        .map(|r| {
            format!(
                "{} {} {}",
                name(g, r.subject),
                r.predicate,
                name(g, r.object)
            )
        })
        .collect();
    for r in &g.relations {
        let spans: Vec<String> = r
            .spans
            .iter()
            .map(|s| format!("{}–{}", s.start, s.end))
            .collect();
        md.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            name(g, r.subject),
            r.predicate,
            name(g, r.object),
            spans.join(", ")
        ));
    }
    rec.log_static("relations/summary", &rerun::TextDocument::from_markdown(md))
        .map_err(rerr)?;
    let timeline_paths: Vec<EntityPath> = labels
        .iter()
        .enumerate()
        .map(|(k, l)| path(&["relations", "timeline", &format!("{k} {l}")]))
        .collect();
    for (k, p) in timeline_paths.iter().enumerate() {
        rec.log_static(
            p.clone(),
            &rerun::SeriesLines::new()
                .with_names([labels[k].as_str()])
                .with_colors([rgba(entity_colour(g.relations[k].subject))]),
        )
        .map_err(rerr)?;
    }

    let track_paths: BTreeMap<u32, EntityPath> = g
        .entities
        .iter()
        .map(|e| (e.id, path(&["world", "tracks", &name(g, e.id)])))
        .collect();
    let mut tracks: BTreeMap<u32, Vec<[f32; 3]>> = BTreeMap::new();
    let mut visible_before: Vec<u32> = Vec::new();
    let mut summary = RecordingSummary {
        relations: g.relations.len(),
        masks_from_graph,
        ..Default::default()
    };
    for t in (0..n).step_by(opts.every as usize) {
        set_time(t);
        let rgb = video.rgb(t).map_err(ferr(t))?;
        let depth = video.depth(t).map_err(ferr(t))?;
        let cam = video.camera(t).map_err(ferr(t))?;
        let proj = video.projection(t).map_err(ferr(t))?;
        if (rgb.width(), rgb.height()) != (w, h) || (depth.width, depth.height) != (w, h) {
            return Err(VizError::Frame {
                frame: t,
                message: format!(
                    "rgb {}x{} / depth {}x{} differ from the video's {w}x{h}",
                    rgb.width(),
                    rgb.height(),
                    depth.width,
                    depth.height
                ),
            });
        }
        let ids: Vec<u32> = if masks_from_graph {
            let mut ids = vec![0u32; (w * h) as usize];
            for e in &g.entities {
                if let Some(Mask::Pixels(rle)) = e.tube.get(t) {
                    for (i, &b) in rle.decode_row_major().iter().enumerate() {
                        if b != 0 && i < ids.len() {
                            ids[i] = e.id;
                        }
                    }
                }
            }
            ids
        } else {
            video.panoptic(t).map_err(ferr(t))?.ids
        };

        // Camera: pose, intrinsics, and the three images.
        let m = cam.camera_to_world;
        let cols: [[f32; 3]; 3] = std::array::from_fn(|j| std::array::from_fn(|i| m[i][j] as f32));
        rec.log(
            "world/camera",
            &rerun::Transform3D::from_translation_mat3x3(
                [m[0][3] as f32, m[1][3] as f32, m[2][3] as f32],
                cols,
            ),
        )
        .map_err(rerr)?;
        let k = cam.intrinsics;
        rec.log(
            "world/camera/image",
            &rerun::Pinhole::from_focal_length_and_resolution(
                [k.fx as f32, k.fy as f32],
                [w as f32, h as f32],
            )
            .with_principal_point([k.cx as f32, k.cy as f32]),
        )
        .map_err(rerr)?;
        rec.log(
            "world/camera/image/rgb",
            &rerun::Image::from_rgb24(rgb.as_raw().clone(), [w, h]),
        )
        .map_err(rerr)?;
        let seg: Vec<u8> = ids
            .iter()
            .flat_map(|&id| classes.of(id).to_le_bytes())
            .collect();
        rec.log(
            "world/camera/image/panoptic",
            &rerun::SegmentationImage::new(
                seg,
                rerun::components::ImageFormat::segmentation([w, h], rerun::ChannelDatatype::U16),
            ),
        )
        .map_err(rerr)?;
        let dbytes: Vec<u8> = depth.metres.iter().flat_map(|d| d.to_le_bytes()).collect();
        rec.log(
            "world/camera/image/depth",
            &rerun::DepthImage::from_data_type_and_bytes(
                dbytes,
                [w, h],
                rerun::ChannelDatatype::F32,
            )
            .with_meter(1.0),
        )
        .map_err(rerr)?;

        // The labelled cloud in world coordinates.
        let cerr = |e: psg4d_geometry::CloudError| VizError::Frame {
            frame: t,
            message: e.to_string(),
        };
        let mut cloud = psg4d_geometry::back_project(
            &proj,
            &depth.metres,
            rgb.as_raw(),
            &ids,
            opts.max_depth,
            Some(&cam.camera_to_world),
        )
        .map_err(cerr)?;
        if let Some(v) = opts.voxel {
            cloud = psg4d_geometry::voxel_downsample(&cloud, v).map_err(cerr)?;
        }
        summary.points += cloud.len();
        let colours: Vec<rerun::Rgba32> = cloud
            .label
            .iter()
            .zip(&cloud.rgb)
            .map(|(&l, &c)| rgba(if l == 0 { c } else { entity_colour(l) }))
            .collect();
        rec.log(
            "world/points",
            &rerun::Points3D::new(cloud.xyz.iter().copied())
                .with_colors(colours)
                .with_class_ids(cloud.label.iter().map(|&l| classes.of(l))),
        )
        .map_err(rerr)?;

        // Centroid tracks: mean of each entity's points this frame.
        let mut sums: BTreeMap<u32, [f64; 4]> = BTreeMap::new();
        for (p, &l) in cloud.xyz.iter().zip(&cloud.label) {
            if l != 0 && track_paths.contains_key(&l) {
                let s = sums.entry(l).or_default();
                s[0] += p[0] as f64;
                s[1] += p[1] as f64;
                s[2] += p[2] as f64;
                s[3] += 1.0;
            }
        }
        for (&id, s) in &sums {
            let c = [
                (s[0] / s[3]) as f32,
                (s[1] / s[3]) as f32,
                (s[2] / s[3]) as f32,
            ];
            let track = tracks.entry(id).or_default();
            track.push(c);
            let colour = rgba(entity_colour(id));
            let label = name(g, id);
            let tp = &track_paths[&id];
            rec.log(
                tp.clone(),
                &rerun::LineStrips3D::new([track.clone()])
                    .with_colors([colour])
                    .with_labels([label.as_str()]),
            )
            .map_err(rerr)?;
            rec.log(
                tp.join(&path(&["centroid"])),
                &rerun::Points3D::new([c])
                    .with_colors([colour])
                    .with_labels([label.as_str()])
                    .with_class_ids([classes.of(id)]),
            )
            .map_err(rerr)?;
        }
        // Entities gone this frame: clear their centroid (the track stays).
        for id in visible_before.drain(..) {
            if !sums.contains_key(&id) {
                rec.log(
                    track_paths[&id].join(&path(&["centroid"])),
                    &rerun::Clear::flat(),
                )
                .map_err(rerr)?;
            }
        }
        visible_before.extend(sums.keys().copied());

        // Relation timeline: one step series per relation.
        for (k, r) in g.relations.iter().enumerate() {
            let active = r.spans.iter().any(|s| s.start <= t && t <= s.end);
            let v = k as f64 + if active { 0.8 } else { 0.0 };
            rec.log(timeline_paths[k].clone(), &rerun::Scalars::new([v]))
                .map_err(rerr)?;
        }
        summary.frames += 1;
    }
    summary.tracks = tracks.len();

    // Relation spans as text, at their first and last frame, in time order.
    let mut events: Vec<(u32, String)> = Vec::new();
    for (k, r) in g.relations.iter().enumerate() {
        for s in &r.spans {
            let text = format!("frames {}–{}: {}", s.start, s.end, labels[k]);
            events.push((s.start, format!("{text} (starts)")));
            events.push((s.end, format!("{text} (ends)")));
        }
    }
    events.sort_by_key(|e| e.0);
    for (t, text) in events {
        set_time(t);
        rec.log(
            "relations/log",
            &rerun::TextLog::new(text).with_level(rerun::TextLogLevel::INFO),
        )
        .map_err(rerr)?;
    }
    Ok(summary)
}
