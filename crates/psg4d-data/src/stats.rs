//! Dataset statistics for `psg4d info`, and whole-dataset validation for
//! `psg4d validate`.

use crate::convert::Progress;
use crate::video::Dataset;
use psg4d_core::span::span_frame_count;
use psg4d_core::SceneGraph4D;
use std::collections::BTreeMap;
use std::fmt::Write;

/// Counts over one or more scene graphs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stats {
    pub videos: usize,
    pub frames: u64,
    /// `(width, height)` → videos.
    pub resolutions: BTreeMap<(u32, u32), usize>,
    pub entities_per_category: BTreeMap<String, usize>,
    pub relations_per_predicate: BTreeMap<String, usize>,
    /// Frames covered by each relation (its spans' union).
    pub relation_lengths: Vec<u64>,
    pub relations: usize,
    pub entities: usize,
}

impl Stats {
    /// Adds one video's graph.
    pub fn add(&mut self, g: &SceneGraph4D) {
        self.videos += 1;
        self.frames += g.num_frames as u64;
        *self.resolutions.entry((g.width, g.height)).or_default() += 1;
        for e in &g.entities {
            *self
                .entities_per_category
                .entry(e.category.clone())
                .or_default() += 1;
        }
        self.entities += g.entities.len();
        for r in &g.relations {
            *self
                .relations_per_predicate
                .entry(r.predicate.clone())
                .or_default() += 1;
            self.relation_lengths.push(span_frame_count(&r.spans));
        }
        self.relations += g.relations.len();
    }

    /// `(min, mean, median, max)` of relation lengths in frames.
    pub fn length_summary(&self) -> Option<(u64, f64, f64, u64)> {
        if self.relation_lengths.is_empty() {
            return None;
        }
        let mut v = self.relation_lengths.clone();
        v.sort_unstable();
        let n = v.len();
        let mean = v.iter().sum::<u64>() as f64 / n as f64;
        let median = if n % 2 == 1 {
            v[n / 2] as f64
        } else {
            (v[n / 2 - 1] + v[n / 2]) as f64 / 2.0
        };
        Some((v[0], mean, median, v[n - 1]))
    }

    /// A human-readable report; vocabulary names with no occurrence are
    /// listed with 0 so gaps are visible.
    pub fn report(&self, vocabulary: &psg4d_core::Vocabulary) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "videos: {}   frames: {}   entities: {}   relations: {}",
            self.videos, self.frames, self.entities, self.relations
        );
        let res: Vec<String> = self
            .resolutions
            .iter()
            .map(|((w, h), n)| format!("{w}x{h} ({n})"))
            .collect();
        let _ = writeln!(s, "resolution: {}", res.join(", "));
        if let Some((min, mean, median, max)) = self.length_summary() {
            let _ = writeln!(s, "relation length (frames): min {min}, mean {mean:.1}, median {median:.1}, max {max}");
        }
        let table = |s: &mut String,
                     title: &str,
                     names: Vec<(&str, &str)>,
                     counts: &BTreeMap<String, usize>| {
            let _ = writeln!(s, "{title}:");
            let mut rows: Vec<(usize, &str, &str)> = names
                .iter()
                .map(|(n, k)| (counts.get(*n).copied().unwrap_or(0), *n, *k))
                .collect();
            for (name, &c) in counts {
                if !names.iter().any(|(n, _)| n == name) {
                    rows.push((c, name.as_str(), "not in vocabulary"));
                }
            }
            rows.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(b.1)));
            for (c, n, k) in rows {
                let _ = writeln!(
                    s,
                    "  {c:>7}  {n}{}",
                    if k.is_empty() {
                        String::new()
                    } else {
                        format!("  ({k})")
                    }
                );
            }
        };
        let cats = vocabulary
            .thing()
            .iter()
            .map(|n| (n.as_str(), "thing"))
            .chain(vocabulary.stuff().iter().map(|n| (n.as_str(), "stuff")))
            .collect();
        table(
            &mut s,
            "entities per category",
            cats,
            &self.entities_per_category,
        );
        let preds = vocabulary
            .predicates()
            .iter()
            .map(|n| (n.as_str(), ""))
            .collect();
        table(
            &mut s,
            "relations per predicate",
            preds,
            &self.relations_per_predicate,
        );
        s
    }
}

/// Statistics of a whole dataset from its annotations (no frame is read).
pub fn dataset_stats(ds: &dyn Dataset) -> crate::Result<Stats> {
    let mut stats = Stats::default();
    for id in ds.video_ids() {
        stats.add(&ds.scene_graph(&id, false)?);
    }
    Ok(stats)
}

/// Reads every annotation and every frame file of a dataset and returns
/// every problem found (one line each, naming the file); empty when valid.
pub fn validate_dataset(ds: &dyn Dataset, progress: &dyn Progress) -> Vec<String> {
    let mut problems = Vec::new();
    for id in ds.video_ids() {
        if let Err(e) = ds.scene_graph(&id, true) {
            problems.push(e.to_string());
        }
        let video = match ds.video(&id) {
            Ok(v) => v,
            Err(e) => {
                problems.push(e.to_string());
                continue;
            }
        };
        progress.start_video(&id, video.num_frames());
        for t in 0..video.num_frames() {
            let results = [
                video.rgb(t).err(),
                video.depth(t).err(),
                video.camera(t).err(),
                video.panoptic(t).err(),
            ];
            for e in results.into_iter().flatten() {
                let line = e.to_string();
                if !problems.contains(&line) {
                    problems.push(line);
                }
            }
            progress.frame();
        }
    }
    problems
}
