//! Multi-scale deformable attention (Zhu et al., Deformable DETR, 2021), the
//! attention of Mask2Former's pixel decoder: each query attends to a few
//! sampled points per head and level around its reference point, at
//! learned offsets, with learned softmax weights.
//!
//! Bilinear sampling is built from differentiable tensor ops (`gather`,
//! arithmetic), so gradients reach both the values and the sampling
//! offsets without a custom kernel: PyTorch `grid_sample` semantics with
//! `align_corners = false` and zero padding, as the reference CUDA op.

use crate::nn::softmax;
use candle_core::{DType, Module, Result, Tensor};
use candle_nn::{Linear, VarBuilder};

/// Bilinear samples of `value: N×C×H×W` at `loc: N×Q×2` (normalised `x, y`
/// in [0, 1], pixel centres at `(i + 0.5) / size`); zero outside.
/// Returns `N×Q×C`.
pub fn bilinear_sample(value: &Tensor, loc: &Tensor) -> Result<Tensor> {
    let (n, c, h, w) = value.dims4()?;
    let q = loc.dim(1)?;
    let flat = value
        .reshape((n, c, h * w))?
        .transpose(1, 2)?
        .contiguous()?; // N×HW×C
    let px = loc.narrow(2, 0, 1)?.squeeze(2)?.affine(w as f64, -0.5)?;
    let py = loc.narrow(2, 1, 1)?.squeeze(2)?.affine(h as f64, -0.5)?;
    let x0 = px.detach().floor()?;
    let y0 = py.detach().floor()?;
    let fx = (&px - &x0)?;
    let fy = (&py - &y0)?;
    let mut out: Option<Tensor> = None;
    for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
        let xi = (&x0 + dx)?;
        let yi = (&y0 + dy)?;
        let inside = xi
            .ge(0.0)?
            .mul(&xi.le((w - 1) as f64)?)?
            .mul(&yi.ge(0.0)?)?
            .mul(&yi.le((h - 1) as f64)?)?
            .to_dtype(value.dtype())?;
        let wx = if dx == 0.0 {
            fx.affine(-1.0, 1.0)?
        } else {
            fx.clone()
        };
        let wy = if dy == 0.0 {
            fy.affine(-1.0, 1.0)?
        } else {
            fy.clone()
        };
        let wgt = (wx * wy)?.mul(&inside)?; // N×Q
        let idx = (yi.clamp(0.0, (h - 1) as f64)? * w as f64)?
            .add(&xi.clamp(0.0, (w - 1) as f64)?)?
            .to_dtype(DType::U32)?
            .unsqueeze(2)?
            .broadcast_as((n, q, c))?
            .contiguous()?;
        let v = flat.gather(&idx, 1)?; // N×Q×C
        let term = v.broadcast_mul(&wgt.unsqueeze(2)?)?;
        out = Some(match out {
            None => term,
            Some(o) => (o + term)?,
        });
    }
    Ok(out.expect("four corners"))
}

/// The attention module (`MSDeformAttn`), names as in the reference.
#[derive(Debug, Clone)]
pub struct MsDeformAttn {
    sampling_offsets: Linear,
    attention_weights: Linear,
    value_proj: Linear,
    output_proj: Linear,
    heads: usize,
    levels: usize,
    points: usize,
}

impl MsDeformAttn {
    pub fn new(
        dim: usize,
        heads: usize,
        levels: usize,
        points: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        Ok(MsDeformAttn {
            sampling_offsets: candle_nn::linear(
                dim,
                heads * levels * points * 2,
                vb.pp("sampling_offsets"),
            )?,
            attention_weights: candle_nn::linear(
                dim,
                heads * levels * points,
                vb.pp("attention_weights"),
            )?,
            value_proj: candle_nn::linear(dim, dim, vb.pp("value_proj"))?,
            output_proj: candle_nn::linear(dim, dim, vb.pp("output_proj"))?,
            heads,
            levels,
            points,
        })
    }

    /// `query: B×Q×D` (with position), `reference: B×Q×2` (normalised),
    /// `input: B×S×D` the flattened maps of `shapes` (`(H, W)` per level, in order).
    pub fn forward(
        &self,
        query: &Tensor,
        reference: &Tensor,
        input: &Tensor,
        shapes: &[(usize, usize)],
    ) -> Result<Tensor> {
        let (b, q, d) = query.dims3()?;
        let (m, l, p) = (self.heads, self.levels, self.points);
        let dh = d / m;
        let value = self.value_proj.forward(input)?; // B×S×D
        let off = self
            .sampling_offsets
            .forward(query)?
            .reshape((b, q, m, l, p, 2))?;
        let att = softmax(
            &self
                .attention_weights
                .forward(query)?
                .reshape((b, q, m, l * p))?,
        )?
        .reshape((b, q, m, l, p))?;
        let mut start = 0;
        let mut acc: Option<Tensor> = None;
        for (li, &(h, w)) in shapes.iter().enumerate() {
            // Values of this level per head: (B·M)×dh×H×W.
            let v = value
                .narrow(1, start, h * w)?
                .reshape((b, h * w, m, dh))?
                .permute((0, 2, 3, 1))?
                .reshape((b * m, dh, h, w))?;
            start += h * w;
            // Locations: reference + offset / (W, H), per head and point.
            let norm = Tensor::new(&[w as f32, h as f32], query.device())?;
            let o = off.narrow(3, li, 1)?.squeeze(3)?.broadcast_div(&norm)?; // B×Q×M×P×2
            let loc = o.broadcast_add(&reference.reshape((b, q, 1, 1, 2))?)?;
            let loc = loc
                .permute((0, 2, 1, 3, 4))?
                .reshape((b * m, q * p, 2))?
                .contiguous()?;
            let s = bilinear_sample(&v, &loc)?.reshape((b, m, q, p, dh))?;
            let a = att.narrow(3, li, 1)?.squeeze(3)?.permute((0, 2, 1, 3))?; // B×M×Q×P
            let term = s.broadcast_mul(&a.unsqueeze(4)?)?.sum(3)?; // B×M×Q×dh
            acc = Some(match acc {
                None => term,
                Some(x) => (x + term)?,
            });
        }
        let y = acc
            .expect("at least one level")
            .permute((0, 2, 1, 3))?
            .reshape((b, q, d))?;
        self.output_proj.forward(&y)
    }
}

/// Normalised centres of every cell of every level, `S×2` (`x, y`).
pub fn reference_points(shapes: &[(usize, usize)], dev: &candle_core::Device) -> Result<Tensor> {
    let mut v = Vec::new();
    for &(h, w) in shapes {
        for y in 0..h {
            for x in 0..w {
                v.push((x as f32 + 0.5) / w as f32);
                v.push((y as f32 + 0.5) / h as f32);
            }
        }
    }
    let n = v.len() / 2;
    Tensor::from_vec(v, (n, 2), dev)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    /// Per-element reference of `grid_sample(align_corners = false, zeros)`.
    fn reference(v: &[f64], c: usize, h: usize, w: usize, x: f64, y: f64) -> Vec<f64> {
        let (px, py) = (x * w as f64 - 0.5, y * h as f64 - 0.5);
        let (x0, y0) = (px.floor(), py.floor());
        let mut out = vec![0.0; c];
        for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
            let (xi, yi) = (x0 + dx, y0 + dy);
            if xi < 0.0 || yi < 0.0 || xi > (w - 1) as f64 || yi > (h - 1) as f64 {
                continue;
            }
            let wx = if dx == 0.0 { 1.0 - (px - x0) } else { px - x0 };
            let wy = if dy == 0.0 { 1.0 - (py - y0) } else { py - y0 };
            for k in 0..c {
                out[k] += wx * wy * v[k * h * w + yi as usize * w + xi as usize];
            }
        }
        out
    }

    #[test]
    fn bilinear_sampling_matches_the_reference_inside_at_edges_and_outside() {
        let dev = Device::Cpu;
        let (c, h, w) = (2, 3, 4);
        let vals: Vec<f32> = (0..c * h * w).map(|i| (i as f32 * 0.37).sin()).collect();
        let v = Tensor::from_vec(vals.clone(), (1, c, h, w), &dev).unwrap();
        let pts = [
            (0.5, 0.5),
            (0.01, 0.02),
            (0.99, 0.97),
            (1.2, 0.5),
            (-0.3, -0.2),
            (0.125, 1.0 / 6.0),
        ];
        let loc: Vec<f32> = pts.iter().flat_map(|p| [p.0 as f32, p.1 as f32]).collect();
        let l = Tensor::from_vec(loc, (1, pts.len(), 2), &dev).unwrap();
        let got: Vec<Vec<f32>> = bilinear_sample(&v, &l)
            .unwrap()
            .squeeze(0)
            .unwrap()
            .to_vec2()
            .unwrap();
        let vd: Vec<f64> = vals.iter().map(|&x| x as f64).collect();
        for (i, p) in pts.iter().enumerate() {
            let want = reference(&vd, c, h, w, p.0, p.1);
            for k in 0..c {
                assert!(
                    (got[i][k] as f64 - want[k]).abs() < 1e-6,
                    "point {p:?} channel {k}: {} vs {}",
                    got[i][k],
                    want[k]
                );
            }
        }
        // The centre of cell (0, 0) returns its value exactly.
        assert!((got[5][0] - vals[0]).abs() < 1e-6);
        // Fully outside: zero.
        assert_eq!(got[4], vec![0.0, 0.0]);
    }

    #[test]
    fn sampling_gradients_match_finite_differences() {
        let dev = Device::Cpu;
        let v = Var::from_tensor(&Tensor::randn(0f64, 1.0, (1, 2, 3, 4), &dev).unwrap()).unwrap();
        let l = Var::from_tensor(
            &Tensor::from_vec(vec![0.31f64, 0.42, 0.77, 0.18, 0.05, 0.93], (1, 3, 2), &dev)
                .unwrap(),
        )
        .unwrap();
        let wgt = Tensor::randn(0f64, 1.0, (1, 3, 2), &dev).unwrap();
        let f = |v: &Tensor, l: &Tensor| -> f64 {
            let s = sample64(v, l);
            (s * &wgt)
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f64>()
                .unwrap()
        };
        let loss = (sample64(v.as_tensor(), l.as_tensor()) * &wgt)
            .unwrap()
            .sum_all()
            .unwrap();
        let grads = loss.backward().unwrap();
        for (var, is_loc) in [(&v, false), (&l, true)] {
            let g: Vec<f64> = grads
                .get(var)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            let base: Vec<f64> = var.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
            let shape = var.as_tensor().shape().clone();
            let what = if is_loc { "location" } else { "value" };
            crate::kernels::testing::check_gradient(what, &base, &g, (1e-6, 1e-5, 1), |x| {
                let t = Tensor::from_vec(x, shape.clone(), &dev).unwrap();
                if is_loc {
                    f(v.as_tensor(), &t)
                } else {
                    f(&t, l.as_tensor())
                }
            });
        }
    }

    /// `bilinear_sample` in f64, for finite differences.
    fn sample64(v: &Tensor, l: &Tensor) -> Tensor {
        bilinear_sample(v, l).unwrap()
    }
}
