//! `psg4d train seg`, `train rel` and `train pipeline`.

use crate::args::{
    AssociationArg, PipelineArgs, RelArgs, RelVariantArg, SegArgs, TubesArg, VariantArg,
};
use crate::datasets;
use crate::progress::say;
use anyhow::{bail, Result};
use psg4d_data::Dataset;
use psg4d_model::engine::Event;
use psg4d_model::pipeline::FrontEnd;
use psg4d_model::relation::samples::{RelSample, TubeSource};
use psg4d_model::relation::{RelConfig, RelVariant};
use psg4d_model::tubes::TubeMaker;
use std::path::Path;
use std::process::ExitCode;

pub fn seg(a: SegArgs) -> Result<ExitCode> {
    if a.modality.is_cloud() {
        if a.variant != VariantArg::Full || a.pretrained.is_some() {
            bail!("--modality cloud: --variant and --pretrained are for the RGB-D model");
        }
        return train_cloud(&a);
    }
    train_seg(
        &a.data,
        &a.out,
        a.config.as_deref(),
        a.variant,
        a.epochs,
        a.resume,
        a.stop_after,
        a.pretrained.as_deref(),
        a.init.as_deref(),
        &a.data_opts,
    )
}

/// Both stages: stage 1 into OUT/seg, then the relation model into OUT.
pub fn pipeline(a: PipelineArgs) -> Result<ExitCode> {
    let seg = a.out.join("seg");
    train_seg(
        &a.data,
        &seg,
        a.seg_config.as_deref(),
        a.seg_variant,
        None,
        a.resume,
        None,
        None,
        None,
        &a.data_opts,
    )?;
    rel(&RelArgs {
        seg,
        data: a.data,
        out: a.out,
        config: a.rel_config,
        variant: a.variant,
        tubes: TubesArg::Predicted,
        cache: None,
        association: None,
        epochs: None,
        resume: a.resume,
        stop_after: None,
        data_opts: a.data_opts,
    })
}

#[allow(clippy::too_many_arguments)]
fn train_seg(
    data: &Path,
    out: &Path,
    config: Option<&Path>,
    variant: VariantArg,
    epochs: Option<usize>,
    resume: bool,
    stop_after: Option<usize>,
    pretrained: Option<&Path>,
    init: Option<&Path>,
    data_opts: &datasets::DataOpts,
) -> Result<ExitCode> {
    use psg4d_model::engine::Event;
    use psg4d_model::stage1::{SegConfig, SegRun, TrainConfig};
    let ds = datasets::open_data(data, None, data_opts)?;
    let (train_ids, val_ids) = psg4d_data::splits::train_and_val(ds.as_ref(), data)?;
    let classes = ds.vocabulary().num_categories();
    let (mut mcfg, mut tcfg) = psg4d_model::config_file::model_and_train(
        config,
        SegConfig::cpu_small(classes),
        TrainConfig::default(),
    )?;
    check_classes(mcfg.num_classes, classes)?;
    if variant == VariantArg::NoDepth {
        mcfg = mcfg.without_depth();
    }
    if let Some(e) = epochs {
        tcfg.optim.epochs = e;
    }
    let bar = crate::progress::steps("train");
    let device = super::device();
    let run = SegRun {
        device: &device,
        train_ids: &train_ids,
        val_ids: &val_ids,
        out,
        resume,
        stop_after,
        pretrained,
        init,
    };
    let done = psg4d_model::stage1::train_seg(ds.as_ref(), &mcfg, &tcfg, &run, &mut |ev| {
        match ev {
        Event::Loaded { train, val, steps, notes } => {
            for n in notes {
                say(&bar, n);
            }
            bar.set_length(steps);
            say(&bar, format!("{train} training frames, {val} validation videos, {steps} steps"));
        }
        Event::Step { step, loss } => {
            bar.set_position(step);
            bar.set_message(format!("{loss:.3}"));
        }
        Event::Epoch(m) => say(&bar, format!(
            "epoch {}: loss {:.3}, val PQ {:.1} (things {:.1}, stuff {:.1}), IDF1 {:.1}, {:.0} s",
            m.epoch, m.loss, m.val.val_pq, m.val.val_pq_things, m.val.val_pq_stuff, m.val.val_idf1, m.seconds
        )),
    }
    })?;
    bar.finish_and_clear();
    if let (Some(p), Some(r)) = (pretrained, &done.import) {
        println!(
            "imported {} variables from {} (skipped {}: {})",
            r.loaded,
            p.display(),
            r.skipped.len(),
            r.skipped.join(", ")
        );
    }
    println!(
        "trained into {}: {}",
        out.display(),
        serde_json::to_string(&done.last)?
    );
    Ok(ExitCode::SUCCESS)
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

/// Relation samples of `ids` with a progress bar.
fn samples(
    stage1: &dyn TubeMaker,
    ds: &dyn Dataset,
    ids: &[String],
    source: TubeSource,
    cfg: &RelConfig,
    cache: &Path,
    what: &str,
) -> Result<Vec<RelSample>> {
    let bar = crate::progress::videos(ids.len() as u64, what);
    let out =
        psg4d_model::relation::samples::samples(stage1, ds, ids, source, cfg, cache, &mut |id| {
            bar.set_message(id.to_string());
            bar.inc(1);
        })?;
    bar.finish_and_clear();
    Ok(out)
}

pub fn rel(a: &RelArgs) -> Result<ExitCode> {
    // Held through the tube cache and training (which claims it again).
    let _claim = psg4d_core::io::claim_output(&a.out)?;
    let ds = crate::datasets::open_data(&a.data, None, &a.data_opts)?;
    let (train_ids, val_ids) = psg4d_data::splits::train_and_val(ds.as_ref(), &a.data)?;
    let stage1 = FrontEnd::load(&a.seg, &super::device())?;
    super::check_categories(&stage1, &a.seg, ds.as_ref(), &a.data)?;
    let (cfg, mut tcfg) = psg4d_model::relation::train::resolve_configs(
        &stage1,
        ds.vocabulary(),
        a.config.as_deref(),
        a.variant.into(),
        a.epochs,
    )?;
    if let Some(assoc) = a.association {
        tcfg.association = match assoc {
            AssociationArg::Video => psg4d_model::relation::targets::Association::Video,
            AssociationArg::Span => psg4d_model::relation::targets::Association::Span,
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
    psg4d_model::pipeline::copy_stage1(&a.seg, &a.out.join("seg"))?;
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
    let bar = crate::progress::steps("train rel");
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
        &super::device(),
        &mut |ev| match ev {
            Event::Loaded {
                train,
                val,
                steps,
                notes,
            } => {
                for n in notes {
                    say(&bar, n);
                }
                bar.set_length(steps);
                say(&bar, format!(
                    "{train} training videos, {val} validation videos, {steps} steps (stage 1 took {stage1_s:.0} s)"
                ));
            }
            Event::Step { step, loss } => {
                bar.set_position(step);
                bar.set_message(format!("{loss:.4}"));
            }
            Event::Epoch(m) => say(
                &bar,
                format!(
                "epoch {}: loss {:.4}, val R@20 {:.2} R@50 {:.2} R@100 {:.2} mR@20 {:.2}, {:.1} s",
                m.epoch, m.loss, m.val.r20, m.val.r50, m.val.r100, m.val.mr20, m.seconds
            ),
            ),
        },
    )?;
    bar.finish_and_clear();
    println!(
        "trained into {} in {:.0} s (+{stage1_s:.0} s of stage 1): {}",
        a.out.display(),
        t1.elapsed().as_secs_f64(),
        serde_json::to_string(&last)?
    );
    Ok(ExitCode::SUCCESS)
}

fn check_classes(model: usize, data: usize) -> Result<()> {
    if model != data {
        bail!("model.num_classes is {model} but the dataset's vocabulary has {data} categories");
    }
    Ok(())
}

/// `train seg --modality points`: the DKNet-style point model.
fn train_cloud(a: &SegArgs) -> Result<ExitCode> {
    use psg4d_model::cloud::{CloudConfig, CloudTrainConfig};
    let ds = datasets::open_data(&a.data, None, &a.data_opts)?;
    let (train_ids, val_ids) = psg4d_data::splits::train_and_val(ds.as_ref(), &a.data)?;
    let vocab = ds.vocabulary();
    let classes = vocab.num_categories();
    let things: Vec<bool> = (0..classes)
        .map(|c| vocab.is_thing(vocab.category_name(c).unwrap_or("")))
        .collect();
    let (mcfg, mut tcfg) = psg4d_model::config_file::model_and_train(
        a.config.as_deref(),
        CloudConfig::cpu_small(classes, things),
        CloudTrainConfig::default(),
    )?;
    check_classes(mcfg.num_classes, classes)?;
    if let Some(e) = a.epochs {
        tcfg.optim.epochs = e;
    }
    let bar = crate::progress::steps("train");
    let last = psg4d_model::cloud::train_cloud(
        ds.as_ref(),
        &mcfg,
        &tcfg,
        &train_ids,
        &val_ids,
        &a.out,
        a.resume,
        a.stop_after,
        a.init.as_deref(),
        &super::device(),
        &mut |ev| {
            match ev {
            Event::Loaded { train, val, steps, notes } => {
                for n in notes {
                    say(&bar, n);
                }
                bar.set_length(steps);
                say(&bar, format!("{train} training frames (point clouds), {val} validation videos, {steps} steps"));
            }
            Event::Step { step, loss } => {
                bar.set_position(step);
                bar.set_message(format!("{loss:.3}"));
            }
            Event::Epoch(m) => say(
                &bar,
                format!(
                    "epoch {}: loss {:.3}, val PQ {:.1} (things {:.1}, stuff {:.1}), IDF1 {:.1}, semantic mIoU {:.1}, {:.0} s",
                    m.epoch, m.loss, m.val.val_pq, m.val.val_pq_things, m.val.val_pq_stuff, m.val.val_idf1, m.val.val_miou, m.seconds
                ),
            ),
        }
        },
    )?;
    bar.finish_and_clear();
    println!(
        "trained into {}: {}",
        a.out.display(),
        serde_json::to_string(&last)?
    );
    Ok(ExitCode::SUCCESS)
}
