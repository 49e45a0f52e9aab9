//! Our CPU kernels against candle's, measured in one run:
//! `cargo bench -p psg4d-model --bench kernels`
//!
//! 1. This machine's GEMM throughput (1024³ single precision, all threads),
//!    the ceiling the convolutions are compared with.
//! 2. Each convolution shape of `cpu_small()` at batch 4, 128×160 (and the
//!    stride-2 15×20 shape of 240×320 frames): forward and forward +
//!    backward, ours and candle's, GFLOP/s and the fraction of the GEMM
//!    ceiling.
//! 3. The whole `cpu_small()` training step (forward, loss, backward,
//!    AdamW) at batch 4, 128×160, 240×320 (padded to 256×320 inside) and
//!    256×320 as two halves of the batch on two threads (`"batch_splits":
//!    2`), with fused conv + batch-norm layers, with the same layers from
//!    separate ops, and with candle's convolution (the three alternate step
//!    by step), and one inference frame at 128×160 and 240×320, with our
//!    convolution and with candle's.
//!
//! Medians over repeated runs; weights are random (speed does not depend
//! on them). `PSG4D_BENCH_REPS` sets the repetitions (default 5);
//! `PSG4D_BENCH_PROFILE=1` runs only our 128×160 step (for `perf record`),
//! `PSG4D_BENCH_PROFILE=240x320` that size's, `=split:240x320` that size's
//! as two halves on two threads, `=infer:240x320` inference frames at that
//! size. `PSG4D_BENCH_TABLES=conv,step,inference` picks tables,
//! `PSG4D_BENCH_CONV=b,cin,h,w,cout,k,stride,pad` times one inference
//! convolution, `PSG4D_BENCH_POOL=1` the stem's max pool,
//! `PSG4D_BENCH_ATTN=q,s` the decoder's attention pieces.
//! `PSG4D_BENCH_AB=HxW` times only the step as two
//! halves on two threads, with fused layers, and from separate ops,
//! alternating.

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use psg4d_kernels::conv::{conv2d, ConvParams};
use psg4d_kernels::{with_kernels, Kernels};
use psg4d_model::engine::optim::AdamW;
use psg4d_model::engine::split::BatchSplit;
use psg4d_model::mask2former::criterion::{batch_loss, batch_loss_from, LossWeights, Target};
use psg4d_model::stage1::config::SegConfig;
use psg4d_model::stage1::model::SegModel;
use std::time::Instant;

#[path = "common/timing.rs"]
mod timing;
use timing::{gemm_ceiling, median, reps};

fn rand(dims: &[usize]) -> Tensor {
    Tensor::randn(0f32, 1.0, dims, &Device::Cpu).unwrap()
}

/// `(name, input dims, kernel dims, stride, padding)`.
type Shape = (&'static str, [usize; 4], [usize; 4], usize, usize);

const SHAPES: [Shape; 9] = [
    ("stem 7×7/2, 3→16", [4, 3, 128, 160], [16, 3, 7, 7], 2, 3),
    ("layer1 3×3, 16→16", [4, 16, 32, 40], [16, 16, 3, 3], 1, 1),
    ("layer2 3×3/2, 16→32", [4, 16, 32, 40], [32, 16, 3, 3], 2, 1),
    ("layer3 3×3, 64→64", [4, 64, 8, 10], [64, 64, 3, 3], 1, 1),
    (
        "layer4 3×3, 128→128",
        [4, 128, 4, 5],
        [128, 128, 3, 3],
        1,
        1,
    ),
    (
        "fpn out 3×3, 64→64 @1/4",
        [4, 64, 32, 40],
        [64, 64, 3, 3],
        1,
        1,
    ),
    (
        "fpn lateral 1×1, 16→64",
        [4, 16, 32, 40],
        [64, 16, 1, 1],
        1,
        0,
    ),
    (
        "downsample 1×1/2, 32→64",
        [4, 32, 16, 20],
        [64, 32, 1, 1],
        2,
        0,
    ),
    (
        "240×320: 3×3/2 on 15×20",
        [4, 64, 15, 20],
        [128, 64, 3, 3],
        2,
        1,
    ),
];

fn conv_table(ceiling: f64) {
    println!("\n| convolution | ours fwd ms | candle fwd ms | ours fwd+bwd ms | candle fwd+bwd ms | speed-up fwd+bwd | ours GFLOP/s (fwd+bwd) | of GEMM ceiling |");
    println!("|---|---|---|---|---|---|---|---|");
    for (name, xd, kd, stride, padding) in SHAPES {
        let p = ConvParams {
            stride,
            padding,
            dilation: 1,
        };
        let x = Var::from_tensor(&rand(&xd)).unwrap();
        let k = Var::from_tensor(&rand(&kd)).unwrap();
        let run = |candle: bool, backward: bool| -> Option<f64> {
            let mut ok = true;
            let k_path = if candle {
                Kernels::CANDLE
            } else {
                Kernels::FAST
            };
            let s = with_kernels(k_path, || {
                median(reps(), || {
                    let y = conv2d(x.as_tensor(), k.as_tensor(), p).unwrap();
                    if backward {
                        ok &= y.sum_all().unwrap().backward().is_ok();
                    } else {
                        let _ = y.sum_all().unwrap().to_scalar::<f32>();
                    }
                })
            });
            ok.then_some(s * 1e3)
        };
        let (of, cf, ob, cb) = (
            run(false, false),
            run(true, false),
            run(false, true),
            run(true, true),
        );
        let (oh, ow) = (
            (xd[2] + 2 * padding - kd[2]) / stride + 1,
            (xd[3] + 2 * padding - kd[3]) / stride + 1,
        );
        let flops = 2.0 * (xd[0] * kd[0] * kd[1] * kd[2] * kd[3] * oh * ow) as f64;
        let ob_ms = ob.unwrap();
        let gflops = 3.0 * flops / (ob_ms / 1e3) / 1e9;
        let f = |v: Option<f64>| v.map_or("fails".to_string(), |v| format!("{v:.2}"));
        println!(
            "| {name} | {} | {} | {} | {} | {} | {gflops:.1} | {:.0} % |",
            f(of),
            f(cf),
            f(ob),
            f(cb),
            cb.map_or("—".into(), |c| format!("{:.1}×", c / ob_ms)),
            100.0 * gflops / ceiling
        );
    }
}

struct Step {
    model: SegModel,
    /// The same weights as plain tensors, as `psg4d infer` loads them (no
    /// autograd graph).
    frozen: SegModel,
    opt: AdamW,
    split: BatchSplit,
    rgb: Tensor,
    depth: Tensor,
    targets: Vec<Target>,
}

fn step_setup(size: [usize; 2], batch: usize) -> Step {
    let dev = Device::Cpu;
    let mut cfg = SegConfig::cpu_small(20);
    cfg.input_size = size;
    let vm = VarMap::new();
    let model = SegModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
    psg4d_model::init::seeded_init(&vm, 0).unwrap();
    let vars = psg4d_model::engine::named_vars(&vm);
    let plain = vars
        .iter()
        .map(|(n, v)| (n.clone(), v.as_tensor().detach()))
        .collect();
    let frozen = SegModel::new(&cfg, VarBuilder::from_tensors(plain, DType::F32, &dev)).unwrap();
    let [h, w] = size;
    let targets = (0..batch)
        .map(|i| {
            let masks = Tensor::rand(0f32, 1.0, (6, h / 4, w / 4), &dev)
                .unwrap()
                .ge(0.7)
                .unwrap()
                .to_dtype(DType::F32)
                .unwrap();
            Target {
                labels: vec![i % 20, 1, 2, 3, 4, 5],
                masks,
            }
        })
        .collect();
    Step {
        model,
        frozen,
        opt: AdamW::new(vars, 0.05),
        split: BatchSplit::new(2).unwrap(),
        rgb: rand(&[batch, 3, h, w]),
        depth: Tensor::rand(0f32, 1.0, (batch, 2, h, w), &dev).unwrap(),
        targets,
    }
}

/// Which ops a step runs on.
#[derive(Clone, Copy, PartialEq)]
enum Mode {
    /// Our convolution, with conv + batch norm (+ residual, ReLU) fused.
    Fused,
    /// Our convolution, every layer from separate ops.
    Separate,
    /// candle's convolution, separate ops.
    Candle,
    /// Fused layers, the batch as two halves on two threads
    /// (`"batch_splits": 2`).
    Split,
}

impl Mode {
    /// The kernels its ops take.
    fn kernels(self) -> Kernels {
        match self {
            Mode::Fused | Mode::Split => Kernels::FAST,
            Mode::Separate => Kernels::SEPARATE,
            Mode::Candle => Kernels::CANDLE,
        }
    }
}

/// The gradients of the batch's two halves, run at once on two threads as
/// `"batch_splits": 2` trains (the optimiser sums them).
fn split_grads(s: &Step, seed: u64) -> Vec<candle_core::backprop::GradStore> {
    let b = s.rgb.dim(0).unwrap();
    let ranges = psg4d_model::engine::split::ranges(b, 2);
    let parts = s.split.run(|k| {
        let r = ranges[k].clone();
        let n = r.len();
        let o = s
            .model
            .forward_t(
                &s.rgb.narrow(0, r.start, n).unwrap(),
                &s.depth.narrow(0, r.start, n).unwrap(),
                true,
            )
            .unwrap();
        let loss = (batch_loss_from(
            &o.predictions,
            &s.targets[r.clone()],
            &LossWeights::default(),
            seed,
            r.start,
        )
        .unwrap()
            * (n as f64 / b as f64))
            .unwrap();
        let _ = loss.to_scalar::<f32>().unwrap();
        Ok(loss.backward().unwrap())
    });
    parts.unwrap()
}

/// Per mode: median `(forward, loss, backward, optimiser, total)` seconds
/// of one step and how busy the CPU was, `None` where the step fails.
/// The modes alternate step by step, so the machine's drift touches all
/// of them alike.
fn time_steps(s: &mut Step, modes: &[Mode]) -> Vec<Option<([f64; 5], Busy)>> {
    let mut parts: Vec<Vec<[f64; 5]>> = vec![Vec::new(); modes.len()];
    let mut cpu = vec![(0f64, 0f64); modes.len()];
    let mut steal = vec![(0f64, 0f64); modes.len()];
    let mut failed = vec![false; modes.len()];
    for i in 0..=reps() {
        for (m, &mode) in modes.iter().enumerate() {
            if failed[m] {
                continue;
            }
            let c0 = cpu_seconds();
            let h0 = host_ticks();
            let t0 = Instant::now();
            // Forward and loss end times (not separable for the halves,
            // which run both at once), then the gradients and the update.
            let timed = with_kernels(mode.kernels(), || {
                let (marks, grads) = if mode == Mode::Split {
                    (None, split_grads(s, i as u64))
                } else {
                    let out = s.model.forward_t(&s.rgb, &s.depth, true).unwrap();
                    let t1 = Instant::now();
                    let loss = batch_loss(
                        &out.predictions,
                        &s.targets,
                        &LossWeights::default(),
                        i as u64,
                    )
                    .unwrap();
                    let _ = loss.to_scalar::<f32>().unwrap();
                    let t2 = Instant::now();
                    (Some((t1, t2)), vec![loss.backward().ok()?])
                };
                let t3 = Instant::now();
                s.opt.step_parts(&grads, 1e-4, 1.0).unwrap();
                Some((marks, t3, Instant::now()))
            });
            let Some((marks, t3, t4)) = timed else {
                failed[m] = true;
                continue;
            };
            if i > 0 {
                let d = |a: Instant, b: Instant| (b - a).as_secs_f64();
                parts[m].push(match marks {
                    Some((t1, t2)) => [d(t0, t1), d(t1, t2), d(t2, t3), d(t3, t4), d(t0, t4)],
                    None => [f64::NAN, f64::NAN, d(t0, t3), d(t3, t4), d(t0, t4)],
                });
                cpu[m].0 += cpu_seconds() - c0;
                cpu[m].1 += d(t0, t4);
                let (st, all) = ticks_since(h0);
                steal[m].0 += st;
                steal[m].1 += all;
            }
        }
    }
    (0..modes.len())
        .map(|m| {
            if failed[m] {
                return None;
            }
            let mut med = [0.0; 5];
            for (j, v) in med.iter_mut().enumerate() {
                let mut col: Vec<f64> = parts[m].iter().map(|p| p[j]).collect();
                col.sort_by(f64::total_cmp);
                *v = col[col.len() / 2];
            }
            Some((
                med,
                Busy {
                    cpu: cpu[m].0 / cpu[m].1 / rayon::current_num_threads() as f64,
                    steal: steal_share(steal[m]),
                },
            ))
        })
        .collect()
}

/// How busy the CPU was over the timed steps: this process's CPU time
/// over wall time and threads, and the share of the machine's time that
/// its hypervisor gave to other guests ("steal" in /proc/stat). On a
/// virtual machine the process cannot be busier than 1 − steal.
#[derive(Clone, Copy)]
struct Busy {
    cpu: f64,
    steal: f64,
}

impl std::fmt::Display for Busy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:.0} % (host steal {:.0} %)",
            100.0 * self.cpu,
            100.0 * self.steal
        )
    }
}

/// `(steal, all)` clock ticks of the whole machine so far, from the first
/// line of /proc/stat (Linux; zeros elsewhere).
fn host_ticks() -> (f64, f64) {
    let s = std::fs::read_to_string("/proc/stat").unwrap_or_default();
    let v: Vec<f64> = s
        .lines()
        .next()
        .unwrap_or("")
        .split_whitespace()
        .skip(1)
        .take(8)
        .filter_map(|t| t.parse().ok())
        .collect();
    (v.get(7).copied().unwrap_or(0.0), v.iter().sum())
}

/// `(steal, all)` ticks since `h0`, a [`host_ticks`] reading.
fn ticks_since(h0: (f64, f64)) -> (f64, f64) {
    let h1 = host_ticks();
    (h1.0 - h0.0, h1.1 - h0.1)
}

/// The steal share of `(steal, all)` ticks (0 when no tick passed).
fn steal_share((steal, all): (f64, f64)) -> f64 {
    steal / all.max(1.0)
}

fn cpu_seconds() -> f64 {
    // utime + stime of this process, from /proc (Linux).
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let f: Vec<&str> = s
        .rsplit(')')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect();
    let tick = 100.0;
    let get = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (get(11) + get(12)) / tick
}

fn step_table() {
    println!("\n| training step, batch 4 | ops | forward ms | loss ms | backward ms | AdamW ms | total ms | CPU busy | vs candle |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let modes = [Mode::Split, Mode::Fused, Mode::Separate, Mode::Candle];
    for size in [[128, 160], [240, 320], [256, 320]] {
        let mut s = step_setup(size, 4);
        let rows = time_steps(&mut s, &modes);
        let candle_total = rows[3].map(|r| r.0[4]);
        let name = format!("{}×{}", size[0], size[1]);
        let ms = |v: f64| {
            if v.is_nan() {
                "—".to_string()
            } else {
                format!("{:.0}", v * 1e3)
            }
        };
        for (mode, row) in modes.iter().zip(&rows) {
            let label = match mode {
                Mode::Split => "ours, fused, 2 parts on 2 threads",
                Mode::Fused => "ours, fused layers",
                Mode::Separate => "ours, separate ops",
                Mode::Candle => "candle conv",
            };
            match row {
                Some((t, busy)) => println!(
                    "| {name} | {label} | {} | {} | {} | {} | {} | {busy} | {} |",
                    ms(t[0]),
                    ms(t[1]),
                    ms(t[2]),
                    ms(t[3]),
                    ms(t[4]),
                    candle_total.map_or("—".into(), |c| format!("{:.2}×", c / t[4]))
                ),
                None => println!("| {name} | {label} | | | fails | | | | |"),
            }
        }
    }
}

/// Median seconds of one inference forward (batch of `s`).
fn frame_seconds(s: &Step) -> f64 {
    median(reps() * 4, || {
        let out = s.frozen.forward_t(&s.rgb, &s.depth, false).unwrap();
        let _ = out.queries.sum_all().unwrap().to_scalar::<f32>();
    })
}

fn inference_table() {
    println!("\n| inference, batch 1 | frames/s | ms per frame |");
    println!("|---|---|---|");
    for (size, candle) in [
        ([128, 160], false),
        ([128, 160], true),
        ([240, 320], false),
        ([240, 320], true),
    ] {
        let s = step_setup(size, 1);
        let k_path = if candle {
            Kernels::CANDLE
        } else {
            Kernels::FAST
        };
        let t = with_kernels(k_path, || frame_seconds(&s));
        println!(
            "| {}×{}, {} | {:.1} | {:.1} |",
            size[0],
            size[1],
            if candle { "candle conv" } else { "our conv" },
            1.0 / t,
            t * 1e3
        );
        if !candle {
            // As `psg4d segment` and `psg4d infer` run a video: one frame
            // per thread at a time (throughput, not one frame's latency).
            let pool = psg4d_model::stage1::segment::FramePool::new().unwrap();
            let k = pool.width() as u32;
            let items: Vec<u32> = (0..k).collect();
            let t = median(reps() * 2, || {
                pool.map(&items, |_| {
                    let out = s.frozen.forward_t(&s.rgb, &s.depth, false).unwrap();
                    let _ = out.queries.sum_all().unwrap().to_scalar::<f32>();
                    Ok(())
                })
                .unwrap();
            }) / k as f64;
            println!(
                "| {}×{}, our conv, {k} frames at once | {:.1} | {:.1} |",
                size[0],
                size[1],
                1.0 / t,
                t * 1e3
            );
        }
    }
}

/// `PSG4D_BENCH_CONV=b,cin,h,w,cout,k,stride,pad`: our inference
/// convolution (bias + ReLU in its pass) of that shape alone.
fn conv_alone(spec: &str) {
    let v: Vec<usize> = spec
        .split(',')
        .map(|x| x.parse().expect("a number"))
        .collect();
    let [b, cin, h, w, cout, k, stride, padding] = v[..] else {
        panic!("PSG4D_BENCH_CONV=b,cin,h,w,cout,k,stride,pad");
    };
    let p = ConvParams {
        stride,
        padding,
        dilation: 1,
    };
    let x = rand(&[b, cin, h, w]);
    let kt = rand(&[cout, cin, k, k]);
    let bias = rand(&[cout]);
    let t = median(reps() * 4, || {
        let y = psg4d_model::kernels::conv::conv2d_eval(&x, &kt, Some(&bias), p, true).unwrap();
        let _ = y.flatten_all().unwrap().get(0).unwrap().to_scalar::<f32>();
    });
    let (oh, ow) = (
        (h + 2 * padding - k) / stride + 1,
        (w + 2 * padding - k) / stride + 1,
    );
    let flops = 2.0 * (b * cout * cin * k * k * oh * ow) as f64;
    println!(
        "conv {spec}: {:.3} ms, {:.1} GFLOP/s",
        t * 1e3,
        flops / t / 1e9
    );
}

/// `PSG4D_BENCH_ATTN=q,s`: the decoder's cross-attention pieces at `q`
/// queries over `s` keys (`cpu_small()`: width 64, 4 heads): one key
/// projection (linear op), the attention op with a mask, and the mask
/// logits' matmul (`q×64` by `64×s`).
fn attention_alone(spec: &str) {
    let v: Vec<usize> = spec
        .split(',')
        .map(|x| x.parse().expect("a number"))
        .collect();
    let [q, s] = v[..] else {
        panic!("PSG4D_BENCH_ATTN=q,s");
    };
    let dev = Device::Cpu;
    let lin = candle_nn::Linear::new(rand(&[64, 64]), Some(rand(&[64])));
    let (qt, kt, vt) = (rand(&[1, q, 64]), rand(&[1, s, 64]), rand(&[1, s, 64]));
    let keep = Tensor::rand(0f32, 1.0, (1, 1, q, s), &dev)
        .unwrap()
        .ge(0.3)
        .unwrap();
    let mask = ((keep.to_dtype(DType::F32).unwrap() - 1.0).unwrap() * 1e4).unwrap();
    let feat = rand(&[1, 64, s]);
    let n = reps() * 20;
    let t_lin = median(n, || {
        let _ = psg4d_model::kernels::attention::linear(&lin, &kt, false).unwrap();
    });
    let t_att = median(n, || {
        let _ = psg4d_model::kernels::attention::attention(&qt, &kt, &vt, Some(&mask), 4).unwrap();
    });
    let t_mm = median(n, || {
        let _ = qt.matmul(&feat).unwrap();
    });
    println!(
        "q {q}, s {s}: key projection {:.3} ms, attention {:.3} ms, mask matmul {:.3} ms",
        t_lin * 1e3,
        t_att * 1e3,
        t_mm * 1e3
    );
}

fn main() {
    psg4d_model::kernels::retain_freed_memory();
    if std::env::var("PSG4D_BENCH_POOL").is_ok() {
        let x = rand(&[1, 16, 128, 160]);
        let t = median(reps() * 10, || {
            let y = psg4d_model::kernels::pool::max_pool2d(&x, 3, 2, 1).unwrap();
            let _ = y.flatten_all().unwrap().get(0).unwrap().to_scalar::<f32>();
        });
        println!("stem max pool 16×128×160: {:.3} ms", t * 1e3);
        return;
    }
    if let Ok(v) = std::env::var("PSG4D_BENCH_ATTN") {
        attention_alone(&v);
        return;
    }
    if let Ok(v) = std::env::var("PSG4D_BENCH_CONV") {
        println!("GEMM ceiling {:.1} GFLOP/s", gemm_ceiling());
        for spec in v.split(';') {
            conv_alone(spec);
        }
        return;
    }
    // `PSG4D_BENCH_PROFILE=1` (or `=HxW`): only our training step at
    // 128×160 (or that size), repeated, for `perf record`.
    // `PSG4D_BENCH_PROFILE=infer:HxW`: inference frames at that size.
    if let Ok(v) = std::env::var("PSG4D_BENCH_PROFILE") {
        if let Some(size) = v.strip_prefix("infer:") {
            let (h, w) = size.split_once('x').expect("infer:HxW");
            let s = step_setup([h.parse().unwrap(), w.parse().unwrap()], 1);
            let h0 = host_ticks();
            let t = frame_seconds(&s);
            let steal = steal_share(ticks_since(h0));
            let mut parts = [Vec::new(), Vec::new(), Vec::new()];
            for _ in 0..reps() * 2 {
                let (_, d) = s.frozen.forward_profiled(&s.rgb, &s.depth).unwrap();
                for (p, d) in parts.iter_mut().zip(d) {
                    p.push(d.as_secs_f64() * 1e3);
                }
            }
            let med = |v: &mut Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            println!(
                "frame {:.1} ms (backbone {:.1}, pixel decoder {:.1}, transformer decoder {:.1}), host steal {:.0} %",
                t * 1e3,
                med(&mut parts[0]),
                med(&mut parts[1]),
                med(&mut parts[2]),
                100.0 * steal
            );
            return;
        }
        let (mode, v) = match v.strip_prefix("split:") {
            Some(rest) => (Mode::Split, rest),
            None => (Mode::Fused, v.as_str()),
        };
        let size = v
            .split_once('x')
            .and_then(|(h, w)| Some([h.parse().ok()?, w.parse().ok()?]))
            .unwrap_or([128, 160]);
        let mut s = step_setup(size, 4);
        let (t, busy) = time_steps(&mut s, &[mode])[0].expect("step runs");
        println!(
            "step {:.0} ms (gradients {:.0}, AdamW {:.1}), CPU {busy}",
            t[4] * 1e3,
            (t[4] - t[3]) * 1e3,
            t[3] * 1e3,
        );
        return;
    }
    // `PSG4D_BENCH_AB=HxW`: fused layers against separate ops only,
    // alternating step by step.
    if let Ok(v) = std::env::var("PSG4D_BENCH_AB") {
        let (h, w) = v.split_once('x').expect("PSG4D_BENCH_AB=HxW");
        let mut s = step_setup([h.parse().unwrap(), w.parse().unwrap()], 4);
        let rows = time_steps(&mut s, &[Mode::Split, Mode::Fused, Mode::Separate]);
        for (name, r) in ["fused, 2 parts", "fused", "separate"].iter().zip(rows) {
            let (t, busy) = r.expect("step runs");
            let passes = if t[0].is_nan() {
                format!("forward + loss + backward {:.0}", t[2] * 1e3)
            } else {
                format!("forward {:.0} backward {:.0}", t[0] * 1e3, t[2] * 1e3)
            };
            println!(
                "{name}: {passes} total {:.0} ms, CPU busy {busy}",
                t[4] * 1e3,
            );
        }
        return;
    }
    let ceiling = gemm_ceiling();
    println!(
        "GEMM ceiling (1024³ f32, {} threads): {ceiling:.1} GFLOP/s",
        rayon::current_num_threads()
    );
    // `PSG4D_BENCH_TABLES=conv,step,inference` (any of them; default all).
    let tables = std::env::var("PSG4D_BENCH_TABLES").unwrap_or_default();
    let on = |t: &str| tables.is_empty() || tables.split(',').any(|x| x == t);
    if on("conv") {
        conv_table(ceiling);
    }
    if on("step") {
        step_table();
    }
    if on("inference") {
        inference_table();
    }
}
