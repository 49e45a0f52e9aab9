//! `psg4d_viz::rrd`: a fixture video written as a Rerun recording and read
//! back with the SDK's own `.rrd` decoder. Feature `rerun`
//! (`cargo test -p psg4d-viz --features rerun`).
#![cfg(feature = "rerun")]

use psg4d_data::fixtures;
use psg4d_viz::rrd::{write_recording, RecordingOptions};
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};
use std::collections::{BTreeMap, BTreeSet};

/// Per entity path: the `frame` values of its rows (empty for static data),
/// and the timelines it was logged on.
#[derive(Default, Debug)]
struct Logged {
    frames: BTreeSet<i64>,
    rows: usize,
    timelines: BTreeSet<String>,
    is_static: bool,
}

fn read_back(path: &std::path::Path) -> BTreeMap<String, Logged> {
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut out: BTreeMap<String, Logged> = BTreeMap::new();
    let mut chunks = 0;
    for msg in DecoderApp::decode_eager(file).expect("an .rrd stream") {
        let msg = msg.expect("a decodable message");
        if let LogMsg::ArrowMsg(_, arrow) = msg {
            let chunk = Chunk::from_arrow_msg(&arrow).expect("a chunk");
            chunks += 1;
            let e = out.entry(chunk.entity_path().to_string()).or_default();
            e.rows += chunk.num_rows();
            e.is_static |= chunk.is_static();
            for (name, col) in chunk.timelines() {
                e.timelines.insert(name.to_string());
                if *name == "frame" {
                    e.frames.extend(col.times_raw().iter().copied());
                }
            }
        }
    }
    assert!(chunks > 0, "no chunks in {}", path.display());
    out
}

#[test]
fn fixture_video_round_trips_through_an_rrd_file() {
    let dir = tempfile::tempdir().unwrap();
    fixtures::write_hoi(dir.path()).unwrap();
    let ds = psg4d_data::open_dataset(dir.path(), None).unwrap();
    let id = fixtures::HOI_VIDEOS[0];
    let video = ds.video(id).unwrap();
    let graph = ds.scene_graph(id, true).unwrap();
    let n = video.num_frames();
    assert_eq!(n, fixtures::FRAMES);

    let out = dir.path().join("out.rrd");
    let summary = write_recording(&out, video.as_ref(), &graph, &RecordingOptions::default())
        .expect("recording written");
    assert!(out.is_file());
    assert!(!dir.path().join("out.rrd.partial").exists());
    assert_eq!(summary.frames, n);
    assert!(summary.points > 0);
    assert_eq!(summary.relations, graph.relations.len());

    let logged = read_back(&out);
    let paths: Vec<&str> = logged.keys().map(|s| s.as_str()).collect();
    let all: BTreeSet<i64> = (0..n as i64).collect();
    for p in [
        "/world/camera",
        "/world/camera/image",
        "/world/camera/image/rgb",
        "/world/camera/image/panoptic",
        "/world/camera/image/depth",
        "/world/points",
    ] {
        let e = logged
            .get(p)
            .unwrap_or_else(|| panic!("{p} missing; have {paths:?}"));
        assert_eq!(e.frames, all, "{p}: frames logged");
        assert_eq!(e.rows, n as usize, "{p}: one row per frame");
        // The fixture has an fps (15), so the time timeline is there too.
        assert!(e.timelines.contains("time"), "{p}: {:?}", e.timelines);
    }
    // Static: the annotation context and the relation summary.
    assert!(logged["/world"].is_static, "annotation context is static");
    assert!(logged["/relations/summary"].is_static);
    // Relation spans as text: a start and an end entry per span.
    let spans: usize = graph.relations.iter().map(|r| r.spans.len()).sum();
    assert_eq!(logged["/relations/log"].rows, 2 * spans);
    // A timeline series per relation, a value per frame.
    let series: Vec<&String> = logged
        .keys()
        .filter(|p| p.starts_with("/relations/timeline/"))
        .collect();
    assert_eq!(series.len(), graph.relations.len(), "{series:?}");
    for s in series {
        assert_eq!(logged[s].frames, all, "{s}");
    }
    // A centroid track per entity seen in the cloud, named category-id.
    let tracks: Vec<&String> = logged
        .keys()
        .filter(|p| p.starts_with("/world/tracks/") && !p.ends_with("/centroid"))
        .collect();
    assert_eq!(tracks.len(), summary.tracks, "{tracks:?}");
    assert!(summary.tracks >= 2, "{tracks:?}");
    for e in &graph.entities {
        let p = format!("/world/tracks/{}-{}", e.category, e.id);
        if logged.contains_key(&p) {
            assert!(logged.contains_key(&format!("{p}/centroid")));
        }
    }
    assert!(
        logged
            .keys()
            .any(|p| p.starts_with("/world/tracks/bottle-")),
        "{paths:?}"
    );
}

#[test]
fn every_k_th_frame_and_size_mismatch() {
    let dir = tempfile::tempdir().unwrap();
    fixtures::write_hoi(dir.path()).unwrap();
    let ds = psg4d_data::open_dataset(dir.path(), None).unwrap();
    let id = fixtures::HOI_VIDEOS[1];
    let video = ds.video(id).unwrap();
    let mut graph = ds.scene_graph(id, true).unwrap();
    let out = dir.path().join("every2.rrd");
    let opts = RecordingOptions {
        every: 2,
        ..Default::default()
    };
    let s = write_recording(&out, video.as_ref(), &graph, &opts).unwrap();
    assert_eq!(s.frames, fixtures::FRAMES.div_ceil(2));
    let logged = read_back(&out);
    let want: BTreeSet<i64> = (0..fixtures::FRAMES as i64).step_by(2).collect();
    assert_eq!(logged["/world/camera/image/rgb"].frames, want);

    graph.width += 1;
    let bad = dir.path().join("bad.rrd");
    let err = write_recording(&bad, video.as_ref(), &graph, &opts).unwrap_err();
    assert!(err.to_string().contains("13x8"), "{err}");
    assert!(!bad.exists());
}
