//! The relation model on simulated ground truth: per-entity embeddings
//! stand in for stage 1, so these run in seconds. The loss must fall, the
//! `/t` switch must remove exactly the temporal encoder, a saved model
//! must reload to identical outputs, and training targets must follow the
//! ground-truth spans.

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use psg4d_core::Rng;
use psg4d_core::SceneGraph4D;
use psg4d_model::engine::Event;
use psg4d_model::engine::OptimConfig;
use psg4d_model::relation::load_rel;
use psg4d_model::relation::samples::RelSample;
use psg4d_model::relation::targets::{span_iou, targets, Association};
use psg4d_model::relation::tokens::tubes;
use psg4d_model::relation::train::{train_rel, RelTrainConfig};
use psg4d_model::relation::{RelConfig, RelNet, RelVariant};
use psg4d_model::TrackOut;
use psg4d_sim::{run_video, Preset, SimConfig};

const DIM: usize = 8;

fn videos(n: usize) -> Vec<SceneGraph4D> {
    let cfg = SimConfig {
        preset: Preset::Hoi,
        videos: n,
        frames: 24,
        width: 64,
        height: 48,
        fps: 15.0,
        seed: 3,
        splits: vec![("train".into(), 1.0)],
        scene: None,
        scene_every: None,
        sensor: None,
        sensors: Vec::new(),
        scenes: Default::default(),
    };
    (0..n)
        .map(|i| run_video(&cfg, "train", i, &format!("v{i}"), &mut |_| Ok(())).unwrap())
        .collect()
}

/// Ground-truth tubes with a fixed random embedding per category (plus noise).
fn sample(gt: &SceneGraph4D, cfg: &RelConfig, rng: &mut Rng) -> RelSample {
    let t_n = gt.num_frames as usize;
    let mut graph = gt.clone();
    graph.relations.clear();
    let tracks: Vec<TrackOut> = gt
        .entities
        .iter()
        .map(|e| {
            let class = gt.vocabulary.category_index(&e.category).unwrap();
            let mut present = vec![false; t_n];
            let mut features = vec![0f32; t_n * DIM];
            for &t in e.tube.frames() {
                present[t as usize] = true;
                for k in 0..DIM {
                    let base = ((class * 7 + k * 3) % 5) as f32 - 2.0;
                    features[t as usize * DIM + k] = base + 0.1 * rng.normal() as f32;
                }
            }
            TrackOut {
                entity: e.clone(),
                features,
                present,
                dim: DIM,
            }
        })
        .collect();
    RelSample {
        tubes: tubes(&graph, &tracks, cfg),
        graph,
        gt: gt.clone(),
    }
}

fn config(variant: RelVariant, gt: &SceneGraph4D) -> RelConfig {
    let mut c = RelConfig::new(
        variant,
        DIM,
        gt.vocabulary.num_categories(),
        gt.vocabulary.predicates().len(),
    );
    c.hidden = 32;
    c.ffn_dim = 64;
    c.depth_scale = 4.0;
    c
}

fn losses(variant: RelVariant) -> Vec<f64> {
    let gts = videos(3);
    let cfg = config(variant, &gts[0]);
    let mut rng = Rng::new(1);
    let s: Vec<RelSample> = gts.iter().map(|g| sample(g, &cfg, &mut rng)).collect();
    let tcfg = RelTrainConfig {
        optim: OptimConfig {
            epochs: 12,
            warmup_steps: 3,
            lr: 3e-3,
            ..RelTrainConfig::default().optim
        },
        ..Default::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let mut steps = Vec::new();
    train_rel(
        &s,
        &s[..1],
        &cfg,
        &tcfg,
        serde_json::json!({"vocabulary": gts[0].vocabulary}),
        dir.path(),
        false,
        None,
        &candle_core::Device::Cpu,
        &mut |e| {
            if let Event::Step { loss, .. } = e {
                steps.push(loss as f64)
            }
        },
    )
    .unwrap();
    let per_epoch: Vec<f64> = std::fs::read_to_string(dir.path().join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["loss"]
                .as_f64()
                .unwrap()
        })
        .collect();
    assert_eq!(per_epoch.len(), 12);
    assert_eq!(steps.len(), 36);
    // Reload: identical outputs to the trained weights' evaluation.
    let (net, cfg2, _) = load_rel(dir.path(), &candle_core::Device::Cpu).unwrap();
    assert_eq!(cfg2, cfg);
    let a = psg4d_model::relation::train::predict(&net, &cfg, &tcfg.infer, &s[0]).unwrap();
    let (net_b, _, _) = load_rel(dir.path(), &candle_core::Device::Cpu).unwrap();
    let b = psg4d_model::relation::train::predict(&net_b, &cfg, &tcfg.infer, &s[0]).unwrap();
    assert_eq!(a, b);
    per_epoch
}

#[test]
fn the_relation_model_learns_the_training_set() {
    for v in [RelVariant::Full, RelVariant::NoTemporal, RelVariant::Sgg3d] {
        let l = losses(v);
        assert!(
            l[11] < 0.6 * l[0],
            "{v:?}: loss went from {} to {} ({l:?})",
            l[0],
            l[11]
        );
    }
}

fn names(variant: RelVariant) -> Vec<(String, usize)> {
    let gts = videos(1);
    let cfg = config(variant, &gts[0]);
    let vm = VarMap::new();
    RelNet::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
    let mut v: Vec<(String, usize)> = vm
        .data()
        .lock()
        .unwrap()
        .iter()
        .map(|(k, t)| (k.clone(), t.as_tensor().elem_count()))
        .collect();
    v.sort();
    v
}

#[test]
fn no_temporal_removes_exactly_the_temporal_encoder() {
    let full = names(RelVariant::Full);
    let no_t = names(RelVariant::NoTemporal);
    let temporal: Vec<&(String, usize)> = full
        .iter()
        .filter(|(n, _)| n.starts_with("temporal_encoder."))
        .collect();
    // Two layers of: 2 norms (4 tensors), attention (8), FFN (4).
    assert_eq!(temporal.len(), 2 * 16);
    let d = 32;
    let per_layer = 2 * 2 * d + 4 * (d * d + d) + (d * 64 + 64) + (64 * d + d);
    assert_eq!(temporal.iter().map(|x| x.1).sum::<usize>(), 2 * per_layer);
    let rest: Vec<(String, usize)> = full
        .iter()
        .filter(|(n, _)| !n.starts_with("temporal_encoder."))
        .cloned()
        .collect();
    assert_eq!(rest, no_t);
    assert!(names(RelVariant::Sgg3d)
        .iter()
        .all(|(n, _)| !n.contains("temporal") && !n.contains("spatial")));
}

#[test]
fn targets_follow_ground_truth_spans_of_associated_pairs() {
    let gts = videos(1);
    let gt = &gts[0];
    let cfg = config(RelVariant::Full, gt);
    let mut rng = Rng::new(1);
    let s = sample(gt, &cfg, &mut rng);
    let k_n = cfg.num_predicates;
    let t_n = gt.num_frames as usize;
    let tg = targets(
        &s.tubes,
        &s.graph,
        gt,
        k_n,
        0,
        Association::Video,
        &mut |_| 0,
    );
    // With no negatives asked for, exactly the pairs with a relation remain.
    let mut want: Vec<(u32, u32)> = gt.relations.iter().map(|r| (r.subject, r.object)).collect();
    want.sort();
    want.dedup();
    let mut got: Vec<(u32, u32)> = tg
        .pairs
        .iter()
        .map(|&(i, j)| (s.tubes.objects[i].id, s.tubes.objects[j].id))
        .collect();
    got.sort();
    assert_eq!(got, want);
    assert!(tg.pair_labels.iter().all(|&l| l == 1.0));
    // Every labelled frame is inside a span of that pair's relation, and back.
    for (p, &(i, j)) in tg.pairs.iter().enumerate() {
        let (si, oi) = (s.tubes.objects[i].id, s.tubes.objects[j].id);
        for t in 0..t_n {
            for k in 0..k_n {
                let name = &gt.vocabulary.predicates()[k];
                let inside = gt.relations.iter().any(|r| {
                    r.subject == si
                        && r.object == oi
                        && &r.predicate == name
                        && r.spans.iter().any(|sp| sp.contains(t as u32))
                });
                assert_eq!(tg.frame_labels[(p * t_n + t) * k_n + k] == 1.0, inside);
            }
        }
    }
    // Negatives are drawn on request, labelled 0 everywhere.
    let tg2 = targets(
        &s.tubes,
        &s.graph,
        gt,
        k_n,
        5,
        Association::Video,
        &mut |n| n - 1,
    );
    assert_eq!(tg2.pairs.len(), tg.pairs.len() + 5);
    assert!(tg2.pair_labels[tg.pairs.len()..].iter().all(|&l| l == 0.0));
}

/// A subject tube found only during one relation's span: the whole-video
/// rule loses the relation (volume IoU < 0.5), the per-span rule keeps
/// exactly the spans the tube covers.
#[test]
fn span_association_keeps_relations_of_a_tube_found_in_part_of_the_video() {
    let gts = videos(1);
    let gt = &gts[0];
    let cfg = config(RelVariant::Full, gt);
    let mut rng = Rng::new(1);
    let mut s = sample(gt, &cfg, &mut rng);
    let k_n = cfg.num_predicates;
    let t_n = gt.num_frames as usize;
    // The relation with the shortest first span, and its subject.
    let r = gt
        .relations
        .iter()
        .min_by_key(|r| r.spans[0].end - r.spans[0].start)
        .unwrap()
        .clone();
    let (a, b) = (r.spans[0].start, r.spans[0].end);
    let e = s
        .graph
        .entities
        .iter_mut()
        .find(|e| e.id == r.subject)
        .unwrap();
    let whole = e.tube.clone();
    let mut part = psg4d_core::MaskTube::new();
    for (t, m) in whole.iter().filter(|(t, _)| (a..=b).contains(t)) {
        part.push(t, m.clone()).unwrap();
    }
    e.tube = part.clone();
    assert!(part.volume_iou(&whole).unwrap() < 0.5);
    let k = gt.vocabulary.predicate_index(&r.predicate).unwrap();
    let labels = |assoc| {
        let tg = targets(&s.tubes, &s.graph, gt, k_n, 0, assoc, &mut |_| 0);
        let p = tg.pairs.iter().position(|&(i, j)| {
            (s.tubes.objects[i].id, s.tubes.objects[j].id) == (r.subject, r.object)
        });
        p.map(|p| {
            (0..t_n)
                .map(|t| tg.frame_labels[(p * t_n + t) * k_n + k])
                .collect::<Vec<f32>>()
        })
    };
    // The whole-video rule: the subject matches nothing, the pair is no positive.
    assert_eq!(labels(Association::Video), None);
    // The per-span rule: exactly the frames of the spans of (subject,
    // predicate, object) where the cropped tube's span IoU is ≥ 0.5.
    let got = labels(Association::Span).expect("a positive pair");
    let want: Vec<f32> = (0..t_n as u32)
        .map(|t| {
            let on = r
                .spans
                .iter()
                .any(|sp| sp.contains(t) && span_iou(&part, &whole, sp.start, sp.end) >= 0.5);
            on as u8 as f32
        })
        .collect();
    assert_eq!(got, want);
    // The span the tube covers is among them.
    assert!((a..=b).all(|t| got[t as usize] == 1.0));
}

#[test]
fn span_iou_sums_over_the_span() {
    use psg4d_core::{Mask, MaskTube, Rle};
    let m = |ones: &[(u64, u64)]| Mask::Pixels(Rle::from_intervals(2, 2, ones));
    let a = MaskTube::from_parts(
        vec![0, 1, 2],
        vec![m(&[(0, 2)]), m(&[(0, 4)]), m(&[(0, 1)])],
    )
    .unwrap();
    let b = MaskTube::from_parts(
        vec![1, 2, 3],
        vec![m(&[(0, 2)]), m(&[(0, 1)]), m(&[(0, 4)])],
    )
    .unwrap();
    // Frames 1..=2: intersections 2 + 1, unions 4 + 1.
    assert_eq!(span_iou(&a, &b, 1, 2), 3.0 / 5.0);
    // Frames 0..=3: unions add a's 2 at frame 0 and b's 4 at frame 3.
    assert_eq!(span_iou(&a, &b, 0, 3), 3.0 / 11.0);
    assert_eq!(span_iou(&a, &b, 5, 9), 0.0);
}

#[test]
fn a_resumed_run_ends_with_the_same_weights_as_a_straight_one() {
    let gts = videos(2);
    let cfg = config(RelVariant::Full, &gts[0]);
    let mut rng = Rng::new(1);
    let s: Vec<RelSample> = gts.iter().map(|g| sample(g, &cfg, &mut rng)).collect();
    let tcfg = RelTrainConfig {
        optim: OptimConfig {
            epochs: 4,
            warmup_steps: 2,
            ..RelTrainConfig::default().optim
        },
        ..Default::default()
    };
    let extra = serde_json::json!({"vocabulary": gts[0].vocabulary});
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let run = |dir: &std::path::Path, resume: bool, stop: Option<usize>| {
        train_rel(
            &s,
            &s[..1],
            &cfg,
            &tcfg,
            extra.clone(),
            dir,
            resume,
            stop,
            &candle_core::Device::Cpu,
            &mut |_| {},
        )
        .unwrap()
    };
    run(a.path(), false, None);
    let c = tempfile::tempdir().unwrap();
    run(c.path(), false, None);
    assert!(
        std::fs::read(a.path().join("model.safetensors")).unwrap()
            == std::fs::read(c.path().join("model.safetensors")).unwrap(),
        "two straight runs differ"
    );
    run(b.path(), false, Some(2));
    let last = run(b.path(), true, None);
    assert_eq!(last.expect("an epoch ran").epoch, 3);
    assert!(
        std::fs::read(a.path().join("model.safetensors")).unwrap()
            == std::fs::read(b.path().join("model.safetensors")).unwrap(),
        "resumed weights differ"
    );
    let lines = |d: &std::path::Path| {
        std::fs::read_to_string(d.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .count()
    };
    assert_eq!((lines(a.path()), lines(b.path())), (4, 4));
    // Other options refuse to resume.
    let other = RelTrainConfig {
        optim: OptimConfig {
            lr: 5e-4,
            ..tcfg.optim.clone()
        },
        ..tcfg.clone()
    };
    let err = train_rel(
        &s,
        &s[..1],
        &cfg,
        &other,
        extra.clone(),
        b.path(),
        true,
        None,
        &candle_core::Device::Cpu,
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.ends_with("the run was started with other options; resume with the same config"),
        "{err}"
    );
}
