//! The hand-written config files (`configs/stage1/*.json`, a base plus
//! small overrides) resolve to exactly the settings the committed models
//! were trained with, as their run folders recorded them.

use psg4d_model::config_file;
use psg4d_model::engine::{RunFolder, RunKind};
use psg4d_model::stage1::{SegConfig, TrainConfig};
use std::path::Path;

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

#[test]
fn stage1_configs_reproduce_the_committed_models() {
    // (config file, model folder, categories of its data, --epochs given)
    for (file, model, classes, epochs) in [
        (
            "configs/stage1/hoi.json",
            "models/hoi_cpu_small",
            20,
            Some(16),
        ),
        (
            "configs/stage1/hoi_320.json",
            "models/hoi_cpu_small_320",
            20,
            None,
        ),
        (
            "configs/stage1/hoi_320_points.json",
            "models/hoi_points_320",
            20,
            None,
        ),
        (
            "configs/stage1/hoi_320_ft.json",
            "models/hoi_points_320_ft",
            20,
            Some(4),
        ),
        (
            "configs/stage1/demo_points.json",
            "models/demo/seg",
            31,
            Some(8),
        ),
        (
            "configs/stage1/gta_320_ft3.json",
            "models/gta_rgbd_320",
            31,
            Some(3),
        ),
    ] {
        let path = root().join(file);
        let f = config_file::read(&path).unwrap();
        let mcfg: SegConfig =
            config_file::section(&path, &f, "model", &SegConfig::cpu_small(classes)).unwrap();
        let mut tcfg: TrainConfig =
            config_file::section(&path, &f, "train", &TrainConfig::default()).unwrap();
        if let Some(e) = epochs {
            tcfg.epochs = e;
        }
        let run = RunFolder::expect(&root().join(model), RunKind::Seg).unwrap();
        assert_eq!(mcfg, run.section::<SegConfig>("model").unwrap(), "{file}");
        assert_eq!(tcfg, run.section::<TrainConfig>("train").unwrap(), "{file}");
    }
}

#[test]
fn every_config_file_resolves() {
    let dir = root().join("configs/stage1");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let path = e.unwrap().path();
        let f = config_file::read(&path).unwrap();
        let m: SegConfig =
            config_file::section(&path, &f, "model", &SegConfig::cpu_small(20)).unwrap();
        let _: TrainConfig =
            config_file::section(&path, &f, "train", &TrainConfig::default()).unwrap();
        assert!(!m.name.is_empty());
        n += 1;
    }
    assert_eq!(n, 12);
}

#[test]
fn the_point_configs_reproduce_the_committed_point_models() {
    use psg4d_model::points::{PointSegConfig, PointTrainConfig};
    // (config file, model folder, thing classes, stuff classes)
    for (file, model, things, stuff) in [
        ("configs/points/hoi.json", "models/hoi_points_dknet", 17, 3),
        ("configs/points/gta.json", "models/gta_points_dknet", 22, 9),
    ] {
        let path = root().join(file);
        let flags = (0..things + stuff).map(|c| c < things).collect();
        let (m, t) = config_file::model_and_train(
            Some(&path),
            PointSegConfig::cpu_small(things + stuff, flags),
            PointTrainConfig::default(),
        )
        .unwrap();
        let run = RunFolder::expect(&root().join(model), RunKind::Points).unwrap();
        assert_eq!(m, run.section::<PointSegConfig>("model").unwrap(), "{file}");
        assert_eq!(
            t,
            run.section::<PointTrainConfig>("train").unwrap(),
            "{file}"
        );
    }
}
