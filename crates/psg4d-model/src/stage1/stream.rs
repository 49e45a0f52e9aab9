//! Stage-1 training frames streamed from disk. A [`FrameIndex`] holds only
//! (video, frame) pairs, each video's entity classes and, with repeat-factor
//! sampling, each frame's factor; the [`FrameLoader`] reads, crops and
//! decodes a batch's frames on the training loop's loader thread. Memory
//! is therefore a few batches whatever the number of videos.
//!
//! Repeat-factor sampling is LVIS's (Gupta et al., 2019): with `f(c)` the
//! fraction of training frames that show category `c` and a threshold
//! `t`, category `c` has factor `r(c) = max(1, √(t / f(c)))`, and a frame
//! the largest factor of the categories it shows (1 when it shows none).
//! An epoch draws `⌈Σ r⌉` frames by systematic sampling over the factors,
//! so every frame, hence every category, is drawn at least once an epoch,
//! and a frame `i` is drawn `⌊r̃ᵢ⌋` or `⌈r̃ᵢ⌉` times, `r̃ᵢ` its factor scaled
//! to the epoch's length.

use super::config::SegConfig;
use super::data::{class_map, frame_sample, Crop, Sample};
use crate::engine::{shuffled, Load, Rng};
use crate::error::Result;
use psg4d_data::Dataset;
use serde::Serialize;
use std::collections::{BTreeSet, HashMap};
use std::sync::Arc;

/// How often one category appears among the training frames.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CategoryFrames {
    pub category: String,
    /// Training frames that show it.
    pub frames: usize,
    /// Its repeat factor `r(c)`.
    pub repeat: f64,
}

/// The training frames of a run.
#[derive(Debug)]
pub struct FrameIndex {
    videos: Vec<String>,
    classes: Vec<HashMap<u32, usize>>,
    /// (video, frame) per training frame.
    frames: Vec<(u32, u32)>,
    /// Per-frame repeat factor; `None`: uniform (one draw per frame).
    repeat: Option<Vec<f64>>,
    /// Per category, with repeat-factor sampling.
    categories: Vec<CategoryFrames>,
}

impl FrameIndex {
    /// Frames `0, stride, 2·stride, …` of the videos `ids`. With a
    /// `repeat_threshold`, each frame's panoptic map is read once here to
    /// find the categories it shows.
    pub fn build(
        ds: &dyn Dataset,
        ids: &[String],
        stride: u32,
        repeat_threshold: Option<f64>,
    ) -> Result<FrameIndex> {
        let mut classes = Vec::with_capacity(ids.len());
        let mut frames = Vec::new();
        let mut shows: Vec<Vec<usize>> = Vec::new();
        for (vi, id) in ids.iter().enumerate() {
            let class = class_map(ds, id)?;
            let video = ds.video(id)?;
            for t in (0..video.num_frames()).step_by(stride.max(1) as usize) {
                frames.push((vi as u32, t));
                if repeat_threshold.is_some() {
                    let pan = video.panoptic(t)?;
                    let present: BTreeSet<usize> = pan
                        .ids
                        .iter()
                        .filter_map(|v| class.get(v).copied())
                        .collect();
                    shows.push(present.into_iter().collect());
                }
            }
            classes.push(class);
        }
        let (repeat, categories) = match repeat_threshold {
            None => (None, Vec::new()),
            Some(thr) => {
                let vocab = ds.vocabulary();
                let names: Vec<&String> = vocab.thing().iter().chain(vocab.stuff()).collect();
                let mut count = vec![0usize; names.len()];
                for s in &shows {
                    for &c in s {
                        count[c] += 1;
                    }
                }
                let n = frames.len().max(1) as f64;
                let rc: Vec<f64> = count
                    .iter()
                    .map(|&k| {
                        if k == 0 {
                            1.0
                        } else {
                            (thr / (k as f64 / n)).sqrt().max(1.0)
                        }
                    })
                    .collect();
                let per_frame = shows
                    .iter()
                    .map(|s| s.iter().map(|&c| rc[c]).fold(1.0, f64::max))
                    .collect();
                let cats = names
                    .iter()
                    .zip(count.iter().zip(&rc))
                    .map(|(name, (&frames, &repeat))| CategoryFrames {
                        category: name.to_string(),
                        frames,
                        repeat,
                    })
                    .collect();
                (Some(per_frame), cats)
            }
        };
        Ok(FrameIndex {
            videos: ids.to_vec(),
            classes,
            frames,
            repeat,
            categories,
        })
    }

    /// Training frames in the index.
    pub fn frames(&self) -> usize {
        self.frames.len()
    }

    /// Video id and frame number of training frame `i`.
    pub fn frame(&self, i: usize) -> (&str, u32) {
        let (v, t) = self.frames[i];
        (&self.videos[v as usize], t)
    }

    /// Per category: frames that show it and its factor (empty without
    /// repeat-factor sampling).
    pub fn categories(&self) -> &[CategoryFrames] {
        &self.categories
    }

    /// Draws per epoch: the frame count, or `⌈Σ r⌉` with repeat factors.
    pub fn epoch_len(&self) -> usize {
        match &self.repeat {
            None => self.frames.len(),
            Some(r) => (r.iter().sum::<f64>() - 1e-9).ceil().max(0.0) as usize,
        }
    }

    /// One epoch's frames, in training order: a shuffle of all frames, or
    /// systematic sampling over the repeat factors (one uniform offset)
    /// and then a shuffle.
    pub fn order(&self, rng: &mut Rng) -> Vec<usize> {
        let Some(r) = &self.repeat else {
            return shuffled(self.frames.len(), rng);
        };
        let len = self.epoch_len();
        let total: f64 = r.iter().sum();
        let step = total / len.max(1) as f64;
        let mut at = rng.f() * step;
        let (mut draws, mut edge) = (Vec::with_capacity(len), 0.0);
        for (i, &ri) in r.iter().enumerate() {
            edge += ri;
            while at < edge && draws.len() < len {
                draws.push(i);
                at += step;
            }
        }
        // Rounding can leave the last point just past the last edge.
        while draws.len() < len {
            draws.push(r.len() - 1);
        }
        let perm = shuffled(len, rng);
        perm.into_iter().map(|k| draws[k]).collect()
    }
}

/// Reads training frames for [`crate::engine::fit`]'s loader thread.
pub struct FrameLoader<'a> {
    pub ds: &'a dyn Dataset,
    pub index: Arc<FrameIndex>,
    pub cfg: &'a SegConfig,
    /// Targets at the input's resolution (point supervision).
    pub full: bool,
    /// Scale-jitter range of training crops; `None`: the whole frame.
    pub crop_scale: Option<[f64; 2]>,
    /// Probability that a frame is cropped; `None`: every frame (no draw).
    pub crop_prob: Option<f64>,
    /// Seed of the crop draws.
    pub seed: u64,
}

impl FrameLoader<'_> {
    /// Training frame `frame`, its crop drawn from `rng`.
    pub fn sample(&self, frame: usize, rng: &mut Rng) -> Result<Sample> {
        let (id, t) = self.index.frame(frame);
        let video = self.ds.video(id)?;
        // The crop-or-not draw comes first, and only with a `crop_prob`.
        let crop = match self.crop_scale {
            Some(range) if self.crop_prob.is_none_or(|p| rng.f() < p) => {
                Some(Crop::draw(self.cfg.input_size, range, &mut || rng.f()))
            }
            _ => None,
        };
        let class = &self.index.classes[self.index.frames[frame].0 as usize];
        Ok(frame_sample(
            video.as_ref(),
            class,
            t,
            self.cfg,
            self.full,
            crop,
        )?)
    }
}

impl Load for FrameLoader<'_> {
    type Batch = Vec<Sample>;

    fn load(&self, epoch: usize, index: usize, batch: &[usize]) -> Result<Vec<Sample>> {
        let mut rng = Rng::derive(
            self.seed ^ 0x63_726f_7073,
            ((epoch as u64) << 32) | index as u64,
        );
        batch.iter().map(|&i| self.sample(i, &mut rng)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn index(repeat: Option<Vec<f64>>, frames: usize) -> FrameIndex {
        FrameIndex {
            videos: vec!["v".into()],
            classes: vec![HashMap::new()],
            frames: (0..frames as u32).map(|t| (0, t)).collect(),
            repeat,
            categories: Vec::new(),
        }
    }

    #[test]
    fn uniform_order_is_the_engine_shuffle() {
        let ix = index(None, 7);
        let (mut a, mut b) = (Rng::derive(3, 1), Rng::derive(3, 1));
        assert_eq!(ix.epoch_len(), 7);
        assert_eq!(ix.order(&mut a), shuffled(7, &mut b));
    }

    #[test]
    fn repeat_factors_draw_every_frame_and_rare_ones_more_often() {
        let r = vec![1.0, 1.0, 2.5, 1.0, 1.7, 4.0, 1.0];
        let ix = index(Some(r.clone()), r.len());
        // ⌈12.2⌉ draws; the step is 12.2 / 13 < 1, so each frame (factor
        // ≥ 1) is drawn at least once.
        assert_eq!(ix.epoch_len(), 13);
        for seed in 0..50 {
            let order = ix.order(&mut Rng::derive(seed, 0));
            assert_eq!(order.len(), 13);
            let mut count = vec![0usize; r.len()];
            for &i in &order {
                count[i] += 1;
            }
            let step = 12.2 / 13.0;
            for (i, (&k, &ri)) in count.iter().zip(&r).enumerate() {
                let want = ri / step;
                assert!(
                    k as f64 >= want.floor() && k as f64 <= want.ceil(),
                    "seed {seed}: frame {i} drawn {k} times, expected {want:.2} rounded"
                );
            }
        }
    }
}
