//! RealSense recordings (RealSense Viewer, `rs-record`, librealsense's
//! recorder: ROS 1 bags under `/device_0/…`): the recorded `Depth Units`,
//! each stream's intrinsics and extrinsics, and the registration of depth
//! that is not aligned to the colour camera.
//!
//! The layout: stream `S` of sensor `n` has its images on
//! `/device_0/sensor_<n>/<S>/image/data`, its `CameraInfo` on
//! `…/<S>/info/camera_info`, and its extrinsics on `…/<S>/tf/<r>`: a
//! `geometry_msgs/Transform` giving the stream's pose in reference stream
//! `r` (`p_r = R(q) p_S + t`). `Depth Units` (metres per depth count) is an
//! option of the depth sensor: `…/sensor_<n>/option/Depth Units/value`
//! (`std_msgs/Float32`), or a `diagnostic_msgs/KeyValue` on
//! `…/sensor_<n>/property` in older files.
//!
//! Registration does what `rs2::align` does to depth: every depth pixel
//! with depth is back-projected with the depth camera's intrinsics,
//! moved into the colour camera by the extrinsics, and projected with the
//! colour camera's intrinsics onto the nearest colour pixel; where
//! several land on one pixel the nearest depth wins, and colour pixels
//! that nothing lands on have no depth.

use super::{msg, Bag, Serialization};
use crate::frame::DepthMap;
use psg4d_geometry::{Intrinsics, Mat4};

/// Whether `bag` has RealSense's topic layout.
pub fn is_realsense(bag: &dyn Bag) -> bool {
    bag.connections()
        .iter()
        .any(|c| c.topic.starts_with("/device_0/sensor_"))
}

/// `/device_0/sensor_<n>/<S>` of a stream's `…/image/data` topic.
pub fn stream_prefix(topic: &str) -> Option<&str> {
    let p = topic.strip_suffix("/image/data")?;
    p.starts_with("/device_0/sensor_").then_some(p)
}

/// `/device_0/sensor_<n>` of a stream prefix.
fn sensor_of(prefix: &str) -> &str {
    prefix.rsplit_once('/').map_or(prefix, |(s, _)| s)
}

fn first_message(bag: &dyn Bag, topic: &str) -> Option<(usize, Vec<u8>)> {
    let conn = bag.connections().iter().position(|c| c.topic == topic)?;
    let m = bag.messages().iter().find(|m| m.conn == conn)?;
    bag.read(m).ok().map(|b| (conn, b))
}

fn ser(bag: &dyn Bag, conn: usize) -> Serialization {
    bag.connections()[conn]
        .serialization
        .unwrap_or(Serialization::Ros1)
}

/// The depth sensor's recorded `Depth Units` and the topic they came
/// from; `Err` when the topic is there but unreadable.
pub fn depth_units(bag: &dyn Bag, depth_topic: &str) -> Result<Option<(f64, String)>, String> {
    let Some(prefix) = stream_prefix(depth_topic) else {
        return Ok(None);
    };
    let sensor = sensor_of(prefix);
    let option = format!("{sensor}/option/Depth Units/value");
    if let Some((conn, b)) = first_message(bag, &option) {
        let mut d = msg::De::new(&b, ser(bag, conn)).map_err(|e| format!("{option}: {e}"))?;
        let v = d.f32("data").map_err(|e| format!("{option}: {e}"))? as f64;
        return check_unit(v, &option).map(|v| Some((v, option)));
    }
    let property = format!("{sensor}/property");
    let Some(conn) = bag.connections().iter().position(|c| c.topic == property) else {
        return Ok(None);
    };
    for m in bag.messages().iter().filter(|m| m.conn == conn) {
        let b = bag.read(m).map_err(|e| e.to_string())?;
        let mut d = msg::De::new(&b, ser(bag, conn)).map_err(|e| format!("{property}: {e}"))?;
        let key = d.string("key").map_err(|e| format!("{property}: {e}"))?;
        if key != "Depth Units" {
            continue;
        }
        let value = d.string("value").map_err(|e| format!("{property}: {e}"))?;
        let v: f64 = value
            .trim()
            .parse()
            .map_err(|_| format!("{property}: Depth Units {value:?}: expected metres per count"))?;
        return check_unit(v, &property).map(|v| Some((v, property)));
    }
    Ok(None)
}

fn check_unit(v: f64, topic: &str) -> Result<f64, String> {
    if v.is_finite() && v > 0.0 && v < 1.0 {
        Ok(v)
    } else {
        Err(format!(
            "{topic}: Depth Units {v}: expected metres per count in (0, 1)"
        ))
    }
}

/// A stream's extrinsics: `(reference, pose in the reference)`.
pub fn extrinsics(bag: &dyn Bag, prefix: &str) -> Result<Vec<(String, Mat4)>, String> {
    let head = format!("{prefix}/tf/");
    let mut out = Vec::new();
    for (conn, c) in bag.connections().iter().enumerate() {
        let Some(r) = c.topic.strip_prefix(&head) else {
            continue;
        };
        let Some(m) = bag.messages().iter().find(|m| m.conn == conn) else {
            continue;
        };
        let b = bag.read(m).map_err(|e| e.to_string())?;
        let mut d = msg::De::new(&b, ser(bag, conn)).map_err(|e| format!("{}: {e}", c.topic))?;
        let t = d
            .f64_array::<3>("translation")
            .map_err(|e| format!("{}: {e}", c.topic))?;
        let q = d
            .f64_array::<4>("rotation")
            .map_err(|e| format!("{}: {e}", c.topic))?;
        let n = (q.iter().map(|x| x * x).sum::<f64>()).sqrt();
        if !(n > 0.5 && n < 1.5) {
            return Err(format!(
                "{}: rotation {q:?} is not a unit quaternion",
                c.topic
            ));
        }
        out.push((r.to_string(), super::tf::matrix(t, q.map(|x| x / n))));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

/// Depth camera → colour camera, from both streams' extrinsics to a
/// common reference.
pub fn depth_to_colour(
    bag: &dyn Bag,
    depth_prefix: &str,
    colour_prefix: &str,
) -> Result<Mat4, String> {
    let d = extrinsics(bag, depth_prefix)?;
    let c = extrinsics(bag, colour_prefix)?;
    for (r, td) in &d {
        if let Some((_, tc)) = c.iter().find(|x| &x.0 == r) {
            let inv = psg4d_geometry::invert(tc)
                .ok_or_else(|| format!("{colour_prefix}/tf/{r}: not invertible"))?;
            return Ok(psg4d_geometry::mat_mul(&inv, td));
        }
    }
    Err(format!(
        "no extrinsics of the depth and colour streams to a common reference ({depth_prefix}/tf/*: {}; {colour_prefix}/tf/*: {})",
        if d.is_empty() { "none".to_string() } else { d.iter().map(|x| x.0.clone()).collect::<Vec<_>>().join(", ") },
        if c.is_empty() { "none".to_string() } else { c.iter().map(|x| x.0.clone()).collect::<Vec<_>>().join(", ") },
    ))
}

/// Everything registration needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Registration {
    pub depth: Intrinsics,
    pub colour: Intrinsics,
    pub depth_to_colour: Mat4,
}

impl Registration {
    /// `d` (in the depth camera) as seen by the colour camera.
    pub fn apply(&self, d: &DepthMap) -> Result<DepthMap, String> {
        if (d.width, d.height) != (self.depth.width, self.depth.height) {
            return Err(format!(
                "a {}x{} depth image where the depth camera info says {}x{}",
                d.width, d.height, self.depth.width, self.depth.height
            ));
        }
        let (w, h) = (self.colour.width, self.colour.height);
        let mut out = vec![0f32; w as usize * h as usize];
        let m = &self.depth_to_colour;
        for v in 0..d.height {
            for u in 0..d.width {
                let z = d.metres[(v * d.width + u) as usize];
                if !(z.is_finite() && z > 0.0) {
                    continue;
                }
                let p = self.depth.back_project(u as f64, v as f64, z as f64);
                let q =
                    [0, 1, 2].map(|i| m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3]);
                if q[2] <= 0.0 {
                    continue;
                }
                let [x, y] = self.colour.project(q);
                let (x, y) = ((x + 0.5).floor(), (y + 0.5).floor());
                if !(x >= 0.0 && y >= 0.0 && x < w as f64 && y < h as f64) {
                    continue;
                }
                let i = y as usize * w as usize + x as usize;
                let z = q[2] as f32;
                if out[i] == 0.0 || z < out[i] {
                    out[i] = z;
                }
            }
        }
        Ok(DepthMap {
            width: w,
            height: h,
            metres: out,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k(f: f64, w: u32, h: u32) -> Intrinsics {
        Intrinsics {
            fx: f,
            fy: f,
            cx: (w as f64 - 1.0) / 2.0,
            cy: (h as f64 - 1.0) / 2.0,
            width: w,
            height: h,
        }
    }

    #[test]
    fn identical_cameras_register_to_themselves() {
        let d = DepthMap {
            width: 4,
            height: 3,
            metres: vec![
                1.0,
                0.0,
                2.0,
                3.0,
                1.5,
                f32::NAN,
                2.5,
                0.5,
                1.0,
                1.0,
                4.0,
                0.25,
            ],
        };
        let r = Registration {
            depth: k(3.0, 4, 3),
            colour: k(3.0, 4, 3),
            depth_to_colour: psg4d_geometry::IDENTITY,
        };
        let got = r.apply(&d).unwrap();
        let mut want = d.metres.clone();
        want[5] = 0.0;
        assert_eq!(got.metres, want);
    }

    #[test]
    fn a_shift_moves_depth_and_the_nearest_wins() {
        // Two depth pixels, one at 1 m and one at 2 m, that land on the
        // same colour pixel after a sideways shift of the camera.
        let kd = k(2.0, 5, 1);
        let mut m = psg4d_geometry::IDENTITY;
        m[0][3] = 0.5; // colour camera 0.5 m to the left: x_c = x_d + 0.5
        let mut d = DepthMap {
            width: 5,
            height: 1,
            metres: vec![0.0; 5],
        };
        // u = 1 at 1 m: x_d = (1 - 2) / 2 = -0.5 -> x_c = 0 -> u_c = 2.
        d.metres[1] = 1.0;
        // u = 1.5 would be needed at 2 m; u = 2 at 2 m: x_d = 0 -> x_c =
        // 0.5 -> u_c = 2 + 2 * 0.5 / 2 = 2.5 -> rounds to 3.
        d.metres[2] = 2.0;
        // u = 0 at 2 m: x_d = -2 -> x_c = -1.5 -> u_c = 2 - 1.5 = 0.5 -> 1.
        d.metres[0] = 2.0;
        let r = Registration {
            depth: kd,
            colour: kd,
            depth_to_colour: m,
        };
        let got = r.apply(&d).unwrap();
        assert_eq!(got.metres, vec![0.0, 2.0, 1.0, 2.0, 0.0]);
        // u = 3 at 4 m also lands on pixel 3, behind u = 2's 2 m: the
        // nearer stays.
        d.metres[3] = 4.0; // x_d = 2 -> x_c = 2.5 -> u_c = 3.25 -> 3
        d.metres[4] = 1.0; // x_d = 1 -> x_c = 1.5 -> u_c = 5 -> outside
        let got = r.apply(&d).unwrap();
        assert_eq!(got.metres, vec![0.0, 2.0, 1.0, 2.0, 0.0]);
        let e = r
            .apply(&DepthMap {
                width: 4,
                height: 1,
                metres: vec![1.0; 4],
            })
            .unwrap_err();
        assert_eq!(e, "a 4x1 depth image where the depth camera info says 5x1");
    }
}
