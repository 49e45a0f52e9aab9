//! SA-Gate (Chen et al., ECCV 2020): separation-and-aggregation fusion of
//! an RGB and a depth feature map.
//!
//! - Feature separation: the global context of both modalities (average
//!   pooled, concatenated) gives, through a small MLP, a channel gate for
//!   each modality; each branch is recalibrated by the *other* modality
//!   passed through its gate: `r' = r + a_d ⊙ d`, `d' = d + a_r ⊙ r`.
//! - Feature aggregation: a 1×1 convolution over `[r', d']` gives two
//!   per-pixel logits, soft-maxed into gates: `f = g_r ⊙ r' + g_d ⊙ d'`.
//! - The fused map goes to the head and back into both branches:
//!   `r_next = (r + f) / 2`, `d_next = (d + f) / 2`.

use crate::kernels::Conv2d;
use crate::nn::Mlp;
use candle_core::{Module, Result, Tensor, D};
use candle_nn::VarBuilder;

#[derive(Debug, Clone)]
pub struct SaGate {
    fc_rgb: Mlp,
    fc_depth: Mlp,
    gate: Conv2d,
}

impl SaGate {
    pub fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        let hidden = (c / 4).max(4);
        Ok(SaGate {
            fc_rgb: Mlp::new(&[2 * c, hidden, c], vb.pp("fsp_rgb"))?,
            fc_depth: Mlp::new(&[2 * c, hidden, c], vb.pp("fsp_depth"))?,
            gate: crate::nn::conv(2 * c, 2, 1, vb.pp("gate"))?,
        })
    }

    /// Returns `(rgb_next, depth_next, fused)`.
    pub fn forward(&self, r: &Tensor, d: &Tensor) -> Result<(Tensor, Tensor, Tensor)> {
        let ctx = Tensor::cat(
            &[
                r.mean_keepdim(D::Minus1)?.mean_keepdim(D::Minus2)?,
                d.mean_keepdim(D::Minus1)?.mean_keepdim(D::Minus2)?,
            ],
            1,
        )?;
        let ctx = ctx.flatten_from(1)?; // B × 2C
        let a_r = candle_nn::ops::sigmoid(&self.fc_rgb.forward(&ctx)?)?
            .unsqueeze(2)?
            .unsqueeze(3)?;
        let a_d = candle_nn::ops::sigmoid(&self.fc_depth.forward(&ctx)?)?
            .unsqueeze(2)?
            .unsqueeze(3)?;
        let (fused, rn, dn) = crate::kernels::gate::sa_gate_mix(r, d, &a_r, &a_d, &self.gate)?;
        Ok((rn, dn, fused))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};
    use candle_nn::VarMap;

    /// With plain weights and inputs (a model loaded for inference) the
    /// fusion runs on `kernels::gate`: the same bits as the candle ops the
    /// trainable layer runs, in f32 and f64, batch 2.
    #[test]
    fn the_inference_kernels_equal_the_differentiable_ops() {
        let dev = Device::Cpu;
        for dt in [DType::F32, DType::F64] {
            let vm = VarMap::new();
            let trained = SaGate::new(8, VarBuilder::from_varmap(&vm, dt, &dev)).unwrap();
            let frozen = SaGate::new(8, crate::kernels::testing::plain(&vm, dt)).unwrap();
            let r = Tensor::randn(0f64, 1.0, (2, 8, 5, 7), &dev)
                .unwrap()
                .to_dtype(dt)
                .unwrap();
            let d = Tensor::randn(0f64, 1.0, (2, 8, 5, 7), &dev)
                .unwrap()
                .to_dtype(dt)
                .unwrap();
            let bits = |t: &Tensor| -> Vec<u64> {
                let v: Vec<f64> = t
                    .to_dtype(DType::F64)
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1()
                    .unwrap();
                v.iter().map(|x| x.to_bits()).collect()
            };
            let (a, b) = (
                trained.forward(&r, &d).unwrap(),
                frozen.forward(&r, &d).unwrap(),
            );
            for (x, y) in [(&a.0, &b.0), (&a.1, &b.1), (&a.2, &b.2)] {
                assert_eq!(x.dims(), y.dims());
                assert_eq!(bits(x), bits(y), "{dt:?}");
            }
        }
    }

    /// Analytic gradients of the fusion (and of the differentiable pool
    /// and layer norm it builds on elsewhere) against central differences.
    #[test]
    fn gradients_match_finite_differences() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let g = SaGate::new(8, VarBuilder::from_varmap(&vm, DType::F64, &dev)).unwrap();
        let r = Var::from_tensor(&Tensor::randn(0f64, 1.0, (1, 8, 3, 4), &dev).unwrap()).unwrap();
        let d = Tensor::randn(0f64, 1.0, (1, 8, 3, 4), &dev).unwrap();
        let w = Tensor::randn(0f64, 1.0, (1, 8, 3, 4), &dev).unwrap();
        let f = |x: &Tensor| -> f64 {
            let (rn, dn, fused) = g.forward(x, &d).unwrap();
            ((fused * &w).unwrap().sum_all().unwrap()
                + (rn.sqr().unwrap().sum_all().unwrap() + dn.sum_all().unwrap()).unwrap())
            .unwrap()
            .to_scalar::<f64>()
            .unwrap()
        };
        let (rn, dn, fused) = g.forward(r.as_tensor(), &d).unwrap();
        let loss = ((fused * &w).unwrap().sum_all().unwrap()
            + (rn.sqr().unwrap().sum_all().unwrap() + dn.sum_all().unwrap()).unwrap())
        .unwrap();
        let grad: Vec<f64> = loss
            .backward()
            .unwrap()
            .get(&r)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let base: Vec<f64> = r.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
        let eps = 1e-6;
        for i in [0, 5, 17, 40, 95] {
            let mut up = base.clone();
            up[i] += eps;
            let mut dn_ = base.clone();
            dn_[i] -= eps;
            let t = |v: Vec<f64>| Tensor::from_vec(v, (1, 8, 3, 4), &dev).unwrap();
            let num = (f(&t(up)) - f(&t(dn_))) / (2.0 * eps);
            assert!(
                (num - grad[i]).abs() < 1e-5 * (1.0 + num.abs()),
                "element {i}: analytic {} numeric {num}",
                grad[i]
            );
        }
    }
}
