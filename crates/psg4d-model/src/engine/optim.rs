//! AdamW with decoupled weight decay and global gradient-norm clipping,
//! whose moments can be saved and loaded, so a resumed run continues
//! exactly where it stopped.
//!
//! Each variable's update is one pass that writes its moments and values
//! in place: the former element-wise ops allocated three fresh buffers
//! per variable per step (21 MB for `cpu_small()`), and faulting their
//! pages in cost more than the arithmetic (12–15 ms of an 18 ms update).

use crate::kernels::conv::Float;
use crate::kernels::norm::Real;
use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, DType, InplaceOp1, Layout, Result, Storage, Tensor, Var};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::collections::HashMap;

/// The optimisation settings every trainer has, written flat in a
/// config's "train" section (`"epochs"`, `"lr"`, … beside the trainer's
/// own fields). The relation model takes one video per step and has no
/// `batch_size`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimConfig {
    pub epochs: usize,
    /// Samples per optimiser step (stage 1: frames; the relation model:
    /// unset, one video).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub batch_size: Option<usize>,
    /// Peak learning rate (linear warm-up, then cosine decay).
    pub lr: f64,
    /// AdamW's decoupled weight decay.
    pub weight_decay: f64,
    pub warmup_steps: u64,
    /// Global gradient-norm clip.
    pub clip: f64,
    /// Seed of initialisation, shuffles and draws.
    pub seed: u64,
}

impl OptimConfig {
    /// Refuses settings that cannot train, naming the field: with
    /// `batched`, `batch_size` must be at least 1; without, absent.
    pub fn check(&self, batched: bool) -> crate::error::Result<()> {
        use crate::error::ModelError;
        match (batched, self.batch_size) {
            (true, None) => Err(ModelError::Input(
                "train.batch_size: missing (samples per optimiser step)".into(),
            )),
            (true, Some(0)) => Err(ModelError::Input(
                "train.batch_size: expected at least 1, got 0".into(),
            )),
            (false, Some(n)) => Err(ModelError::Input(format!(
                "train.batch_size: the relation model takes one video per step; remove it (got {n})"
            ))),
            _ => Ok(()),
        }
    }
}

pub struct AdamW {
    vars: Vec<(String, Var)>,
    /// Per variable (in `vars` order) its first and second moments, from
    /// its first gradient on; of the variable's element type.
    moments: Vec<Option<(CpuStorage, CpuStorage)>>,
    pub step: u64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
}

impl AdamW {
    /// `vars`: name → variable (sorted by name for a fixed order).
    pub fn new(mut vars: Vec<(String, Var)>, weight_decay: f64) -> Self {
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        AdamW {
            moments: vec![None; vars.len()],
            vars,
            step: 0,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay,
        }
    }

    /// The global L2 norm of the gradients: each variable's sum of squares
    /// on any thread, added in name order (the same bits on any number of
    /// threads).
    pub fn grad_norm(&self, grads: &GradStore) -> Result<f64> {
        self.parts_norm(std::slice::from_ref(grads))
    }

    /// The global L2 norm of the parts' gradients summed.
    fn parts_norm(&self, parts: &[GradStore]) -> Result<f64> {
        let sums: Vec<f64> = self
            .vars
            .par_iter()
            .map(|(name, v)| {
                let gs = part_grads(parts, name, v)?;
                if gs.is_empty() {
                    return Ok(0.0);
                }
                match v.dtype() {
                    DType::F32 => elements::<f32, _>(&gs, |g| Ok(sum_of_squares(g).to_f64())),
                    DType::F64 => elements::<f64, _>(&gs, |g| Ok(sum_of_squares(g))),
                    d => candle_core::bail!("AdamW: {name} is {d:?}; expected f32 or f64"),
                }
            })
            .collect::<Result<_>>()?;
        let mut s = 0f64;
        for x in sums {
            s += x;
        }
        Ok(s.sqrt())
    }

    /// One update at learning rate `lr`, clipping the global gradient norm to `clip`.
    pub fn step(&mut self, grads: &GradStore, lr: f64, clip: f64) -> Result<f64> {
        self.step_parts(std::slice::from_ref(grads), lr, clip)
    }

    /// One update from the gradients of a batch's parts (`"batch_splits"`),
    /// summed in part order as [`super::split::sum_gradients`] adds them,
    /// without building the summed store. The bits equal those of the
    /// element-wise ops it replaces (candle's affine `x·a + b`, then the
    /// binary ops; test).
    pub fn step_parts(&mut self, parts: &[GradStore], lr: f64, clip: f64) -> Result<f64> {
        let norm = self.parts_norm(parts)?;
        let scale = if norm > clip && norm > 0.0 {
            clip / norm
        } else {
            1.0
        };
        self.step += 1;
        let t = self.step as i32;
        let (bc1, bc2) = (1.0 - self.beta1.powi(t), 1.0 - self.beta2.powi(t));
        let k = Coefficients {
            scale,
            b1: self.beta1,
            one_minus_b1: 1.0 - self.beta1,
            b2: self.beta2,
            one_minus_b2: 1.0 - self.beta2,
            inv_bc1: 1.0 / bc1,
            inv_bc2: 1.0 / bc2,
            eps: self.eps,
            decay: 1.0 - lr * self.weight_decay,
            lr,
        };
        // Every variable's update is independent: spread over the threads.
        self.vars
            .par_iter()
            .zip(self.moments.par_iter_mut())
            .try_for_each(|((name, var), mo)| -> Result<()> {
                let gs = part_grads(parts, name, var)?;
                if gs.is_empty() {
                    return Ok(());
                }
                let w = var.as_tensor();
                // A gradient sharing the variable's storage (none of
                // candle's backward ops make one, but nothing forbids it)
                // is copied: the update holds the variable's write lock.
                let gs = gs
                    .into_iter()
                    .map(|g| {
                        if shares_storage(&g, w) {
                            g.copy()
                        } else {
                            Ok(g)
                        }
                    })
                    .collect::<Result<Vec<_>>>()?;
                let n = w.elem_count();
                match var.dtype() {
                    DType::F32 => update_var::<f32>(name, w, &gs, mo, n, &k),
                    DType::F64 => update_var::<f64>(name, w, &gs, mo, n, &k),
                    d => candle_core::bail!("AdamW: {name} is {d:?}; expected f32 or f64"),
                }
            })?;
        Ok(norm)
    }

    /// Moments as named tensors (`m.<var>`, `v.<var>`).
    pub fn state(&self) -> HashMap<String, Tensor> {
        let mut out = HashMap::new();
        for ((name, var), mo) in self.vars.iter().zip(&self.moments) {
            let Some((m, v)) = mo else { continue };
            for (prefix, s) in [("m", m), ("v", v)] {
                let t = match s {
                    CpuStorage::F32(x) => f32::tensor(x.clone(), var.dims()),
                    CpuStorage::F64(x) => f64::tensor(x.clone(), var.dims()),
                    _ => unreachable!("moments are f32 or f64"),
                };
                out.insert(
                    format!("{prefix}.{name}"),
                    t.expect("moments have the variable's size"),
                );
            }
        }
        out
    }

    /// Restores moments saved by [`AdamW::state`]. Every tensor must be the
    /// `m` or `v` of a variable, of its size, and each variable must have
    /// both or neither.
    pub fn load_state(&mut self, mut state: HashMap<String, Tensor>, step: u64) -> Result<()> {
        let mut moments = vec![None; self.vars.len()];
        for ((name, var), mo) in self.vars.iter().zip(moments.iter_mut()) {
            let (m, v) = (
                state.remove(&format!("m.{name}")),
                state.remove(&format!("v.{name}")),
            );
            let read = |t: Tensor, which: &str| -> Result<CpuStorage> {
                if t.dims() != var.dims() {
                    candle_core::bail!(
                        "optimiser state: {which}.{name} is {:?}, expected {:?}",
                        t.dims(),
                        var.dims()
                    );
                }
                let t = t.flatten_all()?.to_dtype(var.dtype())?;
                Ok(match var.dtype() {
                    DType::F32 => CpuStorage::F32(t.to_vec1()?),
                    DType::F64 => CpuStorage::F64(t.to_vec1()?),
                    d => candle_core::bail!("AdamW: {name} is {d:?}; expected f32 or f64"),
                })
            };
            *mo = match (m, v) {
                (Some(m), Some(v)) => Some((read(m, "m")?, read(v, "v")?)),
                (None, None) => None,
                _ => candle_core::bail!("optimiser state: {name} has only one of its two moments"),
            };
        }
        if let Some(k) = state.keys().min() {
            candle_core::bail!("optimiser state: {k} names no variable of the model");
        }
        self.moments = moments;
        self.step = step;
        Ok(())
    }
}

/// The parts' gradients of `var` (called `name`), in part order.
fn part_grads(parts: &[GradStore], name: &str, var: &Var) -> Result<Vec<Tensor>> {
    parts
        .iter()
        .filter_map(|p| p.get(var))
        .map(|g| {
            if g.dims() != var.dims() {
                candle_core::bail!(
                    "AdamW: {name} is {:?}, but its gradient is {:?}",
                    var.dims(),
                    g.dims()
                );
            }
            g.detach().contiguous()
        })
        .collect()
}

/// Whether `a`'s elements lie in `b`'s storage.
fn shares_storage(a: &Tensor, b: &Tensor) -> bool {
    let ptr = |t: &Tensor| -> Option<(usize, usize)> {
        let (s, _) = t.storage_and_layout();
        match &*s {
            Storage::Cpu(CpuStorage::F32(v)) => Some((v.as_ptr() as usize, v.len() * 4)),
            Storage::Cpu(CpuStorage::F64(v)) => Some((v.as_ptr() as usize, v.len() * 8)),
            _ => None,
        }
    };
    match (ptr(a), ptr(b)) {
        (Some((a, la)), Some((b, lb))) => a < b + lb && b < a + la,
        _ => false,
    }
}

/// Runs `f` on the elements of contiguous CPU tensors of type `T`.
fn elements<T: Float, R>(ts: &[Tensor], f: impl FnOnce(&[&[T]]) -> Result<R>) -> Result<R> {
    let held: Vec<_> = ts.iter().map(|t| t.storage_and_layout()).collect();
    let mut xs = Vec::with_capacity(held.len());
    for (s, l) in &held {
        let Storage::Cpu(c) = &**s else {
            candle_core::bail!("AdamW: expected CPU tensors")
        };
        let Some(v) = T::elements(c) else {
            candle_core::bail!("AdamW: a gradient of another type than its variable")
        };
        xs.push(crate::kernels::contiguous(v, l, "AdamW")?);
    }
    f(&xs)
}

/// Updates one variable of element type `T` (`n` elements) and its
/// moments `mo` (zeros before its first gradient, which gives the same
/// bits as the ops' first step: `0·β + 0 + x = x` for every `x = y + 0`).
fn update_var<T: Real>(
    name: &str,
    w: &Tensor,
    gs: &[Tensor],
    mo: &mut Option<(CpuStorage, CpuStorage)>,
    n: usize,
    k: &Coefficients,
) -> Result<()> {
    let (m, v) = mo.get_or_insert_with(|| {
        (
            T::storage(vec![T::default(); n]),
            T::storage(vec![T::default(); n]),
        )
    });
    let (Some(m), Some(v)) = (T::elements_mut(m), T::elements_mut(v)) else {
        candle_core::bail!("AdamW: the moments of {name} are of another type than it");
    };
    if m.len() != n || v.len() != n {
        candle_core::bail!(
            "AdamW: the moments of {name} have {} elements, expected {n}",
            m.len()
        );
    }
    elements::<T, _>(gs, |g| {
        w.inplace_op1(&InPlace {
            gradients: g,
            moments: RefCell::new((m, v)),
            k,
        })
    })
}

/// The update as an in-place op on the variable's storage.
struct InPlace<'a, T> {
    gradients: &'a [&'a [T]],
    moments: RefCell<(&'a mut [T], &'a mut [T])>,
    k: &'a Coefficients,
}

impl<T: Real> InplaceOp1 for InPlace<'_, T> {
    fn name(&self) -> &'static str {
        "adamw"
    }

    fn cpu_fwd(&self, s: &mut CpuStorage, l: &Layout) -> Result<()> {
        let Some((a, b)) = l.contiguous_offsets() else {
            candle_core::bail!("AdamW: a variable must be contiguous")
        };
        let Some(w) = T::elements_mut(s) else {
            candle_core::bail!("AdamW: a variable of another type than its gradient")
        };
        let mut mv = self.moments.borrow_mut();
        let (m, v) = &mut *mv;
        update(&mut w[a..b], m, v, self.gradients, self.k);
        Ok(())
    }
}

/// The sum of squares of the parts' gradients added, accumulated in
/// order in `T` (as `sqr` then `sum_all` add them).
fn sum_of_squares<T: Real>(gs: &[&[T]]) -> T {
    let mut s = T::default();
    for i in 0..gs[0].len() {
        let g = summed(gs, i);
        s += g * g;
    }
    s
}

/// Element `i` of the gradient parts added in part order.
#[inline(always)]
fn summed<T: Real>(gs: &[&[T]], i: usize) -> T {
    let mut g = gs[0][i];
    for d in &gs[1..] {
        g += d[i];
    }
    g
}

/// One step's scalars, as the element-wise ops received them (f64).
struct Coefficients {
    scale: f64,
    b1: f64,
    one_minus_b1: f64,
    b2: f64,
    one_minus_b2: f64,
    inv_bc1: f64,
    inv_bc2: f64,
    eps: f64,
    decay: f64,
    lr: f64,
}

/// Updates `w`, `m` and `v` in place from the gradient parts `gs`: the
/// ops `g·s`, `m·β₁ + g·(1-β₁)`, `v·β₂ + g²·(1-β₂)`,
/// `(m/bc₁) / (√(v/bc₂) + ε)`, `w·(1-lr·wd) - update·lr`, each scalar
/// product an affine `x·a + 0` in `T` as candle computes it.
fn update<T: Real>(w: &mut [T], m: &mut [T], v: &mut [T], gs: &[&[T]], k: &Coefficients) {
    let c = T::of_f64;
    let z = T::default();
    let (scale, b1, ob1, b2, ob2) = (
        c(k.scale),
        c(k.b1),
        c(k.one_minus_b1),
        c(k.b2),
        c(k.one_minus_b2),
    );
    let (ibc1, ibc2, eps, decay, lr) = (c(k.inv_bc1), c(k.inv_bc2), c(k.eps), c(k.decay), c(k.lr));
    for (i, ((w, m), v)) in w.iter_mut().zip(m.iter_mut()).zip(v.iter_mut()).enumerate() {
        let g = summed(gs, i) * scale + z;
        *m = (*m * b1 + z) + (g * ob1 + z);
        *v = (*v * b2 + z) + ((g * g) * ob2 + z);
        let u = (*m * ibc1 + z) / ((*v * ibc2 + z).sqrt() * T::ONE + eps);
        *w = (*w * decay + z) - (u * lr + z);
    }
}

/// Linear warm-up to `base` over `warmup` steps, then cosine decay to 5%.
pub fn learning_rate(base: f64, step: u64, warmup: u64, total: u64) -> f64 {
    if step < warmup {
        return base * (step + 1) as f64 / warmup as f64;
    }
    let p = ((step - warmup) as f64 / (total.saturating_sub(warmup)).max(1) as f64).min(1.0);
    base * (0.05 + 0.95 * 0.5 * (1.0 + (std::f64::consts::PI * p).cos()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    /// The update as separate candle ops (the optimiser before it was one
    /// pass), on gradients summed with `sum_gradients`.
    fn op_step(
        vars: &[(String, Var)],
        ms: &mut HashMap<String, Tensor>,
        vs: &mut HashMap<String, Tensor>,
        t: i32,
        parts: Vec<GradStore>,
        lr: f64,
        clip: f64,
    ) -> f64 {
        let grads = crate::engine::split::sum_gradients(vars, parts).unwrap();
        let mut s = 0f64;
        for (_, v) in vars {
            if let Some(g) = grads.get(v) {
                s += g
                    .sqr()
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap() as f64;
            }
        }
        let norm = s.sqrt();
        let scale = if norm > clip { clip / norm } else { 1.0 };
        let (b1, b2, eps, wd) = (0.9f64, 0.999f64, 1e-8, 0.05);
        let (bc1, bc2) = (1.0 - b1.powi(t), 1.0 - b2.powi(t));
        for (name, var) in vars {
            let Some(g) = grads.get(var) else { continue };
            let g = (g.detach() * scale).unwrap();
            let m = match ms.get(name) {
                Some(m) => ((m * b1).unwrap() + (&g * (1.0 - b1)).unwrap()).unwrap(),
                None => (&g * (1.0 - b1)).unwrap(),
            };
            let v = match vs.get(name) {
                Some(v) => ((v * b2).unwrap() + (g.sqr().unwrap() * (1.0 - b2)).unwrap()).unwrap(),
                None => (g.sqr().unwrap() * (1.0 - b2)).unwrap(),
            };
            let den = ((&v / bc2).unwrap().sqrt().unwrap() + eps).unwrap();
            let update = ((&m / bc1).unwrap() / den).unwrap();
            let decayed = (var.as_tensor().detach() * (1.0 - lr * wd)).unwrap();
            var.set(&(decayed - (update * lr).unwrap()).unwrap())
                .unwrap();
            ms.insert(name.clone(), m);
            vs.insert(name.clone(), v);
        }
        norm
    }

    /// One pass per variable gives the same bits as the element-wise ops,
    /// for gradients in two parts (one variable missing from one part, one
    /// from both), with the norm clipped and not.
    #[test]
    fn one_pass_update_equals_the_element_wise_ops_bit_for_bit() {
        let make = || {
            ["a", "b", "c"]
                .iter()
                .enumerate()
                .map(|(k, n)| {
                    let x = crate::kernels::testing::rand(&[3, 5 + k], k as u64, -1.0, 1.0);
                    let x = x.to_dtype(candle_core::DType::F32).unwrap();
                    (n.to_string(), Var::from_tensor(&x).unwrap())
                })
                .collect::<Vec<_>>()
        };
        let (va, vb) = (make(), make());
        let mut opt = AdamW::new(va.clone(), 0.05);
        let (mut ms, mut vs) = (HashMap::new(), HashMap::new());
        // Part 0 sees a and b, part 1 sees a only; c gets no gradient.
        let parts = |vars: &[(String, Var)], step: usize| -> Vec<GradStore> {
            (0..2)
                .map(|p| {
                    let r =
                        crate::kernels::testing::rand(&[3, 5], (10 * step + p) as u64, -2.0, 2.0)
                            .to_dtype(candle_core::DType::F32)
                            .unwrap();
                    let mut l = (vars[0].1.as_tensor() * &r).unwrap().sum_all().unwrap();
                    if p == 0 {
                        let q = vars[1].1.as_tensor().sqr().unwrap().sum_all().unwrap();
                        l = (l + q).unwrap();
                    }
                    l.backward().unwrap()
                })
                .collect()
        };
        for (step, clip) in [100.0, 100.0, 0.5, 0.5, 100.0].into_iter().enumerate() {
            let lr = 0.01 * (step + 1) as f64;
            let got = opt.step_parts(&parts(&va, step), lr, clip).unwrap();
            let want = op_step(
                &vb,
                &mut ms,
                &mut vs,
                step as i32 + 1,
                parts(&vb, step),
                lr,
                clip,
            );
            assert_eq!(got.to_bits(), want.to_bits(), "norm at step {step}");
            for ((n, a), (_, b)) in va.iter().zip(&vb) {
                let bits = crate::kernels::testing::f32_bits;
                assert_eq!(
                    bits(a.as_tensor()),
                    bits(b.as_tensor()),
                    "{n} at step {step}"
                );
                let st = opt.state();
                match (st.get(&format!("m.{n}")), ms.get(n)) {
                    (Some(x), Some(y)) => {
                        assert_eq!(bits(x), bits(y), "m of {n}");
                        assert_eq!(bits(&st[&format!("v.{n}")]), bits(&vs[n]), "v of {n}");
                    }
                    (None, None) => assert_eq!(n, "c"),
                    _ => panic!("moments of {n} differ in presence"),
                }
            }
        }
        assert_eq!(opt.step, 5);
    }

    /// A gradient of another shape than its variable is an error naming it.
    #[test]
    fn a_gradient_of_the_wrong_shape_is_an_error() {
        let dev = Device::Cpu;
        let x = Var::from_vec(vec![1f32, 2.0], 2, &dev).unwrap();
        let mut g = x.as_tensor().sum_all().unwrap().backward().unwrap();
        g.insert(x.as_tensor(), Tensor::new(&[1f32, 2.0, 3.0], &dev).unwrap());
        let mut opt = AdamW::new(vec![("x".into(), x)], 0.0);
        let e = opt.step(&g, 0.1, 1.0).unwrap_err().to_string();
        assert!(
            e.contains("AdamW: x is [2], but its gradient is [3]"),
            "{e}"
        );
    }

    /// Saved moments load back into the same updates; a state that does
    /// not fit the variables is an error naming the tensor.
    #[test]
    fn moments_round_trip_and_a_foreign_state_is_refused() {
        let dev = Device::Cpu;
        let run = |opt: &mut AdamW, x: &Var, steps: usize| {
            for _ in 0..steps {
                let g = x
                    .as_tensor()
                    .sqr()
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .backward()
                    .unwrap();
                opt.step(&g, 0.05, 1.0).unwrap();
            }
        };
        let x = Var::from_vec(vec![3f32, -2.0, 0.5], 3, &dev).unwrap();
        let mut a = AdamW::new(vec![("x".into(), x.clone())], 0.01);
        run(&mut a, &x, 3);
        let saved = (x.as_tensor().copy().unwrap(), a.state(), a.step);
        run(&mut a, &x, 2);
        let want: Vec<f32> = x.as_tensor().to_vec1().unwrap();
        x.set(&saved.0).unwrap();
        let mut b = AdamW::new(vec![("x".into(), x.clone())], 0.01);
        b.load_state(saved.1.clone(), saved.2).unwrap();
        run(&mut b, &x, 2);
        assert_eq!(x.as_tensor().to_vec1::<f32>().unwrap(), want);
        assert_eq!(b.step, 5);
        let mut refused = |edit: &dyn Fn(&mut HashMap<String, Tensor>)| {
            let mut st = saved.1.clone();
            edit(&mut st);
            b.load_state(st, 3).unwrap_err().to_string()
        };
        let e = refused(&|st| {
            st.remove("v.x");
        });
        assert!(
            e.contains("optimiser state: x has only one of its two moments"),
            "{e}"
        );
        let e = refused(&|st| {
            st.insert(
                "m.y".into(),
                Tensor::zeros(3, candle_core::DType::F32, &dev).unwrap(),
            );
        });
        assert!(
            e.contains("optimiser state: m.y names no variable of the model"),
            "{e}"
        );
        let e = refused(&|st| {
            st.insert(
                "m.x".into(),
                Tensor::zeros(4, candle_core::DType::F32, &dev).unwrap(),
            );
        });
        assert!(
            e.contains("optimiser state: m.x is [4], expected [3]"),
            "{e}"
        );
    }

    #[test]
    fn adamw_minimises_a_quadratic_and_clips() {
        let dev = Device::Cpu;
        let x = Var::from_vec(vec![3f32, -2.0], 2, &dev).unwrap();
        let mut opt = AdamW::new(vec![("x".into(), x.clone())], 0.0);
        for _ in 0..300 {
            let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
            let g = loss.backward().unwrap();
            opt.step(&g, 0.05, 1.0).unwrap();
        }
        let v: Vec<f32> = x.as_tensor().to_vec1().unwrap();
        assert!(v.iter().all(|a| a.abs() < 0.05), "{v:?}");
        assert_eq!(opt.step, 300);
        assert_eq!(opt.state().len(), 2);
        assert!((learning_rate(1.0, 0, 10, 100) - 0.1).abs() < 1e-12);
        assert!((learning_rate(1.0, 100, 10, 100) - 0.05).abs() < 1e-12);
    }
}
