//! UniTrack-style association of per-frame segments into tracks, with no
//! separate appearance model: the segments' query embeddings are the
//! appearance. Each frame, segments are matched one-to-one to live tracks
//! (Hungarian) by a cost mixing embedding distance, `(1 − cos) / 2`,
//! against the track's running-average embedding, and `1 − IoU` with the
//! track's last mask; pairs above the gate cost are not matched. Unmatched
//! segments scoring at least `start_score` start tracks; tracks unseen for
//! more than `max_age` frames end. A track's category is the score-weighted
//! vote of its segments.

use psg4d_core::assign::hungarian;
use psg4d_core::{Entity, Mask, MaskTube, Modality, Rle, SceneGraph4D, Vocabulary};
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
    /// Weight of the embedding distance (the IoU term gets `1 − w`).
    pub embed_weight: f32,
    /// Largest cost a match may have.
    pub gate: f32,
    /// Lowest score that starts a track.
    pub start_score: f32,
    /// Frames a track may go unseen before it ends.
    pub max_age: u32,
    /// Running-average momentum of the track embedding.
    pub momentum: f32,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            embed_weight: 0.5,
            gate: 0.6,
            start_score: 0.5,
            max_age: 5,
            momentum: 0.8,
        }
    }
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
    live: Vec<Track>,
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

impl Tracker {
    pub fn new(cfg: TrackerConfig) -> Self {
        Tracker {
            cfg,
            live: Vec::new(),
            ended: Vec::new(),
            next_id: 1,
            last_t: None,
        }
    }

    /// The association cost of a track and a segment (`None` when the
    /// masks have different sizes).
    fn cost(&self, tr: &Track, s: &Segment) -> Option<f32> {
        let iou = tr.last_mask.iou(&s.mask).ok()? as f32;
        let d_e = (1.0 - cosine(&tr.embedding, &s.embedding)) / 2.0;
        Some(self.cfg.embed_weight * d_e + (1.0 - self.cfg.embed_weight) * (1.0 - iou))
    }

    /// Adds frame `t` (frames must come in increasing order).
    pub fn step(&mut self, t: u32, segments: Vec<Segment>) {
        assert!(self.last_t.is_none_or(|l| t > l), "frames must increase");
        self.last_t = Some(t);
        // Tracks unseen for too long end before they can be matched.
        let max_age = self.cfg.max_age;
        let (keep, gone): (Vec<Track>, Vec<Track>) = self
            .live
            .drain(..)
            .partition(|tr| t - tr.last_frame <= max_age);
        self.live = keep;
        self.ended.extend(gone);
        let (nt, ns) = (self.live.len(), segments.len());
        let n = nt.max(ns);
        let mut matched_seg = vec![None; ns];
        if nt > 0 && ns > 0 {
            const BIG: i64 = 1_000_000_000;
            let mut cost = vec![vec![BIG; n]; n];
            for (i, tr) in self.live.iter().enumerate() {
                for (j, s) in segments.iter().enumerate() {
                    if let Some(c) = self.cost(tr, s) {
                        if c <= self.cfg.gate {
                            cost[i][j] = (c as f64 * 1e6).round() as i64;
                        }
                    }
                }
            }
            for (i, &j) in hungarian(&cost).iter().enumerate() {
                if i < nt && j < ns && cost[i][j] < BIG {
                    matched_seg[j] = Some(i);
                }
            }
        }
        let m = self.cfg.momentum;
        for (j, s) in segments.into_iter().enumerate() {
            match matched_seg[j] {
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
                    Self::add(tr, t, s);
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
                    };
                    self.next_id += 1;
                    Self::add(&mut tr, t, s);
                    self.live.push(tr);
                }
                None => {}
            }
        }
    }

    fn add(tr: &mut Track, t: u32, s: Segment) {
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
    }

    /// The tracks seen in frames `from..to`, restricted to those frames and
    /// renumbered so `from` is frame 0 (for a sliding window), with
    /// categories and scores as [`Tracker::finish`] gives them.
    pub fn snapshot(&self, from: u32, to: u32) -> Vec<TrackOut> {
        let mut part: Vec<Track> = self
            .ended
            .iter()
            .chain(&self.live)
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
            live: Vec::new(),
            ended: part,
            next_id: self.next_id,
            last_t: None,
        };
        snap.finish(to - from)
    }

    /// Forgets everything before frame `before`: ended tracks last seen
    /// earlier are dropped, live tracks keep only later tube frames (their
    /// running embedding, last mask, votes and running mean score stay), so
    /// memory stays bounded however long a stream runs: after `prune(end)`
    /// at a window's end nothing per frame is held, and the per-track state
    /// left (a live track's embedding, last mask, at most one vote per
    /// category) does not depend on how long the track has lived.
    pub fn prune(&mut self, before: u32) {
        self.ended.retain(|t| t.last_frame >= before);
        for tr in self.ended.iter_mut().chain(self.live.iter_mut()) {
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

    /// Tube frames held (a measure of the tracker's memory).
    pub fn held_frames(&self) -> usize {
        self.ended
            .iter()
            .chain(&self.live)
            .map(|t| t.tube.len())
            .sum()
    }

    /// Ends every track: entities sorted by id, feature tubes over
    /// `num_frames`.
    pub fn finish(mut self, num_frames: u32) -> Vec<TrackOut> {
        self.ended.append(&mut self.live);
        self.ended.sort_by_key(|t| t.id);
        self.ended
            .into_iter()
            .map(|tr| {
                let category = tr
                    .votes
                    .iter()
                    .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(a.0)))
                    .map(|(c, _)| c.clone())
                    .unwrap_or_default();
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
        let mut tr = Tracker::new(cfg);
        for t in [0, 1, 5, 6] {
            tr.step(t, vec![seg(10, "cup", 0.9, [1.0, 0.0])]);
        }
        let out = tr.finish(7);
        assert_eq!(
            out.iter()
                .map(|o| o.entity.tube.frames().to_vec())
                .collect::<Vec<_>>(),
            vec![vec![0, 1], vec![5, 6]]
        );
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

    /// Every per-frame entry the tracker holds: tube frames, centroids,
    /// feature rows, and tracks.
    fn held(tr: &Tracker) -> (usize, usize) {
        let all = || tr.ended.iter().chain(&tr.live);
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
}
