//! Post-processing thresholds chosen on validation videos: the network runs
//! once per frame, then every (class score, mask overlap) pair of a grid
//! post-processes the same outputs, is tracked and scored (PQ, VPQ, IDF1),
//! so a grid of any size costs one pass of the network.

use super::model::{SegModel, SegOutput};
use super::panoptic::{MaskUpsample, PanopticConfig};
use super::segment::{forward_frame, segments_of, FrameGeometry, FramePool};
use super::train::{seg_val, SegVal};
use crate::error::{ModelError, Result};
use crate::tracker::{tracks_graph, Tracker, TrackerConfig};
use psg4d_data::Dataset;

/// The settings to try: every score with every overlap and every way of
/// upsampling the masks.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    pub scores: Vec<f32>,
    pub overlaps: Vec<f32>,
    pub upsample: Vec<MaskUpsample>,
}

impl Grid {
    /// Checks that both lists are non-empty and within (0, 1].
    pub fn check(&self) -> Result<()> {
        for (what, list) in [("scores", &self.scores), ("overlaps", &self.overlaps)] {
            if list.is_empty() {
                return Err(ModelError::Mismatch(format!(
                    "{what}: expected at least one threshold"
                )));
            }
            if let Some(bad) = list.iter().find(|&&x| !(x > 0.0 && x <= 1.0)) {
                return Err(ModelError::Mismatch(format!(
                    "{what}: expected thresholds in (0, 1], found {bad}"
                )));
            }
        }
        if self.upsample.is_empty() {
            return Err(ModelError::Mismatch(
                "upsample: expected at least one way to upsample the masks".into(),
            ));
        }
        Ok(())
    }

    /// The settings in order: scores outer, then overlaps, upsampling
    /// inner.
    pub fn pairs(&self) -> Vec<PanopticConfig> {
        let mut out = Vec::new();
        for &score in &self.scores {
            for &overlap in &self.overlaps {
                for &upsample in &self.upsample {
                    out.push(PanopticConfig {
                        score,
                        overlap,
                        upsample,
                    });
                }
            }
        }
        out
    }
}

/// One setting (thresholds and tracker) and what it scored.
#[derive(Debug, Clone, PartialEq)]
pub struct Trial {
    pub panoptic: PanopticConfig,
    /// The tracker setting and the scores.
    pub scores: TrackerTrial,
}

/// What one tracker setting scored (with the panoptic thresholds of its
/// [`Trial`]; alone in the tracker mode of `psg4d calibrate`, for RGB-D
/// and point-cloud models alike).
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerTrial {
    pub tracker: TrackerConfig,
    pub val: SegVal,
    /// Thing-instance recall over all frames (percent).
    pub thing_recall: f64,
    /// HOTA of the thing tracks (percent).
    pub hota: f64,
    pub id_switches: u64,
}

impl TrackerTrial {
    /// The scores of `tracker` over the videos summed in `s`.
    pub fn of(tracker: &TrackerConfig, s: &psg4d_eval::Stage1Summary) -> Self {
        TrackerTrial {
            tracker: tracker.clone(),
            val: seg_val(s),
            thing_recall: s.thing_recall(),
            hota: s.hota.as_ref().map_or(0.0, |h| 100.0 * h.hota),
            id_switches: s.tracks.id_switches,
        }
    }
}

/// Scores every pair of `grid` on videos `ids` of `ds` with the model and
/// tracker settings given; `each` is called after each video's network
/// pass with the video's id. Trials come in [`Grid::pairs`] order.
pub fn calibrate(
    model: &SegModel,
    ds: &dyn Dataset,
    ids: &[String],
    tracker: &TrackerConfig,
    grid: &Grid,
    each: &mut dyn FnMut(&str),
) -> Result<Vec<Trial>> {
    grid.check()?;
    let combos: Vec<(PanopticConfig, TrackerConfig)> = grid
        .pairs()
        .into_iter()
        .map(|p| (p, tracker.clone()))
        .collect();
    calibrate_settings(model, ds, ids, &combos, each)
}

/// Scores every (thresholds, tracker) setting of `combos` on the same
/// network outputs, in order.
pub fn calibrate_settings(
    model: &SegModel,
    ds: &dyn Dataset,
    ids: &[String],
    combos: &[(PanopticConfig, TrackerConfig)],
    each: &mut dyn FnMut(&str),
) -> Result<Vec<Trial>> {
    let pairs = combos;
    let mut per: Vec<Vec<psg4d_eval::VideoStage1>> = pairs.iter().map(|_| Vec::new()).collect();
    let pool = FramePool::new()?;
    for id in ids {
        let video = ds.video(id)?;
        let gt = ds.scene_graph(id, true)?;
        let vocab = ds.vocabulary();
        let one = |t: u32| -> Result<(SegOutput, FrameGeometry)> {
            let mut out = forward_frame(model, video.as_ref(), t)?;
            // Post-processing reads the last decoder layer only.
            let last = out.predictions.len().saturating_sub(1);
            out.predictions.drain(..last);
            Ok((out, FrameGeometry::of(video.as_ref(), t)?))
        };
        // One frame per thread at a time, as `segment_video` runs them.
        let all: Vec<u32> = (0..video.num_frames()).collect();
        let frames: Vec<(SegOutput, FrameGeometry)> = pool.map(&all, one)?;
        each(id);
        let (h, w) = video.size();
        for (k, (pcfg, tracker)) in pairs.iter().enumerate() {
            let mut tr = Tracker::new(tracker.clone()).with_fps(video.fps());
            for (t, (out, geo)) in frames.iter().enumerate() {
                tr.step_posed(
                    t as u32,
                    segments_of(out, geo, vocab, pcfg)?,
                    Some(&geo.pose),
                );
            }
            let tracks = tr.finish(video.num_frames());
            let pred = tracks_graph(id, video.num_frames(), h, w, vocab.clone(), &tracks);
            per[k].push(psg4d_eval::stage1_video(&gt, Some(&pred))?);
        }
    }
    Ok(pairs
        .iter()
        .zip(per)
        .map(|((panoptic, tracker), videos)| {
            let s = psg4d_eval::Stage1Summary::from_videos(videos.iter());
            Trial {
                panoptic: *panoptic,
                scores: TrackerTrial::of(tracker, &s),
            }
        })
        .collect())
}

/// The trial with the highest HOTA, then IDF1, for choosing tracker
/// settings: of equals, the one with the `current` setting (so that
/// writing the choice changes nothing for no gain), else the first.
pub fn best_tracking<'a>(
    trials: &'a [TrackerTrial],
    current: &TrackerConfig,
) -> Option<&'a TrackerTrial> {
    let key = |t: &TrackerTrial| (t.hota, t.val.val_idf1);
    let top = trials
        .iter()
        .fold(None, |b: Option<&TrackerTrial>, t| match b {
            Some(b) if key(b) >= key(t) => Some(b),
            _ => Some(t),
        })?;
    trials
        .iter()
        .find(|t| t.tracker == *current && key(t) == key(top))
        .or(Some(top))
}

/// The trial with the highest PQ (the first of equals).
pub fn best(trials: &[Trial]) -> Option<&Trial> {
    trials.iter().fold(None, |b: Option<&Trial>, t| match b {
        Some(b) if b.scores.val.val_pq >= t.scores.val.val_pq => Some(b),
        _ => Some(t),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_is_checked_and_walked_scores_first() {
        let g = Grid {
            scores: vec![0.3, 0.5],
            overlaps: vec![0.6, 0.8],
            upsample: vec![MaskUpsample::Bilinear],
        };
        g.check().unwrap();
        let p: Vec<(f32, f32)> = g.pairs().iter().map(|c| (c.score, c.overlap)).collect();
        assert_eq!(p, vec![(0.3, 0.6), (0.3, 0.8), (0.5, 0.6), (0.5, 0.8)]);
        let bad = Grid {
            scores: vec![0.5, 1.5],
            overlaps: vec![0.8],
            upsample: vec![MaskUpsample::Nearest],
        };
        assert_eq!(
            bad.check().unwrap_err().to_string(),
            "scores: expected thresholds in (0, 1], found 1.5"
        );
        let empty = Grid {
            scores: vec![0.5],
            overlaps: vec![],
            upsample: vec![MaskUpsample::Nearest],
        };
        assert_eq!(
            empty.check().unwrap_err().to_string(),
            "overlaps: expected at least one threshold"
        );
        let both = Grid {
            scores: vec![0.5],
            overlaps: vec![0.8],
            upsample: vec![MaskUpsample::Nearest, MaskUpsample::Bilinear],
        };
        let u: Vec<MaskUpsample> = both.pairs().iter().map(|c| c.upsample).collect();
        assert_eq!(u, [MaskUpsample::Nearest, MaskUpsample::Bilinear]);
        let none = Grid {
            upsample: vec![],
            ..both
        };
        assert_eq!(
            none.check().unwrap_err().to_string(),
            "upsample: expected at least one way to upsample the masks"
        );
    }

    #[test]
    fn best_is_the_highest_pq_and_the_first_of_equals() {
        let t = |score: f32, pq: f64| Trial {
            panoptic: PanopticConfig {
                score,
                overlap: 0.8,
                upsample: MaskUpsample::Bilinear,
            },
            scores: TrackerTrial {
                val: SegVal {
                    val_pq: pq,
                    val_pq_things: 0.0,
                    val_pq_stuff: 0.0,
                    val_vpq: 0.0,
                    val_idf1: 0.0,
                },
                thing_recall: 0.0,
                tracker: TrackerConfig::default(),
                hota: 0.0,
                id_switches: 0,
            },
        };
        let trials = [t(0.3, 10.0), t(0.4, 12.0), t(0.5, 12.0), t(0.6, 11.0)];
        assert_eq!(best(&trials).unwrap().panoptic.score, 0.4);
        assert!(best(&[]).is_none());
    }

    #[test]
    fn best_tracking_is_the_highest_hota_then_idf1() {
        let t = |cos: f32, hota: f64, idf1: f64| TrackerTrial {
            tracker: TrackerConfig {
                reid_cos: cos,
                ..TrackerConfig::default()
            },
            val: SegVal {
                val_pq: 0.0,
                val_pq_things: 0.0,
                val_pq_stuff: 0.0,
                val_vpq: 0.0,
                val_idf1: idf1,
            },
            thing_recall: 0.0,
            hota,
            id_switches: 0,
        };
        let trials = [t(0.3, 40.0, 50.0), t(0.5, 42.0, 48.0), t(0.7, 42.0, 49.0)];
        let elsewhere = TrackerConfig::default();
        assert_eq!(
            best_tracking(&trials, &elsewhere).unwrap().tracker.reid_cos,
            0.7
        );
        assert!(best_tracking(&[], &elsewhere).is_none());
        // Of equals, the current setting; else the first.
        let tied = [t(0.3, 42.0, 49.0), t(0.5, 42.0, 49.0), t(0.7, 40.0, 50.0)];
        let current = tied[1].tracker.clone();
        assert_eq!(
            best_tracking(&tied, &current).unwrap().tracker.reid_cos,
            0.5
        );
        assert_eq!(
            best_tracking(&tied, &elsewhere).unwrap().tracker.reid_cos,
            0.3
        );
    }
}
