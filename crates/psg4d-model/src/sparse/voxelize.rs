//! Points → active voxel sites: the input of the sparse U-Net. Each
//! occupied voxel becomes one site whose features are the mean colour
//! (0..1) and the mean position (metres, relative to the cloud's lower
//! corner) of its points, and its label is their majority label; every
//! point keeps the index of its voxel, so per-voxel predictions map back
//! to points exactly.

use super::coords::{Coord, Sites, MAX_COORD};
use crate::{ModelError, Result};
use psg4d_geometry::PointCloud;
use std::collections::{BTreeMap, HashMap};

/// Features per site: r, g, b, x, y, z.
pub const FEATURES: usize = 6;

/// A voxelised cloud.
#[derive(Debug, Clone)]
pub struct Voxels {
    pub sites: Sites,
    /// `sites.len() × FEATURES`, row-major.
    pub features: Vec<f32>,
    /// The site of every input point.
    pub point_site: Vec<u32>,
    /// The majority label of each site's points (ties to the smaller).
    pub label: Vec<u32>,
    /// The world position of voxel (0, 0, 0)'s lower corner.
    pub origin: [f64; 3],
    pub voxel_size: f64,
}

/// Voxelises `cloud` (batch index `batch`) at edge `voxel_size` metres.
/// Sites are in order of their first point. Errors on an empty cloud, a
/// voxel size that is not positive and finite, a non-finite point, and a
/// cloud wider than `MAX_COORD` voxels along an axis.
pub fn voxelize(cloud: &PointCloud, voxel_size: f64, batch: i32) -> Result<Voxels> {
    if !(voxel_size.is_finite() && voxel_size > 0.0) {
        return Err(ModelError::Input(format!(
            "voxelize: voxel_size: expected a positive number of metres, got {voxel_size}"
        )));
    }
    if cloud.is_empty() {
        return Err(ModelError::Input(
            "voxelize: the point cloud is empty (no pixel has a valid depth within the range)"
                .into(),
        ));
    }
    if cloud.rgb.len() != cloud.len() || cloud.label.len() != cloud.len() {
        return Err(ModelError::Input(format!(
            "voxelize: {} points but {} colours and {} labels",
            cloud.len(),
            cloud.rgb.len(),
            cloud.label.len()
        )));
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for (i, p) in cloud.xyz.iter().enumerate() {
        if p.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::Input(format!(
                "voxelize: point {i} is {p:?}; expected finite coordinates"
            )));
        }
        for k in 0..3 {
            lo[k] = lo[k].min(p[k] as f64);
            hi[k] = hi[k].max(p[k] as f64);
        }
    }
    let origin = lo.map(|v| (v / voxel_size).floor() * voxel_size);
    for k in 0..3 {
        let cells = ((hi[k] - origin[k]) / voxel_size).floor();
        if cells > MAX_COORD as f64 {
            return Err(ModelError::Input(format!(
                "voxelize: the cloud spans {:.3} m along axis {k}, {cells} voxels of {voxel_size} m; at most {MAX_COORD} fit (use a larger voxel size or a depth limit)",
                hi[k] - lo[k]
            )));
        }
    }
    let mut coords: Vec<Coord> = Vec::new();
    let mut index: HashMap<[i32; 3], u32> = HashMap::new();
    let mut sums: Vec<[f64; FEATURES + 1]> = Vec::new();
    let mut point_site = Vec::with_capacity(cloud.len());
    for (p, c) in cloud.xyz.iter().zip(&cloud.rgb) {
        let v = [0, 1, 2]
            .map(|k| (((p[k] as f64 - origin[k]) / voxel_size).floor() as i32).clamp(0, MAX_COORD));
        let next = coords.len() as u32;
        let s = *index.entry(v).or_insert_with(|| {
            coords.push([batch, v[0], v[1], v[2]]);
            sums.push([0.0; FEATURES + 1]);
            next
        });
        let a = &mut sums[s as usize];
        for k in 0..3 {
            a[k] += c[k] as f64 / 255.0;
            a[3 + k] += p[k] as f64 - origin[k];
        }
        a[FEATURES] += 1.0;
        point_site.push(s);
    }
    let features = sums
        .iter()
        .flat_map(|a| (0..FEATURES).map(move |k| (a[k] / a[FEATURES]) as f32))
        .collect();
    let mut votes: Vec<BTreeMap<u32, u32>> = vec![BTreeMap::new(); coords.len()];
    for (&s, &l) in point_site.iter().zip(&cloud.label) {
        *votes[s as usize].entry(l).or_default() += 1;
    }
    let label = votes
        .iter()
        .map(|v| {
            let mut best = (0u32, 0u32);
            for (&l, &c) in v {
                if c > best.1 {
                    best = (l, c);
                }
            }
            best.0
        })
        .collect();
    Ok(Voxels {
        sites: Sites::new(coords)?,
        features,
        point_site,
        label,
        origin,
        voxel_size,
    })
}

impl Voxels {
    /// The mean position of site `i`'s points (metres from `origin`).
    pub fn position(&self, i: usize) -> [f32; 3] {
        let f = &self.features[i * FEATURES + 3..i * FEATURES + 6];
        [f[0], f[1], f[2]]
    }
}
