//! Stage 1's streamed training frames on simulated data: crops with scale
//! jitter, repeat factors counted from the panoptic maps, and a frame that
//! cannot be read during training named in the error.

use psg4d_model::engine::OptimConfig;
use psg4d_model::engine::Rng;
use psg4d_model::stage1::data::{class_map, frame_sample, Crop};
use psg4d_model::stage1::stream::{FrameIndex, FrameLoader};
use psg4d_model::stage1::{train_seg, SegConfig, SegRun, TrainConfig};
use psg4d_sim::{write::OutLayout, Preset, SimConfig};
use std::collections::BTreeSet;

fn simulate(dir: &std::path::Path) -> Box<dyn psg4d_data::Dataset> {
    let cfg = SimConfig {
        preset: Preset::Hoi,
        videos: 3,
        frames: 4,
        width: 80,
        height: 60,
        fps: 15.0,
        seed: 8,
        splits: vec![("train".into(), 1.0)],
        scene: None,
        scene_every: None,
        sensor: None,
        sensors: Vec::new(),
        scenes: Default::default(),
    };
    psg4d_sim::simulate(&cfg, OutLayout::Native, dir, &psg4d_data::Silent).unwrap();
    psg4d_data::open_dataset(dir, None).unwrap()
}

fn tiny(num_classes: usize) -> SegConfig {
    let mut cfg = SegConfig::cpu_small(num_classes);
    cfg.width = 0.125;
    cfg.hidden_dim = 32;
    cfg.num_queries = 8;
    cfg.decoder_layers = 1;
    cfg.heads = 2;
    cfg.ffn_dim = 32;
    cfg.input_size = [60, 80];
    cfg
}

#[test]
fn crops_at_scale_one_equal_the_whole_frame_and_padding_is_empty() {
    let d = tempfile::tempdir().unwrap();
    let ds = simulate(d.path());
    let id = &ds.splits()["train"][0];
    let video = ds.video(id).unwrap();
    let class = class_map(ds.as_ref(), id).unwrap();
    let cfg = tiny(ds.vocabulary().num_categories());
    for full in [false, true] {
        let whole = frame_sample(video.as_ref(), &class, 2, &cfg, full, None).unwrap();
        let same = Crop {
            scale: 1.0,
            offset: [0, 0],
        };
        let crop = frame_sample(video.as_ref(), &class, 2, &cfg, full, Some(same)).unwrap();
        assert_eq!(crop.rgb, whole.rgb);
        assert_eq!(crop.depth, whole.depth);
        assert_eq!(crop.labels, whole.labels);
        assert_eq!(crop.masks, whole.masks);
    }
    // Half size, placed 10 rows down and 20 columns right: the frame lands
    // in rows 10..40, columns 20..60 of the 60×80 input.
    let half = Crop {
        scale: 0.5,
        offset: [-10, -20],
    };
    let s = frame_sample(video.as_ref(), &class, 2, &cfg, true, Some(half)).unwrap();
    let n = 60 * 80;
    let inside = |i: usize| (10..40).contains(&(i / 80)) && (20..60).contains(&(i % 80));
    for i in 0..n {
        let valid = s.depth[n + i];
        let covered: f32 = (0..s.labels.len()).map(|k| s.masks[k * n + i]).sum();
        if inside(i) {
            assert_eq!(valid, 1.0, "pixel {i}: the simulator's depth is dense");
            assert_eq!(covered, 1.0, "pixel {i}: one segment per pixel inside");
        } else {
            assert_eq!((valid, covered), (0.0, 0.0), "pixel {i} is padding");
            assert_eq!([s.rgb[i], s.rgb[n + i], s.rgb[2 * n + i]], [0.0; 3]);
        }
    }
    // Twice the size: a segment covers about four times its pixels, seen
    // through a window a quarter of the resized frame.
    let whole = frame_sample(video.as_ref(), &class, 2, &cfg, true, None).unwrap();
    let double = Crop {
        scale: 2.0,
        offset: [30, 40],
    };
    let z = frame_sample(video.as_ref(), &class, 2, &cfg, true, Some(double)).unwrap();
    let area = |s: &psg4d_model::stage1::data::Sample, id: u32| -> f32 {
        let k = s.ids.iter().position(|&e| e == id).unwrap();
        s.masks[k * n..(k + 1) * n].iter().sum()
    };
    let centre: BTreeSet<u32> = z.ids.iter().copied().collect();
    let mut compared = 0;
    for &e in &centre {
        // Segments inside the central window of the original frame (rows
        // 15..45, columns 20..60) keep 4× their area there.
        let k = whole.ids.iter().position(|&x| x == e).unwrap();
        let m = &whole.masks[k * n..(k + 1) * n];
        let total: f32 = m.iter().sum();
        let central: f32 = (0..n)
            .filter(|&i| (15..45).contains(&(i / 80)) && (20..60).contains(&(i % 80)))
            .map(|i| m[i])
            .sum();
        if total > 0.0 && central == total {
            assert_eq!(area(&z, e), 4.0 * total, "segment {e}");
            compared += 1;
        }
    }
    assert!(compared > 0, "no segment lies inside the central window");
}

#[test]
fn drawn_crops_stay_in_range() {
    let mut rng = Rng::new(4);
    for _ in 0..2000 {
        let c = Crop::draw([60, 80], [0.5, 2.0], &mut || rng.f());
        assert!((0.5..=2.0).contains(&c.scale));
        let [rh, rw] = c.resized([60, 80]);
        for (o, (r, s)) in c.offset.iter().zip([(rh, 60i64), (rw, 80)]) {
            let slack = r as i64 - s;
            let (lo, hi) = if slack >= 0 { (0, slack) } else { (slack, 0) };
            assert!((lo..=hi).contains(o), "offset {o} outside {lo}..={hi}");
        }
    }
}

#[test]
fn crop_prob_mixes_whole_frames_and_crops() {
    let d = tempfile::tempdir().unwrap();
    let ds = simulate(d.path());
    let ids = ds.splits()["train"].clone();
    let index = std::sync::Arc::new(FrameIndex::build(ds.as_ref(), &ids, 1, None).unwrap());
    let cfg = tiny(ds.vocabulary().num_categories());
    let loader = |crop_prob| FrameLoader {
        ds: ds.as_ref(),
        index: index.clone(),
        cfg: &cfg,
        full: true,
        crop_scale: Some([0.5, 2.0]),
        crop_prob,
        seed: 3,
    };
    let (mixed, always) = (loader(Some(0.5)), loader(None));
    let id = &ids[0];
    let video = ds.video(id).unwrap();
    let class = class_map(ds.as_ref(), id).unwrap();
    let whole = frame_sample(video.as_ref(), &class, 1, &cfg, true, None).unwrap();
    let frame = (0..index.frames())
        .find(|&f| index.frame(f) == (id.as_str(), 1))
        .unwrap();
    let (mut kept, mut cropped, mut always_whole) = (0, 0, 0);
    for k in 0..64 {
        let mut a = Rng::new(k);
        let mut b = Rng::new(k);
        let s = mixed.sample(frame, &mut a).unwrap();
        // A whole frame is the uncropped sample exactly.
        if s.rgb == whole.rgb && s.masks == whole.masks {
            kept += 1;
        } else {
            cropped += 1;
        }
        let c = always.sample(frame, &mut b).unwrap();
        always_whole += usize::from(c.rgb == whole.rgb);
    }
    // The first draw of each stream decides: a whole frame exactly when
    // it is ≥ 0.5 (a crop at scale 1, offset 0 would equal the whole
    // frame too, but the scales are continuous).
    let want = (0..64).filter(|&k| Rng::new(k).f() >= 0.5).count();
    assert_eq!((kept, cropped), (want, 64 - want));
    assert!((16..=48).contains(&want), "{want} whole frames of 64");
    assert_eq!(always_whole, 0);
    let bad = TrainConfig {
        crop_prob: Some(0.0),
        crop_scale: Some([0.5, 1.5]),
        ..TrainConfig::default()
    };
    assert_eq!(
        bad.check().unwrap_err().to_string(),
        "train.crop_prob: expected a probability in (0, 1], got 0"
    );
    let alone = TrainConfig {
        crop_prob: Some(0.5),
        ..TrainConfig::default()
    };
    assert_eq!(
        alone.check().unwrap_err().to_string(),
        "train.crop_prob: needs train.crop_scale (the crops' scale range)"
    );
}

#[test]
fn batch_splits_must_be_between_one_and_the_batch_size() {
    for (n, ok) in [(0, false), (1, true), (4, true), (5, false)] {
        let c = TrainConfig {
            optim: OptimConfig {
                batch_size: Some(4),
                ..TrainConfig::default().optim
            },
            batch_splits: Some(n),
            ..TrainConfig::default()
        };
        match c.check() {
            Ok(()) => assert!(ok, "{n} parts accepted"),
            Err(e) => {
                assert!(!ok, "{n} parts refused");
                assert_eq!(
                    e.to_string(),
                    format!("train.batch_splits: expected 1 to batch_size (4) parts, got {n}")
                );
            }
        }
    }
}

#[test]
fn repeat_factors_come_from_the_categories_each_frame_shows() {
    let d = tempfile::tempdir().unwrap();
    let ds = simulate(d.path());
    let ids = ds.splits()["train"].clone();
    let ix = FrameIndex::build(ds.as_ref(), &ids, 2, Some(0.6)).unwrap();
    assert_eq!(ix.frames(), 6);
    // Count by hand: frames 0 and 2 of each video.
    let vocab = ds.vocabulary();
    let mut count = vec![0usize; vocab.num_categories()];
    for id in &ids {
        let class = class_map(ds.as_ref(), id).unwrap();
        let video = ds.video(id).unwrap();
        for t in [0, 2] {
            let shown: BTreeSet<usize> = video
                .panoptic(t)
                .unwrap()
                .ids
                .iter()
                .filter_map(|v| class.get(v).copied())
                .collect();
            for c in shown {
                count[c] += 1;
            }
        }
    }
    let cats = ix.categories();
    assert_eq!(cats.len(), vocab.num_categories());
    for (c, cat) in cats.iter().enumerate() {
        assert_eq!(cat.category, vocab.category_name(c).unwrap());
        assert_eq!(cat.frames, count[c], "{}", cat.category);
        let want = if count[c] == 0 {
            1.0
        } else {
            (0.6 / (count[c] as f64 / 6.0)).sqrt().max(1.0)
        };
        assert_eq!(cat.repeat, want, "{}", cat.category);
    }
    assert!(cats.iter().any(|c| c.repeat > 1.0), "no rare category");
    assert!(ix.epoch_len() > 6);
}

#[test]
fn a_frame_that_cannot_be_read_during_training_is_named() {
    let d = tempfile::tempdir().unwrap();
    let ds = simulate(&d.path().join("data"));
    let ids = ds.splits()["train"].clone();
    let lost = d
        .path()
        .join("data")
        .join(&ids[1])
        .join("panoptic")
        .join("000002.png");
    std::fs::remove_file(&lost).unwrap();
    let cfg = tiny(ds.vocabulary().num_categories());
    let tcfg = TrainConfig {
        optim: OptimConfig {
            epochs: 1,
            batch_size: Some(2),
            ..TrainConfig::default().optim
        },
        frame_stride: 2,
        val_videos: 0,
        crop_scale: Some([0.5, 1.5]),
        ..TrainConfig::default()
    };
    let out = d.path().join("run");
    let run = SegRun {
        device: &candle_core::Device::Cpu,
        train_ids: &ids,
        val_ids: &[],
        out: &out,
        resume: false,
        stop_after: None,
        pretrained: None,
        init: None,
    };
    let err = match train_seg(ds.as_ref(), &cfg, &tcfg, &run, &mut |_| {}) {
        Ok(_) => panic!("trained without a panoptic frame"),
        Err(e) => e.to_string(),
    };
    assert!(err.contains(&lost.display().to_string()), "{err}");
    let bad = TrainConfig {
        crop_scale: Some([1.5, 0.5]),
        ..tcfg.clone()
    };
    let err = match train_seg(ds.as_ref(), &cfg, &bad, &run, &mut |_| {}) {
        Ok(_) => panic!("trained with an empty scale range"),
        Err(e) => e.to_string(),
    };
    assert_eq!(
        err,
        "train.crop_scale: expected [lo, hi] with 0 < lo <= hi, got [1.5, 0.5]"
    );
}
