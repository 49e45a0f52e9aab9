//! `psg4d eval` and `psg4d eval merge`.

use crate::args::{EvalArgs, ProtocolArg};
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

fn parse_shard(s: &str) -> Result<(usize, usize)> {
    let (i, n) = s
        .split_once('/')
        .with_context(|| format!("--shard {s:?}: expected i/n, e.g. 0/4"))?;
    let (i, n): (usize, usize) = (
        i.parse()
            .with_context(|| format!("--shard {s:?}: i is not a number"))?,
        n.parse()
            .with_context(|| format!("--shard {s:?}: n is not a number"))?,
    );
    if n == 0 || i >= n {
        bail!("--shard {s:?}: expected 0 <= i < n");
    }
    Ok((i, n))
}

fn finish_report(report: &psg4d_eval::Report, json: Option<&Path>) -> Result<ExitCode> {
    print!("{}", report.table());
    if let Some(path) = json {
        let mut bytes = serde_json::to_vec_pretty(&report.to_json())?;
        bytes.push(b'\n');
        psg4d_core::io::write_atomic(path, &bytes)
            .with_context(|| format!("{}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// A dataset or folder of scene graphs, for the evaluation engine.
struct Store(psg4d_data::graphs::GraphSource);

impl psg4d_eval::GraphStore for Store {
    fn ids(&self) -> Vec<String> {
        self.0.ids()
    }
    fn contains(&self, id: &str) -> bool {
        self.0.contains(id)
    }
    fn load(&self, id: &str) -> std::result::Result<psg4d_core::SceneGraph4D, String> {
        self.0.load(id).map_err(|e| e.to_string())
    }
}

pub fn run(args: EvalArgs) -> Result<ExitCode> {
    use psg4d_data::graphs::GraphSource;
    let (Some(gt_path), Some(pred_path)) = (args.gt.as_deref(), args.pred.as_deref()) else {
        bail!("eval needs --gt and --pred (or the merge subcommand)");
    };
    let protocol = match args.protocol {
        ProtocolArg::Psg4d => psg4d_eval::Protocol::Psg4d,
        ProtocolArg::Pvsg => psg4d_eval::Protocol::Pvsg,
        ProtocolArg::Vidvrd => psg4d_eval::Protocol::Vidvrd,
    };
    let shard = args.shard.as_deref().map(parse_shard).transpose()?;
    if shard.is_some() && args.partial.is_none() {
        bail!("--shard needs --partial FILE for the partial counts");
    }
    let gt = Store(GraphSource::open_with(
        gt_path,
        psg4d_data::ReadOptions {
            lenient: args.lenient,
        },
    )?);
    let pred = Store(GraphSource::open(pred_path)?);
    let n = psg4d_eval::shard_ids(&psg4d_eval::GraphStore::ids(&gt), shard).len();
    let bar = crate::progress::eval(n as u64);
    let opts = psg4d_eval::RunOptions {
        protocol,
        k: args.k.clone().unwrap_or_else(|| protocol.default_k()),
        shard,
    };
    let mut partial = psg4d_eval::run(&gt, &pred, &opts, &|| bar.inc(1))?;
    bar.finish_and_clear();
    if let GraphSource::Dataset(d) = &gt.0 {
        crate::datasets::print_skipped(d.as_ref());
    }
    partial
        .inputs
        .insert("ground_truth".into(), gt_path.display().to_string().into());
    partial
        .inputs
        .insert("predictions".into(), pred_path.display().to_string().into());
    if let (Some((i, n)), Some(path)) = (shard, args.partial.as_deref()) {
        let mut bytes = serde_json::to_vec(&partial)?;
        bytes.push(b'\n');
        psg4d_core::io::write_atomic(path, &bytes)
            .with_context(|| format!("{}", path.display()))?;
        println!(
            "shard {i}/{n}: {} videos, {} ground-truth relations; partial counts in {}",
            partial.videos.len(),
            partial.records.len(),
            path.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    finish_report(&partial.report(), args.json.as_deref())
}

pub fn merge(parts: &[PathBuf], json: Option<&Path>) -> Result<ExitCode> {
    let mut list = Vec::new();
    for p in parts {
        let bytes = psg4d_core::io::read_limited(p, psg4d_core::io::max_json_bytes())
            .with_context(|| format!("{}", p.display()))?;
        let part: psg4d_eval::Partial = serde_json::from_slice(&bytes).with_context(|| {
            format!(
                "{}: not a partial result of psg4d eval --shard",
                p.display()
            )
        })?;
        if part.format != psg4d_eval::recall::PARTIAL_FORMAT {
            bail!(
                "{}: format: expected {:?}, found {:?}",
                p.display(),
                psg4d_eval::recall::PARTIAL_FORMAT,
                part.format
            );
        }
        list.push(part);
    }
    let merged = psg4d_eval::Partial::merge(list)?;
    finish_report(&merged.report(), json)
}
