//! The tracker on a simulated video: per-frame ground-truth segments with
//! noisy embeddings and missed detections are linked back into tubes, and
//! the stage-1 identity metrics score them.

use psg4d_core::Rng;
use psg4d_core::{Mask, SceneGraph4D};
use psg4d_model::{tracks_graph, Segment, Tracker, TrackerConfig};
use psg4d_sim::{run_video, Preset, SimConfig};

fn video() -> SceneGraph4D {
    let cfg = SimConfig {
        preset: Preset::Gta,
        videos: 1,
        frames: 40,
        width: 160,
        height: 120,
        fps: 15.0,
        seed: 9,
        splits: vec![("train".into(), 1.0)],
        scene: None,
        scene_every: None,
        sensor: None,
        sensors: Vec::new(),
        scenes: Default::default(),
    };
    run_video(&cfg, "train", 0, "v", &mut |_| Ok(())).unwrap()
}

#[test]
fn noisy_detections_become_tracks_with_high_idf1() {
    let gt = video();
    let mut rng = Rng::new(4);
    // A unit embedding per entity, plus per-frame noise; 10% of detections missed.
    let dim = 16;
    let base: Vec<Vec<f32>> = gt
        .entities
        .iter()
        .map(|_| (0..dim).map(|_| rng.normal() as f32).collect())
        .collect();
    let mut tracker = Tracker::new(TrackerConfig::default());
    for t in 0..gt.num_frames {
        let mut segs = Vec::new();
        for (k, e) in gt.entities.iter().enumerate() {
            let Some(Mask::Pixels(m)) = e.tube.get(t) else {
                continue;
            };
            if rng.chance(0.1) {
                continue;
            }
            let emb = base[k]
                .iter()
                .map(|v| v + 0.3 * rng.normal() as f32)
                .collect();
            segs.push(Segment {
                mask: m.clone(),
                category: e.category.clone(),
                score: 0.9,
                embedding: emb,
                centroid: None,
            });
        }
        tracker.step(t, segs);
    }
    let tracks = tracker.finish(gt.num_frames);
    let pred = tracks_graph(
        "v",
        gt.num_frames,
        gt.height,
        gt.width,
        gt.vocabulary.clone(),
        &tracks,
    );
    let s1 = psg4d_eval::stage1_video(&gt, Some(&pred)).unwrap();
    let j = psg4d_eval::Stage1Summary::from_videos([&s1]).to_json();
    let idf1 = j["tracks"]["IDF1"].as_f64().unwrap();
    let switches = j["tracks"]["id_switches"].as_u64().unwrap();
    println!(
        "IDF1 {idf1:.2}, ID switches {switches}, {} tracks for {} entities",
        tracks.len(),
        gt.entities.len()
    );
    assert!(
        idf1 >= 90.0,
        "IDF1 {idf1}, {} tracks for {} entities",
        tracks.len(),
        gt.entities.len()
    );
    assert!(switches <= 2, "{switches} ID switches");
    assert!(tracks.iter().all(|t| t.dim == dim));
}
