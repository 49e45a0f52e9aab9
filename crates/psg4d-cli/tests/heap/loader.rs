//! Stage 1's training frames are streamed: the peak heap of one epoch of
//! the loader (index, repeat-factor sampling, prefetch thread, crops) is
//! the same for 20 and for 2 000 videos, while holding the epoch's frames
//! (what training did before) grows with the dataset.

use psg4d_core::{Entity, MaskTube, Modality, SceneGraph4D, Vocabulary};
use psg4d_data::{Camera, Dataset, DepthMap, Layout, PanopticMap, Video};
use psg4d_model::engine::{prefetch, Rng};
use psg4d_model::stage1::stream::{FrameIndex, FrameLoader};
use psg4d_model::stage1::SegConfig;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::common::peak;

const H: u32 = 48;
const W: u32 = 64;
const FRAMES: u32 = 4;

/// `n` videos of `FRAMES` frames drawn from their number, in memory: the
/// floor, a moving square of thing class `number % 3`, and in every fifth
/// video a knife in the corner too (so the classes are unbalanced).
struct Procedural {
    root: PathBuf,
    vocab: Vocabulary,
    splits: BTreeMap<String, Vec<String>>,
}

impl Procedural {
    fn new(n: usize) -> Procedural {
        let ids: Vec<String> = (0..n).map(|i| format!("v{i:05}")).collect();
        Procedural {
            root: PathBuf::from("procedural"),
            vocab: Vocabulary::from_strs(&["cup", "knife", "toy"], &["floor"], &["on"]),
            splits: BTreeMap::from([("train".to_string(), ids)]),
        }
    }
}

struct ProcVideo {
    id: String,
    seed: u64,
}

impl Video for ProcVideo {
    fn id(&self) -> &str {
        &self.id
    }
    fn num_frames(&self) -> u32 {
        FRAMES
    }
    fn size(&self) -> (u32, u32) {
        (H, W)
    }
    fn fps(&self) -> Option<f64> {
        None
    }
    fn rgb(&self, t: u32) -> psg4d_data::Result<image::RgbImage> {
        Ok(image::RgbImage::from_fn(W, H, |x, y| {
            image::Rgb([
                (x * 4) as u8,
                (y * 5) as u8,
                (t * 40 + self.seed as u32) as u8,
            ])
        }))
    }
    fn depth(&self, _t: u32) -> psg4d_data::Result<DepthMap> {
        Ok(DepthMap {
            width: W,
            height: H,
            metres: (0..W * H).map(|i| 1.0 + (i % 7) as f32 * 0.1).collect(),
        })
    }
    fn camera(&self, _t: u32) -> psg4d_data::Result<Camera> {
        Err(psg4d_data::DataError::invalid(
            Path::new(&self.id),
            "no camera in the procedural test video",
        ))
    }
    fn panoptic(&self, t: u32) -> psg4d_data::Result<PanopticMap> {
        let mut rng = Rng::derive(self.seed, t as u64);
        let (x0, y0) = (rng.below(40) as u32, rng.below(30) as u32);
        let extra = self.seed.is_multiple_of(5);
        Ok(PanopticMap {
            width: W,
            height: H,
            ids: (0..W * H)
                .map(|i| {
                    let (x, y) = (i % W, i / W);
                    if (x0..x0 + 12).contains(&x) && (y0..y0 + 10).contains(&y) {
                        2
                    } else if extra && x < 6 && y < 6 {
                        3
                    } else {
                        1
                    }
                })
                .collect(),
        })
    }
}

impl Dataset for Procedural {
    fn layout(&self) -> Layout {
        Layout::Native
    }
    fn root(&self) -> &Path {
        &self.root
    }
    fn vocabulary(&self) -> &Vocabulary {
        &self.vocab
    }
    fn splits(&self) -> &BTreeMap<String, Vec<String>> {
        &self.splits
    }
    fn video_ids(&self) -> Vec<String> {
        self.splits["train"].clone()
    }
    fn video(&self, id: &str) -> psg4d_data::Result<Box<dyn Video>> {
        let seed = id[1..].parse().expect("procedural id");
        Ok(Box::new(ProcVideo {
            id: id.to_string(),
            seed,
        }))
    }
    fn scene_graph(&self, id: &str, _tubes: bool) -> psg4d_data::Result<SceneGraph4D> {
        let seed: u64 = id[1..].parse().expect("procedural id");
        let mut g = SceneGraph4D::new(id, FRAMES, H, W, Modality::Rgbd, self.vocab.clone());
        let thing = ["cup", "knife", "toy"][(seed % 3) as usize];
        g.entities
            .push(Entity::new(1, "floor", MaskTube::default()));
        g.entities.push(Entity::new(2, thing, MaskTube::default()));
        if seed.is_multiple_of(5) {
            g.entities
                .push(Entity::new(3, "knife", MaskTube::default()));
        }
        Ok(g)
    }
    fn notes(&self) -> Vec<String> {
        Vec::new()
    }
}

/// One epoch of streamed training frames over `videos` videos; with
/// `hold`, every batch is kept until the end (the old eager loading).
/// Returns the frames drawn.
fn epoch(videos: usize, hold: bool) -> usize {
    let ds = Procedural::new(videos);
    let ids = ds.splits["train"].clone();
    let mut cfg = SegConfig::cpu_small(4);
    cfg.input_size = [H as usize, W as usize];
    let index = Arc::new(FrameIndex::build(&ds, &ids, 1, Some(0.5)).unwrap());
    let order = index.order(&mut Rng::derive(1, 0));
    let batches: Vec<&[usize]> = order.chunks(4).collect();
    let loader = FrameLoader {
        ds: &ds,
        index: index.clone(),
        cfg: &cfg,
        full: true,
        crop_scale: Some([0.5, 2.0]),
        crop_prob: None,
        seed: 9,
    };
    let (mut held, mut drawn) = (Vec::new(), 0);
    prefetch(loader, 0, &batches, |_, samples| {
        drawn += samples.len();
        if hold {
            held.push(samples);
        }
        Ok(())
    })
    .unwrap();
    drawn
}

#[test]
fn streamed_training_frames_take_the_same_heap_for_20_and_2000_videos() {
    let _one = crate::serial();
    let (small_frames, small) = peak(|| epoch(20, false));
    let (large_frames, large) = peak(|| epoch(2000, false));
    let (_, eager) = peak(|| epoch(200, true));
    eprintln!(
        "peak heap of one epoch: {small} bytes (20 videos, {small_frames} draws), \
         {large} bytes (2 000 videos, {large_frames} draws); holding 200 videos' frames: {eager}"
    );
    // Repeat factors add draws: knife shows in 2 of 5 videos, the others
    // in about a third, so a frame is drawn up to √(0.5 / (1/3)) ≈ 1.22
    // times.
    assert!(
        small_frames > 80 && large_frames > 8000,
        "{small_frames} {large_frames}"
    );
    // One frame's sample is about 200 kB here (inputs, and full-resolution
    // masks per segment); the index of 8 000 frames is about 1 MB.
    assert!(
        large < small + (2 << 20),
        "peak heap {small} bytes for 20 videos, {large} for 2 000"
    );
    assert!(
        large < 16 << 20,
        "peak heap {large} bytes for 2 000 videos, over 16 MiB"
    );
    // Holding the frames of only 200 videos instead takes far more.
    assert!(eager > 10 * large, "held: {eager} bytes, streamed: {large}");
}
