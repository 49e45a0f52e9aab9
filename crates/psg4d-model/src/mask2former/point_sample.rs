//! Mask2Former's point supervision: bilinear sampling of a map at
//! continuous points, with the semantics of PyTorch's `grid_sample`
//! (`align_corners = false`, zeros outside the map), and the points it
//! samples at — uniform for the matcher, importance-sampled (the most
//! uncertain of an oversampled set, plus uniform ones) for the losses.
//!
//! Points are `(x, y)` in `[0, 1]` of the map's width and height, so one set
//! of points addresses a mask at any resolution: the network's logits at
//! 1/4 of the frame and the ground truth at the frame's own size.
//! Sampling is a sum of four weighted gathers, so its gradient with
//! respect to the map comes from candle's autograd (the points are
//! constants).

use candle_core::{DType, Result, Tensor};
use psg4d_core::Rng;

/// A point `(x, y)` in `[0, 1]²`.
pub type Point = [f32; 2];

/// The four neighbours of each point on an `h × w` grid and their
/// bilinear weights (0 for a neighbour outside the map, whose index is
/// clamped so the gather stays in bounds).
fn corners(points: &[Point], h: usize, w: usize) -> [(Vec<u32>, Vec<f32>); 4] {
    let mut out: [(Vec<u32>, Vec<f32>); 4] = Default::default();
    for &[x, y] in points {
        // grid_sample, align_corners = false: pixel centres at (i + 0.5) / w.
        let px = x * w as f32 - 0.5;
        let py = y * h as f32 - 0.5;
        let (x0, y0) = (px.floor(), py.floor());
        let (fx, fy) = (px - x0, py - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        for (k, (dx, dy, wt)) in [
            (0, 0, (1.0 - fx) * (1.0 - fy)),
            (1, 0, fx * (1.0 - fy)),
            (0, 1, (1.0 - fx) * fy),
            (1, 1, fx * fy),
        ]
        .into_iter()
        .enumerate()
        {
            let (cx, cy) = (x0 + dx, y0 + dy);
            let inside = cx >= 0 && cy >= 0 && (cx as usize) < w && (cy as usize) < h;
            let idx = if inside {
                cy as usize * w + cx as usize
            } else {
                0
            };
            out[k].0.push(idx as u32);
            out[k].1.push(if inside { wt } else { 0.0 });
        }
    }
    out
}

/// Samples `map` (`C×H×W`) at `points`: `C×P`, differentiable in `map`.
pub fn point_sample(map: &Tensor, points: &[Point]) -> Result<Tensor> {
    let (c, h, w) = map.dims3()?;
    let dev = map.device();
    let flat = map.reshape((c, h * w))?;
    let mut sum: Option<Tensor> = None;
    for (idx, wt) in corners(points, h, w) {
        let n = idx.len();
        let idx = Tensor::from_vec(idx, n, dev)?;
        let wt = Tensor::from_vec(wt, (1, n), dev)?.to_dtype(map.dtype())?;
        let term = flat.index_select(&idx, 1)?.broadcast_mul(&wt)?;
        sum = Some(match sum {
            Some(s) => (s + term)?,
            None => term,
        });
    }
    match sum {
        Some(s) => Ok(s),
        None => Tensor::zeros((c, 0), map.dtype(), dev),
    }
}

/// `n` points drawn uniformly from `[0, 1)²`.
pub fn uniform_points(n: usize, rng: &mut Rng) -> Vec<Point> {
    (0..n).map(|_| [rng.f() as f32, rng.f() as f32]).collect()
}

/// Mask2Former's importance sampling for the mask losses, per mask of
/// `logits` (`M×H×W`): `oversample · n` uniform candidates, of which the
/// `importance · n` most uncertain (logit closest to 0, bilinearly
/// sampled) are kept, plus uniform points to make `n`.
pub fn importance_points(
    logits: &Tensor,
    n: usize,
    oversample: f32,
    importance: f32,
    rng: &mut Rng,
) -> Result<Vec<Vec<Point>>> {
    let (m, _, _) = logits.dims3()?;
    let candidates = ((n as f32 * oversample).ceil() as usize).max(n);
    let keep = ((n as f32 * importance).round() as usize).min(n);
    let detached = logits.detach().to_dtype(DType::F32)?;
    let mut out = Vec::with_capacity(m);
    for i in 0..m {
        let cand = uniform_points(candidates, rng);
        let at: Vec<f32> = point_sample(&detached.narrow(0, i, 1)?, &cand)?
            .squeeze(0)?
            .to_vec1()?;
        let mut order: Vec<usize> = (0..candidates).collect();
        // Most uncertain first; ties keep the draw order.
        order.sort_by(|&a, &b| at[a].abs().total_cmp(&at[b].abs()).then(a.cmp(&b)));
        let mut pts: Vec<Point> = order[..keep].iter().map(|&k| cand[k]).collect();
        pts.extend(uniform_points(n - keep, rng));
        out.push(pts);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn map(c: usize, h: usize, w: usize) -> Tensor {
        let v: Vec<f32> = (0..c * h * w)
            .map(|i| (i as f32 * 0.37).sin() * 3.0)
            .collect();
        Tensor::from_vec(v, (c, h, w), &Device::Cpu).unwrap()
    }

    /// grid_sample (bilinear, align_corners = false, zeros padding) written
    /// out directly from its definition, one value at a time.
    fn reference(v: &[f32], h: usize, w: usize, [x, y]: Point) -> f32 {
        let px = x * w as f32 - 0.5;
        let py = y * h as f32 - 0.5;
        let at = |i: i64, j: i64| -> f32 {
            if i < 0 || j < 0 || i >= w as i64 || j >= h as i64 {
                0.0
            } else {
                v[j as usize * w + i as usize]
            }
        };
        let (i0, j0) = (px.floor() as i64, py.floor() as i64);
        let (a, b) = (px - px.floor(), py - py.floor());
        at(i0, j0) * (1.0 - a) * (1.0 - b)
            + at(i0 + 1, j0) * a * (1.0 - b)
            + at(i0, j0 + 1) * (1.0 - a) * b
            + at(i0 + 1, j0 + 1) * a * b
    }

    #[test]
    fn samples_as_grid_sample_does() {
        let (c, h, w) = (2, 5, 7);
        let m = map(c, h, w);
        let v: Vec<f32> = m.flatten_all().unwrap().to_vec1().unwrap();
        let points: Vec<Point> = vec![
            [0.5 / 7.0, 0.5 / 5.0], // exactly the first pixel centre
            [0.0, 0.0],             // a corner: a quarter of the first pixel
            [1.0, 1.0],             // the other corner
            [0.31, 0.77],
            [0.999, 0.01],
            [0.5, 0.5],
        ];
        let got: Vec<Vec<f32>> = point_sample(&m, &points).unwrap().to_vec2().unwrap();
        for ch in 0..c {
            for (k, &p) in points.iter().enumerate() {
                let want = reference(&v[ch * h * w..(ch + 1) * h * w], h, w, p);
                assert!(
                    (got[ch][k] - want).abs() < 1e-5,
                    "channel {ch} point {p:?}: {} vs {want}",
                    got[ch][k]
                );
            }
        }
        assert!((got[0][0] - v[0]).abs() < 1e-6);
        assert!((got[0][1] - 0.25 * v[0]).abs() < 1e-6);
        assert!((got[0][2] - 0.25 * v[h * w - 1]).abs() < 1e-6);
    }

    #[test]
    fn the_gradient_matches_finite_differences() {
        let (h, w) = (4, 6);
        let points: Vec<Point> = vec![[0.13, 0.42], [0.71, 0.05], [0.5, 0.97], [0.02, 0.61]];
        let base = map(1, h, w);
        let var = candle_core::Var::from_tensor(&base).unwrap();
        // A non-linear scalar of the samples: Σ_k (k + 1) · s_k².
        let loss = |t: &Tensor| -> Tensor {
            let s = point_sample(t, &points).unwrap();
            let k = Tensor::new(&[1f32, 2., 3., 4.], &Device::Cpu)
                .unwrap()
                .unsqueeze(0)
                .unwrap();
            (s.sqr().unwrap() * k).unwrap().sum_all().unwrap()
        };
        let grads = loss(var.as_tensor()).backward().unwrap();
        let g: Vec<f32> = grads
            .get(&var)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let v: Vec<f32> = base.flatten_all().unwrap().to_vec1().unwrap();
        let eps = 1e-2f32;
        for i in 0..h * w {
            let at = |d: f32| {
                let mut u = v.clone();
                u[i] += d;
                let t = Tensor::from_vec(u, (1, h, w), &Device::Cpu).unwrap();
                loss(&t).to_scalar::<f32>().unwrap()
            };
            let fd = (at(eps) - at(-eps)) / (2.0 * eps);
            assert!(
                (g[i] - fd).abs() < 1e-2 * (1.0 + fd.abs()),
                "cell {i}: {} vs {fd}",
                g[i]
            );
        }
        // Cells no point touches get no gradient; some cells get some.
        assert!(g.contains(&0.0) && g.iter().any(|&x| x != 0.0));
    }

    #[test]
    fn a_three_pixel_object_gets_loss_and_gradient_at_frame_resolution() {
        // A 3×3-pixel object in a 96×128 frame: at 1/4 resolution it is less
        // than one cell, but points sampled in the frame still hit it.
        let (h, w) = (96usize, 128usize);
        let mut gt = vec![0f32; h * w];
        for y in 40..43 {
            for x in 60..63 {
                gt[y * w + x] = 1.0;
            }
        }
        let gt = Tensor::from_vec(gt, (1, h, w), &Device::Cpu).unwrap();
        let logits = candle_core::Var::zeros((1, h / 4, w / 4), DType::F32, &Device::Cpu).unwrap();
        // Points inside the object (as importance sampling finds them).
        let pts: Vec<Point> = (0..9)
            .map(|k| {
                [
                    (60.5 + (k % 3) as f32) / w as f32,
                    (40.5 + (k / 3) as f32) / h as f32,
                ]
            })
            .collect();
        let target = point_sample(&gt, &pts).unwrap();
        assert_eq!(target.to_vec2::<f32>().unwrap()[0], vec![1.0; 9]);
        let pred = point_sample(logits.as_tensor(), &pts).unwrap();
        // BCE with logits at z = 0 against 1: log 2 per point.
        let bce = ((pred.neg().unwrap().exp().unwrap() + 1.0)
            .unwrap()
            .log()
            .unwrap())
        .mean_all()
        .unwrap();
        assert!((bce.to_scalar::<f32>().unwrap() - std::f32::consts::LN_2).abs() < 1e-6);
        let g = bce.backward().unwrap();
        let g = g.get(&logits).unwrap().abs().unwrap().sum_all().unwrap();
        assert!(g.to_scalar::<f32>().unwrap() > 0.1);
    }

    #[test]
    fn importance_points_go_where_the_logits_are_uncertain() {
        // Confident (|z| = 8) everywhere but the left quarter (z = 0).
        let (h, w) = (16usize, 16usize);
        let mut z = vec![8f32; h * w];
        for y in 0..h {
            for x in 0..w / 4 {
                z[y * w + x] = 0.0;
            }
        }
        let z = Tensor::from_vec(z, (1, h, w), &Device::Cpu).unwrap();
        let mut rng = Rng::new(7);
        let pts = importance_points(&z, 100, 3.0, 0.75, &mut rng).unwrap();
        assert_eq!((pts.len(), pts[0].len()), (1, 100));
        // The 75 kept first are the most uncertain of 300: all in the left
        // quarter (about 75 of 300 uniform candidates land there, and those
        // inside the border half-pixel still sample |z| < 8).
        let left = pts[0][..75]
            .iter()
            .filter(|p| p[0] < 0.25 + 0.5 / w as f32)
            .count();
        assert!(
            left >= 70,
            "{left} of the 75 importance points are in the uncertain quarter"
        );
        // The 25 uniform ones spread over the map.
        assert!(pts[0][75..].iter().any(|p| p[0] > 0.5));
        // Deterministic per seed.
        let again = importance_points(&z, 100, 3.0, 0.75, &mut Rng::new(7)).unwrap();
        assert_eq!(again, pts);
    }
}
