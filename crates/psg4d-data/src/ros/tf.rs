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
                tree.edges
                    .entry(key)
                    .or_default()
                    .push((stamp_ns, matrix(t, q)));
            }
        }
        for v in tree.edges.values_mut() {
            v.sort_by_key(|x| x.0);
        }
        Ok(tree)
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

    /// The pose of `camera` in `world` at `stamp` (`p_world = M p_camera`).
    pub fn pose(&self, world: &str, camera: &str, stamp: i64) -> std::result::Result<Mat4, String> {
        let (world, camera) = (
            world.trim_start_matches('/'),
            camera.trim_start_matches('/'),
        );
        // Breadth-first from the world frame over edges either way.
        let mut prev: BTreeMap<&str, (&str, bool)> = BTreeMap::new();
        let mut queue = VecDeque::from([world]);
        let mut seen = BTreeSet::from([world]);
        while let Some(f) = queue.pop_front() {
            if f == camera {
                break;
            }
            for (p, c) in self.edges.keys() {
                let next = if p == f {
                    Some((c.as_str(), true))
                } else if c == f {
                    Some((p.as_str(), false))
                } else {
                    None
                };
                if let Some((n, down)) = next {
                    if seen.insert(n) {
                        prev.insert(n, (f, down));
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
        // Walk back from the camera, composing world ← … ← camera.
        let mut m = psg4d_geometry::IDENTITY;
        let mut f = camera;
        while f != world {
            let (p, down) = prev[f];
            let step = if down {
                Self::at(&self.edges[&(p.to_string(), f.to_string())], stamp)
            } else {
                inverse(&Self::at(
                    &self.edges[&(f.to_string(), p.to_string())],
                    stamp,
                ))
            };
            m = psg4d_geometry::mat_mul(&step, &m);
            f = p;
        }
        Ok(m)
    }
}
