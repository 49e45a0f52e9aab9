//! RGB-D videos as point-cloud videos: a coloured, labelled cloud per
//! frame (the layout's own projection), and the scene graph with point mask
//! tubes (indices into each frame's cloud).

use crate::error::{DataError, Result};
use crate::video::{Dataset, Video};
use psg4d_core::{Entity, Mask, MaskTube, Modality, PointMask, SceneGraph4D, Span};
use psg4d_geometry::{back_project, voxel_downsample, CloudError, PointCloud};
use std::collections::BTreeMap;
use std::ops::Range;

/// What to convert and how.
#[derive(Debug, Clone, PartialEq)]
pub struct PointsOptions {
    pub frames: Range<u32>,
    /// Keep points with depth below λ (metres).
    pub max_depth: f64,
    /// Voxel edge for downsampling (metres), if any.
    pub voxel: Option<f64>,
    /// World instead of camera coordinates.
    pub world: bool,
    /// Extra selection after back-projection.
    pub filter: PointFilter,
}

/// Extra selection of points after back-projection.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum PointFilter {
    /// Every point with a depth in `(0, max_depth)`.
    #[default]
    None,
    /// The PSG4D repository's preprocessing for PSG4D-GTA
    /// (`3d_seg/dataset/sailvos3d/generate_3d_data.py`): keep the nearest
    /// 70 % of the frame's depths; drop the frame (no points) when the kept
    /// points' world coordinates span more than 10 m along an axis; keep
    /// every 10th point in pixel order.
    Official,
}

/// The points kept by [`PointFilter::Official`] of a cloud with camera
/// depths `depth` and world positions `world` (both in point order), or
/// `None` when the frame is dropped.
pub fn official_selection(depth: &[f32], world: &[[f32; 3]]) -> Option<Vec<usize>> {
    if depth.is_empty() {
        return Some(Vec::new());
    }
    // The reference sorts reverse-z NDC depths ascending (far first) and
    // keeps those at or above the value at 30 % of the count; in metres,
    // those at or below the depth at that rank counted from the far end.
    let mut sorted = depth.to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let n = sorted.len();
    let thre = sorted[(n - 1) - (n * 3 / 10).min(n - 1)];
    let near: Vec<usize> = (0..n).filter(|&i| depth[i] <= thre).collect();
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for &i in &near {
        for a in 0..3 {
            lo[a] = lo[a].min(world[i][a]);
            hi[a] = hi[a].max(world[i][a]);
        }
    }
    if (0..3).any(|a| hi[a] - lo[a] > 10.0) {
        return None;
    }
    Some(near.into_iter().step_by(10).collect())
}

/// The cloud of frame `t`; errors name the video and frame.
pub fn frame_cloud(video: &dyn Video, t: u32, opts: &PointsOptions) -> Result<PointCloud> {
    cloud_of(video, t, opts, true)
}

/// The cloud of frame `t` of a video without panoptic maps (a robot
/// recording): every point's label is 0.
pub fn frame_cloud_unlabelled(
    video: &dyn Video,
    t: u32,
    opts: &PointsOptions,
) -> Result<PointCloud> {
    cloud_of(video, t, opts, false)
}

fn cloud_of(video: &dyn Video, t: u32, opts: &PointsOptions, labelled: bool) -> Result<PointCloud> {
    let err = |e: CloudError| DataError::Sim(format!("video {}, frame {t}: {e}", video.id()));
    let depth = video.depth(t)?;
    let rgb = video.rgb(t)?;
    let pan = if labelled {
        video.panoptic(t)?
    } else {
        crate::frame::PanopticMap {
            width: depth.width,
            height: depth.height,
            ids: vec![0; depth.metres.len()],
        }
    };
    let proj = video.projection(t)?;
    let project = |to_world: Option<&psg4d_geometry::Mat4>| {
        back_project(
            &proj,
            &depth.metres,
            rgb.as_raw(),
            &pan.ids,
            opts.max_depth,
            to_world,
        )
        .map_err(err)
    };
    let world = if opts.world || opts.filter == PointFilter::Official {
        Some(video.camera(t)?.camera_to_world)
    } else {
        None
    };
    let cloud = project(world.as_ref().filter(|_| opts.world))?;
    let cloud = match opts.filter {
        PointFilter::None => cloud,
        PointFilter::Official => {
            // Camera depth and world position of every point, in order.
            let other = project(if opts.world { None } else { world.as_ref() })?;
            let (cam, wld) = if opts.world {
                (&other, &cloud)
            } else {
                (&cloud, &other)
            };
            let z: Vec<f32> = cam.xyz.iter().map(|p| p[2]).collect();
            match official_selection(&z, &wld.xyz) {
                None => PointCloud::default(),
                Some(keep) => PointCloud {
                    xyz: keep.iter().map(|&i| cloud.xyz[i]).collect(),
                    rgb: keep.iter().map(|&i| cloud.rgb[i]).collect(),
                    label: keep.iter().map(|&i| cloud.label[i]).collect(),
                },
            }
        }
    };
    match opts.voxel {
        Some(s) => voxel_downsample(&cloud, s).map_err(err),
        None => Ok(cloud),
    }
}

/// Converts frames of a video, calling `sink` with each cloud, and returns
/// the video's scene graph in the points modality: entity tubes are the
/// indices of their labelled points, relation spans are clipped to the
/// frame range and renumbered from 0.
pub fn point_video(
    dataset: &dyn Dataset,
    id: &str,
    opts: &PointsOptions,
    sink: &mut dyn FnMut(u32, &PointCloud) -> Result<()>,
) -> Result<SceneGraph4D> {
    let video = dataset.video(id)?;
    let n = video.num_frames();
    if opts.frames.start >= opts.frames.end || opts.frames.end > n {
        return Err(DataError::Sim(format!(
            "--frames: expected a non-empty range within 0..{n} for video {id}, got {}..{}",
            opts.frames.start, opts.frames.end
        )));
    }
    let gt = dataset.scene_graph(id, false)?;
    let mut tubes: BTreeMap<u32, MaskTube> = BTreeMap::new();
    for t in opts.frames.clone() {
        let cloud = frame_cloud(video.as_ref(), t, opts)?;
        let mut per: BTreeMap<u32, Vec<u32>> = BTreeMap::new();
        for (i, &l) in cloud.label.iter().enumerate() {
            if l != 0 {
                per.entry(l).or_default().push(i as u32);
            }
        }
        for (l, idx) in per {
            let mask = PointMask::from_sorted(idx).expect("indices are increasing");
            tubes
                .entry(l)
                .or_default()
                .push(t - opts.frames.start, Mask::Points(mask))
                .expect("frames in order");
        }
        sink(t, &cloud)?;
    }
    let (h, w) = video.size();
    let len = opts.frames.end - opts.frames.start;
    let mut g = SceneGraph4D::new(id, len, h, w, Modality::Points, gt.vocabulary.clone());
    g.fps = video.fps();
    for e in &gt.entities {
        if let Some(tube) = tubes.remove(&e.id) {
            let mut ne = Entity::new(e.id, &e.category, tube);
            ne.extra = e.extra.clone();
            g.entities.push(ne);
        }
    }
    let present: std::collections::HashSet<u32> = g.entities.iter().map(|e| e.id).collect();
    let (a, b) = (opts.frames.start as u64, opts.frames.end as u64 - 1);
    for r in &gt.relations {
        if !present.contains(&r.subject) || !present.contains(&r.object) {
            continue;
        }
        let spans: Vec<Span> = r
            .spans
            .iter()
            .filter(|s| (s.end as u64) >= a && (s.start as u64) <= b)
            .map(|s| {
                Span::new(
                    (s.start as u64).max(a) as u32 - a as u32,
                    (s.end as u64).min(b) as u32 - a as u32,
                )
            })
            .collect();
        if !spans.is_empty() {
            let mut nr = r.clone();
            nr.spans = spans;
            g.relations.push(nr);
        }
    }
    Ok(g)
}

#[cfg(test)]
mod tests {
    use super::official_selection;

    #[test]
    fn official_filter_keeps_the_nearest_seventy_percent_then_every_tenth_point() {
        // 100 points at depths 0.05, 0.10, …, 5 m in shuffled order; world
        // coordinates equal camera ones.
        let depth: Vec<f32> = (0..100)
            .map(|i| ((i * 37) % 100 + 1) as f32 / 20.0)
            .collect();
        let world: Vec<[f32; 3]> = depth.iter().map(|&z| [0.0, 0.0, z]).collect();
        // The depths span 0.05..5 m, within 10 m: the frame stays.
        let keep = official_selection(&depth, &world).unwrap();
        // The 70 nearest (depths ≤ 3.5 m), in point order, every 10th.
        let near: Vec<usize> = (0..100).filter(|&i| depth[i] <= 3.5).collect();
        assert_eq!(near.len(), 70);
        assert_eq!(keep, near.iter().copied().step_by(10).collect::<Vec<_>>());
        assert_eq!(keep.len(), 7);
        // A frame whose kept points span 12 m in x is dropped.
        let mut wide = world.clone();
        wide[near[3]][0] = 12.0;
        assert_eq!(official_selection(&depth, &wide), None);
        // A far point outside the kept 70 % does not count.
        let mut far = world;
        let far_i = (0..100).find(|&i| depth[i] > 3.5).unwrap();
        far[far_i][0] = 50.0;
        assert!(official_selection(&depth, &far).is_some());
        assert_eq!(official_selection(&[], &[]), Some(vec![]));
    }
}
