//! Small differentiable building blocks (candle's fused layer norm and
//! last-dim softmax have no backward pass, so training uses these).

use crate::kernels::conv::{conv2d_layer, Conv2d, ConvParams};
use crate::kernels::fused;
use crate::kernels::norm::BatchNorm2d;
use candle_core::{DType, Module, Result, Tensor, D};
use candle_nn::{Linear, VarBuilder};

/// Layer norm over the last dimension, from composed (differentiable) ops.
#[derive(Debug, Clone)]
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
}

impl LayerNorm {
    pub fn new(dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(LayerNorm {
            weight: vb.get_with_hints(dim, "weight", candle_nn::Init::Const(1.0))?,
            bias: vb.get_with_hints(dim, "bias", candle_nn::Init::Const(0.0))?,
        })
    }
}

impl Module for LayerNorm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if let Some(y) = crate::kernels::attention::layer_norm(x, &self.weight, &self.bias)? {
            return Ok(y);
        }
        let mean = x.mean_keepdim(D::Minus1)?;
        let xc = x.broadcast_sub(&mean)?;
        let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
        xc.broadcast_div(&(var + 1e-5)?.sqrt()?)?
            .broadcast_mul(&self.weight)?
            .broadcast_add(&self.bias)
    }
}

/// Differentiable softmax over the last dimension.
pub fn softmax(x: &Tensor) -> Result<Tensor> {
    candle_nn::ops::softmax(x, D::Minus1)
}

/// Convolution + batch norm (+ ReLU), torchvision names `conv`/`bn`.
#[derive(Debug, Clone)]
pub struct ConvBn {
    conv: Conv2d,
    bn: BatchNorm2d,
    relu: bool,
    /// The evaluation-mode folded kernel and bias, kept while the weights
    /// are plain tensors (a model loaded for inference), so they are not
    /// computed again for every frame; dropped whenever a training pass
    /// may have changed the running statistics.
    folded: std::sync::Arc<std::sync::Mutex<Option<(Tensor, Tensor)>>>,
}

impl ConvBn {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        relu: bool,
        vb_conv: VarBuilder,
        vb_bn: VarBuilder,
    ) -> Result<Self> {
        let params = ConvParams {
            padding: k / 2,
            stride,
            ..Default::default()
        };
        let conv = conv2d_layer(cin, cout, k, params, false, vb_conv)?;
        let bn = BatchNorm2d::new(cout, vb_bn)?;
        Ok(ConvBn {
            conv,
            bn,
            relu,
            folded: Default::default(),
        })
    }

    /// In evaluation the batch norm is folded into the convolution
    /// (`W·γ/σ`, bias `β − μ·γ/σ`), one pass over the output instead of two.
    /// The bias and the ReLU are applied in the convolution's own pass
    /// (`kernels::conv::conv2d_eval`).
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.apply(x, None, self.relu, train)
    }

    /// `relu(bn(conv(x)) + skip)`: the end of a residual block (this
    /// layer's own ReLU setting is not used).
    pub fn forward_residual(&self, x: &Tensor, skip: &Tensor, train: bool) -> Result<Tensor> {
        self.apply(x, Some(skip), true, train)
    }

    /// In training on our CPU kernels, the convolution, batch norm,
    /// residual and ReLU run as one op (`kernels::fused`); elsewhere as
    /// separate ops with the same values.
    fn apply(&self, x: &Tensor, skip: Option<&Tensor>, relu: bool, train: bool) -> Result<Tensor> {
        if train {
            *self.folded.lock().unwrap_or_else(|e| e.into_inner()) = None;
        }
        if train && fused::fused_on(x) {
            let (gamma, beta, eps) = self.bn.affine();
            let layer = fused::ConvBnTrain {
                weight: self.conv.weight(),
                gamma,
                beta,
                params: self.conv.params(),
                eps,
                relu,
            };
            let (y, stats) = fused::conv_bn_train(x, &layer, skip)?;
            let dev = x.device();
            let (mean, var): (Vec<f64>, Vec<f64>) = stats.into_iter().unzip();
            let dt = gamma.dtype();
            let mean = Tensor::new(mean, dev)?.to_dtype(dt)?;
            let var = Tensor::new(var, dev)?.to_dtype(dt)?;
            let (b, _, h, w) = y.dims4()?;
            self.bn.update_running(&mean, &var, b * h * w)?;
            return Ok(y);
        }
        let y = if train {
            self.bn.forward_t(&self.conv.forward(x)?, true)?
        } else {
            let (folded, shift) = self.folded()?;
            // The residual and the ReLU run in the convolution's pass.
            return crate::kernels::conv::conv2d_eval_residual(
                x,
                &folded,
                Some(&shift),
                skip,
                self.conv.params(),
                relu,
            );
        };
        crate::kernels::conv::add_relu(y, skip, relu)
    }

    /// The kernel and bias with the evaluation-mode batch norm folded in,
    /// from the cache when the weights are plain tensors.
    fn folded(&self) -> Result<(Tensor, Tensor)> {
        let fold = || -> Result<(Tensor, Tensor)> {
            let (scale, shift) = self.bn.eval_affine()?;
            let w = self.conv.weight();
            let folded = w.broadcast_mul(&scale.reshape((w.dim(0)?, 1, 1, 1))?)?;
            Ok((folded, shift))
        };
        let (gamma, beta, _) = self.bn.affine();
        if !crate::kernels::inference(&[self.conv.weight(), gamma, beta]) {
            return fold();
        }
        let mut cache = self.folded.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(f) = cache.as_ref() {
            return Ok(f.clone());
        }
        let f = fold()?;
        *cache = Some(f.clone());
        Ok(f)
    }
}

/// A 1×1 or 3×3 convolution with bias.
pub fn conv(cin: usize, cout: usize, k: usize, vb: VarBuilder) -> Result<Conv2d> {
    let params = ConvParams {
        padding: k / 2,
        ..Default::default()
    };
    conv2d_layer(cin, cout, k, params, true, vb)
}

/// An MLP with ReLUs between layers.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Linear>,
}

impl Mlp {
    pub fn new(dims: &[usize], vb: VarBuilder) -> Result<Self> {
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, w)| candle_nn::linear(w[0], w[1], vb.pp(format!("layers.{i}"))))
            .collect::<Result<_>>()?;
        Ok(Mlp { layers })
    }
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut y = x.clone();
        for (i, l) in self.layers.iter().enumerate() {
            y = crate::kernels::attention::linear(l, &y, i + 1 < self.layers.len())?;
        }
        Ok(y)
    }
}

/// Multi-head attention (`q: B×Nq×D`, `k, v: B×Nk×D`), an optional additive
/// mask `B×heads×Nq×Nk` or broadcastable.
#[derive(Debug, Clone)]
pub struct Attention {
    q: Linear,
    k: Linear,
    v: Linear,
    out: Linear,
    heads: usize,
}

impl Attention {
    pub fn new(dim: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Attention {
            q: candle_nn::linear(dim, dim, vb.pp("q_proj"))?,
            k: candle_nn::linear(dim, dim, vb.pp("k_proj"))?,
            v: candle_nn::linear(dim, dim, vb.pp("v_proj"))?,
            out: candle_nn::linear(dim, dim, vb.pp("out_proj"))?,
            heads,
        })
    }

    pub fn forward(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        mask: Option<&Tensor>,
    ) -> Result<Tensor> {
        let (b, nq, d) = q.dims3()?;
        let nk = k.dim(1)?;
        let h = self.heads;
        let dh = d / h;
        use crate::kernels::attention::linear;
        let (q, k, v) = (
            linear(&self.q, q, false)?,
            linear(&self.k, k, false)?,
            linear(&self.v, v, false)?,
        );
        // Inference (nothing needs a gradient) on the CPU: one op from the
        // projections to the output projection.
        let mut ts = vec![&q, &k, &v, self.out.weight()];
        ts.extend(mask);
        if crate::kernels::inference(&ts) {
            let y = crate::kernels::attention::attention(&q, &k, &v, mask, h)?;
            return linear(&self.out, &y, false);
        }
        let split = |x: Tensor, n: usize| x.reshape((b, n, h, dh))?.transpose(1, 2)?.contiguous();
        let q = split(q, nq)?;
        let k = split(k, nk)?;
        let v = split(v, nk)?;
        let mut att = (q.matmul(&k.transpose(2, 3)?.contiguous()?)? / (dh as f64).sqrt())?;
        if let Some(m) = mask {
            att = att.broadcast_add(m)?;
        }
        let att = softmax(&att)?;
        let y = att.matmul(&v)?.transpose(1, 2)?.reshape((b, nq, d))?;
        self.out.forward(&y)
    }
}

/// Sine positional encoding of a `H×W` map, `(H·W)×dim` (DETR's). On the
/// CPU the encodings of the last few sizes are kept (every frame of a
/// video asks for the same ones).
pub fn sine_position(
    h: usize,
    w: usize,
    dim: usize,
    device: &candle_core::Device,
) -> Result<Tensor> {
    type Cache = std::collections::HashMap<(usize, usize, usize), Tensor>;
    static CACHE: std::sync::Mutex<Option<Cache>> = std::sync::Mutex::new(None);
    if !device.is_cpu() {
        return sine_position_uncached(h, w, dim, device);
    }
    let mut cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
    let cache = cache.get_or_insert_with(Default::default);
    if let Some(t) = cache.get(&(h, w, dim)) {
        return Ok(t.clone());
    }
    if cache.len() >= 16 {
        cache.clear();
    }
    let t = sine_position_uncached(h, w, dim, device)?;
    cache.insert((h, w, dim), t.clone());
    Ok(t)
}

fn sine_position_uncached(
    h: usize,
    w: usize,
    dim: usize,
    device: &candle_core::Device,
) -> Result<Tensor> {
    let half = dim / 2;
    let mut data = vec![0f32; h * w * dim];
    for y in 0..h {
        for x in 0..w {
            let (ey, ex) = (
                (y as f32 + 1.0) / h as f32 * std::f32::consts::TAU,
                (x as f32 + 1.0) / w as f32 * std::f32::consts::TAU,
            );
            for i in 0..half {
                let t = 10000f32.powf((2 * (i / 2)) as f32 / half as f32);
                let (vy, vx) = (ey / t, ex / t);
                let (py, px) = if i % 2 == 0 {
                    (vy.sin(), vx.sin())
                } else {
                    (vy.cos(), vx.cos())
                };
                data[(y * w + x) * dim + i] = py;
                data[(y * w + x) * dim + half + i] = px;
            }
        }
    }
    Tensor::from_vec(data, (h * w, dim), device)?.to_dtype(DType::F32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};
    use candle_nn::VarMap;

    /// Central differences against the analytic gradient of `f` at `x`.
    fn check(x: &Var, f: &dyn Fn(&Tensor) -> Tensor) {
        let loss = f(x.as_tensor());
        let grad: Vec<f64> = loss
            .backward()
            .unwrap()
            .get(x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let base: Vec<f64> = x.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
        let shape = x.as_tensor().shape().clone();
        crate::kernels::testing::check_gradient("input", &base, &grad, (1e-6, 1e-5, 1), |v| {
            f(&Tensor::from_vec(v, shape.clone(), &Device::Cpu).unwrap())
                .to_scalar::<f64>()
                .unwrap()
        });
    }

    /// With plain weights a linear layer runs as one op (GEMM, bias and
    /// ReLU in one pass): the same values as candle's layer and ReLU, on
    /// inputs of rank 2 and 3, small and large.
    #[test]
    fn the_inference_linear_layer_equals_candles() {
        let dev = Device::Cpu;
        for dt in [DType::F32, DType::F64] {
            let vm = VarMap::new();
            let l = candle_nn::linear(64, 48, VarBuilder::from_varmap(&vm, dt, &dev)).unwrap();
            let (w, b) = (l.weight().detach(), l.bias().unwrap().detach());
            let plain = Linear::new(w, Some(b));
            for dims in [vec![5, 64], vec![2, 700, 64]] {
                let x = Tensor::randn(0f64, 1.0, dims.as_slice(), &dev)
                    .unwrap()
                    .to_dtype(dt)
                    .unwrap();
                for relu in [false, true] {
                    let want = l.forward(&x).unwrap();
                    let want = if relu { want.relu().unwrap() } else { want };
                    let got = crate::kernels::attention::linear(&plain, &x, relu).unwrap();
                    let d = crate::kernels::testing::tensor_diff(&got, &want);
                    let tol = if dt == DType::F64 { 1e-12 } else { 1e-5 };
                    assert!(d < tol, "{dt:?} {dims:?} relu {relu}: {d}");
                }
            }
        }
    }

    /// With plain weights a layer norm runs as one op with the bits of the
    /// differentiable ops: rows of 64 and of 7 (random scale and shift,
    /// one constant row), f32 and f64.
    #[test]
    fn the_inference_layer_norm_equals_the_ops_bit_for_bit() {
        let dev = Device::Cpu;
        for dt in [DType::F32, DType::F64] {
            for d in [64, 7] {
                let vm = VarMap::new();
                let trained = LayerNorm::new(d, VarBuilder::from_varmap(&vm, dt, &dev)).unwrap();
                for (name, v) in vm.data().lock().unwrap().iter() {
                    let seed = u64::from(name == "weight");
                    v.set(
                        &crate::kernels::testing::rand(&[d], seed, -2.0, 2.0)
                            .to_dtype(dt)
                            .unwrap(),
                    )
                    .unwrap();
                }
                let frozen = LayerNorm::new(d, crate::kernels::testing::plain(&vm, dt)).unwrap();
                let x = crate::kernels::testing::rand(&[2, 9, d], 3, -3.0, 5.0)
                    .to_dtype(dt)
                    .unwrap();
                let x = x
                    .slice_assign(
                        &[0..1, 4..5, 0..d],
                        &Tensor::ones((1, 1, d), dt, &dev).unwrap(),
                    )
                    .unwrap();
                let f64s =
                    |t: Tensor| crate::kernels::testing::vec(&t.to_dtype(DType::F64).unwrap());
                let want = f64s(trained.forward(&x).unwrap());
                let got = f64s(frozen.forward(&x).unwrap());
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(&want), "{dt:?}, rows of {d}");
            }
        }
    }

    /// With plain weights (inference) attention runs as one op: the values
    /// of the differentiable path to float rounding, with and without an
    /// additive mask (some keys masked off with −1e4 per query, as the
    /// decoder does, or with −1e9 for all queries, as the relation model's
    /// encoders do).
    #[test]
    fn inference_attention_equals_the_differentiable_path() {
        let dev = Device::Cpu;
        for dt in [DType::F64, DType::F32] {
            let vm = VarMap::new();
            let trained = Attention::new(16, 4, VarBuilder::from_varmap(&vm, dt, &dev)).unwrap();
            let frozen = Attention::new(16, 4, crate::kernels::testing::plain(&vm, dt)).unwrap();
            let r = |dims: (usize, usize, usize)| {
                Tensor::randn(0f64, 1.0, dims, &dev)
                    .unwrap()
                    .to_dtype(dt)
                    .unwrap()
            };
            let (q, kv) = (r((2, 5, 16)), r((2, 37, 16)));
            let keep = Tensor::rand(0f64, 1.0, (2, 1, 5, 37), &dev)
                .unwrap()
                .ge(0.3)
                .unwrap();
            let mask = ((keep.to_dtype(dt).unwrap() - 1.0).unwrap() * 1e4).unwrap();
            // A key mask shared by every query (the relation model's
            // encoders): `B×1×1×S`, broadcast by the differentiable path.
            let keys = Tensor::rand(0f64, 1.0, (2, 1, 1, 37), &dev)
                .unwrap()
                .ge(0.3)
                .unwrap();
            let key_mask = ((keys.to_dtype(dt).unwrap() - 1.0).unwrap() * 1e9).unwrap();
            for m in [None, Some(&mask), Some(&key_mask)] {
                let a = trained.forward(&q, &kv, &kv, m).unwrap();
                let b = frozen.forward(&q, &kv, &kv, m).unwrap();
                let diff = crate::kernels::testing::tensor_diff(&a, &b);
                let tol = if dt == DType::F64 { 1e-12 } else { 1e-5 };
                assert!(diff < tol, "{dt:?} mask {}: {diff}", m.is_some());
            }
        }
    }

    /// A layer loaded for inference (plain tensors) folds its batch norm
    /// once and reuses it: the same bits as folding afresh, with and
    /// without a residual; a training pass (which moves the running
    /// statistics) drops the fold.
    #[test]
    fn the_folded_evaluation_layer_is_cached_and_refreshed_after_training() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        ConvBn::new(3, 4, 3, 1, true, vb.pp("conv"), vb.pp("bn")).unwrap();
        crate::init::seeded_init(&vm, 5).unwrap();
        let vb = crate::kernels::testing::plain(&vm, DType::F32);
        let layer = ConvBn::new(3, 4, 3, 1, true, vb.pp("conv"), vb.pp("bn")).unwrap();
        let x = Tensor::randn(0f32, 1.0, (2, 3, 9, 7), &dev).unwrap();
        let skip = Tensor::randn(0f32, 1.0, (2, 4, 9, 7), &dev).unwrap();
        let bits = |t: Tensor| crate::kernels::testing::f32_bits(&t);
        let fresh = |layer: &ConvBn, skip: Option<&Tensor>| {
            let (scale, shift) = layer.bn.eval_affine().unwrap();
            let w = layer.conv.weight();
            let k = w
                .broadcast_mul(&scale.reshape((4, 1, 1, 1)).unwrap())
                .unwrap();
            bits(
                crate::kernels::conv::conv2d_eval_residual(
                    &x,
                    &k,
                    Some(&shift),
                    skip,
                    layer.conv.params(),
                    true,
                )
                .unwrap(),
            )
        };
        let first = bits(layer.forward_t(&x, false).unwrap());
        assert!(layer.folded.lock().unwrap().is_some());
        assert_eq!(bits(layer.forward_t(&x, false).unwrap()), first);
        assert_eq!(first, fresh(&layer, None));
        assert_eq!(
            bits(layer.forward_residual(&x, &skip, false).unwrap()),
            fresh(&layer, Some(&skip))
        );
        // Training mode updates the running statistics and drops the fold.
        layer.forward_t(&(&x * 3.0).unwrap(), true).unwrap();
        assert!(layer.folded.lock().unwrap().is_none());
        let after = bits(layer.forward_t(&x, false).unwrap());
        assert_ne!(after, first);
        assert_eq!(after, fresh(&layer, None));
    }

    #[test]
    fn layer_norm_softmax_and_the_stem_pool_have_correct_gradients() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let ln = LayerNorm::new(5, VarBuilder::from_varmap(&vm, DType::F64, &dev)).unwrap();
        let x = Var::from_tensor(&Tensor::randn(0f64, 1.0, (3, 5), &dev).unwrap()).unwrap();
        let w = Tensor::randn(0f64, 1.0, (3, 5), &dev).unwrap();
        check(&x, &|t| {
            (ln.forward(t).unwrap() * &w).unwrap().sum_all().unwrap()
        });
        check(&x, &|t| {
            (softmax(t).unwrap() * &w).unwrap().sum_all().unwrap()
        });
        let p = Var::from_tensor(&Tensor::randn(0f64, 1.0, (1, 2, 5, 6), &dev).unwrap()).unwrap();
        let wp = Tensor::randn(0f64, 1.0, (1, 2, 3, 3), &dev).unwrap();
        check(&p, &|t| {
            (crate::backbone::resnet::max_pool_3x3_s2(t).unwrap() * &wp)
                .unwrap()
                .sum_all()
                .unwrap()
        });
    }
}
