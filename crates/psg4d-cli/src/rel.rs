//! Stage-2 commands: `train rel`, `train pipeline`, `infer`.

use crate::{open_video, say, Bar};
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use psg4d_data::{open_dataset, Dataset};
use psg4d_model::pipeline::{sample, Stage1, TubeSource};
use psg4d_model::relation::train::{RelSample, RelTrainConfig};
use psg4d_model::relation::{RelConfig, RelVariant};
use psg4d_model::train::Event;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Options of `psg4d train rel`.
#[derive(clap::Args, Clone)]
pub struct RelArgs {
    /// The stage-1 run or model folder whose tubes the relation model reads.
    #[arg(long)]
    pub seg: PathBuf,
    /// Dataset (any layout) with train and val (or test) splits.
    #[arg(long)]
    pub data: PathBuf,
    /// Run folder: config.json, model.safetensors, optim.safetensors, state.json, metrics.jsonl, seg/.
    #[arg(long)]
    pub out: PathBuf,
    /// JSON with "model" (a RelConfig) and/or "train" (a RelTrainConfig).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// full, no-temporal (/t) or sgg3d (the 3DSGG baseline).
    #[arg(long, value_enum, default_value = "full")]
    pub variant: RelVariantArg,
    /// Tubes the model trains on: predicted (stage 1, end to end),
    /// ground-truth, or both (the train videos twice, once with each; the
    /// val split is scored on predicted tubes).
    #[arg(long, value_enum, default_value = "predicted")]
    pub tubes: TubesArg,
    /// Where stage-1 outputs per video are cached (default: OUT/cache/TUBES;
    /// with --tubes both, the folder holding predicted/ and ground-truth/).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// How predicted tubes inherit ground-truth relations: video (volume
    /// IoU ≥ 0.5 over the whole video, the paper's rule) or span (IoU ≥ 0.5
    /// over each relation's span). Overrides the config.
    #[arg(long, value_enum)]
    pub association: Option<AssociationArg>,
    /// Epochs (overrides the config).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Continue a killed run after its last finished epoch.
    #[arg(long)]
    pub resume: bool,
    /// Stop after this many epochs in this invocation.
    #[arg(long)]
    pub stop_after: Option<usize>,
    #[command(flatten)]
    pub data_opts: crate::datasets::DataOpts,
}

#[derive(Clone, Copy, PartialEq, clap::ValueEnum)]
pub enum AssociationArg {
    Video,
    Span,
}

#[derive(Clone, Copy, PartialEq, clap::ValueEnum)]
pub enum RelVariantArg {
    Full,
    NoTemporal,
    Sgg3d,
}

#[derive(Clone, Copy, PartialEq, clap::ValueEnum)]
pub enum TubesArg {
    Predicted,
    GroundTruth,
    Both,
}

impl From<RelVariantArg> for RelVariant {
    fn from(v: RelVariantArg) -> Self {
        match v {
            RelVariantArg::Full => RelVariant::Full,
            RelVariantArg::NoTemporal => RelVariant::NoTemporal,
            RelVariantArg::Sgg3d => RelVariant::Sgg3d,
        }
    }
}

impl From<TubesArg> for TubeSource {
    fn from(v: TubesArg) -> Self {
        match v {
            TubesArg::Predicted | TubesArg::Both => TubeSource::Predicted,
            TubesArg::GroundTruth => TubeSource::GroundTruth,
        }
    }
}

/// `(train, val)` video ids of a dataset.
pub fn split_ids(ds: &dyn Dataset, data: &Path) -> Result<(Vec<String>, Vec<String>)> {
    let splits = ds.splits();
    let train = splits.get("train").cloned().unwrap_or_default();
    let val = splits
        .get("val")
        .or_else(|| splits.get("test"))
        .cloned()
        .unwrap_or_default();
    if train.is_empty() {
        bail!(
            "{}: splits: expected a non-empty \"train\" split",
            data.display()
        );
    }
    Ok((train, val))
}

/// Relation samples of `ids` with a progress bar.
pub fn samples(
    stage1: &Stage1,
    ds: &dyn Dataset,
    ids: &[String],
    source: TubeSource,
    cfg: &RelConfig,
    cache: &Path,
    what: &str,
) -> Result<Vec<RelSample>> {
    let bar = ProgressBar::new(ids.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} videos {msg} ({eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(what.to_string());
    let mut out = Vec::new();
    for id in ids {
        bar.set_message(id.clone());
        out.push(sample(stage1, ds, id, source, cfg, cache).map_err(anyhow::Error::msg)?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(out)
}

/// The relation-training progress bar (steps, loss).
fn steps_bar() -> ProgressBar {
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("train rel [{bar:30}] {pos}/{len} steps loss {msg} ({eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar
}

/// Copies a stage-1 model's config and weights into `dst` (unless it is
/// already there).
fn copy_stage1(src: &Path, dst: &Path) -> Result<()> {
    if src.canonicalize().ok() == dst.canonicalize().ok() {
        return Ok(());
    }
    std::fs::create_dir_all(dst).with_context(|| format!("{}", dst.display()))?;
    for f in ["config.json", "model.safetensors"] {
        let bytes =
            std::fs::read(src.join(f)).with_context(|| format!("{}", src.join(f).display()))?;
        psg4d_core::io::write_atomic(&dst.join(f), &bytes)
            .with_context(|| format!("{}", dst.join(f).display()))?;
    }
    Ok(())
}

/// The resolved relation config and training settings.
pub fn rel_configs(
    stage1: &Stage1,
    ds: &dyn Dataset,
    config: Option<&Path>,
    variant: RelVariant,
    epochs: Option<usize>,
) -> Result<(RelConfig, RelTrainConfig)> {
    let vocab = ds.vocabulary();
    let mut cfg = RelConfig::new(
        variant,
        stage1.model.cfg.hidden_dim,
        vocab.num_categories(),
        vocab.predicates().len(),
    );
    cfg.depth_scale = stage1.model.cfg.max_depth;
    let mut tcfg = RelTrainConfig::default();
    if let Some(p) = config {
        let v: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(p).with_context(|| format!("{}", p.display()))?,
        )
        .with_context(|| format!("{}", p.display()))?;
        if let Some(m) = v.get("model") {
            cfg = serde_json::from_value(m.clone())
                .with_context(|| format!("{}: model", p.display()))?;
            cfg.variant = variant;
        }
        if let Some(t) = v.get("train") {
            tcfg = serde_json::from_value(t.clone())
                .with_context(|| format!("{}: train", p.display()))?;
        }
    }
    for (what, have, want) in [
        ("num_classes", cfg.num_classes, vocab.num_categories()),
        (
            "num_predicates",
            cfg.num_predicates,
            vocab.predicates().len(),
        ),
        ("embed_dim", cfg.embed_dim, stage1.model.cfg.hidden_dim),
    ] {
        if have != want {
            bail!("model.{what} is {have} but the data and stage-1 model need {want}");
        }
    }
    if let Some(e) = epochs {
        tcfg.epochs = e;
    }
    Ok((cfg, tcfg))
}

pub fn train_rel(a: &RelArgs) -> Result<ExitCode> {
    // Held through the tube cache and training (which claims it again).
    let _claim = psg4d_core::io::claim_output(&a.out)?;
    let ds = crate::datasets::open_data(&a.data, None, &a.data_opts)?;
    let (train_ids, val_ids) = split_ids(ds.as_ref(), &a.data)?;
    let stage1 = Stage1::load(&a.seg).map_err(anyhow::Error::msg)?;
    if stage1.model.cfg.num_classes != ds.vocabulary().num_categories() {
        bail!(
            "{}: the stage-1 model predicts {} categories but {} has {}",
            a.seg.display(),
            stage1.model.cfg.num_classes,
            a.data.display(),
            ds.vocabulary().num_categories()
        );
    }
    let (cfg, mut tcfg) = rel_configs(
        &stage1,
        ds.as_ref(),
        a.config.as_deref(),
        a.variant.into(),
        a.epochs,
    )?;
    if let Some(assoc) = a.association {
        tcfg.association = match assoc {
            AssociationArg::Video => psg4d_model::relation::train::Association::Video,
            AssociationArg::Span => psg4d_model::relation::train::Association::Span,
        };
    }
    let source: TubeSource = a.tubes.into();
    let leaf = |s: TubeSource| match s {
        TubeSource::Predicted => "predicted",
        TubeSource::GroundTruth => "ground-truth",
    };
    let cache_for = |s: TubeSource| match (&a.cache, a.tubes) {
        (Some(c), TubesArg::Both) => c.join(leaf(s)),
        (Some(c), _) => c.clone(),
        (None, _) => a.out.join("cache").join(leaf(s)),
    };
    let cache = cache_for(source);
    let t0 = std::time::Instant::now();
    let mut train = samples(
        &stage1,
        ds.as_ref(),
        &train_ids,
        source,
        &cfg,
        &cache,
        "stage 1 (train)",
    )?;
    if a.tubes == TubesArg::Both {
        train.extend(samples(
            &stage1,
            ds.as_ref(),
            &train_ids,
            TubeSource::GroundTruth,
            &cfg,
            &cache_for(TubeSource::GroundTruth),
            "ground-truth tubes (train)",
        )?);
    }
    let val = samples(
        &stage1,
        ds.as_ref(),
        &val_ids,
        source,
        &cfg,
        &cache,
        "stage 1 (val)",
    )?;
    let stage1_s = t0.elapsed().as_secs_f64();
    copy_stage1(&a.seg, &a.out.join("seg"))?;
    let extra = serde_json::json!({
        "vocabulary": ds.vocabulary(),
        "stage1": a.seg.display().to_string(),
        "tubes": match a.tubes {
            TubesArg::Both => serde_json::json!("both"),
            _ => serde_json::json!(source),
        },
        "data": a.data.display().to_string(),
        "train_videos": train_ids,
        "val_videos": val_ids,
    });
    let bar = steps_bar();
    let t1 = std::time::Instant::now();
    let last = psg4d_model::relation::train::train_rel(
        &train,
        &val,
        &cfg,
        &tcfg,
        extra,
        &a.out,
        a.resume,
        a.stop_after,
        &mut |ev| match ev {
            Event::Loaded { train, val, steps } => {
                bar.set_length(steps);
                say(&bar, format!(
                    "{train} training videos, {val} validation videos, {steps} steps (stage 1 took {stage1_s:.0} s)"
                ));
            }
            Event::Step { step, loss } => {
                bar.set_position(step);
                bar.set_message(format!("{loss:.4}"));
            }
            Event::Epoch(m) => say(&bar, format!(
                "epoch {}: loss {:.4}, val R@20 {:.2} R@50 {:.2} R@100 {:.2} mR@20 {:.2}, {:.1} s",
                m["epoch"],
                m["loss"].as_f64().unwrap_or(0.0),
                m["val_R@20"].as_f64().unwrap_or(0.0),
                m["val_R@50"].as_f64().unwrap_or(0.0),
                m["val_R@100"].as_f64().unwrap_or(0.0),
                m["val_mR@20"].as_f64().unwrap_or(0.0),
                m["seconds"].as_f64().unwrap_or(0.0)
            )),
        },
    )
    .map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    println!(
        "trained into {} in {:.0} s (+{stage1_s:.0} s of stage 1): {last}",
        a.out.display(),
        t1.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}

pub fn infer(
    model: &Path,
    video: &Path,
    id: Option<&str>,
    out: &Path,
    rerun: Option<&Path>,
) -> Result<ExitCode> {
    crate::rrd::check(rerun)?;
    let p = psg4d_model::pipeline::Pipeline::load(model).map_err(anyhow::Error::msg)?;
    let (vid, _gt) = open_video(video, id)?;
    let (h, w) = vid.size();
    if vid.num_frames() == 0 {
        bail!("{}: the video has no frames", video.display());
    }
    let [ih, iw] = p.stage1.model.cfg.input_size;
    if (h as usize, w as usize) != (ih, iw) {
        eprintln!(
            "note: the video is {w}x{h}; frames are resized to the model's {iw}x{ih} input and masks come back at {w}x{h}"
        );
    }
    let bar = Bar::new(vid.num_frames() as u64, "infer");
    let t0 = std::time::Instant::now();
    let g = p
        .infer(vid.as_ref(), &mut |_| bar.0.inc(1))
        .map_err(anyhow::Error::msg)?;
    bar.0.finish_and_clear();
    let secs = t0.elapsed().as_secs_f64();
    psg4d_core::write_scene_graph(out, &g)?;
    println!(
        "{} frames in {secs:.1} s ({:.1} frames/s): {} entities, {} relations; written to {}",
        vid.num_frames(),
        vid.num_frames() as f64 / secs,
        g.entities.len(),
        g.relations.len(),
        out.display()
    );
    if g.entities.is_empty() {
        println!("no entity was detected: the graph is empty");
    }
    if let Some(path) = rerun {
        crate::rrd::write(path, vid.as_ref(), &g, 1)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// One row of the Table-2 benchmark.
struct Row {
    name: String,
    seg: PathBuf,
    variant: RelVariant,
    tubes: TubeSource,
}

/// `psg4d bench table`: trains the relation rows of the paper's Table 2
/// (RGB-D #4–#7), then the same four on ground-truth tubes (#4*–#7*), on one
/// dataset's train split and scores them on its test split.
pub fn bench_table(
    data: &Path,
    seg: &Path,
    seg_no_depth: Option<&Path>,
    config: Option<&Path>,
    epochs: Option<usize>,
    only: &[String],
    out: &Path,
) -> Result<ExitCode> {
    let ds = open_dataset(data, None)?;
    let (train_ids, val_ids) = split_ids(ds.as_ref(), data)?;
    let test_ids = ds.splits().get("test").cloned().unwrap_or_default();
    if test_ids.is_empty() {
        bail!(
            "{}: splits: expected a non-empty \"test\" split",
            data.display()
        );
    }
    let mut rows = Vec::new();
    for tubes in [TubeSource::Predicted, TubeSource::GroundTruth] {
        let gt = tubes == TubeSource::GroundTruth;
        for (name, seg, variant) in [
            ("3DSGG", Some(seg), RelVariant::Sgg3d),
            ("PSG4DFormer/t", Some(seg), RelVariant::NoTemporal),
            ("PSG4DFormer/d", seg_no_depth, RelVariant::Full),
            ("PSG4DFormer", Some(seg), RelVariant::Full),
        ] {
            let Some(seg) = seg else {
                println!("{name}: no --seg-no-depth model given; row left out");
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
    let mut table = String::new();
    table.push_str("| # | method | R/mR@20 | R/mR@50 | R/mR@100 | R@20 static / temporal | stage-1 ceiling R | training |\n|---|---|---|---|---|---|---|---|\n");
    for row in &rows {
        let stage1 = Stage1::load(&row.seg).map_err(anyhow::Error::msg)?;
        let (cfg, mut tcfg) = rel_configs(&stage1, ds.as_ref(), config, row.variant, epochs)?;
        // Recall at K ranks every candidate: let unconfident predicates
        // offer spans too (at half their peak), ranked below the confident.
        tcfg.infer.relative = 0.5;
        let seg_name = row
            .seg
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "seg".into());
        let cache = out.join("cache").join(&seg_name).join(match row.tubes {
            TubeSource::Predicted => "predicted",
            TubeSource::GroundTruth => "ground-truth",
        });
        let gt_tag = if row.tubes == TubeSource::Predicted {
            ""
        } else {
            "*"
        };
        let base = match (row.variant, row.seg.as_path() == seg) {
            (RelVariant::Sgg3d, _) => 4,
            (RelVariant::NoTemporal, _) => 5,
            (RelVariant::Full, false) => 6,
            (RelVariant::Full, true) => 7,
        };
        let num = format!("{base}{gt_tag}");
        if !only.is_empty() && !only.contains(&num) {
            continue;
        }
        let run = out.join(format!(
            "row{base}{}",
            if gt_tag.is_empty() { "" } else { "_gt" }
        ));
        println!(
            "row {num} ({}): stage 1 from {}",
            row.name,
            row.seg.display()
        );
        let train = samples(
            &stage1,
            ds.as_ref(),
            &train_ids,
            row.tubes,
            &cfg,
            &cache,
            "stage 1 (train)",
        )?;
        let val = samples(
            &stage1,
            ds.as_ref(),
            &val_ids,
            row.tubes,
            &cfg,
            &cache,
            "stage 1 (val)",
        )?;
        let test = samples(
            &stage1,
            ds.as_ref(),
            &test_ids,
            row.tubes,
            &cfg,
            &cache,
            "stage 1 (test)",
        )?;
        let extra = serde_json::json!({
            "vocabulary": ds.vocabulary(), "stage1": row.seg.display().to_string(),
            "tubes": row.tubes, "data": data.display().to_string(),
            "train_videos": train_ids, "val_videos": val_ids,
        });
        let bar = steps_bar();
        // A row already trained to the end in this folder is only scored again.
        psg4d_model::relation::train::train_rel(
            &train,
            &val,
            &cfg,
            &tcfg,
            extra,
            &run,
            true,
            None,
            &mut |ev| match ev {
                Event::Loaded { steps, .. } => bar.set_length(steps),
                Event::Step { step, loss } => {
                    bar.set_position(step);
                    bar.set_message(format!("{loss:.4}"));
                }
                Event::Epoch(_) => {}
            },
        )
        .map_err(anyhow::Error::msg)?;
        bar.finish_and_clear();
        let train_s: f64 = std::fs::read_to_string(run.join("metrics.jsonl"))
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter_map(|m| m["seconds"].as_f64())
            .sum();
        copy_stage1(&row.seg, &run.join("seg"))?;
        let (net, cfg, _) =
            psg4d_model::relation::train::load_rel(&run).map_err(anyhow::Error::msg)?;
        let report = psg4d_model::relation::train::evaluate_rel(&net, &cfg, &tcfg.infer, &test)
            .map_err(anyhow::Error::msg)?;
        let ceiling = stage1_ceiling(&test);
        let r = |k| psg4d_model::relation::train::recall(&report, k);
        let mr = |k| psg4d_model::relation::train::mean_recall(&report, k);
        // Recall of the vocabulary's predicate groups (static and
        // temporal-only in simulated data), when it has them.
        let groups = match (
            report.group_recall_at(20, "static"),
            report.group_recall_at(20, "temporal"),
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
        println!("{line}");
        table.push_str(&line);
        table.push('\n');
        results.push(serde_json::json!({
            "row": num, "method": row.name, "stage1": row.seg.display().to_string(),
            "variant": row.variant, "tubes": row.tubes, "report": report.to_json(),
            "stage1_ceiling_R": ceiling, "train_seconds": train_s, "epochs": tcfg.epochs,
        }));
    }
    std::fs::create_dir_all(out)?;
    psg4d_core::io::write_atomic(&out.join("table.md"), table.as_bytes())?;
    psg4d_core::io::write_atomic(
        &out.join("table.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "data": data.display().to_string(), "test_videos": test_ids, "rows": results,
        }))?
        .as_bytes(),
    )?;
    println!(
        "\n{} on {} test videos (paper protocol, percent):\n\n{table}",
        data.display(),
        test_ids.len()
    );
    println!(
        "written to {} and table.json",
        out.join("table.md").display()
    );
    Ok(ExitCode::SUCCESS)
}

/// The share of ground-truth relations (percent) that the samples' tubes
/// can reach at all ([`psg4d_eval::reachable_relations`]).
fn stage1_ceiling(samples: &[RelSample]) -> f64 {
    let (ok, all) = samples.iter().fold((0, 0), |(ok, all), s| {
        let (o, a) = psg4d_eval::reachable_relations(&s.gt, &s.graph);
        (ok + o, all + a)
    });
    100.0 * ok as f64 / all.max(1) as f64
}
