//! psg4d's results as a ROS 2 recording (MCAP): the input frames and what
//! psg4d made of them, on the topics `psg4d run --source ros2` is to
//! publish, for `ros2 bag play`, Foxglove and semantic-mapping stacks.
//!
//! | topic | type | what |
//! |---|---|---|
//! | `/camera/color/image_raw` | `sensor_msgs/Image` `rgb8` | the input colour |
//! | `/camera/depth/image_raw` | `sensor_msgs/Image` `16UC1` | the input depth, millimetres, 0 = none |
//! | `/camera/color/camera_info` | `sensor_msgs/CameraInfo` | the colour camera's intrinsics, per frame |
//! | `/psg4d/panoptic` | `sensor_msgs/Image` `16UC1` | entity id per pixel (0 = void), same stamp and frame id as the colour |
//! | `/psg4d/panoptic_info` | `std_msgs/String` | JSON, once at the start: `{"entities": [{"id", "category", "thing", "score"}], "thing_categories": [...], "stuff_categories": [...]}` |
//! | `/psg4d/scene_graph` | `std_msgs/String` | JSON, at the last frame: the scene graph (entities without masks, relations with spans) |

use crate::error::{DataError, Result};
use crate::ros::mcap_write::{cdr, McapWriter};
use crate::video::Video;
use psg4d_core::tube::Mask;
use psg4d_core::SceneGraph4D;
use std::path::Path;

/// Frame id written in every image header.
pub const FRAME_ID: &str = "camera_color_optical_frame";

/// What was written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Written {
    pub frames: u32,
    pub messages: u64,
}

/// The stamp of frame `t`: the source's, else `t / fps` (15 fps unknown).
fn stamp(video: &dyn Video, t: u32) -> i64 {
    video.stamp_ns(t).unwrap_or_else(|| {
        let fps = video.fps().filter(|f| *f > 0.0).unwrap_or(15.0);
        (t as f64 * 1e9 / fps).round() as i64
    })
}

/// Entity ids per pixel of frame `t` (0 = void).
pub fn panoptic_ids(g: &SceneGraph4D, t: u32, width: u32, height: u32) -> Result<Vec<u16>> {
    let mut ids = vec![0u16; width as usize * height as usize];
    for e in &g.entities {
        let Some(Mask::Pixels(r)) = e.tube.get(t) else {
            continue;
        };
        if (r.width(), r.height()) != (width, height) {
            return Err(DataError::Sim(format!(
                "entity {}: a {}x{} mask on a {width}x{height} frame",
                e.id,
                r.width(),
                r.height()
            )));
        }
        let id = u16::try_from(e.id).map_err(|_| {
            DataError::Sim(format!(
                "entity id {} does not fit a 16-bit panoptic image",
                e.id
            ))
        })?;
        for (px, on) in ids.iter_mut().zip(r.decode_row_major()) {
            if on != 0 {
                *px = id;
            }
        }
    }
    Ok(ids)
}

/// Writes `video`'s frames and the graph psg4d inferred for it to `path`.
pub fn write_results(path: &Path, video: &dyn Video, g: &SceneGraph4D) -> Result<Written> {
    let mut w = McapWriter::create(path)?;
    let rgb_c = w.channel("/camera/color/image_raw", "sensor_msgs/msg/Image")?;
    let depth_c = w.channel("/camera/depth/image_raw", "sensor_msgs/msg/Image")?;
    let cam_c = w.channel("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo")?;
    let pan_c = w.channel("/psg4d/panoptic", "sensor_msgs/msg/Image")?;
    let info_c = w.channel("/psg4d/panoptic_info", "std_msgs/msg/String")?;
    let graph_c = w.channel("/psg4d/scene_graph", "std_msgs/msg/String")?;
    let n = video.num_frames();
    let t0 = stamp(video, 0).max(0) as u64;
    let info = serde_json::json!({
        "entities": g.entities.iter().map(|e| serde_json::json!({
            "id": e.id,
            "category": e.category,
            "thing": g.vocabulary.is_thing(&e.category),
            "score": e.score,
        })).collect::<Vec<_>>(),
        "thing_categories": g.vocabulary.thing(),
        "stuff_categories": g.vocabulary.stuff(),
    });
    w.message(info_c, t0, &cdr::string(&info.to_string()))?;
    let mut last = t0;
    for t in 0..n {
        let s = stamp(video, t);
        let at = (s.max(0) as u64).max(last);
        last = at;
        let rgb = video.rgb(t)?;
        let (width, height) = rgb.dimensions();
        w.message(
            rgb_c,
            at,
            &cdr::image(s, FRAME_ID, width, height, "rgb8", width * 3, rgb.as_raw()),
        )?;
        let d = video.depth(t)?;
        let mm: Vec<u8> = crate::native::depth_to_mm(&d)
            .0
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        w.message(
            depth_c,
            at,
            &cdr::image(s, FRAME_ID, d.width, d.height, "16UC1", d.width * 2, &mm),
        )?;
        let k = video.camera(t)?.intrinsics;
        w.message(cam_c, at, &cdr::camera_info(s, FRAME_ID, &k))?;
        let ids = panoptic_ids(g, t, width, height)?;
        let bytes: Vec<u8> = ids.iter().flat_map(|v| v.to_le_bytes()).collect();
        w.message(
            pan_c,
            at,
            &cdr::image(s, FRAME_ID, width, height, "16UC1", width * 2, &bytes),
        )?;
    }
    let mut graph = g.clone();
    for e in &mut graph.entities {
        e.tube = Default::default();
    }
    let text = String::from_utf8(psg4d_core::schema::to_json_bytes(&graph))
        .map_err(|e| DataError::Sim(e.to_string()))?;
    w.message(graph_c, last, &cdr::string(&text))?;
    let messages = w.finish()?;
    Ok(Written {
        frames: n,
        messages,
    })
}
