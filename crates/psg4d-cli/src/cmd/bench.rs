//! `psg4d bench table`: the paper's Table 2 (`psg4d_model::bench`), with
//! progress bars.

use crate::args::{ReadArgs, SuiteArgs, TableArgs};
use crate::progress::say;
use anyhow::{Context, Result};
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

pub fn suite(a: SuiteArgs) -> Result<ExitCode> {
    use psg4d_model::bench::suite::SuiteEvent;
    let device = super::device();
    let mut bar: Option<ProgressBar> = None;
    let mut set_name = String::new();
    let s = psg4d_model::bench::suite::suite(&a.model, &a.benchmark, &device, &mut |ev| match ev {
        SuiteEvent::Set { name, videos } => {
            if let Some(b) = bar.take() {
                b.finish_and_clear();
            }
            set_name = name.to_string();
            bar = Some(crate::progress::videos(videos as u64, "suite"));
        }
        SuiteEvent::Video(id) => {
            if let Some(b) = &bar {
                b.inc(1);
                b.set_message(format!("{set_name}/{id}"));
            }
        }
        SuiteEvent::Frame => {}
    });
    if let Some(b) = bar.take() {
        b.finish_and_clear();
    }
    let s = s?;
    let out = match &a.out {
        Some(o) => o.clone(),
        None => a.benchmark.join("scores").join(
            a.model
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "model".into()),
        ),
    };
    std::fs::create_dir_all(&out).with_context(|| format!("{}", out.display()))?;
    let md = out.join("suite.md");
    let js = out.join("suite.json");
    psg4d_core::io::write_atomic(&md, s.markdown.as_bytes())
        .with_context(|| format!("{}", md.display()))?;
    let mut bytes = serde_json::to_vec_pretty(&s.json)?;
    bytes.push(b'\n');
    psg4d_core::io::write_atomic(&js, &bytes).with_context(|| format!("{}", js.display()))?;
    println!("{}", s.markdown);
    println!("written to {} and {}", md.display(), js.display());
    Ok(ExitCode::SUCCESS)
}

/// The bytes of every file of a recording (a bag folder's files too),
/// read as `cat` would, in 1 MiB blocks.
fn read_bytes(path: &std::path::Path) -> Result<u64> {
    use std::io::Read;
    let files: Vec<std::path::PathBuf> = if path.is_dir() {
        let mut v: Vec<_> = std::fs::read_dir(path)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file())
            .collect();
        v.sort();
        v
    } else {
        vec![path.to_path_buf()]
    };
    let mut buf = vec![0u8; 1 << 20];
    let mut n = 0u64;
    for f in files {
        let mut r = std::fs::File::open(&f).with_context(|| format!("{}", f.display()))?;
        loop {
            let k = r.read(&mut buf)?;
            if k == 0 {
                break;
            }
            n += k as u64;
        }
    }
    Ok(n)
}

pub fn read(a: ReadArgs) -> Result<ExitCode> {
    use psg4d_data::Video;
    use std::time::Instant;
    if a.repeat == 0 {
        anyhow::bail!("--repeat: expected at least 1");
    }
    let opts = a.opts.options()?;
    let (mut cat_s, mut open_s, mut read_s) = (f64::MAX, f64::MAX, f64::MAX);
    let (mut bytes, mut pairs, mut size) = (0u64, 0u32, (0, 0));
    for _ in 0..a.repeat {
        let t = Instant::now();
        bytes = read_bytes(&a.bag)?;
        cat_s = cat_s.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let v = psg4d_data::ros::video::BagVideo::open(&a.bag, &opts)?;
        open_s = open_s.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        pairs = v.num_frames();
        size = v.size();
        for f in 0..pairs {
            std::hint::black_box(v.rgb(f)?);
            std::hint::black_box(v.depth(f)?);
        }
        read_s = read_s.min(t.elapsed().as_secs_f64());
    }
    let total = open_s + read_s;
    println!(
        "{}: {} frame pairs of {}x{}, {:.1} MB (best of {})",
        a.bag.display(),
        pairs,
        size.1,
        size.0,
        bytes as f64 / 1e6,
        a.repeat
    );
    println!(
        "  bytes only (cat):          {:8.3} s  {:8.1} MB/s",
        cat_s,
        bytes as f64 / 1e6 / cat_s
    );
    println!("  open (index, stamps):      {:8.3} s", open_s);
    println!(
        "  decode every pair:         {:8.3} s  {:8.1} pairs/s",
        read_s,
        pairs as f64 / read_s
    );
    println!(
        "  open + decode:             {:8.3} s  {:8.1} pairs/s  ({:.2}x the time of reading the bytes)",
        total,
        pairs as f64 / total,
        total / cat_s
    );
    Ok(ExitCode::SUCCESS)
}
