//! Properties on generated videos: order and sharding never change the
//! numbers; copying the ground truth gives 100 on every recall.

use proptest::prelude::*;
use psg4d_core::{Entity, Mask, MaskTube, Modality, Relation, Rle, SceneGraph4D, Span, Vocabulary};
use psg4d_eval::{evaluate_video, stage1_video, Partial, Protocol};

const CATS: [&str; 3] = ["person", "bottle", "floor"];
const PREDS: [&str; 3] = ["holding", "on", "near"];

fn video(id: usize, seed: u64) -> SceneGraph4D {
    let mut x = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(id as u64 + 1);
    let mut next = |n: u64| {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (x >> 33) % n
    };
    let vocab = Vocabulary::from_strs(&CATS[..2], &CATS[2..], &PREDS);
    let mut g = SceneGraph4D::new(format!("v{id:02}"), 8, 4, 6, Modality::Rgbd, vocab);
    for e in 0..4u32 {
        let mut t = MaskTube::new();
        for f in 0..8 {
            if next(4) == 0 {
                continue;
            }
            let bits: Vec<u8> = (0..24).map(|_| (next(3) == 0) as u8).collect();
            t.push(f, Mask::Pixels(Rle::encode_row_major(4, 6, &bits).unwrap()))
                .unwrap();
        }
        g.entities
            .push(Entity::new(e + 1, CATS[next(3) as usize], t));
    }
    for _ in 0..(1 + next(5)) {
        let s = 1 + next(4) as u32;
        let o = 1 + (s % 4);
        let a = next(8) as u32;
        let b = a + next(8 - a as u64) as u32;
        g.relations.push(Relation::new(
            s,
            o,
            PREDS[next(3) as usize],
            vec![Span::new(a, b)],
        ));
    }
    g
}

fn noisy_prediction(gt: &SceneGraph4D, seed: u64) -> SceneGraph4D {
    let mut p = video(99, seed);
    p.video_id = gt.video_id.clone();
    // Mix in the ground truth's relations and entities so some match.
    p.entities = gt.entities.clone();
    p.relations.extend(gt.relations.iter().cloned());
    let n = p.relations.len();
    for (i, r) in p.relations.iter_mut().enumerate() {
        r.score = Some(((i * 7919 + seed as usize) % 97) as f64 / 97.0 + (n - i) as f64 * 1e-3);
    }
    p.relations
        .sort_by(|a, b| b.score.unwrap().total_cmp(&a.score.unwrap()));
    p
}

fn partial(protocol: Protocol, ks: &[usize], pairs: &[(SceneGraph4D, SceneGraph4D)]) -> Partial {
    let mut part = Partial::new(protocol, ks.to_vec());
    for (g, p) in pairs {
        let (records, _) = evaluate_video(protocol, ks, g, Some(p)).unwrap();
        part.videos.push(g.video_id.clone());
        part.records.extend(records);
        part.stage1.push(stage1_video(g, Some(p)).unwrap());
    }
    part
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn permutations_and_shards_do_not_change_numbers(seed in any::<u64>(), shards in 1usize..5, rot in 0usize..7) {
        for protocol in [Protocol::Psg4d, Protocol::Pvsg, Protocol::Vidvrd] {
            let ks = [1, 3, 20];
            let pairs: Vec<_> = (0..7).map(|i| {
                let g = video(i, seed);
                let p = noisy_prediction(&g, seed ^ i as u64);
                (g, p)
            }).collect();
            let single = partial(protocol, &ks, &pairs).report().to_json();
            let mut rotated = pairs.clone();
            rotated.rotate_left(rot);
            let parts: Vec<Partial> = (0..shards)
                .map(|s| {
                    let chunk: Vec<_> = rotated.iter().enumerate().filter(|(i, _)| i % shards == s).map(|(_, v)| v.clone()).collect();
                    partial(protocol, &ks, &chunk)
                })
                .rev()
                .collect();
            let merged = Partial::merge(parts).unwrap().report().to_json();
            prop_assert_eq!(&single["recall"], &merged["recall"]);
            prop_assert_eq!(&single["per_predicate"], &merged["per_predicate"]);
            prop_assert_eq!(&single["stage1"], &merged["stage1"]);
            prop_assert_eq!(&single["vidvrd"], &merged["vidvrd"]);
            prop_assert!(single["stage1"]["pq"]["all"]["PQ"].is_f64());
        }
    }

    #[test]
    fn copying_the_ground_truth_gives_100(seed in any::<u64>()) {
        for protocol in [Protocol::Psg4d, Protocol::Pvsg, Protocol::Vidvrd] {
            let pairs: Vec<_> = (0..4).map(|i| {
                let g = video(i, seed);
                // Keep only relations whose tubes are visible together on
                // some frame, so OpenPVSG's gt_real is not empty.
                let mut g = g;
                let keep: Vec<Relation> = g.relations.iter().filter(|r| {
                    let (s, o) = (g.entity(r.subject).unwrap(), g.entity(r.object).unwrap());
                    r.spans.iter().any(|sp| (sp.start..=sp.end).any(|f| {
                        s.tube.get(f).is_some_and(|m| m.area() > 0) && o.tube.get(f).is_some_and(|m| m.area() > 0)
                    }))
                }).cloned().collect();
                g.relations = keep;
                let mut p = g.clone();
                let n = p.relations.len();
                for (j, r) in p.relations.iter_mut().enumerate() {
                    r.score = Some((n - j) as f64);
                }
                (g, p)
            }).collect();
            let rep = partial(protocol, &[20, 50, 100], &pairs).report();
            if rep.ground_truth_relations() == 0 {
                continue;
            }
            for k in [20, 50, 100] {
                let (r, mr) = rep.recall_at(k, "").unwrap();
                prop_assert_eq!((r, mr), (100.0, 100.0), "{} @{}", protocol, k);
            }
            if protocol == Protocol::Vidvrd {
                prop_assert_eq!(rep.mean_ap().unwrap().0, 100.0);
            }
            let s1 = &rep.to_json()["stage1"];
            prop_assert_eq!(&s1["pq"]["all"]["PQ"], 100.0);
            prop_assert_eq!(&s1["vpq"]["all"]["PQ"], 100.0);
        }
    }
}
