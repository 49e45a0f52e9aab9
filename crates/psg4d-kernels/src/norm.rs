//! Batch norm over `B×C×H×W` in training mode as one op: statistics and
//! the normalised output in two passes, the backward in two more, spread
//! over channels and planes. candle's composed version makes about ten
//! allocating single-threaded passes forward and twice that backward.
//!
//! Backward, per channel over its `N = B·H·W` values, with
//! `x̂ = (x − μ)/σ`: `dβ = Σ dy`, `dγ = Σ dy·x̂`,
//! `dx = γ/(σN) · (N·dy − dβ − x̂·dγ)`.

use crate::scalar::Float;
use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

pub fn stats<T: Float>(x: &[T], b: usize, c: usize, hw: usize) -> Vec<(f64, f64)> {
    (0..c)
        .into_par_iter()
        .map(|ch| {
            let n = (b * hw) as f64;
            let (mut s, mut s2) = (0f64, 0f64);
            for bi in 0..b {
                for &v in &x[(bi * c + ch) * hw..(bi * c + ch + 1) * hw] {
                    let v = v.to_f64();
                    s += v;
                    s2 += v * v;
                }
            }
            let mean = s / n;
            (mean, (s2 / n - mean * mean).max(0.0))
        })
        .collect()
}

fn dims(l: &Layout) -> Result<(usize, usize, usize)> {
    match l.dims() {
        [b, c, rest @ ..] => Ok((*b, *c, rest.iter().product())),
        d => candle_core::bail!("batch norm: expected B×C×…, got {d:?}"),
    }
}

fn slice<'a, T>(v: &'a [T], l: &Layout) -> Result<&'a [T]> {
    super::contiguous(v, l, "batch norm")
}

/// `(x, γ, β) → [y, mean, variance]` (see [`bn_forward`]).
struct BatchNormOp {
    eps: f64,
}

/// `[y (len x), mean (C), biased variance (C)]`: the statistics come out
/// too, so the running ones need no second pass.
fn bn_forward<T: Float>(
    x: &[T],
    g: &[T],
    bt: &[T],
    (b, c, hw): (usize, usize, usize),
    eps: f64,
) -> Vec<T> {
    let st = stats(x, b, c, hw);
    let mut out = vec![T::default(); x.len() + 2 * c];
    let (y, rest) = out.split_at_mut(x.len());
    y.par_chunks_mut(hw).enumerate().for_each(|(plane, o)| {
        let ch = plane % c;
        let (mean, var) = st[ch];
        let scale = g[ch].to_f64() / (var + eps).sqrt();
        let shift = bt[ch].to_f64() - mean * scale;
        for (o, &v) in o.iter_mut().zip(&x[plane * hw..(plane + 1) * hw]) {
            *o = T::of_f64(v.to_f64() * scale + shift);
        }
    });
    for (ch, &(mean, var)) in st.iter().enumerate() {
        rest[ch] = T::of_f64(mean);
        rest[c + ch] = T::of_f64(var);
    }
    out
}

/// `[dx (len x), dγ (C), dβ (C)]`.
fn bn_backward<T: Float>(
    x: &[T],
    g: &[T],
    dy: &[T],
    (b, c, hw): (usize, usize, usize),
    eps: f64,
) -> Vec<T> {
    bn_backward_with(&stats(x, b, c, hw), x, g, dy, (b, c, hw), eps)
}

/// [`bn_backward`] with the forward pass's statistics `st` of `x` (no
/// pass to compute them again).
pub fn bn_backward_with<T: Float>(
    st: &[(f64, f64)],
    x: &[T],
    g: &[T],
    dy: &[T],
    (b, c, hw): (usize, usize, usize),
    eps: f64,
) -> Vec<T> {
    let n = (b * hw) as f64;
    // Σ dy and Σ dy·x̂ per channel.
    let sums: Vec<(f64, f64)> = (0..c)
        .into_par_iter()
        .map(|ch| {
            let (mean, var) = st[ch];
            let inv = 1.0 / (var + eps).sqrt();
            let (mut sd, mut sdx) = (0f64, 0f64);
            for bi in 0..b {
                let r = (bi * c + ch) * hw..(bi * c + ch + 1) * hw;
                for (&d, &v) in dy[r.clone()].iter().zip(&x[r]) {
                    let d = d.to_f64();
                    sd += d;
                    sdx += d * (v.to_f64() - mean) * inv;
                }
            }
            (sd, sdx)
        })
        .collect();
    let mut out = vec![T::default(); x.len() + 2 * c];
    let (dx, rest) = out.split_at_mut(x.len());
    dx.par_chunks_mut(hw).enumerate().for_each(|(plane, o)| {
        let ch = plane % c;
        let (mean, var) = st[ch];
        let inv = 1.0 / (var + eps).sqrt();
        let (sd, sdx) = sums[ch];
        let k = g[ch].to_f64() * inv / n;
        let r = plane * hw..(plane + 1) * hw;
        for ((o, &d), &v) in o.iter_mut().zip(&dy[r.clone()]).zip(&x[r]) {
            let xh = (v.to_f64() - mean) * inv;
            *o = T::of_f64(k * (n * d.to_f64() - sd - xh * sdx));
        }
    });
    for ch in 0..c {
        rest[ch] = T::of_f64(sums[ch].1);
        rest[c + ch] = T::of_f64(sums[ch].0);
    }
    out
}

impl CustomOp3 for BatchNormOp {
    fn name(&self) -> &'static str {
        "psg4d-batch-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let d = dims(l1)?;
        let y = match (s1, s2, s3) {
            (CpuStorage::F32(x), CpuStorage::F32(g), CpuStorage::F32(b)) => CpuStorage::F32(
                bn_forward(slice(x, l1)?, slice(g, l2)?, slice(b, l3)?, d, self.eps),
            ),
            (CpuStorage::F64(x), CpuStorage::F64(g), CpuStorage::F64(b)) => CpuStorage::F64(
                bn_forward(slice(x, l1)?, slice(g, l2)?, slice(b, l3)?, d, self.eps),
            ),
            _ => candle_core::bail!("batch norm: expected f32 or f64 tensors of one type"),
        };
        Ok((y, Shape::from(l1.shape().elem_count() + 2 * d.1)))
    }

    fn bwd(
        &self,
        x: &Tensor,
        g: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        // Only `y` has a gradient; the statistics are used detached.
        let (n, c) = (x.elem_count(), g.elem_count());
        let dy = dy.narrow(0, 0, n)?.reshape(x.shape())?.contiguous()?;
        let all = x.apply_op3_no_bwd(g, &dy, &BatchNormGrad { eps: self.eps })?;
        let dx = all.narrow(0, 0, n)?.reshape(x.shape())?;
        let dg = all.narrow(0, n, c)?;
        let db = all.narrow(0, n + c, c)?;
        Ok((Some(dx), Some(dg), Some(db)))
    }
}

/// `(x, γ, dy) → [dx, dγ, dβ]` flattened.
struct BatchNormGrad {
    eps: f64,
}

impl CustomOp3 for BatchNormGrad {
    fn name(&self) -> &'static str {
        "psg4d-batch-norm-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let d = dims(l1)?;
        let n = l1.shape().elem_count() + 2 * d.1;
        let out = match (s1, s2, s3) {
            (CpuStorage::F32(x), CpuStorage::F32(g), CpuStorage::F32(dy)) => CpuStorage::F32(
                bn_backward(slice(x, l1)?, slice(g, l2)?, slice(dy, l3)?, d, self.eps),
            ),
            (CpuStorage::F64(x), CpuStorage::F64(g), CpuStorage::F64(dy)) => CpuStorage::F64(
                bn_backward(slice(x, l1)?, slice(g, l2)?, slice(dy, l3)?, d, self.eps),
            ),
            _ => candle_core::bail!("batch norm backward: expected f32 or f64 tensors of one type"),
        };
        Ok((out, Shape::from(n)))
    }
}

/// Batch norm with torchvision's names (`weight`, `bias`, `running_mean`,
/// `running_var`) and PyTorch's semantics: in training, batch statistics
/// normalise and the running ones move by `momentum` (the variance
/// unbiased); in evaluation the running statistics normalise.
#[derive(Debug, Clone)]
pub struct BatchNorm2d {
    weight: Tensor,
    bias: Tensor,
    running_mean: candle_core::Var,
    running_var: candle_core::Var,
    eps: f64,
    momentum: f64,
}

impl BatchNorm2d {
    pub fn new(c: usize, vb: candle_nn::VarBuilder) -> Result<Self> {
        use candle_nn::Init::Const;
        let get = |n: &str, v: f64| vb.get_with_hints(c, n, Const(v));
        Ok(BatchNorm2d {
            weight: get("weight", 1.0)?,
            bias: get("bias", 0.0)?,
            running_mean: candle_core::Var::from_tensor(&get("running_mean", 0.0)?)?,
            running_var: candle_core::Var::from_tensor(&get("running_var", 1.0)?)?,
            eps: 1e-5,
            momentum: 0.1,
        })
    }

    /// `(scale, shift)` per channel of the evaluation-mode affine map.
    pub fn eval_affine(&self) -> Result<(Tensor, Tensor)> {
        let scale = self
            .weight
            .broadcast_div(&(self.running_var.as_detached_tensor() + self.eps)?.sqrt()?)?;
        let shift = (&self.bias
            - self
                .running_mean
                .as_detached_tensor()
                .broadcast_mul(&scale)?)?;
        Ok((scale, shift))
    }

    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let c = self.weight.dim(0)?;
        if !train {
            let (scale, shift) = self.eval_affine()?;
            return x
                .broadcast_mul(&scale.reshape((1, c, 1, 1))?)?
                .broadcast_add(&shift.reshape((1, c, 1, 1))?);
        }
        let x = x.contiguous()?;
        let (b, _, h, w) = x.dims4()?;
        let (y, mean, var) = if crate::conv::ours(&x) {
            let out = x.apply_op3_arc(
                &self.weight,
                &self.bias,
                std::sync::Arc::new(Box::new(BatchNormOp { eps: self.eps })),
            )?;
            let n = x.elem_count();
            let stats = out.narrow(0, n, 2 * c)?.detach();
            (
                out.narrow(0, 0, n)?.reshape(x.shape())?,
                stats.narrow(0, 0, c)?,
                stats.narrow(0, c, c)?,
            )
        } else {
            let mean = x.mean_keepdim(0)?.mean_keepdim(2)?.mean_keepdim(3)?;
            let xc = x.broadcast_sub(&mean)?;
            let var = xc
                .sqr()?
                .mean_keepdim(0)?
                .mean_keepdim(2)?
                .mean_keepdim(3)?;
            let y = xc
                .broadcast_div(&(&var + self.eps)?.sqrt()?)?
                .broadcast_mul(&self.weight.reshape((1, c, 1, 1))?)?
                .broadcast_add(&self.bias.reshape((1, c, 1, 1))?)?;
            (y, mean.detach().flatten_all()?, var.detach().flatten_all()?)
        };
        self.update_running(&mean, &var, b * h * w)?;
        Ok(y)
    }

    /// `(γ, β, ε)` for an op that applies this batch norm itself.
    pub fn affine(&self) -> (&Tensor, &Tensor, f64) {
        (&self.weight, &self.bias, self.eps)
    }

    /// Moves the running statistics towards a batch's (mean and biased
    /// variance per channel over `n` values; no gradient), as PyTorch does:
    /// the variance enters unbiased.
    /// Inside [`deferring_running_stats`] the update is recorded instead.
    pub fn update_running(&self, mean: &Tensor, var: &Tensor, n: usize) -> Result<()> {
        let u = RunningUpdate {
            running_mean: self.running_mean.clone(),
            running_var: self.running_var.clone(),
            momentum: self.momentum,
            mean: mean.clone(),
            var: var.clone(),
            n,
        };
        DEFERRED.with(|d| match d.borrow_mut().as_mut() {
            Some(list) => {
                list.push(u);
                Ok(())
            }
            None => u.apply(),
        })
    }
}

/// One batch norm's pending running-statistics update: the batch's
/// per-channel mean and biased variance over `n` values.
#[derive(Debug, Clone)]
pub struct RunningUpdate {
    running_mean: candle_core::Var,
    running_var: candle_core::Var,
    momentum: f64,
    mean: Tensor,
    var: Tensor,
    n: usize,
}

impl RunningUpdate {
    fn apply(&self) -> Result<()> {
        let n = self.n as f64;
        let m = self.momentum;
        self.running_mean
            .set(&((self.running_mean.as_tensor() * (1.0 - m))? + (&self.mean * m)?)?)?;
        self.running_var.set(
            &((self.running_var.as_tensor() * (1.0 - m))?
                + (&self.var * (m * n / (n - 1.0).max(1.0)))?)?,
        )
    }
}

thread_local! {
    static DEFERRED: std::cell::RefCell<Option<Vec<RunningUpdate>>> =
        const { std::cell::RefCell::new(None) };
}

/// Whether this thread's batch norms are recording their updates (inside
/// [`deferring_running_stats`]).
pub fn deferring() -> bool {
    DEFERRED.with(|d| d.borrow().is_some())
}

/// Runs `f` with this thread's batch norms recording their running-statistics
/// updates instead of applying them, and returns them in order (for
/// [`apply_merged`]).
pub fn deferring_running_stats<R>(f: impl FnOnce() -> R) -> (R, Vec<RunningUpdate>) {
    let outer = DEFERRED.with(|d| d.borrow_mut().replace(Vec::new()));
    let r = f();
    let list = DEFERRED.with(|d| std::mem::replace(&mut *d.borrow_mut(), outer));
    (r, list.unwrap_or_default())
}

/// Applies the updates of the parts of one batch (each part's list from
/// [`deferring_running_stats`], same layers in the same order) as one
/// update per layer with the whole batch's statistics, pooled exactly:
/// `μ = Σ nₖμₖ / n`, `σ² = Σ nₖ(σₖ² + (μₖ − μ)²) / n`. So the running
/// statistics move as if the batch norm had seen the whole batch.
pub fn apply_merged(parts: &[Vec<RunningUpdate>]) -> Result<()> {
    let Some(first) = parts.first() else {
        return Ok(());
    };
    for p in parts {
        if p.len() != first.len() {
            candle_core::bail!(
                "batch norm: the batch's parts updated {} and {} layers",
                first.len(),
                p.len()
            );
        }
    }
    for (i, u0) in first.iter().enumerate() {
        let layer: Vec<&RunningUpdate> = parts.iter().map(|p| &p[i]).collect();
        if layer
            .iter()
            .any(|u| u.running_mean.as_tensor().id() != u0.running_mean.as_tensor().id())
        {
            candle_core::bail!("batch norm: the batch's parts ran different layers at update {i}");
        }
        let n: usize = layer.iter().map(|u| u.n).sum();
        let w = |u: &RunningUpdate| u.n as f64 / n.max(1) as f64;
        let mut mean = (&u0.mean * w(u0))?;
        for u in &layer[1..] {
            mean = (mean + (&u.mean * w(u))?)?;
        }
        let spread = |u: &RunningUpdate| (&u.var + (&u.mean - &mean)?.sqr()?)? * w(u);
        let mut var = spread(u0)?;
        for u in &layer[1..] {
            var = (var + spread(u)?)?;
        }
        RunningUpdate {
            mean,
            var,
            n,
            ..u0.clone()
        }
        .apply()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scalar::exp_f32;

    /// The vectorisable `exp` within 2e-7 of f64's over its normal range,
    /// 0 below it, NaN for NaN.
    #[test]
    fn the_vectorisable_exp_is_accurate_over_the_normal_range() {
        let mut worst = 0f64;
        for i in 0..=1_900_000 {
            let x = -100.0 + i as f64 * 1e-4;
            let xf = x as f32;
            let got = exp_f32(xf) as f64;
            let want = (xf as f64).exp();
            if xf < -87.336_54 {
                assert_eq!(got, 0.0, "x = {xf}");
            } else if xf <= 88.376_26 {
                worst = worst.max(((got - want) / want).abs());
            }
        }
        assert!(worst < 2e-7, "relative error {worst}");
        assert!(exp_f32(f32::NAN).is_nan());
        assert_eq!(exp_f32(0.0), 1.0);
    }
    use crate::testing::{check_gradient, max_diff, vec};
    use candle_core::{DType, Device, ModuleT, Var};
    use candle_nn::{VarBuilder, VarMap};

    fn rand(dims: &[usize], seed: u64) -> Tensor {
        crate::testing::rand(dims, seed, -1.0, 2.0)
    }

    /// Ours and candle's batch norm on the same variables: outputs, input
    /// and parameter gradients, running statistics, and evaluation mode.
    /// Our op and the candle path (what another device runs) both match
    /// candle-nn's batch norm: output, gradients and running statistics.
    #[test]
    fn matches_candles_batch_norm_in_training_and_evaluation() {
        for k in [crate::Kernels::FAST, crate::Kernels::CANDLE] {
            crate::with_kernels(k, matches_candle_nn);
        }
    }

    fn matches_candle_nn() {
        let dev = Device::Cpu;
        let (vm_a, vm_b) = (VarMap::new(), VarMap::new());
        let ours = BatchNorm2d::new(3, VarBuilder::from_varmap(&vm_a, DType::F64, &dev)).unwrap();
        let cfg = candle_nn::BatchNormConfig {
            eps: 1e-5,
            remove_mean: true,
            affine: true,
            momentum: 0.1,
        };
        let theirs =
            candle_nn::batch_norm(3, cfg, VarBuilder::from_varmap(&vm_b, DType::F64, &dev))
                .unwrap();
        // Same non-trivial affine parameters in both.
        for vm in [&vm_a, &vm_b] {
            let d = vm.data().lock().unwrap();
            d["weight"]
                .set(&Tensor::new(&[0.5f64, 1.5, -2.0], &dev).unwrap())
                .unwrap();
            d["bias"]
                .set(&Tensor::new(&[0.1f64, -0.3, 0.7], &dev).unwrap())
                .unwrap();
        }
        let x = Var::from_tensor(&rand(&[2, 3, 5, 7], 1)).unwrap();
        let r = rand(&[2, 3, 5, 7], 2);
        let (ya, yb) = (
            ours.forward_t(x.as_tensor(), true).unwrap(),
            theirs.forward_t(x.as_tensor(), true).unwrap(),
        );
        assert!(max_diff(&vec(&ya), &vec(&yb)) < 1e-12);
        let ga = (ya * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let gb = (yb * &r).unwrap().sum_all().unwrap().backward().unwrap();
        assert!(max_diff(&vec(ga.get(&x).unwrap()), &vec(gb.get(&x).unwrap())) < 1e-12);
        for n in ["weight", "bias"] {
            let (va, vb) = (
                &vm_a.data().lock().unwrap()[n],
                &vm_b.data().lock().unwrap()[n],
            );
            assert!(
                max_diff(&vec(ga.get(va).unwrap()), &vec(gb.get(vb).unwrap())) < 1e-12,
                "{n}"
            );
        }
        for n in ["running_mean", "running_var"] {
            let (a, b) = (
                vec(vm_a.data().lock().unwrap()[n].as_tensor()),
                vec(vm_b.data().lock().unwrap()[n].as_tensor()),
            );
            assert!(max_diff(&a, &b) < 1e-12, "{n}: {a:?} vs {b:?}");
            assert!(a
                .iter()
                .any(|v| (v - if n == "running_var" { 1.0 } else { 0.0 }).abs() > 1e-3));
        }
        let (ea, eb) = (
            ours.forward_t(x.as_tensor(), false).unwrap(),
            theirs.forward_t(x.as_tensor(), false).unwrap(),
        );
        assert!(max_diff(&vec(&ea), &vec(&eb)) < 1e-12);
    }

    #[test]
    fn gradients_match_finite_differences() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let bn = BatchNorm2d::new(2, VarBuilder::from_varmap(&vm, DType::F64, &dev)).unwrap();
        vm.data().lock().unwrap()["weight"]
            .set(&Tensor::new(&[0.7f64, -1.3], &dev).unwrap())
            .unwrap();
        let x = Var::from_tensor(&rand(&[3, 2, 2, 3], 5)).unwrap();
        let r = rand(&[3, 2, 2, 3], 6);
        let f = |t: &Tensor| -> f64 {
            (bn.forward_t(t, true).unwrap() * &r)
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar()
                .unwrap()
        };
        let g = vec((bn.forward_t(x.as_tensor(), true).unwrap() * &r)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap()
            .get(&x)
            .unwrap());
        check_gradient("input", &vec(x.as_tensor()), &g, (1e-6, 1e-6, 1), |v| {
            f(&Tensor::from_vec(v, x.dims(), &dev).unwrap())
        });
    }
}
