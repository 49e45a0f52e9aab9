//! One evaluation run over two stores of scene graphs (ground truth and
//! predictions), optionally one shard of it: every `n`-th ground-truth
//! video by sorted id, starting at `i`. The result is a [`Partial`] that
//! [`Partial::merge`] combines with the other shards into exactly the
//! numbers of a single run. Videos are evaluated in parallel.
//!
//! Where the graphs live (a dataset, a folder of files, memory) is the
//! caller's business: it implements [`GraphStore`].

use crate::recall::{evaluate_video, EvalError, GtRecord, Partial, Protocol};
use crate::stage1::{stage1_video, VideoStage1};
use psg4d_core::SceneGraph4D;
use rayon::prelude::*;
use std::collections::BTreeMap;

/// Scene graphs by video id.
pub trait GraphStore: Sync {
    /// Every video id, sorted.
    fn ids(&self) -> Vec<String>;
    fn contains(&self, id: &str) -> bool;
    /// The graph of one video; the error says which file and what was wrong.
    fn load(&self, id: &str) -> Result<SceneGraph4D, String>;
}

/// Scene graphs held in memory (tests, Python bindings).
impl GraphStore for BTreeMap<String, SceneGraph4D> {
    fn ids(&self) -> Vec<String> {
        self.keys().cloned().collect()
    }
    fn contains(&self, id: &str) -> bool {
        self.contains_key(id)
    }
    fn load(&self, id: &str) -> Result<SceneGraph4D, String> {
        self.get(id)
            .cloned()
            .ok_or_else(|| format!("no scene graph for video {id}"))
    }
}

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    pub protocol: Protocol,
    pub k: Vec<usize>,
    /// `(i, n)`: only shard `i` of `n` (0-based).
    pub shard: Option<(usize, usize)>,
}

/// Errors of a run: bad options, a graph that could not be read, or a
/// video that could not be evaluated.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{0}")]
    Options(String),
    #[error("{0}")]
    Load(String),
    #[error(transparent)]
    Eval(#[from] EvalError),
}

/// The videos of shard `(i, n)` of sorted `ids` (all of them for `None`).
pub fn shard_ids(ids: &[String], shard: Option<(usize, usize)>) -> Vec<String> {
    match shard {
        Some((i, n)) => ids.iter().skip(i).step_by(n.max(1)).cloned().collect(),
        None => ids.to_vec(),
    }
}

type One = (
    Vec<GtRecord>,
    Vec<String>,
    bool,
    VideoStage1,
    BTreeMap<String, Vec<String>>,
);

/// Evaluates the ground-truth videos of the run (all, or one shard), with
/// `progress` called once per finished video (from any thread).
pub fn run(
    gt: &dyn GraphStore,
    pred: &dyn GraphStore,
    opts: &RunOptions,
    progress: &(dyn Fn() + Sync),
) -> Result<Partial, RunError> {
    if opts.k.is_empty() || opts.k.contains(&0) {
        return Err(RunError::Options(
            "--k: expected positive K values, e.g. 20,50,100".into(),
        ));
    }
    if let Some((i, n)) = opts.shard {
        if n == 0 || i >= n {
            return Err(RunError::Options(format!(
                "--shard: expected i/n with 0 <= i < n, got {i}/{n}"
            )));
        }
    }
    let all_ids = gt.ids();
    let ids = shard_ids(&all_ids, opts.shard);
    let results: Vec<Result<One, RunError>> = ids
        .par_iter()
        .map(|id| {
            let g = gt.load(id).map_err(RunError::Load)?;
            let p = if pred.contains(id) {
                Some(pred.load(id).map_err(RunError::Load)?)
            } else {
                None
            };
            let (records, warnings) = evaluate_video(opts.protocol, &opts.k, &g, p.as_ref())?;
            let s1 = stage1_video(&g, p.as_ref())?;
            progress();
            Ok((
                records,
                warnings,
                p.is_none(),
                s1,
                g.vocabulary.predicate_groups(),
            ))
        })
        .collect();
    let mut partial = Partial::new(opts.protocol, opts.k.clone());
    for (id, r) in ids.iter().zip(results) {
        let (records, warnings, missing, s1, groups) = r?;
        if partial.predicate_groups.is_empty() {
            partial.predicate_groups = groups;
        }
        partial.stage1.push(s1);
        partial.videos.push(id.clone());
        if missing {
            partial.missing_predictions.push(id.clone());
        }
        partial.records.extend(records);
        partial.warnings.extend(warnings);
    }
    partial.unknown_predictions = pred
        .ids()
        .into_iter()
        .filter(|v| all_ids.binary_search(v).is_err())
        .collect();
    Ok(partial)
}

#[cfg(test)]
mod tests {
    use super::*;
    use psg4d_core::{Entity, Mask, MaskTube, Modality, Relation, Rle, Span, Vocabulary};

    fn graph(id: &str, shift: u32, rel: bool) -> SceneGraph4D {
        let vocab = Vocabulary::from_strs(&["person", "bottle"], &["floor"], &["holding"]);
        let mut g = SceneGraph4D::new(id, 4, 1, 10, Modality::Rgbd, vocab);
        for (eid, cat, px) in [(1, "person", 0..4u32), (2, "bottle", 5..7)] {
            let mut t = MaskTube::new();
            for f in 0..4 {
                let bits: Vec<u8> = (0..10)
                    .map(|x| (px.start + shift..px.end + shift).contains(&x) as u8)
                    .collect();
                t.push(
                    f,
                    Mask::Pixels(Rle::encode_row_major(1, 10, &bits).unwrap()),
                )
                .unwrap();
            }
            g.entities.push(Entity::new(eid, cat, t));
        }
        if rel {
            let mut r = Relation::new(1, 2, "holding", vec![Span::new(0, 3)]);
            r.score = Some(0.5);
            g.relations.push(r);
        }
        g
    }

    #[test]
    fn shards_merge_into_the_single_run_and_unknowns_are_listed() {
        let mut gt = BTreeMap::new();
        let mut pred = BTreeMap::new();
        for (i, id) in ["a", "b", "c", "d", "e"].iter().enumerate() {
            gt.insert(id.to_string(), graph(id, 0, true));
            if i != 2 {
                pred.insert(id.to_string(), graph(id, (i % 2) as u32, true));
            }
        }
        pred.insert("zz".into(), graph("zz", 0, true));
        let opts = |shard| RunOptions {
            protocol: Protocol::Psg4d,
            k: vec![1, 20],
            shard,
        };
        let count = std::sync::atomic::AtomicUsize::new(0);
        let tick = || {
            count.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        };
        let whole = run(&gt, &pred, &opts(None), &tick).unwrap();
        assert_eq!(count.load(std::sync::atomic::Ordering::SeqCst), 5);
        assert_eq!(whole.missing_predictions, vec!["c".to_string()]);
        assert_eq!(whole.unknown_predictions, vec!["zz".to_string()]);
        let parts: Vec<Partial> = (0..3)
            .map(|i| run(&gt, &pred, &opts(Some((i, 3))), &|| {}).unwrap())
            .collect();
        assert_eq!(parts[0].videos, vec!["a".to_string(), "d".to_string()]);
        let merged = Partial::merge(parts).unwrap();
        assert_eq!(merged.report().to_json(), whole.report().to_json());
        // a and e are exact; b and d are shifted one pixel (the bottle's IoU
        // falls to 1/3), c has no prediction: 2 of 5.
        assert_eq!(whole.report().recall_at(20, ""), Some((40.0, 40.0)));
    }

    #[test]
    fn bad_options_and_unreadable_graphs_are_errors() {
        let gt: BTreeMap<String, SceneGraph4D> = [("a".to_string(), graph("a", 0, true))].into();
        let o = RunOptions {
            protocol: Protocol::Psg4d,
            k: vec![],
            shard: None,
        };
        let e = run(&gt, &gt, &o, &|| {}).unwrap_err().to_string();
        assert_eq!(e, "--k: expected positive K values, e.g. 20,50,100");
        let o = RunOptions {
            k: vec![20],
            shard: Some((3, 3)),
            ..o
        };
        let e = run(&gt, &gt, &o, &|| {}).unwrap_err().to_string();
        assert_eq!(e, "--shard: expected i/n with 0 <= i < n, got 3/3");
        struct Broken;
        impl GraphStore for Broken {
            fn ids(&self) -> Vec<String> {
                vec!["a".into()]
            }
            fn contains(&self, _: &str) -> bool {
                true
            }
            fn load(&self, id: &str) -> Result<SceneGraph4D, String> {
                Err(format!("pred/{id}.json: line 1: expected value"))
            }
        }
        let o = RunOptions { shard: None, ..o };
        let e = run(&gt, &Broken, &o, &|| {}).unwrap_err().to_string();
        assert_eq!(e, "pred/a.json: line 1: expected value");
    }
}
