//! From tracked tubes to the relation model's input tensors: per-object
//! tokens (query embedding, category, geometry), the co-occurring pairs and
//! their relative geometry. Inference and training both use these; the
//! training targets are in [`super::targets`].

use super::RelConfig;
use crate::tracker::TrackOut;
use candle_core::{Device, Result, Tensor};
use psg4d_core::{Mask, SceneGraph4D};

/// Geometry features of one object at one frame: centroid `x, y, z`
/// (divided by the depth scale), box `x0, y0, x1, y1` (divided by the
/// image size) and the square root of the area fraction.
pub const GEOM: usize = 8;
/// Relative geometry of a pair at one frame (see [`pair_geometry`]).
pub const PAIR_GEOM: usize = 10;

/// One object's tube as the relation model sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct TubeObject {
    /// The entity id in the graph it came from.
    pub id: u32,
    pub class: usize,
    pub score: f32,
    /// `T` presence flags.
    pub present: Vec<bool>,
    /// `T × embed_dim`, zero where absent.
    pub features: Vec<f32>,
    /// `T` geometry rows, zero where absent.
    pub geom: Vec<[f32; GEOM]>,
}

/// One video's objects.
#[derive(Debug, Clone, PartialEq)]
pub struct Tubes {
    pub num_frames: usize,
    pub embed_dim: usize,
    pub objects: Vec<TubeObject>,
}

/// Geometry rows of an entity of `graph` over its frames.
fn geometry(graph: &SceneGraph4D, e: &psg4d_core::Entity, depth_scale: f64) -> Vec<[f32; GEOM]> {
    let (w, h) = (graph.width.max(1) as f32, graph.height.max(1) as f32);
    let mut rows = vec![[0f32; GEOM]; graph.num_frames as usize];
    for (k, (t, m)) in e.tube.iter().enumerate() {
        let Some(row) = rows.get_mut(t as usize) else {
            continue;
        };
        let (bbox, area) = match m {
            Mask::Pixels(r) => (r.bbox(), r.area()),
            Mask::Points(_) => ([0; 4], 0),
        };
        let c = e
            .centroids
            .as_ref()
            .and_then(|c| c.get(k).copied().flatten())
            .unwrap_or([0.0; 3]);
        let s = depth_scale as f32;
        *row = [
            c[0] as f32 / s,
            c[1] as f32 / s,
            c[2] as f32 / s,
            bbox[0] as f32 / w,
            bbox[1] as f32 / h,
            (bbox[0] + bbox[2]) as f32 / w,
            (bbox[1] + bbox[3]) as f32 / h,
            (area as f32 / (w * h)).sqrt(),
        ];
    }
    rows
}

/// Tubes of a graph's entities with their feature tubes (`tracks[i]`
/// belongs to the entity with the same id). At most `cfg.max_objects`,
/// highest score first, then in id order; entities of unknown category or
/// without any present frame are left out.
pub fn tubes(graph: &SceneGraph4D, tracks: &[TrackOut], cfg: &RelConfig) -> Tubes {
    let t_n = graph.num_frames as usize;
    let mut objects: Vec<TubeObject> = Vec::new();
    for e in &graph.entities {
        let Some(class) = graph.vocabulary.category_index(&e.category) else {
            continue;
        };
        let Some(tr) = tracks.iter().find(|t| t.entity.id == e.id) else {
            continue;
        };
        if tr.dim != cfg.embed_dim || tr.present.len() != t_n || !tr.present.iter().any(|&p| p) {
            continue;
        }
        objects.push(TubeObject {
            id: e.id,
            class,
            score: e.score.unwrap_or(1.0) as f32,
            present: tr.present.clone(),
            features: tr.features.clone(),
            geom: geometry(graph, e, cfg.depth_scale),
        });
    }
    objects.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.id.cmp(&b.id)));
    objects.truncate(cfg.max_objects);
    objects.sort_by_key(|o| o.id);
    Tubes {
        num_frames: t_n,
        embed_dim: cfg.embed_dim,
        objects,
    }
}

/// `x: N×T×D` (query embedding, one-hot category, geometry) and
/// `present: N×T` as 0/1.
pub fn object_tensors(tubes: &Tubes, cfg: &RelConfig, dev: &Device) -> Result<(Tensor, Tensor)> {
    let (n, t_n, d) = (tubes.objects.len(), tubes.num_frames, cfg.input_dim());
    let mut x = vec![0f32; n * t_n * d];
    let mut p = vec![0f32; n * t_n];
    for (i, o) in tubes.objects.iter().enumerate() {
        for t in 0..t_n {
            if !o.present[t] {
                continue;
            }
            p[i * t_n + t] = 1.0;
            let row = &mut x[(i * t_n + t) * d..(i * t_n + t + 1) * d];
            let e = cfg.embed_dim;
            row[..e].copy_from_slice(&o.features[t * e..(t + 1) * e]);
            if o.class < cfg.num_classes {
                row[e + o.class] = 1.0;
            }
            row[e + cfg.num_classes..].copy_from_slice(&o.geom[t]);
        }
    }
    Ok((
        Tensor::from_vec(x, (n, t_n, d), dev)?,
        Tensor::from_vec(p, (n, t_n), dev)?,
    ))
}

/// Relative geometry of subject `a` and object `b` at one frame: centroid
/// offset (3) and distance, box-centre offset (2), log width and height
/// ratios (2), box IoU, and 1 (a constant marking a real row).
pub fn pair_geometry(a: &[f32; GEOM], b: &[f32; GEOM]) -> [f32; PAIR_GEOM] {
    let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let (aw, ah) = ((a[5] - a[3]).max(1e-3), (a[6] - a[4]).max(1e-3));
    let (bw, bh) = ((b[5] - b[3]).max(1e-3), (b[6] - b[4]).max(1e-3));
    let ix = (a[5].min(b[5]) - a[3].max(b[3])).max(0.0);
    let iy = (a[6].min(b[6]) - a[4].max(b[4])).max(0.0);
    let inter = ix * iy;
    let iou = inter / (aw * ah + bw * bh - inter).max(1e-6);
    [
        d[0],
        d[1],
        d[2],
        dist,
        (b[3] + b[5] - a[3] - a[5]) / 2.0,
        (b[4] + b[6] - a[4] - a[6]) / 2.0,
        (bw / aw).ln(),
        (bh / ah).ln(),
        iou,
        1.0,
    ]
}

/// Ordered pairs `(i, j)`, `i ≠ j`, present together in at least one frame.
pub fn co_occurring(tubes: &Tubes) -> Vec<(usize, usize)> {
    let n = tubes.objects.len();
    let mut out = Vec::new();
    for i in 0..n {
        for j in 0..n {
            if i != j
                && (0..tubes.num_frames)
                    .any(|t| tubes.objects[i].present[t] && tubes.objects[j].present[t])
            {
                out.push((i, j));
            }
        }
    }
    out
}

/// `pair_geom: P×T×G` (zero where the two are not both present) and the
/// co-presence mask `P×T`.
pub fn pair_tensors(
    tubes: &Tubes,
    pairs: &[(usize, usize)],
    dev: &Device,
) -> Result<(Tensor, Tensor)> {
    let t_n = tubes.num_frames;
    let mut g = vec![0f32; pairs.len() * t_n * PAIR_GEOM];
    let mut m = vec![0f32; pairs.len() * t_n];
    for (k, &(i, j)) in pairs.iter().enumerate() {
        let (a, b) = (&tubes.objects[i], &tubes.objects[j]);
        for t in 0..t_n {
            if a.present[t] && b.present[t] {
                m[k * t_n + t] = 1.0;
                g[(k * t_n + t) * PAIR_GEOM..(k * t_n + t + 1) * PAIR_GEOM]
                    .copy_from_slice(&pair_geometry(&a.geom[t], &b.geom[t]));
            }
        }
    }
    Ok((
        Tensor::from_vec(g, (pairs.len(), t_n, PAIR_GEOM), dev)?,
        Tensor::from_vec(m, (pairs.len(), t_n), dev)?,
    ))
}
