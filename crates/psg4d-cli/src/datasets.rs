//! Opening datasets the way every command does: strict or `--lenient`,
//! with splits from `--split-file`, the annotation, the dataset's official
//! lists or the 70/15/15 rule — and saying which, and what was skipped.

use anyhow::Result;
use psg4d_data::splits::{resolve, SplitSource, WithSplits};
use psg4d_data::{open_dataset_with, Dataset, Layout, ReadOptions};
use std::path::{Path, PathBuf};

/// Dataset options shared by `convert` and training.
#[derive(clap::Args, Clone, Default)]
pub struct DataOpts {
    /// Skip missing frames, relations whose predicate is outside the
    /// vocabulary and spans past the video's end, and report each (count
    /// by kind, first examples with file and field); strict by default.
    #[arg(long)]
    pub lenient: bool,
    /// An official split list, one video id per line (e.g.
    /// prepare_4Dseg/datalists/train_all.txt); the file name names the
    /// split (train_all.txt, train_list.txt → train). Repeat per split.
    #[arg(long = "split-file")]
    pub split_file: Vec<PathBuf>,
}

/// Opens `path` with `opts`; prints where the splits came from unless the
/// annotation file gave them.
pub fn open_data(path: &Path, layout: Option<Layout>, opts: &DataOpts) -> Result<Box<dyn Dataset>> {
    let ds = open_dataset_with(
        path,
        layout,
        ReadOptions {
            lenient: opts.lenient,
        },
    )?;
    let (splits, source, how) = resolve(ds.as_ref(), &opts.split_file)?;
    if source != SplitSource::Annotation {
        println!("note: {how}");
    }
    Ok(Box::new(WithSplits::new(ds, splits)))
}

/// Prints what `--lenient` skipped (nothing when reading strictly).
pub fn print_skipped(ds: &dyn Dataset) {
    for line in psg4d_data::lenient::summary(&ds.skipped()) {
        println!("{line}");
    }
}
