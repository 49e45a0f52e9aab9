//! `psg4d doctor` and `psg4d prepare hoi`.

use crate::args::{DoctorArgs, PrepareHoiArgs};
use crate::progress::{say, Bar};
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub fn run(a: DoctorArgs) -> Result<ExitCode> {
    if psg4d_data::ros::is_bag(&a.path) {
        return bag_doctor(&a.path, &a.bag);
    }
    doctor(&a.path)
}

/// What a recording lacks for psg4d, each with the exact remedy; exit 1
/// when something is missing.
fn bag_doctor(path: &Path, args: &crate::args::BagArgs) -> Result<ExitCode> {
    use psg4d_data::ros::{images, open_bag, video};
    println!("psg4d doctor: {}", path.display());
    let mut missing = 0usize;
    let ok = |what: &str| println!("  ok       {what}");
    let bag = match open_bag(path) {
        Ok(b) => b,
        Err(e) => {
            println!("  missing  a readable recording: {e}");
            return Ok(ExitCode::from(1));
        }
    };
    ok(&format!(
        "{} with {} topics and {} messages",
        bag.format(),
        bag.connections().len(),
        bag.messages().len()
    ));
    for n in bag.notes() {
        println!("  note     {n}");
    }
    let streams = video::image_streams(bag.as_ref())?;
    for s in streams
        .iter()
        .filter(|s| s.kind == images::Kind::Unsupported)
    {
        println!(
            "  note     {} ({}) has encoding {:?}, which psg4d does not read; colour: {} or CompressedImage jpeg/png; depth: {} or compressedDepth",
            s.topic,
            s.msgtype,
            s.encoding,
            images::COLOUR_ENCODINGS.join(", "),
            images::DEPTH_ENCODINGS.join(", ")
        );
    }
    let opts = args.options()?;
    let choice = match video::choose(bag.as_ref(), &streams, &opts) {
        Ok(c) => c,
        Err(e) => {
            println!("  missing  a colour and a depth stream psg4d can read: {e}");
            println!("           remedy: record both, e.g. ros2 bag record /camera/color/image_raw /camera/aligned_depth_to_color/image_raw /camera/color/camera_info; or name them with --rgb-topic and --depth-topic");
            return Ok(ExitCode::from(1));
        }
    };
    for w in &choice.why {
        ok(w);
    }
    if choice.info.is_none() && opts.intrinsics.is_none() {
        missing += 1;
        println!("  missing  sensor_msgs/CameraInfo for the colour camera");
        println!(
            "           remedy: record its camera_info topic, or give --intrinsics fx,fy,cx,cy"
        );
    }
    match video::BagVideo::from_bag(bag, &opts) {
        Ok(v) => {
            let (h, w) = psg4d_data::Video::size(&v);
            ok(&format!(
                "{} frame pairs of {w}x{h} at {} fps (colour and depth within {} ms)",
                v.pairing.pairs,
                psg4d_data::Video::fps(&v).map_or("?".into(), |f| format!("{f}")),
                args.sync_tolerance
            ));
            for n in v.notes.iter().skip(v.bag().notes().len()) {
                println!("  note     {n}");
            }
        }
        Err(e) if missing == 0 => {
            missing += 1;
            println!("  missing  frames psg4d can use: {e}");
        }
        Err(_) => {}
    }
    Ok(if missing == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

pub fn prepare(a: PrepareHoiArgs) -> Result<ExitCode> {
    prepare_hoi(&a.path, a.dry_run)
}

fn doctor(path: &Path) -> Result<ExitCode> {
    if !path.is_dir() {
        bail!("{}: not a folder", path.display());
    }
    let d = psg4d_data::doctor::diagnose(path);
    println!("psg4d doctor: {}", path.display());
    for line in d.lines() {
        println!("{line}");
    }
    Ok(if d.missing() == 0 && !d.checks.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// `program` on the PATH, if there.
fn on_path(program: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(program))
        .find(|p| p.is_file())
}

fn prepare_hoi(root: &Path, dry_run: bool) -> Result<ExitCode> {
    use psg4d_data::doctor::{hoi_decodes, shell_line};
    let (steps, lacking) = hoi_decodes(root)?;
    for l in &lacking {
        println!("warning: {l}");
    }
    if steps.is_empty() {
        println!("nothing to decode: every annotated video has its frames or nothing to decode them from");
        return Ok(if lacking.is_empty() {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(1)
        });
    }
    let ffmpeg = on_path("ffmpeg");
    let Some(ffmpeg) = ffmpeg.filter(|_| !dry_run) else {
        if !dry_run {
            println!(
                "ffmpeg is not on the PATH; run these {} command(s):",
                steps.len()
            );
        }
        for s in &steps {
            println!(
                "mkdir -p {} && {}",
                s.dir.display(),
                shell_line("ffmpeg", &s.args)
            );
        }
        return Ok(ExitCode::from(1));
    };
    let bar = Bar::new(steps.len() as u64, "decode");
    for s in &steps {
        std::fs::create_dir_all(&s.dir).with_context(|| format!("{}", s.dir.display()))?;
        let out = std::process::Command::new(&ffmpeg)
            .args(["-loglevel", "error", "-y"])
            .args(&s.args)
            .output()
            .with_context(|| format!("running {}", ffmpeg.display()))?;
        if !out.status.success() {
            bail!(
                "{}: ffmpeg failed ({}): {}",
                s.video.display(),
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        let frames = psg4d_data::doctor::count_frames(&s.dir, &["jpg", "png"]);
        if frames == 0 {
            bail!(
                "{}: ffmpeg wrote no frames into {}",
                s.video.display(),
                s.dir.display()
            );
        }
        say(
            &bar.0,
            format!(
                "decoded {} into {} frames in {}",
                s.video.display(),
                frames,
                s.dir.display()
            ),
        );
        bar.0.inc(1);
    }
    bar.0.finish_and_clear();
    println!(
        "decoded {} video(s); check with psg4d doctor {}",
        steps.len(),
        root.display()
    );
    Ok(if lacking.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
