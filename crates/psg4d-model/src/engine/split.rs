//! A batch split into parts that run at the same time, each on its own
//! thread with its own share of the cores (`"batch_splits"` in a stage-1
//! training config).
//!
//! Why: inside one forward and backward pass, many of candle's operations
//! (element-wise maps, the accumulation of gradients in `backward`) run on
//! one thread, so on this 2-core machine a step kept the cores only 60–70 %
//! busy. Two halves of the batch on two threads keep both busy.
//!
//! What changes: batch norm normalises each part with that part's
//! statistics (as data-parallel training without synchronised batch norm
//! does); the running statistics move once per layer with the whole
//! batch's statistics, pooled exactly from the parts (`norm::apply_merged`).
//! The loss is the whole batch's mean (each part's mean weighted by its
//! share of the images), and the gradient the sum of the parts'.

use crate::error::{ModelError, Result};
use crate::kernels::norm;
use candle_core::backprop::GradStore;
use candle_core::Var;
use std::ops::Range;

/// One thread pool per part.
pub struct BatchSplit {
    pools: Vec<rayon::ThreadPool>,
}

impl BatchSplit {
    /// `parts` pools, the current pool's threads shared among them (at
    /// least one each).
    pub fn new(parts: usize) -> Result<Self> {
        let threads = (rayon::current_num_threads() / parts.max(1)).max(1);
        let pools = (0..parts.max(1))
            .map(|_| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .map_err(|e| ModelError::Input(format!("batch split: no thread pool: {e}")))
            })
            .collect::<Result<_>>()?;
        Ok(BatchSplit { pools })
    }

    pub fn parts(&self) -> usize {
        self.pools.len()
    }

    /// Runs `f(k)` for every part `k` on its own thread, inside its pool,
    /// with the batch norms' running-statistics updates deferred; then
    /// applies them merged. Results in part order.
    pub fn run<R: Send>(&self, f: impl Fn(usize) -> Result<R> + Sync) -> Result<Vec<R>> {
        let f = &f;
        let outcomes: Vec<_> = std::thread::scope(|sc| {
            let handles: Vec<_> = self
                .pools
                .iter()
                .enumerate()
                .map(|(k, pool)| {
                    sc.spawn(move || pool.install(|| norm::deferring_running_stats(|| f(k))))
                })
                .collect();
            handles.into_iter().map(|h| h.join()).collect()
        });
        let mut results = Vec::with_capacity(outcomes.len());
        let mut updates = Vec::with_capacity(outcomes.len());
        for (k, o) in outcomes.into_iter().enumerate() {
            let (r, u) = o.map_err(|_| {
                ModelError::Input(format!("batch split: part {k}'s thread panicked"))
            })?;
            results.push(r?);
            updates.push(u);
        }
        norm::apply_merged(&updates).map_err(ModelError::tensor("running statistics"))?;
        Ok(results)
    }
}

/// `n` items in `parts` contiguous ranges whose sizes differ by at most
/// one (the first ones larger); empty ranges are left out.
pub fn ranges(n: usize, parts: usize) -> Vec<Range<usize>> {
    let parts = parts.clamp(1, n.max(1));
    let (q, r) = (n / parts, n % parts);
    let mut out = Vec::with_capacity(parts);
    let mut at = 0;
    for k in 0..parts {
        let len = q + usize::from(k < r);
        if len > 0 {
            out.push(at..at + len);
        }
        at += len;
    }
    out
}

/// The sum of the parts' gradients of `vars`, in the first part's store.
pub fn sum_gradients(vars: &[(String, Var)], parts: Vec<GradStore>) -> Result<GradStore> {
    let mut it = parts.into_iter();
    let Some(mut total) = it.next() else {
        return Err(ModelError::Input("batch split: no gradients".into()));
    };
    let rest: Vec<GradStore> = it.collect();
    if rest.is_empty() {
        return Ok(total);
    }
    for (name, var) in vars {
        let mut sum = total.get(var.as_tensor()).cloned();
        for g in &rest {
            if let Some(d) = g.get(var.as_tensor()) {
                sum = Some(match sum {
                    None => d.clone(),
                    Some(s) => {
                        (s + d).map_err(ModelError::tensor(format!("gradient of {name}")))?
                    }
                });
            }
        }
        if let Some(s) = sum {
            total.insert(var.as_tensor(), s);
        }
    }
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testing::{max_diff, rand, vec};
    use crate::nn::ConvBn;
    use candle_core::{DType, Device, Tensor};
    use candle_nn::{VarBuilder, VarMap};

    fn layer() -> (VarMap, ConvBn, Vec<(String, Var)>) {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F64, &dev);
        let cb = ConvBn::new(2, 3, 3, 1, true, vb.pp("conv"), vb.pp("bn")).unwrap();
        vm.data().lock().unwrap()["conv.weight"]
            .set(&rand(&[3, 2, 3, 3], 1, -0.5, 0.5))
            .unwrap();
        let vars = crate::engine::named_vars(&vm);
        (vm, cb, vars)
    }

    fn part_loss(cb: &ConvBn, x: &Tensor, r: &Tensor, range: Range<usize>, n: usize) -> Tensor {
        let len = range.len();
        let y = cb
            .forward_t(&x.narrow(0, range.start, len).unwrap(), true)
            .unwrap();
        ((y * r.narrow(0, range.start, len).unwrap())
            .unwrap()
            .sum_all()
            .unwrap()
            * (len as f64 / n as f64))
            .unwrap()
    }

    /// Two parts on two threads give the parts' gradients summed (the same
    /// bits as computing them one after the other), in part order, and the
    /// running statistics of one batch norm over the whole batch.
    #[test]
    fn parts_run_on_threads_sum_gradients_and_pool_the_running_statistics() {
        let x = rand(&[5, 2, 6, 7], 2, -1.0, 2.0);
        let r = rand(&[5, 3, 6, 7], 3, -1.0, 1.0);
        let parts = ranges(5, 2);
        let (vm_a, cb_a, vars_a) = layer();
        let split = BatchSplit::new(2).unwrap();
        let out = split
            .run(|k| {
                let l = part_loss(&cb_a, &x, &r, parts[k].clone(), 5);
                Ok((k, l.backward().unwrap()))
            })
            .unwrap();
        assert_eq!(out.iter().map(|o| o.0).collect::<Vec<_>>(), vec![0, 1]);
        let got = sum_gradients(&vars_a, out.into_iter().map(|o| o.1).collect()).unwrap();
        // The same parts one after the other, on this thread.
        let (vm_b, cb_b, vars_b) = layer();
        let seq: Vec<GradStore> = parts
            .iter()
            .map(|p| {
                let (g, _) = norm::deferring_running_stats(|| {
                    part_loss(&cb_b, &x, &r, p.clone(), 5).backward().unwrap()
                });
                g
            })
            .collect();
        let want = sum_gradients(&vars_b, seq).unwrap();
        for ((name, va), (_, vb)) in vars_a.iter().zip(&vars_b) {
            match (got.get(va.as_tensor()), want.get(vb.as_tensor())) {
                (Some(a), Some(b)) => assert_eq!(vec(a), vec(b), "{name}"),
                (None, None) => {}
                _ => panic!("{name}: a gradient on one side only"),
            }
        }
        let weight = vm_a.data().lock().unwrap()["conv.weight"].clone();
        assert!(got.get(weight.as_tensor()).is_some());
        // A third copy sees the whole batch at once: the same running
        // statistics as the pooled parts.
        let (vm_c, cb_c, _) = layer();
        cb_c.forward_t(&x, true).unwrap();
        let running = |vm: &VarMap, n: &str| vec(vm.data().lock().unwrap()[n].as_tensor());
        let (fresh, _, _) = layer();
        for n in ["bn.running_mean", "bn.running_var"] {
            let (a, c) = (running(&vm_a, n), running(&vm_c, n));
            assert!(max_diff(&a, &c) < 1e-12, "{n}: {a:?} vs {c:?}");
            // The sequential copy's updates were recorded, never applied.
            assert_eq!(running(&vm_b, n), running(&fresh, n), "{n}");
        }
    }

    #[test]
    fn a_part_that_fails_names_its_error() {
        let split = BatchSplit::new(2).unwrap();
        let e = split
            .run(|k| {
                if k == 1 {
                    Err(ModelError::Input("part one failed".into()))
                } else {
                    Ok(())
                }
            })
            .unwrap_err();
        assert_eq!(e.to_string(), "part one failed");
    }

    #[test]
    fn ranges_cover_the_batch_in_near_equal_parts() {
        assert_eq!(ranges(4, 2), vec![0..2, 2..4]);
        assert_eq!(ranges(5, 2), vec![0..3, 3..5]);
        assert_eq!(ranges(3, 4), vec![0..1, 1..2, 2..3]);
        assert_eq!(ranges(1, 2), vec![0..1]);
        assert_eq!(ranges(7, 1), vec![0..7]);
    }
}
