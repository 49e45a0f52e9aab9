//! Camera poses from a recording's `/tf` and `/tf_static`: the transform
//! tree's edges, each with its stamped values (a static edge has one), and
//! the pose of a camera frame in a world frame at a stamp, composed along
//! the tree's path between them, each edge at its value nearest in time.

use super::msg::{self, Transform};
use super::{Bag, Serialization};
use crate::error::{DataError, Result};
use psg4d_geometry::Mat4;
use std::collections::{BTreeMap, BTreeSet, VecDeque};

/// The 4×4 pose of a translation and a unit quaternion (normalised here).
pub fn matrix(t: [f64; 3], q: [f64; 4]) -> Mat4 {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let [x, y, z, w] = if n > 0.0 {
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    } else {
        [0.0, 0.0, 0.0, 1.0]
    };
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
            t[0],
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
            t[1],
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
            t[2],
        ],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// The unit quaternion `x, y, z, w` (with `w >= 0`) of a pose's rotation,
/// the inverse of [`matrix`] (Shepperd's method: from the largest of the
/// four squared components, so no division by a small number).
pub fn quaternion(m: &Mat4) -> [f64; 4] {
    let (r00, r11, r22) = (m[0][0], m[1][1], m[2][2]);
    let trace = r00 + r11 + r22;
    let q = if trace >= r00.max(r11).max(r22) {
        let w = (1.0 + trace).max(0.0).sqrt() / 2.0;
        [
            (m[2][1] - m[1][2]) / (4.0 * w),
            (m[0][2] - m[2][0]) / (4.0 * w),
            (m[1][0] - m[0][1]) / (4.0 * w),
            w,
        ]
    } else if r00 >= r11 && r00 >= r22 {
        let x = (1.0 + r00 - r11 - r22).max(0.0).sqrt() / 2.0;
        [
            x,
            (m[0][1] + m[1][0]) / (4.0 * x),
            (m[0][2] + m[2][0]) / (4.0 * x),
            (m[2][1] - m[1][2]) / (4.0 * x),
        ]
    } else if r11 >= r22 {
        let y = (1.0 + r11 - r00 - r22).max(0.0).sqrt() / 2.0;
        [
            (m[0][1] + m[1][0]) / (4.0 * y),
            y,
            (m[1][2] + m[2][1]) / (4.0 * y),
            (m[0][2] - m[2][0]) / (4.0 * y),
        ]
    } else {
        let z = (1.0 + r22 - r00 - r11).max(0.0).sqrt() / 2.0;
        [
            (m[0][2] + m[2][0]) / (4.0 * z),
            (m[1][2] + m[2][1]) / (4.0 * z),
            z,
            (m[1][0] - m[0][1]) / (4.0 * z),
        ]
    };
    if q[3] < 0.0 {
        q.map(|v| -v)
    } else {
        q
    }
}

/// The inverse of a rigid pose (the rotation transposed: exact, where
/// `psg4d_geometry::invert`'s elimination would round).
fn inverse(m: &Mat4) -> Mat4 {
    let mut r = [[0.0; 4]; 4];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = m[j][i];
        }
    }
    for row in r.iter_mut().take(3) {
        row[3] = -(0..3).map(|k| row[k] * m[k][3]).sum::<f64>();
    }
    r[3][3] = 1.0;
    r
}

/// The transform tree of a recording.
#[derive(Debug, Default)]
pub struct Tree {
    /// `(parent, child)` → values in stamp order.
    edges: BTreeMap<(String, String), Vec<(i64, Mat4)>>,
    /// Edges from `/tf_static` (live; a recording's are not told apart).
    statics: BTreeSet<(String, String)>,
}

impl Tree {
    /// Every `TFMessage` on `/tf` and `/tf_static` (any namespace ending so).
    pub fn of(bag: &dyn Bag) -> Result<Self> {
        let mut tree = Tree::default();
        for m in bag.messages() {
            let c = &bag.connections()[m.conn];
            let tf_topic = c.topic.ends_with("/tf") || c.topic.ends_with("/tf_static");
            if c.msgtype != msg::TF_MESSAGE || !tf_topic {
                continue;
            }
            let s = c.serialization.unwrap_or(Serialization::Cdr);
            let bytes = bag.read(m)?;
            let list = msg::tf_message(&bytes, s).map_err(|e| {
                DataError::invalid(
                    bag.path(),
                    format!("topic {}, message at {} ns: {e}", c.topic, m.log_time),
                )
            })?;
            tree.insert(list);
        }
        Ok(tree)
    }

    /// Adds transforms (a `TFMessage`'s list), each edge's values kept in
    /// stamp order.
    pub fn insert(&mut self, list: Vec<Transform>) {
        for Transform {
            stamp_ns,
            parent,
            child,
            t,
            q,
        } in list
        {
            let key = (
                parent.trim_start_matches('/').to_string(),
                child.trim_start_matches('/').to_string(),
            );
            let v = self.edges.entry(key).or_default();
            let at = v.partition_point(|x| x.0 <= stamp_ns);
            v.insert(at, (stamp_ns, matrix(t, q)));
        }
    }

    /// Forgets each edge's values more than `keep_ns` older than its
    /// newest (its newest is always kept, so a static edge stays): a live
    /// tree's memory stays bounded however long it runs.
    pub fn prune(&mut self, keep_ns: i64) {
        for v in self.edges.values_mut() {
            if let Some(&(newest, _)) = v.last() {
                let cut = v.partition_point(|x| x.0 < newest.saturating_sub(keep_ns));
                v.drain(..cut);
            }
        }
    }

    /// Values held, over all edges.
    pub fn len(&self) -> usize {
        self.edges.values().map(Vec::len).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.edges.is_empty()
    }

    pub fn frames(&self) -> BTreeSet<&str> {
        self.edges
            .keys()
            .flat_map(|(a, b)| [a.as_str(), b.as_str()])
            .collect()
    }

    fn at(values: &[(i64, Mat4)], stamp: i64) -> Mat4 {
        let k = values.partition_point(|v| v.0 < stamp);
        let best = [k.checked_sub(1), Some(k)]
            .into_iter()
            .flatten()
            .filter(|&j| j < values.len())
            .min_by_key(|&j| (values[j].0 - stamp).abs())
            .unwrap_or(0);
        values[best].1
    }

    /// The edges between `world` and `camera` (a leading `/` ignored),
    /// each as its key and whether it is walked parent to child, in order
    /// from the camera.
    #[allow(clippy::type_complexity)]
    fn path(
        &self,
        world: &str,
        camera: &str,
    ) -> std::result::Result<Vec<(&(String, String), bool)>, String> {
        let (world, camera) = (
            world.trim_start_matches('/'),
            camera.trim_start_matches('/'),
        );
        // Breadth-first from the world frame over edges either way.
        let mut prev: BTreeMap<&str, (&(String, String), bool)> = BTreeMap::new();
        let mut queue = VecDeque::from([world]);
        let mut seen = BTreeSet::from([world]);
        while let Some(f) = queue.pop_front() {
            if f == camera {
                break;
            }
            for key in self.edges.keys() {
                let (p, c) = key;
                let next = if p == f {
                    Some((c.as_str(), true))
                } else if c == f {
                    Some((p.as_str(), false))
                } else {
                    None
                };
                if let Some((n, down)) = next {
                    if seen.insert(n) {
                        prev.insert(n, (key, down));
                        queue.push_back(n);
                    }
                }
            }
        }
        if world != camera && !prev.contains_key(camera) {
            return Err(format!(
                "no path from {world:?} to {camera:?} in /tf and /tf_static; the frames there are: {}",
                self.frames().into_iter().collect::<Vec<_>>().join(", ")
            ));
        }
        let mut out = Vec::new();
        let mut f = camera;
        while f != world {
            let (key, down) = prev[f];
            out.push((key, down));
            f = if down { &key.0 } else { &key.1 };
        }
        Ok(out)
    }

    /// The pose of `camera` in `world` at `stamp` (`p_world = M p_camera`),
    /// each edge at its value nearest in time.
    pub fn pose(&self, world: &str, camera: &str, stamp: i64) -> std::result::Result<Mat4, String> {
        // Composed from the camera end, world <- ... <- camera.
        let mut m = psg4d_geometry::IDENTITY;
        for (key, down) in self.path(world, camera)? {
            let v = Self::at(&self.edges[key], stamp);
            let step = if down { v } else { inverse(&v) };
            m = psg4d_geometry::mat_mul(&step, &m);
        }
        Ok(m)
    }

    /// Marks an edge as static (`/tf_static`): it holds at every stamp.
    pub fn set_static(&mut self, parent: &str, child: &str) {
        self.statics.insert((
            parent.trim_start_matches('/').to_string(),
            child.trim_start_matches('/').to_string(),
        ));
    }

    /// Whether every edge between `world` and `camera` is static or has a
    /// value at or after `stamp`: a live lookup waits for that, as tf2
    /// does, rather than take an older value.
    pub fn covers(
        &self,
        world: &str,
        camera: &str,
        stamp: i64,
    ) -> std::result::Result<bool, String> {
        Ok(self.path(world, camera)?.into_iter().all(|(key, _)| {
            self.statics.contains(key) || self.edges[key].last().is_some_and(|v| v.0 >= stamp)
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tf(stamp_ns: i64, parent: &str, child: &str, x: f64) -> Transform {
        Transform {
            stamp_ns,
            parent: parent.into(),
            child: child.into(),
            t: [x, 0.0, 0.0],
            q: [0.0, 0.0, 0.0, 1.0],
        }
    }

    #[test]
    fn quaternions_round_trip_through_matrices() {
        let h = 0.5f64.sqrt();
        // Identity, 180° about x, y and z (each branch of the method),
        // 90° about z, and a general rotation.
        let cases = [
            [0.0, 0.0, 0.0, 1.0],
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, h, h],
            [0.1, -0.7, 0.3, 0.6],
        ];
        for q in cases {
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            let want = q.map(|v| v / n);
            let got = quaternion(&matrix([1.0, 2.0, 3.0], q));
            for k in 0..4 {
                assert!((got[k] - want[k]).abs() < 1e-12, "{q:?}: {got:?}");
            }
        }
        // Exact where the matrix is: 180° about z.
        assert_eq!(
            quaternion(&matrix([0.0; 3], [0.0, 0.0, 1.0, 0.0])),
            [0.0, 0.0, 1.0, 0.0]
        );
    }

    #[test]
    fn a_live_tree_takes_values_out_of_order_and_forgets_old_ones() {
        let mut tree = Tree::default();
        tree.insert(vec![tf(0, "/world", "base", 1.0)]);
        tree.insert(vec![
            tf(300, "base", "camera", 3.0),
            tf(100, "base", "camera", 1.0),
        ]);
        tree.insert(vec![tf(200, "base", "camera", 2.0)]);
        assert_eq!(tree.len(), 4);
        // Nearest in time along world -> base -> camera.
        let x = |stamp| tree.pose("world", "camera", stamp).unwrap()[0][3];
        assert_eq!([x(90), x(160), x(240), x(1000)], [2.0, 3.0, 3.0, 4.0]);
        tree.prune(150);
        // camera keeps 200 and 300 (within 150 of 300); the static edge
        // keeps its one value.
        assert_eq!(tree.len(), 3);
        let x = |stamp| tree.pose("world", "camera", stamp).unwrap()[0][3];
        assert_eq!(x(0), 3.0);
        assert_eq!(
            tree.pose("world", "lidar", 0).unwrap_err(),
            r#"no path from "world" to "lidar" in /tf and /tf_static; the frames there are: base, camera, world"#
        );
    }
}
