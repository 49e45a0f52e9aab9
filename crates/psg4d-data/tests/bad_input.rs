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
