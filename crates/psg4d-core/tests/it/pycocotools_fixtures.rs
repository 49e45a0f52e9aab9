//! RLE behaviour against masks encoded by pycocotools
//! (fixtures made by `tools/fixtures/make_rle_fixtures.py`).

use psg4d_core::Rle;
use serde::Deserialize;

#[derive(Deserialize)]
struct Case {
    name: String,
    height: u32,
    width: u32,
    bits: String,
    counts: String,
    area: u64,
    bbox: [u32; 4],
}

#[derive(Deserialize)]
struct Pair {
    a: usize,
    b: usize,
    iou: f64,
    union: String,
    intersection: String,
}

#[derive(Deserialize)]
struct Fixtures {
    cases: Vec<Case>,
    pairs: Vec<Pair>,
}

fn fixtures() -> Fixtures {
    let text = include_str!("../fixtures/rle_pycocotools.json");
    serde_json::from_str(text).unwrap()
}

fn unpack(c: &Case) -> Vec<u8> {
    let n = (c.height * c.width) as usize;
    let bytes: Vec<u8> = (0..c.bits.len() / 2)
        .map(|i| u8::from_str_radix(&c.bits[2 * i..2 * i + 2], 16).unwrap())
        .collect();
    (0..n).map(|i| (bytes[i / 8] >> (7 - i % 8)) & 1).collect()
}

#[test]
fn encode_matches_pycocotools_byte_for_byte() {
    let f = fixtures();
    assert!(f.cases.len() >= 60);
    for c in &f.cases {
        let bits = unpack(c);
        let rle = Rle::encode_row_major(c.height, c.width, &bits).unwrap();
        assert_eq!(rle.to_coco_string(), c.counts, "counts of {}", c.name);
        assert_eq!(rle.area(), c.area, "area of {}", c.name);
        assert_eq!(rle.bbox(), c.bbox, "bbox of {}", c.name);
        let parsed = Rle::from_coco_string(c.height, c.width, &c.counts).unwrap();
        assert_eq!(parsed, rle, "parse of {}", c.name);
        assert_eq!(parsed.decode_row_major(), bits, "decode of {}", c.name);
    }
}

#[test]
fn iou_and_merge_match_pycocotools() {
    let f = fixtures();
    assert!(f.pairs.len() >= 200);
    let rles: Vec<Rle> = f
        .cases
        .iter()
        .map(|c| Rle::from_coco_string(c.height, c.width, &c.counts).unwrap())
        .collect();
    for p in &f.pairs {
        let (a, b) = (&rles[p.a], &rles[p.b]);
        let what = format!("{} vs {}", f.cases[p.a].name, f.cases[p.b].name);
        let union = a.union(b).unwrap();
        let inter = a.intersection(b).unwrap();
        assert_eq!(union.to_coco_string(), p.union, "union of {what}");
        // The IoU is exactly |a∩b| / |a∪b| of pycocotools' own merges, and
        // 0 when nothing overlaps (as pycocotools returns).
        let ours = a.iou(b).unwrap();
        let exact = if inter.area() == 0 {
            0.0
        } else {
            inter.area() as f64 / union.area() as f64
        };
        assert_eq!(ours, exact, "iou of {what}");
        assert_eq!(a.intersection_area(b).unwrap(), inter.area(), "{what}");
        // pycocotools' compiled division may round the last bit differently.
        assert!(
            (ours - p.iou).abs() <= 2.0 * f64::EPSILON,
            "iou of {what}: {ours} vs pycocotools {}",
            p.iou
        );
        assert_eq!(
            inter.to_coco_string(),
            p.intersection,
            "intersection of {what}"
        );
    }
}
