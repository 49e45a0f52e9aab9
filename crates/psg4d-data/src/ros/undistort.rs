//! Undistortion of frames recorded with a `CameraInfo` whose distortion
//! model is `plumb_bob` (k1, k2, p1, p2, k3) or `rational_polynomial`
//! (k1, k2, p1, p2, k3, k4, k5, k6), as OpenCV's `initUndistortRectifyMap`
//! with the same `K` for the output: for every output pixel, the
//! normalised ray `(x, y) = ((u − cx) / fx, (v − cy) / fy)` is distorted,
//!
//! ```text
//! r² = x² + y²,  s = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)
//! x' = x s + 2 p1 x y + p2 (r² + 2 x²),  y' = y s + p1 (r² + 2 y²) + 2 p2 x y
//! ```
//!
//! and the recorded image is sampled at `(fx x' + cx, fy y' + cy)`: colour
//! bilinearly, depth at the nearest pixel (depths are not blended across
//! edges). Samples outside the image are black, or no depth.

use crate::frame::{DepthMap, RgbImage};
use psg4d_geometry::Intrinsics;

/// A distortion model and its coefficients, `[k1, k2, p1, p2, k3, k4, k5, k6]`
/// (zero where the model has fewer).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Distortion {
    pub k: [f64; 8],
}

impl Distortion {
    /// From a `CameraInfo`'s model and `d`; `Ok(None)` when every
    /// coefficient is zero; an error for a model psg4d does not undo.
    pub fn from_camera_info(model: &str, d: &[f64]) -> Result<Option<Self>, String> {
        if d.iter().all(|&x| x == 0.0) {
            return Ok(None);
        }
        let n = match model {
            "plumb_bob" => 5,
            "rational_polynomial" => 8,
            m => {
                return Err(format!(
                    "distortion model {m:?} with non-zero coefficients: psg4d undistorts plumb_bob and rational_polynomial only"
                ))
            }
        };
        if d.len() < n {
            return Err(format!(
                "distortion model {model:?} needs {n} coefficients, the CameraInfo has {}",
                d.len()
            ));
        }
        let mut k = [0.0; 8];
        k[..n].copy_from_slice(&d[..n]);
        Ok(Some(Distortion { k }))
    }

    /// Where the ray of normalised `(x, y)` lands in the distorted image,
    /// normalised.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3, k4, k5, k6] = self.k;
        let r2 = x * x + y * y;
        let (r4, r6) = (r2 * r2, r2 * r2 * r2);
        let s = (1.0 + k1 * r2 + k2 * r4 + k3 * r6) / (1.0 + k4 * r2 + k5 * r4 + k6 * r6);
        (
            x * s + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * s + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }
}

/// The source position of every output pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Remap {
    pub width: u32,
    pub height: u32,
    /// Row-major `(x, y)` in the recorded image, pixels.
    pub src: Vec<(f32, f32)>,
}

impl Remap {
    pub fn new(k: &Intrinsics, d: &Distortion) -> Self {
        let mut src = Vec::with_capacity(k.width as usize * k.height as usize);
        for v in 0..k.height {
            for u in 0..k.width {
                let (x, y) = ((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy);
                let (xd, yd) = d.distort(x, y);
                src.push(((k.fx * xd + k.cx) as f32, (k.fy * yd + k.cy) as f32));
            }
        }
        Remap {
            width: k.width,
            height: k.height,
            src,
        }
    }

    /// Bilinear resampling of the colour (black outside).
    pub fn rgb(&self, img: &RgbImage) -> RgbImage {
        let (w, h) = img.dimensions();
        let raw = img.as_raw();
        let mut out = vec![0u8; self.src.len() * 3];
        for (i, &(x, y)) in self.src.iter().enumerate() {
            let (x0, y0) = (x.floor(), y.floor());
            let (fx, fy) = (x - x0, y - y0);
            let mut acc = [0f32; 3];
            for (dx, dy, wgt) in [
                (0, 0, (1.0 - fx) * (1.0 - fy)),
                (1, 0, fx * (1.0 - fy)),
                (0, 1, (1.0 - fx) * fy),
                (1, 1, fx * fy),
            ] {
                let (px, py) = (x0 as i64 + dx, y0 as i64 + dy);
                if px < 0 || py < 0 || px >= w as i64 || py >= h as i64 || wgt == 0.0 {
                    continue;
                }
                let at = (py as usize * w as usize + px as usize) * 3;
                for c in 0..3 {
                    acc[c] += wgt * raw[at + c] as f32;
                }
            }
            for c in 0..3 {
                out[i * 3 + c] = acc[c].round().clamp(0.0, 255.0) as u8;
            }
        }
        RgbImage::from_raw(self.width, self.height, out).unwrap_or_default()
    }

    /// Nearest-pixel resampling of the depth (none outside).
    pub fn depth(&self, d: &DepthMap) -> DepthMap {
        let metres = self
            .src
            .iter()
            .map(|&(x, y)| {
                let (px, py) = (x.round() as i64, y.round() as i64);
                if px < 0 || py < 0 || px >= d.width as i64 || py >= d.height as i64 {
                    0.0
                } else {
                    d.metres[py as usize * d.width as usize + px as usize]
                }
            })
            .collect();
        DepthMap {
            width: self.width,
            height: self.height,
            metres,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_coefficients_are_no_distortion_and_unknown_models_are_refused() {
        assert_eq!(
            Distortion::from_camera_info("plumb_bob", &[0.0; 5]),
            Ok(None)
        );
        assert_eq!(
            Distortion::from_camera_info("equidistant", &[0.1, 0.0, 0.0, 0.0]),
            Err("distortion model \"equidistant\" with non-zero coefficients: psg4d undistorts plumb_bob and rational_polynomial only".into())
        );
        let d = Distortion::from_camera_info("plumb_bob", &[-0.1, 0.02, 0.001, -0.002, 0.0])
            .unwrap()
            .unwrap();
        // The centre ray stays; a ray at x = 0.5 moves in by the radial term.
        assert_eq!(d.distort(0.0, 0.0), (0.0, 0.0));
        let (x, y) = d.distort(0.5, 0.0);
        let s = 1.0 - 0.1 * 0.25 + 0.02 * 0.0625;
        assert!((x - (0.5 * s + (-0.002) * (0.25 + 0.5))).abs() < 1e-15);
        assert!((y - 0.001 * 0.25).abs() < 1e-15);
    }
}
