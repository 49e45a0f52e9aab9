use super::*;
use crate::testing::{check_gradient, max_diff, vec};
use candle_core::{Device, Tensor, Var};

fn rand(dims: &[usize], seed: u64) -> Tensor {
    crate::testing::rand(dims, seed, -1.0, 1.0)
}

/// `(input dims, kernel dims, params)`: odd sizes, strides 1 and 2,
/// padding 0, 1 and 3, 1×1, 3×3 and 7×7 kernels, batch 1 and 4, and
/// heights and widths of different parity.
fn cases() -> Vec<([usize; 4], [usize; 4], ConvParams)> {
    let p = |stride, padding| ConvParams {
        stride,
        padding,
        dilation: 1,
    };
    vec![
        ([1, 3, 7, 9], [4, 3, 3, 3], p(1, 1)),
        ([4, 2, 8, 5], [3, 2, 3, 3], p(2, 1)),
        ([2, 3, 15, 20], [5, 3, 3, 3], p(2, 1)),
        ([1, 2, 13, 11], [2, 2, 7, 7], p(2, 3)),
        ([4, 5, 6, 7], [3, 5, 1, 1], p(1, 0)),
        ([2, 4, 15, 20], [3, 4, 1, 1], p(2, 0)),
        ([1, 3, 9, 8], [2, 3, 3, 3], p(1, 0)),
        (
            [1, 2, 9, 10],
            [2, 2, 3, 3],
            ConvParams {
                stride: 1,
                padding: 2,
                dilation: 2,
            },
        ),
    ]
}

/// The fused inference op gives exactly (bit for bit, f32 and f64) the
/// values of convolution, bias add and ReLU as three steps.
#[test]
fn fused_bias_and_relu_equal_the_three_steps() {
    for (i, (xd, kd, p)) in cases().into_iter().enumerate() {
        let x = rand(&xd, 10 + i as u64);
        let k = rand(&kd, 20 + i as u64);
        let b = rand(&[kd[0]], 30 + i as u64);
        for dt in [candle_core::DType::F64, candle_core::DType::F32] {
            let (x, k, b) = (
                x.to_dtype(dt).unwrap(),
                k.to_dtype(dt).unwrap(),
                b.to_dtype(dt).unwrap(),
            );
            let y = conv2d(&x, &k, p).unwrap();
            let y = y
                .broadcast_add(&b.reshape((1, kd[0], 1, 1)).unwrap())
                .unwrap();
            let v = |t: &Tensor| vec(&t.to_dtype(candle_core::DType::F64).unwrap());
            for relu in [false, true] {
                let want = if relu { y.relu().unwrap() } else { y.clone() };
                let got = conv2d_eval(&x, &k, Some(&b), p, relu).unwrap();
                assert_eq!(got.dims(), want.dims(), "case {i}");
                assert_eq!(v(&got), v(&want), "case {i}, {dt:?}, relu {relu}");
            }
            let plain = conv2d_eval(&x, &k, None, p, false).unwrap();
            assert_eq!(v(&plain), v(&conv2d(&x, &k, p).unwrap()), "case {i}");
            // A residual block's end: conv + bias, + skip, ReLU.
            let skip = rand(y.dims(), 40 + i as u64).to_dtype(dt).unwrap();
            let want = (&y + &skip).unwrap().relu().unwrap();
            let got = conv2d_eval_residual(&x, &k, Some(&b), Some(&skip), p, true).unwrap();
            assert_eq!(v(&got), v(&want), "case {i}, {dt:?}, residual");
        }
    }
}

#[test]
fn a_residual_of_the_wrong_shape_is_an_error() {
    let (x, k) = (rand(&[1, 3, 8, 8], 1), rand(&[4, 3, 3, 3], 2));
    let p = ConvParams {
        padding: 1,
        ..Default::default()
    };
    let skip = rand(&[1, 4, 8, 7], 3);
    let e = conv2d_eval_residual(&x, &k, None, Some(&skip), p, true).unwrap_err();
    assert!(
            e.to_string().contains(
                "psg4d-conv2d-eval-residual: residual [1, 4, 8, 7], expected the output's shape [1, 4, 8, 8]"
            ),
            "{e}"
        );
}

/// The op with a bias gives exactly the values of convolution then
/// bias add, and the same three gradients (the bias's summed in
/// another order: within 1e-12 in f64, 1e-4 relative in f32).
#[test]
fn conv_with_bias_equals_the_two_steps_forward_and_backward() {
    for (i, (xd, kd, p)) in cases().into_iter().enumerate() {
        for dt in [candle_core::DType::F64, candle_core::DType::F32] {
            let var =
                |d: &[usize], seed| Var::from_tensor(&rand(d, seed).to_dtype(dt).unwrap()).unwrap();
            let (x, k, b) = (
                var(&xd, 40 + i as u64),
                var(&kd, 50 + i as u64),
                var(&[kd[0]], 60),
            );
            let two = conv2d(x.as_tensor(), k.as_tensor(), p)
                .unwrap()
                .broadcast_add(&b.as_tensor().reshape((1, kd[0], 1, 1)).unwrap())
                .unwrap();
            let one = conv2d_bias(x.as_tensor(), k.as_tensor(), b.as_tensor(), p).unwrap();
            let v = |t: &Tensor| vec(&t.to_dtype(candle_core::DType::F64).unwrap());
            assert_eq!(v(&one), v(&two), "case {i}, {dt:?}");
            let r = rand(one.dims(), 70 + i as u64).to_dtype(dt).unwrap();
            let g1 = (one * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let g2 = (two * &r).unwrap().sum_all().unwrap().backward().unwrap();
            for (which, w) in [("input", &x), ("kernel", &k)] {
                let (a, c) = (v(g1.get(w).unwrap()), v(g2.get(w).unwrap()));
                assert_eq!(a, c, "case {i}, {dt:?}, {which} gradient");
            }
            let (a, c) = (v(g1.get(&b).unwrap()), v(g2.get(&b).unwrap()));
            let scale = c.iter().fold(1.0f64, |m, x| m.max(x.abs()));
            let tol = if dt == candle_core::DType::F64 {
                1e-12
            } else {
                1e-4
            };
            let d = max_diff(&a, &c);
            assert!(
                d <= tol * scale,
                "case {i}, {dt:?}: bias gradient off by {d}"
            );
        }
    }
}

/// An input without a variable behind it (an image) gets no gradient,
/// and the kernel's and bias's are the same as when it has one.
#[test]
fn no_input_gradient_for_an_input_image() {
    let (xd, kd, p) = cases()[3];
    let x = rand(&xd, 80);
    let k = Var::from_tensor(&rand(&kd, 81)).unwrap();
    let b = Var::from_tensor(&rand(&[kd[0]], 82)).unwrap();
    let r = rand(conv2d(&x, k.as_tensor(), p).unwrap().dims(), 83);
    let run = |x: &Tensor| {
        let y = conv2d_bias(x, k.as_tensor(), b.as_tensor(), p).unwrap();
        (y * &r).unwrap().sum_all().unwrap().backward().unwrap()
    };
    let plain = run(&x);
    assert!(plain.get(&x).is_none());
    let xv = Var::from_tensor(&x).unwrap();
    let tracked = run(xv.as_tensor());
    assert_eq!(tracked.get(&xv).unwrap().dims(), &xd);
    for w in [k.as_tensor(), b.as_tensor()] {
        assert_eq!(vec(plain.get(w).unwrap()), vec(tracked.get(w).unwrap()));
    }
}

#[test]
fn forward_matches_candles_convolution() {
    for (i, (xd, kd, p)) in cases().into_iter().enumerate() {
        let (x, k) = (rand(&xd, i as u64), rand(&kd, 100 + i as u64));
        let ours = conv2d(&x, &k, p).unwrap();
        let theirs = x.conv2d(&k, p.padding, p.stride, p.dilation, 1).unwrap();
        assert_eq!(ours.dims(), theirs.dims(), "case {i}");
        let d = max_diff(&vec(&ours), &vec(&theirs));
        assert!(d < 1e-12, "case {i}: max difference {d}");
        // f32 as well.
        let (xf, kf) = (
            x.to_dtype(candle_core::DType::F32).unwrap(),
            k.to_dtype(candle_core::DType::F32).unwrap(),
        );
        let of: Vec<f32> = conv2d(&xf, &kf, p)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let d = of
            .iter()
            .zip(vec(&theirs))
            .map(|(a, b)| (*a as f64 - b).abs())
            .fold(0.0, f64::max);
        assert!(d < 1e-5, "case {i} f32: max difference {d}");
    }
}

/// One image large enough to be split into tiles over the threads
/// (inference's case): the same values as candle's convolution, and
/// the fused epilogue the same bits as the steps.
#[test]
fn a_single_large_image_split_over_threads_is_exact() {
    let p = ConvParams {
        stride: 1,
        padding: 1,
        dilation: 1,
    };
    let (x, k, b) = (
        rand(&[1, 3, 96, 70], 7),
        rand(&[8, 3, 3, 3], 8),
        rand(&[8], 9),
    );
    let g = Geom::new(x.dims(), k.dims(), p).unwrap();
    assert!(g.macs() >= PAR_MIN_MACS && g.tiles() > 8, "{}", g.tiles());
    let ours = conv2d(&x, &k, p).unwrap();
    let theirs = x.conv2d(&k, 1, 1, 1, 1).unwrap();
    assert!(max_diff(&vec(&ours), &vec(&theirs)) < 1e-12);
    let want = ours
        .broadcast_add(&b.reshape((1, 8, 1, 1)).unwrap())
        .unwrap()
        .relu()
        .unwrap();
    let got = conv2d_eval(&x, &k, Some(&b), p, true).unwrap();
    assert_eq!(vec(&got), vec(&want));
}

/// The tiles depend on the shape alone: the output and both gradients
/// have the same bits on one thread as on three, in f32.
#[test]
fn results_do_not_depend_on_the_number_of_threads() {
    let p = ConvParams {
        stride: 2,
        padding: 3,
        dilation: 1,
    };
    let f32s = |dims: &[usize], seed| rand(dims, seed).to_dtype(candle_core::DType::F32).unwrap();
    let (x, k) = (
        Var::from_tensor(&f32s(&[2, 3, 61, 47], 11)).unwrap(),
        Var::from_tensor(&f32s(&[6, 3, 7, 7], 12)).unwrap(),
    );
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let y = conv2d(x.as_tensor(), k.as_tensor(), p).unwrap();
            let r = f32s(y.dims(), 13);
            let g = (&y * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let bits = crate::testing::f32_bits;
            [bits(&y), bits(g.get(&x).unwrap()), bits(g.get(&k).unwrap())]
        })
    };
    let g = Geom::new(&[2, 3, 61, 47], &[6, 3, 7, 7], p).unwrap();
    assert!(g.tiles() > 4);
    assert_eq!(run(1), run(3));
}

/// Central differences of `Σ conv(x, k) ⊙ r` against both gradients.
#[test]
fn gradients_match_finite_differences() {
    for (i, (xd, kd, p)) in cases().into_iter().enumerate() {
        let x = Var::from_tensor(&rand(&xd, i as u64)).unwrap();
        let k = Var::from_tensor(&rand(&kd, 100 + i as u64)).unwrap();
        let y = conv2d(x.as_tensor(), k.as_tensor(), p).unwrap();
        let r = rand(y.dims(), 200 + i as u64);
        let loss = |x: &Tensor, k: &Tensor| -> f64 {
            (conv2d(x, k, p).unwrap() * &r)
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar()
                .unwrap()
        };
        let grads = (y * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let (gx, gk) = (vec(grads.get(&x).unwrap()), vec(grads.get(&k).unwrap()));
        assert_eq!(
            grads.get(&x).unwrap().dims(),
            &xd,
            "case {i}: input gradient shape"
        );
        for (which, var, g) in [("input", &x, &gx), ("kernel", &k, &gk)] {
            let base = vec(var.as_tensor());
            // Every element for small tensors, a stride through big ones.
            let step = (base.len() / 40).max(1);
            check_gradient(
                &format!("case {i} {which}"),
                &base,
                g,
                (1e-5, 1e-7, step),
                |v| {
                    let t = Tensor::from_vec(v, var.dims(), &Device::Cpu).unwrap();
                    if which == "input" {
                        loss(&t, k.as_tensor())
                    } else {
                        loss(x.as_tensor(), &t)
                    }
                },
            );
        }
    }
}

/// Where candle's backward is right (same parity of height and width),
/// both give the same gradients; at 15×20 with stride 2 candle's fails
/// and ours does not.
#[test]
fn gradients_match_candles_where_candles_are_right_and_fix_the_parity_bug() {
    let p = ConvParams {
        stride: 2,
        padding: 1,
        dilation: 1,
    };
    let grads_of = |xd: [usize; 4], ours: bool| {
        let x = Var::from_tensor(&rand(&xd, 1)).unwrap();
        let k = Var::from_tensor(&rand(&[3, xd[1], 3, 3], 2)).unwrap();
        let y = if ours {
            conv2d(x.as_tensor(), k.as_tensor(), p)
        } else {
            x.as_tensor().conv2d(k.as_tensor(), 1, 2, 1, 1)
        }?;
        let r = rand(y.dims(), 3);
        let g = (y * &r)?.sum_all()?.backward()?;
        Ok::<_, candle_core::Error>((vec(g.get(&x).unwrap()), vec(g.get(&k).unwrap())))
    };
    let (ax, ak) = grads_of([2, 4, 16, 20], true).unwrap();
    let (bx, bk) = grads_of([2, 4, 16, 20], false).unwrap();
    assert!(max_diff(&ax, &bx) < 1e-12);
    assert!(max_diff(&ak, &bk) < 1e-12);
    let err = grads_of([2, 4, 15, 20], false).unwrap_err().to_string();
    assert!(err.contains("shape mismatch"), "{err}");
    let (gx, _) = grads_of([2, 4, 15, 20], true).unwrap();
    assert_eq!(gx.len(), 2 * 4 * 15 * 20);
}

#[test]
fn bad_shapes_are_errors_not_panics() {
    let x = rand(&[1, 3, 4, 4], 0);
    let e = conv2d(&x, &rand(&[2, 2, 3, 3], 1), ConvParams::default()).unwrap_err();
    assert!(
        e.to_string()
            .contains("conv2d: input has 3 channels, kernel expects 2"),
        "{e}"
    );
    let e = conv2d(&x, &rand(&[2, 3, 7, 7], 1), ConvParams::default()).unwrap_err();
    assert!(e.to_string().contains("smaller than the kernel"), "{e}");
}
