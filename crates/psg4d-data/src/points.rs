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
}

/// The cloud of frame `t`; errors name the video and frame.
pub fn frame_cloud(video: &dyn Video, t: u32, opts: &PointsOptions) -> Result<PointCloud> {
    let err = |e: CloudError| DataError::Sim(format!("video {}, frame {t}: {e}", video.id()));
    let depth = video.depth(t)?;
    let rgb = video.rgb(t)?;
    let pan = video.panoptic(t)?;
    let proj = video.projection(t)?;
    let cam = if opts.world {
        Some(video.camera(t)?.camera_to_world)
    } else {
        None
    };
    let cloud = back_project(
        &proj,
        &depth.metres,
        rgb.as_raw(),
        &pan.ids,
        opts.max_depth,
        cam.as_ref(),
    )
    .map_err(err)?;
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
