//! A camera's topics, live: a receiver thread drains the DDS readers into
//! small bounded queues; [`LiveSource::next`] pairs colour and depth by
//! header stamp (nearest within the sync tolerance, as for recordings) and
//! hands over the newest complete pair. Every colour message ends up in
//! exactly one count: processed, dropped (a newer pair was taken first),
//! unpaired (no depth within the tolerance), waiting for `CameraInfo`,
//! out of order, or bad; so `received == processed + dropped + unpaired +
//! no_info + out_of_order + bad + pending` at any time.

use crate::{Node, RawReader, Result, Ros2Error};
use psg4d_data::frame::{Camera, DepthMap, PanopticMap, RgbImage};
use psg4d_data::ros::undistort::Remap;
use psg4d_data::ros::{images, leading_stamp, msg, Serialization};
use psg4d_data::Video;
use psg4d_geometry::Intrinsics;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

/// Which topics, and how to read them.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    pub rgb_topic: String,
    pub depth_topic: String,
    /// Default: `camera_info` beside the colour topic.
    pub info_topic: Option<String>,
    /// Colour and depth further apart than this are not a pair (seconds).
    pub sync_tolerance: f64,
    /// `fx, fy, cx, cy` instead of `CameraInfo`.
    pub intrinsics: Option<[f64; 4]>,
    /// Metres per count of 16-bit depth.
    pub depth_unit: f64,
    /// Frame rate; default: from the first colour stamps.
    pub fps: Option<f64>,
    /// Colour messages held while the pipeline is busy (depth: twice as
    /// many); older ones are dropped.
    pub queue: usize,
    /// `(world, camera)` frames: each frame's camera pose is `camera`'s in
    /// `world` from `/tf` and `/tf_static` at its stamp (identity without).
    pub frames: Option<(String, String)>,
}

impl Default for LiveOptions {
    fn default() -> Self {
        LiveOptions {
            rgb_topic: "/camera/color/image_raw".into(),
            depth_topic: "/camera/aligned_depth_to_color/image_raw".into(),
            info_topic: None,
            sync_tolerance: 0.02,
            intrinsics: None,
            depth_unit: 0.001,
            fps: None,
            queue: 4,
            frames: None,
        }
    }
}

impl LiveOptions {
    /// The `CameraInfo` topic: given, else `camera_info` beside the colour
    /// topic (image_transport's rule).
    pub fn info(&self) -> String {
        if let Some(t) = &self.info_topic {
            return t.clone();
        }
        let base = self
            .rgb_topic
            .trim_end_matches("/compressed")
            .rsplit_once('/')
            .map_or("", |(b, _)| b);
        format!("{base}/camera_info")
    }
}

/// The message type a topic carries, by image_transport's names.
pub fn image_type(topic: &str) -> &'static str {
    if topic.ends_with("/compressed") || topic.ends_with("/compressedDepth") {
        "sensor_msgs/msg/CompressedImage"
    } else {
        "sensor_msgs/msg/Image"
    }
}

/// Where every message went.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    pub colour: u64,
    pub depth: u64,
    pub info: u64,
    pub processed: u64,
    pub dropped: u64,
    pub unpaired: u64,
    pub no_info: u64,
    pub out_of_order: u64,
    pub bad: u64,
    /// Depth messages that paired no colour frame that was processed.
    pub depth_unused: u64,
    /// `TFMessage`s received on `/tf` and `/tf_static`.
    pub tf: u64,
    /// Colour frames with no path from the world frame to the camera frame
    /// in the transforms received so far.
    pub no_tf: u64,
}

impl std::fmt::Display for Counts {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(
            f,
            "{} colour, {} depth, {} camera info received; {} frames processed, {} dropped (the pipeline was busy; the newest frame wins), {} without depth within the tolerance, {} before any CameraInfo, {} out of order, {} bad",
            self.colour, self.depth, self.info, self.processed, self.dropped, self.unpaired, self.no_info, self.out_of_order, self.bad
        )?;
        if self.tf > 0 || self.no_tf > 0 {
            write!(
                f,
                ", {} without a camera pose in /tf ({} transform messages)",
                self.no_tf, self.tf
            )?;
        }
        Ok(())
    }
}

struct Msg {
    stamp: i64,
    bytes: Vec<u8>,
    at: Instant,
}

#[derive(Default)]
struct State {
    colour: VecDeque<Msg>,
    depth: VecDeque<Msg>,
    info: Option<Vec<u8>>,
    counts: Counts,
    /// The first few errors, for the report.
    errors: Vec<String>,
    last_colour: Option<i64>,
    /// Colour stamps seen first (for the frame rate).
    first_stamps: Vec<i64>,
    /// `/tf` and `/tf_static`, the last [`TF_KEEP_NS`] of each edge.
    tree: psg4d_data::ros::tf::Tree,
}

/// How much of each moving transform a live run keeps (10 s).
pub const TF_KEEP_NS: i64 = 10_000_000_000;
/// How long a frame waits for `/tf` to reach its stamp before the newest
/// older transform is taken (tf2 waits the same way).
pub const TF_WAIT: Duration = Duration::from_millis(200);

impl State {
    /// A `TFMessage` from `/tf` (or `/tf_static`, `fixed`) into the tree.
    fn transforms(&mut self, fixed: bool, m: std::result::Result<Vec<u8>, String>) {
        self.counts.tf += 1;
        let topic = if fixed { "/tf_static" } else { "/tf" };
        let list = m.and_then(|b| msg::tf_message(&b, Serialization::Cdr));
        match list {
            Ok(list) => {
                if fixed {
                    for t in &list {
                        self.tree.set_static(&t.parent, &t.child);
                    }
                }
                self.tree.insert(list);
                self.tree.prune(TF_KEEP_NS);
            }
            Err(e) => {
                if self.errors.len() < 5 {
                    self.errors.push(format!("{topic}: {e}"));
                }
            }
        }
    }

    fn error(&mut self, e: String) {
        self.counts.bad += 1;
        if self.errors.len() < 5 {
            self.errors.push(e);
        }
    }

    fn partner(&self, stamp: i64, tol: i64) -> Option<usize> {
        self.depth
            .iter()
            .enumerate()
            .map(|(i, d)| (i, (d.stamp - stamp).abs()))
            .filter(|&(_, dt)| dt <= tol)
            .min_by_key(|&(_, dt)| dt)
            .map(|(i, _)| i)
    }

    /// Removes colour message `i` unprocessed, counting why.
    fn discard_colour(&mut self, i: usize, tol: i64) {
        let stamp = self.colour[i].stamp;
        if self.partner(stamp, tol).is_some() {
            self.counts.dropped += 1;
        } else {
            self.counts.unpaired += 1;
        }
        self.colour.remove(i);
    }
}

/// One paired, decoded frame.
#[derive(Debug, Clone)]
pub struct LiveFrame {
    pub stamp_ns: i64,
    pub frame_id: String,
    pub rgb: RgbImage,
    pub depth: DepthMap,
    pub intrinsics: Intrinsics,
    /// When the colour message arrived.
    pub received: Instant,
    /// The camera's pose in the world frame, from `/tf` (with `frames`).
    pub pose: Option<psg4d_geometry::Mat4>,
}

/// The subscriber: readers drained by a thread, pairing on demand.
pub struct LiveSource {
    shared: Arc<(Mutex<State>, Condvar)>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    opts: LiveOptions,
    tol: i64,
    remap: Option<(Intrinsics, Option<Remap>)>,
    size: Option<(u32, u32)>,
    fps: Option<f64>,
    notes: Vec<String>,
    /// Since when frames have arrived without camera intrinsics.
    no_info_since: Option<Instant>,
    /// Since when frames have arrived without a path in `/tf`.
    no_tf_since: Option<Instant>,
}

fn drain(
    reader: &mut RawReader,
    mut push: impl FnMut(std::result::Result<Vec<u8>, String>),
) -> bool {
    let mut any = false;
    loop {
        match reader.take_next_sample() {
            Ok(Some(s)) => {
                any = true;
                push(Ok(s.into_value().0));
            }
            Ok(None) => return any,
            Err(e) => {
                any = true;
                push(Err(format!("{e:?}")));
            }
        }
    }
}

impl LiveSource {
    /// Subscribes with the sensor-data profile and starts the receiver.
    pub fn start(node: &Node, opts: LiveOptions) -> Result<Self> {
        if opts.queue == 0 {
            return Err(Ros2Error::Input("queue: expected at least 1".into()));
        }
        if !(opts.sync_tolerance.is_finite() && opts.sync_tolerance >= 0.0) {
            return Err(Ros2Error::Input(format!(
                "--sync-tolerance: expected seconds >= 0, got {}",
                opts.sync_tolerance
            )));
        }
        let qos = crate::sensor_qos();
        let mut rgb = node.reader(&opts.rgb_topic, image_type(&opts.rgb_topic), &qos)?;
        let mut depth = node.reader(&opts.depth_topic, image_type(&opts.depth_topic), &qos)?;
        let info_topic = opts.info();
        let mut info = node.reader(
            &info_topic,
            "sensor_msgs/msg/CameraInfo",
            &crate::camera_info_qos(),
        )?;
        // Transforms only when a pose is asked for.
        let mut tf = match &opts.frames {
            Some(_) => Some((
                node.reader("/tf", msg::TF_MESSAGE, &crate::tf_qos())?,
                node.reader("/tf_static", msg::TF_MESSAGE, &crate::tf_static_qos())?,
            )),
            None => None,
        };
        let shared = Arc::new((Mutex::new(State::default()), Condvar::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let cap = opts.queue;
        let tol = (opts.sync_tolerance * 1e9).round() as i64;
        let (rgb_t, depth_t) = (opts.rgb_topic.clone(), opts.depth_topic.clone());
        let thread = {
            let shared = shared.clone();
            let stop = stop.clone();
            std::thread::Builder::new()
                .name("psg4d-ros2-rx".into())
                .spawn(move || {
                    let (lock, cv) = &*shared;
                    while !stop.load(Ordering::Relaxed) {
                        let mut got = false;
                        let mut batch: Vec<(u8, std::result::Result<Vec<u8>, String>)> = Vec::new();
                        got |= drain(&mut rgb, |m| batch.push((0, m)));
                        got |= drain(&mut depth, |m| batch.push((1, m)));
                        got |= drain(&mut info, |m| batch.push((2, m)));
                        if let Some((dynamic, fixed)) = &mut tf {
                            got |= drain(dynamic, |m| batch.push((3, m)));
                            got |= drain(fixed, |m| batch.push((4, m)));
                        }
                        if !got {
                            std::thread::sleep(Duration::from_millis(1));
                            continue;
                        }
                        let now = Instant::now();
                        let mut st = lock.lock().unwrap_or_else(|p| p.into_inner());
                        for (which, m) in batch {
                            if which >= 3 {
                                st.transforms(which == 4, m);
                                continue;
                            }
                            let topic = [&rgb_t, &depth_t, &info_topic][which as usize];
                            match which {
                                0 => st.counts.colour += 1,
                                1 => st.counts.depth += 1,
                                _ => st.counts.info += 1,
                            }
                            let bytes = match m {
                                Ok(b) => b,
                                Err(e) => {
                                    st.error(format!("{topic}: {e}"));
                                    continue;
                                }
                            };
                            let Some(stamp) = leading_stamp(&bytes, Serialization::Cdr) else {
                                st.error(format!(
                                    "{topic}: a {}-byte message without a readable std_msgs/Header",
                                    bytes.len()
                                ));
                                continue;
                            };
                            match which {
                                0 => {
                                    if st.last_colour.is_some_and(|l| stamp <= l) {
                                        st.counts.out_of_order += 1;
                                        continue;
                                    }
                                    st.last_colour = Some(stamp);
                                    if st.first_stamps.len() < 16 {
                                        st.first_stamps.push(stamp);
                                    }
                                    st.colour.push_back(Msg {
                                        stamp,
                                        bytes,
                                        at: now,
                                    });
                                    while st.colour.len() > cap {
                                        st.discard_colour(0, tol);
                                    }
                                }
                                1 => {
                                    // Kept in stamp order, whatever the arrival order.
                                    let at = st.depth.partition_point(|d| d.stamp <= stamp);
                                    st.depth.insert(
                                        at,
                                        Msg {
                                            stamp,
                                            bytes,
                                            at: now,
                                        },
                                    );
                                    while st.depth.len() > 2 * cap {
                                        st.depth.pop_front();
                                        st.counts.depth_unused += 1;
                                    }
                                }
                                _ => st.info = Some(bytes),
                            }
                        }
                        drop(st);
                        cv.notify_all();
                    }
                })
                .map_err(|e| Ros2Error::Dds(format!("starting the receiver thread: {e}")))?
        };
        Ok(LiveSource {
            shared,
            stop,
            thread: Some(thread),
            fps: opts.fps,
            opts,
            tol,
            remap: None,
            size: None,
            notes: Vec::new(),
            no_info_since: None,
            no_tf_since: None,
        })
    }

    /// The counts so far.
    pub fn counts(&self) -> Counts {
        self.shared
            .0
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .counts
    }

    /// The first errors seen (bad messages), for the report.
    pub fn errors(&self) -> Vec<String> {
        self.shared
            .0
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .errors
            .clone()
    }

    /// What the source noticed once (intrinsics scaled, undistortion).
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// The frame rate: given, else from the first colour stamps (at least
    /// three are waited for before the first frame).
    pub fn fps(&self) -> Option<f64> {
        self.fps
    }

    /// The `(height, width)` of the frames (after the first).
    pub fn size(&self) -> Option<(u32, u32)> {
        self.size
    }

    fn intrinsics(&mut self, info: Option<&[u8]>, w: u32, h: u32) -> Result<Option<Intrinsics>> {
        if let Some((k, _)) = &self.remap {
            if (k.width, k.height) == (w, h) {
                return Ok(Some(*k));
            }
        }
        let k = if let Some([fx, fy, cx, cy]) = self.opts.intrinsics {
            (
                Intrinsics {
                    fx,
                    fy,
                    cx,
                    cy,
                    width: w,
                    height: h,
                },
                None,
            )
        } else {
            let Some(bytes) = info else {
                return Ok(None);
            };
            let topic = self.opts.info();
            let ci = msg::camera_info(bytes, Serialization::Cdr)
                .map_err(|e| Ros2Error::Input(format!("{topic}: {e}")))?;
            let cam = psg4d_data::ros::video::camera_of(&ci, &topic, w, h, "received")
                .map_err(Ros2Error::Input)?;
            self.notes.extend(cam.notes);
            (cam.intrinsics, cam.remap)
        };
        let out = k.0;
        self.remap = Some(k);
        Ok(Some(out))
    }

    fn decode(
        &mut self,
        c: Msg,
        d: Msg,
        info: Option<Vec<u8>>,
    ) -> Result<std::result::Result<Option<LiveFrame>, String>> {
        let (rt, dt) = (self.opts.rgb_topic.clone(), self.opts.depth_topic.clone());
        // One parse gives both the pixels and the header's frame id.
        let rgb = if image_type(&rt).ends_with("CompressedImage") {
            msg::compressed_image(&c.bytes, Serialization::Cdr)
                .and_then(|m| Ok((images::compressed_colour(&m)?, m.header.frame_id)))
        } else {
            msg::image(&c.bytes, Serialization::Cdr)
                .and_then(|m| Ok((images::colour(&m)?, m.header.frame_id)))
        };
        let (rgb, frame_id) = match rgb {
            Ok(r) => r,
            Err(e) => return Ok(Err(format!("{rt}: {e}"))),
        };
        let depth = if image_type(&dt).ends_with("CompressedImage") {
            msg::compressed_image(&d.bytes, Serialization::Cdr)
                .and_then(|m| images::compressed_depth(&m, self.opts.depth_unit))
        } else {
            msg::image(&d.bytes, Serialization::Cdr)
                .and_then(|m| images::depth(&m, self.opts.depth_unit))
        };
        let depth = match depth {
            Ok(x) => x,
            Err(e) => return Ok(Err(format!("{dt}: {e}"))),
        };
        let (w, h) = rgb.dimensions();
        if (depth.width, depth.height) != (w, h) {
            return Err(Ros2Error::Input(format!(
                "colour ({rt}) is {w}x{h} but depth ({dt}) is {}x{}: the depth is not registered to the colour camera; publish the registered stream (for example aligned_depth_to_color) and give it with --depth-topic",
                depth.width, depth.height
            )));
        }
        if let Some((sh, sw)) = self.size {
            if (sw, sh) != (w, h) {
                return Ok(Err(format!(
                    "{rt}: a {w}x{h} frame where the first was {sw}x{sh}"
                )));
            }
        }
        let Some(k) = self.intrinsics(info.as_deref(), w, h)? else {
            return Ok(Ok(None));
        };
        let (rgb, depth) = match self.remap.as_ref().and_then(|r| r.1.as_ref()) {
            Some(r) => (r.rgb(&rgb), r.depth(&depth)),
            None => (rgb, depth),
        };
        self.size = Some((h, w));
        Ok(Ok(Some(LiveFrame {
            stamp_ns: c.stamp,
            frame_id,
            rgb,
            depth,
            intrinsics: k,
            received: c.at,
            pose: None,
        })))
    }

    /// The newest paired frame, waiting up to `idle` for one; `None` when
    /// none came. Older colour frames are dropped (counted). Without
    /// `CameraInfo` (and `--intrinsics`), frames are counted as waiting for
    /// it; after `info_wait` of that, an error says what to give.
    pub fn next(&mut self, idle: Duration, info_wait: Duration) -> Result<Option<LiveFrame>> {
        let t0 = Instant::now();
        let shared = self.shared.clone();
        let (lock, cv) = &*shared;
        loop {
            let mut st = lock.lock().unwrap_or_else(|p| p.into_inner());
            let need_fps = self.fps.is_none() && st.first_stamps.len() < 3;
            let pair = if need_fps {
                None
            } else {
                (0..st.colour.len())
                    .rev()
                    .find_map(|i| st.partner(st.colour[i].stamp, self.tol).map(|j| (i, j)))
            };
            if let Some((i, j)) = pair {
                for _ in 0..i {
                    st.discard_colour(0, self.tol);
                }
                let c = st.colour.pop_front().expect("the chosen colour message");
                let d = st.depth.remove(j).expect("its depth partner");
                st.counts.depth_unused += j as u64;
                st.depth.drain(..j);
                if self.fps.is_none() {
                    let s = &st.first_stamps;
                    let span = (s[s.len() - 1] - s[0]) as f64 / 1e9;
                    if span > 0.0 {
                        self.fps = Some((s.len() - 1) as f64 / span);
                    }
                }
                let info = st.info.clone();
                drop(st);
                match self.decode(c, d, info)? {
                    Ok(Some(mut f)) => {
                        if !self.pose(&mut f, info_wait)? {
                            continue;
                        }
                        lock.lock()
                            .unwrap_or_else(|p| p.into_inner())
                            .counts
                            .processed += 1;
                        self.no_info_since = None;
                        return Ok(Some(f));
                    }
                    Ok(None) => {
                        let mut st = lock.lock().unwrap_or_else(|p| p.into_inner());
                        st.counts.no_info += 1;
                        let since = *self.no_info_since.get_or_insert_with(Instant::now);
                        if since.elapsed() >= info_wait {
                            return Err(Ros2Error::Input(format!(
                                "no sensor_msgs/CameraInfo on {} within {:.1} s while colour frames arrive: give the colour camera's intrinsics with --intrinsics fx,fy,cx,cy, or its topic with --info-topic",
                                self.opts.info(),
                                info_wait.as_secs_f64()
                            )));
                        }
                        continue;
                    }
                    Err(e) => {
                        lock.lock().unwrap_or_else(|p| p.into_inner()).error(e);
                        continue;
                    }
                }
            }
            let left = idle.saturating_sub(t0.elapsed());
            if left.is_zero() {
                return Ok(None);
            }
            let _ = cv
                .wait_timeout(st, left.min(Duration::from_millis(50)))
                .unwrap_or_else(|p| p.into_inner());
        }
    }

    /// Sets `f.pose` from the transforms (with `frames`), waiting up to
    /// [`TF_WAIT`] for them to reach its stamp. False when the world and
    /// camera frames are not connected yet (the frame is counted); after
    /// `info_wait` of that, an error names the frames received.
    fn pose(&mut self, f: &mut LiveFrame, info_wait: Duration) -> Result<bool> {
        let Some((world, camera)) = self.opts.frames.clone() else {
            return Ok(true);
        };
        let (lock, cv) = &*self.shared;
        let deadline = Instant::now() + TF_WAIT;
        let mut st = lock.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            match st.tree.covers(&world, &camera, f.stamp_ns) {
                Ok(ready) if ready || Instant::now() >= deadline => {
                    f.pose = st.tree.pose(&world, &camera, f.stamp_ns).ok();
                    self.no_tf_since = None;
                    return Ok(true);
                }
                Ok(_) => {}
                Err(e) => {
                    st.counts.no_tf += 1;
                    let since = *self.no_tf_since.get_or_insert_with(Instant::now);
                    if since.elapsed() >= info_wait {
                        return Err(Ros2Error::Input(format!(
                            "--world-frame {world} --camera-frame {camera}: {e} (after {:.1} s of frames; {} transform messages received)",
                            info_wait.as_secs_f64(),
                            st.counts.tf
                        )));
                    }
                    return Ok(false);
                }
            }
            st = cv
                .wait_timeout(st, Duration::from_millis(5))
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    /// Colour messages received and not yet processed or discarded.
    pub fn pending(&self) -> usize {
        self.shared
            .0
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .colour
            .len()
    }
}

impl Drop for LiveSource {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A `Video` of the live stream's current frame (frame numbers count the
/// processed frames); only the current frame can be read.
pub struct LiveVideo {
    id: String,
    source: PathBuf,
    size: (u32, u32),
    fps: Option<f64>,
    current: Mutex<Option<(u32, Arc<LiveFrame>)>>,
}

impl LiveVideo {
    pub fn new(id: &str, size: (u32, u32), fps: Option<f64>) -> Self {
        LiveVideo {
            id: id.to_string(),
            source: PathBuf::from(format!("ros2:{id}")),
            size,
            fps,
            current: Mutex::new(None),
        }
    }

    /// The frame set last.
    pub fn current(&self) -> Option<Arc<LiveFrame>> {
        self.current
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .as_ref()
            .map(|c| c.1.clone())
    }

    /// Makes `frame` frame `t`.
    pub fn set(&self, t: u32, frame: Arc<LiveFrame>) {
        *self.current.lock().unwrap_or_else(|p| p.into_inner()) = Some((t, frame));
    }

    fn get(&self, t: u32) -> psg4d_data::Result<Arc<LiveFrame>> {
        match &*self.current.lock().unwrap_or_else(|p| p.into_inner()) {
            Some((c, f)) if *c == t => Ok(f.clone()),
            Some((c, _)) => Err(psg4d_data::DataError::invalid(
                &self.source,
                format!("frame {t}: a live stream holds only its current frame ({c})"),
            )),
            None => Err(psg4d_data::DataError::invalid(
                &self.source,
                format!("frame {t}: no frame yet"),
            )),
        }
    }
}

impl Video for LiveVideo {
    fn id(&self) -> &str {
        &self.id
    }
    fn num_frames(&self) -> u32 {
        u32::MAX
    }
    fn size(&self) -> (u32, u32) {
        self.size
    }
    fn fps(&self) -> Option<f64> {
        self.fps
    }
    fn rgb(&self, t: u32) -> psg4d_data::Result<RgbImage> {
        Ok(self.get(t)?.rgb.clone())
    }
    fn depth(&self, t: u32) -> psg4d_data::Result<DepthMap> {
        Ok(self.get(t)?.depth.clone())
    }
    fn camera(&self, t: u32) -> psg4d_data::Result<Camera> {
        let f = self.get(t)?;
        Ok(Camera {
            intrinsics: f.intrinsics,
            camera_to_world: f.pose.unwrap_or(psg4d_geometry::IDENTITY),
        })
    }
    fn stamp_ns(&self, t: u32) -> Option<i64> {
        self.get(t).ok().map(|f| f.stamp_ns)
    }
    fn panoptic(&self, t: u32) -> psg4d_data::Result<PanopticMap> {
        Err(psg4d_data::DataError::invalid(
            &self.source,
            format!("frame {t}: a live stream has no ground-truth panoptic maps"),
        ))
    }
}
