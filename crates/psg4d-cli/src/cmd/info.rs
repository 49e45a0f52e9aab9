//! `psg4d info`: a dataset, a scene-graph file or a model folder in brief.

use crate::args::InfoArgs;
use anyhow::{Context, Result};
use psg4d_core::schema::parse_scene_graph;
use psg4d_data::open_dataset;
use psg4d_data::stats::{dataset_stats, Stats};
use std::path::Path;
use std::process::ExitCode;

pub fn run(a: InfoArgs) -> Result<ExitCode> {
    if psg4d_data::ros::is_bag(&a.path) {
        return bag_info(&a.path, &a.bag);
    }
    info(&a.path)
}

/// A recording: its format, duration, every topic (type, encoding, count,
/// rate), what the scan noticed, and which topics psg4d would read.
fn bag_info(path: &Path, args: &crate::args::BagArgs) -> Result<ExitCode> {
    use psg4d_data::ros::{open_bag, video};
    let bag = open_bag(path)?;
    let topics = video::topics(bag.as_ref());
    let with = topics.iter().filter(|t| t.count > 0);
    let first = with.clone().map(|t| t.first_ns).min().unwrap_or(0);
    let last = with.map(|t| t.last_ns).max().unwrap_or(0);
    let secs = last.saturating_sub(first) as f64 / 1e9;
    println!(
        "recording {} ({}): {} topics, {} messages, {secs:.3} s",
        path.display(),
        bag.format(),
        topics.len(),
        bag.messages().len()
    );
    let streams = video::image_streams(bag.as_ref())?;
    println!(
        "  {:<48} {:<34} {:>8} {:>9}  encoding",
        "topic", "type", "messages", "rate Hz"
    );
    for t in &topics {
        let span = t.last_ns.saturating_sub(t.first_ns) as f64 / 1e9;
        let rate = if t.count > 1 && span > 0.0 {
            format!("{:.2}", (t.count - 1) as f64 / span)
        } else {
            "-".into()
        };
        let enc = streams
            .iter()
            .find(|s| s.topic == t.topic)
            .map(|s| match s.size {
                Some((w, h)) => format!("{} {w}x{h}", s.encoding),
                None => s.encoding.clone(),
            })
            .unwrap_or_default();
        println!(
            "  {:<48} {:<34} {:>8} {:>9}  {}",
            t.topic, t.msgtype, t.count, rate, enc
        );
    }
    for n in bag.notes() {
        println!("note: {n}");
    }
    match video::choose(bag.as_ref(), &streams, &args.options()?) {
        Ok(c) => {
            println!("psg4d would read:");
            for w in &c.why {
                println!("  {w}");
            }
            if c.info.is_none() {
                println!("  camera info: none (give --intrinsics fx,fy,cx,cy)");
            }
        }
        Err(e) => println!("psg4d cannot choose its topics: {e}"),
    }
    Ok(ExitCode::SUCCESS)
}

fn info(path: &Path) -> Result<ExitCode> {
    if super::is_graph_file(path) {
        let bytes = psg4d_core::io::read_limited(path, psg4d_core::io::max_json_bytes())
            .with_context(|| format!("{}", path.display()))?;
        let g = parse_scene_graph(&bytes, path)?;
        let mut stats = Stats::default();
        stats.add(&g);
        println!(
            "scene graph {} (video {}, {}, {} fps)",
            path.display(),
            g.video_id,
            match g.modality {
                psg4d_core::Modality::Rgbd => "rgbd",
                psg4d_core::Modality::Points => "points",
            },
            g.fps.map_or("?".to_string(), |f| f.to_string())
        );
        print!("{}", stats.report(&g.vocabulary));
        return Ok(ExitCode::SUCCESS);
    }
    if path.join("config.json").is_file() && path.join("model.safetensors").is_file() {
        return model_info(path);
    }
    let ds = open_dataset(path, None)?;
    let stats = dataset_stats(ds.as_ref())?;
    println!("dataset {} ({} layout)", path.display(), ds.layout());
    let splits: Vec<String> = ds
        .splits()
        .iter()
        .map(|(k, v)| format!("{k} {}", v.len()))
        .collect();
    if !splits.is_empty() {
        println!("splits: {}", splits.join(", "));
    }
    let v = ds.vocabulary();
    println!(
        "vocabulary: {} thing, {} stuff, {} predicates",
        v.thing().len(),
        v.stuff().len(),
        v.predicates().len()
    );
    print!("{}", stats.report(v));
    super::print_notes(&ds.notes());
    Ok(ExitCode::SUCCESS)
}

/// `psg4d info MODEL_DIR`: what the folder holds, then its model card.
fn model_info(dir: &Path) -> Result<ExitCode> {
    use psg4d_model::engine::{RunFolder, RunKind};
    let run = RunFolder::open(dir)?;
    let weights = |d: &Path| psg4d_model::engine::check_safetensors(&d.join("model.safetensors"));
    let epochs = |d: &Path| {
        std::fs::read_to_string(d.join("metrics.jsonl"))
            .map(|t| t.lines().count())
            .unwrap_or(0)
    };
    let describe = |d: &Path, what: &str| -> Result<()> {
        let w = weights(d)?;
        println!(
            "{what} {}: {} tensors, {} parameters, {} epochs in metrics.jsonl",
            d.display(),
            w.tensors,
            w.values,
            epochs(d)
        );
        Ok(())
    };
    match run.kind {
        RunKind::Rel => {
            describe(dir, "relation model")?;
            if dir.join("seg/config.json").is_file() {
                describe(&dir.join("seg"), "stage-1 model")?;
            }
        }
        RunKind::Seg => describe(dir, "stage-1 model")?,
        RunKind::Cloud => describe(dir, "point-cloud stage-1 model")?,
    }
    let card = dir.join("README.md");
    match std::fs::read_to_string(&card) {
        Ok(text) => print!("\n{text}"),
        Err(_) => println!("no model card ({} is missing)", card.display()),
    }
    Ok(ExitCode::SUCCESS)
}
