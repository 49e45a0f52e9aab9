//! The hand-written config files (`configs/<model>.json`, one per shipped
//! model, with a `"base"` where it helps) resolve to exactly the settings
//! the committed models were trained with, as their run folders recorded
//! them, and every model's recorded name is its folder's name.

use psg4d_model::cloud::{CloudConfig, CloudTrainConfig};
use psg4d_model::config_file;
use psg4d_model::engine::{RunFolder, RunKind};
use psg4d_model::stage1::{SegConfig, TrainConfig};
use std::path::Path;

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

#[test]
fn stage1_configs_reproduce_the_committed_models() {
    // (model, categories of its data; the demo's stage 1 is in `seg/`)
    for (model, classes) in [
        ("hoi_rgbd_160", 20),
        ("hoi_rgbd_320", 20),
        ("demo", 31),
        ("hoi", 20),
        ("gta_rgbd_320", 31),
        ("gta_rgbd_320_v2", 31),
    ] {
        let path = root().join(format!("configs/{model}.json"));
        let f = config_file::read(&path).unwrap();
        let mcfg: SegConfig =
            config_file::section(&path, &f, "model", &SegConfig::cpu_small(classes)).unwrap();
        let tcfg: TrainConfig =
            config_file::section(&path, &f, "train", &TrainConfig::default()).unwrap();
        let folder = match model {
            "demo" | "hoi" => root().join("models").join(model).join("seg"),
            _ => root().join("models").join(model),
        };
        let run = RunFolder::expect(&folder, RunKind::Seg).unwrap();
        assert_eq!(mcfg, run.section::<SegConfig>("model").unwrap(), "{model}");
        assert_eq!(
            tcfg,
            run.section::<TrainConfig>("train").unwrap(),
            "{model}"
        );
        assert_eq!(mcfg.name, model);
    }
}

#[test]
fn the_cloud_configs_reproduce_the_committed_cloud_models() {
    // (model, thing classes, stuff classes)
    for (model, things, stuff) in [
        ("hoi_cloud_160", 17, 3),
        ("hoi_cloud_320_v2", 17, 3),
        ("gta_cloud_160", 22, 9),
        ("gta_cloud_320_v2", 22, 9),
        ("gta_cloud_320_mix", 22, 9),
    ] {
        let path = root().join(format!("configs/{model}.json"));
        let flags = (0..things + stuff).map(|c| c < things).collect();
        let (m, t) = config_file::model_and_train(
            Some(&path),
            CloudConfig::cpu_small(things + stuff, flags),
            CloudTrainConfig::default(),
        )
        .unwrap();
        let run = RunFolder::expect(&root().join("models").join(model), RunKind::Cloud).unwrap();
        assert_eq!(m, run.section::<CloudConfig>("model").unwrap(), "{model}");
        assert_eq!(
            t,
            run.section::<CloudTrainConfig>("train").unwrap(),
            "{model}"
        );
        assert_eq!(m.name, model);
    }
}

#[test]
fn every_shipped_model_has_exactly_one_config_file() {
    let mut models: Vec<String> = std::fs::read_dir(root().join("models"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| root().join("models").join(n).is_dir())
        .collect();
    models.sort();
    let mut configs: Vec<String> = std::fs::read_dir(root().join("configs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .map(|p| p.file_stem().unwrap().to_str().unwrap().to_string())
        .collect();
    configs.sort();
    assert_eq!(models, configs);
    assert_eq!(
        models,
        [
            "demo",
            "gta_cloud_160",
            "gta_cloud_320_mix",
            "gta_cloud_320_v2",
            "gta_rgbd_320",
            "gta_rgbd_320_v2",
            "hoi",
            "hoi_cloud_160",
            "hoi_cloud_320_v2",
            "hoi_rgbd_160",
            "hoi_rgbd_320"
        ]
    );
}
