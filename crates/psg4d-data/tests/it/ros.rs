//! The bag readers against recordings written by `rosbags` (an
//! independent implementation; `tests/fixtures/ros/README.md`): every
//! format and encoding gives the native video's frames, and damaged or
//! unusable recordings are reported exactly.

use psg4d_data::native::NativeVideo;
use psg4d_data::ros::video::{BagOptions, BagVideo};
use psg4d_data::ros::{open_bag, video::topics};
use psg4d_data::Video;
use std::path::{Path, PathBuf};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ros")
}

fn native() -> NativeVideo {
    NativeVideo::open(&fixtures().join("video"), "hoi_test_0000").unwrap()
}

fn bag(name: &str) -> BagVideo {
    BagVideo::open(&fixtures().join("bags").join(name), &BagOptions::default()).unwrap()
}

fn open_err(path: &Path) -> String {
    match BagVideo::open(path, &BagOptions::default()) {
        Ok(_) => panic!("{} opened", path.display()),
        Err(e) => e.to_string(),
    }
}

/// (recording, format, colour exact, depth: exact or the largest error
/// allowed at 1 m, growing with depth squared).
const ALL: [(&str, &str, bool, Option<f64>); 6] = [
    ("mcap_raw", "rosbag2 mcap", true, None),
    ("mcap_zstd", "rosbag2 mcap", true, None),
    ("sqlite_raw", "rosbag2 sqlite3", true, None),
    ("ros1_bz2.bag", "ros1 bag", true, None),
    ("ros1_lz4.bag", "ros1 bag", true, None),
    // JPEG colour; 32-bit depth quantised as inverse depth (A = 10100).
    ("mcap_jpeg", "rosbag2 mcap", false, Some(1.0 / 10100.0)),
];

#[test]
fn every_format_and_encoding_reads_the_native_frames() {
    let n = native();
    for (name, format, exact_colour, depth_tol) in ALL {
        let b = bag(name);
        assert_eq!(b.bag().format(), format, "{name}");
        assert_eq!(b.num_frames(), 3, "{name}");
        assert_eq!(b.size(), n.size(), "{name}");
        assert_eq!(b.fps(), Some(15.0), "{name}");
        assert_eq!(
            b.camera(0).unwrap().intrinsics,
            n.camera(0).unwrap().intrinsics,
            "{name}"
        );
        assert_eq!(b.pairing.pairs, 3, "{name}");
        assert_eq!(b.notes, Vec::<String>::new(), "{name}");
        for t in 0..3 {
            let (want, got) = (n.rgb(t).unwrap(), b.rgb(t).unwrap());
            if exact_colour {
                assert_eq!(got, want, "{name} frame {t}");
            } else {
                let diff: f64 = want
                    .as_raw()
                    .iter()
                    .zip(got.as_raw())
                    .map(|(a, b)| (*a as f64 - *b as f64).abs())
                    .sum::<f64>()
                    / want.as_raw().len() as f64;
                // PIL decodes frame 0 to a mean error of 13.89 as well (32x24
                // frames of sharp edges; a channel swap would be over 40).
                assert!(diff < 16.0, "{name} frame {t}: mean JPEG error {diff}");
            }
            let (want, got) = (n.depth(t).unwrap(), b.depth(t).unwrap());
            match depth_tol {
                None => assert_eq!(got.metres, want.metres, "{name} frame {t}"),
                Some(tol) => {
                    for (a, g) in want.metres.iter().zip(&got.metres) {
                        let (a, g) = (*a as f64, *g as f64);
                        assert_eq!(a == 0.0, g == 0.0, "{name}: missing depth kept missing");
                        assert!(
                            (g - a).abs() <= tol * a * a + 1e-6,
                            "{name}: {a} read as {g}"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn topics_are_listed_with_their_counts_and_times() {
    let b = open_bag(&fixtures().join("bags/ros1_lz4.bag")).unwrap();
    let t = topics(b.as_ref());
    let rows: Vec<(&str, &str, usize)> = t
        .iter()
        .map(|t| (t.topic.as_str(), t.msgtype.as_str(), t.count))
        .collect();
    assert_eq!(
        rows,
        [
            (
                "/camera/color/image_raw/compressed",
                "sensor_msgs/msg/CompressedImage",
                3
            ),
            (
                "/camera/aligned_depth_to_color/image_raw/compressedDepth",
                "sensor_msgs/msg/CompressedImage",
                3
            ),
            ("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", 3)
        ]
    );
    // 15 Hz from 1 700 000 000 s; depth stamped 3 ms after colour.
    assert_eq!(t[0].first_ns, 1_700_000_000_000_000_000);
    assert_eq!(t[0].last_ns, 1_700_000_000_133_333_333);
    assert_eq!(t[1].first_ns, 1_700_000_000_003_000_000);
}

#[test]
fn the_topics_chosen_are_said_with_the_reason() {
    let b = bag("mcap_raw");
    assert_eq!(
        b.choice.why,
        [
            "colour: /camera/color/image_raw (the only colour stream: rgb8, 3 messages)",
            "depth: /camera/aligned_depth_to_color/image_raw (the only depth stream: 16UC1, 3 messages)",
            "camera info: /camera/color/camera_info (shares the most of its name with the colour topic)"
        ]
    );
}

/// rosbags writes this small recording as one chunk (schemas, channels
/// and messages, 43..14 774), message indexes, a metadata record
/// (14 963..16 290), `DataEnd`, then the summary.
#[test]
fn a_recording_cut_short_keeps_every_complete_message_and_says_where() {
    let src = fixtures().join("bags/mcap_raw/mcap_raw.mcap");
    let bytes = std::fs::read(&src).unwrap();
    assert_eq!(bytes.len(), 18_122);
    let d = tempfile::tempdir().unwrap();
    let cut = |n: usize| {
        let p = d.path().join(format!("cut{n}.mcap"));
        std::fs::write(&p, &bytes[..n]).unwrap();
        p
    };
    // Inside the chunk: nothing complete survives, and the video says why.
    let p = cut(10_000);
    let b = open_bag(&p).unwrap();
    assert_eq!(b.messages().len(), 0);
    let note = "cut short at byte 43: a record (opcode 0x06) declares 14722 bytes but the file has 9948 left; every complete message before it was read";
    assert_eq!(b.notes(), [note]);
    let e = open_err(&p);
    assert!(
        e.ends_with(&format!("the image topics are: none ({note})")),
        "{e}"
    );
    // Inside the metadata record, after the chunk: every message is kept.
    let p = cut(16_000);
    let b = open_bag(&p).unwrap();
    assert_eq!(b.messages().len(), 9);
    assert_eq!(
        b.notes(),
        ["cut short at byte 14963: a record (opcode 0x0c) declares 1318 bytes but the file has 1028 left; every complete message before it was read"]
    );
    let v = BagVideo::open(&p, &BagOptions::default()).unwrap();
    assert_eq!(v.num_frames(), 3);
    assert_eq!(v.rgb(2).unwrap(), native().rgb(2).unwrap());
    // At a record boundary before DataEnd: no footer.
    let b = open_bag(&cut(16_290)).unwrap();
    assert_eq!(b.messages().len(), 9);
    assert_eq!(
        b.notes(),
        ["no footer: the recording ends after its last complete record at byte 16290 (cut short while recording?); every message was read"]
    );
    // Fewer than 9 bytes of a record header.
    let b = open_bag(&cut(16_295)).unwrap();
    assert_eq!(
        b.notes(),
        ["cut short at byte 16290: 5 bytes where a record header needs 9; every complete message before it was read"]
    );
}

#[test]
fn a_ros1_message_longer_than_the_file_is_a_cut() {
    let src = fixtures().join("bags/ros1_unordered.bag");
    let mut bytes = std::fs::read(&src).unwrap();
    let d = tempfile::tempdir().unwrap();
    // The bag header record starts after the 13-byte magic: header length,
    // header, then the data length, made huge.
    let hl = u32::from_le_bytes(bytes[13..17].try_into().unwrap()) as usize;
    let at = 17 + hl;
    bytes[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    let p = d.path().join("long.bag");
    std::fs::write(&p, &bytes).unwrap();
    let b = open_bag(&p).unwrap();
    assert_eq!(b.messages().len(), 0);
    assert_eq!(
        b.notes(),
        [format!(
            "cut short at byte 13: a record declares {} data bytes, {} are left; every complete message before it was read",
            u32::MAX,
            bytes.len() - at - 4
        )]
    );
}

#[test]
fn a_corrupt_chunk_is_named_and_the_others_still_read() {
    let src = fixtures().join("bags/mcap_zstd/mcap_zstd.mcap");
    let mut bytes = std::fs::read(&src).unwrap();
    // The first chunk record (opcode 0x06) after the header record.
    let at = bytes.iter().position(|&b| b == 0x06).unwrap();
    let zstd = bytes[at..]
        .windows(4)
        .position(|w| w == [0x28, 0xb5, 0x2f, 0xfd])
        .unwrap()
        + at;
    for b in &mut bytes[zstd + 12..zstd + 40] {
        *b ^= 0x5a;
    }
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("bad.mcap");
    std::fs::write(&p, &bytes).unwrap();
    let b = open_bag(&p).unwrap();
    assert!(b.messages().len() < 9);
    let note = &b.notes()[0];
    assert!(
        note.starts_with(&format!("{}: chunk at byte {at}: zstd data: ", p.display()))
            && note.ends_with("; its messages are left out"),
        "{note}"
    );
}

#[test]
fn unusable_recordings_say_what_is_missing() {
    let f = |n: &str| fixtures().join("bags").join(n);
    let e = open_err(&f("mcap_yuv"));
    assert!(
        e.ends_with("no colour image stream (sensor_msgs/Image in rgb8, bgr8, rgba8, bgra8, mono8 or CompressedImage jpeg/png); the image topics are: /camera/color/image_raw (sensor_msgs/msg/Image, yuv422); /camera/aligned_depth_to_color/image_raw (sensor_msgs/msg/Image, 16UC1)"),
        "{e}"
    );
    let e = open_err(&f("mcap_colour_only"));
    assert!(
        e.ends_with("no depth image stream (sensor_msgs/Image in 16UC1, mono16, 32FC1 or CompressedImage compressedDepth); the image topics are: /camera/color/image_raw (sensor_msgs/msg/Image, rgb8)"),
        "{e}"
    );
    let e = open_err(&f("mcap_sizes"));
    assert!(
        e.ends_with("colour (/camera/color/image_raw) is 32x24 but depth (/camera/aligned_depth_to_color/image_raw) is 16x12: the depth is not registered to the colour camera; record the registered stream (for example aligned_depth_to_color) or give it with --depth-topic"),
        "{e}"
    );
    let e = open_err(&f("../video/camera.json").with_extension("bag"));
    assert!(e.contains("camera.bag"), "{e}");
    // A topic given that is not there lists the image topics.
    let o = BagOptions {
        rgb_topic: Some("/nope".into()),
        ..Default::default()
    };
    let e = BagVideo::open(&f("mcap_raw"), &o)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.ends_with("--rgb-topic /nope: no image topic of that name; the image topics are: /camera/color/image_raw (sensor_msgs/msg/Image, rgb8); /camera/aligned_depth_to_color/image_raw (sensor_msgs/msg/Image, 16UC1)"),
        "{e}"
    );
}

#[test]
fn stamps_out_of_order_are_sorted_and_reported() {
    let b = bag("ros1_unordered.bag");
    let n = native();
    assert_eq!(b.pairing.out_of_order, 1);
    assert_eq!(
        b.notes,
        ["1 messages had a header stamp earlier than the message before on their topic; frames are in stamp order"]
    );
    // In stamp order the frames are the native ones again.
    for t in 0..3 {
        assert_eq!(b.rgb(t).unwrap(), n.rgb(t).unwrap(), "frame {t}");
    }
}

#[test]
fn no_colour_frame_with_depth_within_the_tolerance_is_an_error() {
    // 1 ms tolerance: depth is stamped 3 ms after colour, so nothing pairs.
    let o = BagOptions {
        sync_tolerance: 0.001,
        ..Default::default()
    };
    let e = BagVideo::open(&fixtures().join("bags/mcap_raw"), &o)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.ends_with("no colour frame of /camera/color/image_raw has a depth frame of /camera/aligned_depth_to_color/image_raw within 1 ms (3 colour, 3 depth messages); widen --sync-tolerance or check the topics"),
        "{e}"
    );
}

#[test]
fn a_recording_converts_to_the_native_folder_and_resumes() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("conv");
    let v = bag("sqlite_raw");
    let r = psg4d_data::ros::convert::convert_bag(&v, &out, &psg4d_data::Silent).unwrap();
    assert_eq!((r.written, r.skipped, r.finished_before), (3, 0, false));
    let src = fixtures().join("video");
    for f in ["rgb/000000.png", "rgb/000002.png", "depth/000001.png"] {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(src.join(f)).unwrap(),
            "{f}"
        );
    }
    let back = NativeVideo::open(&out, "conv").unwrap();
    assert_eq!(
        back.camera(1).unwrap(),
        native()
            .camera(0)
            .map(|mut c| {
                c.camera_to_world = psg4d_geometry::IDENTITY;
                c
            })
            .unwrap()
    );
    assert_eq!(back.fps(), Some(15.0));
    // Killed after two frames: camera.json and frame 2 missing.
    std::fs::remove_file(out.join("camera.json")).unwrap();
    std::fs::remove_file(out.join("rgb/000002.png")).unwrap();
    let r = psg4d_data::ros::convert::convert_bag(&v, &out, &psg4d_data::Silent).unwrap();
    assert_eq!((r.written, r.skipped, r.finished_before), (1, 2, false));
    assert_eq!(
        std::fs::read(out.join("rgb/000002.png")).unwrap(),
        std::fs::read(src.join("rgb/000002.png")).unwrap()
    );
    let r = psg4d_data::ros::convert::convert_bag(&v, &out, &psg4d_data::Silent).unwrap();
    assert!(r.finished_before);
    let rec: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("recording.json")).unwrap()).unwrap();
    assert_eq!(rec["rgb_topic"], "/camera/color/image_raw");
    assert_eq!(
        rec["stamps_ns"],
        serde_json::json!([
            1_700_000_000_000_000_000i64,
            1_700_000_000_066_666_666i64,
            1_700_000_000_133_333_333i64
        ])
    );
}

/// RealSense Viewer's layout (depth from its own 28×21 camera, a shifted
/// colour camera, 0.5 mm units): the depth comes back registered to the
/// colour camera, close to the native video's own registered depth
/// wherever a depth pixel lands (the exact per-pixel check against numpy
/// is `tools/ros/test_bags.py`).
#[test]
fn realsense_depth_is_registered_to_the_colour_camera() {
    let n = native();
    let b = bag("realsense.bag");
    assert_eq!(
        b.notes,
        vec![
            "Depth Units 0.0005 m per count, as recorded on /device_0/sensor_0/option/Depth Units/value".to_string(),
            "depth (/device_0/sensor_0/Depth_0, 28x21) registered to the colour camera (/device_0/sensor_1/Color_0, 32x24) with the recorded extrinsics: nearest depth per colour pixel".to_string(),
        ]
    );
    assert_eq!(b.size(), n.size());
    assert_eq!(b.choice.rgb, "/device_0/sensor_1/Color_0/image/data");
    assert_eq!(b.choice.depth, "/device_0/sensor_0/Depth_0/image/data");
    for t in 0..3 {
        let (want, got) = (n.depth(t).unwrap(), b.depth(t).unwrap());
        assert_eq!((got.width, got.height), (32, 24));
        let (mut both, mut close, mut had) = (0, 0, 0);
        for (w, g) in want.metres.iter().zip(&got.metres) {
            had += (*w > 0.0) as usize;
            if *w > 0.0 && *g > 0.0 {
                both += 1;
                // Within the 0.5 mm quantisation, or an edge pixel where
                // a nearer surface moved over by the shift won.
                close += ((w - g).abs() <= 0.00051) as usize;
            }
        }
        assert!(
            both * 2 > had,
            "frame {t}: {both} of {had} pixels have depth"
        );
        assert!(close * 10 >= both * 9, "frame {t}: {close} of {both} close");
    }
}
