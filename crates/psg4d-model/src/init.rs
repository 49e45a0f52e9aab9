//! Seeded initial values, layer by layer as the reference implementations
//! set them, so a from-scratch run starts where a PyTorch run of the same
//! architecture starts (candle's CPU generator cannot be seeded, and its
//! defaults differ from PyTorch's in places).
//!
//! The rule for each variable comes from its name (the state-dict names of
//! the reference code) and shape; [`rule`] is the table:
//!
//! | variables | initial values | reference |
//! |---|---|---|
//! | norm weights, biases, running statistics (1-D `weight` of a norm layer) | kept (1, 0, 0, 1) | PyTorch |
//! | `query_feat`, `query_embed`, `level_embed` | N(0, 1) | `nn.Embedding` / `normal_()` |
//! | conv and linear weights (default) | U(±1/√fan_in) | PyTorch's `kaiming_uniform_(a=√5)` |
//! | their biases (default) | U(±1/√fan_in of the weight) | PyTorch |
//! | the pixel decoder's `mask_features` | U(±√(3/fan_in)), bias 0 | Mask2Former's `c2_xavier_fill` |
//! | its `lateral`, `output`, `adapter_1`, `layer_1` convolutions | default | (the reference's `c2_xavier_fill` assumes the GroupNorm that follows them there and not here) |
//! | deformable-encoder input projections (`input_proj.N.0`) | Xavier uniform, bias 0 | `MSDeformAttnPixelDecoder` |
//! | transformer-decoder attention (`q/k/v/out_proj`) | Xavier uniform (q, k, v as slices of one `3D×D` in-projection), bias 0 | Mask2Former's `_reset_parameters` on `nn.MultiheadAttention` |
//! | transformer-decoder and deformable-encoder FFN weights | Xavier uniform (bias: default) | the same |
//! | relation-model attention (`q/k/v_proj`; `out_proj`) | Xavier uniform over `3D×D`, bias 0; out weight default, bias 0 | `nn.MultiheadAttention` |
//! | `sampling_offsets` | weight 0, bias: each head's direction, point `p` at distance `p + 1` | Deformable DETR |
//! | `attention_weights` | 0 | Deformable DETR |
//! | `value_proj`, `output_proj` of deformable attention | Xavier uniform, bias 0 | Deformable DETR |
//! | sparse convolutions of the point model (`unet.*`, `volume × cin × cout`) | U(±1/√(volume·cin)) | PyTorch's default for a 3-D convolution |
//!
//! The ResNet convolutions take PyTorch's default too (the layer-by-layer
//! reproduction in PyTorch that measured our learning curves used it; with
//! batch norm after every convolution the forward scale does not depend on
//! it). Weights imported with `--pretrained` replace these afterwards.

use candle_core::{Result, Tensor};

/// How one variable starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rule {
    /// Keep the value the layer was built with (norm layers, running stats).
    Keep,
    /// All zeros.
    Zero,
    /// Standard normal.
    Normal,
    /// Uniform in `±bound`.
    Uniform(f64),
    /// Deformable DETR's sampling-offset grid for `heads`, `levels`, `points`.
    OffsetGrid {
        heads: usize,
        levels: usize,
        points: usize,
    },
}

/// Fan in and fan out of a weight `out × in × k…`, as PyTorch computes them.
fn fans(dims: &[usize]) -> (usize, usize) {
    let receptive: usize = dims[2..].iter().product();
    (dims[1] * receptive, dims[0] * receptive)
}

fn pytorch_default(fan_in: usize) -> Rule {
    Rule::Uniform(1.0 / (fan_in.max(1) as f64).sqrt())
}

fn xavier(fan_in: usize, fan_out: usize) -> Rule {
    Rule::Uniform((6.0 / (fan_in + fan_out).max(1) as f64).sqrt())
}

/// The rule for variable `name` of shape `dims`; `weight_dims` gives the
/// shape of another variable of the same model (a bias needs its weight's).
pub fn rule(name: &str, dims: &[usize], weight_dims: &dyn Fn(&str) -> Option<Vec<usize>>) -> Rule {
    let (module, leaf) = name.rsplit_once('.').unwrap_or(("", name));
    let parent_leaf = module.rsplit('.').next().unwrap_or("");
    if leaf == "running_mean" || leaf == "running_var" {
        return Rule::Keep;
    }
    if ["query_feat", "query_embed", "level_embed"]
        .iter()
        .any(|e| parent_leaf == *e || leaf == *e)
    {
        return Rule::Normal;
    }
    // The layer's weight: norm layers have 1-D weights.
    let weight = if leaf == "weight" {
        Some(dims.to_vec())
    } else {
        weight_dims(&format!("{module}.weight"))
    };
    let Some(wd) = weight else {
        return pytorch_default(dims.iter().product());
    };
    if wd.len() < 2 {
        return Rule::Keep;
    }
    // Sparse convolutions (the point model's U-Net) are `volume × cin ×
    // cout`: PyTorch's default over `fan_in = volume · cin`.
    if name.starts_with("unet.") && wd.len() == 3 {
        let b = pytorch_default(wd[0] * wd[1]);
        return b;
    }
    let (fan_in, fan_out) = fans(&wd);
    // The rule of a layer's weight, or of its bias.
    let pick = |weight: Rule, bias: Rule| if leaf == "weight" { weight } else { bias };
    let default_bias = pytorch_default(fan_in);
    let in_pixel_decoder = name.starts_with("pixel_decoder.");
    let in_predictor = name.starts_with("predictor.");

    // Deformable attention (Deformable DETR's `_reset_parameters`).
    if parent_leaf == "sampling_offsets" {
        let attn_rows = weight_dims(&format!(
            "{}.attention_weights.weight",
            module.trim_end_matches(".sampling_offsets")
        ))
        .map(|a| a[0]);
        let grid = attn_rows.and_then(|a| offset_grid(a, wd[0]));
        return pick(Rule::Zero, grid.unwrap_or(Rule::Zero));
    }
    if parent_leaf == "attention_weights" {
        return Rule::Zero;
    }
    if in_pixel_decoder && (parent_leaf == "value_proj" || parent_leaf == "output_proj") {
        return pick(xavier(fan_in, fan_out), Rule::Zero);
    }
    // `c2_xavier_fill` is √3 × PyTorch's bound. The reference follows the
    // pixel decoder's lateral and output convolutions with GroupNorm, which
    // ours lack, so only `mask_features` (no norm in the reference either)
    // takes it; the others keep PyTorch's default (with c2_xavier_fill on
    // them the first mask logits averaged 2.9; without, 0.45).
    if module == "pixel_decoder.mask_features" {
        return pick(
            Rule::Uniform((3.0 / fan_in.max(1) as f64).sqrt()),
            Rule::Zero,
        );
    }
    if module.starts_with("pixel_decoder.input_proj.") {
        return pick(xavier(fan_in, fan_out), Rule::Zero);
    }
    // Mask2Former's FFNs (decoder and deformable encoder): Xavier weights.
    if (in_pixel_decoder || in_predictor) && module.contains(".ffn.") {
        return pick(xavier(fan_in, fan_out), default_bias);
    }
    // Attention: q, k, v are slices of one 3D×D in-projection; biases 0.
    if ["q_proj", "k_proj", "v_proj"].contains(&parent_leaf) {
        return pick(xavier(fan_in, 3 * fan_out), Rule::Zero);
    }
    if parent_leaf == "out_proj" {
        // Mask2Former resets it with Xavier; `nn.MultiheadAttention`
        // (the relation model) keeps Linear's default weight.
        let w = if in_predictor {
            xavier(fan_in, fan_out)
        } else {
            pytorch_default(fan_in)
        };
        return pick(w, Rule::Zero);
    }
    // PyTorch's defaults for conv and linear layers.
    pick(pytorch_default(fan_in), default_bias)
}

/// The offset grid of a sampling-offset layer with `rows` outputs whose
/// attention layer has `attn_rows = heads·levels·points`, for the 3 levels
/// and 4 points of Mask2Former's pixel decoder.
fn offset_grid(attn_rows: usize, rows: usize) -> Option<Rule> {
    let (levels, points) = (3, 4);
    (rows == 2 * attn_rows && attn_rows > 0 && attn_rows.is_multiple_of(levels * points)).then_some(
        Rule::OffsetGrid {
            heads: attn_rows / (levels * points),
            levels,
            points,
        },
    )
}

/// Values for `n` elements under `rule`.
fn draw(rule: Rule, n: usize, rng: &mut psg4d_core::Rng) -> Vec<f32> {
    match rule {
        Rule::Keep => unreachable!("kept variables are not drawn"),
        Rule::Zero => vec![0.0; n],
        Rule::Normal => (0..n).map(|_| rng.normal() as f32).collect(),
        Rule::Uniform(b) => (0..n).map(|_| rng.range(-b, b) as f32).collect(),
        Rule::OffsetGrid {
            heads,
            levels,
            points,
        } => {
            let mut v = Vec::with_capacity(n);
            for h in 0..heads {
                let theta = h as f64 * 2.0 * std::f64::consts::PI / heads as f64;
                let (c, s) = (theta.cos(), theta.sin());
                let m = c.abs().max(s.abs());
                for _ in 0..levels {
                    for p in 0..points {
                        v.push((c / m * (p + 1) as f64) as f32);
                        v.push((s / m * (p + 1) as f64) as f32);
                    }
                }
            }
            v
        }
    }
}

/// Sets every variable of `vm` by [`rule`] from a generator seeded with
/// `seed`; variables are visited in name order, so a seed gives the same
/// weights on every machine.
pub fn seeded_init(vm: &candle_nn::VarMap, seed: u64) -> Result<()> {
    let data = vm.data().lock().expect("var map lock");
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let shape_of = |n: &str| data.get(n).map(|v| v.as_tensor().dims().to_vec());
    let mut rng = psg4d_core::Rng::new(seed);
    for name in names {
        let var = &data[name];
        let t = var.as_tensor();
        let r = rule(name, t.dims(), &shape_of);
        if r == Rule::Keep {
            continue;
        }
        let values = draw(r, t.elem_count(), &mut rng);
        var.set(&Tensor::from_vec(values, t.dims(), t.device())?)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stage1::config::{PixelDecoderKind, SegConfig};
    use crate::stage1::model::SegModel;
    use candle_core::{DType, Device};
    use candle_nn::{VarBuilder, VarMap};

    fn shapes(vm: &VarMap) -> std::collections::HashMap<String, Vec<usize>> {
        vm.data()
            .lock()
            .unwrap()
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().dims().to_vec()))
            .collect()
    }

    #[test]
    fn the_rule_table_follows_the_reference_per_layer() {
        let mut cfg = SegConfig::cpu_small(5);
        cfg.input_size = [64, 96];
        cfg.pixel_decoder = PixelDecoderKind::MsDeformAttn;
        cfg.encoder_layers = 1;
        let vm = VarMap::new();
        SegModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
        let s = shapes(&vm);
        let get = |n: &str| s.get(n).cloned();
        let r = |n: &str| rule(n, &s[n], &get);
        // ResNet conv 3×3 over 16 channels: 1/√144.
        assert_eq!(
            r("backbone_rgb.layer1.0.conv1.weight"),
            Rule::Uniform(1.0 / 12.0)
        );
        assert_eq!(r("backbone_rgb.layer1.0.bn1.weight"), Rule::Keep);
        assert_eq!(r("backbone_rgb.layer1.0.bn1.bias"), Rule::Keep);
        assert_eq!(r("backbone_rgb.layer2.0.downsample.1.bias"), Rule::Keep);
        assert_eq!(
            r("backbone_rgb.layer2.0.downsample.1.running_var"),
            Rule::Keep
        );
        // c2_xavier_fill on mask_features (1×1 over 64 channels); the
        // pixel decoder's other convolutions have PyTorch's default.
        assert_eq!(
            r("pixel_decoder.mask_features.weight"),
            Rule::Uniform((3.0f64 / 64.0).sqrt())
        );
        assert_eq!(r("pixel_decoder.mask_features.bias"), Rule::Zero);
        assert_eq!(r("pixel_decoder.layer_1.weight"), Rule::Uniform(1.0 / 24.0));
        assert_eq!(r("pixel_decoder.layer_1.bias"), Rule::Uniform(1.0 / 24.0));
        assert_eq!(r("pixel_decoder.input_proj.0.1.weight"), Rule::Keep);
        assert_eq!(r("pixel_decoder.transformer.level_embed"), Rule::Normal);
        let so = "pixel_decoder.transformer.encoder.layers.0.self_attn.sampling_offsets";
        assert_eq!(r(&format!("{so}.weight")), Rule::Zero);
        assert_eq!(
            r(&format!("{so}.bias")),
            Rule::OffsetGrid {
                heads: cfg.heads,
                levels: 3,
                points: 4
            }
        );
        // Decoder attention: Xavier over the 3·64×64 in-projection.
        assert_eq!(
            r("predictor.layers.0.cross_attn.q_proj.weight"),
            Rule::Uniform((6.0f64 / 256.0).sqrt())
        );
        assert_eq!(r("predictor.layers.0.cross_attn.q_proj.bias"), Rule::Zero);
        assert_eq!(
            r("predictor.layers.0.self_attn.out_proj.weight"),
            Rule::Uniform((6.0f64 / 128.0).sqrt())
        );
        assert_eq!(r("predictor.query_feat.weight"), Rule::Normal);
        // Heads keep PyTorch's Linear defaults: bias by the weight's fan in.
        assert_eq!(r("predictor.class_embed.bias"), Rule::Uniform(1.0 / 8.0));
        assert_eq!(
            r("predictor.mask_embed.layers.2.weight"),
            Rule::Uniform(1.0 / 8.0)
        );
    }

    #[test]
    fn offset_grid_is_deformable_detrs() {
        let mut rng = psg4d_core::Rng::new(0);
        let v = draw(
            Rule::OffsetGrid {
                heads: 4,
                levels: 1,
                points: 2,
            },
            16,
            &mut rng,
        );
        let r = |x: f32| (x * 1e4).round() / 1e4;
        let v: Vec<f32> = v.into_iter().map(r).collect();
        // Heads at 0°, 90°, 180°, 270°; point p at distance p + 1.
        assert_eq!(
            v,
            vec![
                1.0, 0.0, 2.0, 0.0, 0.0, 1.0, 0.0, 2.0, -1.0, 0.0, -2.0, 0.0, -0.0, -1.0, -0.0,
                -2.0
            ]
        );
    }

    /// The reason for this module: with the old init (U(±√(6/fan_in))
    /// everywhere) the first mask logits of `cpu_small` reached 20–140 and
    /// clipping threw most of the early signal away; the reference init
    /// starts them near PyTorch's (about 0.3 in a PyTorch run).
    #[test]
    fn initial_mask_and_class_logits_are_at_pytorchs_scale() {
        let dev = Device::Cpu;
        let cfg = SegConfig::cpu_small(20);
        let [h, w] = cfg.input_size;
        let vm = VarMap::new();
        let m = SegModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
        seeded_init(&vm, 0).unwrap();
        let mut rng = psg4d_core::Rng::new(7);
        let rgb: Vec<f32> = (0..3 * h * w).map(|_| rng.normal() as f32).collect();
        let depth: Vec<f32> = (0..2 * h * w)
            .map(|i| if i < h * w { rng.f() as f32 } else { 1.0 })
            .collect();
        let rgb = Tensor::from_vec(rgb, (1, 3, h, w), &dev).unwrap();
        let depth = Tensor::from_vec(depth, (1, 2, h, w), &dev).unwrap();
        let out = m.forward_t(&rgb, &depth, true).unwrap();
        let max_abs = |t: &Tensor| {
            t.abs()
                .unwrap()
                .flatten_all()
                .unwrap()
                .max(0)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        };
        let (class, mask) = out.predictions.last().unwrap();
        let (cm, mm) = (max_abs(class), max_abs(mask));
        let mean_abs = |t: &Tensor| {
            t.abs()
                .unwrap()
                .mean_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        };
        // Measured: old init max 135, mean 25.5; this init max 2.2, mean 0.45.
        let mean = mean_abs(mask);
        assert!(mean < 1.0, "initial mask logits |mean| {mean}");
        assert!(mm < 5.0, "initial mask logits up to {mm}");
        assert!(cm < 5.0, "initial class logits up to {cm}");
        // And the mask logits are not all zero.
        assert!(mm > 0.01, "initial mask logits up to {mm}");
        // The same seed gives the same weights.
        let vm2 = VarMap::new();
        SegModel::new(&cfg, VarBuilder::from_varmap(&vm2, DType::F32, &dev)).unwrap();
        seeded_init(&vm2, 0).unwrap();
        let a = vm.data().lock().unwrap()["pixel_decoder.output.0.weight"]
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let b = vm2.data().lock().unwrap()["pixel_decoder.output.0.weight"]
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert_eq!(a, b);
    }
}
