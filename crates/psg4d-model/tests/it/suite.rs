//! `psg4d bench suite` on a two-set benchmark of tiny simulated videos and
//! an untrained pipeline: one row per set and an `all` row whose counts
//! are the sets' added up, relation columns under the three protocols, and
//! a set whose files did not match its frozen digest refused; a cloud
//! stage 1 scored against the truth in point masks of the same clouds.

use psg4d_model::bench::suite::{suite, PROTOCOLS};
use psg4d_model::relation::{infer::RelInferConfig, RelConfig, RelVariant};
use psg4d_model::stage1::config::{PixelDecoderKind, ResNetDepth, SegConfig};
use psg4d_sim::{write::OutLayout, Preset, Scenes, SimConfig};
use std::path::Path;

fn set(dir: &Path, seed: u64, scenes: Scenes) {
    let cfg = SimConfig {
        preset: Preset::Hoi,
        videos: 2,
        frames: 4,
        width: 64,
        height: 48,
        fps: 15.0,
        seed,
        splits: vec![("test".into(), 1.0)],
        scene: None,
        scene_every: None,
        sensor: None,
        sensors: Vec::new(),
        scenes,
    };
    psg4d_sim::simulate(&cfg, OutLayout::Native, dir, &psg4d_data::Silent).unwrap();
}

fn manifest(dir: &Path, frozen: bool) {
    let m = serde_json::json!({
        "benchmark": "tiny",
        "sets": [{"name": "a", "frozen": true}, {"name": "b", "frozen": frozen}],
    });
    std::fs::write(dir.join("benchmark.json"), m.to_string()).unwrap();
}

fn pipeline(dir: &Path, vocab: &psg4d_core::Vocabulary) {
    let classes = vocab.num_categories();
    let seg = SegConfig {
        name: "tiny".into(),
        depth: ResNetDepth::R18,
        width: 0.125,
        use_depth: true,
        pixel_decoder: PixelDecoderKind::Fpn,
        encoder_layers: 0,
        hidden_dim: 32,
        num_queries: 8,
        decoder_layers: 1,
        heads: 2,
        ffn_dim: 32,
        num_classes: classes,
        input_size: [48, 64],
        max_depth: 4.0,
    };
    let mut settings = psg4d_model::stage1::TrainConfig::default();
    settings.panoptic.score = 0.0;
    settings.panoptic.overlap = 0.0;
    settings.tracker.start_score = 0.0;
    let rel = RelConfig::new(RelVariant::Full, 32, classes, vocab.predicates().len());
    psg4d_model::pipeline::write_untrained(
        dir,
        &seg,
        &settings,
        &rel,
        &RelInferConfig::default(),
        vocab,
        0,
        &psg4d_model::Device::Cpu,
    )
    .unwrap();
}

/// Two sets of two videos (v1 and v2 scenes) with a manifest that says
/// both are frozen, in a temporary folder; and set `a` opened.
fn tiny_benchmark() -> (
    tempfile::TempDir,
    std::path::PathBuf,
    Box<dyn psg4d_data::Dataset>,
) {
    let d = tempfile::tempdir().unwrap();
    let bench = d.path().join("bench");
    set(&bench.join("a"), 1, Scenes::V1);
    set(&bench.join("b"), 2, Scenes::V2);
    manifest(&bench, true);
    let ds = psg4d_data::open_dataset(&bench.join("a"), None).unwrap();
    (d, bench, ds)
}

#[test]
fn suite_scores_every_set_and_pools_them() {
    let (d, bench, ds) = tiny_benchmark();
    let model = d.path().join("model");
    pipeline(&model, ds.vocabulary());
    let mut events = Vec::new();
    let s = suite(&model, &bench, &psg4d_model::Device::Cpu, &mut |e| {
        use psg4d_model::bench::suite::SuiteEvent as E;
        match e {
            E::Set { name, videos } => events.push(format!("{name}:{videos}")),
            E::Video(id) => events.push(id.to_string()),
            E::Frame => {}
        }
    })
    .unwrap();
    assert_eq!(
        events,
        [
            "a:2",
            "hoi_test_0000",
            "hoi_test_0001",
            "b:2",
            "hoi_test_0000",
            "hoi_test_0001"
        ]
    );
    assert_eq!(s.benchmark, "tiny");
    let names: Vec<&str> = s.rows.iter().map(|r| r.set.as_str()).collect();
    assert_eq!(names, ["a", "b", "all"]);
    assert_eq!(s.rows[2].videos, 4);
    assert_eq!(s.rows[2].stage1.videos, 4);
    // The pooled counts are the sets' added up.
    for (name, c) in &s.rows[2].stage1.categories {
        let part = |r: usize| {
            s.rows[r]
                .stage1
                .categories
                .get(name)
                .map(|c| c.frame.clone())
        };
        let (a, b) = (part(0).unwrap_or_default(), part(1).unwrap_or_default());
        assert_eq!(c.frame.tp, a.tp + b.tp, "{name}");
        assert_eq!(c.frame.fn_, a.fn_ + b.fn_, "{name}");
        assert_eq!(c.frame.fp, a.fp + b.fp, "{name}");
    }
    let t = &s.rows[2].stage1.tracks;
    assert_eq!(
        t.gt_detections,
        s.rows[0].stage1.tracks.gt_detections + s.rows[1].stage1.tracks.gt_detections
    );
    for r in &s.rows {
        assert_eq!(
            r.recall.iter().map(|x| x.protocol).collect::<Vec<_>>(),
            PROTOCOLS
        );
        assert_eq!(r.recall[0].videos.len(), r.videos);
    }
    assert_eq!(
        s.rows[2].recall[0].ground_truth_relations(),
        s.rows[0].recall[0].ground_truth_relations() + s.rows[1].recall[0].ground_truth_relations()
    );
    let head = s.markdown.lines().nth(2).unwrap();
    assert_eq!(
        head,
        "| set | videos | PQ | things | stuff | VPQ | IDF1 | HOTA | thing recall | lowest thing class | R/mR@20 psg4d | R/mR@20 pvsg | R/mR@20 vidvrd |"
    );
    assert_eq!(s.json["rows"].as_array().unwrap().len(), 3);
    assert_eq!(s.json["rows"][2]["set"], "all");

    // A set that did not reproduce its frozen digest is refused.
    manifest(&bench, false);
    let err = suite(&model, &bench, &psg4d_model::Device::Cpu, &mut |_| {})
        .err()
        .unwrap()
        .to_string();
    assert_eq!(
        err,
        format!(
            "{}: sets[1] (b): its files do not have the digest tiny was frozen with; write the benchmark again with a build that reproduces it",
            bench.join("benchmark.json").display()
        )
    );
}

/// An untrained cloud stage-1 folder (seeded weights).
fn cloud_model(dir: &Path, vocab: &psg4d_core::Vocabulary) {
    use candle_nn::{VarBuilder, VarMap};
    let things = (0..vocab.num_categories())
        .map(|c| vocab.is_thing(vocab.category_name(c).unwrap()))
        .collect();
    let cfg = psg4d_model::cloud::CloudConfig::cpu_small(vocab.num_categories(), things);
    std::fs::create_dir_all(dir).unwrap();
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, candle_core::DType::F32, &psg4d_model::Device::Cpu);
    psg4d_model::cloud::model::CloudModel::new(&cfg, vb).unwrap();
    psg4d_model::init::seeded_init(&vm, 3).unwrap();
    vm.save(dir.join("model.safetensors")).unwrap();
    let c =
        serde_json::json!({"format": "psg4d-cloud-run", "version": 1, "model": cfg, "train": {}});
    std::fs::write(dir.join("config.json"), c.to_string()).unwrap();
}

#[test]
fn a_cloud_stage1_is_scored_on_point_masks_of_the_same_clouds() {
    use psg4d_model::tubes::TubeMaker;
    let (d, bench, ds) = tiny_benchmark();
    let model = d.path().join("cloud");
    cloud_model(&model, ds.vocabulary());
    let s = suite(&model, &bench, &psg4d_model::Device::Cpu, &mut |_| {}).unwrap();
    assert!(s.rows.iter().all(|r| r.recall.is_empty()), "stage 1 only");

    // The oracle: the same model's tracks and the point truth, scored
    // directly by psg4d-eval, set by set.
    let stage = psg4d_model::pipeline::FrontEnd::load(&model, &psg4d_model::Device::Cpu).unwrap();
    let mut detections = 0;
    for (r, name) in ["a", "b"].iter().enumerate() {
        let ds = psg4d_data::open_dataset(&bench.join(name), None).unwrap();
        let (mut gt, mut pred) = (
            std::collections::BTreeMap::new(),
            std::collections::BTreeMap::new(),
        );
        for id in ds.video_ids() {
            let video = ds.video(&id).unwrap();
            let truth = stage.ground_truth(ds.as_ref(), &id).unwrap();
            assert_eq!(truth.modality, psg4d_core::Modality::Points);
            pred.insert(
                id.clone(),
                stage
                    .track(video.as_ref(), ds.vocabulary(), &mut |_| {})
                    .unwrap()
                    .0,
            );
            gt.insert(id.clone(), truth);
        }
        let opts = psg4d_eval::RunOptions {
            protocol: psg4d_eval::Protocol::Psg4d,
            k: psg4d_eval::Protocol::Psg4d.default_k(),
            shard: None,
        };
        let want = psg4d_eval::run(&gt, &pred, &opts, &|| {}).unwrap();
        let want = psg4d_eval::Stage1Summary::from_videos(want.stage1.iter());
        assert_eq!(s.rows[r].stage1.to_json(), want.to_json(), "set {name}");
        assert!(want.tracks.gt_detections > 0);
        detections += want.tracks.gt_detections;
    }
    assert_eq!(s.rows[2].stage1.tracks.gt_detections, detections);
}
