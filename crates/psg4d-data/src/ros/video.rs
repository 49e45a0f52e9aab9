//! A recording as a [`Video`]: one colour and one depth stream chosen
//! (automatically when the bag has one of each, else by `--rgb-topic` /
//! `--depth-topic`), paired by header stamp within a tolerance, with the
//! intrinsics of the colour stream's `CameraInfo` (or given).

use super::images::{self, Kind};
use super::msg::{self, CAMERA_INFO, COMPRESSED_IMAGE, IMAGE};
use super::{open_bag, Bag, MsgRef, Serialization};
use crate::error::{DataError, Result};
use crate::frame::{Camera, DepthMap, PanopticMap, RgbImage};
use crate::video::Video;
use psg4d_geometry::Intrinsics;
use std::path::Path;

/// How to read a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct BagOptions {
    pub rgb_topic: Option<String>,
    pub depth_topic: Option<String>,
    pub info_topic: Option<String>,
    /// Colour and depth whose stamps differ by more than this are not a
    /// pair (seconds).
    pub sync_tolerance: f64,
    /// `fx, fy, cx, cy` when the bag has no `CameraInfo`.
    pub intrinsics: Option<[f64; 4]>,
    /// Metres per count of 16-bit depth; `None`: a RealSense recording's
    /// own `Depth Units`, else 0.001 (millimetres).
    pub depth_unit: Option<f64>,
    /// With both: each frame's camera pose is `camera_frame`'s in
    /// `world_frame` from `/tf` and `/tf_static` at the frame's stamp.
    pub world_frame: Option<String>,
    pub camera_frame: Option<String>,
}

impl Default for BagOptions {
    fn default() -> Self {
        BagOptions {
            rgb_topic: None,
            depth_topic: None,
            info_topic: None,
            sync_tolerance: 0.02,
            intrinsics: None,
            depth_unit: None,
            world_frame: None,
            camera_frame: None,
        }
    }
}

/// One image stream of a bag, judged from its first message.
#[derive(Debug, Clone, PartialEq)]
pub struct Stream {
    pub topic: String,
    pub msgtype: String,
    pub count: usize,
    pub kind: Kind,
    /// The encoding (raw) or format (compressed) of its first message.
    pub encoding: String,
    /// `(width, height)` of its first message (raw images only).
    pub size: Option<(u32, u32)>,
}

/// What a bag holds, for `psg4d info` and `doctor`.
#[derive(Debug, Clone, PartialEq)]
pub struct Topic {
    pub topic: String,
    pub msgtype: String,
    pub encoding: String,
    pub count: usize,
    /// Log times of the first and last message, nanoseconds.
    pub first_ns: u64,
    pub last_ns: u64,
}

/// Every topic of a bag with its counts and times, in first-seen order.
pub fn topics(bag: &dyn Bag) -> Vec<Topic> {
    let mut out: Vec<Topic> = bag
        .connections()
        .iter()
        .map(|c| Topic {
            topic: c.topic.clone(),
            msgtype: c.msgtype.clone(),
            encoding: c.encoding.clone(),
            count: 0,
            first_ns: u64::MAX,
            last_ns: 0,
        })
        .collect();
    for m in bag.messages() {
        let t = &mut out[m.conn];
        t.count += 1;
        t.first_ns = t.first_ns.min(m.log_time);
        t.last_ns = t.last_ns.max(m.log_time);
    }
    for t in &mut out {
        if t.count == 0 {
            t.first_ns = 0;
        }
    }
    out
}

fn ser(bag: &dyn Bag, conn: usize) -> Result<Serialization> {
    let c = &bag.connections()[conn];
    c.serialization.ok_or_else(|| {
        DataError::invalid(
            bag.path(),
            format!(
                "topic {}: message encoding {:?}; psg4d reads cdr (ROS 2) and ros1",
                c.topic, c.encoding
            ),
        )
    })
}

/// The image streams of a bag (raw and compressed), each judged from its
/// first message.
pub fn image_streams(bag: &dyn Bag) -> Result<Vec<Stream>> {
    let mut out = Vec::new();
    let tops = topics(bag);
    for (k, c) in bag.connections().iter().enumerate() {
        if c.msgtype != IMAGE && c.msgtype != COMPRESSED_IMAGE {
            continue;
        }
        let Some(first) = bag.messages().iter().find(|m| m.conn == k) else {
            out.push(Stream {
                topic: c.topic.clone(),
                msgtype: c.msgtype.clone(),
                count: 0,
                kind: Kind::Unsupported,
                encoding: String::new(),
                size: None,
            });
            continue;
        };
        let s = ser(bag, k)?;
        let bytes = bag.read(first)?;
        let bad = |e: String| DataError::invalid(bag.path(), format!("topic {}: {e}", c.topic));
        let (kind, encoding, size) = if c.msgtype == IMAGE {
            let im = msg::image(&bytes, s).map_err(bad)?;
            (
                images::kind_of_encoding(&im.encoding),
                im.encoding,
                Some((im.width, im.height)),
            )
        } else {
            let im = msg::compressed_image(&bytes, s).map_err(bad)?;
            (images::kind_of_format(&im.format), im.format, None)
        };
        out.push(Stream {
            topic: c.topic.clone(),
            msgtype: c.msgtype.clone(),
            count: tops[k].count,
            kind,
            encoding,
            size,
        });
    }
    Ok(out)
}

/// Which topics a video reads, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Choice {
    pub rgb: String,
    pub depth: String,
    pub info: Option<String>,
    /// One sentence per topic: how it was chosen.
    pub why: Vec<String>,
}

fn segments(t: &str) -> Vec<&str> {
    t.split('/').filter(|s| !s.is_empty()).collect()
}

/// How many leading path segments two topics share.
fn shared(a: &str, b: &str) -> usize {
    segments(a)
        .iter()
        .zip(segments(b))
        .take_while(|(x, y)| *x == y)
        .count()
}

/// Chooses the colour, depth and camera-info topics.
pub fn choose(bag: &dyn Bag, streams: &[Stream], o: &BagOptions) -> Result<Choice> {
    let list = |v: &[&Stream]| {
        v.iter()
            .map(|s| format!("{} ({}, {})", s.topic, s.msgtype, s.encoding))
            .collect::<Vec<_>>()
            .join("; ")
    };
    let mut why = Vec::new();
    let pick = |want: Kind,
                given: &Option<String>,
                flag: &str,
                why: &mut Vec<String>|
     -> Result<String> {
        let what = if want == Kind::Colour {
            "colour"
        } else {
            "depth"
        };
        if let Some(t) = given {
            let s = streams.iter().find(|s| &s.topic == t).ok_or_else(|| {
                DataError::invalid(
                    bag.path(),
                    format!(
                        "{flag} {t}: no image topic of that name; the image topics are: {}",
                        list(&streams.iter().collect::<Vec<_>>())
                    ),
                )
            })?;
            if s.kind != want {
                return Err(DataError::invalid(
                    bag.path(),
                    format!(
                        "{flag} {t}: its images are {:?}, not {what} ({})",
                        s.encoding,
                        if want == Kind::Colour {
                            images::COLOUR_ENCODINGS.join(", ")
                        } else {
                            images::DEPTH_ENCODINGS.join(", ") + ", or compressedDepth"
                        }
                    ),
                ));
            }
            why.push(format!("{what}: {t} (given by {flag})"));
            return Ok(t.clone());
        }
        let mut c: Vec<&Stream> = streams
            .iter()
            .filter(|s| s.kind == want && s.count > 0)
            .collect();
        let mut reason = format!("the only {what} stream");
        if c.len() > 1 && want == Kind::Colour {
            // Infrared cameras publish mono8 too: they are not the colour.
            let not_ir: Vec<&Stream> = c
                .iter()
                .copied()
                .filter(|s| {
                    let t = s.topic.to_ascii_lowercase();
                    !(t.contains("infra") || t.contains("/ir"))
                })
                .collect();
            if !not_ir.is_empty() && not_ir.len() < c.len() {
                c = not_ir;
                reason = format!("the only {what} stream that is not infrared");
            }
        }
        if c.len() > 1 && want == Kind::Depth {
            // 16-bit label images (psg4d's own /psg4d/panoptic) are not depth.
            let named: Vec<&Stream> = c
                .iter()
                .copied()
                .filter(|s| s.topic.to_ascii_lowercase().contains("depth"))
                .collect();
            if !named.is_empty() && named.len() < c.len() {
                c = named;
                reason = "the only depth stream named depth".into();
            }
        }
        if c.len() > 1 && want == Kind::Depth {
            let aligned: Vec<&Stream> = c
                .iter()
                .copied()
                .filter(|s| s.topic.contains("aligned"))
                .collect();
            if aligned.len() == 1 {
                c = aligned;
                reason =
                    "the depth stream registered to the colour camera (its topic says aligned)"
                        .into();
            }
        }
        match c.len() {
            1 => {
                why.push(format!("{what}: {} ({reason}: {}, {} messages)", c[0].topic, c[0].encoding, c[0].count));
                Ok(c[0].topic.clone())
            }
            0 => Err(DataError::invalid(
                bag.path(),
                format!(
                    "no {what} image stream (sensor_msgs/Image in {} or CompressedImage{}); the image topics are: {}",
                    if want == Kind::Colour {
                        images::COLOUR_ENCODINGS.join(", ")
                    } else {
                        images::DEPTH_ENCODINGS.join(", ")
                    },
                    if want == Kind::Colour { " jpeg/png" } else { " compressedDepth" },
                    if streams.is_empty() { "none".to_string() } else { list(&streams.iter().collect::<Vec<_>>()) }
                ),
            )),
            _ => Err(DataError::invalid(
                bag.path(),
                format!("{} {what} streams, choose one with {flag}: {}", c.len(), list(&c)),
            )),
        }
    };
    let rgb = pick(Kind::Colour, &o.rgb_topic, "--rgb-topic", &mut why)?;
    let depth = pick(Kind::Depth, &o.depth_topic, "--depth-topic", &mut why)?;
    let infos: Vec<&super::Connection> = bag
        .connections()
        .iter()
        .filter(|c| c.msgtype == CAMERA_INFO)
        .collect();
    let info = match &o.info_topic {
        Some(t) => {
            if !infos.iter().any(|c| &c.topic == t) {
                return Err(DataError::invalid(
                    bag.path(),
                    format!(
                        "--info-topic {t}: no sensor_msgs/CameraInfo topic of that name; there are: {}",
                        if infos.is_empty() { "none".into() } else { infos.iter().map(|c| c.topic.as_str()).collect::<Vec<_>>().join(", ") }
                    ),
                ));
            }
            why.push(format!("camera info: {t} (given by --info-topic)"));
            Some(t.clone())
        }
        None => {
            let best = infos
                .iter()
                .map(|c| shared(&c.topic, &rgb))
                .max()
                .unwrap_or(0);
            let top: Vec<&&super::Connection> = infos
                .iter()
                .filter(|c| shared(&c.topic, &rgb) == best)
                .collect();
            match top.len() {
                0 => None,
                1 => {
                    why.push(format!(
                        "camera info: {} (shares the most of its name with the colour topic)",
                        top[0].topic
                    ));
                    Some(top[0].topic.clone())
                }
                _ => {
                    return Err(DataError::invalid(
                        bag.path(),
                        format!(
                            "{} CameraInfo topics fit the colour topic equally well, choose one with --info-topic: {}",
                            top.len(),
                            top.iter().map(|c| c.topic.as_str()).collect::<Vec<_>>().join(", ")
                        ),
                    ))
                }
            }
        }
    };
    Ok(Choice {
        rgb,
        depth,
        info,
        why,
    })
}

/// How the streams were paired.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Pairing {
    pub pairs: usize,
    /// Colour frames with no depth within the tolerance.
    pub colour_alone: usize,
    /// Depth frames no colour frame was paired with.
    pub depth_alone: usize,
    /// Messages whose header stamp is earlier than the one before on
    /// their topic (they are put in stamp order).
    pub out_of_order: usize,
}

/// A colour camera as its `CameraInfo` describes it for `w`×`h` images.
pub struct CameraOf {
    pub intrinsics: Intrinsics,
    /// Set when the info has `plumb_bob` or `rational_polynomial`
    /// distortion with non-zero coefficients.
    pub remap: Option<super::undistort::Remap>,
    /// What was noticed (intrinsics scaled, frames undistorted or not).
    pub notes: Vec<String>,
}

/// `ci`'s intrinsics, scaled when it is for another image size, and the
/// undistortion its model calls for; `as_is` names how frames are used
/// when the model is not one psg4d undistorts ("recorded", "received").
/// Shared by recordings and live topics.
pub fn camera_of(
    ci: &msg::CameraInfo,
    topic: &str,
    w: u32,
    h: u32,
    as_is: &str,
) -> std::result::Result<CameraOf, String> {
    let [fx, _, cx, _, fy, cy, ..] = ci.k;
    if !(fx > 0.0 && fy > 0.0) {
        return Err(format!(
            "topic {topic}: K has fx {fx}, fy {fy}; an uncalibrated camera? give --intrinsics fx,fy,cx,cy"
        ));
    }
    let mut notes = Vec::new();
    let (sx, sy) = if ci.width > 0 && ci.height > 0 && (ci.width, ci.height) != (w, h) {
        notes.push(format!(
            "{topic} is for {}x{} frames, the images are {w}x{h}: intrinsics scaled",
            ci.width, ci.height
        ));
        (w as f64 / ci.width as f64, h as f64 / ci.height as f64)
    } else {
        (1.0, 1.0)
    };
    let k = Intrinsics {
        fx: fx * sx,
        fy: fy * sy,
        cx: cx * sx,
        cy: cy * sy,
        width: w,
        height: h,
    };
    let remap = match super::undistort::Distortion::from_camera_info(&ci.distortion_model, &ci.d) {
        Ok(None) => None,
        Ok(Some(d)) => {
            notes.push(format!(
                "{topic}: distortion {:?} {:?}; frames are undistorted to the same K (colour bilinear, depth nearest)",
                ci.distortion_model, ci.d
            ));
            Some(super::undistort::Remap::new(&k, &d))
        }
        Err(e) => {
            notes.push(format!("{topic}: {e}; frames are used as {as_is}"));
            None
        }
    };
    Ok(CameraOf {
        intrinsics: k,
        remap,
        notes,
    })
}

/// A recording read as a video.
pub struct BagVideo {
    bag: Box<dyn Bag>,
    id: String,
    frames: Vec<(MsgRef, MsgRef)>,
    stamps: Vec<i64>,
    rgb_compressed: bool,
    depth_compressed: bool,
    intrinsics: Intrinsics,
    fps: Option<f64>,
    depth_unit: f64,
    /// Set when the camera info has plumb_bob or rational_polynomial
    /// distortion: frames are undistorted on reading.
    remap: Option<super::undistort::Remap>,
    /// Set for a RealSense recording whose depth is its own stream: depth
    /// is registered to the colour camera on reading.
    register: Option<super::realsense::Registration>,
    /// Per frame, from `/tf` (identity without `--world-frame`).
    poses: Vec<psg4d_geometry::Mat4>,
    pub choice: Choice,
    pub pairing: Pairing,
    /// What reading noticed (the bag's own notes first).
    pub notes: Vec<String>,
}

/// The header stamps of a topic's messages, read from each message's
/// first bytes.
fn stamps(bag: &dyn Bag, conn: usize) -> Result<Vec<(i64, MsgRef)>> {
    let s = ser(bag, conn)?;
    let topic = &bag.connections()[conn].topic;
    let mut out = Vec::new();
    for m in bag.messages().iter().filter(|m| m.conn == conn) {
        if let Some(stamp) = m.header_stamp {
            out.push((stamp, *m));
            continue;
        }
        // The header comes first: its stamp and a frame id of at most a
        // few hundred bytes.
        let bytes = bag.read_prefix(m, 1024)?;
        let mut d = msg::De::new(&bytes, s)
            .map_err(|e| DataError::invalid(bag.path(), format!("topic {topic}: {e}")))?;
        let h = msg::header(&mut d).map_err(|e| {
            DataError::invalid(
                bag.path(),
                format!("topic {topic}, message logged at {} ns: {e}", m.log_time),
            )
        })?;
        out.push((h.stamp_ns, *m));
    }
    Ok(out)
}

/// Sorts by stamp; returns how many were out of order.
fn in_order(v: &mut [(i64, MsgRef)]) -> usize {
    let n = v.windows(2).filter(|w| w[1].0 < w[0].0).count();
    v.sort_by_key(|x| x.0);
    n
}

impl BagVideo {
    pub fn open(path: &Path, o: &BagOptions) -> Result<Self> {
        let bag = open_bag(path)?;
        Self::from_bag(bag, o)
    }

    pub fn from_bag(bag: Box<dyn Bag>, o: &BagOptions) -> Result<Self> {
        if !(o.sync_tolerance.is_finite() && o.sync_tolerance >= 0.0) {
            return Err(DataError::invalid(
                bag.path(),
                format!(
                    "--sync-tolerance: expected seconds ≥ 0, got {}",
                    o.sync_tolerance
                ),
            ));
        }
        let streams = image_streams(bag.as_ref())?;
        let choice = choose(bag.as_ref(), &streams, o).map_err(|e| {
            // A recording cut short may have lost the streams: say so.
            match (e, bag.notes().is_empty()) {
                (DataError::Invalid { path, message }, false) => DataError::Invalid {
                    path,
                    message: format!("{message} ({})", bag.notes().join("; ")),
                },
                (e, _) => e,
            }
        })?;
        let conn_of = |t: &str| bag.connections().iter().position(|c| c.topic == t);
        let (rc, dc) = (
            conn_of(&choice.rgb).unwrap_or(0),
            conn_of(&choice.depth).unwrap_or(0),
        );
        let mut notes: Vec<String> = bag.notes().to_vec();
        let mut rgb = stamps(bag.as_ref(), rc)?;
        let mut depth = stamps(bag.as_ref(), dc)?;
        let mut pairing = Pairing {
            out_of_order: in_order(&mut rgb) + in_order(&mut depth),
            ..Default::default()
        };
        if pairing.out_of_order > 0 {
            notes.push(format!(
                "{} messages had a header stamp earlier than the message before on their topic; frames are in stamp order",
                pairing.out_of_order
            ));
        }
        let tol = (o.sync_tolerance * 1e9).round() as i64;
        let mut used = vec![false; depth.len()];
        let mut frames = Vec::new();
        let mut times = Vec::new();
        for (t, m) in &rgb {
            let k = depth.partition_point(|d| d.0 < *t);
            let best = [k.checked_sub(1), Some(k)]
                .into_iter()
                .flatten()
                .filter(|&j| j < depth.len())
                .min_by_key(|&j| (depth[j].0 - t).abs());
            match best {
                Some(j) if (depth[j].0 - t).abs() <= tol && !used[j] => {
                    used[j] = true;
                    frames.push((*m, depth[j].1));
                    times.push(*t);
                }
                _ => pairing.colour_alone += 1,
            }
        }
        pairing.pairs = frames.len();
        pairing.depth_alone = used.iter().filter(|u| !**u).count();
        if pairing.colour_alone + pairing.depth_alone > 0 {
            notes.push(format!(
                "{} frame pairs within {} ms; {} colour frames without depth and {} depth frames without colour were left out",
                pairing.pairs,
                o.sync_tolerance * 1e3,
                pairing.colour_alone,
                pairing.depth_alone
            ));
        }
        if frames.is_empty() {
            return Err(DataError::invalid(
                bag.path(),
                format!(
                    "no colour frame of {} has a depth frame of {} within {} ms ({} colour, {} depth messages); widen --sync-tolerance or check the topics",
                    choice.rgb,
                    choice.depth,
                    o.sync_tolerance * 1e3,
                    rgb.len(),
                    depth.len()
                ),
            ));
        }
        let rgb_compressed = bag.connections()[rc].msgtype == COMPRESSED_IMAGE;
        let depth_compressed = bag.connections()[dc].msgtype == COMPRESSED_IMAGE;
        let mut v = BagVideo {
            id: bag
                .path()
                .file_stem()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "bag".into()),
            bag,
            frames,
            stamps: times,
            rgb_compressed,
            depth_compressed,
            intrinsics: Intrinsics {
                fx: 0.0,
                fy: 0.0,
                cx: 0.0,
                cy: 0.0,
                width: 0,
                height: 0,
            },
            fps: None,
            depth_unit: o.depth_unit.unwrap_or(0.001),
            remap: None,
            register: None,
            poses: Vec::new(),
            choice,
            pairing,
            notes,
        };
        // The frame size from the first colour frame; depth must match.
        let first = v.rgb(0)?;
        let (w, h) = first.dimensions();
        let k = match v.realsense(o, w, h)? {
            Some(k) => Some(k),
            None => v.registration(o, w, h)?,
        };
        let d = v.depth(0)?;
        if (d.width, d.height) != (w, h) {
            return Err(DataError::invalid(
                v.bag.path(),
                format!(
                    "colour ({}) is {w}x{h} but depth ({}) is {}x{}: the depth is not registered to the colour camera; record the registered stream (for example aligned_depth_to_color) or give it with --depth-topic",
                    v.choice.rgb, v.choice.depth, d.width, d.height
                ),
            ));
        }
        v.intrinsics = match k {
            Some(k) => k,
            None => v.intrinsics_from(o, w, h)?,
        };
        match (&o.world_frame, &o.camera_frame) {
            (Some(world), Some(camera)) => {
                let tree = super::tf::Tree::of(v.bag.as_ref())?;
                for t in 0..v.frames.len() {
                    let pose = tree.pose(world, camera, v.stamps[t]).map_err(|e| {
                        DataError::invalid(
                            v.bag.path(),
                            format!("--world-frame/--camera-frame: {e}"),
                        )
                    })?;
                    v.poses.push(pose);
                }
            }
            (None, None) => {}
            _ => return Err(DataError::invalid(
                v.bag.path(),
                "--world-frame and --camera-frame: give both (camera poses from /tf) or neither",
            )),
        }
        if v.stamps.len() > 1 {
            let span = (v.stamps[v.stamps.len() - 1] - v.stamps[0]) as f64 / 1e9;
            if span > 0.0 {
                // To a thousandth: stamps in whole nanoseconds of a 15 Hz
                // camera give 15.0000002, which is 15.
                let fps = (v.stamps.len() - 1) as f64 / span;
                v.fps = Some((fps * 1000.0).round() / 1000.0);
            }
        }
        Ok(v)
    }

    /// A RealSense recording: its `Depth Units` (unless `--depth-unit`),
    /// and, when depth is a stream of its own (RealSense tools record it
    /// unaligned), the registration of depth to the colour camera. Returns
    /// the colour intrinsics when it read them.
    fn realsense(&mut self, o: &BagOptions, w: u32, h: u32) -> Result<Option<Intrinsics>> {
        use super::realsense as rs;
        if !rs::is_realsense(self.bag.as_ref()) {
            return Ok(None);
        }
        let path = self.bag.path().to_path_buf();
        if o.depth_unit.is_none() {
            match rs::depth_units(self.bag.as_ref(), &self.choice.depth) {
                Ok(Some((u, topic))) => {
                    self.depth_unit = u;
                    self.notes.push(format!(
                        "Depth Units {} m per count, as recorded on {topic}",
                        u as f32
                    ));
                }
                Ok(None) => self.notes.push(
                    "no Depth Units recorded: depth read as millimetres (--depth-unit to change)"
                        .into(),
                ),
                Err(e) => return Err(DataError::invalid(&path, e)),
            }
        }
        let (Some(dp), Some(cp)) = (
            rs::stream_prefix(&self.choice.depth),
            rs::stream_prefix(&self.choice.rgb),
        ) else {
            return Ok(None);
        };
        let dp = dp.to_string();
        let cp = cp.to_string();
        let info = format!("{dp}/info/camera_info");
        let Some(conn) = self.bag.connections().iter().position(|c| c.topic == info) else {
            return Err(DataError::invalid(
                &path,
                format!("{}: the depth stream is not registered to the colour camera, and there is no {info} to register it with", self.choice.depth),
            ));
        };
        let depth = self.depth_camera(&info, conn)?;
        let t = rs::depth_to_colour(self.bag.as_ref(), &dp, &cp)
            .map_err(|e| DataError::invalid(&path, e))?;
        let colour = self.intrinsics_from(o, w, h)?;
        self.register = Some(rs::Registration {
            depth,
            colour,
            depth_to_colour: t,
        });
        self.notes.push(format!(
            "depth ({dp}, {}x{}) registered to the colour camera ({cp}, {w}x{h}) with the recorded extrinsics: nearest depth per colour pixel",
            depth.width, depth.height
        ));
        Ok(Some(colour))
    }

    /// The header frame ids of the first colour and depth messages.
    fn frame_ids(&self) -> Result<(String, String)> {
        let (c, d) = *self.frame(0)?;
        let id = |m: MsgRef, compressed: bool, topic: &str| -> Result<String> {
            let s = ser(self.bag.as_ref(), m.conn)?;
            let bytes = self.bag.read(&m)?;
            let header = if compressed {
                msg::compressed_image(&bytes, s).map(|i| i.header)
            } else {
                msg::image(&bytes, s).map(|i| i.header)
            };
            header
                .map(|h| h.frame_id.trim_start_matches('/').to_string())
                .map_err(|e| self.bad(topic, 0, e))
        };
        Ok((
            id(c, self.rgb_compressed, &self.choice.rgb)?,
            id(d, self.depth_compressed, &self.choice.depth)?,
        ))
    }

    /// A ROS recording whose depth is in a camera of its own (its frame id
    /// differs from the colour's), such as a driver's
    /// `depth/image_rect_raw` beside `color/image_raw`: registered to the
    /// colour camera like a RealSense recording, with the depth topic's own
    /// CameraInfo (`camera_info` beside it) and the depth camera's pose in
    /// the colour camera from `/tf_static` or `/tf` at the first frame.
    /// Without either, depth of the colour's size is used as it is (with a
    /// note), and depth of another size is refused. Returns the colour
    /// intrinsics when it registered.
    fn registration(&mut self, o: &BagOptions, w: u32, h: u32) -> Result<Option<Intrinsics>> {
        let (cf, df) = self.frame_ids()?;
        if cf == df || cf.is_empty() || df.is_empty() {
            return Ok(None);
        }
        let base = self
            .choice
            .depth
            .trim_end_matches("/compressedDepth")
            .rsplit_once('/')
            .map_or("", |(b, _)| b);
        let info = format!("{base}/camera_info");
        let conn = self
            .bag
            .connections()
            .iter()
            .position(|c| c.topic == info && c.msgtype == CAMERA_INFO);
        let tree = super::tf::Tree::of(self.bag.as_ref())?;
        let pose = tree.pose(&cf, &df, self.stamps[0]);
        let (conn, m) = match (conn, pose) {
            (Some(conn), Ok(m)) => (conn, m),
            (None, _) => {
                let why = format!("there is no sensor_msgs/CameraInfo {info} for the depth camera");
                return self.unregistered(&why, &cf, &df, w, h);
            }
            (_, Err(_)) if tree.is_empty() => {
                let why = "the recording has no /tf or /tf_static to place the depth camera in the colour camera's frame";
                return self.unregistered(why, &cf, &df, w, h);
            }
            (_, Err(e)) => {
                let why = format!("/tf has no transform between them ({e})");
                return self.unregistered(&why, &cf, &df, w, h);
            }
        };
        let depth = self.depth_camera(&info, conn)?;
        let colour = self.intrinsics_from(o, w, h)?;
        self.register = Some(super::realsense::Registration {
            depth,
            colour,
            depth_to_colour: m,
        });
        self.notes.push(format!(
            "depth ({}, frame {df}, {}x{}) registered to the colour camera ({}, frame {cf}, {w}x{h}) with {info} and /tf: nearest depth per colour pixel",
            self.choice.depth, depth.width, depth.height, self.choice.rgb
        ));
        Ok(Some(colour))
    }

    /// Depth in frame `df` that cannot be registered to the colour camera
    /// (in `cf`) for the reason `why`: used as it is when it has the
    /// colour's size (with a note), else refused.
    fn unregistered(
        &mut self,
        why: &str,
        cf: &str,
        df: &str,
        w: u32,
        h: u32,
    ) -> Result<Option<Intrinsics>> {
        let d = self.depth(0)?;
        if (d.width, d.height) != (w, h) {
            return Err(DataError::invalid(
                self.bag.path(),
                format!(
                    "colour ({}, frame {cf}) is {w}x{h} but depth ({}, frame {df}) is {}x{}, and it cannot be registered: {why}; record the registered stream (for example aligned_depth_to_color) or give it with --depth-topic",
                    self.choice.rgb, self.choice.depth, d.width, d.height
                ),
            ));
        }
        self.notes.push(format!(
            "depth is in frame {df} and colour in {cf}, but {why}: depth is used as if registered to the colour camera"
        ));
        Ok(None)
    }

    /// The depth camera's intrinsics from the first message of `info`
    /// (connection `conn`), for registration.
    fn depth_camera(&self, info: &str, conn: usize) -> Result<Intrinsics> {
        let path = self.bag.path();
        let m = *self
            .bag
            .messages()
            .iter()
            .find(|m| m.conn == conn)
            .ok_or_else(|| DataError::invalid(path, format!("{info}: no messages")))?;
        let bytes = self.bag.read(&m)?;
        let ci = msg::camera_info(&bytes, ser(self.bag.as_ref(), conn)?)
            .map_err(|e| DataError::invalid(path, format!("topic {info}: {e}")))?;
        let [fx, _, cx, _, fy, cy, ..] = ci.k;
        if !(fx > 0.0 && fy > 0.0 && ci.width > 0 && ci.height > 0) {
            return Err(DataError::invalid(
                path,
                format!("topic {info}: K has fx {fx}, fy {fy} for {}x{} frames; the depth camera cannot be registered", ci.width, ci.height),
            ));
        }
        Ok(Intrinsics {
            fx,
            fy,
            cx,
            cy,
            width: ci.width,
            height: ci.height,
        })
    }

    fn intrinsics_from(&mut self, o: &BagOptions, w: u32, h: u32) -> Result<Intrinsics> {
        if let Some([fx, fy, cx, cy]) = o.intrinsics {
            return Ok(Intrinsics {
                fx,
                fy,
                cx,
                cy,
                width: w,
                height: h,
            });
        }
        let Some(topic) = self.choice.info.clone() else {
            return Err(DataError::invalid(
                self.bag.path(),
                "no sensor_msgs/CameraInfo in the recording: give the colour camera's intrinsics with --intrinsics fx,fy,cx,cy",
            ));
        };
        let conn = self
            .bag
            .connections()
            .iter()
            .position(|c| c.topic == topic)
            .unwrap_or(0);
        let s = ser(self.bag.as_ref(), conn)?;
        let m = *self
            .bag
            .messages()
            .iter()
            .find(|m| m.conn == conn)
            .ok_or_else(|| {
                DataError::invalid(
                    self.bag.path(),
                    format!(
                        "{topic}: no messages; give the intrinsics with --intrinsics fx,fy,cx,cy"
                    ),
                )
            })?;
        let bytes = self.bag.read(&m)?;
        let ci = msg::camera_info(&bytes, s)
            .map_err(|e| DataError::invalid(self.bag.path(), format!("topic {topic}: {e}")))?;
        let cam = camera_of(&ci, &topic, w, h, "recorded")
            .map_err(|e| DataError::invalid(self.bag.path(), e))?;
        self.notes.extend(cam.notes);
        self.remap = cam.remap;
        let k = cam.intrinsics;
        Ok(k)
    }

    pub fn bag(&self) -> &dyn Bag {
        self.bag.as_ref()
    }

    fn frame(&self, t: u32) -> Result<&(MsgRef, MsgRef)> {
        self.frames.get(t as usize).ok_or_else(|| {
            DataError::invalid(
                self.bag.path(),
                format!("frame {t}: the recording has {} frames", self.frames.len()),
            )
        })
    }

    fn bad(&self, topic: &str, t: u32, e: String) -> DataError {
        DataError::invalid(self.bag.path(), format!("topic {topic}, frame {t}: {e}"))
    }
}

impl Video for BagVideo {
    fn id(&self) -> &str {
        &self.id
    }
    fn num_frames(&self) -> u32 {
        self.frames.len() as u32
    }
    fn size(&self) -> (u32, u32) {
        (self.intrinsics.height, self.intrinsics.width)
    }
    fn fps(&self) -> Option<f64> {
        self.fps
    }
    fn rgb(&self, t: u32) -> Result<RgbImage> {
        let (m, _) = *self.frame(t)?;
        let s = ser(self.bag.as_ref(), m.conn)?;
        let bytes = self.bag.read(&m)?;
        let topic = &self.choice.rgb;
        let img = if self.rgb_compressed {
            let c = msg::compressed_image(&bytes, s).map_err(|e| self.bad(topic, t, e))?;
            images::compressed_colour(&c)
        } else {
            let i = msg::image(&bytes, s).map_err(|e| self.bad(topic, t, e))?;
            images::colour(&i)
        }
        .map_err(|e| self.bad(topic, t, e))?;
        let img = match &self.remap {
            Some(r) if img.dimensions() == (r.width, r.height) => r.rgb(&img),
            _ => img,
        };
        if self.intrinsics.width > 0
            && img.dimensions() != (self.intrinsics.width, self.intrinsics.height)
        {
            return Err(self.bad(
                topic,
                t,
                format!(
                    "{}x{} where the first frame was {}x{}",
                    img.width(),
                    img.height(),
                    self.intrinsics.width,
                    self.intrinsics.height
                ),
            ));
        }
        Ok(img)
    }
    fn depth(&self, t: u32) -> Result<DepthMap> {
        let (_, m) = *self.frame(t)?;
        let s = ser(self.bag.as_ref(), m.conn)?;
        let bytes = self.bag.read(&m)?;
        let topic = &self.choice.depth;
        let d = if self.depth_compressed {
            let c = msg::compressed_image(&bytes, s).map_err(|e| self.bad(topic, t, e))?;
            images::compressed_depth(&c, self.depth_unit)
        } else {
            let i = msg::image(&bytes, s).map_err(|e| self.bad(topic, t, e))?;
            images::depth(&i, self.depth_unit)
        }
        .map_err(|e| self.bad(topic, t, e))?;
        let d = match &self.register {
            Some(r) => r.apply(&d).map_err(|e| self.bad(topic, t, e))?,
            None => d,
        };
        let d = match &self.remap {
            Some(r) if (d.width, d.height) == (r.width, r.height) => r.depth(&d),
            _ => d,
        };
        if self.intrinsics.width > 0
            && (d.width, d.height) != (self.intrinsics.width, self.intrinsics.height)
        {
            return Err(self.bad(
                topic,
                t,
                format!(
                    "{}x{} depth where the colour frames are {}x{}",
                    d.width, d.height, self.intrinsics.width, self.intrinsics.height
                ),
            ));
        }
        Ok(d)
    }
    fn camera(&self, t: u32) -> Result<Camera> {
        self.frame(t)?;
        Ok(Camera {
            intrinsics: self.intrinsics,
            camera_to_world: self
                .poses
                .get(t as usize)
                .copied()
                .unwrap_or(psg4d_geometry::IDENTITY),
        })
    }
    /// The header stamp of frame `t`'s colour image.
    fn stamp_ns(&self, t: u32) -> Option<i64> {
        self.stamps.get(t as usize).copied()
    }
    fn panoptic(&self, t: u32) -> Result<PanopticMap> {
        Err(DataError::invalid(
            self.bag.path(),
            format!("frame {t}: a recording has no ground-truth panoptic maps"),
        ))
    }
}
