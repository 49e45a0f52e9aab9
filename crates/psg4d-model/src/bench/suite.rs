//! `psg4d bench suite`: one model scored on every set of a frozen
//! benchmark written by `psg4d simulate --benchmark` (the folder's
//! `benchmark.json` names the sets and whether each matched its frozen
//! digest). Either stage 1 is scored against the truth in its own masks:
//! pixels for the RGB-D model, point indices into the same clouds for
//! the cloud model (`TubeMaker::ground_truth`). Stage 1 is scored on
//! every set (PQ, things, stuff, VPQ, IDF1, HOTA, per-class recall); a
//! pipeline folder (relation model with stage 1 in `seg/`) is also scored
//! by R@K and mR@K under the three protocols.
//! The last row, `all`, pools every set's videos.

use crate::engine::{RunFolder, RunKind};
use crate::error::{ModelError, Result};
use crate::pipeline::{FrontEnd, Pipeline};
use crate::tubes::{check_vocabulary, TubeMaker};
use candle_core::Device;
use psg4d_core::SceneGraph4D;
use psg4d_data::DataError;
use psg4d_eval::{Protocol, Report, Stage1Summary};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;

/// The protocols of the relation columns, in table order.
pub const PROTOCOLS: [Protocol; 3] = [Protocol::Psg4d, Protocol::Pvsg, Protocol::Vidvrd];

/// One row: a set (or `all`).
pub struct SuiteRow {
    pub set: String,
    pub videos: usize,
    pub stage1: Stage1Summary,
    /// One report per protocol of [`PROTOCOLS`]; empty for a stage-1 model.
    pub recall: Vec<Report>,
}

/// The scored benchmark.
pub struct Suite {
    pub benchmark: String,
    pub rows: Vec<SuiteRow>,
    /// The main table, then per-class recall by set (Markdown).
    pub markdown: String,
    pub json: Value,
}

/// What the suite is doing, for progress bars.
pub enum SuiteEvent<'a> {
    Set { name: &'a str, videos: usize },
    Video(&'a str),
    Frame,
}

enum Model {
    Stage1(Box<FrontEnd>),
    Pipeline(Box<Pipeline>),
}

/// The sets a benchmark folder's manifest lists, each checked to match
/// its frozen digest.
pub fn benchmark_sets(dir: &Path) -> Result<(String, Vec<String>)> {
    let path = dir.join("benchmark.json");
    let bytes = psg4d_core::io::read_limited(&path, psg4d_core::io::max_json_bytes())
        .map_err(|e| DataError::io(&path, e))?;
    let m: Value = serde_json::from_slice(&bytes).map_err(ModelError::json(&path, None))?;
    let name = m["benchmark"]
        .as_str()
        .ok_or_else(|| ModelError::invalid(&path, "benchmark: expected the benchmark's name"))?;
    let sets = m["sets"]
        .as_array()
        .ok_or_else(|| ModelError::invalid(&path, "sets: expected a list of sets"))?;
    let mut names = Vec::new();
    for (i, s) in sets.iter().enumerate() {
        let n = s["name"].as_str().ok_or_else(|| {
            ModelError::invalid(&path, format!("sets[{i}].name: expected a string"))
        })?;
        if s["frozen"] != Value::Bool(true) {
            return Err(ModelError::invalid(
                &path,
                format!(
                    "sets[{i}] ({n}): its files do not have the digest {name} was frozen with; \
                     write the benchmark again with a build that reproduces it"
                ),
            ));
        }
        names.push(n.to_string());
    }
    if names.is_empty() {
        return Err(ModelError::invalid(
            &path,
            "sets: expected at least one set",
        ));
    }
    Ok((name.to_string(), names))
}

/// Scores `model` (a stage-1 model or a pipeline folder) on every set of
/// the benchmark in `bench`.
pub fn suite(
    model: &Path,
    bench: &Path,
    dev: &Device,
    on: &mut dyn FnMut(SuiteEvent),
) -> Result<Suite> {
    let (benchmark, sets) = benchmark_sets(bench)?;
    let m = match RunFolder::open(model)?.kind {
        RunKind::Rel => Model::Pipeline(Box::new(Pipeline::load(model, dev)?)),
        _ => Model::Stage1(Box::new(FrontEnd::load(model, dev)?)),
    };
    let mut rows = Vec::new();
    let (mut all_gt, mut all_pred) = (BTreeMap::new(), BTreeMap::new());
    for set in &sets {
        let dir = bench.join(set);
        let ds = psg4d_data::open_dataset(&dir, None)?;
        let vocab = ds.vocabulary();
        match &m {
            Model::Stage1(s) => check_vocabulary("stage-1", s.num_classes(), vocab)?,
            Model::Pipeline(p) if &p.vocab != vocab => {
                return Err(ModelError::Mismatch(format!(
                    "{}: the benchmark's vocabulary differs from the model's ({})",
                    dir.display(),
                    model.display()
                )))
            }
            Model::Pipeline(_) => {}
        }
        let ids = ds.splits().get("test").cloned().unwrap_or_default();
        if ids.is_empty() {
            return Err(
                DataError::invalid(&dir, "splits: expected a non-empty \"test\" split").into(),
            );
        }
        on(SuiteEvent::Set {
            name: set,
            videos: ids.len(),
        });
        let (mut gt, mut pred) = (BTreeMap::new(), BTreeMap::new());
        for id in &ids {
            on(SuiteEvent::Video(id));
            let video = ds.video(id)?;
            let each = &mut |_| on(SuiteEvent::Frame);
            let p = match &m {
                Model::Stage1(s) => s.track(video.as_ref(), vocab, each)?.0,
                Model::Pipeline(p) => p.infer(video.as_ref(), each)?,
            };
            // The truth in the front end's own masks: pixels for the RGB-D
            // model, point indices of the same clouds for the cloud model.
            let truth = match &m {
                Model::Stage1(s) => s.ground_truth(ds.as_ref(), id)?,
                Model::Pipeline(p) => p.stage1.ground_truth(ds.as_ref(), id)?,
            };
            gt.insert(id.clone(), truth);
            pred.insert(id.clone(), p);
        }
        rows.push(score(set, &gt, &pred, matches!(m, Model::Pipeline(_)))?);
        let tag = |g: &SceneGraph4D| {
            let mut g = g.clone();
            g.video_id = format!("{set}/{}", g.video_id);
            g
        };
        for (id, g) in gt {
            all_pred.insert(format!("{set}/{id}"), tag(&pred[&id]));
            all_gt.insert(format!("{set}/{id}"), tag(&g));
        }
    }
    rows.push(score(
        "all",
        &all_gt,
        &all_pred,
        matches!(m, Model::Pipeline(_)),
    )?);
    let markdown = markdown(&benchmark, model, &rows);
    let json = json!({
        "benchmark": benchmark,
        "model": model.display().to_string(),
        "rows": rows.iter().map(|r| json!({
            "set": r.set,
            "videos": r.videos,
            "stage1": r.stage1.to_json(),
            "relations": r.recall.iter().map(|rep| (rep.protocol.to_string(), rep.to_json()))
                .collect::<serde_json::Map<_, _>>(),
        })).collect::<Vec<_>>(),
    });
    Ok(Suite {
        benchmark,
        rows,
        markdown,
        json,
    })
}

fn score(
    set: &str,
    gt: &BTreeMap<String, SceneGraph4D>,
    pred: &BTreeMap<String, SceneGraph4D>,
    relations: bool,
) -> Result<SuiteRow> {
    let mut recall = Vec::new();
    let mut stage1 = None;
    for protocol in PROTOCOLS {
        let opts = psg4d_eval::RunOptions {
            protocol,
            k: protocol.default_k(),
            shard: None,
        };
        let partial = psg4d_eval::run(gt, pred, &opts, &|| {})
            .map_err(|e| ModelError::Mismatch(format!("scoring set {set}: {e}")))?;
        if stage1.is_none() {
            stage1 = Some(Stage1Summary::from_videos(partial.stage1.iter()));
        }
        if !relations {
            break;
        }
        recall.push(partial.report());
    }
    Ok(SuiteRow {
        set: set.to_string(),
        videos: gt.len(),
        stage1: stage1.unwrap_or_default(),
        recall,
    })
}

/// Per-class frame recall of one category (percent).
fn class_recall(s: &Stage1Summary, name: &str) -> Option<f64> {
    let c = s.categories.get(name)?;
    let all = c.frame.tp + c.frame.fn_;
    (all > 0).then(|| 100.0 * c.frame.tp as f64 / all as f64)
}

fn markdown(benchmark: &str, model: &Path, rows: &[SuiteRow]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let rel = rows.first().is_some_and(|r| !r.recall.is_empty());
    let _ = writeln!(
        s,
        "{} on {benchmark} (percent; {} videos in all)\n",
        model.display(),
        rows.last().map_or(0, |r| r.videos)
    );
    s.push_str("| set | videos | PQ | things | stuff | VPQ | IDF1 | HOTA | thing recall | lowest thing class |");
    if rel {
        s.push_str(" R/mR@20 psg4d | R/mR@20 pvsg | R/mR@20 vidvrd |");
    }
    s.push('\n');
    s.push_str("|---|---|---|---|---|---|---|---|---|---|");
    if rel {
        s.push_str("---|---|---|");
    }
    s.push('\n');
    for r in rows {
        let (pq, vpq) = (r.stage1.pq(), r.stage1.vpq());
        let hota = r
            .stage1
            .hota
            .as_ref()
            .map_or("-".into(), |h| format!("{:.1}", 100.0 * h.hota));
        let lowest = r
            .stage1
            .categories
            .iter()
            .filter(|(_, c)| c.thing)
            .filter_map(|(n, _)| class_recall(&r.stage1, n).map(|x| (n, x)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or("-".into(), |(n, x)| format!("{n} {x:.1}"));
        let _ = write!(
            s,
            "| {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {hota} | {:.1} | {lowest} |",
            r.set,
            r.videos,
            pq.all.pq,
            pq.things.pq,
            pq.stuff.pq,
            vpq.all.pq,
            r.stage1.identity().0,
            r.stage1.thing_recall(),
        );
        for rep in &r.recall {
            let cell = rep
                .recall_at(20, "")
                .map_or("-".into(), |(x, m)| format!("{x:.1} / {m:.1}"));
            let _ = write!(s, " {cell} |");
        }
        s.push('\n');
    }
    // Per-class recall: one line per category, one column per set.
    let mut names: Vec<(&String, bool)> = rows
        .last()
        .map(|r| {
            r.stage1
                .categories
                .iter()
                .map(|(n, c)| (n, c.thing))
                .collect()
        })
        .unwrap_or_default();
    names.sort_by_key(|(n, thing)| (!thing, n.as_str()));
    let _ = write!(s, "\nFrame recall by category (percent):\n\n| category |");
    for r in rows {
        let _ = write!(s, " {} |", r.set);
    }
    s.push_str("\n|---|");
    s.push_str(&"---|".repeat(rows.len()));
    s.push('\n');
    for (n, thing) in names {
        let _ = write!(s, "| {n}{} |", if thing { "" } else { " (stuff)" });
        for r in rows {
            let _ = write!(
                s,
                " {} |",
                class_recall(&r.stage1, n).map_or("-".into(), |x| format!("{x:.1}"))
            );
        }
        s.push('\n');
    }
    s
}
