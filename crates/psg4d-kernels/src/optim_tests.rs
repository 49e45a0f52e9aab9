//! AdamW: one pass against the element-wise ops, the candle path against
//! our kernel, shapes and saved state.

use super::*;
use crate::{with_kernels, Kernels};
use candle_core::Device;

/// The parts' gradients added per variable in part order (as
/// psg4d-model's `engine::split::sum_gradients` adds them).
fn sum_parts(vars: &[(String, Var)], parts: Vec<GradStore>) -> GradStore {
    let mut it = parts.into_iter();
    let mut total = it.next().expect("a part");
    let rest: Vec<GradStore> = it.collect();
    for (_, var) in vars {
        let mut sum = total.get(var.as_tensor()).cloned();
        for g in &rest {
            if let Some(d) = g.get(var.as_tensor()) {
                sum = Some(match sum {
                    None => d.clone(),
                    Some(s) => (s + d).unwrap(),
                });
            }
        }
        if let Some(s) = sum {
            total.insert(var.as_tensor(), s);
        }
    }
    total
}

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
    let grads = sum_parts(vars, parts);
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
                let x = crate::testing::rand(&[3, 5 + k], k as u64, -1.0, 1.0);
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
                let r = crate::testing::rand(&[3, 5], (10 * step + p) as u64, -2.0, 2.0)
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
            let bits = crate::testing::f32_bits;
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
}

/// The candle path (what a variable on another device takes), run on CPU,
/// gives our in-place kernel's bits: norms, values and moments, in f32 and
/// f64, with the norm clipped and not, and with the paths alternating
/// between steps (moments handed from one form to the other).
#[test]
fn the_candle_path_equals_the_in_place_kernel_bit_for_bit() {
    for dt in [DType::F32, DType::F64] {
        let make = || {
            ["a", "b"]
                .iter()
                .enumerate()
                .map(|(k, n)| {
                    let x = crate::testing::rand(&[4, 3 + k], 7 + k as u64, -1.0, 1.0);
                    (
                        n.to_string(),
                        Var::from_tensor(&x.to_dtype(dt).unwrap()).unwrap(),
                    )
                })
                .collect::<Vec<_>>()
        };
        let grads = |vars: &[(String, Var)], step: u64| -> Vec<GradStore> {
            (0..2u64)
                .map(|p| {
                    let r = crate::testing::rand(&[4, 3], 100 + 10 * step + p, -2.0, 2.0)
                        .to_dtype(dt)
                        .unwrap();
                    let l = (vars[0].1.as_tensor() * &r).unwrap().sum_all().unwrap();
                    let q = vars[1].1.as_tensor().sqr().unwrap().sum_all().unwrap();
                    (l + q).unwrap().backward().unwrap()
                })
                .collect()
        };
        let (va, vb) = (make(), make());
        let (mut fast, mut slow) = (AdamW::new(va.clone(), 0.05), AdamW::new(vb.clone(), 0.05));
        // The second optimiser: candle's ops, except at step 2 (ours).
        for (step, clip) in [100.0, 0.5, 100.0, 0.5].into_iter().enumerate() {
            let lr = 0.02 * (step + 1) as f64;
            let got = fast.step_parts(&grads(&va, step as u64), lr, clip).unwrap();
            let path = if step == 2 {
                Kernels::FAST
            } else {
                Kernels::CANDLE
            };
            let parts = grads(&vb, step as u64);
            let want = with_kernels(path, || slow.step_parts(&parts, lr, clip)).unwrap();
            assert_eq!(got.to_bits(), want.to_bits(), "{dt:?}: norm at step {step}");
            let bits = |t: &Tensor| -> Vec<u64> {
                let v: Vec<f64> = t
                    .flatten_all()
                    .unwrap()
                    .to_dtype(DType::F64)
                    .unwrap()
                    .to_vec1()
                    .unwrap();
                v.iter().map(|x| x.to_bits()).collect()
            };
            for ((n, a), (_, b)) in va.iter().zip(&vb) {
                assert_eq!(
                    bits(a.as_tensor()),
                    bits(b.as_tensor()),
                    "{dt:?}: {n} at step {step}"
                );
            }
            let (sa, sb) = (fast.state(), slow.state());
            assert_eq!(sa.len(), 4);
            for (k, t) in &sa {
                assert_eq!(bits(t), bits(&sb[k]), "{dt:?}: {k} at step {step}");
            }
        }
    }
}
