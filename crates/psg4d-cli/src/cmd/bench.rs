//! `psg4d bench table`: the paper's Table 2 (`psg4d_model::bench`), with
//! progress bars.

use crate::args::TableArgs;
use crate::progress::say;
use anyhow::Result;
use indicatif::ProgressBar;
use psg4d_data::open_dataset;
use psg4d_model::bench::{TableEvent, TableOptions};
use psg4d_model::engine::Event;
use std::process::ExitCode;

pub fn table(a: TableArgs) -> Result<ExitCode> {
    use psg4d_model::engine::{RunFolder, RunKind};
    let kind = RunFolder::open(&a.seg)?.kind;
    let cloud = a.modality.is_cloud();
    let want = if cloud { RunKind::Cloud } else { RunKind::Seg };
    if kind != want {
        anyhow::bail!(
            "--seg {}: a {} model, but --modality {} needs a {} model",
            a.seg.display(),
            kind.format(),
            if cloud { "cloud" } else { "rgbd" },
            want.format()
        );
    }
    let ds = open_dataset(&a.data, None)?;
    let test_ds = match &a.test_data {
        Some(p) => Some(open_dataset(p, None)?),
        None => None,
    };
    let device = super::device();
    let opts = TableOptions {
        device: &device,
        data: &a.data,
        seg: &a.seg,
        seg_no_depth: a.seg_no_depth.as_deref(),
        config: a.config.as_deref(),
        epochs: a.epochs,
        rows: &a.rows,
        out: &a.out,
        test: a.test_data.as_deref().zip(test_ds.as_deref()),
    };
    let mut bar: Option<ProgressBar> = None;
    let t = psg4d_model::bench::table(ds.as_ref(), &opts, &mut |ev| match ev {
        TableEvent::Line(l) => match &bar {
            Some(b) => say(b, l),
            None => println!("{l}"),
        },
        TableEvent::Samples { what, total } => {
            if let Some(b) = bar.replace(crate::progress::videos(total as u64, what)) {
                b.finish_and_clear();
            }
        }
        TableEvent::Sample(id) => {
            if let Some(b) = &bar {
                b.set_message(id.to_string());
                b.inc(1);
            }
        }
        TableEvent::SamplesDone => {
            if let Some(b) = bar.take() {
                b.finish_and_clear();
            }
        }
        TableEvent::Train(e) => {
            let b = bar.get_or_insert_with(|| crate::progress::steps("train rel"));
            match e {
                Event::Loaded { steps, .. } => b.set_length(steps),
                Event::Step { step, loss } => {
                    b.set_position(step);
                    b.set_message(format!("{loss:.4}"));
                }
                Event::Epoch(_) => {}
            }
        }
    })?;
    if let Some(b) = bar.take() {
        b.finish_and_clear();
    }
    println!(
        "\n{} on {} test videos (paper protocol, percent):\n\n{}",
        a.test_data.as_ref().unwrap_or(&a.data).display(),
        t.test_videos,
        t.markdown
    );
    println!(
        "written to {} and {}",
        t.files[0].display(),
        t.files[1].display()
    );
    Ok(ExitCode::SUCCESS)
}
