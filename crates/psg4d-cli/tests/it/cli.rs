//! The `psg4d` binary on fixture datasets in both published layouts.

use crate::common::{psg4d, psg4d_env, s};
use psg4d_data::fixtures;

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
            "note: layout: the dataset README's tree (videos/, HOI4D_depth_video/, HOI4D_annotations/<path>/2Dseg)\nnote: masks found under 2Dseg/ with 5-digit frame names\n{}: 2 problem(s)\n- {}: depth image is 3x3, expected 12x8 (the video's size)\n- {}: missing RGB file for frame 4 (the video has 5 frames); --lenient skips such frames\n",
            src.display(),
            depth.display(),
            src.join("videos").join(vid).display()
        )
    );
    // --lenient skips the missing frame and says so; the bad depth file
    // is still a problem (only the three listed defects are skipped).
    let (code, out, _) = psg4d(&["validate", "--lenient", s(&src)]);
    assert_eq!(code, 1);
    assert_eq!(
        out,
        format!(
            "note: layout: the dataset README's tree (videos/, HOI4D_depth_video/, HOI4D_annotations/<path>/2Dseg)\nnote: masks found under 2Dseg/ with 5-digit frame names\n--lenient skipped 1 defect(s); strict reading would have stopped at the first\n  1 missing frames\n    {}: frame 4: video {vid} has no RGB file for frame 4 of 5; frame skipped, later frames renumbered\n{}: 1 problem(s)\n- {}: depth image is 3x3, expected 12x8 (the video's size)\n",
            src.join("videos").join(vid).display(),
            src.display(),
            depth.display(),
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

#[test]
fn official_hoi_layout_converts_validates_and_makes_points() {
    let d = tempfile::tempdir().unwrap();
    let src = d.path().join("HOI");
    fixtures::write_hoi_official(&src).unwrap();
    let dst = d.path().join("native");
    let (code, out, err) = psg4d(&["convert", "--from", "hoi", s(&src), "--out", s(&dst)]);
    assert_eq!(code, 0, "{err}");
    // No split anywhere: the 70/15/15 rule, said so.
    assert!(out.starts_with("note: no split in the annotation and no official list (e.g. prepare_4Dseg/datalists/train_all.txt): split by the 70/15/15 rule in annotation order: train 1, val 0, test 1\nconverted 2 video(s)"), "{out}");
    assert!(out.contains("note: layout: the PSG4D code's tree"), "{out}");
    let (code, out, _) = psg4d(&["validate", s(&dst)]);
    assert_eq!((code, out), (0, format!("{}: valid\n", dst.display())));
    // Relations name object_ids, and so do the converted entities.
    let g: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dst.join("hoi-2").join("scene_graph.json")).unwrap())
            .unwrap();
    assert_eq!(g["relations"][0]["subject"], 1);
    assert_eq!(g["relations"][0]["object"], 2);
    let ids: Vec<i64> = g["entities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["id"].as_i64().unwrap())
        .collect();
    assert_eq!(ids, [1, 2, 3, 4]);
    let pts = d.path().join("pts");
    let (code, out, err) = psg4d(&["points", s(&dst), "--video", "hoi-2", "--out", s(&pts)]);
    assert_eq!(code, 0, "{err}");
    assert!(out.starts_with("wrote 5 point clouds"), "{out}");
    let (code, out, err) = psg4d(&[
        "points",
        s(&src),
        "--video",
        "hoi-2",
        "--frames",
        "0",
        "--out",
        s(&d.path().join("pts2")),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.starts_with("wrote 1 point clouds"), "{out}");
}

#[test]
fn split_files_name_the_splits() {
    let d = tempfile::tempdir().unwrap();
    let src = d.path().join("HOI");
    fixtures::write_hoi_official(&src).unwrap();
    // Official lists carried by the dataset are used and named.
    let lists = src.join("prepare_4Dseg/datalists");
    std::fs::create_dir_all(&lists).unwrap();
    std::fs::write(
        lists.join("train_all.txt"),
        format!("{}\n", fixtures::HOI_VIDEOS[0]),
    )
    .unwrap();
    std::fs::write(lists.join("test_all.txt"), "# held out\nhoi-2\n").unwrap();
    let dst = d.path().join("native");
    let (code, out, err) = psg4d(&["convert", "--from", "hoi", s(&src), "--out", s(&dst)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.starts_with(&format!(
            "note: splits from the dataset's official lists: train 1 ({}), test 1 ({})\n",
            lists.join("train_all.txt").display(),
            lists.join("test_all.txt").display()
        )),
        "{out}"
    );
    let ds: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dst.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(ds["splits"]["test"], serde_json::json!(["hoi-2"]));
    // --split-file wins; a name not in the dataset is an error with its line.
    let mine = d.path().join("val_list.txt");
    std::fs::write(&mine, "hoi-2\nhoi-3\n").unwrap();
    let (code, _, err) = psg4d(&[
        "convert",
        "--from",
        "hoi",
        s(&src),
        "--out",
        s(&d.path().join("n2")),
        "--split-file",
        s(&mine),
    ]);
    assert_eq!(code, 2);
    assert_eq!(
        err,
        format!(
            "error: {}: line 2: video \"hoi-3\" is not in the dataset (2 videos, e.g. \"{}\")\n",
            mine.display(),
            fixtures::HOI_VIDEOS[0]
        )
    );
}

#[test]
fn doctor_names_what_is_missing_and_prepare_decodes_it() {
    let d = tempfile::tempdir().unwrap();
    let src = d.path().join("HOI");
    fixtures::write_hoi_official(&src).unwrap();
    let (code, out, _) = psg4d(&["doctor", s(&src)]);
    assert_eq!(code, 0, "{out}");
    assert!(
        out.ends_with("verdict: every required piece is present\n"),
        "{out}"
    );
    // As downloaded: the second video has image.mp4 but no decoded frames,
    // and the first has no HOI4D_mask folder.
    let rgb = src
        .join("HOI4D_release")
        .join(fixtures::HOI_VIDEOS[1])
        .join("align_rgb");
    for t in 0..fixtures::FRAMES {
        std::fs::remove_file(rgb.join(format!("{t:05}.jpg"))).unwrap();
    }
    std::fs::write(rgb.join("image.mp4"), b"not decoded here").unwrap();
    std::fs::remove_dir_all(src.join("HOI4D_mask").join(fixtures::HOI_VIDEOS[0])).unwrap();
    let (code, out, _) = psg4d(&["doctor", s(&src)]);
    assert_eq!(code, 1);
    assert!(out.contains(&format!("  MISSING  HOI4D_release/<path>/align_rgb/00000.jpg: 1 of 2 videos\n           decode image.mp4: ffmpeg -i 'HOI4D_release/<path>/align_rgb/image.mp4' -f image2 -start_number 0 -vf fps=fps=15 -qscale:v 2 'HOI4D_release/<path>/align_rgb/%05d.jpg'\n           or run `psg4d prepare hoi <root>`, which does this for every video (HOI4D itself is a separate download)\n           missing for: {}\n", fixtures::HOI_VIDEOS[1])), "{out}");
    assert!(out.contains(&format!("  MISSING  HOI4D_mask/<path>/mask/00000.npz: 1 of 2 videos\n           HOI4D_mask (and video_cut.json) come from the PSG4D authors' separate mask download; users report it is partial: --lenient skips frames it lacks\n           missing for: {}\n", fixtures::HOI_VIDEOS[0])), "{out}");
    assert!(out.ends_with("verdict: 2 required piece(s) missing; convert and training stop at the first (missing frames alone can be skipped with --lenient)\n"), "{out}");

    // Without ffmpeg: the commands, exit 1.
    let empty = d.path().join("bin-empty");
    std::fs::create_dir_all(&empty).unwrap();
    let (code, out, _) = psg4d_env(&["prepare", "hoi", s(&src)], &[("PATH", s(&empty))]);
    assert_eq!(code, 1);
    let cmd = format!(
        "mkdir -p {dir} && ffmpeg -i {dir}/image.mp4 -f image2 -start_number 0 -vf fps=fps=15 -qscale:v 2 {dir}/%05d.jpg\n",
        dir = rgb.display()
    );
    assert_eq!(
        out,
        format!("ffmpeg is not on the PATH; run these 1 command(s):\n{cmd}")
    );
    // With an ffmpeg on the PATH (here a stand-in that records its
    // arguments and writes three frames), prepare runs it.
    let bin = d.path().join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let log = d.path().join("ffmpeg.log");
    let fake = bin.join("ffmpeg");
    std::fs::write(
        &fake,
        format!("#!/bin/sh\necho \"$@\" >> {}\nfor last; do :; done\nfor i in 00000 00001 00002; do : > \"${{last%/*}}/$i.jpg\"; done\n", log.display()),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let (code, out, err) = psg4d_env(&["prepare", "hoi", s(&src)], &[("PATH", s(&bin))]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains(&format!(
            "decoded {} into 3 frames in {}",
            rgb.join("image.mp4").display(),
            rgb.display()
        )),
        "{out}"
    );
    assert_eq!(
        std::fs::read_to_string(&log).unwrap(),
        format!(
            "-loglevel error -y -i {dir}/image.mp4 -f image2 -start_number 0 -vf fps=fps=15 -qscale:v 2 {dir}/%05d.jpg\n",
            dir = rgb.display()
        )
    );
    // Nothing left to decode.
    let (code, out, _) = psg4d_env(&["prepare", "hoi", s(&src)], &[("PATH", s(&bin))]);
    assert_eq!((code, out.as_str()), (0, "nothing to decode: every annotated video has its frames or nothing to decode them from\n"));
}

/// Every shipped model folder (one with `config.json`) has a model card
/// with the sections users look for, and `psg4d info` prints it.
#[test]
fn every_model_folder_has_a_card_that_info_prints() {
    let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
    let mut dirs = vec![models.clone()];
    let mut found = Vec::new();
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                if p.join("config.json").is_file() {
                    found.push(p.clone());
                }
                dirs.push(p);
            }
        }
    }
    found.sort();
    assert_eq!(found.len(), 13, "{found:?}");
    for dir in &found {
        let card = std::fs::read_to_string(dir.join("README.md"))
            .unwrap_or_else(|_| panic!("{}: no README.md", dir.display()));
        assert!(
            card.starts_with("---\nlicense: mit OR apache-2.0\n"),
            "{}",
            dir.display()
        );
        for section in [
            "## What it is",
            "## Training data",
            "## Metrics",
            "## Intended use and limits",
            "## Licence",
        ] {
            assert!(card.contains(section), "{}: {section}", dir.display());
        }
    }
    let demo = models.join("demo");
    let (code, out, err) = psg4d(&["info", s(&demo)]);
    assert_eq!(code, 0, "{err}");
    let card = std::fs::read_to_string(demo.join("README.md")).unwrap();
    assert_eq!(
        out,
        format!(
            "relation model {}: 80 tensors, 171995 parameters, 30 epochs in metrics.jsonl\nstage-1 model {}: 349 tensors, 1778576 parameters, 4 epochs in metrics.jsonl\n\n{card}",
            demo.display(),
            demo.join("seg").display()
        )
    );
}

/// `--rerun` without the `rerun` feature: refused up front, saying how to
/// get a binary that has it.
#[cfg(not(feature = "rerun"))]
#[test]
fn rerun_flag_without_the_feature_says_how_to_build_it() {
    let d = tempfile::tempdir().unwrap();
    let rrd = d.path().join("out.rrd");
    for cmd in [
        vec!["viz", "--video", "nowhere", "--rerun", s(&rrd)],
        vec![
            "infer",
            "--model",
            "nowhere",
            "--video",
            "nowhere",
            "--out",
            "g.json",
            "--rerun",
            s(&rrd),
        ],
    ] {
        let (code, _, err) = psg4d(&cmd);
        assert_eq!(code, 2, "{cmd:?}");
        assert!(
            err.contains("built without Rerun support") && err.contains("--features rerun"),
            "{cmd:?}: {err}"
        );
        assert!(!rrd.exists());
    }
}

/// `psg4d viz --rerun` (feature `rerun`): a recording beside (or instead
/// of) the PNG frames.
#[cfg(feature = "rerun")]
#[test]
fn viz_writes_a_rerun_recording() {
    let d = tempfile::tempdir().unwrap();
    let src = d.path().join("hoi");
    assert_eq!(
        psg4d(&["example-data", "--layout", "hoi", "--out", s(&src)]).0,
        0
    );
    let rrd = d.path().join("rec/out.rrd");
    let id = fixtures::HOI_VIDEOS[0];
    let (code, out, err) = psg4d(&["viz", "--video", s(&src), "--id", id, "--rerun", s(&rrd)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.starts_with("wrote a Rerun recording of 5 frames"),
        "{out}"
    );
    assert!(std::fs::metadata(&rrd).unwrap().len() > 0);
    let (code, _, err) = psg4d(&["viz", "--video", s(&src), "--id", id, "--rerun", "x.png"]);
    assert_eq!(code, 2);
    assert!(err.contains("expected a file name ending in .rrd"), "{err}");
}
