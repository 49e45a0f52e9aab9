//! The `psg4d` binary on fixture datasets in both published layouts.

use psg4d_data::fixtures;
mod common;
use common::{psg4d, s};

#[test]
fn info_validate_convert_on_gta() {
    let d = tempfile::tempdir().unwrap();
    let src = d.path().join("gta");
    let (code, out, _) = psg4d(&["example-data", "--layout", "gta", "--out", s(&src)]);
    assert_eq!(
        (code, out),
        (
            0,
            format!("wrote an example dataset to {}\n", src.display())
        )
    );
    let (code, out, _) = psg4d(&["info", s(&src)]);
    assert_eq!(code, 0);
    let expected_stats = "\
videos: 2   frames: 10   entities: 8   relations: 6
resolution: 12x8 (2)
relation length (frames): min 2, mean 3.3, median 3.0, max 5
entities per category:
        2  bottle  (thing)
        2  floor  (stuff)
        2  person  (thing)
        2  wall  (stuff)
        0  chair  (thing)
        0  sky  (stuff)
relations per predicate:
        2  holding
        2  on
        2  standing on
        0  walking on
";
    assert_eq!(
        out,
        format!(
            "dataset {} (PSG4D-GTA layout)\nsplits: train 1, val 1\nvocabulary: 3 thing, 3 stuff, 4 predicates\n{expected_stats}note: vocabulary: thing name \"chair\" repeated; later copy ignored\n",
            src.display()
        )
    );
    let (code, out, _) = psg4d(&["validate", s(&src)]);
    assert_eq!(code, 0, "{out}");
    assert!(
        out.ends_with(&format!("{}: valid\n", src.display())),
        "{out}"
    );

    let dst = d.path().join("native");
    let (code, out, err) = psg4d(&["convert", "--from", "gta", s(&src), "--out", s(&dst)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.starts_with(&format!(
            "converted 2 video(s), skipped 0 already finished, into {}\n",
            dst.display()
        )),
        "{out}"
    );
    let (code, out, _) = psg4d(&["convert", "--from", "gta", s(&src), "--out", s(&dst)]);
    assert_eq!(code, 0);
    assert!(
        out.starts_with("converted 0 video(s), skipped 2 already finished"),
        "{out}"
    );
    let (code, out, _) = psg4d(&["info", s(&dst)]);
    assert_eq!(code, 0);
    assert_eq!(
        out,
        format!("dataset {} (native layout)\nsplits: train 1, val 1\nvocabulary: 3 thing, 3 stuff, 4 predicates\n{expected_stats}", dst.display())
    );
    let (code, out, _) = psg4d(&["validate", s(&dst)]);
    assert_eq!((code, out), (0, format!("{}: valid\n", dst.display())));
    let graph = dst.join(fixtures::GTA_VIDEOS[0]).join("scene_graph.json");
    let (code, out, _) = psg4d(&["info", s(&graph)]);
    assert_eq!(code, 0);
    assert!(out.starts_with(&format!("scene graph {} (video ah_3b_mcs_5, rgbd, ? fps)\nvideos: 1   frames: 5   entities: 4   relations: 3\n", graph.display())), "{out}");

    let (code, _, err) = psg4d(&["convert", "--from", "hoi", s(&src), "--out", s(&dst)]);
    assert_eq!(code, 2);
    assert_eq!(
        err,
        format!(
            "error: {}: --from says PSG4D-HOI but the folder holds a PSG4D-GTA dataset\n",
            src.display()
        )
    );
}

#[test]
fn validate_lists_every_problem() {
    let d = tempfile::tempdir().unwrap();
    let src = d.path().join("hoi");
    fixtures::write_hoi(&src).unwrap();
    let (code, out, _) = psg4d(&["validate", s(&src)]);
    assert_eq!(code, 0, "{out}");
    let vid = fixtures::HOI_VIDEOS[1];
    let depth = src.join("HOI4D_depth_video").join(vid).join("00002.png");
    image::RgbImage::new(3, 3).save(&depth).unwrap();
    let rgb = src.join("videos").join(vid).join("00004.png");
    std::fs::remove_file(&rgb).unwrap();
    let (code, out, _) = psg4d(&["validate", s(&src)]);
    assert_eq!(code, 1);
    assert_eq!(
        out,
        format!(
            "note: masks found under 2Dseg/ with 5-digit frame names\n{}: 2 problem(s)\n- {}: depth: expected a 16-bit grayscale PNG, found Rgb8\n- {}: missing RGB file for frame 4 (the video has 5 frames)\n",
            src.display(),
            depth.display(),
            src.join("videos").join(vid).display()
        )
    );

    let graph = d.path().join("bad.json");
    std::fs::write(&graph, r#"{"format":"psg4d-scene-graph","version":1,"video_id":"v","num_frames":3,"height":2,"width":3,"modality":"rgbd","vocabulary":{"thing":["a"],"stuff":[],"predicates":["on"]},"entities":[{"id":1,"category":"a","tube":{"frames":[0],"masks":[{"size":[2,3],"counts":"6"}]}}],"relations":[{"subject":1,"object":4,"predicate":"under","spans":[[0,3]]}]}"#).unwrap();
    let (code, out, _) = psg4d(&["validate", s(&graph)]);
    assert_eq!(code, 1);
    let g = graph.display();
    assert_eq!(
        out,
        format!("{g}: 3 problem(s)\n- {g}: $.relations[0].object: no entity has id 4\n- {g}: $.relations[0].predicate: \"under\" is not in the vocabulary's predicates\n- {g}: $.relations[0].spans[0]: span [0, 3] outside [0, 3)\n")
    );
    let (code, out, _) = psg4d(&["validate", s(d.path())]);
    assert_eq!(code, 1);
    assert!(
        out.contains("not a dataset: expected dataset.json"),
        "{out}"
    );
}
