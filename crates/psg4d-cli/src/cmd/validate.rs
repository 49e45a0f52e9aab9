//! `psg4d validate`: every problem of a dataset or a scene-graph file.

use crate::args::ValidateArgs;
use crate::progress::Bar;
use anyhow::{Context, Result};
use psg4d_core::schema::{parse_scene_graph, validate};
use psg4d_data::stats::validate_dataset;
use std::path::Path;
use std::process::ExitCode;

pub fn run(a: ValidateArgs) -> Result<ExitCode> {
    validate_cmd(&a.path, a.lenient)
}

fn validate_cmd(path: &Path, lenient: bool) -> Result<ExitCode> {
    let problems: Vec<String> = if super::is_graph_file(path) {
        let bytes = psg4d_core::io::read_limited(path, psg4d_core::io::max_json_bytes())
            .with_context(|| format!("{}", path.display()))?;
        match parse_scene_graph(&bytes, path) {
            Ok(g) => validate(&g)
                .iter()
                .map(|p| format!("{}: {p}", path.display()))
                .collect(),
            Err(e) => vec![e.to_string()],
        }
    } else {
        match psg4d_data::open_dataset_with(path, None, psg4d_data::ReadOptions { lenient }) {
            Err(e) => vec![e.to_string()],
            Ok(ds) => {
                let total =
                    psg4d_data::convert::total_frames(ds.as_ref(), &ds.video_ids()).unwrap_or(0);
                let bar = Bar::new(total, "validate");
                let p = validate_dataset(ds.as_ref(), &bar);
                bar.0.finish_and_clear();
                super::print_notes(&ds.notes());
                crate::datasets::print_skipped(ds.as_ref());
                p
            }
        }
    };
    if problems.is_empty() {
        println!("{}: valid", path.display());
        Ok(ExitCode::SUCCESS)
    } else {
        println!("{}: {} problem(s)", path.display(), problems.len());
        for p in &problems {
            println!("- {p}");
        }
        Ok(ExitCode::from(1))
    }
}
