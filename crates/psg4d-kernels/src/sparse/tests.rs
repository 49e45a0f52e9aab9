//! Sparse convolution against a dense 3-D convolution on a small occupied
//! grid (built from our 2-D convolution, one depth slice at a time), and
//! against finite differences.

use super::*;
use crate::conv::{conv2d, ConvParams};
use crate::testing::{check_gradient, max_diff, rand, random_sites, vec};
use candle_core::{DType, Device, Tensor, Var};
use std::sync::Arc;

fn flat(c: &Coord, dims: [usize; 3]) -> u32 {
    ((c[1] as usize * dims[1] + c[2] as usize) * dims[2] + c[3] as usize) as u32
}

/// Features `n × c` scattered into a dense `X × C × Y × Z` grid (zeros
/// elsewhere), differentiable in the features.
fn densify(f: &Tensor, sites: &[Coord], dims: [usize; 3]) -> Tensor {
    let c = f.dim(1).unwrap();
    let rows: Vec<u32> = sites.iter().map(|s| flat(s, dims)).collect();
    let idx = Tensor::new(rows.as_slice(), &Device::Cpu).unwrap();
    let zeros = Tensor::zeros(
        (dims.iter().product::<usize>(), c),
        DType::F64,
        &Device::Cpu,
    )
    .unwrap();
    zeros
        .index_add(&idx, f, 0)
        .unwrap()
        .reshape((dims[0], dims[1], dims[2], c))
        .unwrap()
        .permute((0, 3, 1, 2))
        .unwrap()
        .contiguous()
        .unwrap()
}

/// A dense 3-D cross-correlation of `x` (`X × C × Y × Z`) with the sparse
/// layout's weight `w` (`k³ × C × O`, x slowest): along x by slices, in y
/// and z by our 2-D convolution. Returns `X' × O × Y' × Z'`.
fn dense_conv3d(x: &Tensor, w: &Tensor, k: usize, p: ConvParams) -> Tensor {
    let (nx, c, _, _) = x.dims4().unwrap();
    let o = w.dim(2).unwrap();
    // (kx, ky, kz, C, O) → (kx, O, C, ky, kz).
    let wd = w
        .reshape((k, k, k, c, o))
        .unwrap()
        .permute((0, 4, 3, 1, 2))
        .unwrap()
        .contiguous()
        .unwrap();
    let span = p.dilation * (k - 1) + 1;
    let ox = (nx + 2 * p.padding - span) / p.stride + 1;
    let slices: Vec<Tensor> = (0..ox)
        .map(|xo| {
            let mut acc: Option<Tensor> = None;
            for kx in 0..k {
                let xi = (xo * p.stride + kx * p.dilation) as isize - p.padding as isize;
                if xi < 0 || xi >= nx as isize {
                    continue;
                }
                let y = conv2d(
                    &x.narrow(0, xi as usize, 1).unwrap(),
                    &wd.get(kx).unwrap(),
                    p,
                )
                .unwrap();
                acc = Some(match acc {
                    Some(a) => (a + y).unwrap(),
                    None => y,
                });
            }
            acc.expect("every output slice has an input slice")
        })
        .collect();
    Tensor::cat(&slices, 0).unwrap()
}

/// The dense output at `sites` (`n × O`) from `X' × O × Y' × Z'`.
fn at_sites(y: &Tensor, sites: &[Coord]) -> Tensor {
    let (nx, o, ny, nz) = y.dims4().unwrap();
    let rows: Vec<u32> = sites.iter().map(|s| flat(s, [nx, ny, nz])).collect();
    y.permute((0, 2, 3, 1))
        .unwrap()
        .reshape((nx * ny * nz, o))
        .unwrap()
        .index_select(&Tensor::new(rows.as_slice(), &Device::Cpu).unwrap(), 0)
        .unwrap()
}

struct Compared {
    out: f64,
    dfeat: f64,
    dweight: f64,
    scale: f64,
}

/// Sparse and dense outputs on the output sites, and the gradients of
/// `Σ out·g` with respect to the features and the weight, both ways.
fn compare(
    sites: &[Coord],
    out_sites: &[Coord],
    rules: &std::sync::Arc<Rulebook>,
    dims: [usize; 3],
    (c, o, k): (usize, usize, usize),
    p: ConvParams,
) -> Compared {
    let n = sites.len();
    let f = Var::from_tensor(&rand(&[n, c], 1, -1.0, 1.0)).unwrap();
    let w = Var::from_tensor(&rand(&[k * k * k, c, o], 2, -1.0, 1.0)).unwrap();
    let g = rand(&[out_sites.len(), o], 3, -1.0, 1.0);
    let ys = sparse_conv(f.as_tensor(), w.as_tensor(), rules).unwrap();
    let yd = at_sites(
        &dense_conv3d(&densify(f.as_tensor(), sites, dims), w.as_tensor(), k, p),
        out_sites,
    );
    let grads = |y: &Tensor| {
        let gs = (y * &g).unwrap().sum_all().unwrap().backward().unwrap();
        (vec(gs.get(&f).unwrap()), vec(gs.get(&w).unwrap()))
    };
    let (fs, ws) = grads(&ys);
    let (fd, wd) = grads(&yd);
    let (a, b) = (vec(&ys), vec(&yd));
    Compared {
        out: max_diff(&a, &b),
        dfeat: max_diff(&fs, &fd),
        dweight: max_diff(&ws, &wd),
        scale: b.iter().fold(0.0, |m: f64, v| m.max(v.abs())),
    }
}

#[test]
fn submanifold_convolution_equals_dense_convolution_on_active_sites() {
    // 720 cells, about 320 active: more than one block of 256 rows.
    for (dims, k, dilation, seed) in [
        ([10, 9, 8], 3, 1, 11),
        ([7, 8, 9], 3, 2, 12),
        ([6, 5, 7], 5, 1, 13),
    ] {
        let sites = random_sites(dims, 0.45, seed);
        let s = Sites::new(sites.clone()).unwrap();
        let rules = s.submanifold(k, dilation).unwrap().shared();
        let p = ConvParams {
            stride: 1,
            padding: (k / 2) * dilation,
            dilation,
        };
        let r = compare(&sites, &sites, &rules, dims, (3, 4, k), p);
        assert!(r.scale > 1.0, "a non-trivial output");
        assert!(
            r.out < 1e-12 && r.dfeat < 1e-12 && r.dweight < 1e-12,
            "{dims:?} k {k} dilation {dilation}: out {} dfeat {} dweight {}",
            r.out,
            r.dfeat,
            r.dweight
        );
    }
    assert!(random_sites([10, 9, 8], 0.45, 11).len() > 256);
}

#[test]
fn strided_convolution_equals_dense_stride_two_convolution() {
    // At 20 % occupancy blocks go offset by offset; at 70 % most blocks
    // build their whole column matrix (DENSE_BLOCK_SHARE).
    for p in [0.2, 0.7] {
        strided_case(p);
    }
}

fn strided_case(occupancy: f64) {
    let dims = [8, 6, 10];
    let sites = random_sites(dims, occupancy, 21);
    let s = Sites::new(sites.clone()).unwrap();
    let (coarse, rules) = s.downsample(2).unwrap();
    let rules = rules.shared();
    let p = ConvParams {
        stride: 2,
        padding: 0,
        dilation: 1,
    };
    let r = compare(&sites, coarse.coords(), &rules, dims, (3, 5, 2), p);
    assert!(r.scale > 1.0);
    assert!(
        r.out < 1e-12 && r.dfeat < 1e-12 && r.dweight < 1e-12,
        "out {} dfeat {} dweight {}",
        r.out,
        r.dfeat,
        r.dweight
    );
    // The dense output is zero wherever no active input lies under the
    // kernel, so the coarse sites are all there is.
    let f = rand(&[sites.len(), 3], 1, -1.0, 1.0);
    let w = rand(&[8, 3, 5], 2, -1.0, 1.0);
    let yd = dense_conv3d(&densify(&f, &sites, dims), &w, 2, p);
    let total: f64 = vec(&yd.abs().unwrap()).iter().sum();
    let on_sites: f64 = vec(&at_sites(&yd, coarse.coords()).abs().unwrap())
        .iter()
        .sum();
    assert!((total - on_sites).abs() < 1e-9, "{total} vs {on_sites}");
}

#[test]
fn inverse_convolution_is_the_adjoint_of_the_strided_one() {
    // ⟨down_W(x), y⟩ = ⟨x, up_Wᵀ(y)⟩ with Wᵀ per offset.
    let sites = random_sites([9, 7, 6], 0.3, 31);
    let s = Sites::new(sites).unwrap();
    let (coarse, down) = s.downsample(2).unwrap();
    let up = down.transposed().shared();
    let down = down.shared();
    let x = rand(&[s.len(), 4], 4, -1.0, 1.0);
    let y = rand(&[coarse.len(), 6], 5, -1.0, 1.0);
    let w = rand(&[8, 4, 6], 6, -1.0, 1.0);
    let wt = w.transpose(1, 2).unwrap().contiguous().unwrap();
    let lhs = (sparse_conv(&x, &w, &down).unwrap() * &y)
        .unwrap()
        .sum_all()
        .unwrap();
    let rhs = (&x * sparse_conv(&y, &wt, &up).unwrap())
        .unwrap()
        .sum_all()
        .unwrap();
    let (l, r) = (
        lhs.to_scalar::<f64>().unwrap(),
        rhs.to_scalar::<f64>().unwrap(),
    );
    assert!(l.abs() > 1.0 && (l - r).abs() < 1e-10, "{l} vs {r}");
    assert_eq!(sparse_conv(&y, &wt, &up).unwrap().dims(), &[s.len(), 4]);
}

#[test]
fn gradients_match_finite_differences() {
    let sites = random_sites([5, 4, 6], 0.5, 41);
    let s = Sites::new(sites).unwrap();
    let sub = s.submanifold(3, 1).unwrap().shared();
    let (_, down) = s.downsample(2).unwrap();
    let up = down.transposed().shared();
    let down = down.shared();
    for (name, rules, cin, cout) in [
        ("submanifold", &sub, 2, 3),
        ("strided", &down, 2, 3),
        ("inverse", &up, 3, 2),
    ] {
        let n = rules.n_in();
        let x0 = rand(&[n, cin], 7, -1.0, 1.0);
        let w0 = rand(&[rules.volume(), cin, cout], 8, -1.0, 1.0);
        let g = rand(&[rules.n_out(), cout], 9, -1.0, 1.0);
        let loss = |x: &Tensor, w: &Tensor| -> f64 {
            // A non-linear loss, so the gradient depends on the output.
            let y = sparse_conv(x, w, rules).unwrap();
            ((&y * &g).unwrap() + y.sqr().unwrap() * 0.1)
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f64>()
                .unwrap()
        };
        let (xv, wv) = (
            Var::from_tensor(&x0).unwrap(),
            Var::from_tensor(&w0).unwrap(),
        );
        let y = sparse_conv(xv.as_tensor(), wv.as_tensor(), rules).unwrap();
        let gs = ((&y * &g).unwrap() + y.sqr().unwrap() * 0.1)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let dims = |t: &Tensor| t.dims().to_vec();
        check_gradient(
            &format!("{name} features"),
            &vec(&x0),
            &vec(gs.get(&xv).unwrap()),
            (1e-6, 1e-6, 1),
            |v| loss(&Tensor::from_vec(v, dims(&x0), &Device::Cpu).unwrap(), &w0),
        );
        check_gradient(
            &format!("{name} weight"),
            &vec(&w0),
            &vec(gs.get(&wv).unwrap()),
            (1e-6, 1e-6, 1),
            |v| loss(&x0, &Tensor::from_vec(v, dims(&w0), &Device::Cpu).unwrap()),
        );
    }
}

#[test]
fn single_precision_agrees_with_double() {
    let sites = random_sites([8, 8, 8], 0.4, 51);
    let rules = Sites::new(sites)
        .unwrap()
        .submanifold(3, 1)
        .unwrap()
        .shared();
    let x = rand(&[rules.n_in(), 16], 1, -1.0, 1.0);
    let w = rand(&[27, 16, 8], 2, -0.2, 0.2);
    let y64 = vec(&sparse_conv(&x, &w, &rules).unwrap());
    let to32 = |t: &Tensor| t.to_dtype(DType::F32).unwrap();
    let y32 = vec(&sparse_conv(&to32(&x), &to32(&w), &rules)
        .unwrap()
        .to_dtype(DType::F64)
        .unwrap());
    assert!(max_diff(&y64, &y32) < 1e-5);
}

#[test]
fn shapes_that_do_not_fit_the_rule_book_are_errors() {
    let rules = Sites::new(random_sites([4, 4, 4], 0.5, 61))
        .unwrap()
        .submanifold(3, 1)
        .unwrap()
        .shared();
    let n = rules.n_in();
    let e = sparse_conv(
        &rand(&[n + 1, 2], 1, 0.0, 1.0),
        &rand(&[27, 2, 3], 2, 0.0, 1.0),
        &rules,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains(&format!("do not fit the rule book ({n} rows, 27 offsets)")),
        "{e}"
    );
    let e = sparse_conv(
        &rand(&[n, 2], 1, 0.0, 1.0),
        &rand(&[8, 2, 3], 2, 0.0, 1.0),
        &rules,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("do not fit"), "{e}");
    let e = sparse_conv(
        &rand(&[n, 2], 1, 0.0, 1.0),
        &rand(&[27, 2], 2, 0.0, 1.0),
        &rules,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("volume×Cin×Cout weight"), "{e}");
}

/// The single-precision kernels (AVX-512 where the CPU has it, for 16 and
/// 32 output channels, else the GEMM path) against the double-precision GEMM path, which the
/// tests above check against dense convolution: output and both gradients,
/// on sub-manifold, strided and inverse rules, input widths that are and
/// are not multiples of the register width; on a small scene (one block of
/// output rows) and a larger one (several blocks, so each block's cut of
/// the pair lists is used).
#[test]
fn narrow_single_precision_kernels_agree_with_double() {
    let mut seed = 70;
    for (dims, fill) in [([9, 8, 7], 0.45), ([18, 16, 14], 0.4)] {
        let sites = random_sites(dims, fill, 61);
        let s = Sites::new(sites).unwrap();
        let subm = s.submanifold(3, 1).unwrap().shared();
        let (_, down) = s.downsample(2).unwrap();
        if dims[0] > 9 {
            assert!(down.n_out() > 256, "{} coarse sites", down.n_out());
        }
        let down = down.shared();
        let up = down.transposed().shared();
        narrow_kernels_case(
            &[("subm", &subm), ("strided", &down), ("inverse", &up)],
            &mut seed,
        );
    }
}

fn narrow_kernels_case(rules: &[(&str, &Arc<Rulebook>)], seed: &mut u64) {
    let to32 = |t: &Tensor| t.to_dtype(DType::F32).unwrap();
    let to64 = |t: &Tensor| vec(&t.to_dtype(DType::F64).unwrap());
    for &(name, rules) in rules {
        for (cin, cout) in [
            (16, 16),
            (5, 32),
            (24, 32),
            (32, 48),
            (64, 16),
            (40, 16),
            (32, 32),
        ] {
            *seed += 3;
            let seed = *seed;
            let x = rand(&[rules.n_in(), cin], seed, -1.0, 1.0);
            let w = rand(&[rules.volume(), cin, cout], seed + 1, -0.3, 0.3);
            let dy = rand(&[rules.n_out(), cout], seed + 2, -1.0, 1.0);
            let y64 = vec(&sparse_conv(&x, &w, rules).unwrap());
            let y32 = to64(&sparse_conv(&to32(&x), &to32(&w), rules).unwrap());
            let (dx64, dw64) = sparse_conv_grads(&x, &w, &dy, rules).unwrap();
            let (dx32, dw32) = sparse_conv_grads(&to32(&x), &to32(&w), &to32(&dy), rules).unwrap();
            for (what, a, b) in [
                ("output", y64, y32),
                ("input gradient", vec(&dx64), to64(&dx32)),
                ("weight gradient", vec(&dw64), to64(&dw32)),
            ] {
                let scale = a.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                let d = max_diff(&a, &b);
                assert!(
                    d < 2e-6 * scale,
                    "{name} {cin}→{cout}: {what} differs by {d} (scale {scale})"
                );
            }
        }
    }
}

/// The candle path (any device) against our kernels, values and both
/// gradients, on sub-manifold, strided and inverse rules.
#[test]
fn the_candle_path_equals_the_kernels() {
    let s = Sites::new(random_sites([5, 6, 4], 0.5, 31)).unwrap();
    let sub = s.submanifold(3, 1).unwrap().shared();
    let (_, down) = s.downsample(2).unwrap();
    let down = down.shared();
    let up = down.transposed().shared();
    for (name, rules) in [("sub-manifold", &sub), ("strided", &down), ("inverse", &up)] {
        let (cin, cout) = (3, 4);
        let x = Var::from_tensor(&rand(&[rules.n_in(), cin], 1, -1.0, 1.0)).unwrap();
        let w = Var::from_tensor(&rand(&[rules.volume(), cin, cout], 2, -1.0, 1.0)).unwrap();
        let a = sparse_conv(x.as_tensor(), w.as_tensor(), rules).unwrap();
        let b = sparse_conv_candle(x.as_tensor(), w.as_tensor(), rules).unwrap();
        assert!(max_diff(&vec(&a), &vec(&b)) < 1e-12, "{name}: output");
        let r = rand(a.dims(), 3, -1.0, 1.0);
        let ga = (&a * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let gb = (&b * &r).unwrap().sum_all().unwrap().backward().unwrap();
        for (what, v) in [("features", &x), ("weight", &w)] {
            let d = max_diff(&vec(ga.get(v).unwrap()), &vec(gb.get(v).unwrap()));
            assert!(d < 1e-12, "{name}: d {what} differs by {d}");
        }
    }
}
