//! Broken files in the wild: each gets an error naming the file and what was
//! expected, never a panic and never a silent skip.

use psg4d_data::arrays::{npy_bytes, write_npy, write_npz};
use psg4d_data::fixtures::{self, GTA_VIDEOS, HOI_VIDEOS};
use psg4d_data::{convert_to_native, open_dataset, Silent};
use std::path::Path;

fn gta() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    fixtures::write_gta(d.path()).unwrap();
    d
}

fn hoi() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    fixtures::write_hoi(d.path()).unwrap();
    d
}

/// The error of reading every frame and the scene graph of video `vid`.
fn read_all(root: &Path, vid: &str) -> String {
    let ds = match open_dataset(root, None) {
        Ok(ds) => ds,
        Err(e) => return e.to_string(),
    };
    let result = (|| {
        let v = ds.video(vid)?;
        for t in 0..v.num_frames() {
            v.rgb(t)?;
            v.depth(t)?;
            v.camera(t)?;
            v.panoptic(t)?;
        }
        ds.scene_graph(vid, true)?;
        Ok::<_, psg4d_data::DataError>(())
    })();
    result.expect_err("broken input must fail").to_string()
}

fn frame(root: &Path, kind: &str, vid: &str, name: &str) -> std::path::PathBuf {
    root.join(kind).join(vid).join(name)
}

fn assert_error(err: &str, file: &Path, message: &str) {
    let want = format!("{}: {message}", file.display());
    assert!(
        err.starts_with(&want),
        "error {err:?}\nshould start with {want:?}"
    );
}

#[test]
fn truncated_npy() {
    let d = gta();
    let p = frame(d.path(), "depth", GTA_VIDEOS[0], "000001.npy");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 7]).unwrap();
    assert_error(
        &read_all(d.path(), GTA_VIDEOS[0]),
        &p,
        "truncated or unreadable NPY data",
    );
}

#[test]
fn wrong_dtype_and_shape() {
    let d = gta();
    let p = frame(d.path(), "masks", GTA_VIDEOS[0], "000000.npy");
    write_npy(&p, &[8, 12], &[0.5f32; 96]).unwrap();
    assert_error(
        &read_all(d.path(), GTA_VIDEOS[0]),
        &p,
        "expected an integer array, found dtype <f4",
    );
    write_npy(&p, &[4, 4], &[0i32; 16]).unwrap();
    assert_error(
        &read_all(d.path(), GTA_VIDEOS[0]),
        &p,
        "panoptic mask: expected shape [8, 12], found [4, 4]",
    );
}

#[test]
fn missing_frame_in_the_middle() {
    let d = gta();
    let p = frame(d.path(), "images", GTA_VIDEOS[1], "000002.bmp");
    std::fs::remove_file(&p).unwrap();
    assert_error(
        &read_all(d.path(), GTA_VIDEOS[1]),
        &p,
        "No such file or directory",
    );
    let h = hoi();
    let dir = h
        .path()
        .join("HOI4D_annotations")
        .join(HOI_VIDEOS[0])
        .join("2Dseg");
    std::fs::remove_file(dir.join("00003.npz")).unwrap();
    assert_error(
        &read_all(h.path(), HOI_VIDEOS[0]),
        &dir,
        "missing mask file for frame 3 (the video has 5 frames)",
    );
}

#[test]
fn bmp_of_the_wrong_size() {
    let d = gta();
    let p = frame(d.path(), "images", GTA_VIDEOS[0], "000003.bmp");
    image::RgbImage::new(6, 4).save(&p).unwrap();
    assert_error(
        &read_all(d.path(), GTA_VIDEOS[0]),
        &p,
        "image is 6x4, expected 12x8 (the video's size)",
    );
}

#[test]
fn yaml_without_extrinsics_rows() {
    let d = gta();
    let p = frame(d.path(), "camera", GTA_VIDEOS[0], "000001.yaml");
    std::fs::write(&p, "%YAML:1.0\n---\ncamera:\n  frame: 1\n").unwrap();
    assert_error(
        &read_all(d.path(), GTA_VIDEOS[0]),
        &p,
        "no Rt, extrinsic or extrinsics key, and line 6 is not an extrinsics row of 4 numbers [r r r t] (lines 6-8), found \"\"",
    );
}

#[test]
fn npz_without_p_inv() {
    let d = gta();
    let p = frame(d.path(), "rage_matrices", GTA_VIDEOS[0], "000000.npz");
    let eye: Vec<f64> = psg4d_geometry::IDENTITY.iter().flatten().copied().collect();
    write_npz(
        &p,
        &[
            ("P", npy_bytes(&[4, 4], &eye)),
            ("V", npy_bytes(&[4, 4], &eye)),
        ],
    )
    .unwrap();
    assert_error(
        &read_all(d.path(), GTA_VIDEOS[0]),
        &p,
        "missing array P_inv (expected P and P_inv; found: P, V)",
    );
    let h = hoi();
    let p = h
        .path()
        .join("HOI4D_annotations")
        .join(HOI_VIDEOS[1])
        .join("2Dseg")
        .join("00000.npz");
    write_npz(&p, &[("mask", npy_bytes(&[1], &[0i32]))]).unwrap();
    assert_error(
        &read_all(h.path(), HOI_VIDEOS[1]),
        &p,
        "missing array \"array\" (found: mask)",
    );
}

#[test]
fn non_finite_depth() {
    let d = gta();
    let p = frame(d.path(), "depth", GTA_VIDEOS[0], "000004.npy");
    let mut v = vec![0.5f32; 96];
    v[13] = f32::NAN;
    write_npy(&p, &[8, 12], &v).unwrap();
    assert_error(
        &read_all(d.path(), GTA_VIDEOS[0]),
        &p,
        "non-finite depth NaN at pixel (1, 1)",
    );
}

#[test]
fn relation_to_an_absent_entity() {
    let d = gta();
    let p = d.path().join("sailvos3d.json");
    let edit = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        f(&mut v);
        std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
    };
    edit(&|v| v["data"][0]["relations"][0][2] = 99.into());
    assert_eq!(
        read_all(d.path(), GTA_VIDEOS[0]),
        format!(
            "{}: data[0] (video ah_3b_mcs_5): 1 problem(s) (paths in the scene-graph form):\n  $.relations[0].object: no entity has id 99",
            p.display()
        )
    );
    edit(&|v| {
        v["data"][0]["relations"][0][2] = 7.into();
        v["data"][0]["relations"][1] = serde_json::json!([7, "on", 5, 1, [[1, 1], [4, 4]]]);
    });
    let err = read_all(d.path(), GTA_VIDEOS[0]);
    assert!(err.contains("data[0].relations[1]: expected [subject_id, \"predicate\", object_id, [start, end] or [[start, end], ...]], found [7,\"on\",5,1,[[1,1],[4,4]]]"), "{err}");
}

#[test]
fn hoi_category_contradicting_the_class_rule() {
    let h = hoi();
    let p = h.path().join("psg4d_hoi.json");
    let text = std::fs::read_to_string(&p).unwrap().replacen(
        "\"category\": \"bottle\"",
        "\"category\": \"mug\"",
        1,
    );
    std::fs::write(&p, text).unwrap();
    assert_error(
        &read_all(h.path(), HOI_VIDEOS[0]),
        &p,
        "data[0].object[1]: object 1005 has category \"mug\", but its mask value gives class 5 = \"bottle\" in categories.json",
    );
}

#[test]
fn rle_past_the_mask_in_a_native_graph() {
    let d = gta();
    let src = open_dataset(d.path(), None).unwrap();
    let out = tempfile::tempdir().unwrap();
    convert_to_native(src.as_ref(), out.path(), &Silent).unwrap();
    let p = out.path().join(GTA_VIDEOS[0]).join("scene_graph.json");
    let text = std::fs::read_to_string(&p).unwrap();
    // Append a run to the first mask so the runs cover more than 8x12 pixels.
    let at = text.find("\"counts\":\"").unwrap() + 10;
    let broken = format!("{}5{}", &text[..at], &text[at..]);
    std::fs::write(&p, broken).unwrap();
    let ds = open_dataset(out.path(), None).unwrap();
    let err = ds.scene_graph(GTA_VIDEOS[0], true).unwrap_err().to_string();
    let want = format!(
        "{}: at $.entities[0].tube.masks[0]: counts: run lengths cover",
        p.display()
    );
    assert!(err.starts_with(&want), "{err}");
    assert!(err.contains("expected 96 for a 8x12 mask"), "{err}");
}

#[test]
fn not_a_dataset() {
    let d = tempfile::tempdir().unwrap();
    let err = open_dataset(d.path(), None).err().unwrap().to_string();
    assert_eq!(
        err,
        format!(
            "{}: not a dataset: expected dataset.json (native), sailvos3d.json (PSG4D-GTA) or psg4d_hoi.json (PSG4D-HOI)",
            d.path().display()
        )
    );
}

fn hoi_official() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    fixtures::write_hoi_official(d.path()).unwrap();
    d
}

fn official_mask(root: &Path, vid: &str, name: &str) -> std::path::PathBuf {
    root.join("HOI4D_mask").join(vid).join("mask").join(name)
}

#[test]
fn hoi_official_mask_not_transposed() {
    let h = hoi_official();
    let p = official_mask(h.path(), HOI_VIDEOS[0], "00003.npz");
    let arr = vec![0i32; 96];
    write_npz(&p, &[("array", npy_bytes(&[8, 12], &arr))]).unwrap();
    assert_error(
        &read_all(h.path(), HOI_VIDEOS[0]),
        &p,
        "array (the official layout stores masks transposed, width x height): expected shape [12, 8], found [8, 12]",
    );
}

#[test]
fn hoi_official_missing_mask_release() {
    let h = hoi_official();
    std::fs::remove_dir_all(h.path().join("HOI4D_mask").join(HOI_VIDEOS[0])).unwrap();
    let dir = h.path().join("HOI4D_mask").join(HOI_VIDEOS[0]).join("mask");
    assert_error(
        &read_all(h.path(), HOI_VIDEOS[0]),
        &dir,
        &format!(
            "no mask folder: looked for {} (HOI4D_mask comes from the PSG4D authors' separate download)",
            dir.display()
        ),
    );
}

#[test]
fn hoi_official_object_without_class() {
    let h = hoi_official();
    let p = h.path().join("psg4d_hoi.json");
    edit_json(&p, |v| v["data"][0]["object"][1]["mask_id"] = 1007.into());
    assert_error(
        &read_all(h.path(), HOI_VIDEOS[0]),
        &p,
        "data[0].object[1]: no \"category\", and class 7 of mask_id 1007 (value % 1000) is not in categories.json",
    );
}

/// Rewrites a JSON file through `f`.
fn edit_json(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(path, serde_json::to_string(&v).unwrap()).unwrap();
}

#[test]
fn hoi_lenient_skips_and_reports_each_defect() {
    use psg4d_data::lenient::summary;
    use psg4d_data::{open_dataset_with, ReadOptions};
    let h = hoi_official();
    let rgb = h
        .path()
        .join("HOI4D_release")
        .join(HOI_VIDEOS[0])
        .join("align_rgb");
    // Frame 3's RGB goes; the predicate list leaves out "on"; "next to"
    // ends at frame 9 of a 5-frame video.
    std::fs::remove_file(rgb.join("00003.jpg")).unwrap();
    let p = h.path().join("psg4d_hoi.json");
    edit_json(&p, |v| {
        v["relations"] = serde_json::json!(["picking up", "holding", "next to"]);
        v["data"][0]["relations"][3][4] = 9.into();
    });
    // Strict: the first defect stops with what was expected.
    let strict = open_dataset(h.path(), None).unwrap();
    let err = strict
        .scene_graph(HOI_VIDEOS[0], false)
        .unwrap_err()
        .to_string();
    assert_eq!(
        err,
        format!(
            "{}: data[0] (video {}): 2 problem(s) (paths in the scene-graph form):\n  $.relations[2].predicate: \"on\" is not in the vocabulary's predicates\n  $.relations[3].spans[0]: span [0, 9] outside [0, 5)",
            p.display(),
            HOI_VIDEOS[0]
        )
    );
    let err = read_all(h.path(), HOI_VIDEOS[0]);
    assert_error(
        &err,
        &rgb,
        "missing RGB file for frame 3 (the video has 5 frames); --lenient skips such frames",
    );
    // Lenient: every defect skipped and reported.
    let ds = open_dataset_with(h.path(), None, ReadOptions { lenient: true }).unwrap();
    let g = ds.scene_graph(HOI_VIDEOS[0], true).unwrap();
    assert_eq!(g.num_frames, 4);
    let got: Vec<(String, Vec<(u32, u32)>)> = g
        .relations
        .iter()
        .map(|r| {
            (
                r.predicate.clone(),
                r.spans.iter().map(|s| (s.start, s.end)).collect(),
            )
        })
        .collect();
    // holding 2–4 keeps frames 2 and 4, now 2–3.
    assert_eq!(
        got,
        vec![
            ("picking up".to_string(), vec![(1, 2)]),
            ("holding".to_string(), vec![(2, 3)])
        ]
    );
    // The hand's tube: frames 0, 1, 2, 4 of the file, renumbered 0–3.
    assert_eq!(g.entity(1).unwrap().tube.frames(), &[0, 1, 2, 3]);
    let lines = summary(&ds.skipped());
    let ann = p.display();
    assert_eq!(
        lines,
        vec![
            "--lenient skipped 3 defect(s); strict reading would have stopped at the first".to_string(),
            "  1 missing frames".to_string(),
            format!("    {}: frame 3: video {} has no RGB file for frame 3 of 5; frame skipped, later frames renumbered", rgb.display(), HOI_VIDEOS[0]),
            "  1 relations with a predicate outside the vocabulary".to_string(),
            format!("    {ann}: data[0].relations[2]: predicate \"on\" is not in the vocabulary; relation skipped"),
            "  1 spans past the video's end".to_string(),
            format!("    {ann}: data[0].relations[3]: span [0, 9] ends past the video's last frame 4; span skipped; the relation has no other span and is skipped"),
        ]
    );
    // Reading again records nothing twice.
    ds.scene_graph(HOI_VIDEOS[0], false).unwrap();
    assert_eq!(ds.skipped().len(), 3);
}

#[test]
fn gta_lenient_skips_and_reports_each_defect() {
    use psg4d_data::lenient::summary;
    use psg4d_data::{open_dataset_with, ReadOptions};
    let d = gta();
    let depth = frame(d.path(), "depth", GTA_VIDEOS[1], "000000.npy");
    std::fs::remove_file(&depth).unwrap();
    let p = d.path().join("sailvos3d.json");
    // The first video's "holding" becomes a predicate outside the list;
    // the second video's "standing on" gets a span past its last frame.
    edit_json(&p, |v| {
        v["data"][0]["relations"][0][1] = "juggling".into();
        v["data"][1]["relations"][2][3] = serde_json::json!([[0, 1], [3, 7]]);
    });
    let strict = open_dataset(d.path(), None).unwrap();
    assert_eq!(
        strict.scene_graph(GTA_VIDEOS[0], false).unwrap_err().to_string(),
        format!(
            "{}: data[0] (video {}): 1 problem(s) (paths in the scene-graph form):\n  $.relations[0].predicate: \"juggling\" is not in the vocabulary's predicates",
            p.display(),
            GTA_VIDEOS[0]
        )
    );
    let ds = open_dataset_with(d.path(), None, ReadOptions { lenient: true }).unwrap();
    let a = ds.scene_graph(GTA_VIDEOS[0], true).unwrap();
    assert_eq!(a.relations.len(), 2);
    let b = ds.scene_graph(GTA_VIDEOS[1], true).unwrap();
    // Frame 0 gone: 4 frames; "standing on" keeps [0,1] → [0,0].
    assert_eq!(b.num_frames, 4);
    let standing = b
        .relations
        .iter()
        .find(|r| r.predicate == "standing on")
        .unwrap();
    assert_eq!(standing.spans, vec![psg4d_core::Span::new(0, 0)]);
    let lines = summary(&ds.skipped());
    assert_eq!(
        lines[0],
        "--lenient skipped 3 defect(s); strict reading would have stopped at the first"
    );
    assert_eq!(lines[1], "  1 missing frames");
    assert_eq!(
        lines[2],
        format!(
            "    {}: frame 0: video {} has no such file for frame 0 of 5; frame skipped, later frames renumbered",
            depth.display(),
            GTA_VIDEOS[1]
        )
    );
    assert_eq!(
        lines[4],
        format!(
            "    {}: data[0].relations[0]: predicate \"juggling\" is not in the vocabulary; relation skipped",
            p.display()
        )
    );
    assert_eq!(
        lines[6],
        format!(
            "    {}: data[1].relations[2]: span [3, 7] ends past the video's last frame 4; span skipped",
            p.display()
        )
    );
}
