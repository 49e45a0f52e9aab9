//! AdamW with decoupled weight decay and global gradient-norm clipping,
//! whose moments can be saved and loaded, so a resumed run continues
//! exactly where it stopped.
//!
//! On a CPU variable of f32 or f64 each update is one pass that writes its
//! moments and values in place: the element-wise ops allocated three fresh
//! buffers per variable per step (21 MB for `cpu_small()`), and faulting
//! their pages in cost more than the arithmetic (12–15 ms of an 18 ms
//! update). Any other variable (another device, or [`crate::Kernels`]
//! without ours) takes those element-wise ops, which give the same bits on
//! CPU (test).

use crate::scalar::Float;
use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, DType, InplaceOp1, Layout, Result, Storage, Tensor, Var};
use rayon::prelude::*;
use std::cell::RefCell;
use std::collections::HashMap;

/// The optimiser: its variables (sorted by name), their moments and the
/// step count.
pub struct AdamW {
    vars: Vec<(String, Var)>,
    /// Per variable (in `vars` order) its first and second moments, from
    /// its first gradient on; of the variable's element type.
    moments: Vec<Option<Moments>>,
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
        let ours = crate::kernels().ours;
        let sums: Vec<f64> = self
            .vars
            .par_iter()
            .map(|(name, v)| {
                let gs = part_grads(parts, name, v)?;
                if gs.is_empty() {
                    return Ok(0.0);
                }
                if !fast(ours, v) {
                    return sum_of_squares_candle(&gs);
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
        let ours = crate::kernels().ours;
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
                if !fast(ours, var) {
                    return update_candle(var, &gs, mo, &k);
                }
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
            let Some(mo) = mo else { continue };
            let (m, v) = mo.tensors(var.dims());
            out.insert(format!("m.{name}"), m);
            out.insert(format!("v.{name}"), v);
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
            let read = |t: Tensor, which: &str| -> Result<Tensor> {
                if t.dims() != var.dims() {
                    candle_core::bail!(
                        "optimiser state: {which}.{name} is {:?}, expected {:?}",
                        t.dims(),
                        var.dims()
                    );
                }
                if !matches!(var.dtype(), DType::F32 | DType::F64) {
                    candle_core::bail!("AdamW: {name} is {:?}; expected f32 or f64", var.dtype());
                }
                t.to_dtype(var.dtype())?.to_device(var.device())
            };
            *mo = match (m, v) {
                (Some(m), Some(v)) => Some(Moments::from_tensors(read(m, "m")?, read(v, "v")?)?),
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
        xs.push(crate::contiguous(v, l, "AdamW")?);
    }
    f(&xs)
}

/// Updates one variable of element type `T` (`n` elements) and its
/// moments `mo` (zeros before its first gradient, which gives the same
/// bits as the ops' first step: `0·β + 0 + x = x` for every `x = y + 0`).
fn update_var<T: Float>(
    name: &str,
    w: &Tensor,
    gs: &[Tensor],
    mo: &mut Option<Moments>,
    n: usize,
    k: &Coefficients,
) -> Result<()> {
    if let Some(Moments::Tensors(m, v)) = mo {
        // Moments of the candle path: to storages.
        *mo = Some(Moments::from_tensors(m.clone(), v.clone())?);
    }
    let Moments::Cpu(m, v) = mo.get_or_insert_with(|| {
        Moments::Cpu(
            T::storage(vec![T::default(); n]),
            T::storage(vec![T::default(); n]),
        )
    }) else {
        unreachable!("converted above")
    };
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

impl<T: Float> InplaceOp1 for InPlace<'_, T> {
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
fn sum_of_squares<T: Float>(gs: &[&[T]]) -> T {
    let mut s = T::default();
    for i in 0..gs[0].len() {
        let g = summed(gs, i);
        s += g * g;
    }
    s
}

/// Element `i` of the gradient parts added in part order.
#[inline(always)]
fn summed<T: Float>(gs: &[&[T]], i: usize) -> T {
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
fn update<T: Float>(w: &mut [T], m: &mut [T], v: &mut [T], gs: &[&[T]], k: &Coefficients) {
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

/// A variable's moments: CPU storages updated in place by our kernel, or
/// tensors (on the variable's device) updated by candle's ops.
#[derive(Debug, Clone)]
enum Moments {
    Cpu(CpuStorage, CpuStorage),
    Tensors(Tensor, Tensor),
}

impl Moments {
    /// Loaded moments: storages for a CPU variable of f32 or f64 (the fast
    /// path), tensors otherwise.
    fn from_tensors(m: Tensor, v: Tensor) -> Result<Self> {
        if !m.device().is_cpu() {
            return Ok(Moments::Tensors(m, v));
        }
        let storage = |t: &Tensor| -> Result<CpuStorage> {
            let t = t.flatten_all()?;
            Ok(match t.dtype() {
                DType::F32 => CpuStorage::F32(t.to_vec1()?),
                _ => CpuStorage::F64(t.to_dtype(DType::F64)?.to_vec1()?),
            })
        };
        Ok(Moments::Cpu(storage(&m)?, storage(&v)?))
    }

    /// Both moments as tensors of the variable's shape (CPU for storages).
    fn tensors(&self, dims: &[usize]) -> (Tensor, Tensor) {
        let t = |s: &CpuStorage| {
            match s {
                CpuStorage::F32(x) => f32::tensor(x.clone(), dims),
                CpuStorage::F64(x) => f64::tensor(x.clone(), dims),
                _ => unreachable!("moments are f32 or f64"),
            }
            .expect("moments have the variable's size")
        };
        match self {
            Moments::Cpu(m, v) => (t(m), t(v)),
            Moments::Tensors(m, v) => (m.clone(), v.clone()),
        }
    }
}

/// Whether `var` takes our in-place update: a CPU variable of f32 or f64,
/// with our kernels chosen (`ours`, read once per step on the caller's
/// thread).
fn fast(ours: bool, var: &Var) -> bool {
    ours && var.device().is_cpu() && matches!(var.dtype(), DType::F32 | DType::F64)
}

/// The gradient parts added in part order, with candle's ops.
fn summed_candle(gs: &[Tensor]) -> Result<Tensor> {
    let mut g = gs[0].clone();
    for d in &gs[1..] {
        g = (g + d)?;
    }
    Ok(g)
}

/// [`sum_of_squares`] with candle's ops, for any device.
fn sum_of_squares_candle(gs: &[Tensor]) -> Result<f64> {
    let s = summed_candle(gs)?.sqr()?.sum_all()?;
    s.to_dtype(DType::F64)?.to_scalar::<f64>()
}

/// The update of one variable with candle's ops (any device, any float
/// type): the same arithmetic as [`update`], op by op, so on CPU it gives
/// the same bits (test).
fn update_candle(
    var: &Var,
    gs: &[Tensor],
    mo: &mut Option<Moments>,
    k: &Coefficients,
) -> Result<()> {
    let g = (summed_candle(gs)? * k.scale)?;
    let (m0, v0) = mo.take().map(|x| x.tensors(var.dims())).unzip();
    let m = match m0 {
        Some(m) => ((m * k.b1)? + (&g * k.one_minus_b1)?)?,
        None => (&g * k.one_minus_b1)?,
    };
    let v = match v0 {
        Some(v) => ((v * k.b2)? + (g.sqr()? * k.one_minus_b2)?)?,
        None => (g.sqr()? * k.one_minus_b2)?,
    };
    let den = ((&v * k.inv_bc2)?.sqrt()? + k.eps)?;
    let u = ((&m * k.inv_bc1)? / den)?;
    let w = (var.as_tensor().detach() * k.decay)?;
    var.set(&(w - (u * k.lr)?)?)?;
    *mo = Some(Moments::Tensors(m, v));
    Ok(())
}

#[cfg(test)]
#[path = "optim_tests.rs"]
mod tests;
