//! From tracked tubes to the relation model's tensors, and the training
//! targets: predicted tubes are associated with ground-truth tubes by
//! volume IoU (Hungarian, IoU ≥ 0.5), each ground-truth relation gives its
//! spans to the matched pair as per-frame targets, every other co-occurring
//! pair is a negative.

use super::RelConfig;
use crate::tracker::TrackOut;
use candle_core::{Device, Result, Tensor};
use psg4d_core::{assign::hungarian, Mask, SceneGraph4D};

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

/// For each predicted entity (by index in `pred.entities`), the index of
/// the ground-truth entity it is associated with: one-to-one, maximising
/// total volume IoU, kept when IoU ≥ `min_iou`.
pub fn associate(pred: &SceneGraph4D, gt: &SceneGraph4D, min_iou: f64) -> Vec<Option<usize>> {
    let (np, ng) = (pred.entities.len(), gt.entities.len());
    let n = np.max(ng);
    let mut out = vec![None; np];
    if np == 0 || ng == 0 {
        return out;
    }
    let mut iou = vec![vec![0f64; ng]; np];
    let mut cost = vec![vec![0i64; n]; n];
    for (i, p) in pred.entities.iter().enumerate() {
        for (j, g) in gt.entities.iter().enumerate() {
            iou[i][j] = p.tube.volume_iou(&g.tube).unwrap_or(0.0);
            cost[i][j] = -(iou[i][j] * 1e9).round() as i64;
        }
    }
    for (i, &j) in hungarian(&cost).iter().enumerate() {
        if i < np && j < ng && iou[i][j] >= min_iou {
            out[i] = Some(j);
        }
    }
    out
}

/// Training targets of one video.
#[derive(Debug, Clone, PartialEq)]
pub struct Targets {
    pub pairs: Vec<(usize, usize)>,
    /// 1 for pairs with at least one ground-truth relation.
    pub pair_labels: Vec<f32>,
    /// `P × T × K` per-frame predicate labels.
    pub frame_labels: Vec<f32>,
}

/// IoU of two tubes summed over frames `start..=end`: Σ|a∩b| / Σ|a∪b|
/// (0 when neither is present there).
pub fn span_iou(a: &psg4d_core::MaskTube, b: &psg4d_core::MaskTube, start: u32, end: u32) -> f64 {
    let (mut inter, mut union) = (0u64, 0u64);
    let frames = |t: &psg4d_core::MaskTube| {
        t.frames()
            .iter()
            .copied()
            .filter(|&f| f >= start && f <= end)
            .collect::<std::collections::BTreeSet<u32>>()
    };
    for f in frames(a).union(&frames(b)) {
        let (ma, mb) = (a.get(*f), b.get(*f));
        let (aa, ab) = (ma.map_or(0, |m| m.area()), mb.map_or(0, |m| m.area()));
        let i = match (ma, mb) {
            (Some(x), Some(y)) => x.intersection_area(y).unwrap_or(0),
            _ => 0,
        };
        inter += i;
        union += aa + ab - i;
    }
    if union == 0 {
        0.0
    } else {
        inter as f64 / union as f64
    }
}

/// Targets for `tubes` (built from `pred`): every positive pair, and up to
/// `negatives` other co-occurring pairs drawn with `pick(n)` (an index in
/// `0..n`). Positives come from the ground truth by `assoc`.
#[allow(clippy::too_many_arguments)]
pub fn targets(
    tubes: &Tubes,
    pred: &SceneGraph4D,
    gt: &SceneGraph4D,
    num_predicates: usize,
    negatives: usize,
    assoc: super::train::Association,
    pick: &mut dyn FnMut(usize) -> usize,
) -> Targets {
    use super::train::Association;
    let t_n = tubes.num_frames;
    // The predicted entity of each tube object.
    let entity: Vec<Option<usize>> = tubes
        .objects
        .iter()
        .map(|o| pred.entities.iter().position(|e| e.id == o.id))
        .collect();
    // Ground-truth relation spans, with their predicate index.
    let mut spans: Vec<(u32, u32, usize, u32, u32)> = Vec::new();
    for r in &gt.relations {
        let Some(k) = gt.vocabulary.predicate_index(&r.predicate) else {
            continue;
        };
        if k >= num_predicates {
            continue;
        }
        for sp in &r.spans {
            spans.push((r.subject, r.object, k, sp.start, sp.end));
        }
    }
    // For each tube object, the spans (index into `spans`) it may stand
    // in as subject and as object.
    let (mut as_subject, mut as_object) = (
        vec![Vec::new(); tubes.objects.len()],
        vec![Vec::new(); tubes.objects.len()],
    );
    match assoc {
        Association::Video => {
            let matched = associate(pred, gt, 0.5);
            for (i, e) in entity.iter().enumerate() {
                let Some(g) = e.and_then(|k| matched[k]).map(|j| gt.entities[j].id) else {
                    continue;
                };
                for (q, sp) in spans.iter().enumerate() {
                    if sp.0 == g {
                        as_subject[i].push(q);
                    }
                    if sp.1 == g {
                        as_object[i].push(q);
                    }
                }
            }
        }
        Association::Span => {
            let tube_of = |id: u32| gt.entities.iter().find(|e| e.id == id).map(|e| &e.tube);
            for (i, e) in entity.iter().enumerate() {
                let Some(k) = *e else { continue };
                let mine = &pred.entities[k].tube;
                for (q, &(s, o, _, a, b)) in spans.iter().enumerate() {
                    let hit = |id: u32| tube_of(id).is_some_and(|t| span_iou(mine, t, a, b) >= 0.5);
                    if hit(s) {
                        as_subject[i].push(q);
                    }
                    if hit(o) {
                        as_object[i].push(q);
                    }
                }
            }
        }
    }
    let mut pos: Vec<((usize, usize), Vec<f32>)> = Vec::new();
    let mut neg = Vec::new();
    for (i, j) in co_occurring(tubes) {
        let mut lab = vec![0f32; t_n * num_predicates];
        let mut any = false;
        for q in as_subject[i].iter().filter(|q| as_object[j].contains(q)) {
            let (_, _, k, a, b) = spans[*q];
            for t in a..=b.min(t_n.saturating_sub(1) as u32) {
                lab[t as usize * num_predicates + k] = 1.0;
                any = true;
            }
        }
        if any {
            pos.push(((i, j), lab));
        } else {
            neg.push((i, j));
        }
    }
    // Seeded partial shuffle for the negatives kept.
    let keep = negatives.min(neg.len());
    for k in 0..keep {
        let r = k + pick(neg.len() - k);
        neg.swap(k, r);
    }
    neg.truncate(keep);
    let mut out = Targets {
        pairs: Vec::new(),
        pair_labels: Vec::new(),
        frame_labels: Vec::new(),
    };
    for (p, lab) in pos {
        out.pairs.push(p);
        out.pair_labels.push(1.0);
        out.frame_labels.extend(lab);
    }
    for p in neg {
        out.pairs.push(p);
        out.pair_labels.push(0.0);
        out.frame_labels
            .extend(std::iter::repeat_n(0.0, t_n * num_predicates));
    }
    out
}
