//! Property tests: RLE against a bitmap model, and decoders that never panic.

use proptest::prelude::*;
use psg4d_core::schema::parse_scene_graph;
use psg4d_core::Rle;
use std::path::Path;

fn mask() -> impl Strategy<Value = (u32, u32, Vec<u8>)> {
    (1u32..12, 1u32..12).prop_flat_map(|(h, w)| {
        (
            Just(h),
            Just(w),
            prop::collection::vec(prop::bool::weighted(0.4), (h * w) as usize)
                .prop_map(|v| v.into_iter().map(u8::from).collect()),
        )
    })
}

fn two_masks() -> impl Strategy<Value = (u32, u32, Vec<u8>, Vec<u8>)> {
    (1u32..12, 1u32..12).prop_flat_map(|(h, w)| {
        let n = (h * w) as usize;
        let bits = || {
            prop::collection::vec(any::<bool>(), n)
                .prop_map(|v| v.into_iter().map(u8::from).collect())
        };
        (Just(h), Just(w), bits(), bits())
    })
}

proptest! {
    #[test]
    fn encode_decode_round_trip((h, w, bits) in mask()) {
        let rle = Rle::encode_row_major(h, w, &bits).unwrap();
        prop_assert_eq!(rle.decode_row_major(), bits.clone());
        let s = rle.to_coco_string();
        prop_assert_eq!(Rle::from_coco_string(h, w, &s).unwrap(), rle.clone());
        prop_assert_eq!(rle.area(), bits.iter().map(|&b| b as u64).sum::<u64>());
    }

    #[test]
    fn run_measures_equal_bitmap_measures((h, w, a, b) in two_masks()) {
        let ra = Rle::encode_row_major(h, w, &a).unwrap();
        let rb = Rle::encode_row_major(h, w, &b).unwrap();
        let inter = a.iter().zip(&b).filter(|(x, y)| **x == 1 && **y == 1).count() as u64;
        let union = a.iter().zip(&b).filter(|(x, y)| **x == 1 || **y == 1).count() as u64;
        prop_assert_eq!(ra.intersection_area(&rb).unwrap(), inter);
        let iou = if union == 0 { 0.0 } else { inter as f64 / union as f64 };
        prop_assert_eq!(ra.iou(&rb).unwrap(), iou);
        let or: Vec<u8> = a.iter().zip(&b).map(|(x, y)| x | y).collect();
        let and: Vec<u8> = a.iter().zip(&b).map(|(x, y)| x & y).collect();
        prop_assert_eq!(ra.union(&rb).unwrap(), Rle::encode_row_major(h, w, &or).unwrap());
        prop_assert_eq!(ra.intersection(&rb).unwrap(), Rle::encode_row_major(h, w, &and).unwrap());
    }

    #[test]
    fn rle_string_decoder_never_panics(h in 0u32..50, w in 0u32..50, s in "[\\x00-\\x7f]{0,40}") {
        if let Ok(r) = Rle::from_coco_string(h, w, &s) {
            prop_assert_eq!(r.counts().iter().map(|&c| c as u64).sum::<u64>(), h as u64 * w as u64);
        }
    }

    #[test]
    fn json_parser_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
        let _ = parse_scene_graph(&bytes, Path::new("fuzz.json"));
    }

    #[test]
    fn json_parser_survives_mutations(pos in 0usize..600, byte in any::<u8>()) {
        let mut text = SAMPLE.as_bytes().to_vec();
        let p = pos % text.len();
        text[p] = byte;
        if let Ok(g) = parse_scene_graph(&text, Path::new("fuzz.json")) {
            let _ = psg4d_core::validate(&g);
        }
    }
}

const SAMPLE: &str = r#"{"format":"psg4d-scene-graph","version":1,"video_id":"v","num_frames":3,"height":2,"width":3,"modality":"rgbd","vocabulary":{"thing":["a"],"stuff":["b"],"predicates":["on"]},"entities":[{"id":1,"category":"a","tube":{"frames":[0,1],"masks":[{"size":[2,3],"counts":"01111"},{"size":[2,3],"counts":"6"}]}},{"id":2,"category":"b","tube":{"frames":[2],"masks":[{"size":[2,3],"counts":"15"}]}}],"relations":[{"subject":1,"object":2,"predicate":"on","spans":[[0,2]]}]}"#;
