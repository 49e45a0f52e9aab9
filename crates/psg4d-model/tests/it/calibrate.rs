//! Calibration post-processes cached network outputs: for the model's own
//! thresholds it must score exactly what the direct path (network and
//! post-processing per frame, as validation and `psg4d segment` run it)
//! scores, and other thresholds must change the numbers.

use psg4d_model::stage1::calibrate::{calibrate, Grid};
use psg4d_model::stage1::train::{evaluate, seg_val};
use psg4d_model::stage1::{PanopticConfig, Stage1};
use psg4d_sim::{write::OutLayout, Preset, SimConfig};
use std::path::Path;

fn committed_model() -> Stage1 {
    Stage1::load(
        Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../models/hoi_rgbd_160"
        )),
        &candle_core::Device::Cpu,
    )
    .unwrap()
}

/// `videos` simulated `hoi` videos of `frames` frames at 160×120, all in
/// the val split (the folder lives as long as the returned guard).
fn val_videos(
    videos: usize,
    frames: u32,
    seed: u64,
) -> (tempfile::TempDir, Box<dyn psg4d_data::Dataset>) {
    let d = tempfile::tempdir().unwrap();
    let cfg = SimConfig {
        preset: Preset::Hoi,
        videos,
        frames,
        width: 160,
        height: 120,
        fps: 15.0,
        seed,
        splits: vec![("val".into(), 1.0)],
        scene: None,
        scene_every: None,
        sensor: None,
        sensors: Vec::new(),
        scenes: Default::default(),
    };
    psg4d_sim::simulate(&cfg, OutLayout::Native, d.path(), &psg4d_data::Silent).unwrap();
    let ds = psg4d_data::open_dataset(d.path(), None).unwrap();
    (d, ds)
}

#[test]
fn calibration_matches_the_direct_path_at_the_current_thresholds() {
    let stage1 = committed_model();
    let (_d, ds) = val_videos(2, 8, 5);
    let ids = ds.splits()["val"].clone();
    let current = stage1.settings.panoptic;
    let grid = Grid {
        scores: vec![current.score, 0.9],
        overlaps: vec![current.overlap],
        upsample: vec![current.upsample],
    };
    let mut seen = Vec::new();
    let trials = calibrate(
        &stage1.model,
        ds.as_ref(),
        &ids,
        &stage1.settings.tracker,
        &grid,
        &mut |id| seen.push(id.to_string()),
    )
    .unwrap();
    assert_eq!(seen, ids);
    assert_eq!(trials.len(), 2);
    assert_eq!(trials[0].panoptic, current);
    let direct = evaluate(
        &stage1.model,
        ds.as_ref(),
        &ids,
        &current,
        &stage1.settings.tracker,
    )
    .unwrap();
    assert_eq!(trials[0].scores.val, seg_val(&direct));
    // A stricter class score keeps fewer segments: other numbers.
    assert_eq!(
        trials[1].panoptic,
        PanopticConfig {
            score: 0.9,
            ..current
        }
    );
    assert_ne!(trials[1].scores.val, trials[0].scores.val);
    assert!(trials[1].scores.thing_recall <= trials[0].scores.thing_recall);
}

/// `Stage1::track` runs one frame per thread at a time; the scene graph and
/// the feature tubes are those of running the frames one after another.
#[test]
fn frames_at_once_give_the_frame_by_frame_result() {
    use psg4d_model::stage1::segment::frame_segments;
    use psg4d_model::tracker::Tracker;
    let stage1 = committed_model();
    let (_d, ds) = val_videos(1, 7, 8);
    let id = ds.splits()["val"][0].clone();
    let video = ds.video(&id).unwrap();
    let vocab = ds.vocabulary().clone();
    let mut order = Vec::new();
    let (g, tracks) = stage1
        .track(video.as_ref(), &vocab, &mut |t| order.push(t))
        .unwrap();
    assert_eq!(order, (0..7).collect::<Vec<u32>>());
    let mut tracker = Tracker::new(stage1.settings.tracker.clone());
    for t in 0..7 {
        let segs = frame_segments(
            &stage1.model,
            video.as_ref(),
            t,
            &vocab,
            &stage1.settings.panoptic,
        )
        .unwrap();
        tracker.step(t, segs);
    }
    let want = tracker.finish(7);
    assert!(!want.is_empty());
    assert_eq!(tracks.len(), want.len());
    for (a, b) in tracks.iter().zip(&want) {
        assert_eq!(a.features, b.features);
        assert_eq!(a.present, b.present);
        assert_eq!(
            serde_json::to_string(&a.entity).unwrap(),
            serde_json::to_string(&b.entity).unwrap()
        );
    }
    assert_eq!(g.entities.len(), want.len());
}
