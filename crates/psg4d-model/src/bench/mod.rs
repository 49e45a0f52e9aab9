//! The paper's Table 2: for RGB-D the relation rows #4 (3DSGG), #5
//! (PSG4DFormer/t), #6 (/d: stage 1 without depth) and #7 (PSG4DFormer),
//! then the same four on ground-truth tubes (#4*–#7*); for a point-cloud
//! stage 1, rows #1 (3DSGG), #2 (PSG4DFormer/t) and #3 (PSG4DFormer), and
//! #1*–#3*. Each row trains a
//! relation model on the dataset's train split (validated on val) and is
//! scored on its test split by the paper's protocol. A row whose run folder
//! already holds a finished run is only scored again.

pub mod suite;

use crate::engine::Event;
use crate::engine::{RunFolder, RunKind};
use crate::error::{ModelError, Result};
use crate::pipeline::FrontEnd;
use crate::relation::samples::{samples, stage1_ceiling, TubeSource};
use crate::relation::train::{
    evaluate_rel, mean_recall, recall, resolve_configs, train_rel, RelVal,
};
use crate::relation::{load_rel, RelVariant};
use psg4d_data::Dataset;
use serde_json::json;
use std::path::{Path, PathBuf};

/// What to train and where.
pub struct TableOptions<'a> {
    /// The dataset's folder (named in the results).
    pub data: &'a Path,
    /// Stage-1 model for rows #4, #5, #7 (RGB-D) or #1–#3 (point clouds).
    pub seg: &'a Path,
    /// Stage-1 model without depth for row #6 (the row is left out without it).
    pub seg_no_depth: Option<&'a Path>,
    /// Relation config file (as for `train rel --config`).
    pub config: Option<&'a Path>,
    pub epochs: Option<usize>,
    /// Only these rows ("7", "6*", …); all when empty.
    pub rows: &'a [String],
    /// One run per row, the stage-1 cache, `table.md` and `table.json`.
    pub out: &'a Path,
    /// Where the models train and run.
    pub device: &'a crate::Device,
    /// Score on this dataset's test split (its folder and the dataset)
    /// instead of the training dataset's; the rows still train on `data`.
    /// The tables are then `table.<folder name>.md` and `.json`.
    pub test: Option<(&'a Path, &'a dyn Dataset)>,
}

/// Progress of [`table`].
pub enum TableEvent<'a> {
    /// A line for the user.
    Line(String),
    /// Samples of `total` videos for `what` start ("stage 1 (train)").
    Samples { what: &'a str, total: usize },
    /// One video's sample is ready.
    Sample(&'a str),
    /// All samples of this kind are ready.
    SamplesDone,
    /// Training progress of the current row.
    Train(Event<'a, RelVal>),
}

/// The finished table.
pub struct Table {
    /// Test videos scored.
    pub test_videos: usize,
    /// `table.md`: a Markdown table, one line per row.
    pub markdown: String,
    /// `table.json`: the full report of every row.
    pub json: serde_json::Value,
    /// Where the Markdown and JSON tables were written.
    pub files: [PathBuf; 2],
}

/// One row of the table.
struct Row {
    name: String,
    seg: PathBuf,
    variant: RelVariant,
    tubes: TubeSource,
}

/// The Markdown table's header.
pub const HEADER: &str = "| # | method | R/mR@20 | R/mR@50 | R/mR@100 | R@20 static / temporal | stage-1 ceiling R | training |\n|---|---|---|---|---|---|---|---|\n";

/// Trains and scores the rows of Table 2 on `ds`; writes `table.md` and
/// `table.json` into `opts.out`.
pub fn table(
    ds: &dyn Dataset,
    opts: &TableOptions,
    report: &mut dyn FnMut(TableEvent),
) -> Result<Table> {
    let (train_ids, val_ids) = psg4d_data::splits::train_and_val(ds, opts.data)?;
    let (test_dir, test_ds) = opts.test.unwrap_or((opts.data, ds));
    if test_ds.vocabulary() != ds.vocabulary() {
        return Err(ModelError::Mismatch(format!(
            "{}: the test data's vocabulary differs from the training data's ({})",
            test_dir.display(),
            opts.data.display()
        )));
    }
    let test_ids = test_ds.splits().get("test").cloned().unwrap_or_default();
    if test_ids.is_empty() {
        return Err(psg4d_data::DataError::invalid(
            test_dir,
            "splits: expected a non-empty \"test\" split",
        )
        .into());
    }
    // Samples of another dataset's videos are cached apart (ids may repeat).
    let test_tag = opts.test.map(|(dir, _)| test_tag(dir));
    let points = RunFolder::open(opts.seg)?.kind == RunKind::Cloud;
    if points && opts.seg_no_depth.is_some() {
        return Err(ModelError::Mismatch(
            "a point-cloud stage 1 has no /d row: leave out the model without depth".into(),
        ));
    }
    let mut rows = Vec::new();
    for tubes in [TubeSource::Predicted, TubeSource::GroundTruth] {
        let gt = tubes == TubeSource::GroundTruth;
        for (name, seg, variant) in [
            ("3DSGG", Some(opts.seg), RelVariant::Sgg3d),
            ("PSG4DFormer/t", Some(opts.seg), RelVariant::NoTemporal),
            ("PSG4DFormer/d", opts.seg_no_depth, RelVariant::Full),
            ("PSG4DFormer", Some(opts.seg), RelVariant::Full),
        ] {
            if points && name == "PSG4DFormer/d" {
                continue;
            }
            let Some(seg) = seg else {
                report(TableEvent::Line(format!(
                    "{name}: no --seg-no-depth model given; row left out"
                )));
                continue;
            };
            rows.push(Row {
                name: if gt {
                    format!("{name}, ground-truth tubes")
                } else {
                    name.to_string()
                },
                seg: seg.into(),
                variant,
                tubes,
            });
        }
    }
    let mut results = Vec::new();
    let mut table = HEADER.to_string();
    for row in &rows {
        let stage1 = FrontEnd::load(&row.seg, opts.device)?;
        let (cfg, mut tcfg) = resolve_configs(
            &stage1,
            ds.vocabulary(),
            opts.config,
            row.variant,
            opts.epochs,
        )?;
        // Recall at K ranks every candidate: let unconfident predicates
        // offer spans too (at half their peak), ranked below the confident.
        tcfg.infer.relative = 0.5;
        let seg_name = row
            .seg
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "seg".into());
        let cache = opts
            .out
            .join("cache")
            .join(&seg_name)
            .join(match row.tubes {
                TubeSource::Predicted => "predicted",
                TubeSource::GroundTruth => "ground-truth",
            });
        let gt_tag = if row.tubes == TubeSource::Predicted {
            ""
        } else {
            "*"
        };
        let base = row_number(row.variant, row.seg.as_path() == opts.seg, points);
        let num = format!("{base}{gt_tag}");
        if !opts.rows.is_empty() && !opts.rows.contains(&num) {
            continue;
        }
        let run = opts.out.join(format!(
            "row{base}{}",
            if gt_tag.is_empty() { "" } else { "_gt" }
        ));
        report(TableEvent::Line(format!(
            "row {num} ({}): stage 1 from {}",
            row.name,
            row.seg.display()
        )));
        let mut split = |ds: &dyn Dataset, ids: &[String], what: &str, cache: &Path| {
            report(TableEvent::Samples {
                what,
                total: ids.len(),
            });
            let s = samples(&stage1, ds, ids, row.tubes, &cfg, cache, &mut |id| {
                report(TableEvent::Sample(id))
            });
            report(TableEvent::SamplesDone);
            s
        };
        let train = split(ds, &train_ids, "stage 1 (train)", &cache)?;
        let val = split(ds, &val_ids, "stage 1 (val)", &cache)?;
        let test = match &test_tag {
            None => split(ds, &test_ids, "stage 1 (test)", &cache)?,
            Some(tag) => split(test_ds, &test_ids, "stage 1 (test data)", &cache.join(tag))?,
        };
        let extra = json!({
            "vocabulary": ds.vocabulary(), "stage1": row.seg.display().to_string(),
            "tubes": row.tubes, "data": opts.data.display().to_string(),
            "train_videos": train_ids, "val_videos": val_ids,
        });
        // A row already trained to the end in this folder is only scored again.
        train_rel(
            &train,
            &val,
            &cfg,
            &tcfg,
            extra,
            &run,
            true,
            None,
            opts.device,
            &mut |ev| report(TableEvent::Train(ev)),
        )?;
        let train_s = train_seconds(&run.join("metrics.jsonl"));
        crate::pipeline::copy_stage1(&row.seg, &run.join("seg"))?;
        let (net, cfg, _) = load_rel(&run, opts.device)?;
        let scored = evaluate_rel(&net, &cfg, &tcfg.infer, &test)?;
        let ceiling = stage1_ceiling(&test);
        let r = |k| recall(&scored, k);
        let mr = |k| mean_recall(&scored, k);
        // Recall of the vocabulary's predicate groups (static and
        // temporal-only in simulated data), when it has them.
        let groups = match (
            scored.group_recall_at(20, "static"),
            scored.group_recall_at(20, "temporal"),
        ) {
            (Some(s), Some(t)) => format!("{:.2} / {:.2}", s.1, t.1),
            _ => "—".to_string(),
        };
        let line = format!(
            "| {num} | {} | {:.2} / {:.2} | {:.2} / {:.2} | {:.2} / {:.2} | {groups} | {:.2} | {:.0} s |",
            row.name,
            r(20),
            mr(20),
            r(50),
            mr(50),
            r(100),
            mr(100),
            ceiling,
            train_s
        );
        report(TableEvent::Line(line.clone()));
        table.push_str(&line);
        table.push('\n');
        results.push(json!({
            "row": num, "method": row.name, "stage1": row.seg.display().to_string(),
            "variant": row.variant, "tubes": row.tubes, "report": scored.to_json(),
            "stage1_ceiling_R": ceiling, "train_seconds": train_s, "epochs": tcfg.optim.epochs,
        }));
    }
    let json = json!({
        "data": opts.data.display().to_string(), "test_data": test_dir.display().to_string(),
        "test_videos": test_ids, "rows": results,
    });
    std::fs::create_dir_all(opts.out).map_err(ModelError::io(opts.out))?;
    let stem = match &test_tag {
        None => "table".to_string(),
        Some(tag) => format!("table.{tag}"),
    };
    let md = opts.out.join(format!("{stem}.md"));
    psg4d_core::io::write_atomic(&md, table.as_bytes()).map_err(ModelError::io(&md))?;
    let jp = opts.out.join(format!("{stem}.json"));
    let text = serde_json::to_string_pretty(&json).map_err(ModelError::json(&jp, None))?;
    psg4d_core::io::write_atomic(&jp, text.as_bytes()).map_err(ModelError::io(&jp))?;
    Ok(Table {
        test_videos: test_ids.len(),
        markdown: table,
        json,
        files: [md, jp],
    })
}

/// The name under which another dataset's test samples and tables are
/// kept: its folder's name (characters outside `[A-Za-z0-9_-]` as `_`).
fn test_tag(dir: &Path) -> String {
    let dir = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
    let name = dir
        .file_name()
        .map_or("test".into(), |n| n.to_string_lossy());
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The paper's row number of a relation variant: on point clouds #1
/// (3DSGG), #2 (/t), #3 (full); on RGB-D #4, #5, then #6 for the full
/// model on the stage 1 without depth and #7 on the main one.
fn row_number(variant: RelVariant, main_stage1: bool, points: bool) -> u32 {
    match (variant, main_stage1, points) {
        (RelVariant::Sgg3d, _, true) => 1,
        (RelVariant::NoTemporal, _, true) => 2,
        (RelVariant::Full, _, true) => 3,
        (RelVariant::Sgg3d, _, false) => 4,
        (RelVariant::NoTemporal, _, false) => 5,
        (RelVariant::Full, false, false) => 6,
        (RelVariant::Full, true, false) => 7,
    }
}

/// Training seconds of a run: the sum of its metrics lines' `seconds`.
fn train_seconds(metrics: &Path) -> f64 {
    std::fs::read_to_string(metrics)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|m| m["seconds"].as_f64())
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_numbered_as_in_the_paper() {
        use RelVariant::*;
        let n = |v, main, points| row_number(v, main, points);
        assert_eq!(
            [
                n(Sgg3d, true, true),
                n(NoTemporal, true, true),
                n(Full, true, true)
            ],
            [1, 2, 3]
        );
        assert_eq!(
            [
                n(Sgg3d, true, false),
                n(NoTemporal, true, false),
                n(Full, false, false),
                n(Full, true, false)
            ],
            [4, 5, 6, 7]
        );
    }
}
