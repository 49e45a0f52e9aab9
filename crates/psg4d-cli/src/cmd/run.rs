//! `psg4d run`: the service robot live. Frames are read as they arrive in
//! a source folder, from a recording, or from ROS 2 topics; stage 1 and
//! the tracker run frame by frame, the relation model runs over each window
//! as it closes, and the bridge turns each window's graph into an update,
//! advice and one validated action. Results go to `/psg4d/*` topics (live)
//! and to an MCAP file (`--record`).

use crate::args::{parse_seconds, RunArgs};
use crate::outputs::Results;
use anyhow::{bail, Result};
use psg4d_agent::Bridge;
use psg4d_data::ros::results::McapOut;
use psg4d_data::stream::{StreamEnd, StreamVideo};
use psg4d_data::Video;
use std::process::ExitCode;
use std::time::Duration;

/// The live loop on `video` with the run's settings: the frame rate from
/// `--fps` or the source (`missing` says what to do without either), the
/// bridge, and the per-frame and per-window lines on stderr.
fn play(
    a: &RunArgs,
    p: &psg4d_model::pipeline::Pipeline,
    window_s: f64,
    video: &dyn Video,
    missing: &dyn Fn() -> String,
    wait: &mut dyn FnMut(u32) -> Option<StreamEnd>,
    observer: &mut dyn crate::drive::Observer,
) -> Result<crate::drive::Summary> {
    let fps = match a.fps.or(video.fps()) {
        Some(f) if f.is_finite() && f > 0.0 => f,
        Some(f) => bail!("--fps: expected a positive frame rate, got {f}"),
        None => bail!("{}", missing()),
    };
    let settings = crate::drive::Settings {
        fps,
        window_frames: ((window_s * fps).round() as u32).max(1),
        graphs: a.graphs.as_deref(),
    };
    crate::drive::drive(
        p,
        video,
        wait,
        &settings,
        Bridge::new(&a.opts.bridge(&a.llm_model, window_s))?,
        &mut |f| eprintln!("frame {}: {:.1} ms, {} tube frames held", f.t, f.ms, f.held),
        &mut |t| eprintln!("{t}"),
        observer,
    )
}

/// The `--record` file, if asked for.
fn recorder(a: &RunArgs) -> Result<Option<McapOut>> {
    a.record
        .as_deref()
        .map(|p| McapOut::create(p).map_err(anyhow::Error::from))
        .transpose()
}

/// Says where `--record` went.
fn recorded(a: &RunArgs, n: Option<u64>) {
    if let (Some(p), Some(n)) = (&a.record, n) {
        eprintln!("recorded {n} messages to {}", p.display());
    }
}

pub fn run(a: RunArgs) -> Result<ExitCode> {
    let window_s = parse_seconds(&a.window, "--window")?;
    let idle = Duration::from_secs_f64(parse_seconds(&a.idle, "--idle")?);
    let p = psg4d_model::pipeline::Pipeline::load(&a.model, &super::device())?;
    if a.source.as_os_str() == "ros2" && !a.source.exists() {
        return live(&a, &p, window_s, idle);
    }
    if a.domain.is_some() {
        bail!("--domain: only with --source ros2");
    }
    if psg4d_data::ros::is_bag(&a.source) {
        return replay(&a, &p, window_s);
    }
    if a.realtime {
        bail!(
            "--realtime: only for a recording (a folder source arrives at the camera's own pace)"
        );
    }
    let video = StreamVideo::open(&a.source, idle)?;
    let missing = || {
        format!(
            "{}: fps: camera.json has no frame rate; give --fps",
            a.source.join("camera.json").display()
        )
    };
    let mut obs = Results::new(None, recorder(&a)?, p.vocab.clone());
    let sum = play(
        &a,
        &p,
        window_s,
        &video,
        &missing,
        &mut |t| video.wait(t, idle, Duration::from_millis(10)),
        &mut obs,
    )?;
    recorded(&a, obs.finish()?);
    eprintln!(
        "stream ended ({}) after {} frames; per-frame latency mean {:.1} ms, max {:.1} ms",
        match sum.end {
            StreamEnd::Marker => "END marker",
            StreamEnd::Timeout => "no frame within --idle",
            StreamEnd::Recording => "end of the recording",
        },
        sum.frames,
        sum.mean_ms,
        sum.max_ms
    );
    eprintln!("{}", sum.bridge);
    Ok(ExitCode::SUCCESS)
}

/// Plays a recording through the live loop: as fast as possible, or with
/// `--realtime` each frame released at its header stamp's offset from the
/// first.
fn replay(a: &RunArgs, p: &psg4d_model::pipeline::Pipeline, window_s: f64) -> Result<ExitCode> {
    let video = super::open_bag_video(&a.source, &a.bag)?;
    let missing = || {
        format!(
            "{}: one frame only, no frame rate from its stamps; give --fps",
            a.source.display()
        )
    };
    let n = video.num_frames();
    let t0 = video.stamp_ns(0).unwrap_or(0);
    let start = std::time::Instant::now();
    let realtime = a.realtime;
    let mut obs = Results::new(None, recorder(a)?, p.vocab.clone());
    obs.world_frame = a.bag.world_frame.clone();
    let mut wait = |t: u32| {
        if t >= n {
            return Some(StreamEnd::Recording);
        }
        if realtime {
            let due = Duration::from_nanos(
                video.stamp_ns(t).unwrap_or(t0).saturating_sub(t0).max(0) as u64,
            );
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        None
    };
    let sum = play(a, p, window_s, &video, &missing, &mut wait, &mut obs)?;
    recorded(a, obs.finish()?);
    eprintln!(
        "recording ended after {} frames ({}); per-frame latency mean {:.1} ms, max {:.1} ms; wall {:.1} s",
        sum.frames,
        if realtime { "at the recorded rate" } else { "as fast as possible" },
        sum.mean_ms,
        sum.max_ms,
        start.elapsed().as_secs_f64()
    );
    eprintln!("{}", sum.bridge);
    Ok(ExitCode::SUCCESS)
}

/// How long a live run waits for its first frame pair at least (DDS
/// discovery alone takes a few seconds).
const FIRST_FRAME: Duration = Duration::from_secs(30);

/// `--source ros2`: the camera's topics over DDS; results published on
/// `/psg4d/*` as each frame and window is done. When the pipeline falls
/// behind, the newest frame wins and the older ones are counted as
/// dropped. The stream ends when no frame arrives within `--idle`.
fn live(
    a: &RunArgs,
    p: &psg4d_model::pipeline::Pipeline,
    window_s: f64,
    idle: Duration,
) -> Result<ExitCode> {
    use psg4d_ros2::live::{LiveOptions, LiveSource, LiveVideo};
    use std::sync::Arc;
    if a.realtime {
        bail!("--realtime: only for a recording (a live source arrives at the camera's own pace)");
    }
    let bag = a.bag.options()?;
    let defaults = LiveOptions::default();
    let opts = LiveOptions {
        rgb_topic: bag.rgb_topic.clone().unwrap_or(defaults.rgb_topic),
        depth_topic: bag.depth_topic.clone().unwrap_or(defaults.depth_topic),
        info_topic: bag.info_topic.clone(),
        sync_tolerance: bag.sync_tolerance,
        intrinsics: bag.intrinsics,
        depth_unit: bag.depth_unit.unwrap_or(0.001),
        fps: a.fps,
        queue: a.queue,
        // clap asks for both or neither.
        frames: a.bag.world_frame.clone().zip(a.bag.camera_frame.clone()),
    };
    let domain = match a.domain {
        Some(d) => d,
        None => psg4d_ros2::Node::domain_from_env()?,
    };
    let node = psg4d_ros2::Node::new(domain)?;
    if let Some(note) = psg4d_ros2::socket_buffer_note() {
        eprintln!("note: ros2: {note}");
    }
    eprintln!(
        "ros2: domain {domain}; colour {} ({}), depth {} ({}), camera info {}; publishing {}",
        opts.rgb_topic,
        psg4d_ros2::live::image_type(&opts.rgb_topic),
        opts.depth_topic,
        psg4d_ros2::live::image_type(&opts.depth_topic),
        opts.info(),
        psg4d_data::ros::results::Out::PUBLISHED
            .iter()
            .map(|o| o.topic())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let mut publishers = psg4d_ros2::publish::Publishers::new(&node)?;
    let mut source = LiveSource::start(&node, opts)?;
    // Discovery takes seconds: the first frame may take longer than --idle.
    let first_wait = idle.max(FIRST_FRAME);
    eprintln!(
        "ros2: waiting up to {:.1} s for the first frame pair, then --idle {:.1} s between frames",
        first_wait.as_secs_f64(),
        idle.as_secs_f64()
    );
    let Some(first) = source.next(first_wait, idle)? else {
        let c = source.counts();
        bail!(
            "--source ros2: no frame pair within {:.1} s: {c}{}",
            first_wait.as_secs_f64(),
            errors_of(&source)
        );
    };
    for n in source.notes() {
        eprintln!("note: ros2: {n}");
    }
    let (w, h) = first.rgb.dimensions();
    let video = LiveVideo::new("ros2", (h, w), source.fps());
    video.set(0, Arc::new(first));
    let latencies = std::cell::RefCell::new(Latencies::new());
    let record = recorder(a)?;
    let vocab = p.vocab.clone();
    let mut obs = Results::new(Some(&mut publishers), record, vocab);
    obs.world_frame = a.bag.world_frame.clone();
    // The observer hears of frame t before frame t + 1 is waited for, so
    // the video's current frame is the one being published.
    obs.frame_id = Box::new(|_, _| {
        video
            .current()
            .map(|f| f.frame_id.clone())
            .filter(|f| !f.is_empty())
            .unwrap_or_else(|| psg4d_data::ros::results::FRAME_ID.to_string())
    });
    obs.on_published = Some(Box::new(|_| {
        if let Some(f) = video.current() {
            latencies
                .borrow_mut()
                .add(f.received.elapsed().as_secs_f64() * 1e3);
        }
    }));
    let mut failure = None;
    let missing = || "--source ros2: no frame rate from the stamps; give --fps".to_string();
    let sum = {
        let mut wait = |t: u32| -> Option<StreamEnd> {
            if t == 0 {
                return None;
            }
            match source.next(idle, idle) {
                Ok(Some(f)) => {
                    video.set(t, Arc::new(f));
                    None
                }
                Ok(None) => Some(StreamEnd::Timeout),
                Err(e) => {
                    failure = Some(e);
                    Some(StreamEnd::Timeout)
                }
            }
        };
        play(a, p, window_s, &video, &missing, &mut wait, &mut obs)?
    };
    let written = obs.finish()?;
    if let Some(e) = failure {
        return Err(e.into());
    }
    let c = source.counts();
    let median = latencies.into_inner().median();
    eprintln!(
        "ros2: stream ended (no frame within --idle) after {} frames; per-frame latency mean {:.1} ms, max {:.1} ms; receipt to publish median {:.1} ms",
        sum.frames, sum.mean_ms, sum.max_ms, median
    );
    eprintln!("ros2: {c}{}", errors_of(&source));
    recorded(a, written);
    eprintln!("{}", sum.bridge);
    Ok(ExitCode::SUCCESS)
}

/// Receipt-to-publish latencies in 0.1 ms bins up to 2 s (the last bin
/// holds anything slower): a fixed 80 KB however long a live run goes.
struct Latencies {
    bins: Vec<u32>,
    n: u64,
}

impl Latencies {
    const BINS: usize = 20_001;

    fn new() -> Self {
        Latencies {
            bins: vec![0; Self::BINS],
            n: 0,
        }
    }

    fn add(&mut self, ms: f64) {
        let b = ((ms * 10.0).max(0.0) as usize).min(Self::BINS - 1);
        self.bins[b] = self.bins[b].saturating_add(1);
        self.n += 1;
    }

    /// The median (the middle bin's centre; 0 with no samples).
    fn median(&self) -> f64 {
        let mut seen = 0u64;
        for (b, &c) in self.bins.iter().enumerate() {
            seen += c as u64;
            if seen > self.n / 2 {
                return b as f64 / 10.0 + 0.05;
            }
        }
        0.0
    }
}

fn errors_of(s: &psg4d_ros2::live::LiveSource) -> String {
    let e = s.errors();
    if e.is_empty() {
        String::new()
    } else {
        format!("; first errors: {}", e.join("; "))
    }
}

#[cfg(test)]
mod tests {
    use super::Latencies;

    #[test]
    fn the_latency_median_comes_from_fixed_bins() {
        let mut l = Latencies::new();
        assert_eq!(l.median(), 0.0);
        // 3 samples: the middle one, 42.36 ms, is in the 42.3 ms bin.
        for ms in [10.0, 42.36, 5000.0] {
            l.add(ms);
        }
        assert!((l.median() - 42.35).abs() < 1e-9, "{}", l.median());
        // Slower than 2 s lands in the last bin; below 0 in the first.
        for _ in 0..3 {
            l.add(9000.0);
        }
        l.add(-1.0);
        assert!((l.median() - 2000.05).abs() < 1e-9, "{}", l.median());
        assert_eq!(l.bins[0], 1);
    }
}
