//! Camera geometry for psg4d: pinhole intrinsics, 4×4 transforms, and the
//! SAIL-VOS 3D (PSG4D-GTA) NDC depth convention (`docs/formats.md` §1).
//!
//! Not for image or file I/O (`psg4d-data`) nor tensors (`psg4d-model`).

pub mod cloud;

pub use cloud::{
    back_project, label_centroids, ply_bytes, ray_slopes, voxel_downsample, CloudError, PointCloud,
    Projection,
};
use serde::{Deserialize, Serialize};

/// A 4×4 matrix, `m[row][col]`.
pub type Mat4 = [[f64; 4]; 4];

/// The identity transform.
pub const IDENTITY: Mat4 = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

/// Pinhole intrinsics in pixels for an image of `width × height`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Intrinsics {
    /// From a row-major 3×3 matrix `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`.
    pub fn from_matrix(k: [[f64; 3]; 3], width: u32, height: u32) -> Self {
        Intrinsics {
            fx: k[0][0],
            fy: k[1][1],
            cx: k[0][2],
            cy: k[1][2],
            width,
            height,
        }
    }

    /// Camera-space point (+Z forward, +X right, +Y down) of pixel `(u, v)`
    /// at metric depth `z`.
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> [f64; 3] {
        [(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z]
    }

    /// Pixel coordinates of a camera-space point (+Z forward).
    pub fn project(&self, p: [f64; 3]) -> [f64; 2] {
        [
            self.fx * p[0] / p[2] + self.cx,
            self.fy * p[1] / p[2] + self.cy,
        ]
    }
}

/// Matrix product `a · b`.
pub fn mat_mul(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut out = [[0.0; 4]; 4];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, cell) in row.iter_mut().enumerate() {
            *cell = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

/// General 4×4 inverse by Gauss–Jordan elimination with partial pivoting;
/// `None` when the matrix is singular.
pub fn invert(m: &Mat4) -> Option<Mat4> {
    let mut a = *m;
    let mut inv = IDENTITY;
    for col in 0..4 {
        let pivot = (col..4).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, pivot);
        inv.swap(col, pivot);
        let p = a[col][col];
        for k in 0..4 {
            a[col][k] /= p;
            inv[col][k] /= p;
        }
        for row in 0..4 {
            if row != col {
                let f = a[row][col];
                for k in 0..4 {
                    a[row][k] -= f * a[col][k];
                    inv[row][k] -= f * inv[col][k];
                }
            }
        }
    }
    Some(inv)
}

/// Applies a transform to a point with column vectors (`M · [p, 1]`).
pub fn transform_point(m: &Mat4, p: [f64; 3]) -> [f64; 3] {
    let v = [p[0], p[1], p[2], 1.0];
    let mut out = [0.0; 4];
    for (i, o) in out.iter_mut().enumerate() {
        *o = (0..4).map(|k| m[i][k] * v[k]).sum();
    }
    [out[0] / out[3], out[1] / out[3], out[2] / out[3]]
}

/// The SAIL-VOS 3D conventions used by PSG4D-GTA (`docs/formats.md` §1):
/// row-vector matrices, scaled NDC depth, camera looking down −Z.
pub mod sailvos {
    use super::{Intrinsics, Mat4};

    /// NDC depth from the stored depth value: `depth / 6 − 4e−5`.
    pub fn ndc_depth(stored: f64) -> f64 {
        stored / 6.0 - 4e-5
    }

    /// Stored depth value for an NDC depth (inverse of [`ndc_depth`]).
    pub fn stored_depth(z_ndc: f64) -> f64 {
        (z_ndc + 4e-5) * 6.0
    }

    /// NDC x, y of pixel `(x, y)` in a `width × height` image.
    pub fn pixel_to_ndc(x: f64, y: f64, width: u32, height: u32) -> (f64, f64) {
        (
            2.0 * x / (width as f64 - 1.0) - 1.0,
            1.0 - 2.0 * y / (height as f64 - 1.0),
        )
    }

    /// Camera coordinates (−Z forward) of an NDC point: `[x, y, z, 1] @ P_inv`,
    /// divided by the last component.
    pub fn ndc_to_camera(p_inv: &Mat4, ndc: [f64; 3]) -> [f64; 3] {
        let v = [ndc[0], ndc[1], ndc[2], 1.0];
        let mut out = [0.0; 4];
        for (j, o) in out.iter_mut().enumerate() {
            *o = (0..4).map(|k| v[k] * p_inv[k][j]).sum();
        }
        [out[0] / out[3], out[1] / out[3], out[2] / out[3]]
    }

    /// NDC of a camera point: `[x, y, z, 1] @ P`, divided by the last component.
    pub fn camera_to_ndc(p: &Mat4, cam: [f64; 3]) -> [f64; 3] {
        ndc_to_camera(p, cam)
    }

    /// Metric depth (distance along the viewing axis, metres) of pixel
    /// `(x, y)` with stored depth `stored`.
    pub fn metric_depth(p_inv: &Mat4, x: f64, y: f64, stored: f64, width: u32, height: u32) -> f64 {
        let (xn, yn) = pixel_to_ndc(x, y, width, height);
        -ndc_to_camera(p_inv, [xn, yn, ndc_depth(stored)])[2]
    }

    /// Pinhole intrinsics implied by a projection matrix: `fx = (W/2)·P[0][0]`,
    /// `fy = (H/2)·P[1][1]`, principal point at the image centre.
    pub fn intrinsics(p: &Mat4, width: u32, height: u32) -> Intrinsics {
        Intrinsics {
            fx: width as f64 / 2.0 * p[0][0],
            fy: height as f64 / 2.0 * p[1][1],
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
            width,
            height,
        }
    }

    /// A row-vector OpenGL-style perspective projection (camera looks down
    /// −Z, NDC z in [−1, 1] is flipped to [1, 0] by reversed depth as RAGE
    /// does), for tests and synthetic data.
    pub fn perspective(fx: f64, fy: f64, width: u32, height: u32, near: f64, far: f64) -> Mat4 {
        let sx = 2.0 * fx / width as f64;
        let sy = 2.0 * fy / height as f64;
        // Reversed-Z: near -> 1, far -> 0, as the game engine stores it.
        let a = near / (far - near);
        let b = far * near / (far - near);
        // Row-vector form: ndc = [x, y, z, 1] @ P, w = -z.
        [
            [sx, 0.0, 0.0, 0.0],
            [0.0, sy, 0.0, 0.0],
            [0.0, 0.0, a, -1.0],
            [0.0, 0.0, b, 0.0],
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pinhole_round_trip() {
        let k = Intrinsics::from_matrix(
            [[100.0, 0.0, 80.0], [0.0, 110.0, 60.0], [0.0, 0.0, 1.0]],
            160,
            120,
        );
        let p = k.back_project(13.0, 101.0, 2.5);
        let uv = k.project(p);
        assert!((uv[0] - 13.0).abs() < 1e-12 && (uv[1] - 101.0).abs() < 1e-12);
        assert_eq!(p[2], 2.5);
    }

    #[test]
    fn inverse_of_a_rigid_transform() {
        let m: Mat4 = [
            [0.0, -1.0, 0.0, 1.0],
            [1.0, 0.0, 0.0, 2.0],
            [0.0, 0.0, 1.0, 3.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let inv = invert(&m).unwrap();
        let id = mat_mul(&m, &inv);
        for (i, row) in id.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                assert!((v - IDENTITY[i][j]).abs() < 1e-12);
            }
        }
        assert_eq!(transform_point(&m, [1.0, 0.0, 0.0]), [1.0, 3.0, 3.0]);
        assert!(invert(&[[0.0; 4]; 4]).is_none());
    }

    #[test]
    fn sailvos_plane_at_known_depth_round_trips() {
        let (w, h) = (64, 48);
        let p = sailvos::perspective(50.0, 50.0, w, h, 0.1, 100.0);
        let p_inv = invert(&p).unwrap();
        for &(x, y) in &[(0.0, 0.0), (31.5, 23.5), (63.0, 47.0), (10.0, 40.0)] {
            // A fronto-parallel plane 7.25 m in front of the camera.
            let (xn, yn) = sailvos::pixel_to_ndc(x, y, w, h);
            let cam_dir = sailvos::ndc_to_camera(&p_inv, [xn, yn, 0.5]);
            let scale = 7.25 / -cam_dir[2];
            let cam = [cam_dir[0] * scale, cam_dir[1] * scale, -7.25];
            let ndc = sailvos::camera_to_ndc(&p, cam);
            let stored = sailvos::stored_depth(ndc[2]);
            let d = sailvos::metric_depth(&p_inv, x, y, stored, w, h);
            assert!((d - 7.25).abs() < 1e-5, "depth {d} at ({x}, {y})");
            let back = sailvos::ndc_to_camera(&p_inv, ndc);
            for k in 0..3 {
                assert!((back[k] - cam[k]).abs() < 1e-5);
            }
        }
        let k = sailvos::intrinsics(&p, w, h);
        assert_eq!((k.fx, k.fy), (50.0, 50.0));
    }
}
