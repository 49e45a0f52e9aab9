//! The simulated benchmark is rich enough: on a 50-video split of either
//! preset of the v1 generator every predicate has at least 20 ground-truth
//! relations and every category at least 10 entities, as `psg4d info`
//! reports them. (The v2 generator, the default since session 43, does not
//! reach it on `hoi`: the README gives its counts.)
//!
//! Slow in the debug test profile, so ignored by default; run with
//! `cargo test --release -p psg4d-cli --test it coverage -- --ignored`.

use crate::common::{psg4d, s};

fn counts(section: &str, text: &str) -> Vec<(u64, String)> {
    let start = text
        .find(section)
        .unwrap_or_else(|| panic!("no {section:?} in {text}"));
    text[start + section.len()..]
        .lines()
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .map(|l| {
            let l = l.trim();
            let (n, rest) = l.split_once(' ').unwrap();
            (
                n.parse().unwrap(),
                rest.trim()
                    .trim_end_matches("(thing)")
                    .trim_end_matches("(stuff)")
                    .trim()
                    .to_string(),
            )
        })
        .collect()
}

#[test]
#[ignore]
fn fifty_video_splits_cover_every_predicate_and_category() {
    let d = tempfile::tempdir().unwrap();
    for preset in ["hoi", "gta"] {
        let out = d.path().join(preset);
        let (code, _, err) = psg4d(&[
            "simulate",
            "--preset",
            preset,
            "--videos",
            "50",
            "--frames",
            "96",
            "--size",
            "320x240",
            "--seed",
            "1",
            "--split",
            "train",
            "--scenes",
            "v1",
            "--out",
            s(&out),
        ]);
        assert_eq!(code, 0, "{err}");
        let (code, info, _) = psg4d(&["info", s(&out)]);
        assert_eq!(code, 0);
        let preds = counts("relations per predicate:", &info);
        let cats = counts("entities per category:", &info);
        assert!(
            preds.len() >= if preset == "hoi" { 15 } else { 26 },
            "{info}"
        );
        for (n, p) in &preds {
            assert!(
                *n >= 20,
                "{preset}: predicate {p} has {n} relations\n{info}"
            );
        }
        for (n, c) in &cats {
            assert!(*n >= 10, "{preset}: category {c} has {n} entities\n{info}");
        }
    }
}
