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
        sensors: Vec::new(),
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

/// A video's field of view (degrees), ambient share, light colour and
/// light direction.
type Look = (f64, f32, [f32; 3], [f64; 3]);

/// v2 draws each `hoi` video's camera (field of view within 61–80°) and
/// light (direction, ambient share, colour); v1 keeps them fixed.
#[test]
fn v2_cameras_and_lights_vary_within_their_ranges() {
    let look = |scenes: Scenes| {
        let c = cfg(scenes, 20, 3);
        c.plan()
            .into_iter()
            .map(|(split, i)| {
                let mut s = Scenario::new(&c, &split, i);
                let k = s.frame(0).view.intrinsics;
                let fov = 2.0 * (0.5 * k.width as f64 / k.fx).atan().to_degrees();
                let l = s.light();
                (fov, l.ambient, l.colour, l.towards)
            })
            .collect::<Vec<_>>()
    };
    let v2 = look(Scenes::V2);
    assert!(v2.iter().all(|v| (61.0..=80.0).contains(&v.0)), "{v2:?}");
    assert!(v2.iter().all(|v| (0.25..=0.5).contains(&v.1)), "{v2:?}");
    let distinct = |f: &dyn Fn(&Look) -> String| v2.iter().map(f).collect::<BTreeSet<_>>().len();
    assert_eq!(
        distinct(&|v| format!("{:.6}", v.0)),
        20,
        "every camera its own"
    );
    assert_eq!(
        distinct(&|v| format!("{:?}", v.3)),
        20,
        "every light its own"
    );
    let v1 = look(Scenes::V1);
    assert!(v1.iter().all(|v| v == &v1[0]), "v1: one camera and light");
    assert!(
        (v1[0].0 - 69.6).abs() < 0.1,
        "v1's field of view {}",
        v1[0].0
    );
}

/// v2 `gta` videos each get their own focal length and light; v1's come
/// in two fixed cameras (outdoor, indoor) and one ambient share.
#[test]
fn v2_gta_cameras_and_lights_vary() {
    let looks = |scenes: Scenes| {
        let c = SimConfig {
            preset: Preset::Gta,
            ..cfg(scenes, 12, 5)
        };
        c.plan()
            .into_iter()
            .map(|(split, i)| {
                let mut s = Scenario::new(&c, &split, i);
                let fx = s.frame(0).view.intrinsics.fx;
                let l = s.light();
                (format!("{fx:.6}"), format!("{:?}{:?}", l.ambient, l.colour))
            })
            .collect::<Vec<_>>()
    };
    let count = |v: &[(String, String)], f: fn(&(String, String)) -> &String| {
        v.iter().map(f).collect::<BTreeSet<_>>().len()
    };
    let v2 = looks(Scenes::V2);
    assert_eq!(count(&v2, |x| &x.0), 12, "{v2:?}");
    assert_eq!(count(&v2, |x| &x.1), 12, "{v2:?}");
    let v1 = looks(Scenes::V1);
    assert!(
        count(&v1, |x| &x.0) <= 2 && count(&v1, |x| &x.1) == 1,
        "{v1:?}"
    );
}

/// The split knobs: v2-compositions deals the tables of v2 and keeps v1's
/// camera; v2-appearance keeps v1's tables and draws v2's camera (video 16
/// of 20 loses its stapler to a wider drawn bowl).
#[test]
fn v2_compositions_and_appearance_each_take_one_half_of_v2() {
    let (v1, v2) = (cfg(Scenes::V1, 20, 8), cfg(Scenes::V2, 20, 8));
    let comp = cfg(Scenes::V2Compositions, 20, 8);
    let look = cfg(Scenes::V2Appearance, 20, 8);
    // The same deal, except where drawn (or fixed) proportions leave a
    // dealt object no room on the table.
    let same = |a: &SimConfig, b: &SimConfig| {
        let (a, b) = (tables(a), tables(b));
        a.iter().zip(&b).filter(|(x, y)| x == y).count()
    };
    assert_eq!(same(&comp, &v2), 20);
    assert_eq!(same(&look, &v1), 19);
    assert_eq!(same(&v1, &v2), 0);
    // The focal length: fixed in v1, drawn per video in v2.
    let camera = |c: &SimConfig| -> Vec<u64> {
        c.plan()
            .into_iter()
            .map(|(split, i)| {
                let f = Scenario::new(c, &split, i).frame(0);
                f.view.intrinsics.fx.to_bits()
            })
            .collect()
    };
    assert_eq!(camera(&comp), camera(&v1));
    assert_eq!(camera(&v1).iter().collect::<BTreeSet<_>>().len(), 1);
    let drawn = camera(&look);
    assert_ne!(drawn, camera(&v1));
    assert_eq!(drawn.iter().collect::<BTreeSet<_>>().len(), drawn.len());
}

/// `--sensor mixed`: each video one of the three realistic models, drawn
/// from its own stream, all three used, the scene itself unchanged.
#[test]
fn mixed_sensor_draws_a_realistic_model_per_video_without_changing_scenes() {
    let mut c = cfg(Scenes::V2, 30, 3);
    c.sensors = psg4d_sim::sensor::parse_choice("mixed").unwrap().sensors;
    let models = psg4d_sim::sensor::mixed();
    let used: Vec<usize> = c
        .plan()
        .iter()
        .map(|(s, i)| {
            let m = c.sensor_for(s, *i).unwrap();
            models.iter().position(|x| x == m).unwrap()
        })
        .collect();
    for k in 0..3 {
        let n = used.iter().filter(|&&u| u == k).count();
        assert!((4..=16).contains(&n), "model {k} used {n} times of 30");
    }
    let plain = cfg(Scenes::V2, 30, 3);
    assert_eq!(tables(&c), tables(&plain));
    assert_eq!(plain.sensor_for("train", 0), None);
}

/// `--sensor ideal,mixed`: a quarter of the videos keep exact depth, the
/// others get one of the three realistic models; the run file writes the
/// exact-depth entry as `null` and reads back the same kinds.
#[test]
fn a_mix_with_ideal_leaves_some_videos_exact_and_round_trips() {
    let mut c = cfg(Scenes::V2, 40, 3);
    c.sensors = psg4d_sim::sensor::parse_choice("ideal,mixed")
        .unwrap()
        .sensors;
    let models = psg4d_sim::sensor::mixed();
    let mut counts = [0usize; 4];
    for (s, i) in c.plan() {
        let k = match c.sensor_for(&s, i) {
            None => 0,
            Some(m) => 1 + models.iter().position(|x| x == m).unwrap(),
        };
        counts[k] += 1;
    }
    assert!(
        counts.iter().all(|&n| (3..=18).contains(&n)),
        "ideal, structured light, stereo, tof: {counts:?} of 40"
    );
    let json = serde_json::to_string(&c).unwrap();
    assert!(json.contains("\"sensors\":[null,{"), "{json}");
    let back: SimConfig = serde_json::from_str(&json).unwrap();
    let ranges: Vec<Option<f64>> = back
        .sensors
        .iter()
        .map(|m| m.as_ref().map(|m| m.max_range))
        .collect();
    assert_eq!(ranges, [None, Some(4.5), Some(10.0), Some(4.5)]);
    assert_eq!(tables(&c), tables(&cfg(Scenes::V2, 40, 3)));
}
