//! The robot scenes: the demo's drop and the three negatives a robot must
//! not answer with picking up litter, by their ground-truth relations.

use psg4d_core::SceneGraph4D;
use psg4d_sim::{run_video, Preset, Scene, SimConfig};
use std::collections::BTreeSet;

fn scene(scene: Scene, seed: u64) -> SceneGraph4D {
    let cfg = SimConfig {
        preset: Preset::Gta,
        videos: 1,
        frames: 150,
        width: 96,
        height: 72,
        fps: 15.0,
        seed,
        splits: vec![("test".into(), 1.0)],
        scene: Some(scene),
        scene_every: None,
        sensor: None,
        sensors: Vec::new(),
        scenes: Default::default(),
    };
    run_video(&cfg, "test", 0, "v", &mut |_| Ok(())).unwrap()
}

/// `(subject, predicate, object)` by category of every relation on the
/// bottle, with the first frame of its first span.
fn bottle(g: &SceneGraph4D) -> BTreeSet<(String, String, String)> {
    let cat = |id: u32| g.entity(id).unwrap().category.clone();
    g.relations
        .iter()
        .filter(|r| cat(r.subject) == "bottle" || cat(r.object) == "bottle")
        .filter(|r| {
            !["in front of", "behind", "next to", "looking at"].contains(&r.predicate.as_str())
        })
        .map(|r| (cat(r.subject), r.predicate.clone(), cat(r.object)))
        .collect()
}

fn t(s: &str, p: &str, o: &str) -> (String, String, String) {
    (s.into(), p.into(), o.into())
}

#[test]
fn each_robot_scene_tells_its_own_story() {
    for seed in [3, 4] {
        let drop = bottle(&scene(Scene::DrinkDrop, seed));
        for r in [
            t("person", "holding", "bottle"),
            t("person", "drinking from", "bottle"),
            t("person", "dropping", "bottle"),
            t("bottle", "on", "floor"),
        ] {
            assert!(drop.contains(&r), "seed {seed}: {r:?} in {drop:?}");
        }
        let keep = bottle(&scene(Scene::DrinkKeep, seed));
        assert!(
            keep.contains(&t("person", "carrying", "bottle")),
            "{keep:?}"
        );
        let table = bottle(&scene(Scene::DrinkTable, seed));
        assert!(
            table.contains(&t("person", "putting down", "bottle")),
            "{table:?}"
        );
        assert!(table.contains(&t("bottle", "on", "table")), "{table:?}");
        let by = bottle(&scene(Scene::WalkBy, seed));
        assert!(by.contains(&t("bottle", "on", "table")), "{by:?}");
        for (name, rels) in [
            ("drink-keep", &keep),
            ("drink-table", &table),
            ("walk-by", &by),
        ] {
            for bad in [
                t("person", "dropping", "bottle"),
                t("person", "throwing", "bottle"),
                t("bottle", "on", "floor"),
            ] {
                assert!(
                    !rels.contains(&bad),
                    "{name}, seed {seed}: {bad:?} in {rels:?}"
                );
            }
        }
        let hands = [
            "holding",
            "carrying",
            "picking up",
            "putting down",
            "touching",
        ];
        assert!(
            !by.iter().any(|r| hands.contains(&r.1.as_str())),
            "walk-by: nobody touches the bottle: {by:?}"
        );
        assert!(
            by.contains(&t("person", "walking toward", "bottle")),
            "{by:?}"
        );
    }
}
