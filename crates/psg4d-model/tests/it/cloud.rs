//! The point-cloud stage 1 on simulated `hoi` videos: targets follow the
//! ground truth, training is deterministic and lowers the loss, inference
//! writes point-modality graphs whose masks index the frame's cloud, and
//! bad input is an error that says what is wrong.

use psg4d_data::Dataset;
use psg4d_model::cloud::data::sample;
use psg4d_model::cloud::{
    evaluate_cloud, evaluate_cloud_trackers, load_cloud_model, segment_cloud_video, train_cloud,
    CloudConfig, CloudTrainConfig,
};
use psg4d_model::engine::Event;
use psg4d_model::engine::OptimConfig;
use psg4d_model::sparse::NONE;
use psg4d_sim::{write::OutLayout, Preset, SimConfig};
use std::collections::HashMap;

fn dataset(dir: &std::path::Path, videos: usize, frames: u32) -> Box<dyn Dataset> {
    let cfg = SimConfig {
        preset: Preset::Hoi,
        videos,
        frames,
        width: 80,
        height: 60,
        fps: 15.0,
        seed: 8,
        splits: vec![("train".into(), 0.75), ("val".into(), 0.25)],
        scene: None,
        scene_every: None,
        sensor: None,
        sensors: Vec::new(),
        scenes: Default::default(),
    };
    psg4d_sim::simulate(&cfg, OutLayout::Native, dir, &psg4d_data::Silent).unwrap();
    psg4d_data::open_dataset(dir, None).unwrap()
}

fn config(ds: &dyn Dataset) -> CloudConfig {
    let v = ds.vocabulary();
    let things = (0..v.num_categories())
        .map(|c| v.is_thing(v.category_name(c).unwrap()))
        .collect();
    CloudConfig::cpu_small(v.num_categories(), things)
}

/// A short training run on every frame, validated on one video.
fn short_run(epochs: usize, warmup_steps: u64, lr: f64) -> CloudTrainConfig {
    CloudTrainConfig {
        optim: OptimConfig {
            epochs,
            warmup_steps,
            lr,
            ..CloudTrainConfig::default().optim
        },
        frame_stride: 1,
        val_videos: 1,
        ..CloudTrainConfig::default()
    }
}

#[test]
fn targets_point_every_thing_site_at_its_instance_centroid() {
    let d = tempfile::tempdir().unwrap();
    let ds = dataset(d.path(), 1, 2);
    let id = &ds.video_ids()[0];
    let video = ds.video(id).unwrap();
    let g = ds.scene_graph(id, false).unwrap();
    let vocab = ds.vocabulary();
    let class_of: HashMap<u32, usize> = g
        .entities
        .iter()
        .map(|e| (e.id, vocab.category_index(&e.category).unwrap()))
        .collect();
    let cfg = config(ds.as_ref());
    let s = sample(video.as_ref(), 0, &cfg, &class_of).unwrap();
    let n = s.voxels.sites.len();
    assert!(n > 100 && !s.instances.is_empty(), "{n} sites");
    assert_eq!(s.voxels.point_site.len(), s.point_entity.len());
    for (k, inst) in s.instances.iter().enumerate() {
        assert!(cfg.things[inst.class], "instances are things");
        let mut c = [0f64; 3];
        for &site in &inst.sites {
            assert_eq!(s.instance[site as usize], k as u32);
            assert_eq!(s.class[site as usize], inst.class as u32);
            let p = s.position(site as usize);
            let o = s.offset_target(site as usize);
            for a in 0..3 {
                assert!((p[a] + o[a] - inst.centroid[a]).abs() < 1e-5);
                c[a] += p[a] as f64 / inst.sites.len() as f64;
            }
            let h = s.heat_target(site as usize);
            assert!(h > 0.0 && h <= 1.0);
        }
        for (ca, &ia) in c.iter().zip(&inst.centroid) {
            assert!((ca - ia as f64).abs() < 1e-5, "the centroid is the mean");
        }
    }
    // Stuff and void sites have no instance, no offset and no heat.
    for i in 0..n {
        if s.instance[i] == NONE {
            assert_eq!(s.offset_target(i), [0.0; 3]);
            assert_eq!(s.heat_target(i), 0.0);
            assert!(s.class[i] == NONE || !cfg.things[s.class[i] as usize]);
        }
    }
}

#[test]
fn training_is_deterministic_lowers_the_loss_and_writes_point_graphs() {
    let d = tempfile::tempdir().unwrap();
    let ds = dataset(&d.path().join("data"), 4, 6);
    let (train, val) =
        psg4d_data::splits::train_and_val(ds.as_ref(), &d.path().join("data")).unwrap();
    let cfg = config(ds.as_ref());
    let tcfg = short_run(3, 2, CloudTrainConfig::default().optim.lr);
    let run = |out: &std::path::Path| {
        let mut losses = Vec::new();
        train_cloud(
            ds.as_ref(),
            &cfg,
            &tcfg,
            &train,
            &val,
            out,
            false,
            None,
            None,
            &candle_core::Device::Cpu,
            &mut |e| {
                if let Event::Epoch(m) = e {
                    losses.push(m.loss);
                }
            },
        )
        .unwrap();
        losses
    };
    let (a, b) = (d.path().join("a"), d.path().join("b"));
    let la = run(&a);
    assert_eq!(la.len(), 3);
    assert!(la[2] < la[0], "loss {la:?}");
    run(&b);
    let bytes = |p: &std::path::Path| std::fs::read(p.join("model.safetensors")).unwrap();
    assert_eq!(bytes(&a), bytes(&b), "same seed, same weights");

    let (model, t) = load_cloud_model(&a, &candle_core::Device::Cpu).unwrap();
    let video = ds.video(&val[0]).unwrap();
    let (g, tracks) = segment_cloud_video(
        &model,
        video.as_ref(),
        ds.vocabulary(),
        &t.tracker,
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(g.modality, psg4d_core::Modality::Points);
    assert_eq!(tracks.len(), g.entities.len());
    // Masks index the frame's cloud, and no point is in two entities.
    for f in 0..g.num_frames {
        let cloud = psg4d_model::cloud::data::frame_points(video.as_ref(), f, &model.cfg).unwrap();
        let mut seen = vec![false; cloud.len()];
        for e in &g.entities {
            if let Some(psg4d_core::Mask::Points(m)) = e.tube.get(f) {
                for &i in m.indices() {
                    assert!(!seen[i as usize], "point {i} of frame {f} twice");
                    seen[i as usize] = true;
                }
            }
        }
    }
    // A point model where an RGB-D one is needed, and the reverse.
    let e = psg4d_model::stage1::segment::load_model(&a, &candle_core::Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(e.ends_with("format: expected \"psg4d-seg-run\", found \"psg4d-cloud-run\" (a point-cloud stage-1 model where a stage-1 model is needed)"), "{e}");
}

#[test]
fn bad_input_is_an_error_that_names_the_problem() {
    let d = tempfile::tempdir().unwrap();
    let ds = dataset(d.path(), 1, 2);
    let mut cfg = config(ds.as_ref());
    let (train, val) = (ds.video_ids(), ds.video_ids());
    let tcfg = CloudTrainConfig::default();
    let out = d.path().join("run");
    cfg.voxel_size = 0.0;
    let e = train_cloud(
        ds.as_ref(),
        &cfg,
        &tcfg,
        &train,
        &val,
        &out,
        false,
        None,
        None,
        &candle_core::Device::Cpu,
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert_eq!(
        e,
        "point model config: voxel_size: expected a positive number of metres, got 0"
    );
    cfg.voxel_size = 0.04;
    // A depth limit below every depth: the frame has no usable point.
    cfg.max_depth = 0.01;
    let video = ds.video(&train[0]).unwrap();
    let e = sample(video.as_ref(), 0, &cfg, &HashMap::new())
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        format!("video {}, frame 0: no point has a depth in (0, 0.01 m) (max_depth); the frame has no depth the point model can use", train[0])
    );
    cfg.max_depth = 4.0;
    cfg.max_voxels = 10;
    let e = sample(video.as_ref(), 0, &cfg, &HashMap::new())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("exceed max_voxels 10 (raise max_voxels or voxel_size)"),
        "{e}"
    );
    // An RGB-D model where a point model is needed.
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(
        out.join("config.json"),
        r#"{"format": "psg4d-seg-run", "version": 1}"#,
    )
    .unwrap();
    let e = load_cloud_model(&out, &candle_core::Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(e.ends_with("format: expected \"psg4d-cloud-run\", found \"psg4d-seg-run\" (a stage-1 model where a point-cloud stage-1 model is needed)"), "{e}");
}

#[test]
fn init_starts_from_a_cloud_models_weights_and_refuses_another_architecture() {
    let d = tempfile::tempdir().unwrap();
    let ds = dataset(&d.path().join("data"), 2, 3);
    let (train, val) =
        psg4d_data::splits::train_and_val(ds.as_ref(), &d.path().join("data")).unwrap();
    let cfg = config(ds.as_ref());
    let tcfg = |lr: f64| short_run(1, 1, lr);
    let run =
        |out: &std::path::Path, cfg: &CloudConfig, lr: f64, init: Option<&std::path::Path>| {
            train_cloud(
                ds.as_ref(),
                cfg,
                &tcfg(lr),
                &train,
                &val,
                out,
                false,
                None,
                init,
                &candle_core::Device::Cpu,
                &mut |_| {},
            )
            .map(|_| ())
        };
    let (first, second) = (d.path().join("first"), d.path().join("second"));
    run(&first, &cfg, CloudTrainConfig::default().optim.lr, None).unwrap();
    // With a zero learning rate, fine-tuning keeps the loaded weights
    // (batch norm's running statistics still move).
    run(&second, &cfg, 0.0, Some(&first)).unwrap();
    let load = |p: &std::path::Path| {
        candle_core::safetensors::load(p.join("model.safetensors"), &candle_core::Device::Cpu)
            .unwrap()
    };
    let (a, b) = (load(&first), load(&second));
    assert_eq!(a.len(), b.len());
    let learned: Vec<&String> = a.keys().filter(|k| !k.contains("running_")).collect();
    assert!(learned.len() > 20, "{}", learned.len());
    let values = |t: &candle_core::Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    for k in learned {
        assert_eq!(values(&a[k]), values(&b[k]), "{k} changed");
    }
    let saved = std::fs::read_to_string(second.join("config.json")).unwrap();
    let saved: serde_json::Value = serde_json::from_str(&saved).unwrap();
    assert_eq!(saved["init"], first.display().to_string());
    // Another architecture, and a folder that is not a cloud model.
    let mut wider = cfg.clone();
    wider.mask_hidden += 8;
    let e = run(&d.path().join("third"), &wider, 0.0, Some(&first))
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        format!(
            "{}: model: --init needs the architecture being trained; differs in mask_hidden {} here, {} there",
            first.join("config.json").display(),
            wider.mask_hidden,
            cfg.mask_hidden
        )
    );
    let rgbd = d.path().join("rgbd");
    std::fs::create_dir_all(&rgbd).unwrap();
    std::fs::write(
        rgbd.join("config.json"),
        r#"{"format": "psg4d-seg-run", "version": 1}"#,
    )
    .unwrap();
    let e = run(&d.path().join("fourth"), &cfg, 0.0, Some(&rgbd))
        .unwrap_err()
        .to_string();
    assert!(e.ends_with("format: expected \"psg4d-cloud-run\", found \"psg4d-seg-run\" (a stage-1 model where a point-cloud stage-1 model is needed)"), "{e}");
}

#[test]
fn frames_without_depth_are_left_out_of_training_and_said_so() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("data");
    let ds = dataset(&root, 2, 3);
    let (train, val) = psg4d_data::splits::train_and_val(ds.as_ref(), &root).unwrap();
    // Frame 1 of the first training video: no depth reading anywhere (a
    // sensor outdoors with everything out of range).
    let video = ds.video(&train[0]).unwrap();
    let mut depth = video.depth(1).unwrap();
    depth.metres.iter_mut().for_each(|m| *m = 0.0);
    let dir = root.join(psg4d_data::native::video_dir_name(&train[0]));
    psg4d_data::native::write_frame(
        &dir,
        1,
        &video.rgb(1).unwrap(),
        &depth,
        &video.panoptic(1).unwrap(),
    )
    .unwrap();
    let ds = psg4d_data::open_dataset(&root, None).unwrap();
    let cfg = config(ds.as_ref());
    let (samples, empty) = psg4d_model::cloud::data::load(ds.as_ref(), &train, 1, &cfg).unwrap();
    assert_eq!(empty, vec![(train[0].clone(), 1)]);
    assert_eq!(samples.len(), 3 * train.len() - 1);
    let tcfg = short_run(1, 1, CloudTrainConfig::default().optim.lr);
    let mut notes = Vec::new();
    let train_once = |cfg: &CloudConfig, out: &str, notes: &mut Vec<String>| {
        train_cloud(
            ds.as_ref(),
            cfg,
            &tcfg,
            &train,
            &val,
            &d.path().join(out),
            false,
            None,
            None,
            &candle_core::Device::Cpu,
            &mut |e| {
                if let Event::Loaded { notes: n, .. } = e {
                    notes.extend(n);
                }
            },
        )
        .map(|_| ())
    };
    train_once(&cfg, "run", &mut notes).unwrap();
    assert_eq!(
        notes,
        [format!(
            "1 training frames left out: no depth in (0, 4 m) (max_depth), so their clouds are empty (the first: video {}, frame 1)",
            train[0]
        )]
    );
    // With nothing left, training stops with the reason.
    let mut none = cfg.clone();
    none.max_depth = 0.01;
    let e = train_once(&none, "run2", &mut Vec::new())
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "no training frame has a depth in (0, 0.01 m) (max_depth): every cloud is empty"
    );
}

#[test]
fn inverse_sqrt_class_weights_favour_rare_classes() {
    use psg4d_model::cloud::ClassWeights;
    use psg4d_model::sparse::{Sites, Voxels};
    let s = psg4d_model::cloud::data::CloudSample {
        voxels: Voxels {
            sites: Sites::new(vec![]).unwrap(),
            features: vec![],
            point_site: vec![],
            label: vec![],
            origin: [0.0; 3],
            voxel_size: 0.04,
        },
        // Four sites of class 0, one of class 1, one void, none of class 2.
        class: vec![0, 0, 0, 0, 1, NONE],
        instance: vec![NONE; 6],
        instances: vec![],
        point_entity: vec![],
    };
    let w = ClassWeights::InverseSqrt.weights(std::slice::from_ref(&s), 3);
    // √(5/4) : √5 = 1 : 2, scaled to a mean of 1 over the two present.
    for (a, b) in w.iter().zip([2.0 / 3.0, 4.0 / 3.0, 0.0]) {
        assert!((a - b).abs() < 1e-6, "{w:?}");
    }
    assert_eq!(ClassWeights::None.weights(&[s], 3), vec![1.0; 3]);
}

/// One network pass scores many tracker settings exactly as separate
/// passes do, and the settings matter: a start score above every
/// segment's starts no track.
#[test]
fn one_pass_scores_many_tracker_settings_as_separate_passes_do() {
    let d = tempfile::tempdir().unwrap();
    let ds = dataset(d.path(), 4, 5);
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/hoi_cloud_160");
    let (model, settings) = load_cloud_model(&dir, &candle_core::Device::Cpu).unwrap();
    let ids = ds.video_ids();
    let base = settings.tracker.clone();
    let trackers = [
        base.clone(),
        psg4d_model::TrackerConfig {
            reid_window: 0.0,
            max_age: 1,
            ..base.clone()
        },
        psg4d_model::TrackerConfig {
            start_score: 1.5,
            ..base.clone()
        },
    ];
    let mut seen = Vec::new();
    let (many, miou) = evaluate_cloud_trackers(&model, ds.as_ref(), &ids, &trackers, &mut |id| {
        seen.push(id.to_string())
    })
    .unwrap();
    assert_eq!(seen, ids);
    assert_eq!(many.len(), 3);
    for (t, got) in trackers.iter().zip(&many) {
        let (one, m) = evaluate_cloud(&model, ds.as_ref(), &ids, t).unwrap();
        assert_eq!(&one, got);
        assert_eq!(m, miou);
    }
    assert!(many[0].thing_recall() > 0.0, "{:?}", many[0]);
    assert_eq!(many[2].thing_recall(), 0.0);
}
