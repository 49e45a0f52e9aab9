//! Parity with PyTorch: fixtures made once by
//! `python3 tools/fixtures/make_model_fixtures.py` (torch from PyPI) hold
//! weights, inputs and outputs; the ResNet backbone (eval mode) and one
//! Mask2Former decoder layer must match them to 1e-4.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use psg4d_model::backbone::resnet::ResNet;
use psg4d_model::mask2former::transformer_decoder::TransformerDecoder;
use psg4d_model::stage1::config::SegConfig;
use std::collections::HashMap;

fn fixtures() -> HashMap<String, Tensor> {
    let p = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/parity.safetensors"
    );
    candle_core::safetensors::load(p, &Device::Cpu).unwrap()
}

fn set_all(vm: &VarMap, fx: &HashMap<String, Tensor>, from: &str, to: &str) -> usize {
    let data = vm.data().lock().unwrap();
    let mut n = 0;
    for (k, t) in fx {
        if let Some(rest) = k.strip_prefix(from) {
            let name = format!("{to}{rest}");
            let v = data
                .get(&name)
                .unwrap_or_else(|| panic!("no variable {name}"));
            assert_eq!(v.as_tensor().dims(), t.dims(), "{name}");
            v.set(t).unwrap();
            n += 1;
        }
    }
    n
}

/// The variables of `vm` as plain tensors: a model built from them runs
/// the inference kernels (folded batch norm, fused residual, one-op
/// attention), as a model loaded from a file does.
fn plain(vm: &VarMap) -> VarBuilder<'static> {
    let data = vm.data().lock().unwrap();
    let map = data
        .iter()
        .map(|(n, v)| (n.clone(), v.as_tensor().detach()))
        .collect();
    VarBuilder::from_tensors(map, DType::F32, &Device::Cpu)
}

fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
    assert_eq!(a.dims(), b.dims());
    (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

#[test]
fn resnet_backbone_matches_pytorch() {
    let fx = fixtures();
    let dev = Device::Cpu;
    let mut cfg = SegConfig::cpu_small(4);
    cfg.width = 0.25;
    let vm = VarMap::new();
    let net = ResNet::new(
        &cfg.resnet(),
        3,
        VarBuilder::from_varmap(&vm, DType::F32, &dev),
    )
    .unwrap();
    let n = set_all(&vm, &fx, "rgb.", "");
    assert_eq!(
        n,
        vm.all_vars().len(),
        "every backbone variable comes from the fixture"
    );
    let frozen = ResNet::new(&cfg.resnet(), 3, plain(&vm)).unwrap();
    for (what, net) in [("variables", &net), ("plain tensors", &frozen)] {
        let mut x = net.stem(&fx["input.rgb"], false).unwrap();
        assert!(
            max_diff(&x, &fx["out.stem"]) < 1e-4,
            "{what}: stem {}",
            max_diff(&x, &fx["out.stem"])
        );
        for s in 0..4 {
            x = net.stage(s, &x, false).unwrap();
            let d = max_diff(&x, &fx[&format!("out.stage{s}")]);
            println!("{what}, stage {s}: max diff {d:e}");
            assert!(d < 1e-4, "{what}: stage {s}: max |diff| {d}");
        }
    }
}

#[test]
fn one_decoder_layer_matches_pytorch() {
    let fx = fixtures();
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let dec = TransformerDecoder::new(
        32,
        4,
        48,
        1,
        6,
        3,
        VarBuilder::from_varmap(&vm, DType::F32, &dev),
    )
    .unwrap();
    let n = set_all(&vm, &fx, "dec.", "layers.0.");
    assert_eq!(n, 8 + 8 + 4 + 6);
    let mask = fx["in.mask"].unsqueeze(1).unwrap();
    let frozen = TransformerDecoder::new(32, 4, 48, 1, 6, 3, plain(&vm)).unwrap();
    for (what, dec) in [("variables", &dec), ("plain tensors", &frozen)] {
        let y = dec
            .layer_forward(
                0,
                &fx["in.q"],
                &fx["in.qpos"],
                &fx["in.src"],
                &fx["in.pos"],
                &mask,
            )
            .unwrap();
        let d = max_diff(&y, &fx["out.dec"]);
        println!("{what}, decoder layer: max diff {d:e}");
        assert!(d < 1e-4, "{what}: max |diff| {d}");
    }
}
