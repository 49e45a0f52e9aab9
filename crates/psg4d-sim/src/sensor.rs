//! A depth-sensor model for the written depth: noise growing with the
//! square of the distance, disparity quantisation, missing values at depth
//! edges and beyond the sensor's range. Deterministic per (seed, frame, pixel).

use super::math::hash01;
use super::SensorModel;

/// Presets' default sensor: a structured-light camera (HOI) or a stereo rig (GTA).
pub fn default_model(preset: super::Preset) -> SensorModel {
    match preset {
        super::Preset::Hoi => SensorModel {
            noise_at_1m: 0.0015,
            max_range: 4.0,
            edge_jump: 0.06,
            disparity_step: 0.002,
        },
        super::Preset::Gta => SensorModel {
            noise_at_1m: 0.002,
            max_range: 60.0,
            edge_jump: 0.08,
            disparity_step: 0.0005,
        },
    }
}

/// The depth a sensor would report for exact depth `depth` (row-major, 0 = nothing).
pub fn apply(
    m: &SensorModel,
    depth: &[f32],
    width: u32,
    height: u32,
    seed: u64,
    t: u32,
) -> Vec<f32> {
    let (w, h) = (width as usize, height as usize);
    let mut out = vec![0f32; depth.len()];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let z = depth[i] as f64;
            if z <= 0.0 || z > m.max_range {
                continue;
            }
            let mut edge = false;
            for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let zn = depth[ny as usize * w + nx as usize] as f64;
                if zn <= 0.0 || (zn - z).abs() > m.edge_jump * z {
                    edge = true;
                }
            }
            if edge {
                continue;
            }
            let key = seed ^ ((t as u64) << 40);
            let u1 = hash01(key, i as u64, 1).max(1e-12);
            let u2 = hash01(key, i as u64, 2);
            let n = (-2.0 * libm::log(u1)).sqrt() * libm::cos(std::f64::consts::TAU * u2);
            let noisy = z + m.noise_at_1m * z * z * n;
            let d = 1.0 / noisy.max(1e-3);
            let dq = (d / m.disparity_step).round() * m.disparity_step;
            if dq > 0.0 {
                out[i] = (1.0 / dq) as f32;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn far_and_edge_pixels_go_missing_and_noise_grows_with_depth() {
        let m = default_model(crate::Preset::Hoi);
        // A 6×1 row: near plane, a jump, a far plane, beyond range.
        let depth = [1.0f32, 1.0, 1.0, 3.0, 3.0, 5.0];
        let out = apply(&m, &depth, 6, 1, 7, 0);
        assert_eq!(out[2], 0.0, "edge before the jump");
        assert_eq!(out[3], 0.0, "edge after the jump");
        assert_eq!(out[5], 0.0, "beyond max range");
        assert!((out[0] - 1.0).abs() < 0.01 && out[0] > 0.0);
        assert_eq!(apply(&m, &depth, 6, 1, 7, 0), out, "deterministic");
        // Over many pixels, the spread at 3 m is about 9× the spread at 1 m.
        let spread = |z: f32| {
            let d = vec![z; 4096];
            let o = apply(
                &SensorModel {
                    disparity_step: 1e-9,
                    ..m
                },
                &d,
                64,
                64,
                3,
                1,
            );
            let v: Vec<f64> = o
                .iter()
                .filter(|&&x| x > 0.0)
                .map(|&x| (x - z) as f64)
                .collect();
            (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
        };
        let ratio = spread(3.0) / spread(1.0);
        assert!((7.5..10.5).contains(&ratio), "{ratio}");
    }
}
