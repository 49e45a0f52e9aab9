//! PSG4DFormer stage 1 for RGB-D: an RGB ResNet and a depth ResNet fused by
//! an SA-Gate after every stage, a pixel decoder over the fused maps and a
//! Mask2Former transformer decoder. The `/d` variant (no depth) keeps only
//! the RGB branch.

use crate::backbone::resnet::ResNet;
use crate::mask2former::pixel_decoder::{FpnDecoder, MsDeformDecoder};
use crate::mask2former::transformer_decoder::{Prediction, TransformerDecoder};
use crate::sa_gate::SaGate;
use crate::stage1::config::{PixelDecoderKind, SegConfig};
use candle_core::{bail, Result, Tensor};
use candle_nn::VarBuilder;

/// Either pixel decoder.
#[derive(Debug, Clone)]
enum PixelDecoder {
    Fpn(FpnDecoder),
    MsDeform(MsDeformDecoder),
}

impl PixelDecoder {
    fn forward(&self, feats: &[Tensor; 4]) -> Result<(Vec<Tensor>, Tensor)> {
        match self {
            PixelDecoder::Fpn(p) => p.forward(feats),
            PixelDecoder::MsDeform(p) => p.forward(feats),
        }
    }
}

/// The network.
#[derive(Debug, Clone)]
pub struct SegModel {
    pub cfg: SegConfig,
    rgb: ResNet,
    depth: Option<(ResNet, Vec<SaGate>)>,
    pixel: PixelDecoder,
    decoder: TransformerDecoder,
    /// Where its variables live (every input it makes goes there).
    device: candle_core::Device,
}

/// Every layer's `(class logits, mask logits at 1/4)` and the final query
/// embeddings `B×Q×D`.
pub struct SegOutput {
    pub predictions: Vec<Prediction>,
    pub queries: Tensor,
}

impl SegModel {
    /// The device of its variables.
    pub fn device(&self) -> &candle_core::Device {
        &self.device
    }

    pub fn new(cfg: &SegConfig, vb: VarBuilder) -> Result<Self> {
        if cfg.input_size.contains(&0) {
            bail!(
                "input_size: expected a positive height and width, got {:?}",
                cfg.input_size
            );
        }
        let rgb = ResNet::new(&cfg.resnet(), 3, vb.pp("backbone_rgb"))?;
        let depth = if cfg.use_depth {
            let d = ResNet::new(&cfg.resnet(), 2, vb.pp("backbone_depth"))?;
            let gates = (0..4)
                .map(|s| SaGate::new(cfg.stage_channels(s), vb.pp(format!("sa_gate.{s}"))))
                .collect::<Result<_>>()?;
            Some((d, gates))
        } else {
            None
        };
        let ch = [0, 1, 2, 3].map(|s| cfg.stage_channels(s));
        Ok(SegModel {
            device: vb.device().clone(),
            cfg: cfg.clone(),
            rgb,
            depth,
            pixel: match cfg.pixel_decoder {
                PixelDecoderKind::Fpn => {
                    PixelDecoder::Fpn(FpnDecoder::new(ch, cfg.hidden_dim, vb.pp("pixel_decoder"))?)
                }
                PixelDecoderKind::MsDeformAttn => PixelDecoder::MsDeform(MsDeformDecoder::new(
                    ch,
                    cfg.hidden_dim,
                    cfg.heads,
                    cfg.ffn_dim,
                    cfg.encoder_layers,
                    vb.pp("pixel_decoder"),
                )?),
            },
            decoder: TransformerDecoder::new(
                cfg.hidden_dim,
                cfg.heads,
                cfg.ffn_dim,
                cfg.decoder_layers,
                cfg.num_queries,
                cfg.num_classes,
                vb.pp("predictor"),
            )?,
        })
    }

    /// [`SegModel::forward_t`] in inference mode, timing its three parts:
    /// backbones with fusion, pixel decoder, transformer decoder.
    pub fn forward_profiled(
        &self,
        rgb: &Tensor,
        depth: &Tensor,
    ) -> Result<(SegOutput, [std::time::Duration; 3])> {
        self.forward_timed(rgb, depth, false)
    }

    /// The fused feature maps at 1/4, 1/8, 1/16, 1/32.
    fn backbone(&self, rgb: &Tensor, depth: &Tensor, train: bool) -> Result<[Tensor; 4]> {
        let mut feats = Vec::with_capacity(4);
        match &self.depth {
            Some((dnet, gates)) => {
                // The two branches are independent between the gates: run
                // them on two threads (much of each is single-threaded).
                // Not while batch-norm updates are being deferred to this
                // thread (a batch split into parts), which must see them all.
                let both = |a: &(dyn Fn() -> Result<Tensor> + Sync),
                            b: &(dyn Fn() -> Result<Tensor> + Sync)|
                 -> Result<(Tensor, Tensor)> {
                    if rayon::current_num_threads() > 1 && !crate::kernels::norm::deferring() {
                        let (x, y) = rayon::join(a, b);
                        Ok((x?, y?))
                    } else {
                        Ok((a()?, b()?))
                    }
                };
                let (mut r, mut d) =
                    both(&|| self.rgb.stem(rgb, train), &|| dnet.stem(depth, train))?;
                for (s, gate) in gates.iter().enumerate() {
                    (r, d) = both(&|| self.rgb.stage(s, &r, train), &|| {
                        dnet.stage(s, &d, train)
                    })?;
                    let (rn, dn, fused) = gate.forward(&r, &d)?;
                    r = rn;
                    d = dn;
                    feats.push(fused);
                }
            }
            None => {
                let mut r = self.rgb.stem(rgb, train)?;
                for s in 0..4 {
                    r = self.rgb.stage(s, &r, train)?;
                    feats.push(r.clone());
                }
            }
        }
        Ok(feats.try_into().expect("four stages"))
    }

    /// `rgb`: `B×3×H×W` (ImageNet-normalised); `depth`: `B×2×H×W` (depth /
    /// max_depth, and 1 where depth is valid), ignored by the `/d` variant.
    /// Any `H×W`: the frames are padded with zeros to multiples of 32, the
    /// padding is kept out of the decoder's attention, and the mask logits
    /// come back cropped to `⌈H/4⌉×⌈W/4⌉`.
    pub fn forward_t(&self, rgb: &Tensor, depth: &Tensor, train: bool) -> Result<SegOutput> {
        Ok(self.forward_timed(rgb, depth, train)?.0)
    }

    fn forward_timed(
        &self,
        rgb: &Tensor,
        depth: &Tensor,
        train: bool,
    ) -> Result<(SegOutput, [std::time::Duration; 3])> {
        let t0 = std::time::Instant::now();
        let (_, _, h, w) = rgb.dims4()?;
        let (ph, pw) = (h.next_multiple_of(32), w.next_multiple_of(32));
        let pad = |x: &Tensor| -> Result<Tensor> {
            if (ph, pw) == (h, w) {
                return Ok(x.clone());
            }
            x.pad_with_zeros(2, 0, ph - h)?.pad_with_zeros(3, 0, pw - w)
        };
        let feats = self.backbone(&pad(rgb)?, &pad(depth)?, train)?;
        let t1 = std::time::Instant::now();
        let (scales, mask_feat) = self.pixel.forward(&feats)?;
        let t2 = std::time::Instant::now();
        let (predictions, queries) = self.decoder.forward(&scales, &mask_feat, [h, w])?;
        let (mh, mw) = (h.div_ceil(4), w.div_ceil(4));
        let predictions = if (mh, mw) == (ph / 4, pw / 4) {
            predictions
        } else {
            predictions
                .into_iter()
                .map(|(c, m)| Ok((c, m.narrow(2, 0, mh)?.narrow(3, 0, mw)?)))
                .collect::<Result<_>>()?
        };
        let t3 = std::time::Instant::now();
        Ok((
            SegOutput {
                predictions,
                queries,
            },
            [t1 - t0, t2 - t1, t3 - t2],
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mask2former::criterion::{batch_loss, LossWeights, Target};
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    /// A model whose weights are plain tensors (as `psg4d segment` and
    /// `psg4d infer` load one) runs the inference kernels: folded batch
    /// norm with the residual and ReLU in the convolution's pass, the
    /// SA-Gate's two passes, one-op attention. Its outputs equal those of
    /// the same weights as variables (the differentiable ops) within
    /// 1e-4, on a frame that needs padding, at batch 2.
    #[test]
    fn the_inference_kernels_change_no_output_beyond_1e_4() {
        let dev = Device::Cpu;
        let mut cfg = SegConfig::cpu_small(7);
        cfg.input_size = [72, 100];
        let vm = VarMap::new();
        let trainable =
            SegModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
        crate::init::seeded_init(&vm, 11).unwrap();
        let frozen = SegModel::new(&cfg, crate::kernels::testing::plain(&vm, DType::F32)).unwrap();
        let rgb = Tensor::randn(0f32, 1.0, (2, 3, 72, 100), &dev).unwrap();
        let depth = Tensor::rand(0f32, 1.0, (2, 2, 72, 100), &dev).unwrap();
        let a = trainable.forward_t(&rgb, &depth, false).unwrap();
        let b = frozen.forward_t(&rgb, &depth, false).unwrap();
        let diff = crate::kernels::testing::tensor_diff;
        assert_eq!(a.predictions.len(), b.predictions.len());
        for (i, ((ca, ma), (cb, mb))) in a.predictions.iter().zip(&b.predictions).enumerate() {
            println!(
                "layer {i}: classes {:e}, masks {:e}",
                diff(ca, cb),
                diff(ma, mb)
            );
            assert!(diff(ca, cb) <= 1e-4, "layer {i} classes: {}", diff(ca, cb));
            assert!(diff(ma, mb) <= 1e-4, "layer {i} masks: {}", diff(ma, mb));
        }
        assert!(
            diff(&a.queries, &b.queries) <= 1e-4,
            "queries: {}",
            diff(&a.queries, &b.queries)
        );
        // The check has teeth: the logits are not all zero.
        let scale: f32 = a.predictions[3]
            .1
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar()
            .unwrap();
        assert!(scale > 0.1, "{scale}");
    }

    #[test]
    fn the_deformable_pixel_decoder_runs_and_trains_its_offsets() {
        let dev = Device::Cpu;
        let mut cfg = SegConfig::cpu_small(5);
        cfg.input_size = [64, 96];
        cfg.pixel_decoder = PixelDecoderKind::MsDeformAttn;
        cfg.encoder_layers = 2;
        let vm = VarMap::new();
        let m = SegModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
        crate::init::seeded_init(&vm, 3).unwrap();
        let rgb = Tensor::randn(0f32, 1.0, (1, 3, 64, 96), &dev).unwrap();
        let depth = Tensor::rand(0f32, 1.0, (1, 2, 64, 96), &dev).unwrap();
        let out = m.forward_t(&rgb, &depth, true).unwrap();
        let (c, k) = out.predictions.last().unwrap();
        assert_eq!(c.dims(), &[1, 24, 6]);
        assert_eq!(k.dims(), &[1, 24, 16, 24]);
        let t = Target {
            labels: vec![1],
            masks: Tensor::ones((1, 16, 24), DType::F32, &dev).unwrap(),
        };
        let loss = batch_loss(&out.predictions, &[t], &LossWeights::default(), 1).unwrap();
        let grads = loss.backward().unwrap();
        let data = vm.data().lock().unwrap();
        // Not the level embedding: with Deformable DETR's zero init of the
        // offset and attention projections, the query (where level
        // positions enter) reaches the loss only after the first update.
        for name in [
            "pixel_decoder.transformer.encoder.layers.0.self_attn.sampling_offsets.weight",
            "pixel_decoder.transformer.encoder.layers.1.self_attn.attention_weights.weight",
            "pixel_decoder.input_proj.2.1.weight",
        ] {
            let g = grads
                .get(&data[name])
                .unwrap_or_else(|| panic!("no gradient for {name}"));
            let n = g
                .sqr()
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(n > 0.0, "{name}: zero gradient");
        }
    }

    /// The RGB and depth branches run on two threads when there are two;
    /// the outputs, gradients and running statistics are those of running
    /// them one after the other on the same two-thread pool (which is what
    /// happens while batch-norm updates are deferred).
    #[test]
    fn branches_on_two_threads_give_the_one_after_the_other_result() {
        let dev = Device::Cpu;
        let mut cfg = SegConfig::cpu_small(5);
        cfg.input_size = [64, 96];
        let rgb = Tensor::randn(0f32, 1.0, (2, 3, 64, 96), &dev).unwrap();
        let depth = Tensor::rand(0f32, 1.0, (2, 2, 64, 96), &dev).unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let run = |sequential: bool| {
            pool.install(|| {
                let vm = VarMap::new();
                let m =
                    SegModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
                crate::init::seeded_init(&vm, 3).unwrap();
                let step = || {
                    let out = m.forward_t(&rgb, &depth, true).unwrap();
                    let (c, k) = out.predictions.last().unwrap().clone();
                    let loss =
                        (c.sum_all().unwrap() + k.sqr().unwrap().mean_all().unwrap()).unwrap();
                    (c, k, loss.backward().unwrap())
                };
                let (c, k, grads) = if sequential {
                    let (r, updates) = crate::kernels::norm::deferring_running_stats(step);
                    crate::kernels::norm::apply_merged(&[updates]).unwrap();
                    r
                } else {
                    step()
                };
                let data = vm.data().lock().unwrap();
                let mut names: Vec<&String> = data.keys().collect();
                names.sort();
                let v = |t: &Tensor| -> Vec<f32> { t.flatten_all().unwrap().to_vec1().unwrap() };
                let mut all = vec![v(&c), v(&k)];
                for n in names {
                    all.push(v(data[n].as_tensor()));
                    if let Some(g) = grads.get(&data[n]) {
                        all.push(v(g));
                    }
                }
                let eval = m.forward_t(&rgb, &depth, false).unwrap();
                all.push(v(&eval.predictions.last().unwrap().1));
                all
            })
        };
        let (apart, together) = (run(true), run(false));
        assert_eq!(apart.len(), together.len());
        assert!(
            apart == together,
            "running the branches at once changed a value"
        );
    }

    /// Frames of any size: padded inside, mask logits cropped to ⌈H/4⌉×⌈W/4⌉,
    /// and a training step's gradient reaches the stem (the 240×320 case
    /// once crashed in candle's convolution backward).
    #[test]
    fn any_frame_size_runs_trains_and_crops_to_a_quarter() {
        let dev = Device::Cpu;
        for [h, w] in [[60, 76], [50, 33]] {
            let mut cfg = SegConfig::cpu_small(5);
            cfg.input_size = [h, w];
            let vm = VarMap::new();
            let m = SegModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
            crate::init::seeded_init(&vm, 1).unwrap();
            let rgb = Tensor::randn(0f32, 1.0, (2, 3, h, w), &dev).unwrap();
            let depth = Tensor::rand(0f32, 1.0, (2, 2, h, w), &dev).unwrap();
            let out = m.forward_t(&rgb, &depth, true).unwrap();
            let [mh, mw] = cfg.mask_size();
            assert_eq!([mh, mw], [h.div_ceil(4), w.div_ceil(4)]);
            for (_, k) in &out.predictions {
                assert_eq!(k.dims(), &[2, 24, mh, mw]);
            }
            let t = Target {
                labels: vec![1],
                masks: Tensor::ones((1, mh, mw), DType::F32, &dev).unwrap(),
            };
            let loss = batch_loss(
                &out.predictions,
                &[t.clone(), t],
                &LossWeights::default(),
                1,
            )
            .unwrap();
            let grads = loss.backward().unwrap();
            let data = vm.data().lock().unwrap();
            let g = grads.get(&data["backbone_rgb.conv1.weight"]).unwrap();
            assert_eq!(g.dims(), &[16, 3, 7, 7]);
        }
    }

    /// The paper's network builds and runs (about a minute on 2 cores):
    /// `cargo test --release -p psg4d-model paper_config -- --ignored`.
    #[test]
    #[ignore]
    fn paper_config_builds_and_runs_one_forward_pass() {
        let dev = Device::Cpu;
        let cfg = SegConfig::paper(40);
        let vm = VarMap::new();
        let m = SegModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
        let [h, w] = cfg.input_size;
        let rgb = Tensor::randn(0f32, 1.0, (1, 3, h, w), &dev).unwrap();
        let depth = Tensor::rand(0f32, 1.0, (1, 2, h, w), &dev).unwrap();
        let out = m.forward_t(&rgb, &depth, false).unwrap();
        assert_eq!(out.predictions.len(), 10);
        let (c, k) = out.predictions.last().unwrap();
        assert_eq!(c.dims(), &[1, 100, 41]);
        assert_eq!(k.dims(), &[1, 100, h / 4, w / 4]);
    }

    #[test]
    fn forward_shapes_backward_and_the_no_depth_switch() {
        let dev = Device::Cpu;
        let mut cfg = SegConfig::cpu_small(5);
        cfg.input_size = [64, 96];
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        let m = SegModel::new(&cfg, vb).unwrap();
        let rgb = Tensor::randn(0f32, 1.0, (2, 3, 64, 96), &dev).unwrap();
        let depth = Tensor::rand(0f32, 1.0, (2, 2, 64, 96), &dev).unwrap();
        let out = m.forward_t(&rgb, &depth, true).unwrap();
        assert_eq!(out.predictions.len(), cfg.decoder_layers + 1);
        let (c, k) = &out.predictions[3];
        assert_eq!(c.dims(), &[2, 24, 6]);
        assert_eq!(k.dims(), &[2, 24, 16, 24]);
        assert_eq!(out.queries.dims(), &[2, 24, 64]);
        // A loss and its gradient reach the depth branch and the SA-Gates.
        let masks = Tensor::ones((1, 16, 24), DType::F32, &dev).unwrap();
        let t = Target {
            labels: vec![2],
            masks,
        };
        let loss = batch_loss(
            &out.predictions,
            &[t.clone(), t],
            &LossWeights::default(),
            1,
        )
        .unwrap();
        let grads = loss.backward().unwrap();
        let data = vm.data().lock().unwrap();
        for name in [
            "backbone_depth.conv1.weight",
            "sa_gate.2.gate.weight",
            "predictor.query_feat.weight",
            "backbone_rgb.layer4.1.conv2.weight",
        ] {
            let v = &data[name];
            let g = grads
                .get(v)
                .unwrap_or_else(|| panic!("no gradient for {name}"));
            assert!(
                g.sqr()
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
                    > 0.0,
                "{name}"
            );
        }
        let n_full = data.len();
        drop(data);
        let vm2 = VarMap::new();
        let _ = SegModel::new(
            &cfg.without_depth(),
            VarBuilder::from_varmap(&vm2, DType::F32, &dev),
        )
        .unwrap();
        let names2: Vec<String> = vm2.data().lock().unwrap().keys().cloned().collect();
        assert!(names2
            .iter()
            .all(|n| !n.starts_with("backbone_depth") && !n.starts_with("sa_gate")));
        assert!(names2.len() < n_full);
    }
}

#[cfg(test)]
mod save_load {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn save_then_load_gives_identical_outputs() {
        let dev = Device::Cpu;
        let mut cfg = SegConfig::cpu_small(4);
        cfg.input_size = [32, 64];
        let vm = VarMap::new();
        let m = SegModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
        let rgb = Tensor::randn(0f32, 1.0, (1, 3, 32, 64), &dev).unwrap();
        let depth = Tensor::rand(0f32, 1.0, (1, 2, 32, 64), &dev).unwrap();
        let a = m.forward_t(&rgb, &depth, false).unwrap();
        let d = tempfile::tempdir().unwrap();
        vm.save(d.path().join("w.safetensors")).unwrap();
        let mut vm2 = VarMap::new();
        let m2 = SegModel::new(&cfg, VarBuilder::from_varmap(&vm2, DType::F32, &dev)).unwrap();
        vm2.load(d.path().join("w.safetensors")).unwrap();
        let b = m2.forward_t(&rgb, &depth, false).unwrap();
        let (x, y) = (
            &a.predictions.last().unwrap().1,
            &b.predictions.last().unwrap().1,
        );
        assert_eq!(
            x.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            y.flatten_all().unwrap().to_vec1::<f32>().unwrap()
        );
        assert_eq!(
            a.queries.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            b.queries.flatten_all().unwrap().to_vec1::<f32>().unwrap()
        );
    }
}
