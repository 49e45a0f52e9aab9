//! UniTrack-style association of per-frame segments into tracks, with no
//! separate appearance model: the segments' query embeddings are the
//! appearance, and a 3D motion model from depth says where a track should
//! be.
//!
//! Each frame, in three passes:
//!
//! 1. **Live tracks** (seen within `max_age` frames) are matched one-to-one
//!    to segments (Hungarian) by a cost mixing the embedding distance,
//!    `(1 − cos) / 2`, against the track's running-average embedding, and a
//!    location term `1 − max(IoU, proximity)`: IoU with the track's last
//!    mask, or, when both have a 3D centroid, how close the segment lies to
//!    the track's predicted position (`1 − d / r`, see below). Pairs above
//!    the gate cost are not matched. Proximity only ever lowers the cost, so
//!    an object that moves more than its own size between frames (a falling
//!    bottle) keeps its track.
//! 2. **Lost tracks** (unseen for more than `max_age` frames, at most
//!    `reid_window` seconds) are re-identified: a segment left over from
//!    pass 1 takes a lost track's id when its category is the track's voted
//!    category, its embedding's cosine with the track's is at least
//!    `reid_cos`, and, when both have centroids, it lies within the 3D gate
//!    of the predicted position. Among several candidates the closest
//!    embeddings win (Hungarian). So an object dropped, hidden for a moment
//!    or briefly out of view comes back with its id.
//! 3. Segments still unmatched that score at least `start_score` start
//!    tracks. Lost tracks older than the re-identification window end.
//!
//! **Motion model.** A track's position is its last 3D centroid in world
//! coordinates (the camera-frame centroid moved by the frame's
//! camera-to-world pose, [`Tracker::step_posed`]; with [`Tracker::step`]
//! the camera frame is the world), with a constant velocity: an average of
//! the observed displacements per frame (each new one weighted 1/2),
//! capped at `max_speed`. The prediction `τ` frames after the last
//! observation is `position + τ · velocity`, and the 3D gate around it has
//! radius `r = gate_radius + max_speed · τ / fps`: the object may have
//! changed speed by at most `max_speed` (m/s) since it was last seen
//! (`max_speed` 0 turns the motion model off). A track's category is the
//! score-weighted vote of its segments.

use psg4d_core::assign::hungarian;
use psg4d_core::{Entity, Mask, MaskTube, Modality, Rle, SceneGraph4D, Vocabulary};
use psg4d_geometry::Mat4;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One segment of one frame, as stage 1 gives it.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    pub mask: Rle,
    pub category: String,
    pub score: f32,
    pub embedding: Vec<f32>,
    /// Camera-frame 3D centroid from depth, when depth gave one.
    pub centroid: Option<[f64; 3]>,
}

/// Tracker settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackerConfig {
    /// Weight of the embedding distance (the location term gets `1 − w`).
    pub embed_weight: f32,
    /// Largest cost a match may have.
    pub gate: f32,
    /// Lowest score that starts a track.
    pub start_score: f32,
    /// Frames a track may go unseen before it is lost.
    pub max_age: u32,
    /// Running-average momentum of the track embedding.
    pub momentum: f32,
    /// Seconds a lost track can still be re-identified (0: never; lost
    /// tracks end at once, as before re-identification existed).
    #[serde(default = "default_reid_window")]
    pub reid_window: f32,
    /// Lowest embedding cosine that re-identifies a lost track.
    #[serde(default = "default_reid_cos")]
    pub reid_cos: f32,
    /// Radius of the 3D gate right after a track was seen (metres).
    #[serde(default = "default_gate_radius")]
    pub gate_radius: f32,
    /// Largest speed, and largest change of speed, the motion model allows
    /// (m/s): the 3D gate grows by this much per second unseen. 0 turns the
    /// motion model off (no proximity term, no 3D gate).
    #[serde(default = "default_max_speed")]
    pub max_speed: f32,
}

fn default_reid_window() -> f32 {
    2.0
}
fn default_reid_cos() -> f32 {
    0.6
}
fn default_gate_radius() -> f32 {
    0.3
}
fn default_max_speed() -> f32 {
    20.0
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            embed_weight: 0.5,
            gate: 0.6,
            start_score: 0.5,
            max_age: 5,
            momentum: 0.8,
            reid_window: default_reid_window(),
            reid_cos: default_reid_cos(),
            gate_radius: default_gate_radius(),
            max_speed: default_max_speed(),
        }
    }
}

/// A track's 3D motion state, world coordinates, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Motion {
    position: [f64; 3],
    /// Metres per frame.
    velocity: [f64; 3],
    /// The frame of the last observation.
    frame: u32,
}

#[derive(Debug, Clone)]
struct Track {
    id: u32,
    last_mask: Rle,
    last_frame: u32,
    embedding: Vec<f32>,
    votes: BTreeMap<String, f32>,
    /// Sum and count of the segment scores over the track's whole life (a
    /// running mean: a list of every frame's score would grow for as long
    /// as a track lives, which on a stream is unbounded for the floor).
    score_sum: f32,
    score_n: u32,
    tube: MaskTube,
    centroids: Vec<Option<[f64; 3]>>,
    features: Vec<(u32, Vec<f32>)>,
    motion: Option<Motion>,
}

impl Track {
    /// The category with the most score.
    fn category(&self) -> Option<&str> {
        self.votes
            .iter()
            .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(a.0)))
            .map(|(c, _)| c.as_str())
    }
}

/// A finished track: the entity (tube, voted category, mean score) and its
/// feature tube (`T × d`, zero where absent, with a presence mask).
#[derive(Debug, Clone, PartialEq)]
pub struct TrackOut {
    pub entity: Entity,
    pub features: Vec<f32>,
    pub present: Vec<bool>,
    pub dim: usize,
}

/// The tracker's state over a video.
pub struct Tracker {
    cfg: TrackerConfig,
    fps: f64,
    live: Vec<Track>,
    /// Tracks unseen for more than `max_age` frames that may still be
    /// re-identified.
    lost: Vec<Track>,
    ended: Vec<Track>,
    next_id: u32,
    last_t: Option<u32>,
}

fn normalize(v: &[f32]) -> Vec<f32> {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if n == 0.0 {
        v.to_vec()
    } else {
        v.iter().map(|x| x / n).collect()
    }
}

fn cosine(a: &[f32], b: &[f32]) -> f32 {
    let (mut d, mut na, mut nb) = (0.0f32, 0.0f32, 0.0f32);
    for (x, y) in a.iter().zip(b) {
        d += x * y;
        na += x * x;
        nb += y * y;
    }
    if na == 0.0 || nb == 0.0 {
        0.0
    } else {
        d / (na.sqrt() * nb.sqrt())
    }
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// `pose · p` for a camera-to-world pose (row-major, last row `0 0 0 1`).
fn to_world(pose: &Mat4, p: [f64; 3]) -> [f64; 3] {
    let r = |i: usize| pose[i][0] * p[0] + pose[i][1] * p[1] + pose[i][2] * p[2] + pose[i][3];
    [r(0), r(1), r(2)]
}

/// Hungarian assignment over `rows × cols` costs (`None`: not allowed);
/// returns `(row, col)` pairs of allowed matches.
fn assign(costs: &[Vec<Option<f32>>], cols: usize) -> Vec<(usize, usize)> {
    let rows = costs.len();
    if rows == 0 || cols == 0 {
        return Vec::new();
    }
    const BIG: i64 = 1_000_000_000;
    let n = rows.max(cols);
    let mut cost = vec![vec![BIG; n]; n];
    for (i, row) in costs.iter().enumerate() {
        for (j, c) in row.iter().enumerate() {
            if let Some(c) = c {
                cost[i][j] = (*c as f64 * 1e6).round() as i64;
            }
        }
    }
    hungarian(&cost)
        .iter()
        .enumerate()
        .filter(|&(i, &j)| i < rows && j < cols && cost[i][j] < BIG)
        .map(|(i, &j)| (i, j))
        .collect()
}

impl Tracker {
    /// A tracker for a video at 15 frames per second (the simulator's and
    /// HOI4D's rate); [`Tracker::with_fps`] for another.
    pub fn new(cfg: TrackerConfig) -> Self {
        Tracker {
            cfg,
            fps: 15.0,
            live: Vec::new(),
            lost: Vec::new(),
            ended: Vec::new(),
            next_id: 1,
            last_t: None,
        }
    }

    /// The frame rate that turns the settings' seconds into frames (a
    /// rate that is missing, zero or not finite keeps 15).
    pub fn with_fps(mut self, fps: Option<f64>) -> Self {
        self.set_fps(fps);
        self
    }

    /// [`Tracker::with_fps`] on a tracker in place.
    pub fn set_fps(&mut self, fps: Option<f64>) {
        if let Some(f) = fps.filter(|f| f.is_finite() && *f > 0.0) {
            self.fps = f;
        }
    }

    /// Where `tr` should be at frame `t`, and the 3D gate's radius there
    /// (`None` without a position, or with the motion model off).
    fn predict(&self, tr: &Track, t: u32) -> Option<([f64; 3], f64)> {
        if self.cfg.max_speed <= 0.0 {
            return None;
        }
        let m = tr.motion?;
        let tau = (t - m.frame) as f64;
        let p = [0, 1, 2].map(|k| m.position[k] + tau * m.velocity[k]);
        let r = self.cfg.gate_radius as f64 + self.cfg.max_speed as f64 * tau / self.fps;
        Some((p, r))
    }

    /// The association cost of a live track and a segment (`None` when the
    /// masks have different sizes).
    fn cost(&self, tr: &Track, s: &Segment, world: Option<[f64; 3]>, t: u32) -> Option<f32> {
        let iou = tr.last_mask.iou(&s.mask).ok()? as f32;
        let near = match (self.predict(tr, t), world) {
            (Some((p, r)), Some(c)) => (1.0 - distance(p, c) / r).max(0.0) as f32,
            _ => 0.0,
        };
        let d_e = (1.0 - cosine(&tr.embedding, &s.embedding)) / 2.0;
        Some(self.cfg.embed_weight * d_e + (1.0 - self.cfg.embed_weight) * (1.0 - iou.max(near)))
    }

    /// The re-identification cost of a lost track and a segment (`None`:
    /// not allowed).
    fn reid_cost(&self, tr: &Track, s: &Segment, world: Option<[f64; 3]>, t: u32) -> Option<f32> {
        if tr.category() != Some(s.category.as_str()) {
            return None;
        }
        if tr.last_mask.size() != s.mask.size() {
            return None;
        }
        let cos = cosine(&tr.embedding, &s.embedding);
        if cos < self.cfg.reid_cos {
            return None;
        }
        if let (Some((p, r)), Some(c)) = (self.predict(tr, t), world) {
            if distance(p, c) > r {
                return None;
            }
        }
        Some((1.0 - cos) / 2.0)
    }

    /// Adds frame `t` (frames must come in increasing order), the camera
    /// frame taken as the world.
    pub fn step(&mut self, t: u32, segments: Vec<Segment>) {
        self.step_posed(t, segments, None)
    }

    /// Adds frame `t` whose camera-to-world pose is `pose` (the motion
    /// model then predicts in world coordinates, so a moving camera does
    /// not move the objects).
    pub fn step_posed(&mut self, t: u32, segments: Vec<Segment>, pose: Option<&Mat4>) {
        assert!(self.last_t.is_none_or(|l| t > l), "frames must increase");
        self.last_t = Some(t);
        // Tracks unseen for too long are lost, lost ones past the window end.
        let max_age = self.cfg.max_age;
        let (keep, gone): (Vec<Track>, Vec<Track>) = self
            .live
            .drain(..)
            .partition(|tr| t - tr.last_frame <= max_age);
        self.live = keep;
        self.lost.extend(gone);
        let reid = (self.cfg.reid_window as f64 * self.fps).round() as u32;
        let (keep, gone): (Vec<Track>, Vec<Track>) = self
            .lost
            .drain(..)
            .partition(|tr| t - tr.last_frame <= reid);
        self.lost = keep;
        self.ended.extend(gone);
        let world: Vec<Option<[f64; 3]>> = segments
            .iter()
            .map(|s| s.centroid.map(|c| pose.map_or(c, |p| to_world(p, c))))
            .collect();
        let ns = segments.len();
        // 1. Live tracks.
        let costs: Vec<Vec<Option<f32>>> = self
            .live
            .iter()
            .map(|tr| {
                (0..ns)
                    .map(|j| {
                        self.cost(tr, &segments[j], world[j], t)
                            .filter(|&c| c <= self.cfg.gate)
                    })
                    .collect()
            })
            .collect();
        let mut to_live: Vec<Option<usize>> = vec![None; ns];
        for (i, j) in assign(&costs, ns) {
            to_live[j] = Some(i);
        }
        // 2. Lost tracks, for the segments left.
        let left: Vec<usize> = (0..ns).filter(|&j| to_live[j].is_none()).collect();
        let costs: Vec<Vec<Option<f32>>> = self
            .lost
            .iter()
            .map(|tr| {
                left.iter()
                    .map(|&j| self.reid_cost(tr, &segments[j], world[j], t))
                    .collect()
            })
            .collect();
        let mut to_lost: Vec<Option<usize>> = vec![None; ns];
        for (i, k) in assign(&costs, left.len()) {
            to_lost[left[k]] = Some(i);
        }
        // Revived tracks join the live ones (indices of the lost list first
        // mapped to their new places).
        let mut revived: Vec<(usize, usize)> = to_lost
            .iter()
            .enumerate()
            .filter_map(|(j, i)| i.map(|i| (i, j)))
            .collect();
        revived.sort_unstable_by_key(|r| std::cmp::Reverse(r.0));
        for (i, j) in revived {
            let tr = self.lost.remove(i);
            to_live[j] = Some(self.live.len());
            self.live.push(tr);
        }
        let m = self.cfg.momentum;
        for (j, (s, w)) in segments.into_iter().zip(world).enumerate() {
            match to_live[j] {
                Some(i) => {
                    let tr = &mut self.live[i];
                    let e = normalize(&s.embedding);
                    tr.embedding = normalize(
                        &tr.embedding
                            .iter()
                            .zip(&e)
                            .map(|(a, b)| m * a + (1.0 - m) * b)
                            .collect::<Vec<_>>(),
                    );
                    let cap = self.cfg.max_speed as f64 / self.fps;
                    Self::add(tr, t, s, w, cap);
                }
                None if s.score >= self.cfg.start_score => {
                    let mut tr = Track {
                        id: self.next_id,
                        last_mask: s.mask.clone(),
                        last_frame: t,
                        embedding: normalize(&s.embedding),
                        votes: BTreeMap::new(),
                        score_sum: 0.0,
                        score_n: 0,
                        tube: MaskTube::new(),
                        centroids: Vec::new(),
                        features: Vec::new(),
                        motion: None,
                    };
                    self.next_id += 1;
                    Self::add(&mut tr, t, s, w, 0.0);
                    self.live.push(tr);
                }
                None => {}
            }
        }
    }

    /// Adds segment `s` (world position `w`) to `tr` at frame `t`; `cap` is
    /// the largest speed, metres per frame.
    fn add(tr: &mut Track, t: u32, s: Segment, w: Option<[f64; 3]>, cap: f64) {
        *tr.votes.entry(s.category.clone()).or_default() += s.score;
        tr.score_sum += s.score;
        tr.score_n += 1;
        tr.last_frame = t;
        tr.tube
            .push(t, Mask::Pixels(s.mask.clone()))
            .expect("frames increase");
        tr.centroids.push(s.centroid);
        tr.last_mask = s.mask;
        tr.features.push((t, s.embedding));
        if let Some(w) = w {
            tr.motion = Some(match tr.motion {
                None => Motion {
                    position: w,
                    velocity: [0.0; 3],
                    frame: t,
                },
                Some(m) => {
                    let tau = (t - m.frame).max(1) as f64;
                    let mut v =
                        [0, 1, 2].map(|k| 0.5 * m.velocity[k] + 0.5 * (w[k] - m.position[k]) / tau);
                    let speed = distance(v, [0.0; 3]);
                    if speed > cap {
                        v = v.map(|x| x * cap / speed);
                    }
                    Motion {
                        position: w,
                        velocity: v,
                        frame: t,
                    }
                }
            });
        }
    }

    /// Every track, in no particular order.
    fn all(&self) -> impl Iterator<Item = &Track> {
        self.ended.iter().chain(&self.lost).chain(&self.live)
    }

    /// The tracks seen in frames `from..to`, restricted to those frames and
    /// renumbered so `from` is frame 0 (for a sliding window), with
    /// categories and scores as [`Tracker::finish`] gives them.
    pub fn snapshot(&self, from: u32, to: u32) -> Vec<TrackOut> {
        let mut part: Vec<Track> = self
            .all()
            .filter_map(|tr| {
                let keep: Vec<usize> = (0..tr.tube.len())
                    .filter(|&k| (from..to).contains(&tr.tube.frames()[k]))
                    .collect();
                if keep.is_empty() {
                    return None;
                }
                let frames: Vec<u32> = keep.iter().map(|&k| tr.tube.frames()[k] - from).collect();
                let masks: Vec<Mask> = keep.iter().map(|&k| tr.tube.masks()[k].clone()).collect();
                let mut t = tr.clone();
                t.tube = MaskTube::from_parts(frames, masks).expect("frames stay increasing");
                t.centroids = keep.iter().map(|&k| tr.centroids[k]).collect();
                t.features = tr
                    .features
                    .iter()
                    .filter(|f| (from..to).contains(&f.0))
                    .map(|f| (f.0 - from, f.1.clone()))
                    .collect();
                Some(t)
            })
            .collect();
        part.sort_by_key(|t| t.id);
        let snap = Tracker {
            cfg: self.cfg.clone(),
            fps: self.fps,
            live: Vec::new(),
            lost: Vec::new(),
            ended: part,
            next_id: self.next_id,
            last_t: None,
        };
        snap.finish(to - from)
    }

    /// Forgets everything before frame `before`: ended tracks last seen
    /// earlier are dropped, live and lost tracks keep only later tube
    /// frames (their running embedding, last mask, motion, votes and
    /// running mean score stay), so memory stays bounded however long a
    /// stream runs: after `prune(end)` at a window's end nothing per frame
    /// is held, and the per-track state left (a live or lost track's
    /// embedding, last mask, motion, at most one vote per category) does
    /// not depend on how long the track has lived; lost tracks end within
    /// the re-identification window.
    pub fn prune(&mut self, before: u32) {
        self.ended.retain(|t| t.last_frame >= before);
        for tr in self
            .ended
            .iter_mut()
            .chain(self.lost.iter_mut())
            .chain(self.live.iter_mut())
        {
            let keep: Vec<usize> = (0..tr.tube.len())
                .filter(|&k| tr.tube.frames()[k] >= before)
                .collect();
            if keep.len() == tr.tube.len() {
                continue;
            }
            let frames: Vec<u32> = keep.iter().map(|&k| tr.tube.frames()[k]).collect();
            let masks: Vec<Mask> = keep.iter().map(|&k| tr.tube.masks()[k].clone()).collect();
            tr.tube = MaskTube::from_parts(frames, masks).expect("frames stay increasing");
            tr.centroids = keep.iter().map(|&k| tr.centroids[k]).collect();
            tr.features.retain(|f| f.0 >= before);
        }
    }

    /// The tracks that have a mask in frame `t` (held: `t` at or after the
    /// last [`Tracker::prune`]), by id: `(id, voted category, mean score,
    /// mask)`. What a live run publishes for each frame.
    pub fn at(&self, t: u32) -> Vec<(u32, String, f32, Rle)> {
        let mut v: Vec<(u32, String, f32, Rle)> = self
            .all()
            .filter_map(|tr| {
                let k = tr.tube.frames().binary_search(&t).ok()?;
                let Mask::Pixels(r) = &tr.tube.masks()[k] else {
                    return None;
                };
                Some((
                    tr.id,
                    tr.category().unwrap_or_default().to_string(),
                    tr.score_sum / tr.score_n.max(1) as f32,
                    r.clone(),
                ))
            })
            .collect();
        v.sort_by_key(|x| x.0);
        v
    }

    /// Tube frames held (a measure of the tracker's memory).
    pub fn held_frames(&self) -> usize {
        self.all().map(|t| t.tube.len()).sum()
    }

    /// Ends every track: entities sorted by id, feature tubes over
    /// `num_frames`.
    pub fn finish(mut self, num_frames: u32) -> Vec<TrackOut> {
        self.ended.append(&mut self.lost);
        self.ended.append(&mut self.live);
        self.ended.sort_by_key(|t| t.id);
        self.ended
            .into_iter()
            .map(|tr| {
                let category = tr.category().unwrap_or_default().to_string();
                let mut e = Entity::new(tr.id, category, tr.tube);
                if tr.centroids.iter().any(|c| c.is_some()) {
                    e.centroids = Some(tr.centroids);
                }
                e.score = Some((tr.score_sum / tr.score_n.max(1) as f32) as f64);
                let dim = tr.features.first().map_or(0, |f| f.1.len());
                let mut features = vec![0f32; num_frames as usize * dim];
                let mut present = vec![false; num_frames as usize];
                for (t, f) in &tr.features {
                    if (*t as usize) < present.len() && f.len() == dim {
                        present[*t as usize] = true;
                        features[*t as usize * dim..(*t as usize + 1) * dim].copy_from_slice(f);
                    }
                }
                TrackOut {
                    entity: e,
                    features,
                    present,
                    dim,
                }
            })
            .collect()
    }
}

/// The tracks as a native scene graph (entities only).
pub fn tracks_graph(
    video_id: &str,
    num_frames: u32,
    height: u32,
    width: u32,
    vocab: Vocabulary,
    tracks: &[TrackOut],
) -> SceneGraph4D {
    let mut g = SceneGraph4D::new(video_id, num_frames, height, width, Modality::Rgbd, vocab);
    g.entities = tracks.iter().map(|t| t.entity.clone()).collect();
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: u32 = 8;
    const W: u32 = 40;

    /// A 3×3 square at column `x`, row 2.
    fn square(x: u32) -> Rle {
        let bits: Vec<u8> = (0..H * W)
            .map(|i| {
                let (px, py) = (i % W, i / W);
                ((x..x + 3).contains(&px) && (2..5).contains(&py)) as u8
            })
            .collect();
        Rle::encode_row_major(H, W, &bits).unwrap()
    }

    fn seg(x: u32, cat: &str, score: f32, emb: [f32; 2]) -> Segment {
        Segment {
            mask: square(x),
            category: cat.into(),
            score,
            embedding: emb.to_vec(),
            centroid: None,
        }
    }

    #[test]
    fn embeddings_keep_identities_through_a_crossing() {
        // Two squares swap places; at the crossing frames they overlap and
        // IoU alone would swap the tracks.
        let mut tr = Tracker::new(TrackerConfig::default());
        let path_a = [5, 8, 11, 14, 17, 20, 23];
        let path_b = [23, 20, 17, 14, 11, 8, 5];
        for t in 0..7 {
            tr.step(
                t,
                vec![
                    seg(path_a[t as usize], "cup", 0.9, [1.0, 0.05]),
                    seg(path_b[t as usize], "bowl", 0.8, [0.05, 1.0]),
                ],
            );
        }
        let out = tr.finish(7);
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].entity.category, "cup");
        assert_eq!(out[1].entity.category, "bowl");
        for (o, path) in out.iter().zip([path_a, path_b]) {
            assert_eq!(o.entity.tube.frames(), &[0, 1, 2, 3, 4, 5, 6]);
            for (t, x) in path.iter().enumerate() {
                assert_eq!(o.entity.tube.get(t as u32), Some(&Mask::Pixels(square(*x))));
            }
            assert!(o.present.iter().all(|&p| p));
            assert_eq!(o.dim, 2);
        }
        assert_eq!(&out[0].features[0..2], &[1.0, 0.05]);
    }

    #[test]
    fn gaps_shorter_than_max_age_keep_the_track_and_longer_ones_end_it() {
        let cfg = TrackerConfig {
            max_age: 2,
            ..TrackerConfig::default()
        };
        let mut tr = Tracker::new(cfg.clone());
        for t in [0, 1, 3, 4] {
            tr.step(t, vec![seg(10, "cup", 0.9, [1.0, 0.0])]);
        }
        let out = tr.finish(5);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].entity.tube.frames(), &[0, 1, 3, 4]);
        assert_eq!(out[0].present, vec![true, true, false, true, true]);
        // Without re-identification a longer gap ends the track...
        let frames = |cfg: &TrackerConfig| {
            let mut tr = Tracker::new(cfg.clone());
            for t in [0, 1, 5, 6] {
                tr.step(t, vec![seg(10, "cup", 0.9, [1.0, 0.0])]);
            }
            tr.finish(7)
                .iter()
                .map(|o| (o.entity.id, o.entity.tube.frames().to_vec()))
                .collect::<Vec<_>>()
        };
        let off = TrackerConfig {
            reid_window: 0.0,
            ..cfg.clone()
        };
        assert_eq!(frames(&off), vec![(1, vec![0, 1]), (2, vec![5, 6])]);
        // ... with it, the same cup comes back as itself.
        assert_eq!(frames(&cfg), vec![(1, vec![0, 1, 5, 6])]);
    }

    #[test]
    fn categories_are_voted_by_score_and_weak_segments_start_nothing() {
        let mut tr = Tracker::new(TrackerConfig::default());
        tr.step(
            0,
            vec![
                seg(10, "cup", 0.9, [1.0, 0.0]),
                seg(30, "bowl", 0.3, [0.0, 1.0]),
            ],
        );
        tr.step(1, vec![seg(10, "mug", 0.2, [1.0, 0.0])]);
        tr.step(2, vec![seg(10, "mug", 0.2, [1.0, 0.0])]);
        tr.step(3, vec![seg(10, "cup", 0.6, [1.0, 0.0])]);
        let out = tr.finish(4);
        assert_eq!(out.len(), 1, "the 0.3 bowl starts no track");
        assert_eq!(out[0].entity.category, "cup");
        assert_eq!(
            out[0].entity.score,
            Some(((0.9f32 + 0.2 + 0.2 + 0.6) / 4.0) as f64)
        );
    }

    #[test]
    fn snapshots_cut_a_window_and_pruning_bounds_memory() {
        let mut tr = Tracker::new(TrackerConfig::default());
        for t in 0..10 {
            tr.step(t, vec![seg(10, "cup", 0.9, [1.0, 0.0])]);
        }
        let snap = tr.snapshot(4, 8);
        assert_eq!(snap.len(), 1);
        assert_eq!(snap[0].entity.id, 1);
        assert_eq!(snap[0].entity.tube.frames(), &[0, 1, 2, 3]);
        assert_eq!(snap[0].present, vec![true; 4]);
        assert_eq!(tr.held_frames(), 10);
        tr.prune(6);
        assert_eq!(tr.held_frames(), 4);
        // The track goes on with the same id after pruning.
        tr.step(10, vec![seg(10, "cup", 0.9, [1.0, 0.0])]);
        let out = tr.finish(11);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].entity.tube.frames(), &[6, 7, 8, 9, 10]);
    }

    #[test]
    fn at_gives_each_track_seen_in_a_frame_with_its_mask() {
        let mut tr = Tracker::new(TrackerConfig::default());
        tr.step(0, vec![seg(2, "cup", 0.9, [1.0, 0.0])]);
        tr.step(
            1,
            vec![
                seg(3, "cup", 0.7, [1.0, 0.0]),
                seg(30, "bottle", 0.8, [0.0, 1.0]),
            ],
        );
        tr.step(2, vec![seg(31, "bottle", 0.8, [0.0, 1.0])]);
        let at0: Vec<(u32, String)> = tr.at(0).into_iter().map(|x| (x.0, x.1)).collect();
        assert_eq!(at0, vec![(1, "cup".to_string())]);
        let at1 = tr.at(1);
        assert_eq!(
            at1.iter().map(|x| (x.0, x.1.as_str())).collect::<Vec<_>>(),
            vec![(1, "cup"), (2, "bottle")]
        );
        // The cup's running mean score over frames 0 and 1; its mask at 1.
        assert!((at1[0].2 - 0.8).abs() < 1e-6, "{}", at1[0].2);
        assert_eq!(at1[0].3, square(3));
        assert_eq!(at1[1].3, square(30));
        assert_eq!(tr.at(2).iter().map(|x| x.0).collect::<Vec<_>>(), vec![2]);
        assert!(tr.at(3).is_empty());
        tr.prune(2);
        assert!(tr.at(1).is_empty(), "pruned frames are gone");
    }

    /// Every per-frame entry the tracker holds: tube frames, centroids,
    /// feature rows, and tracks.
    fn held(tr: &Tracker) -> (usize, usize) {
        let all = || tr.all();
        let entries = all()
            .map(|t| t.tube.len() + t.centroids.len() + t.features.len())
            .sum();
        (entries, all().count())
    }

    #[test]
    fn a_long_stream_pruned_at_each_window_holds_exactly_one_window() {
        // A track that lives through 10 000 frames (the floor), and one that
        // comes back for 10 frames every 50 (a new track each time), with a
        // 100-frame window closed and pruned as the online pipeline does.
        let mut tr = Tracker::new(TrackerConfig::default());
        let (window, n) = (100u32, 10_000u32);
        for t in 0..n {
            let mut segs = vec![seg(5, "floor", 0.75, [1.0, 0.0])];
            if t % 50 < 10 {
                segs.push(seg(25, "cup", 0.9, [0.0, 1.0]));
            }
            tr.step(t, segs);
            if (t + 1) % window == 0 {
                // Just before the close: this window's frames and no more,
                // whatever came before (100 floor + 2 × 10 cup frames, each
                // with its centroid and feature row).
                assert_eq!(tr.held_frames(), 120, "frame {t}");
                assert_eq!(held(&tr).0, 3 * 120, "frame {t}");
                let snap = tr.snapshot(t + 1 - window, t + 1);
                assert_eq!(snap.len(), 3);
                // The floor's score is still the mean over its whole life.
                assert_eq!(snap[0].entity.score, Some(0.75));
                tr.prune(t + 1);
                // After it: nothing per frame, only the floor's live track.
                assert_eq!(held(&tr), (0, 1), "frame {t}");
            }
        }
        assert_eq!(tr.live[0].score_n, n);
        let out = tr.finish(n);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].entity.id, 1, "the floor kept its id all along");
    }

    #[test]
    fn a_far_different_segment_is_gated_out() {
        let mut tr = Tracker::new(TrackerConfig::default());
        tr.step(0, vec![seg(2, "cup", 0.9, [1.0, 0.0])]);
        // No overlap and an opposite embedding: cost 1.0 > gate.
        tr.step(1, vec![seg(30, "cup", 0.9, [-1.0, 0.0])]);
        assert_eq!(tr.finish(2).len(), 2);
    }

    /// A 4×4 block at `(x, y)` of a 32×32 frame, with a centroid.
    fn at(x: u32, y: u32, cat: &str, emb: [f32; 2], c: [f64; 3]) -> Segment {
        let bits: Vec<u8> = (0..32 * 32u32)
            .map(|i| ((x..x + 4).contains(&(i % 32)) && (y..y + 4).contains(&(i / 32))) as u8)
            .collect();
        Segment {
            mask: Rle::encode_row_major(32, 32, &bits).unwrap(),
            category: cat.into(),
            score: 0.9,
            embedding: emb.to_vec(),
            centroid: Some(c),
        }
    }

    /// `(id, first frame, last frame, tube length)` of each track.
    fn spans(out: &[TrackOut]) -> Vec<(u32, String, u32, u32, usize)> {
        out.iter()
            .map(|o| {
                let f = o.entity.tube.frames();
                (
                    o.entity.id,
                    o.entity.category.clone(),
                    f[0],
                    *f.last().unwrap(),
                    f.len(),
                )
            })
            .collect()
    }

    /// A person holds a bottle (frames 0–9, 1 m up), lets go; the bottle
    /// is missed while it falls (10–15) and lies on the floor from 16 on,
    /// 20 cm aside, looking somewhat different (cosine 0.8). From frame 20
    /// a second bottle stands 3 m away.
    fn fall(cfg: &TrackerConfig) -> Vec<(u32, String, u32, u32, usize)> {
        let mut tr = Tracker::new(cfg.clone());
        for t in 0..30 {
            let mut segs = vec![at(2, 2, "person", [0.0, 1.0], [-0.4, 0.5, 3.0])];
            if t < 10 {
                segs.push(at(8, 8, "bottle", [1.0, 0.0], [0.0, 0.0, 3.0]));
            } else if t >= 16 {
                segs.push(at(20, 24, "bottle", [0.8, 0.6], [0.2, 1.0, 3.0]));
            }
            if t >= 20 {
                segs.push(at(26, 2, "bottle", [0.8, 0.6], [3.0, 1.0, 3.0]));
            }
            tr.step(t, segs);
        }
        spans(&tr.finish(30))
    }

    #[test]
    fn a_dropped_bottle_keeps_its_id_through_the_fall() {
        assert_eq!(
            fall(&TrackerConfig::default()),
            vec![
                (1, "person".into(), 0, 29, 30),
                (2, "bottle".into(), 0, 29, 24),
                (3, "bottle".into(), 20, 29, 10),
            ]
        );
        // Without re-identification the bottle on the floor is a new track.
        let off = TrackerConfig {
            reid_window: 0.0,
            ..TrackerConfig::default()
        };
        assert_eq!(
            fall(&off),
            vec![
                (1, "person".into(), 0, 29, 30),
                (2, "bottle".into(), 0, 9, 10),
                (3, "bottle".into(), 16, 29, 14),
                (4, "bottle".into(), 20, 29, 10),
            ]
        );
    }

    #[test]
    fn a_walker_hidden_for_20_frames_comes_back_where_the_motion_model_says() {
        // Walking 1.2 m/s to the right (0.08 m a frame at 15 fps), hidden
        // behind something for frames 10–29; a person stands 1 m from
        // where the walker reappears, and a dog runs at the walker's
        // predicted place with the walker's look (another category: no).
        let mut tr = Tracker::new(TrackerConfig::default());
        for t in 0..45u32 {
            let x = -1.5 + 0.08 * t as f64;
            let mut segs = vec![at(28, 20, "person", [0.6, 0.8], [1.9, 0.0, 4.0])];
            if !(10..30).contains(&t) {
                segs.push(at(t.min(27), 4, "person", [1.0, 0.0], [x, 0.0, 4.0]));
            }
            if (28..32).contains(&t) {
                segs.push(at(14, 12, "dog", [1.0, 0.0], [x, 0.2, 4.0]));
            }
            tr.step(t, segs);
        }
        assert_eq!(
            spans(&tr.finish(45)),
            vec![
                (1, "person".into(), 0, 44, 45),
                (2, "person".into(), 0, 44, 25),
                (3, "dog".into(), 28, 31, 4),
            ]
        );
    }

    #[test]
    fn a_cup_that_leaves_the_view_returns_as_itself_within_the_window_only() {
        // Out of view for 25 frames (1.7 s), back near where it left; then
        // out for 45 frames (3 s), past the 2 s window: a new track.
        let mut tr = Tracker::new(TrackerConfig::default());
        let seen = |t: u32| t < 10 || (35..50).contains(&t) || t >= 95;
        for t in 0..100 {
            let segs = if seen(t) {
                vec![at(30, 10, "cup", [0.0, 1.0], [1.2, 0.0, 1.0])]
            } else {
                Vec::new()
            };
            tr.step(t, segs);
        }
        assert_eq!(
            spans(&tr.finish(100)),
            vec![(1, "cup".into(), 0, 49, 25), (2, "cup".into(), 95, 99, 5)]
        );
    }

    #[test]
    fn a_moving_camera_does_not_move_the_objects_with_a_pose() {
        // The camera slides 0.1 m a frame along x; a box stands still in
        // the world, hidden for frames 5–24. In camera coordinates it
        // reappears 2.1 m from where it was last seen: outside a slow gate
        // (0.5 m/s: 0.3 + 0.5 × 21 / 15 = 1.0 m) unless the pose is given.
        let cfg = TrackerConfig {
            max_speed: 0.5,
            ..TrackerConfig::default()
        };
        let run = |posed: bool| {
            let mut tr = Tracker::new(cfg.clone());
            for t in 0..30u32 {
                let cam_x = 0.1 * t as f64;
                let segs = if (5..25).contains(&t) {
                    Vec::new()
                } else {
                    vec![at(10, 10, "box", [1.0, 0.0], [2.0 - cam_x, 0.0, 3.0])]
                };
                let pose = [
                    [1.0, 0.0, 0.0, cam_x],
                    [0.0, 1.0, 0.0, 0.0],
                    [0.0, 0.0, 1.0, 0.0],
                    [0.0, 0.0, 0.0, 1.0],
                ];
                tr.step_posed(t, segs, posed.then_some(&pose));
            }
            spans(&tr.finish(30))
        };
        assert_eq!(run(true), vec![(1, "box".into(), 0, 29, 10)]);
        assert_eq!(
            run(false),
            vec![(1, "box".into(), 0, 4, 5), (2, "box".into(), 25, 29, 5)]
        );
    }
}
