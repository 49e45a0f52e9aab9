//! HOTA against the `trackeval` package: random cases with switches,
//! misses and false positives, and the values trackeval's `HOTA` metric
//! gives them (written by `tools/eval/hota_oracle.py`), per video and
//! combined over the videos.

use psg4d_eval::hota::{combine, sequence, Counts, Frame, Scores};
use serde_json::Value;

fn fields(s: &Scores) -> [(&'static str, f64); 8] {
    [
        ("HOTA", s.hota),
        ("DetA", s.det_a),
        ("AssA", s.ass_a),
        ("LocA", s.loc_a),
        ("DetRe", s.det_re),
        ("DetPr", s.det_pr),
        ("AssRe", s.ass_re),
        ("AssPr", s.ass_pr),
    ]
}

fn check(what: &str, got: &Scores, want: &Value) {
    for (name, v) in fields(got) {
        let w = want[name].as_f64().unwrap();
        assert!(
            (v - w).abs() < 1e-9,
            "{what} {name}: {v} vs trackeval's {w}"
        );
    }
}

#[test]
fn hota_equals_trackeval_on_generated_cases() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/hota_cases.json"
    ))
    .unwrap();
    let cases: Value = serde_json::from_str(&text).unwrap();
    let mut all: Vec<Counts> = Vec::new();
    for (k, v) in cases["videos"].as_array().unwrap().iter().enumerate() {
        let ids = |x: &Value| -> Vec<usize> {
            x.as_array()
                .unwrap()
                .iter()
                .map(|i| i.as_u64().unwrap() as usize)
                .collect()
        };
        let frames: Vec<Frame> = v["frames"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| Frame {
                gt: ids(&f["gt"]),
                pred: ids(&f["pred"]),
                similarity: f["similarity"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|s| s.as_f64().unwrap())
                    .collect(),
            })
            .collect();
        let n = |key: &str| v[key].as_u64().unwrap() as usize;
        let c = sequence(&frames, n("n_gt"), n("n_pred"));
        check(
            &format!("video {k}"),
            &combine(std::slice::from_ref(&c)),
            &v["expected"],
        );
        all.push(c);
    }
    assert_eq!(all.len(), 4);
    check("combined", &combine(&all), &cases["combined"]);
}
