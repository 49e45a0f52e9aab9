//! The layers of [`crate::nn`] against the kernels they are built from:
//! the fused convolution + batch norm against the separate ops, and the
//! folded evaluation layer. (Our max pool is tested against its candle
//! path in psg4d-kernels.)

use crate::nn::ConvBn;
use candle_core::{DType, Device, Module, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use psg4d_kernels::norm::BatchNorm2d;
use psg4d_kernels::testing::{check_gradient, max_diff, rand, vec};
use psg4d_kernels::{Conv2d, ConvParams};

/// One layer's variables, set to the same non-trivial values in a map.
fn layer_map(
    dt: DType,
    (cin, cout, k, stride): (usize, usize, usize, usize),
    relu: bool,
    seed: u64,
) -> (VarMap, ConvBn) {
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, dt, &dev);
    let cb = ConvBn::new(cin, cout, k, stride, relu, vb.pp("conv"), vb.pp("bn")).unwrap();
    {
        let d = vm.data().lock().unwrap();
        let set = |n: &str, t: Tensor| d[n].set(&t.to_dtype(dt).unwrap()).unwrap();
        set("conv.weight", rand(&[cout, cin, k, k], seed, -0.5, 0.5));
        set("bn.weight", rand(&[cout], seed + 1, -1.5, 1.5));
        set("bn.bias", rand(&[cout], seed + 2, -0.5, 0.5));
        set("bn.running_mean", rand(&[cout], seed + 3, -0.2, 0.2));
        set("bn.running_var", rand(&[cout], seed + 4, 0.5, 2.0));
    }
    (vm, cb)
}

/// The same layer from the separate ops: our convolution, our batch
/// norm, candle's add and ReLU.
fn separate(
    vm: &VarMap,
    x: &Tensor,
    skip: Option<&Tensor>,
    (cout, stride, k): (usize, usize, usize),
    relu: bool,
) -> Tensor {
    let dev = Device::Cpu;
    let vb = VarBuilder::from_varmap(vm, x.dtype(), &dev);
    let w = vm.data().lock().unwrap()["conv.weight"].as_tensor().clone();
    let p = ConvParams {
        stride,
        padding: k / 2,
        dilation: 1,
    };
    let bn = BatchNorm2d::new(cout, vb.pp("bn")).unwrap();
    let y = bn
        .forward_t(&Conv2d::new(w, None, p).forward(x).unwrap(), true)
        .unwrap();
    let y = match skip {
        Some(s) => (y + s).unwrap(),
        None => y,
    };
    if relu {
        y.relu().unwrap()
    } else {
        y
    }
}

const NAMES: [&str; 3] = ["conv.weight", "bn.weight", "bn.bias"];

/// Output, every gradient and the running statistics of the one op
/// against the separate ops, for a strided 3×3 layer with a residual
/// and a ReLU, and a 1×1 layer with neither, at odd sizes.
#[test]
fn equals_the_separate_ops_with_and_without_a_residual() {
    let dev = Device::Cpu;
    for (shape, residual, relu) in [
        ((3usize, 4usize, 3usize, 2usize), true, true),
        ((5, 3, 1, 1), false, false),
        ((2, 4, 3, 1), false, true),
    ] {
        let (cin, cout, k, stride) = shape;
        let (vm_a, fused) = layer_map(DType::F64, shape, relu, 11);
        let (vm_b, _) = layer_map(DType::F64, shape, relu, 11);
        let x = Var::from_tensor(&rand(&[2, cin, 7, 6], 21, -1.0, 1.0)).unwrap();
        let oh = (7 + 2 * (k / 2) - k) / stride + 1;
        let ow = (6 + 2 * (k / 2) - k) / stride + 1;
        let skip = Var::from_tensor(&rand(&[2, cout, oh, ow], 22, -1.0, 1.0)).unwrap();
        let r = rand(&[2, cout, oh, ow], 23, -1.0, 1.0);
        let ya = if residual {
            fused.forward_residual(x.as_tensor(), skip.as_tensor(), true)
        } else {
            fused.forward_t(x.as_tensor(), true)
        }
        .unwrap();
        let yb = separate(
            &vm_b,
            x.as_tensor(),
            residual.then_some(skip.as_tensor()),
            (cout, stride, k),
            relu,
        );
        assert_eq!(ya.dims(), yb.dims());
        let what = format!("{shape:?} residual {residual} relu {relu}");
        assert!(max_diff(&vec(&ya), &vec(&yb)) < 1e-12, "{what}: output");
        let ga = (&ya * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let gb = (&yb * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let d = |g: &candle_core::backprop::GradStore, t: &Tensor| vec(g.get(t).unwrap());
        assert!(max_diff(&d(&ga, &x), &d(&gb, &x)) < 1e-12, "{what}: input");
        if residual {
            assert!(
                max_diff(&d(&ga, &skip), &d(&gb, &skip)) < 1e-12,
                "{what}: residual"
            );
        }
        for n in NAMES {
            let (a, b) = (
                &vm_a.data().lock().unwrap()[n],
                &vm_b.data().lock().unwrap()[n],
            );
            let (a, b) = (d(&ga, a.as_tensor()), d(&gb, b.as_tensor()));
            assert!(max_diff(&a, &b) < 1e-12, "{what}: {n}");
            assert!(a.iter().any(|v| v.abs() > 1e-6), "{what}: {n} is zero");
        }
        for n in ["bn.running_mean", "bn.running_var"] {
            let a = vec(vm_a.data().lock().unwrap()[n].as_tensor());
            let b = vec(vm_b.data().lock().unwrap()[n].as_tensor());
            assert!(max_diff(&a, &b) < 1e-12, "{what}: {n}");
        }
    }
    let _ = dev;
}

/// In f32 the forward values are bit for bit those of the separate ops
/// (same arithmetic, same rounding points).
#[test]
fn f32_output_is_bit_identical_to_the_separate_ops() {
    let shape = (3, 8, 3, 2);
    let (_, fused) = layer_map(DType::F32, shape, true, 31);
    let (vm_b, _) = layer_map(DType::F32, shape, true, 31);
    let x = rand(&[4, 3, 15, 20], 32, -1.0, 1.0)
        .to_dtype(DType::F32)
        .unwrap();
    let skip = rand(&[4, 8, 8, 10], 33, -1.0, 1.0)
        .to_dtype(DType::F32)
        .unwrap();
    let a: Vec<f32> = fused
        .forward_residual(&x, &skip, true)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let b: Vec<f32> = separate(&vm_b, &x, Some(&skip), (8, 2, 3), true)
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    assert_eq!(a.len(), 4 * 8 * 8 * 10);
    assert_eq!(a, b);
    assert!(a.iter().filter(|&&v| v == 0.0).count() > a.len() / 4);
}

/// The input and γ gradients of `relu(bn(conv x) + skip)` against
/// central differences.
#[test]
fn gradients_match_finite_differences() {
    let dev = Device::Cpu;
    let shape = (2, 3, 3, 2);
    let (vm, fused) = layer_map(DType::F64, shape, true, 41);
    let x = Var::from_tensor(&rand(&[2, 2, 5, 4], 42, -1.0, 1.0)).unwrap();
    let skip = rand(&[2, 3, 3, 2], 43, -0.5, 0.5);
    let r = rand(&[2, 3, 3, 2], 44, -1.0, 1.0);
    let loss = |x: &Tensor| -> Tensor {
        (fused.forward_residual(x, &skip, true).unwrap() * &r)
            .unwrap()
            .sum_all()
            .unwrap()
    };
    let g = loss(x.as_tensor()).backward().unwrap();
    check_gradient(
        "input",
        &vec(x.as_tensor()),
        &vec(g.get(&x).unwrap()),
        (1e-6, 1e-6, 1),
        |v| {
            loss(&Tensor::from_vec(v, x.dims(), &dev).unwrap())
                .to_scalar()
                .unwrap()
        },
    );
    let gamma = vm.data().lock().unwrap()["bn.weight"].clone();
    let base = vec(gamma.as_tensor());
    check_gradient(
        "γ",
        &base,
        &vec(g.get(gamma.as_tensor()).unwrap()),
        (1e-6, 1e-6, 1),
        |v| {
            gamma.set(&Tensor::from_vec(v, 3, &dev).unwrap()).unwrap();
            let l = loss(x.as_tensor()).to_scalar().unwrap();
            gamma
                .set(&Tensor::from_vec(base.clone(), 3, &dev).unwrap())
                .unwrap();
            l
        },
    );
}

fn rand_in_wide(dims: &[usize], seed: u64) -> Tensor {
    psg4d_kernels::testing::rand(dims, seed, -1.0, 2.0)
}

/// The folded convolution + batch norm of evaluation mode equals the
/// two applied one after the other.
#[test]
fn folded_evaluation_equals_convolution_then_batch_norm() {
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F64, &dev);
    let cb = crate::nn::ConvBn::new(3, 4, 3, 2, false, vb.pp("conv"), vb.pp("bn")).unwrap();
    {
        let d = vm.data().lock().unwrap();
        d["conv.weight"]
            .set(&rand_in_wide(&[4, 3, 3, 3], 9))
            .unwrap();
        d["bn.running_mean"]
            .set(&Tensor::new(&[0.1f64, -0.2, 0.3, 0.0], &dev).unwrap())
            .unwrap();
        d["bn.running_var"]
            .set(&Tensor::new(&[0.5f64, 2.0, 1.0, 0.25], &dev).unwrap())
            .unwrap();
        d["bn.weight"]
            .set(&Tensor::new(&[1.5f64, -0.5, 1.0, 2.0], &dev).unwrap())
            .unwrap();
    }
    let x = rand_in_wide(&[2, 3, 7, 6], 10);
    let got = cb.forward_t(&x, false).unwrap();
    let conv = psg4d_kernels::Conv2d::new(
        vm.data().lock().unwrap()["conv.weight"].as_tensor().clone(),
        None,
        psg4d_kernels::ConvParams {
            stride: 2,
            padding: 1,
            dilation: 1,
        },
    );
    let bn = psg4d_kernels::norm::BatchNorm2d::new(4, vb.pp("bn")).unwrap();
    let want = bn.forward_t(&conv.forward(&x).unwrap(), false).unwrap();
    assert!(max_diff(&vec(&got), &vec(&want)) < 1e-12);
}
