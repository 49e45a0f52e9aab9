//! The frozen benchmark: regenerated from scratch, every set of both
//! presets must have the digest it was frozen with.

use psg4d_sim::benchmark::{self, SETS};
use psg4d_sim::{Preset, Scenes};

#[test]
fn psg4d_sim_v1_regenerates_to_its_frozen_digests() {
    for preset in [Preset::Hoi, Preset::Gta] {
        let dir = tempfile::tempdir().unwrap();
        let written = benchmark::write(preset, dir.path(), &psg4d_data::Silent).unwrap();
        assert_eq!(written.len(), SETS.len());
        for w in &written {
            assert_eq!(
                w.digest,
                benchmark::frozen(preset, &w.set),
                "{} {}",
                preset.name(),
                w.set.name
            );
        }
        let m: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join(benchmark::MANIFEST)).unwrap())
                .unwrap();
        assert_eq!(m["benchmark"], "psg4d-sim-v1");
        let names: Vec<&str> = m["sets"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["name"].as_str().unwrap())
            .collect();
        assert_eq!(
            names,
            [
                "in-distribution",
                "novel-compositions",
                "novel-appearance",
                "realistic-sensor",
                "novel-compositions-sensor"
            ]
        );
        assert!(m["sets"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s["frozen"] == true));
        // One bit changed in one file: writing again (resuming) skips every
        // finished video but sees the digest change, and refuses.
        let file = dir.path().join(format!(
            "realistic-sensor/{}_test_0003/depth/000000.png",
            preset.name()
        ));
        let mut bytes = std::fs::read(&file).unwrap();
        let k = bytes.len() - 20;
        bytes[k] ^= 1;
        std::fs::write(&file, bytes).unwrap();
        let err = benchmark::write(preset, dir.path(), &psg4d_data::Silent)
            .unwrap_err()
            .to_string();
        let set = dir.path().join("realistic-sensor");
        let expected = format!(
            "{}: set realistic-sensor has SHA-256 {} where psg4d-sim-v1 froze {}: \
             this build's simulator no longer writes the frozen benchmark",
            set.display(),
            benchmark::digest(&set).unwrap(),
            benchmark::frozen(preset, &SETS[3])
        );
        assert_eq!(err, expected);
    }
}

#[test]
fn benchmark_sets_shift_one_thing_each() {
    let c: Vec<_> = SETS
        .iter()
        .map(|s| benchmark::config(Preset::Hoi, s))
        .collect();
    assert_eq!(
        c.iter().map(|c| c.scenes).collect::<Vec<_>>(),
        [
            Scenes::V1,
            Scenes::V2Compositions,
            Scenes::V2Appearance,
            Scenes::V1,
            Scenes::V2Compositions
        ]
    );
    assert_eq!(
        c.iter().map(|c| c.sensors.len()).collect::<Vec<_>>(),
        [0, 0, 0, 3, 3]
    );
    // Seeds distinct from each other and from every training seed (< 1000).
    let seeds: Vec<u64> = c.iter().map(|c| c.seed).collect();
    assert_eq!(seeds, [7001, 7002, 7003, 7004, 7005]);
    assert!(c.iter().all(|c| c.splits == [("test".to_string(), 1.0)]));
}
