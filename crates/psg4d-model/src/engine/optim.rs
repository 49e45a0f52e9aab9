//! AdamW with decoupled weight decay and global gradient-norm clipping,
//! whose moments can be saved and loaded, so a resumed run continues
//! exactly where it stopped.

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
use rayon::prelude::*;
use std::collections::HashMap;

pub struct AdamW {
    vars: Vec<(String, Var)>,
    m: HashMap<String, Tensor>,
    v: HashMap<String, Tensor>,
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
            vars,
            m: HashMap::new(),
            v: HashMap::new(),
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
        let sums: Vec<f64> = self
            .vars
            .par_iter()
            .map(|(_, v)| match grads.get(v) {
                Some(g) => Ok(g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64),
                None => Ok(0.0),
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
        let norm = self.grad_norm(grads)?;
        let scale = if norm > clip && norm > 0.0 {
            clip / norm
        } else {
            1.0
        };
        self.step += 1;
        let t = self.step as i32;
        let (bc1, bc2) = (1.0 - self.beta1.powi(t), 1.0 - self.beta2.powi(t));
        // Every variable's update is independent: spread over the threads
        // (candle's element-wise ops run on the calling thread).
        let (b1, b2, eps, wd) = (self.beta1, self.beta2, self.eps, self.weight_decay);
        let (ms, vs) = (&self.m, &self.v);
        let moments: Vec<Option<(Tensor, Tensor)>> = self
            .vars
            .par_iter()
            .map(|(name, var)| -> Result<Option<(Tensor, Tensor)>> {
                let Some(g) = grads.get(var) else {
                    return Ok(None);
                };
                // Detached: the moments must not keep each step's graph alive.
                let g = (g.detach() * scale)?;
                let m = match ms.get(name) {
                    Some(m) => ((m * b1)? + (&g * (1.0 - b1))?)?,
                    None => (&g * (1.0 - b1))?,
                };
                let v = match vs.get(name) {
                    Some(v) => ((v * b2)? + (g.sqr()? * (1.0 - b2))?)?,
                    None => (g.sqr()? * (1.0 - b2))?,
                };
                let update = ((&m / bc1)? / ((&v / bc2)?.sqrt()? + eps)?)?;
                let decayed = (var.as_tensor().detach() * (1.0 - lr * wd))?;
                var.set(&(decayed - (update * lr)?)?.detach())?;
                Ok(Some((m.detach(), v.detach())))
            })
            .collect::<Result<_>>()?;
        for ((name, _), mv) in self.vars.iter().zip(moments) {
            if let Some((m, v)) = mv {
                self.m.insert(name.clone(), m);
                self.v.insert(name.clone(), v);
            }
        }
        Ok(norm)
    }

    /// Moments as named tensors (`m.<var>`, `v.<var>`).
    pub fn state(&self) -> HashMap<String, Tensor> {
        let mut out = HashMap::new();
        for (k, t) in &self.m {
            out.insert(format!("m.{k}"), t.clone());
        }
        for (k, t) in &self.v {
            out.insert(format!("v.{k}"), t.clone());
        }
        out
    }

    /// Restores moments saved by [`AdamW::state`].
    pub fn load_state(&mut self, state: HashMap<String, Tensor>, step: u64) {
        self.step = step;
        for (k, t) in state {
            if let Some(n) = k.strip_prefix("m.") {
                self.m.insert(n.to_string(), t);
            } else if let Some(n) = k.strip_prefix("v.") {
                self.v.insert(n.to_string(), t);
            }
        }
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
