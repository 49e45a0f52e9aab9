//! psg4d's results as ROS 2 messages: the input frames and what psg4d
//! made of them, on the topics `psg4d run --source ros2` publishes and
//! `psg4d infer --mcap` / `psg4d run --record` write, for `ros2 bag play`,
//! RViz, Foxglove and semantic-mapping stacks. The encoders here are shared
//! by the MCAP writer and the live publisher, so a recording and a live
//! run carry the same bytes.
//!
//! | topic | type | what |
//! |---|---|---|
//! | `/camera/color/image_raw` | `sensor_msgs/Image` `rgb8` | the input colour (recordings only) |
//! | `/camera/depth/image_raw` | `sensor_msgs/Image` `16UC1` | the input depth, millimetres, 0 = none (recordings only) |
//! | `/camera/color/camera_info` | `sensor_msgs/CameraInfo` | the colour camera's intrinsics, per frame (recordings only) |
//! | `/psg4d/panoptic` | `sensor_msgs/Image` `16UC1` | entity id per pixel (0 = void), same stamp and frame id as the colour |
//! | `/psg4d/panoptic_info` | `std_msgs/String` | JSON: `{"entities": [{"id", "category", "thing", "score"}], "thing_categories": [...], "stuff_categories": [...]}`, again whenever the entities change (latched live) |
//! | `/psg4d/markers` | `visualization_msgs/MarkerArray` | per frame: a DELETEALL, then each visible entity's centroid (a sphere) and its label `category-id` (text), camera frame |
//! | `/psg4d/scene_graph` | `std_msgs/String` | JSON: a window's (or the video's) scene graph, entities without masks, relations with spans |
//! | `/psg4d/action` | `std_msgs/String` | JSON: the robot action chosen for a window, with its evidence (`run` only) |
//! | `/psg4d/camera_pose` | `geometry_msgs/PoseStamped` | the camera's pose in the world frame per frame, as psg4d used it (recordings with `--world-frame` only) |

use crate::error::{DataError, Result};
use crate::frame::DepthMap;
use crate::ros::mcap_write::cdr::{self, Marker};
use crate::ros::mcap_write::McapWriter;
use crate::video::Video;
use psg4d_core::tube::Mask;
use psg4d_core::{Rle, SceneGraph4D, Vocabulary};
use psg4d_geometry::Intrinsics;
use std::path::Path;

/// Frame id written in every image header when the source has none.
pub const FRAME_ID: &str = "camera_color_optical_frame";

/// The topics psg4d writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Out {
    Colour,
    Depth,
    CameraInfo,
    Panoptic,
    PanopticInfo,
    Markers,
    SceneGraph,
    Action,
    CameraPose,
}

impl Out {
    /// Every topic, in the order a recording declares them.
    pub const ALL: [Out; 9] = [
        Out::Colour,
        Out::Depth,
        Out::CameraInfo,
        Out::Panoptic,
        Out::PanopticInfo,
        Out::Markers,
        Out::SceneGraph,
        Out::Action,
        Out::CameraPose,
    ];
    /// What psg4d publishes live (the inputs are the camera's own topics).
    pub const PUBLISHED: [Out; 5] = [
        Out::Panoptic,
        Out::PanopticInfo,
        Out::Markers,
        Out::SceneGraph,
        Out::Action,
    ];

    pub fn topic(self) -> &'static str {
        match self {
            Out::Colour => "/camera/color/image_raw",
            Out::Depth => "/camera/depth/image_raw",
            Out::CameraInfo => "/camera/color/camera_info",
            Out::Panoptic => "/psg4d/panoptic",
            Out::PanopticInfo => "/psg4d/panoptic_info",
            Out::Markers => "/psg4d/markers",
            Out::SceneGraph => "/psg4d/scene_graph",
            Out::Action => "/psg4d/action",
            Out::CameraPose => "/psg4d/camera_pose",
        }
    }

    /// The ROS 2 message type (`package/msg/Name`).
    pub fn msgtype(self) -> &'static str {
        match self {
            Out::Colour | Out::Depth | Out::Panoptic => "sensor_msgs/msg/Image",
            Out::CameraInfo => "sensor_msgs/msg/CameraInfo",
            Out::Markers => "visualization_msgs/msg/MarkerArray",
            Out::PanopticInfo | Out::SceneGraph | Out::Action => "std_msgs/msg/String",
            Out::CameraPose => "geometry_msgs/msg/PoseStamped",
        }
    }
}

/// Where psg4d's messages go: an MCAP file or live DDS writers.
pub trait OutSink {
    /// Sends one CDR-encoded message (with its 4-byte encapsulation
    /// header) on `out`'s topic; `stamp_ns` is the frame's header stamp.
    fn send(&mut self, out: Out, stamp_ns: i64, cdr: &[u8]) -> Result<()>;
}

/// An entity seen in one frame.
#[derive(Debug, Clone, Copy)]
pub struct Seen<'a> {
    pub id: u32,
    pub category: &'a str,
    pub mask: &'a Rle,
}

/// The entities of `g` that have a pixel mask in frame `t`.
pub fn seen_at(g: &SceneGraph4D, t: u32) -> Vec<Seen<'_>> {
    g.entities
        .iter()
        .filter_map(|e| match e.tube.get(t) {
            Some(Mask::Pixels(r)) => Some(Seen {
                id: e.id,
                category: &e.category,
                mask: r,
            }),
            _ => None,
        })
        .collect()
}

/// Entity ids per pixel (0 = void), row-major.
pub fn panoptic_ids(seen: &[Seen], width: u32, height: u32) -> Result<Vec<u16>> {
    let mut ids = vec![0u16; width as usize * height as usize];
    for s in seen {
        if (s.mask.width(), s.mask.height()) != (width, height) {
            return Err(DataError::Sim(format!(
                "entity {}: a {}x{} mask on a {width}x{height} frame",
                s.id,
                s.mask.width(),
                s.mask.height()
            )));
        }
        let id = u16::try_from(s.id).map_err(|_| {
            DataError::Sim(format!(
                "entity id {} does not fit a 16-bit panoptic image",
                s.id
            ))
        })?;
        for (px, on) in ids.iter_mut().zip(s.mask.decode_row_major()) {
            if on != 0 {
                *px = id;
            }
        }
    }
    Ok(ids)
}

/// `/psg4d/panoptic`: the ids as a `16UC1` image.
pub fn panoptic_image(
    stamp_ns: i64,
    frame_id: &str,
    seen: &[Seen],
    width: u32,
    height: u32,
) -> Result<Vec<u8>> {
    let bytes: Vec<u8> = panoptic_ids(seen, width, height)?
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    Ok(cdr::image(
        stamp_ns,
        frame_id,
        width,
        height,
        "16UC1",
        width * 2,
        &bytes,
    ))
}

/// The mean of the back-projected pixels of `mask` that have depth
/// (camera frame: +X right, +Y down, +Z forward, metres; pixel `(u, v)`
/// at `((u - cx) z / fx, (v - cy) z / fy, z)`, as psg4d's point clouds);
/// `None` when none has.
pub fn centroid(mask: &Rle, depth: &DepthMap, k: &Intrinsics) -> Option<[f64; 3]> {
    if (mask.width(), mask.height()) != (depth.width, depth.height) {
        return None;
    }
    let (mut sum, mut n) = ([0f64; 3], 0u64);
    for (i, on) in mask.decode_row_major().into_iter().enumerate() {
        if on == 0 {
            continue;
        }
        let z = depth.metres[i] as f64;
        if !(z.is_finite() && z > 0.0) {
            continue;
        }
        let p = k.back_project(
            (i as u32 % depth.width) as f64,
            (i as u32 / depth.width) as f64,
            z,
        );
        for (s, x) in sum.iter_mut().zip(p) {
            *s += x;
        }
        n += 1;
    }
    (n > 0).then(|| sum.map(|s| s / n as f64))
}

/// A colour per entity id, the same in every frame and every viewer.
pub fn colour_of(id: u32) -> [f32; 4] {
    let h = (id.wrapping_mul(2_654_435_761) >> 8) as f32 / (1u32 << 24) as f32;
    let c = |k: f32| {
        let x = ((h * 6.0 + k) % 6.0 - 3.0).abs();
        (x - 1.0).clamp(0.0, 1.0) * 0.8 + 0.2
    };
    [c(0.0), c(4.0), c(2.0), 1.0]
}

/// The markers of one frame: a DELETEALL (so entities that left the view
/// disappear), then for every seen entity with depth a 0.08 m sphere at
/// its centroid (`ns` "entities", id = entity id) and its label
/// `category-id` 0.1 m above it (`ns` "labels").
pub fn markers(seen: &[Seen], depth: &DepthMap, k: &Intrinsics) -> Vec<Marker> {
    let mut out = vec![Marker {
        ns: String::new(),
        id: 0,
        kind: cdr::SPHERE,
        action: cdr::DELETEALL,
        position: [0.0; 3],
        scale: [0.0; 3],
        color: [0.0; 4],
        text: String::new(),
    }];
    for s in seen {
        let Some(c) = centroid(s.mask, depth, k) else {
            continue;
        };
        let colour = colour_of(s.id);
        out.push(Marker {
            ns: "entities".into(),
            id: s.id as i32,
            kind: cdr::SPHERE,
            action: cdr::ADD,
            position: c,
            scale: [0.08; 3],
            color: colour,
            text: String::new(),
        });
        out.push(Marker {
            ns: "labels".into(),
            id: s.id as i32,
            kind: cdr::TEXT_VIEW_FACING,
            action: cdr::ADD,
            position: [c[0], c[1] - 0.1, c[2]],
            scale: [0.0, 0.0, 0.08],
            color: [1.0, 1.0, 1.0, 1.0],
            text: format!("{}-{}", s.category, s.id),
        });
    }
    out
}

/// One entity of `/psg4d/panoptic_info`.
#[derive(Debug, Clone, PartialEq)]
pub struct InfoEntity {
    pub id: u32,
    pub category: String,
    pub score: Option<f64>,
}

/// `/psg4d/panoptic_info`'s JSON.
pub fn panoptic_info(entities: &[InfoEntity], vocab: &Vocabulary) -> String {
    serde_json::json!({
        "entities": entities.iter().map(|e| serde_json::json!({
            "id": e.id,
            "category": e.category,
            "thing": vocab.is_thing(&e.category),
            "score": e.score,
        })).collect::<Vec<_>>(),
        "thing_categories": vocab.thing(),
        "stuff_categories": vocab.stuff(),
    })
    .to_string()
}

/// `/psg4d/scene_graph`'s JSON: the graph in psg4d's format, entities
/// without their masks.
pub fn graph_json(g: &SceneGraph4D) -> Result<String> {
    let mut graph = g.clone();
    for e in &mut graph.entities {
        e.tube = Default::default();
        e.centroids = None;
    }
    String::from_utf8(psg4d_core::schema::to_json_bytes(&graph))
        .map_err(|e| DataError::Sim(e.to_string()))
}

/// The per-frame messages: `/psg4d/panoptic` and `/psg4d/markers`.
pub fn frame_messages(
    sink: &mut dyn OutSink,
    stamp_ns: i64,
    frame_id: &str,
    seen: &[Seen],
    depth: &DepthMap,
    k: &Intrinsics,
) -> Result<()> {
    sink.send(
        Out::Panoptic,
        stamp_ns,
        &panoptic_image(stamp_ns, frame_id, seen, depth.width, depth.height)?,
    )?;
    sink.send(
        Out::Markers,
        stamp_ns,
        &cdr::marker_array(stamp_ns, frame_id, &markers(seen, depth, k)),
    )
}

/// The input frame's messages (colour, depth, camera info, and with a
/// world frame the camera's pose in it), for a recording.
pub fn input_messages(
    sink: &mut dyn OutSink,
    stamp_ns: i64,
    frame_id: &str,
    rgb: &crate::frame::RgbImage,
    depth: &DepthMap,
    k: &Intrinsics,
    pose: Option<(&str, &psg4d_geometry::Mat4)>,
) -> Result<()> {
    if let Some((world, m)) = pose {
        sink.send(
            Out::CameraPose,
            stamp_ns,
            &cdr::pose_stamped(
                stamp_ns,
                world,
                [m[0][3], m[1][3], m[2][3]],
                crate::ros::tf::quaternion(m),
            ),
        )?;
    }
    let (width, height) = rgb.dimensions();
    sink.send(
        Out::Colour,
        stamp_ns,
        &cdr::image(
            stamp_ns,
            frame_id,
            width,
            height,
            "rgb8",
            width * 3,
            rgb.as_raw(),
        ),
    )?;
    let mm: Vec<u8> = crate::native::depth_to_mm(depth)
        .0
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    sink.send(
        Out::Depth,
        stamp_ns,
        &cdr::image(
            stamp_ns,
            frame_id,
            depth.width,
            depth.height,
            "16UC1",
            depth.width * 2,
            &mm,
        ),
    )?;
    sink.send(
        Out::CameraInfo,
        stamp_ns,
        &cdr::camera_info(stamp_ns, frame_id, k),
    )
}

/// An MCAP file of psg4d's topics: every topic of [`Out::ALL`] declared
/// at the start, log times never going backwards (a stamp earlier than
/// the last is written at the last's time, its header keeps its own).
pub struct McapOut {
    w: McapWriter,
    channels: Vec<(Out, u16)>,
    last: u64,
}

impl McapOut {
    pub fn create(path: &Path) -> Result<Self> {
        let mut w = McapWriter::create(path)?;
        let mut channels = Vec::new();
        for o in Out::ALL {
            channels.push((o, w.channel(o.topic(), o.msgtype())?));
        }
        Ok(McapOut {
            w,
            channels,
            last: 0,
        })
    }

    /// Finishes the file; returns the number of messages.
    pub fn finish(self) -> Result<u64> {
        self.w.finish()
    }
}

impl OutSink for McapOut {
    fn send(&mut self, out: Out, stamp_ns: i64, cdr: &[u8]) -> Result<()> {
        let ch = self
            .channels
            .iter()
            .find(|c| c.0 == out)
            .map(|c| c.1)
            .expect("every topic has a channel");
        let at = (stamp_ns.max(0) as u64).max(self.last);
        self.last = at;
        self.w.message(ch, at, cdr)
    }
}

/// The stamp of frame `t`: the source's, else `t / fps` (15 fps unknown).
pub fn stamp(video: &dyn Video, t: u32) -> i64 {
    video.stamp_ns(t).unwrap_or_else(|| {
        let fps = video.fps().filter(|f| *f > 0.0).unwrap_or(15.0);
        (t as f64 * 1e9 / fps).round() as i64
    })
}

/// What was written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Written {
    pub frames: u32,
    pub messages: u64,
}

/// Writes `video`'s frames and the graph psg4d inferred for it to `path`:
/// the inputs, `/psg4d/panoptic_info` once at the start, `/psg4d/panoptic`
/// and `/psg4d/markers` per frame, the graph at the last frame (no
/// `/psg4d/action`: `infer` does not run the robot bridge).
/// With `world` (the `--world-frame`), each frame's camera pose is written
/// too.
pub fn write_results(
    path: &Path,
    video: &dyn Video,
    g: &SceneGraph4D,
    world: Option<&str>,
) -> Result<Written> {
    let mut w = McapOut::create(path)?;
    let n = video.num_frames();
    let info: Vec<InfoEntity> = g
        .entities
        .iter()
        .map(|e| InfoEntity {
            id: e.id,
            category: e.category.clone(),
            score: e.score,
        })
        .collect();
    let t0 = stamp(video, 0);
    w.send(
        Out::PanopticInfo,
        t0,
        &cdr::string(&panoptic_info(&info, &g.vocabulary)),
    )?;
    let mut last = t0;
    for t in 0..n {
        let s = stamp(video, t);
        last = last.max(s);
        let rgb = video.rgb(t)?;
        let d = video.depth(t)?;
        let cam = video.camera(t)?;
        let k = cam.intrinsics;
        let pose = world.map(|f| (f, &cam.camera_to_world));
        input_messages(&mut w, s, FRAME_ID, &rgb, &d, &k, pose)?;
        frame_messages(&mut w, s, FRAME_ID, &seen_at(g, t), &d, &k)?;
    }
    w.send(Out::SceneGraph, last, &cdr::string(&graph_json(g)?))?;
    let messages = w.finish()?;
    Ok(Written {
        frames: n,
        messages,
    })
}
