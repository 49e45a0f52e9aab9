//! Scenes v2: `hoi` tables dealt from the seed — test videos hold object
//! combinations no training video has, every category about as often as
//! the others — where v1's index windows repeat the training tables.

use psg4d_sim::{hoi::TABLE, Preset, Scenario, Scenes, SimConfig};
use std::collections::{BTreeMap, BTreeSet};

fn cfg(scenes: Scenes, videos: usize, seed: u64) -> SimConfig {
    SimConfig {
        preset: Preset::Hoi,
        videos,
        frames: 48,
        width: 160,
        height: 120,
        fps: 15.0,
        seed,
        splits: vec![
            ("train".into(), 0.7),
            ("val".into(), 0.15),
            ("test".into(), 0.15),
        ],
        scene: None,
        scene_every: None,
        sensor: None,
        scenes,
    }
}

/// `(split, the set of table categories)` of every video.
fn tables(c: &SimConfig) -> Vec<(String, BTreeSet<String>)> {
    c.plan()
        .into_iter()
        .map(|(split, i)| {
            let s = Scenario::new(c, &split, i);
            let set = s
                .entities()
                .iter()
                .filter(|e| TABLE.contains(&e.category.as_str()))
                .map(|e| e.category.clone())
                .collect();
            (split, set)
        })
        .collect()
}

/// How many test videos have a table no training video has.
fn novel_tests(t: &[(String, BTreeSet<String>)]) -> (usize, usize) {
    let train: BTreeSet<&BTreeSet<String>> = t
        .iter()
        .filter(|(s, _)| s == "train")
        .map(|(_, x)| x)
        .collect();
    let test: Vec<&BTreeSet<String>> = t
        .iter()
        .filter(|(s, _)| s == "test")
        .map(|(_, x)| x)
        .collect();
    (
        test.iter().filter(|x| !train.contains(*x)).count(),
        test.len(),
    )
}

#[test]
fn v2_tables_are_new_combinations_with_balanced_categories() {
    let c = cfg(Scenes::V2, 100, 7);
    let t = tables(&c);
    let (novel, tests) = novel_tests(&t);
    assert_eq!(tests, 15);
    assert_eq!(
        novel, tests,
        "every v2 test table is a combination no training video has"
    );
    // Every category within ±15 % of the mean count over the 100 videos.
    let mut count: BTreeMap<&str, usize> = TABLE.iter().map(|c| (*c, 0)).collect();
    for (_, set) in &t {
        for c in set {
            *count.get_mut(c.as_str()).unwrap() += 1;
        }
    }
    let mean = count.values().sum::<usize>() as f64 / TABLE.len() as f64;
    for (c, n) in &count {
        let off = (*n as f64 - mean).abs() / mean;
        assert!(
            off <= 0.15,
            "{c}: {n} tables, {:.0} % off the mean {mean:.1}",
            100.0 * off
        );
    }
    // 3 to 8 objects dealt per table (a large one may not fit and is left out).
    assert!(t.iter().all(|(_, s)| (1..=8).contains(&s.len())), "{t:?}");
    assert!(t.iter().any(|(_, s)| s.len() >= 7) && t.iter().any(|(_, s)| s.len() <= 3));
    // The same seed deals the same tables; another seed others.
    assert_eq!(tables(&c), t);
    assert_ne!(tables(&cfg(Scenes::V2, 100, 8)), t);
}

/// The measured problem v2 fixes: under v1 most test tables repeat a
/// training table's object set.
#[test]
fn v1_test_tables_repeat_training_tables() {
    let (novel, tests) = novel_tests(&tables(&cfg(Scenes::V1, 100, 7)));
    assert_eq!(tests, 15);
    assert!(
        novel * 2 < tests,
        "{novel} of {tests} v1 test tables are new"
    );
}
