//! From a frame's points to instances and stuff segments: candidates mined
//! from the centroid heat map (local maxima above a score, one per
//! predicted centroid), a mask per candidate from its dynamic kernel,
//! candidates merged by mask overlap, every site given to at most one
//! instance; stuff by semantics alone. Then tracking with the query-
//! embedding tracker over a video, and point-modality scene graphs.

use super::data::{frame_points, voxels_of};
use super::model::{Batch, CloudModel, CloudOut};
use crate::sparse::Voxels;
use crate::sparse::NONE;
use crate::tracker::{Segment, TrackOut, Tracker, TrackerConfig};
use crate::{ModelError, Result};
use candle_core::Tensor;
use psg4d_core::{Entity, Mask, MaskTube, Modality, PointMask, Rle, SceneGraph4D, Vocabulary};
use psg4d_data::Video;

/// One predicted segment of a frame.
#[derive(Debug, Clone)]
pub struct CloudSegment {
    /// Indices into the frame's point cloud.
    pub points: PointMask,
    pub class: usize,
    pub score: f32,
    /// Mean U-Net feature over its sites (the tracker's embedding).
    pub embedding: Vec<f32>,
    /// Mean position in camera coordinates (metres).
    pub centroid: [f64; 3],
    pub thing: bool,
}

fn values(t: &Tensor) -> Result<Vec<f32>> {
    t.flatten_all()
        .and_then(|t| t.to_vec1::<f32>())
        .map_err(ModelError::tensor("point inference"))
}

/// A cloud through the network (inference mode): its voxels, the batch
/// and the outputs.
pub(crate) fn run_cloud(
    model: &CloudModel,
    cloud: &psg4d_geometry::PointCloud,
    at: &str,
) -> Result<(Voxels, Batch, CloudOut)> {
    let vox = voxels_of(cloud, &model.cfg, at)?;
    let batch = Batch::new(&[(vox.sites.coords(), &vox.features)], model.device())?;
    let out = model.forward_t(&batch, false)?;
    Ok((vox, batch, out))
}

/// Segments of one cloud, and the semantic head's class of every point.
pub fn cloud_segments(
    model: &CloudModel,
    cloud: &psg4d_geometry::PointCloud,
    at: &str,
) -> Result<(Vec<CloudSegment>, Vec<usize>)> {
    let cfg = &model.cfg;
    let cc = &cfg.candidates;
    let e = ModelError::tensor;
    let (vox, batch, out) = run_cloud(model, cloud, at)?;
    let n = vox.sites.len();
    let classes = cfg.num_classes;
    let probs = values(&candle_nn::ops::softmax_last_dim(&out.sem).map_err(e("softmax"))?)?;
    let sem: Vec<usize> = (0..n)
        .map(|i| {
            let row = &probs[i * classes..(i + 1) * classes];
            (0..classes)
                .max_by(|&a, &b| row[a].total_cmp(&row[b]).then(b.cmp(&a)))
                .unwrap_or(0)
        })
        .collect();
    let heat = values(&candle_nn::ops::sigmoid(&out.heat).map_err(e("sigmoid"))?)?;
    let offset = values(&out.offset)?;
    let pos = |i: usize| vox.position(i);
    let thing = |i: usize| cfg.things[sem[i]];
    // Local maxima of the heat map within the radius, above the score.
    let r = (cc.radius / cfg.voxel_size).ceil().max(1.0) as i32;
    let mut cands: Vec<usize> = (0..n)
        .filter(|&i| thing(i) && heat[i] >= cc.score)
        .filter(|&i| {
            let c = vox.sites.coords()[i];
            for dx in -r..=r {
                for dy in -r..=r {
                    for dz in -r..=r {
                        if let Some(j) = vox.sites.row([c[0], c[1] + dx, c[2] + dy, c[3] + dz]) {
                            if heat[j] > heat[i] || (heat[j] == heat[i] && j < i) {
                                return false;
                            }
                        }
                    }
                }
            }
            true
        })
        .collect();
    cands.sort_by(|&a, &b| heat[b].total_cmp(&heat[a]).then(a.cmp(&b)));
    let centre = |i: usize| {
        let p = pos(i);
        [0, 1, 2].map(|k| p[k] + offset[i * 3 + k])
    };
    let mut kept: Vec<usize> = Vec::new();
    for c in cands {
        let pc = centre(c);
        let near = kept.iter().any(|&k| {
            let pk = centre(k);
            let d2: f32 = (0..3).map(|a| (pc[a] - pk[a]).powi(2)).sum();
            (d2 as f64) < cc.radius * cc.radius
        });
        if !near {
            kept.push(c);
        }
        if kept.len() == cc.max {
            break;
        }
    }
    // Masks of the kept candidates, on thing sites.
    let mut inst: Vec<(usize, Vec<f32>)> = Vec::new();
    if !kept.is_empty() {
        let rows: Vec<u32> = kept.iter().map(|&k| k as u32).collect();
        let logits = model
            .masks(&out, &batch.positions, &rows, 0..n)
            .map_err(e("masks"))?;
        let p = values(&candle_nn::ops::sigmoid(&logits).map_err(e("sigmoid"))?)?;
        for (j, &k) in kept.iter().enumerate() {
            let mut m = p[j * n..(j + 1) * n].to_vec();
            for (i, v) in m.iter_mut().enumerate() {
                if !thing(i) {
                    *v = 0.0;
                }
            }
            inst.push((k, m));
        }
    }
    // Merge candidates whose masks overlap (the higher heat absorbs).
    let set = |m: &[f32]| -> Vec<bool> { m.iter().map(|&v| v > 0.5).collect() };
    let mut merged: Vec<(usize, Vec<f32>)> = Vec::new();
    for (k, m) in inst {
        let s = set(&m);
        let hit = merged.iter_mut().find(|(_, o)| {
            let so = set(o);
            let inter = s.iter().zip(&so).filter(|(a, b)| **a && **b).count();
            let union = s.iter().zip(&so).filter(|(a, b)| **a || **b).count();
            union > 0 && inter as f64 / union as f64 > cc.merge_iou
        });
        match hit {
            Some((_, o)) => {
                for (a, b) in o.iter_mut().zip(&m) {
                    *a = a.max(*b);
                }
            }
            None => merged.push((k, m)),
        }
    }
    // Each site to the instance of highest probability above ½.
    let mut owner = vec![NONE; n];
    for i in 0..n {
        let mut best = (NONE, 0.5f32);
        for (j, (_, m)) in merged.iter().enumerate() {
            if m[i] > best.1 {
                best = (j as u32, m[i]);
            }
        }
        owner[i] = best.0;
    }
    let feats = values(&out.feats)?;
    let width = cfg.widths[0];
    let mut segments = Vec::new();
    let make = |sites: &[usize], class: usize, score: f32, thing: bool| -> CloudSegment {
        let mut emb = vec![0f32; width];
        let mut c = [0f64; 3];
        for &s in sites {
            for (a, v) in emb.iter_mut().zip(&feats[s * width..(s + 1) * width]) {
                *a += v / sites.len() as f32;
            }
            let p = pos(s);
            for k in 0..3 {
                c[k] += (p[k] as f64 + vox.origin[k]) / sites.len() as f64;
            }
        }
        let mut in_seg = vec![false; n];
        for &s in sites {
            in_seg[s] = true;
        }
        let points: Vec<u32> = vox
            .point_site
            .iter()
            .enumerate()
            .filter(|(_, &s)| in_seg[s as usize])
            .map(|(p, _)| p as u32)
            .collect();
        CloudSegment {
            points: PointMask::from_sorted(points).expect("increasing"),
            class,
            score,
            embedding: emb,
            centroid: c,
            thing,
        }
    };
    for (j, (k, m)) in merged.iter().enumerate() {
        let sites: Vec<usize> = (0..n).filter(|&i| owner[i] == j as u32).collect();
        if sites.len() < cc.min_sites.max(1) {
            continue;
        }
        let mut votes = vec![0usize; classes];
        for &s in &sites {
            votes[sem[s]] += 1;
        }
        let class = (0..classes)
            .max_by_key(|&c| (votes[c], std::cmp::Reverse(c)))
            .unwrap_or(0);
        let mean: f32 = sites.iter().map(|&s| m[s]).sum::<f32>() / sites.len() as f32;
        segments.push(make(&sites, class, heat[*k] * mean, true));
    }
    for class in (0..classes).filter(|&c| !cfg.things[c]) {
        let sites: Vec<usize> = (0..n)
            .filter(|&i| owner[i] == NONE && sem[i] == class)
            .collect();
        if sites.len() < cc.min_sites.max(1) {
            continue;
        }
        let score = sites
            .iter()
            .map(|&s| probs[s * classes + class])
            .sum::<f32>()
            / sites.len() as f32;
        segments.push(make(&sites, class, score, false));
    }
    let classes = vox.point_site.iter().map(|&s| sem[s as usize]).collect();
    Ok((segments, classes))
}

/// The pixel (row-major) of every point of a cloud back-projected from
/// `depth` with `max_depth`, in point order.
pub fn point_pixels(depth: &[f32], max_depth: f64) -> Vec<u32> {
    let max = max_depth as f32;
    depth
        .iter()
        .enumerate()
        .filter(|(_, &z)| z > 0.0 && z < max)
        .map(|(i, _)| i as u32)
        .collect()
}

/// Segments every frame of `video`, tracks the segments, and returns the
/// point-modality scene graph (entities only; point indices of each
/// frame's cloud as [`frame_points`] makes it) and the tracks (with their
/// feature tubes, for stage 2). `progress` is called once per frame.
pub fn segment_cloud_video(
    model: &CloudModel,
    video: &dyn Video,
    vocab: &Vocabulary,
    tracker: &TrackerConfig,
    progress: &mut dyn FnMut(u32),
) -> Result<(SceneGraph4D, Vec<TrackOut>)> {
    segment_cloud_frames(model, video, vocab, &mut |t, _, _| progress(t))?.track(tracker)
}

/// One video's frames through a cloud model, before tracking: each
/// frame's segments (as pixel masks, for the tracker), the camera pose,
/// and which point of the frame's cloud each pixel is. Tracking is cheap
/// next to the network, so [`CloudFrames::track`] can run many tracker
/// settings on one pass (`psg4d calibrate --reid-window …`).
/// [`segment_cloud_video`] is the two in one.
pub struct CloudFrames {
    id: String,
    fps: Option<f64>,
    size: (u32, u32),
    vocab: Vocabulary,
    frames: Vec<CloudFrame>,
}

struct CloudFrame {
    segments: Vec<Segment>,
    pose: psg4d_geometry::Mat4,
    /// Per pixel, its point's index in the frame's cloud ([`NONE`]: none).
    pixel_point: Vec<u32>,
}

/// Runs the network on every frame of `video`, calling `each` once per
/// frame with the frame's cloud and the semantic head's class of each of
/// its points.
pub fn segment_cloud_frames(
    model: &CloudModel,
    video: &dyn Video,
    vocab: &Vocabulary,
    each: &mut dyn FnMut(u32, &psg4d_geometry::PointCloud, &[usize]),
) -> Result<CloudFrames> {
    let (h, w) = video.size();
    let n = video.num_frames();
    let mut frames = Vec::with_capacity(n as usize);
    for t in 0..n {
        let at = format!("video {}, frame {t}", video.id());
        let cloud = frame_points(video, t, &model.cfg)?;
        let depth = video.depth(t)?;
        let pix = point_pixels(&depth.metres, model.cfg.max_depth);
        if pix.len() != cloud.len() {
            return Err(ModelError::Mismatch(format!(
                "{at}: {} points but {} pixels with depth",
                cloud.len(),
                pix.len()
            )));
        }
        let mut map = vec![NONE; (h * w) as usize];
        for (p, &px) in pix.iter().enumerate() {
            map[px as usize] = p as u32;
        }
        let (segs, classes) = if cloud.is_empty() {
            (Vec::new(), Vec::new())
        } else {
            cloud_segments(model, &cloud, &at)?
        };
        let segments = segs
            .into_iter()
            .map(|s| {
                let mut bits = vec![0u8; (h * w) as usize];
                for &p in s.points.indices() {
                    bits[pix[p as usize] as usize] = 1;
                }
                Segment {
                    mask: Rle::encode_row_major(h, w, &bits).expect("h × w bits"),
                    category: vocab.category_name(s.class).unwrap_or("?").to_string(),
                    score: s.score,
                    embedding: s.embedding,
                    centroid: Some(s.centroid),
                }
            })
            .collect();
        frames.push(CloudFrame {
            segments,
            pose: video.camera(t)?.camera_to_world,
            pixel_point: map,
        });
        each(t, &cloud, &classes);
    }
    Ok(CloudFrames {
        id: video.id().to_string(),
        fps: video.fps(),
        size: (h, w),
        vocab: vocab.clone(),
        frames,
    })
}

impl CloudFrames {
    /// Tracks the segments with `tracker`: the point-modality scene graph
    /// (entities only) and the tracks, as [`segment_cloud_video`] returns.
    pub fn track(&self, tracker: &TrackerConfig) -> Result<(SceneGraph4D, Vec<TrackOut>)> {
        let (h, w) = self.size;
        let n = self.frames.len() as u32;
        let mut tr = Tracker::new(tracker.clone()).with_fps(self.fps);
        for (t, f) in self.frames.iter().enumerate() {
            tr.step_posed(t as u32, f.segments.clone(), Some(&f.pose));
        }
        let tracks = tr.finish(n);
        let mut g = SceneGraph4D::new(&self.id, n, h, w, Modality::Points, self.vocab.clone());
        g.fps = self.fps;
        for t in &tracks {
            let mut tube = MaskTube::new();
            for (f, m) in t.entity.tube.iter() {
                let Mask::Pixels(r) = m else { continue };
                let map = &self.frames[f as usize].pixel_point;
                let pts: Vec<u32> = r
                    .decode_row_major()
                    .iter()
                    .enumerate()
                    .filter(|(_, &b)| b != 0)
                    .filter_map(|(i, _)| (map[i] != NONE).then_some(map[i]))
                    .collect();
                tube.push(f, Mask::Points(PointMask::from_unsorted(pts)))
                    .map_err(|e| ModelError::Mismatch(e.to_string()))?;
            }
            let mut e = Entity::new(t.entity.id, &t.entity.category, tube);
            e.score = t.entity.score;
            e.centroids = t.entity.centroids.clone();
            g.entities.push(e);
        }
        Ok((g, tracks))
    }
}
