//! `psg4d convert` and `psg4d example-data`.

use crate::args::{ConvertArgs, ExampleDataArgs, FromLayout};
use crate::datasets;
use crate::progress::Bar;
use anyhow::{bail, Result};
use psg4d_data::{convert_to_native, Layout};
use std::path::Path;
use std::process::ExitCode;

pub fn run(a: ConvertArgs) -> Result<ExitCode> {
    if let FromLayout::Rosbag = a.from {
        return convert_bag(&a.src, &a.out, &a.bag);
    }
    convert(a.from, &a.src, &a.out, &a.data)
}

/// A recording into a native video folder, resumable.
fn convert_bag(src: &Path, out: &Path, bag: &crate::args::BagArgs) -> Result<ExitCode> {
    if !psg4d_data::ros::is_bag(src) {
        bail!(
            "{}: --from rosbag expects a .mcap, .db3 or .bag file, or a rosbag2 folder with metadata.yaml",
            src.display()
        );
    }
    let v = super::open_bag_video(src, bag)?;
    let bar = Bar::new(psg4d_data::Video::num_frames(&v) as u64, "convert");
    let r = psg4d_data::ros::convert::convert_bag(&v, out, &bar)?;
    bar.0.finish_and_clear();
    if r.finished_before {
        println!(
            "{} already holds this recording's {} frames",
            out.display(),
            r.skipped
        );
    } else {
        println!(
            "wrote {} frames ({} already there) of {} into {}; topics and stamps in {}",
            r.written,
            r.skipped,
            src.display(),
            out.display(),
            out.join("recording.json").display()
        );
    }
    if r.depth_out_of_range > 0 {
        println!(
            "note: {} depth pixels beyond 65.535 m written as missing (16-bit millimetres)",
            r.depth_out_of_range
        );
    }
    Ok(ExitCode::SUCCESS)
}

pub fn example(a: ExampleDataArgs) -> Result<ExitCode> {
    example_data(a.layout, &a.out, a.official)
}

fn convert(
    from: FromLayout,
    src: &Path,
    out: &Path,
    opts: &datasets::DataOpts,
) -> Result<ExitCode> {
    let layout = match from {
        FromLayout::Gta => Layout::Gta,
        FromLayout::Hoi => Layout::Hoi,
        FromLayout::Rosbag => bail!("--from rosbag: a recording is one video"),
    };
    if let Some(found) = psg4d_data::detect_layout(src) {
        if found != layout {
            bail!(
                "{}: --from says {layout} but the folder holds a {found} dataset",
                src.display()
            );
        }
    }
    let ds = datasets::open_data(src, Some(layout), opts)?;
    let total = psg4d_data::convert::total_frames(ds.as_ref(), &ds.video_ids())?;
    let bar = Bar::new(total, "convert");
    let report = convert_to_native(ds.as_ref(), out, &bar)?;
    bar.0.finish_and_clear();
    println!(
        "converted {} video(s), skipped {} already finished, into {}",
        report.converted.len(),
        report.skipped.len(),
        out.display()
    );
    if report.depth_out_of_range > 0 {
        println!(
            "note: {} depth pixels beyond 65.535 m written as missing (16-bit millimetres)",
            report.depth_out_of_range
        );
    }
    super::print_notes(&report.notes);
    datasets::print_skipped(ds.as_ref());
    Ok(ExitCode::SUCCESS)
}

fn example_data(layout: FromLayout, out: &Path, official: bool) -> Result<ExitCode> {
    match (layout, official) {
        (FromLayout::Gta, false) => psg4d_data::fixtures::write_gta(out)?,
        (FromLayout::Gta, true) => bail!("--official: only PSG4D-HOI has two trees"),
        (FromLayout::Hoi, false) => psg4d_data::fixtures::write_hoi(out)?,
        (FromLayout::Hoi, true) => psg4d_data::fixtures::write_hoi_official(out)?,
        (FromLayout::Rosbag, _) => {
            bail!("--layout rosbag: example data is written in the published layouts only")
        }
    }
    println!("wrote an example dataset to {}", out.display());
    Ok(ExitCode::SUCCESS)
}
