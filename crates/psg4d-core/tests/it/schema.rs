//! The native scene-graph JSON: round trips, unknown fields, validation.

use psg4d_core::schema::{parse_scene_graph, to_json_bytes, validate};
use psg4d_core::{Mask, MaskTube, Rle};
use std::path::Path;

const GOOD: &str = r#"{
  "format": "psg4d-scene-graph", "version": 1, "video_id": "kitchen_0007",
  "num_frames": 4, "height": 2, "width": 3, "fps": 15.0, "modality": "rgbd",
  "vocabulary": {"thing": ["hand", "bottle"], "stuff": ["table"], "predicates": ["holding", "on"], "note": "v2"},
  "entities": [
    {"id": 1, "category": "hand", "score": 0.97,
     "tube": {"frames": [0, 2], "masks": [{"size": [2, 3], "counts": "01111", "source": "manual"}, {"size": [2, 3], "counts": "6"}], "colour": "red"},
     "centroids": [[0.1, -0.05, 0.6], null], "track_quality": 3},
    {"id": 2, "category": "bottle", "tube": {"frames": [1], "masks": [{"size": [2, 3], "counts": [1, 2, 3]}]}}
  ],
  "relations": [
    {"subject": 1, "object": 2, "predicate": "holding", "score": 0.81, "spans": [[0, 1], [3, 3]], "annotator": "a"}
  ],
  "license": {"name": "CC-BY"}
}"#;

#[test]
fn round_trip_keeps_unknown_fields_and_values() {
    let g = parse_scene_graph(GOOD.as_bytes(), Path::new("good.json")).unwrap();
    assert!(validate(&g).is_empty(), "{:?}", validate(&g));
    assert_eq!(g.entities[0].extra["track_quality"], 3);
    assert_eq!(g.entities[0].tube.extra["colour"], "red");
    assert_eq!(g.extra["license"]["name"], "CC-BY");
    assert_eq!(g.relations[0].extra["annotator"], "a");
    // [1, 2, 3] (uncompressed runs) is read as an RLE and written compressed.
    let Mask::Pixels(r) = &g.entities[1].tube.masks()[0] else {
        panic!("expected pixels")
    };
    assert_eq!(r.counts(), &[1, 2, 3]);
    let bytes = to_json_bytes(&g);
    let text = String::from_utf8(bytes.clone()).unwrap();
    assert!(
        text.starts_with(r#"{"format":"psg4d-scene-graph","version":1,"video_id":"kitchen_0007""#)
    );
    assert!(text.contains(r#"{"size":[2,3],"counts":"01111","source":"manual"}"#));
    assert!(text.contains(r#""note":"v2""#));
    let again = parse_scene_graph(&bytes, Path::new("again.json")).unwrap();
    assert_eq!(again, g);
    assert_eq!(to_json_bytes(&again), bytes);
}

#[test]
fn validation_reports_every_problem_with_its_path() {
    let bad = GOOD
        .replace(
            r#""id": 2, "category": "bottle""#,
            r#""id": 1, "category": "cat""#,
        )
        .replace(
            r#""spans": [[0, 1], [3, 3]]"#,
            r#""spans": [[0, 1], [3, 4], [2, 1]]"#,
        )
        .replace(r#""predicate": "holding""#, r#""predicate": "eating""#)
        .replace(
            r#"{"size": [2, 3], "counts": "6"}"#,
            r#"{"size": [3, 2], "counts": "6"}"#,
        )
        .replace(r#""frames": [0, 2]"#, r#""frames": [2, 2]"#);
    let g = parse_scene_graph(bad.as_bytes(), Path::new("bad.json")).unwrap();
    let problems: Vec<String> = validate(&g).iter().map(|p| p.to_string()).collect();
    assert_eq!(
        problems,
        vec![
            "$.entities[0].tube.frames[1]: frame 2 does not come after frame 2; expected strictly increasing frames",
            "$.entities[0].tube.masks[1].size: expected [2, 3] (the video's height and width), found [3, 2]",
            "$.entities[1].id: duplicate id 1 (first used at $.entities[0])",
            "$.entities[1].category: \"cat\" is not in the vocabulary's thing or stuff list",
            "$.relations[0].object: no entity has id 2",
            "$.relations[0].predicate: \"eating\" is not in the vocabulary's predicates",
            "$.relations[0].spans[1]: span [3, 4] outside [0, 4)",
            "$.relations[0].spans[2]: start 2 after end 1",
        ]
    );
}

#[test]
fn span_scores_are_one_finite_number_per_span() {
    let with = |v: &str| {
        let text = GOOD.replace(
            r#""annotator": "a""#,
            &format!(r#""annotator": "a", "span_scores": {v}"#),
        );
        parse_scene_graph(text.as_bytes(), Path::new("s.json")).unwrap()
    };
    let g = with("[0.9, 0.4]");
    assert!(validate(&g).is_empty(), "{:?}", validate(&g));
    assert_eq!(g.relations[0].span_scores(), Some(vec![0.9, 0.4]));
    for bad in ["[0.9]", "[0.9, \"x\"]", "0.9"] {
        let g = with(bad);
        assert_eq!(g.relations[0].span_scores(), None, "{bad}");
        let problems: Vec<String> = validate(&g).iter().map(|p| p.to_string()).collect();
        assert_eq!(
            problems,
            vec![format!(
                "$.relations[0].span_scores: expected 2 finite numbers, one per span, found {}",
                bad.replace(", ", ",").replace("\\", "")
            )],
            "{bad}"
        );
    }
}

#[test]
fn parse_errors_name_the_field() {
    let cases = [
        (
            GOOD.replace(r#""counts": "01111""#, r#""counts": "0111;""#),
            "$.entities[0].tube.masks[0]",
            "counts: run lengths cover 16 pixels, expected 6 for a 2x3 mask",
        ),
        (
            GOOD.replace(r#""frames": [0, 2]"#, r#""frames": [0, 2, 3]"#),
            "$.entities[0].tube",
            "tube lists 3 frames but 2 masks; expected one mask per frame",
        ),
        (
            GOOD.replace(r#""format": "psg4d-scene-graph""#, r#""format": "coco""#),
            "$.format",
            "expected \"psg4d-scene-graph\", found \"coco\"",
        ),
        (
            GOOD.replace(r#""version": 1"#, r#""version": 2"#),
            "$.version",
            "unsupported version 2, this build reads version 1",
        ),
        (
            GOOD.replace(r#""subject": 1,"#, r#""subject": "one","#),
            "$.relations[0].subject",
            "invalid type: string \"one\", expected u32",
        ),
    ];
    for (text, field, message) in cases {
        let err = parse_scene_graph(text.as_bytes(), Path::new("x.json")).unwrap_err();
        match err {
            psg4d_core::SchemaError::Parse {
                field: f,
                message: m,
                ..
            } => {
                assert_eq!(f, field);
                assert!(
                    m.starts_with(message),
                    "{m:?} should start with {message:?}"
                );
            }
            other => panic!("unexpected {other}"),
        }
    }
}

#[test]
fn points_modality_checks_kind_and_order() {
    let text = GOOD
        .replace(r#""modality": "rgbd""#, r#""modality": "points""#)
        .replace(
            r#"{"size": [2, 3], "counts": "01111", "source": "manual"}, {"size": [2, 3], "counts": "6"}"#,
            "[0, 5, 9], [4, 4]",
        );
    let g = parse_scene_graph(text.as_bytes(), Path::new("p.json")).unwrap();
    let problems: Vec<String> = validate(&g).iter().map(|p| p.to_string()).collect();
    assert_eq!(
        problems,
        vec![
            "$.entities[0].tube.masks[1][1]: point indices must be strictly increasing",
            "$.entities[1].tube.masks[0]: expected a list of point indices (modality \"points\"), found an RLE",
        ]
    );
    let t = MaskTube::from_parts(vec![0], vec![Mask::Pixels(Rle::empty(2, 3))]).unwrap();
    assert_eq!(t.volume(), 0);
}
