//! Files made to hurt: each case asserts the exact error (or the exact
//! result, where the file is valid but extreme) and a ceiling on the peak
//! heap while it is read, measured by a counting allocator. The cases run
//! one after another in a single test so that the peaks are their own.

use psg4d_core::io::MAX_JSON_BYTES;
use psg4d_core::{parse_scene_graph, read_scene_graph, Rle};
use std::path::Path;

use crate::common::peak;

const MIB: usize = 1 << 20;

/// One case's outcome, for the summary.
struct Seen {
    name: &'static str,
    peak: usize,
}

fn check<T, E: std::fmt::Display>(
    seen: &mut Vec<Seen>,
    name: &'static str,
    ceiling: usize,
    want: &str,
    f: impl FnOnce() -> Result<T, E>,
) {
    let (r, p) = peak(f);
    let got = match r {
        Ok(_) => "ok".to_string(),
        Err(e) => e.to_string(),
    };
    assert_eq!(got, want, "{name}");
    assert!(
        p <= ceiling,
        "{name}: peak heap {p} bytes, over the ceiling of {ceiling}"
    );
    seen.push(Seen { name, peak: p });
}

fn graph_json(num_frames: u64, h: u64, w: u64, counts: &str, frames: &str, span: &str) -> String {
    format!(
        r#"{{"format": "psg4d-scene-graph", "version": 1, "video_id": "v", "num_frames": {num_frames}, "height": {h}, "width": {w}, "fps": 15.0,
  "modality": "rgbd", "vocabulary": {{"thing": ["hand", "bottle"], "stuff": [], "predicates": ["holding"]}},
  "entities": [
    {{"id": 1, "category": "hand", "tube": {{"frames": {frames}, "masks": [{{"size": [{h}, {w}], "counts": "{counts}"}}, {{"size": [{h}, {w}], "counts": "{counts}"}}]}}}},
    {{"id": 2, "category": "bottle", "tube": {{"frames": {frames}, "masks": [{{"size": [{h}, {w}], "counts": "{counts}"}}, {{"size": [{h}, {w}], "counts": "{counts}"}}]}}}}
  ],
  "relations": [{{"subject": 1, "object": 2, "predicate": "holding", "spans": [{span}]}}]}}"#
    )
}

/// CRC-32 (IEEE) of `bytes`, for PNG chunks.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

fn png_chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    let mut body = kind.to_vec();
    body.extend_from_slice(data);
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc32(&body).to_be_bytes());
}

/// A PNG whose header declares `w`×`h` 8-bit RGB pixels over a tiny body.
fn huge_png(w: u32, h: u32) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    png_chunk(&mut out, b"IHDR", &ihdr);
    // A valid zlib stream of a few zero bytes.
    png_chunk(
        &mut out,
        b"IDAT",
        &[0x78, 0x9c, 0x63, 0x00, 0x00, 0x00, 0x01, 0x00, 0x01],
    );
    png_chunk(&mut out, b"IEND", &[]);
    out
}

/// An NPY version-1.0 file with header dictionary `dict` and `data` zero bytes.
fn npy_with_header(dict: &str, data: usize) -> Vec<u8> {
    let mut h = dict.to_string();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out.resize(out.len() + data, 0);
    out
}

fn safetensors(header: &str, data: usize) -> Vec<u8> {
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header.as_bytes());
    out.resize(out.len() + data, 0);
    out
}

#[test]
fn hostile_files_get_exact_errors_within_bounded_memory() {
    let _one_at_a_time = crate::serial();
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    let mut seen = Vec::new();
    let p = Path::new("g.json");

    // --- Scene graphs -----------------------------------------------------
    // An RLE whose size claims 100 000 x 100 000 and whose counts sum past it.
    let past = Rle::from_counts(1, 3, vec![1, 1, 1])
        .unwrap()
        .to_coco_string();
    let bad = graph_json(2, 100_000, 100_000, &past, "[0, 1]", "[0, 1]");
    check(
        &mut seen,
        "RLE size 100000x100000, counts summing to 3",
        MIB,
        "g.json: at $.entities[0].tube.masks[0]: counts: run lengths cover 3 pixels, expected 10000000000 for a 100000x100000 mask at line 4 column 114",
        || parse_scene_graph(bad.as_bytes(), p),
    );
    // The same size, honestly covered by three runs: valid, and read,
    // validated and evaluated without ever decoding 10^10 pixels.
    let honest = Rle::from_counts(100_000, 100_000, vec![u32::MAX, u32::MAX, 1_410_065_410])
        .unwrap()
        .to_coco_string();
    let big = graph_json(2, 100_000, 100_000, &honest, "[0, 1]", "[0, 1]");
    check(
        &mut seen,
        "RLE 100000x100000 (10^10 pixels) read, validated, evaluated",
        MIB,
        "ok",
        || -> Result<(), String> {
            let g = parse_scene_graph(big.as_bytes(), p).map_err(|e| e.to_string())?;
            assert!(psg4d_core::validate(&g).is_empty());
            let (records, _) =
                psg4d_eval::evaluate_video(psg4d_eval::Protocol::Psg4d, &[20], &g, Some(&g))
                    .map_err(|e| e.to_string())?;
            assert_eq!(records.len(), 1);
            assert_eq!(
                (records[0].hit.clone(), records[0].soft.clone()),
                (vec![true], vec![1.0])
            );
            Ok(())
        },
    );
    // A video of 10^9 frames with a tube and a relation spanning all of them.
    let long = Rle::from_counts(4, 4, vec![16]).unwrap().to_coco_string();
    let forever = graph_json(
        1_000_000_000,
        4,
        4,
        &long,
        "[0, 999999999]",
        "[0, 999999999]",
    );
    check(
        &mut seen,
        "10^9 frames declared, a tube and a span over all of them",
        MIB,
        "ok",
        || -> Result<(), String> {
            let g = parse_scene_graph(forever.as_bytes(), p).map_err(|e| e.to_string())?;
            assert!(psg4d_core::validate(&g).is_empty());
            let (records, _) =
                psg4d_eval::evaluate_video(psg4d_eval::Protocol::Psg4d, &[20], &g, Some(&g))
                    .map_err(|e| e.to_string())?;
            assert_eq!(records.len(), 1);
            Ok(())
        },
    );
    // JSON nested 100 000 levels deep.
    let nested = format!(
        r#"{{"format": "psg4d-scene-graph", "extra": {}{}}}"#,
        "[".repeat(100_000),
        "]".repeat(100_000)
    );
    check(
        &mut seen,
        "JSON nested 100000 levels",
        MIB,
        &format!(
            "g.json: at $.extra{}: recursion limit exceeded at line 1 column 168",
            "[0]".repeat(126)
        ),
        || parse_scene_graph(nested.as_bytes(), p),
    );
    // A 2 GiB string field: refused from the file's size, before reading.
    let huge = dir.join("huge.json");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&huge).unwrap();
        f.write_all(br#"{"format": "psg4d-scene-graph", "video_id": ""#)
            .unwrap();
        f.set_len(2 * (1 << 30) + 16).unwrap(); // sparse: no disk used
    }
    check(
        &mut seen,
        "2 GiB string field",
        MIB,
        &format!(
            "{}: the file is 2147483664 bytes, over the {MAX_JSON_BYTES}-byte limit for this kind of file (PSG4D_MAX_JSON_BYTES raises it for JSON)",
            huge.display()
        ),
        || read_scene_graph(&huge),
    );
    // Under the limit, a long string costs what the file holds, a small
    // multiple of its size (the bytes, then the string).
    let mut long_id = graph_json(2, 4, 4, &long, "[0, 1]", "[0, 1]");
    long_id = long_id.replacen(
        r#""video_id": "v""#,
        &format!(r#""video_id": "{}""#, "x".repeat(32 * MIB)),
        1,
    );
    let long_path = dir.join("long.json");
    std::fs::write(&long_path, &long_id).unwrap();
    check(
        &mut seen,
        "32 MiB string field (under the limit)",
        3 * long_id.len(),
        "ok",
        || read_scene_graph(&long_path),
    );
    drop(long_id);

    // --- Dataset annotations that name paths outside the root -------------
    let gta = dir.join("gta");
    psg4d_data::fixtures::write_gta(&gta).unwrap();
    let ann_path = gta.join("sailvos3d.json");
    let ann = std::fs::read_to_string(&ann_path).unwrap();
    for (name, id, why) in [
        (
            "GTA video id with ..",
            "../../../etc",
            "it has a '..' component",
        ),
        ("GTA video id absolute", "/etc", "it is an absolute path"),
    ] {
        std::fs::write(&ann_path, ann.replace("ah_3b_mcs_5", id)).unwrap();
        check(
            &mut seen,
            name,
            MIB,
            &format!(
                "{}: data[0].video_id: {id:?} cannot name a folder inside the dataset ({why})",
                ann_path.display()
            ),
            || psg4d_data::open_dataset(&gta, None),
        );
    }
    std::fs::write(&ann_path, &ann).unwrap();
    // The native layout: a video id that is the parent folder.
    let native = dir.join("native");
    let src = psg4d_data::open_dataset(&gta, None).unwrap();
    psg4d_data::convert_to_native(src.as_ref(), &native, &psg4d_data::Silent).unwrap();
    let ds_path = native.join("dataset.json");
    let text = std::fs::read_to_string(&ds_path).unwrap();
    std::fs::write(&ds_path, text.replace("\"ah_3b_mcs_5\"", "\"..\"")).unwrap();
    check(
        &mut seen,
        "native video id ..",
        MIB,
        &format!(
            "{}: videos[0]: \"..\" cannot name a folder inside the dataset (it has a '..' component)",
            ds_path.display()
        ),
        || psg4d_data::open_dataset(&native, None),
    );
    let hoi = dir.join("hoi-official");
    psg4d_data::fixtures::write_hoi_official(&hoi).unwrap();
    let ids = hoi.join("hoi4d_id.json");
    let map: serde_json::Value = serde_json::from_slice(&std::fs::read(&ids).unwrap()).unwrap();
    let short = map.as_object().unwrap().keys().next().unwrap().clone();
    std::fs::write(
        &ids,
        serde_json::json!({&short: "ZY2021/../../../../tmp"}).to_string(),
    )
    .unwrap();
    check(
        &mut seen,
        "HOI path (hoi4d_id.json) with ..",
        MIB,
        &format!(
            "{}: {short:?}: \"ZY2021/../../../../tmp\" cannot name a folder inside the dataset (it has a '..' component)",
            ids.display()
        ),
        || psg4d_data::open_dataset(&hoi, None),
    );

    // --- NPY / NPZ ----------------------------------------------------------
    let npy = npy_with_header(
        "{'descr': '<u4', 'fortran_order': False, 'shape': (99999, 99999), }",
        16,
    );
    let npy_path = dir.join("huge.npy");
    std::fs::write(&npy_path, &npy).unwrap();
    check(
        &mut seen,
        "NPY header claiming 99999x99999 over 80 bytes",
        MIB,
        &format!(
            "{}: the NPY header declares shape [99999, 99999] of 4-byte values (39999200004 bytes of data), but the file holds {} bytes in all",
            npy_path.display(),
            npy.len()
        ),
        || psg4d_data::arrays::read_npy_ids(&npy_path),
    );
    // A zip bomb in a HOI mask: 64 MiB of zeros that deflate to about 64 KiB.
    let hoi2 = dir.join("hoi");
    psg4d_data::fixtures::write_hoi(&hoi2).unwrap();
    let vid = psg4d_data::fixtures::HOI_VIDEOS[0];
    let mask = hoi2
        .join("HOI4D_annotations")
        .join(vid)
        .join("2Dseg/00000.npz");
    assert!(mask.is_file(), "{}", mask.display());
    let bomb = npy_with_header(
        "{'descr': '|u1', 'fortran_order': False, 'shape': (8192, 8192), }",
        8192 * 8192,
    );
    let unpacked = bomb.len();
    psg4d_data::arrays::write_npz(&mask, &[("array", bomb)]).unwrap();
    let packed = std::fs::metadata(&mask).unwrap().len();
    assert!(packed < 200_000, "{packed}");
    let ds = psg4d_data::open_dataset(&hoi2, None).unwrap();
    let video = ds.video(vid).unwrap();
    let limit = psg4d_data::arrays::npy_limit(12 * 8);
    check(
        &mut seen,
        "NPZ zip bomb (64 MiB in ~64 KiB)",
        MIB,
        &format!("{}: member array.npy unpacks to {unpacked} bytes, over the {limit} bytes this array may take", mask.display()),
        || video.panoptic(0),
    );
    // The same bomb with its declared sizes rewritten to look small.
    let mut zip = std::fs::read(&mask).unwrap();
    for (sig, off) in [(b"PK\x03\x04", 22), (b"PK\x01\x02", 24)] {
        let i = zip.windows(4).position(|w| w == sig).unwrap();
        zip[i + off..i + off + 4].copy_from_slice(&1000u32.to_le_bytes());
    }
    std::fs::write(&mask, &zip).unwrap();
    check(
        &mut seen,
        "NPZ zip bomb with a lying size",
        MIB,
        &format!("{}: member array.npy unpacks to more than {limit} bytes, over the {limit} bytes this array may take", mask.display()),
        || video.panoptic(0),
    );

    // --- Images -------------------------------------------------------------
    let png = dir.join("huge.png");
    std::fs::write(&png, huge_png(65_535, 65_535)).unwrap();
    check(
        &mut seen,
        "PNG declaring 65535x65535 (for a 12x8 video)",
        MIB,
        &format!(
            "{}: image is 65535x65535, expected 12x8 (the video's size)",
            png.display()
        ),
        || psg4d_data::frame::read_rgb(&png, 12, 8),
    );
    check(
        &mut seen,
        "PNG declaring 65535x65535 (for a video that claims that size)",
        MIB,
        &format!(
            "{}: image declares 65535x65535 pixels, more than its {} bytes can hold",
            png.display(),
            std::fs::metadata(&png).unwrap().len()
        ),
        || psg4d_data::frame::read_rgb(&png, 65_535, 65_535),
    );

    // --- Safetensors --------------------------------------------------------
    let st = dir.join("w.safetensors");
    for (name, bytes, want) in [
        (
            "safetensors offsets past the end",
            safetensors(r#"{"a":{"dtype":"F32","shape":[4],"data_offsets":[0,16]},"b":{"dtype":"F32","shape":[1000000],"data_offsets":[16,4000016]}}"#, 16),
            "header describes 4000016 bytes of tensor data, but the file holds 16",
        ),
        (
            "safetensors overlapping tensors",
            safetensors(r#"{"a":{"dtype":"F32","shape":[4],"data_offsets":[0,16]},"b":{"dtype":"F32","shape":[4],"data_offsets":[8,24]}}"#, 24),
            "tensor b starts at byte 8 of the data, expected 16 (tensors follow one another without gap or overlap)",
        ),
        (
            "safetensors header length 2^60",
            {
                let mut b = (1u64 << 60).to_le_bytes().to_vec();
                b.extend_from_slice(b"{}");
                b
            },
            "a header of 1152921504606846976 bytes does not fit in the 10-byte file",
        ),
    ] {
        std::fs::write(&st, &bytes).unwrap();
        check(&mut seen, name, MIB, &format!("{}: {want}", st.display()), || {
            psg4d_model::engine::check_safetensors(&st)
        });
    }

    println!("{} hostile cases, 0 panics:", seen.len());
    let mut max = 0;
    for s in &seen {
        println!("  {:<64} peak heap {:>9} bytes", s.name, s.peak);
        max = max.max(s.peak);
    }
    println!("largest peak heap: {max} bytes");
}
