//! The published layouts load, convert to native, and keep masks and relations.

use psg4d_core::{Mask, Rle, SceneGraph4D, Span};
use psg4d_data::fixtures::{self, FRAMES, HEIGHT, WIDTH};
use psg4d_data::{convert_to_native, open_dataset, Dataset, Layout, Silent};

fn expected_tube(v: u32, id: u32, ids: [u32; 4]) -> Vec<(u32, Rle)> {
    (0..FRAMES)
        .filter_map(|t| {
            let rle = Rle::encode_label(HEIGHT, WIDTH, &fixtures::labels(t, v, ids), id);
            (rle.area() > 0).then_some((t, rle))
        })
        .collect()
}

fn tube_of(g: &SceneGraph4D, id: u32) -> Vec<(u32, Rle)> {
    g.entity(id)
        .unwrap()
        .tube
        .iter()
        .map(|(t, m)| match m {
            Mask::Pixels(r) => (t, r.clone()),
            Mask::Points(_) => panic!("pixel masks expected"),
        })
        .collect()
}

fn check_graph(ds: &dyn Dataset, ids: [u32; 4], videos: &[&str]) {
    for (v, vid) in videos.iter().enumerate() {
        let g = ds.scene_graph(vid, true).unwrap();
        assert_eq!((g.num_frames, g.height, g.width), (FRAMES, HEIGHT, WIDTH));
        for id in ids {
            assert_eq!(
                tube_of(&g, id),
                expected_tube(v as u32, id, ids),
                "entity {id} of {vid}"
            );
        }
        // The bottle is absent in frame 0: its tube starts at frame 1.
        assert_eq!(g.entity(ids[1]).unwrap().tube.frames(), &[1, 2, 3, 4]);
        let light = ds.scene_graph(vid, false).unwrap();
        assert!(light.entities.iter().all(|e| e.tube.is_empty()));
        assert_eq!(light.relations, g.relations);
    }
}

#[test]
fn gta_fixture_reads_with_sailvos_geometry() {
    let dir = tempfile::tempdir().unwrap();
    fixtures::write_gta(dir.path()).unwrap();
    let ds = open_dataset(dir.path(), None).unwrap();
    assert_eq!(ds.layout(), Layout::Gta);
    assert_eq!(ds.vocabulary().thing(), &["person", "bottle", "chair"]);
    assert_eq!(
        ds.notes(),
        vec!["vocabulary: thing name \"chair\" repeated; later copy ignored"]
    );
    check_graph(ds.as_ref(), fixtures::GTA_IDS, &fixtures::GTA_VIDEOS);
    let g = ds.scene_graph(fixtures::GTA_VIDEOS[0], false).unwrap();
    let r = &g.relations[1];
    assert_eq!((r.subject, r.object, r.predicate.as_str()), (7, 1, "on"));
    assert_eq!(r.spans, vec![Span::new(1, 1), Span::new(4, 4)]);

    let video = ds.video(fixtures::GTA_VIDEOS[1]).unwrap();
    let depth = video.depth(2).unwrap();
    for y in 0..HEIGHT {
        for x in 0..WIDTH {
            let d = depth.at(x, y).unwrap() as f64;
            assert!(
                (d - fixtures::depth_at(y)).abs() < 1e-4,
                "depth {d} at ({x}, {y})"
            );
        }
    }
    let cam = video.camera(3).unwrap();
    assert_eq!((cam.intrinsics.fx, cam.intrinsics.fy), (10.0, 10.0));
    assert_eq!((cam.intrinsics.cx, cam.intrinsics.cy), (5.5, 3.5));
    // World-to-camera translates x by -0.3 at frame 3: the camera sits at x = +0.3.
    assert!((cam.camera_to_world[0][3] - 0.3).abs() < 1e-12);
    assert!((cam.camera_to_world[2][3] - 1.5).abs() < 1e-12);
    // Axes flipped to +Y down, +Z forward.
    assert_eq!(cam.camera_to_world[1][1], -1.0);
    assert_eq!(cam.camera_to_world[2][2], -1.0);
    let rgb = video.rgb(0).unwrap();
    assert_eq!(rgb.dimensions(), (WIDTH, HEIGHT));
}

#[test]
fn hoi_fixture_reads_with_class_rule() {
    let dir = tempfile::tempdir().unwrap();
    fixtures::write_hoi(dir.path()).unwrap();
    let ds = open_dataset(dir.path(), None).unwrap();
    assert_eq!(ds.layout(), Layout::Hoi);
    check_graph(ds.as_ref(), fixtures::HOI_IDS, &fixtures::HOI_VIDEOS);
    assert_eq!(
        ds.notes(),
        vec![
            "layout: the dataset README's tree (videos/, HOI4D_depth_video/, HOI4D_annotations/<path>/2Dseg)",
            "masks found under 2Dseg/ with 5-digit frame names"
        ]
    );
    let g = ds.scene_graph(fixtures::HOI_VIDEOS[0], false).unwrap();
    let r = &g.relations[0];
    assert_eq!(
        (r.subject, r.object, r.predicate.as_str()),
        (1001, 1005, "picking up")
    );
    assert_eq!(r.spans, vec![Span::new(1, 2)]);
    assert_eq!(g.fps, Some(15.0));
    let video = ds.video(fixtures::HOI_VIDEOS[0]).unwrap();
    assert_eq!(video.depth(4).unwrap().at(0, 7), Some(2.7));
    assert_eq!(video.camera(0).unwrap().intrinsics.fy, 9.5);
}

fn round_trip(write: fn(&std::path::Path) -> psg4d_data::Result<()>) {
    let src_dir = tempfile::tempdir().unwrap();
    write(src_dir.path()).unwrap();
    let src = open_dataset(src_dir.path(), None).unwrap();
    let dst_dir = tempfile::tempdir().unwrap();
    let report = convert_to_native(src.as_ref(), dst_dir.path(), &Silent).unwrap();
    assert_eq!(report.converted, src.video_ids());
    assert!(report.skipped.is_empty());
    let dst = open_dataset(dst_dir.path(), None).unwrap();
    assert_eq!(dst.layout(), Layout::Native);
    assert_eq!(dst.vocabulary(), src.vocabulary());
    assert_eq!(dst.splits(), src.splits());
    for id in src.video_ids() {
        let a = src.scene_graph(&id, true).unwrap();
        let b = dst.scene_graph(&id, true).unwrap();
        assert_eq!(a.relations, b.relations, "{id}");
        for e in &a.entities {
            assert_eq!(tube_of(&a, e.id), tube_of(&b, e.id), "{id} entity {}", e.id);
            assert_eq!(b.entity(e.id).unwrap().category, e.category);
        }
        let (va, vb) = (src.video(&id).unwrap(), dst.video(&id).unwrap());
        assert_eq!(vb.num_frames(), FRAMES);
        for t in 0..FRAMES {
            assert_eq!(va.rgb(t).unwrap(), vb.rgb(t).unwrap());
            assert_eq!(va.panoptic(t).unwrap(), vb.panoptic(t).unwrap());
            let (da, db) = (va.depth(t).unwrap(), vb.depth(t).unwrap());
            for (x, y) in da.metres.iter().zip(&db.metres) {
                assert!((x - y).abs() <= 0.0005 + 1e-6, "{x} vs {y}");
            }
            let (ca, cb) = (va.camera(t).unwrap(), vb.camera(t).unwrap());
            assert_eq!(ca, cb);
        }
    }
    // A rerun skips every finished video.
    let again = convert_to_native(src.as_ref(), dst_dir.path(), &Silent).unwrap();
    assert!(again.converted.is_empty());
    assert_eq!(again.skipped, src.video_ids());
    // A video whose scene graph is missing (killed mid-run) is redone.
    let first = psg4d_data::native::video_dir_name(&src.video_ids()[0]);
    std::fs::remove_file(dst_dir.path().join(first).join("scene_graph.json")).unwrap();
    let third = convert_to_native(src.as_ref(), dst_dir.path(), &Silent).unwrap();
    assert_eq!(third.converted, vec![src.video_ids()[0].clone()]);
}

#[test]
fn gta_converts_to_native_losslessly() {
    round_trip(fixtures::write_gta);
}

#[test]
fn hoi_converts_to_native_losslessly() {
    round_trip(fixtures::write_hoi);
}

#[test]
fn hoi_official_layout_reads_as_the_psg4d_code_does() {
    let dir = tempfile::tempdir().unwrap();
    fixtures::write_hoi_official(dir.path()).unwrap();
    let ds = open_dataset(dir.path(), None).unwrap();
    assert_eq!(ds.layout(), Layout::Hoi);
    let ids = [fixtures::HOI_VIDEOS[0], "hoi-2"];
    assert_eq!(ds.video_ids(), ids);
    // No "objects" list: the classes of categories.json, in id order.
    assert_eq!(
        ds.vocabulary().thing(),
        &["hand", "floor", "table", "bottle", "mug"]
    );
    for (v, vid) in ids.iter().enumerate() {
        let g = ds.scene_graph(vid, true).unwrap();
        assert_eq!((g.num_frames, g.height, g.width), (FRAMES, HEIGHT, WIDTH));
        assert_eq!(g.fps, Some(15.0));
        // Entities are object_ids; their tubes are the pixels holding the
        // matching mask_id, read through the transpose.
        for (oid, mid) in fixtures::HOI_OBJECT_IDS.iter().zip(fixtures::HOI_IDS) {
            assert_eq!(
                tube_of(&g, *oid),
                expected_tube(v as u32, mid, fixtures::HOI_IDS),
                "entity {oid} of {vid}"
            );
        }
        let cats: Vec<&str> = g.entities.iter().map(|e| e.category.as_str()).collect();
        assert_eq!(cats, ["hand", "bottle", "floor", "table"]);
        let r = &g.relations[0];
        assert_eq!(
            (r.subject, r.object, r.predicate.as_str(), r.spans.clone()),
            (1, 2, "picking up", vec![Span::new(1, 2)])
        );
    }
    // pycocotools on the stored array, frame 2 of the first video:
    // mask.encode(np.asfortranarray((array.T == mask_id).astype(np.uint8))).
    let g = ds.scene_graph(ids[0], true).unwrap();
    let coco = |oid: u32| match g.entity(oid).unwrap().tube.get(2).unwrap() {
        Mask::Pixels(r) => r.to_coco_string(),
        Mask::Points(_) => unreachable!(),
    };
    assert_eq!(
        [coco(1), coco(2), coco(3), coco(4)],
        [
            "a053000g1",
            "d12Z1",
            "626000000000000000000000",
            "02600O100001O000000000000"
        ]
    );
    let video = ds.video("hoi-2").unwrap();
    assert_eq!(video.depth(4).unwrap().at(0, 7), Some(2.7));
    assert_eq!(video.camera(0).unwrap().intrinsics.fy, 9.5);
    assert_eq!(
        ds.notes(),
        vec![
            "psg4d_hoi.json has no \"objects\": categories.json names used as thing classes, in class-id order",
            "psg4d_hoi.json has no \"relations\" list: predicates collected from the videos in order of appearance",
            "layout: the PSG4D code's tree (HOI4D_release/<path>/align_rgb, align_depth; HOI4D_mask/<path>/mask, masks stored transposed)",
            "no \"meta\": frame count and size taken from the RGB files (ZY20210800001/H1/C5/N19/S100/s02/T1: 5 frames of 12x8), 15 fps assumed (the decoding rate)",
            "masks found under HOI4D_mask/<path>/mask/ with 5-digit frame names",
            "no \"meta\": frame count and size taken from the RGB files (hoi-2: 5 frames of 12x8), 15 fps assumed (the decoding rate)",
        ]
    );
}

#[test]
fn hoi_official_layout_converts_to_native_losslessly() {
    round_trip(fixtures::write_hoi_official);
}

#[test]
fn hoi_readme_spelling_of_the_annotation_file_is_read() {
    let dir = tempfile::tempdir().unwrap();
    fixtures::write_hoi_official(dir.path()).unwrap();
    std::fs::rename(
        dir.path().join("psg4d_hoi.json"),
        dir.path().join("pag4d_hoi.json"),
    )
    .unwrap();
    let ds = open_dataset(dir.path(), None).unwrap();
    assert_eq!(ds.layout(), Layout::Hoi);
    assert_eq!(
        ds.notes()[0],
        "annotations read from pag4d_hoi.json (the README's spelling of psg4d_hoi.json)"
    );
    assert_eq!(ds.scene_graph("hoi-2", true).unwrap().relations.len(), 4);
}

#[test]
fn hoi_official_mask_values_without_an_object_are_void_and_said() {
    let dir = tempfile::tempdir().unwrap();
    fixtures::write_hoi_official(dir.path()).unwrap();
    // Drop the table's object entry (mask_id 1004) and its relation. Its
    // pixels: the top two rows (24 px) less the hand's 3 in row 1, in 5
    // frames.
    let p = dir.path().join("psg4d_hoi.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    for video in v["data"].as_array_mut().unwrap() {
        video["object"].as_array_mut().unwrap().truncate(3);
        video["relations"].as_array_mut().unwrap().remove(2);
    }
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
    let src = open_dataset(dir.path(), None).unwrap();
    let g = src.scene_graph(fixtures::HOI_VIDEOS[0], true).unwrap();
    assert_eq!(g.entities.len(), 3);
    let want = format!(
        "video {}: mask ids not in the annotation's object list, treated as void: 1004 (105 px in 5 frames)",
        fixtures::HOI_VIDEOS[0]
    );
    assert!(src.notes().contains(&want), "{:?}", src.notes());
    // A fresh reader: convert reports it itself, and writes those pixels
    // as unlabelled.
    let fresh = open_dataset(dir.path(), None).unwrap();
    let dst = tempfile::tempdir().unwrap();
    let report = convert_to_native(fresh.as_ref(), dst.path(), &Silent).unwrap();
    assert!(report.notes.contains(&want), "{:?}", report.notes);
    let native = open_dataset(dst.path(), None).unwrap();
    let pan = native
        .video(fixtures::HOI_VIDEOS[0])
        .unwrap()
        .panoptic(0)
        .unwrap();
    assert_eq!(pan.ids[0], 0);
}
