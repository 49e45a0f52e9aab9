//! `psg4d calibrate`: stage 1's post-processing thresholds chosen on
//! validation videos.

use crate::args::CalibrateArgs;
use crate::datasets;
use anyhow::{bail, Context, Result};
use psg4d_model::stage1::calibrate::{best, calibrate, Grid};
use psg4d_model::stage1::Stage1;
use std::process::ExitCode;

pub fn run(a: CalibrateArgs) -> Result<ExitCode> {
    use psg4d_model::engine::{RunFolder, RunKind};
    match RunFolder::open(&a.model)?.kind {
        RunKind::Rel if a.rel_tau.is_empty() => bail!(
            "{}: a relation model: calibrate stage 1 with --model {}, or the relation model's \
             predicate offsets with --rel-tau (for example --rel-tau 0,0.25,0.5,0.75,1)",
            a.model.display(),
            a.model.join("seg").display()
        ),
        RunKind::Seg | RunKind::Cloud if !a.rel_tau.is_empty() => bail!(
            "{}: --rel-tau: expected a relation model folder (config.json with \
             \"format\": \"psg4d-rel-run\"), found a stage-1 model",
            a.model.display()
        ),
        RunKind::Cloud
            if a.reid_cos.is_empty() && a.reid_window.is_empty() && a.max_speed.is_empty() =>
        {
            return score_points(&a)
        }
        RunKind::Cloud => return tracking(&a),
        _ => {}
    }
    let mut grid = Grid {
        scores: a.scores.clone(),
        overlaps: a.overlaps.clone(),
        upsample: a.upsample.iter().map(|u| u.get()).collect(),
    };
    if grid.upsample.is_empty() {
        // The model's own, once it is loaded.
        grid.upsample
            .push(psg4d_model::stage1::MaskUpsample::Nearest);
    }
    grid.check()?;
    if !(a.reid_cos.is_empty() && a.reid_window.is_empty() && a.max_speed.is_empty()) {
        return tracking(&a);
    }
    if !a.rel_tau.is_empty() {
        return relations(&a);
    }
    let stage1 = Stage1::load(&a.model, &super::device())?;
    let ds = datasets::open_data(&a.data, None, &a.data_opts)?;
    super::check_categories(
        &stage1 as &dyn psg4d_model::tubes::TubeMaker,
        &a.model,
        ds.as_ref(),
        &a.data,
    )?;
    if a.upsample.is_empty() {
        grid.upsample = vec![stage1.settings.panoptic.upsample];
    }
    let ids = split_ids(&a, ds.as_ref())?;
    let bar = crate::progress::videos(ids.len() as u64, "calibrate");
    let trials = calibrate(
        &stage1.model,
        ds.as_ref(),
        &ids,
        &stage1.settings.tracker,
        &grid,
        &mut |id| {
            bar.set_message(id.to_string());
            bar.inc(1);
        },
    )?;
    bar.finish_and_clear();
    let current = stage1.settings.panoptic;
    let top = best(&trials).expect("a non-empty grid").clone();
    println!(
        "{} videos of split {:?} of {}:",
        ids.len(),
        a.split,
        a.data.display()
    );
    println!(
        "  {:>5} {:>7} {:>8} {:>7} {:>7} {:>7} {:>7} {:>7} {:>12}",
        "score", "overlap", "upsample", "PQ", "things", "stuff", "VPQ", "IDF1", "thing recall"
    );
    for t in &trials {
        let mark = mark(t.panoptic == top.panoptic, t.panoptic == current);
        println!(
            "  {:>5.2} {:>7.2} {:>8} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>11.1}%{mark}",
            t.panoptic.score,
            t.panoptic.overlap,
            t.panoptic.upsample.name(),
            t.scores.val.val_pq,
            t.scores.val.val_pq_things,
            t.scores.val.val_pq_stuff,
            t.scores.val.val_vpq,
            t.scores.val.val_idf1,
            t.scores.thing_recall
        );
    }
    if let Some(path) = &a.json {
        let rows: Vec<serde_json::Value> = trials
            .iter()
            .map(|t| {
                serde_json::json!({
                    "score": t.panoptic.score, "overlap": t.panoptic.overlap, "upsample": t.panoptic.upsample,
                    "PQ": t.scores.val.val_pq, "PQ_things": t.scores.val.val_pq_things, "PQ_stuff": t.scores.val.val_pq_stuff,
                    "VPQ": t.scores.val.val_vpq, "IDF1": t.scores.val.val_idf1, "thing_recall": t.scores.thing_recall,
                })
            })
            .collect();
        write_json(
            path,
            &serde_json::json!({
                "model": a.model.display().to_string(), "data": a.data.display().to_string(),
                "split": a.split, "videos": ids, "current": current, "best": top.panoptic, "trials": rows,
            }),
        )?;
    }
    if a.write && top.panoptic != current {
        let path = store_setting(&a.model, "panoptic", serde_json::to_value(top.panoptic)?)?;
        let (was, now) = (current.upsample, top.panoptic.upsample);
        let thresholds =
            (top.panoptic.score, top.panoptic.overlap) != (current.score, current.overlap);
        if thresholds {
            print!(
                "wrote score {} and overlap {} into {} (were {} and {})",
                top.panoptic.score,
                top.panoptic.overlap,
                path.display(),
                current.score,
                current.overlap
            );
            if was != now {
                print!("; mask upsampling {} (was {})", now.name(), was.name());
            }
            println!();
        } else {
            println!(
                "wrote mask upsampling {} into {} (was {})",
                now.name(),
                path.display(),
                was.name()
            );
        }
    } else if a.write {
        println!(
            "the current thresholds are the best; {} unchanged",
            a.model.join("config.json").display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The first `--videos` videos of `--split`.
fn split_ids(a: &CalibrateArgs, ds: &dyn psg4d_data::Dataset) -> Result<Vec<String>> {
    let Some(ids) = ds.splits().get(&a.split).cloned().filter(|v| !v.is_empty()) else {
        bail!(
            "{}: splits: no videos in split {:?} (has {:?})",
            a.data.display(),
            a.split,
            ds.splits().keys().collect::<Vec<_>>()
        );
    };
    Ok(ids
        .into_iter()
        .take(a.videos.unwrap_or(usize::MAX))
        .collect())
}

/// A point-cloud model has no score/overlap grid: it is scored at its own
/// settings, on points (PQ, VPQ, IDF1, and the semantic head's mIoU).
fn score_points(a: &CalibrateArgs) -> Result<ExitCode> {
    if a.write {
        bail!("--write: a point-cloud model has no panoptic thresholds to store");
    }
    let stage1 = psg4d_model::cloud::CloudStage1::load(&a.model, &super::device())?;
    let ds = datasets::open_data(&a.data, None, &a.data_opts)?;
    super::check_categories(&stage1, &a.model, ds.as_ref(), &a.data)?;
    let ids = split_ids(a, ds.as_ref())?;
    let (s, miou) = psg4d_model::cloud::evaluate_cloud(
        &stage1.model,
        ds.as_ref(),
        &ids,
        &stage1.settings.tracker,
    )?;
    let v = psg4d_model::stage1::train::seg_val(&s);
    println!(
        "{} videos of split {:?} of {} (a point-cloud model: scored at its settings, on points; --scores and --overlaps apply to RGB-D models):",
        ids.len(),
        a.split,
        a.data.display()
    );
    println!(
        "  PQ {:.2}  things {:.2}  stuff {:.2}  VPQ {:.2}  IDF1 {:.2}  semantic mIoU {miou:.2}  thing recall {:.1}%",
        v.val_pq,
        v.val_pq_things,
        v.val_pq_stuff,
        v.val_vpq,
        v.val_idf1,
        s.thing_recall()
    );
    if let Some(p) = &a.json {
        let j = serde_json::json!({"summary": s.to_json(), "semantic_miou": miou});
        psg4d_core::io::write_atomic(p, serde_json::to_string_pretty(&j)?.as_bytes())
            .with_context(|| p.display().to_string())?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Tracker mode: the model's thresholds, every tracker setting of the
/// lists (each list defaulting to the model's own value), scored by HOTA.
/// A point-cloud model is scored on points, one network pass per video
/// for the whole grid, as an RGB-D model is.
fn tracking(a: &CalibrateArgs) -> Result<ExitCode> {
    use psg4d_model::pipeline::FrontEnd;
    use psg4d_model::stage1::calibrate::{best_tracking, calibrate_settings, TrackerTrial};
    let stage1 = FrontEnd::load(&a.model, &super::device())?;
    let current = match &stage1 {
        FrontEnd::Rgbd(s) => s.settings.tracker.clone(),
        FrontEnd::Cloud(s) => s.settings.tracker.clone(),
    };
    let or = |v: &Vec<f32>, d: f32| if v.is_empty() { vec![d] } else { v.clone() };
    let (coss, windows, speeds) = (
        or(&a.reid_cos, current.reid_cos),
        or(&a.reid_window, current.reid_window),
        or(&a.max_speed, current.max_speed),
    );
    for (what, list, lo, hi) in [
        ("--reid-cos", &coss, -1.0, 1.0),
        ("--reid-window", &windows, 0.0, 60.0),
        ("--max-speed", &speeds, 0.0, 100.0),
    ] {
        if let Some(bad) = list.iter().find(|&&x| !(x >= lo && x <= hi)) {
            bail!("{what}: expected values in [{lo}, {hi}], found {bad}");
        }
    }
    let mut trackers = Vec::new();
    for &reid_window in &windows {
        for &reid_cos in &coss {
            for &max_speed in &speeds {
                trackers.push(psg4d_model::TrackerConfig {
                    reid_window,
                    reid_cos,
                    max_speed,
                    ..current.clone()
                });
            }
        }
    }
    let ds = datasets::open_data(&a.data, None, &a.data_opts)?;
    super::check_categories(&stage1, &a.model, ds.as_ref(), &a.data)?;
    let ids = split_ids(a, ds.as_ref())?;
    let bar = crate::progress::videos(ids.len() as u64, "calibrate");
    let mut each = |id: &str| {
        bar.set_message(id.to_string());
        bar.inc(1);
    };
    let (trials, what): (Vec<TrackerTrial>, String) = match &stage1 {
        FrontEnd::Rgbd(stage1) => {
            let combos: Vec<_> = trackers
                .iter()
                .map(|t| (stage1.settings.panoptic, t.clone()))
                .collect();
            let trials = calibrate_settings(&stage1.model, ds.as_ref(), &ids, &combos, &mut each)?;
            (
                trials.into_iter().map(|t| t.scores).collect(),
                format!(
                    "thresholds score {} overlap {}",
                    stage1.settings.panoptic.score, stage1.settings.panoptic.overlap
                ),
            )
        }
        FrontEnd::Cloud(stage1) => {
            let (sums, _) = psg4d_model::cloud::evaluate_cloud_trackers(
                &stage1.model,
                ds.as_ref(),
                &ids,
                &trackers,
                &mut each,
            )?;
            (
                trackers
                    .iter()
                    .zip(&sums)
                    .map(|(t, s)| TrackerTrial::of(t, s))
                    .collect(),
                "a point-cloud model, scored on points".to_string(),
            )
        }
    };
    bar.finish_and_clear();
    let top = best_tracking(&trials, &current)
        .expect("a non-empty grid")
        .clone();
    println!(
        "{} videos of split {:?} of {} (tracker settings; {what}):",
        ids.len(),
        a.split,
        a.data.display(),
    );
    println!(
        "  {:>6} {:>8} {:>6} {:>7} {:>7} {:>9} {:>7}",
        "window", "reid cos", "speed", "HOTA", "IDF1", "switches", "PQ"
    );
    for t in &trials {
        let mark = mark(t.tracker == top.tracker, t.tracker == current);
        println!(
            "  {:>5.1}s {:>8.2} {:>6.1} {:>7.2} {:>7.2} {:>9} {:>7.2}{mark}",
            t.tracker.reid_window,
            t.tracker.reid_cos,
            t.tracker.max_speed,
            t.hota,
            t.val.val_idf1,
            t.id_switches,
            t.val.val_pq
        );
    }
    if let Some(path) = &a.json {
        let rows: Vec<serde_json::Value> = trials
            .iter()
            .map(|t| {
                serde_json::json!({
                    "tracker": t.tracker, "HOTA": t.hota, "IDF1": t.val.val_idf1,
                    "id_switches": t.id_switches, "PQ": t.val.val_pq, "PQ_things": t.val.val_pq_things,
                })
            })
            .collect();
        write_json(
            path,
            &serde_json::json!({
                "model": a.model.display().to_string(), "data": a.data.display().to_string(),
                "split": a.split, "videos": ids, "current": current, "best": top.tracker, "trials": rows,
            }),
        )?;
    }
    if a.write && top.tracker != current {
        let path = store_setting(&a.model, "tracker", serde_json::to_value(&top.tracker)?)?;
        println!(
            "wrote re-identification window {} s, cosine {} and speed {} m/s into {}",
            top.tracker.reid_window,
            top.tracker.reid_cos,
            top.tracker.max_speed,
            path.display()
        );
    } else if a.write {
        println!(
            "the current tracker settings are the best; {} unchanged",
            a.model.join("config.json").display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// One τ of the relation mode: its offsets and validation recall.
struct RelTrial {
    tau: f32,
    bias: Vec<f32>,
    r20: f64,
    mr20: f64,
    r50: f64,
    mr50: f64,
}

impl RelTrial {
    /// What the best τ maximises: the mean of R@20 and mR@20.
    fn objective(&self) -> f64 {
        (self.r20 + self.mr20) / 2.0
    }
}

/// Relation mode: the per-predicate logit adjustment's strength τ chosen
/// on `--split` by the mean of R@20 and mR@20 (paper protocol), with the
/// predicate shares counted on the dataset's `train` split.
fn relations(a: &CalibrateArgs) -> Result<ExitCode> {
    use psg4d_model::relation::infer::prior_bias;
    use psg4d_model::relation::samples::{samples, TubeSource};
    use psg4d_model::relation::train::{evaluate_rel, mean_recall, recall};
    if let Some(bad) = a.rel_tau.iter().find(|&&t| !(0.0..=5.0).contains(&t)) {
        bail!("--rel-tau: expected values in [0, 5], found {bad}");
    }
    let p = psg4d_model::pipeline::Pipeline::load(&a.model, &super::device())?;
    let ds = datasets::open_data(&a.data, None, &a.data_opts)?;
    super::check_categories(&p.stage1, &a.model, ds.as_ref(), &a.data)?;
    let predicates = p.vocab.predicates().to_vec();
    if ds.vocabulary().predicates() != predicates.as_slice() {
        bail!(
            "{}: vocabulary.predicates: expected the model's {} predicates {:?}, found {:?}",
            a.data.display(),
            predicates.len(),
            predicates,
            ds.vocabulary().predicates()
        );
    }
    let ids = split_ids(a, ds.as_ref())?;
    let Some(train) = ds.splits().get("train").filter(|v| !v.is_empty()) else {
        bail!(
            "{}: splits: no \"train\" split to count the predicates on (has {:?})",
            a.data.display(),
            ds.splits().keys().collect::<Vec<_>>()
        );
    };
    if train.iter().any(|id| ids.contains(id)) {
        bail!("--split {:?}: it shares videos with the train split, whose relations give the priors; calibrate on validation videos", a.split);
    }
    let mut counts = vec![0usize; predicates.len()];
    for id in train {
        for r in ds.scene_graph(id, false)?.relations {
            match predicates.iter().position(|q| *q == r.predicate) {
                Some(k) => counts[k] += 1,
                None => bail!(
                    "{}: video {id}: relation predicate {:?} is not in the vocabulary",
                    a.data.display(),
                    r.predicate
                ),
            }
        }
    }
    let tmp;
    let cache = match &a.cache {
        Some(c) => c.clone(),
        None => {
            tmp = tempfile::tempdir().context("a temporary folder for stage 1's tubes")?;
            tmp.path().to_path_buf()
        }
    };
    let bar = crate::progress::videos(ids.len() as u64, "stage 1");
    let val = samples(
        &p.stage1,
        ds.as_ref(),
        &ids,
        TubeSource::Predicted,
        &p.rel_cfg,
        &cache,
        &mut |id| {
            bar.set_message(id.to_string());
            bar.inc(1);
        },
    )?;
    bar.finish_and_clear();
    let current = p.infer.bias.clone();
    let mut trials = Vec::new();
    for &tau in &a.rel_tau {
        let icfg = psg4d_model::relation::infer::RelInferConfig {
            bias: if tau == 0.0 {
                Vec::new()
            } else {
                prior_bias(&counts, tau)
            },
            ..p.infer.clone()
        };
        let rep = evaluate_rel(&p.rel, &p.rel_cfg, &icfg, &val)?;
        trials.push(RelTrial {
            tau,
            bias: icfg.bias,
            r20: recall(&rep, 20),
            mr20: mean_recall(&rep, 20),
            r50: recall(&rep, 50),
            mr50: mean_recall(&rep, 50),
        });
    }
    // The first of the best (the smallest τ on a tie), as stage 1's `best`.
    let top = trials
        .iter()
        .fold(None::<&RelTrial>, |b, t| match b {
            Some(b) if b.objective() >= t.objective() => Some(b),
            _ => Some(t),
        })
        .expect("a non-empty --rel-tau");
    println!(
        "{} videos of split {:?} of {} (predicate shares from {} training videos, {} relations):",
        ids.len(),
        a.split,
        a.data.display(),
        train.len(),
        counts.iter().sum::<usize>()
    );
    println!(
        "  {:>5} {:>7} {:>7} {:>7} {:>7} {:>9}",
        "tau", "R@20", "mR@20", "R@50", "mR@50", "objective"
    );
    for t in &trials {
        let m = mark(t.tau == top.tau, t.bias == current);
        println!(
            "  {:>5.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>9.2}{m}",
            t.tau,
            t.r20,
            t.mr20,
            t.r50,
            t.mr50,
            t.objective()
        );
    }
    if let Some(path) = &a.json {
        let rows: Vec<serde_json::Value> = trials
            .iter()
            .map(|t| {
                serde_json::json!({
                    "tau": t.tau, "bias": t.bias, "R@20": t.r20, "mR@20": t.mr20, "R@50": t.r50,
                    "mR@50": t.mr50, "objective": t.objective(),
                })
            })
            .collect();
        write_json(
            path,
            &serde_json::json!({
                "model": a.model.display().to_string(), "data": a.data.display().to_string(),
                "split": a.split, "videos": ids, "predicates": predicates, "train_counts": counts,
                "current": current, "best_tau": top.tau, "trials": rows,
            }),
        )?;
    }
    if a.write && top.bias != current {
        let infer = psg4d_model::relation::infer::RelInferConfig {
            bias: top.bias.clone(),
            ..p.infer.clone()
        };
        let path = store_setting(&a.model, "infer", serde_json::to_value(&infer)?)?;
        println!(
            "wrote the offsets of tau {} into {} (infer.bias)",
            top.tau,
            path.display()
        );
    } else if a.write {
        println!(
            "the current offsets are the best; {} unchanged",
            a.model.join("config.json").display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes `value` as pretty JSON to `path` (atomically) and says so.
fn write_json(path: &std::path::Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    psg4d_core::io::write_atomic(path, text.as_bytes())
        .with_context(|| format!("{}", path.display()))?;
    println!("wrote {}", path.display());
    Ok(())
}

/// Stores `value` as `"train"."<key>"` in the model folder's config.json;
/// returns the file's path.
fn store_setting(
    model: &std::path::Path,
    key: &str,
    value: serde_json::Value,
) -> Result<std::path::PathBuf> {
    let run = psg4d_model::engine::RunFolder::open(model)?;
    let (path, mut cfg) = (run.config_path(), run.config);
    cfg["train"][key] = value;
    psg4d_core::io::write_atomic(&path, serde_json::to_string_pretty(&cfg)?.as_bytes())
        .with_context(|| format!("{}", path.display()))?;
    Ok(path)
}

/// The table's note on a trial: the best, the model's current setting.
fn mark(best: bool, current: bool) -> &'static str {
    match (best, current) {
        (true, true) => "  best, current",
        (true, false) => "  best",
        (false, true) => "  current",
        _ => "",
    }
}
