//! RGB-D → coloured, labelled point clouds (pinhole or SAIL-VOS NDC
//! unprojection), voxel-grid downsampling, and binary PLY export.

use crate::{sailvos, transform_point, Intrinsics, Mat4};
use std::collections::BTreeMap;

/// How pixels map to camera rays. (One per frame, used by value: the
/// matrices' size is not worth a box.)
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    /// Pinhole intrinsics; depth is camera Z.
    Pinhole(Intrinsics),
    /// SAIL-VOS 3D (PSG4D-GTA): pixel → NDC (`x/(W−1)`) → camera through
    /// `P_inv` at the NDC depth of the metric depth, then to +Y down, +Z forward.
    SailVos {
        p: Mat4,
        p_inv: Mat4,
        width: u32,
        height: u32,
    },
}

/// A point cloud `M×6` (XYZ + RGB) with an entity label per point
/// (0 = void), structure of arrays.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    pub xyz: Vec<[f32; 3]>,
    pub rgb: Vec<[u8; 3]>,
    pub label: Vec<u32>,
}

impl PointCloud {
    pub fn len(&self) -> usize {
        self.xyz.len()
    }

    pub fn is_empty(&self) -> bool {
        self.xyz.is_empty()
    }
}

/// Errors of point-cloud conversion.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CloudError {
    #[error("max depth must be positive and finite, got {0}")]
    MaxDepth(f64),
    #[error("voxel size must be positive and finite, got {0}")]
    VoxelSize(f64),
    #[error("buffer sizes differ: {depth} depth values, {rgb} RGB bytes, {labels} labels for {pixels} pixels")]
    Sizes {
        depth: usize,
        rgb: usize,
        labels: usize,
        pixels: usize,
    },
    #[error("non-finite depth {value} at pixel ({x}, {y})")]
    NonFinite { value: f32, x: u32, y: u32 },
}

/// Back-projects every pixel with a depth in `(0, max_depth)` (0 means
/// missing). `rgb` is row-major RGB bytes, `labels` the panoptic id per
/// pixel (empty slice: all void). Camera coordinates (+X right, +Y down,
/// +Z forward) unless `camera_to_world` is given.
pub fn back_project(
    proj: &Projection,
    depth: &[f32],
    rgb: &[u8],
    labels: &[u32],
    max_depth: f64,
    camera_to_world: Option<&Mat4>,
) -> Result<PointCloud, CloudError> {
    if !(max_depth.is_finite() && max_depth > 0.0) {
        return Err(CloudError::MaxDepth(max_depth));
    }
    let (w, h) = image_size(proj);
    let n = (w as usize) * (h as usize);
    if depth.len() != n || rgb.len() != 3 * n || (!labels.is_empty() && labels.len() != n) {
        return Err(CloudError::Sizes {
            depth: depth.len(),
            rgb: rgb.len(),
            labels: labels.len(),
            pixels: n,
        });
    }
    let (ax, ay) = ray_slopes(proj);
    let max = max_depth as f32;
    let mut xyz: Vec<[f32; 3]> = Vec::with_capacity(n);
    let mut col: Vec<[u8; 3]> = Vec::with_capacity(n);
    let mut lab: Vec<u32> = Vec::with_capacity(n);
    let mut k = 0usize;
    {
        let (px, pc, pl) = (
            xyz.spare_capacity_mut(),
            col.spare_capacity_mut(),
            lab.spare_capacity_mut(),
        );
        for (v, row) in depth.chunks_exact(w as usize).enumerate() {
            let yv = ay[v];
            let base = v * w as usize;
            for (u, &z) in row.iter().enumerate() {
                if z > 0.0 && z < max {
                    let i = base + u;
                    px[k].write([z * ax[u], z * yv, z]);
                    pc[k].write([rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]]);
                    pl[k].write(if labels.is_empty() { 0 } else { labels[i] });
                    k += 1;
                } else if !z.is_finite() {
                    return Err(CloudError::NonFinite {
                        value: z,
                        x: u as u32,
                        y: v as u32,
                    });
                }
            }
        }
    }
    // SAFETY: the first `k` elements of each vector's spare capacity were
    // written above (k ≤ n = capacity), and the element types are plain data.
    unsafe {
        xyz.set_len(k);
        col.set_len(k);
        lab.set_len(k);
    }
    let mut out = PointCloud {
        xyz,
        rgb: col,
        label: lab,
    };
    if let Some(m) = camera_to_world {
        for p in out.xyz.iter_mut() {
            let q = transform_point(m, [p[0] as f64, p[1] as f64, p[2] as f64]);
            *p = [q[0] as f32, q[1] as f32, q[2] as f32];
        }
    }
    Ok(out)
}

/// `(width, height)` of a projection's image.
pub fn image_size(proj: &Projection) -> (u32, u32) {
    match proj {
        Projection::Pinhole(k) => (k.width, k.height),
        Projection::SailVos { width, height, .. } => (*width, *height),
    }
}

/// Per-column and per-row ray slopes: a pixel `(u, v)` at depth `z` is
/// `(z·ax[u], z·ay[v], z)` in camera coordinates.
pub fn ray_slopes(proj: &Projection) -> (Vec<f32>, Vec<f32>) {
    let (w, h) = image_size(proj);
    match proj {
        Projection::Pinhole(k) => (
            (0..w).map(|u| ((u as f64 - k.cx) / k.fx) as f32).collect(),
            (0..h).map(|v| ((v as f64 - k.cy) / k.fy) as f32).collect(),
        ),
        Projection::SailVos {
            p,
            p_inv,
            width,
            height,
        } => {
            // Rays through P_inv are linear in NDC x and y, so slopes per
            // column and row are exact; z = 1 m picks the NDC depth.
            let zn = sailvos::camera_to_ndc(p, [0.0, 0.0, -1.0])[2];
            let ray = |xn: f64, yn: f64| {
                let c = sailvos::ndc_to_camera(p_inv, [xn, yn, zn]);
                (c[0] / -c[2], -c[1] / -c[2])
            };
            (
                (0..w)
                    .map(|u| {
                        ray(sailvos::pixel_to_ndc(u as f64, 0.0, *width, *height).0, 0.0).0 as f32
                    })
                    .collect(),
                (0..h)
                    .map(|v| {
                        ray(0.0, sailvos::pixel_to_ndc(0.0, v as f64, *width, *height).1).1 as f32
                    })
                    .collect(),
            )
        }
    }
}

/// Mean camera-frame position of the pixels of each label `1..=n` with a
/// depth in `(0, max_depth)`; `None` for a label with no such pixel.
/// `labels` and `depth` are row-major at the projection's size.
pub fn label_centroids(
    proj: &Projection,
    depth: &[f32],
    labels: &[u32],
    n: usize,
    max_depth: f64,
) -> Result<Vec<Option<[f64; 3]>>, CloudError> {
    let (w, h) = image_size(proj);
    let pixels = (w as usize) * (h as usize);
    if depth.len() != pixels || labels.len() != pixels {
        return Err(CloudError::Sizes {
            depth: depth.len(),
            rgb: 0,
            labels: labels.len(),
            pixels,
        });
    }
    let (ax, ay) = ray_slopes(proj);
    let mut sum = vec![[0f64; 4]; n + 1];
    for (i, (&z, &l)) in depth.iter().zip(labels).enumerate() {
        if !z.is_finite() {
            return Err(CloudError::NonFinite {
                value: z,
                x: (i % w as usize) as u32,
                y: (i / w as usize) as u32,
            });
        }
        let l = l as usize;
        if l == 0 || l > n || !(z > 0.0 && (z as f64) < max_depth) {
            continue;
        }
        let (u, v) = (i % w as usize, i / w as usize);
        let s = &mut sum[l];
        s[0] += (z * ax[u]) as f64;
        s[1] += (z * ay[v]) as f64;
        s[2] += z as f64;
        s[3] += 1.0;
    }
    Ok(sum[1..]
        .iter()
        .map(|s| (s[3] > 0.0).then(|| [s[0] / s[3], s[1] / s[3], s[2] / s[3]]))
        .collect())
}

/// Voxel-grid downsampling: one point per occupied voxel of edge `size`,
/// at the mean position with the mean colour and the majority label (ties
/// to the smaller id). Output sorted by voxel (x, then y, then z index).
pub fn voxel_downsample(cloud: &PointCloud, size: f64) -> Result<PointCloud, CloudError> {
    if !(size.is_finite() && size > 0.0) {
        return Err(CloudError::VoxelSize(size));
    }
    #[derive(Default)]
    struct Acc {
        xyz: [f64; 3],
        rgb: [u64; 3],
        n: u64,
        labels: BTreeMap<u32, u64>,
    }
    let mut grid: BTreeMap<[i64; 3], Acc> = BTreeMap::new();
    for i in 0..cloud.len() {
        let p = cloud.xyz[i];
        let key = [0, 1, 2].map(|k| (p[k] as f64 / size).floor() as i64);
        let a = grid.entry(key).or_default();
        for (k, &pk) in p.iter().enumerate() {
            a.xyz[k] += pk as f64;
            a.rgb[k] += cloud.rgb[i][k] as u64;
        }
        a.n += 1;
        *a.labels.entry(cloud.label[i]).or_default() += 1;
    }
    let mut out = PointCloud::default();
    for a in grid.values() {
        let n = a.n as f64;
        out.xyz.push(a.xyz.map(|v| (v / n) as f32));
        out.rgb.push(a.rgb.map(|v| ((v as f64 / n).round()) as u8));
        let mut best = (0u32, 0u64);
        for (&l, &c) in &a.labels {
            if c > best.1 {
                best = (l, c);
            }
        }
        out.label.push(best.0);
    }
    Ok(out)
}

/// A binary little-endian PLY: `x y z` float, `red green blue` uchar,
/// `entity` int — readable by MeshLab, CloudCompare and Open3D.
pub fn ply_bytes(cloud: &PointCloud) -> Vec<u8> {
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment psg4d point cloud (camera or world metres; entity = panoptic id, 0 = void)\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty int entity\nend_header\n",
        cloud.len()
    );
    let mut out = Vec::with_capacity(header.len() + cloud.len() * 19);
    out.extend_from_slice(header.as_bytes());
    for i in 0..cloud.len() {
        for v in cloud.xyz[i] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&cloud.rgb[i]);
        out.extend_from_slice(&(cloud.label[i] as i32).to_le_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> Intrinsics {
        Intrinsics {
            fx: 80.0,
            fy: 70.0,
            cx: 15.5,
            cy: 11.5,
            width: 32,
            height: 24,
        }
    }

    #[test]
    fn back_projected_points_reproject_to_their_pixels() {
        let k = k();
        let depth: Vec<f32> = (0..32 * 24).map(|i| 1.0 + (i % 7) as f32 * 0.25).collect();
        let rgb: Vec<u8> = (0..32 * 24 * 3).map(|i| (i % 251) as u8).collect();
        let labels: Vec<u32> = (0..32 * 24).map(|i| (i % 5) as u32).collect();
        let c = back_project(&Projection::Pinhole(k), &depth, &rgb, &labels, 10.0, None).unwrap();
        assert_eq!(c.len(), 32 * 24);
        for (i, p) in c.xyz.iter().enumerate() {
            let uv = k.project([p[0] as f64, p[1] as f64, p[2] as f64]);
            assert!(
                (uv[0] - (i % 32) as f64).abs() < 1e-4 && (uv[1] - (i / 32) as f64).abs() < 1e-4,
                "point {i} -> {uv:?}"
            );
            assert_eq!(p[2], depth[i]);
            assert_eq!(c.rgb[i], [rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]]);
            assert_eq!(c.label[i], labels[i]);
        }
    }

    #[test]
    fn label_centroids_are_the_means_of_the_back_projected_points() {
        let k = k();
        let mut depth: Vec<f32> = (0..32 * 24).map(|i| 1.0 + (i % 7) as f32 * 0.25).collect();
        depth[3] = 0.0; // missing: left out
        let labels: Vec<u32> = (0..32 * 24).map(|i| (i % 5) as u32).collect();
        let proj = Projection::Pinhole(k);
        let c = back_project(&proj, &depth, &vec![0; 32 * 24 * 3], &labels, 10.0, None).unwrap();
        // Label 5 has no pixel; label 0 (void) is never averaged.
        let got = label_centroids(&proj, &depth, &labels, 5, 10.0).unwrap();
        assert_eq!(got.len(), 5);
        assert_eq!(got[4], None);
        for l in 1..5u32 {
            let pts: Vec<[f32; 3]> = (0..c.len())
                .filter(|&i| c.label[i] == l)
                .map(|i| c.xyz[i])
                .collect();
            let g = got[l as usize - 1].unwrap();
            for a in 0..3 {
                let mean = pts.iter().map(|p| p[a] as f64).sum::<f64>() / pts.len() as f64;
                assert!(
                    (g[a] - mean).abs() < 1e-5,
                    "label {l} axis {a}: {} vs {mean}",
                    g[a]
                );
            }
        }
        assert_eq!(
            label_centroids(&proj, &depth[1..], &labels, 5, 10.0),
            Err(CloudError::Sizes {
                depth: 767,
                rgb: 0,
                labels: 768,
                pixels: 768
            })
        );
    }

    #[test]
    fn a_plane_at_known_depth_lands_at_that_depth_in_both_conventions() {
        let k = k();
        let depth = vec![3.5f32; 32 * 24];
        let rgb = vec![0u8; 32 * 24 * 3];
        let c = back_project(&Projection::Pinhole(k), &depth, &rgb, &[], 10.0, None).unwrap();
        assert!(c.xyz.iter().all(|p| p[2] == 3.5));
        // SAIL-VOS: the same plane through P, read back through P_inv.
        let p = sailvos::perspective(80.0, 70.0, 32, 24, 0.1, 100.0);
        let p_inv = crate::invert(&p).unwrap();
        let proj = Projection::SailVos {
            p,
            p_inv,
            width: 32,
            height: 24,
        };
        let c = back_project(&proj, &depth, &rgb, &[], 10.0, None).unwrap();
        for (i, q) in c.xyz.iter().enumerate() {
            assert!((q[2] - 3.5).abs() < 1e-5);
            // And the point is on that pixel's NDC ray.
            let (xn, yn) = sailvos::pixel_to_ndc((i % 32) as f64, (i / 32) as f64, 32, 24);
            let ndc = sailvos::camera_to_ndc(&p, [q[0] as f64, -q[1] as f64, -q[2] as f64]);
            assert!(
                (ndc[0] - xn).abs() < 1e-5 && (ndc[1] - yn).abs() < 1e-5,
                "pixel {i}"
            );
        }
    }

    #[test]
    fn max_depth_missing_values_and_bad_input() {
        let k = k();
        let mut depth = vec![2.0f32; 32 * 24];
        depth[0] = 0.0;
        depth[1] = 12.0;
        let rgb = vec![0u8; 32 * 24 * 3];
        let c = back_project(&Projection::Pinhole(k), &depth, &rgb, &[], 10.0, None).unwrap();
        assert_eq!(c.len(), 32 * 24 - 2);
        assert_eq!(
            back_project(&Projection::Pinhole(k), &depth, &rgb, &[], 0.0, None).unwrap_err(),
            CloudError::MaxDepth(0.0)
        );
        depth[40] = f32::NAN;
        assert_eq!(
            back_project(&Projection::Pinhole(k), &depth, &rgb, &[], 10.0, None)
                .unwrap_err()
                .to_string(),
            "non-finite depth NaN at pixel (8, 1)"
        );
        assert!(matches!(
            back_project(&Projection::Pinhole(k), &depth[1..], &rgb, &[], 10.0, None),
            Err(CloudError::Sizes { .. })
        ));
    }

    #[test]
    fn voxels_average_colour_and_vote_labels() {
        let cloud = PointCloud {
            xyz: vec![
                [0.01, 0.01, 0.01],
                [0.02, 0.03, 0.04],
                [0.09, 0.0, 0.0],
                [0.15, 0.0, 0.0],
            ],
            rgb: vec![[10, 20, 30], [20, 40, 60], [30, 0, 0], [1, 2, 3]],
            label: vec![7, 3, 3, 9],
        };
        let d = voxel_downsample(&cloud, 0.1).unwrap();
        assert_eq!(d.len(), 2);
        assert_eq!(d.rgb[0], [20, 20, 30]);
        assert_eq!(d.label, vec![3, 9]);
        assert!((d.xyz[0][0] - 0.04).abs() < 1e-6);
        // A tie goes to the smaller id.
        let tie = PointCloud {
            xyz: vec![[0.0; 3], [0.0; 3]],
            rgb: vec![[0; 3]; 2],
            label: vec![8, 2],
        };
        assert_eq!(voxel_downsample(&tie, 1.0).unwrap().label, vec![2]);
    }

    #[test]
    fn ply_header_and_record_layout() {
        let c = PointCloud {
            xyz: vec![[1.0, -2.0, 0.5]],
            rgb: vec![[1, 2, 3]],
            label: vec![42],
        };
        let b = ply_bytes(&c);
        let text = String::from_utf8_lossy(&b);
        assert!(text.starts_with("ply\nformat binary_little_endian 1.0\n"));
        assert!(text.contains("element vertex 1\n"));
        let body = &b[b.len() - 19..];
        assert_eq!(&body[0..4], &1.0f32.to_le_bytes());
        assert_eq!(&body[4..8], &(-2.0f32).to_le_bytes());
        assert_eq!(&body[12..15], &[1, 2, 3]);
        assert_eq!(&body[15..19], &42i32.to_le_bytes());
    }
}
