//! Writing MCAP with the `ros2` profile and CDR messages, so that `ros2 bag
//! play` (with the MCAP storage plugin), Foxglove and `rosbags` open what
//! psg4d wrote: a header, one schema per message type (its `ros2msg`
//! definition), one channel per topic, the messages in time order, then
//! `DataEnd` and a footer. The file is unindexed, and readers scan it. It
//! is written to a temporary file that is renamed into place when
//! finished, so a crash never leaves a half file under the final name.

use crate::error::{DataError, Result};
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The `ros2msg` definitions of the types psg4d writes (the public ROS 2
/// interfaces, with their dependencies after `MSG:` separators, as
/// rosbag2 stores them).
const TIME: &str = "int32 sec\nuint32 nanosec";
const HEADER: &str = "builtin_interfaces/Time stamp\nstring frame_id";
const SEP: &str =
    "\n================================================================================\n";

fn definition(msgtype: &str) -> Option<String> {
    Some(match msgtype {
        "std_msgs/msg/String" => "string data".to_string(),
        "sensor_msgs/msg/Image" => format!(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data{SEP}MSG: std_msgs/Header\n{HEADER}{SEP}MSG: builtin_interfaces/Time\n{TIME}"
        ),
        "sensor_msgs/msg/CameraInfo" => format!(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi{SEP}MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify{SEP}MSG: std_msgs/Header\n{HEADER}{SEP}MSG: builtin_interfaces/Time\n{TIME}"
        ),
        "visualization_msgs/msg/MarkerArray" => format!(
            "visualization_msgs/Marker[] markers{SEP}MSG: visualization_msgs/Marker\n{MARKER}{SEP}MSG: std_msgs/Header\n{HEADER}{SEP}MSG: builtin_interfaces/Time\n{TIME}{SEP}MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation{SEP}MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z{SEP}MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1{SEP}MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z{SEP}MSG: std_msgs/ColorRGBA\nfloat32 r\nfloat32 g\nfloat32 b\nfloat32 a{SEP}MSG: builtin_interfaces/Duration\nint32 sec\nuint32 nanosec{SEP}MSG: sensor_msgs/CompressedImage\nstd_msgs/Header header\nstring format\nuint8[] data{SEP}MSG: visualization_msgs/UVCoordinate\nfloat32 u\nfloat32 v{SEP}MSG: visualization_msgs/MeshFile\nstring filename\nuint8[] data"
        ),
        "geometry_msgs/msg/PoseStamped" => format!(
            "std_msgs/Header header\ngeometry_msgs/Pose pose{SEP}MSG: std_msgs/Header\n{HEADER}{SEP}MSG: builtin_interfaces/Time\n{TIME}{SEP}MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation{SEP}MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z{SEP}MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1"
        ),
        _ => return None,
    })
}

/// `visualization_msgs/Marker` as in ROS 2 Humble and later.
const MARKER: &str = "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\nint32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\nint32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\nint32 ARROW_STRIP=12\nint32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\nstd_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\ngeometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\nbuiltin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring texture_resource\nsensor_msgs/CompressedImage texture\nvisualization_msgs/UVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\nvisualization_msgs/MeshFile mesh_file\nbool mesh_use_embedded_materials";

/// An MCAP file being written.
pub struct McapWriter {
    path: PathBuf,
    tmp: PathBuf,
    w: std::io::BufWriter<std::fs::File>,
    schemas: HashMap<&'static str, u16>,
    channels: Vec<String>,
    last_time: u64,
    messages: u64,
}

fn record(w: &mut impl Write, op: u8, body: &[u8]) -> std::io::Result<()> {
    w.write_all(&[op])?;
    w.write_all(&(body.len() as u64).to_le_bytes())?;
    w.write_all(body)
}

fn string(b: &mut Vec<u8>, s: &str) {
    b.extend_from_slice(&(s.len() as u32).to_le_bytes());
    b.extend_from_slice(s.as_bytes());
}

impl McapWriter {
    /// Starts `path` (written as `path.tmp` until [`McapWriter::finish`]).
    pub fn create(path: &Path) -> Result<Self> {
        let tmp = path.with_extension("mcap.tmp");
        let f = std::fs::File::create(&tmp).map_err(|e| DataError::io(&tmp, e))?;
        let mut w = std::io::BufWriter::new(f);
        let mut head = Vec::new();
        string(&mut head, "ros2");
        string(&mut head, "psg4d");
        w.write_all(super::mcap::MAGIC)
            .and_then(|_| record(&mut w, 0x01, &head))
            .map_err(|e| DataError::io(&tmp, e))?;
        Ok(McapWriter {
            path: path.to_path_buf(),
            tmp,
            w,
            schemas: HashMap::new(),
            channels: Vec::new(),
            last_time: 0,
            messages: 0,
        })
    }

    /// A channel for `topic` of `msgtype` (one of the types above), CDR.
    pub fn channel(&mut self, topic: &str, msgtype: &'static str) -> Result<u16> {
        let def = definition(msgtype).ok_or_else(|| {
            DataError::invalid(&self.path, format!("psg4d cannot write {msgtype} messages"))
        })?;
        let schema = match self.schemas.get(msgtype) {
            Some(&id) => id,
            None => {
                let id = self.schemas.len() as u16 + 1;
                let mut b = id.to_le_bytes().to_vec();
                string(&mut b, msgtype);
                string(&mut b, "ros2msg");
                string(&mut b, &def);
                record(&mut self.w, 0x03, &b).map_err(|e| DataError::io(&self.tmp, e))?;
                self.schemas.insert(msgtype, id);
                id
            }
        };
        let id = self.channels.len() as u16;
        let mut b = id.to_le_bytes().to_vec();
        b.extend_from_slice(&schema.to_le_bytes());
        string(&mut b, topic);
        string(&mut b, "cdr");
        // Metadata: the offered QoS profiles rosbag2 records (none given).
        let mut meta = Vec::new();
        string(&mut meta, "offered_qos_profiles");
        string(&mut meta, "");
        b.extend_from_slice(&(meta.len() as u32).to_le_bytes());
        b.extend_from_slice(&meta);
        record(&mut self.w, 0x04, &b).map_err(|e| DataError::io(&self.tmp, e))?;
        self.channels.push(topic.to_string());
        Ok(id)
    }

    /// One message at `time_ns` (log and publish time); times must not go
    /// backwards (readers of unindexed files expect time order).
    pub fn message(&mut self, channel: u16, time_ns: u64, data: &[u8]) -> Result<()> {
        if channel as usize >= self.channels.len() {
            return Err(DataError::invalid(
                &self.path,
                format!("no channel {channel}"),
            ));
        }
        if time_ns < self.last_time {
            return Err(DataError::invalid(
                &self.path,
                format!(
                    "a message at {time_ns} ns on {} after one at {} ns: times must not go backwards",
                    self.channels[channel as usize], self.last_time
                ),
            ));
        }
        self.last_time = time_ns;
        let mut b = Vec::with_capacity(22 + data.len());
        b.extend_from_slice(&channel.to_le_bytes());
        b.extend_from_slice(&(self.messages as u32).to_le_bytes());
        b.extend_from_slice(&time_ns.to_le_bytes());
        b.extend_from_slice(&time_ns.to_le_bytes());
        b.extend_from_slice(data);
        record(&mut self.w, 0x05, &b).map_err(|e| DataError::io(&self.tmp, e))?;
        self.messages += 1;
        Ok(())
    }

    /// `DataEnd`, the footer (no summary), the closing magic; then the
    /// rename. Returns the number of messages.
    pub fn finish(mut self) -> Result<u64> {
        let io = |e| DataError::io(&self.tmp, e);
        record(&mut self.w, 0x0f, &0u32.to_le_bytes()).map_err(io)?;
        let mut footer = Vec::new();
        footer.extend_from_slice(&0u64.to_le_bytes());
        footer.extend_from_slice(&0u64.to_le_bytes());
        footer.extend_from_slice(&0u32.to_le_bytes());
        record(&mut self.w, 0x02, &footer).map_err(io)?;
        self.w.write_all(super::mcap::MAGIC).map_err(io)?;
        let f = self
            .w
            .into_inner()
            .map_err(|e| DataError::io(&self.tmp, e.into_error()))?;
        f.sync_all().map_err(|e| DataError::io(&self.tmp, e))?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| DataError::io(&self.path, e))?;
        Ok(self.messages)
    }
}

/// CDR (little-endian) encodings of the messages psg4d writes.
pub mod cdr {
    struct Ser(Vec<u8>);

    impl Ser {
        fn new() -> Self {
            Ser(vec![0x00, 0x01, 0x00, 0x00])
        }
        fn align(&mut self, n: usize) {
            while !(self.0.len() - 4).is_multiple_of(n) {
                self.0.push(0);
            }
        }
        fn u32(&mut self, v: u32) {
            self.align(4);
            self.0.extend_from_slice(&v.to_le_bytes());
        }
        fn string(&mut self, s: &str) {
            self.u32(s.len() as u32 + 1);
            self.0.extend_from_slice(s.as_bytes());
            self.0.push(0);
        }
        fn header(&mut self, stamp_ns: i64, frame_id: &str) {
            self.u32(stamp_ns.div_euclid(1_000_000_000) as i32 as u32);
            self.u32(stamp_ns.rem_euclid(1_000_000_000) as u32);
            self.string(frame_id);
        }
    }

    /// `sensor_msgs/Image`, rows of `step` bytes, little-endian.
    pub fn image(
        stamp_ns: i64,
        frame_id: &str,
        width: u32,
        height: u32,
        encoding: &str,
        step: u32,
        data: &[u8],
    ) -> Vec<u8> {
        let mut s = Ser::new();
        s.header(stamp_ns, frame_id);
        s.u32(height);
        s.u32(width);
        s.string(encoding);
        s.0.push(0);
        s.u32(step);
        s.u32(data.len() as u32);
        s.0.extend_from_slice(data);
        s.0
    }

    /// `sensor_msgs/CameraInfo` of a pinhole camera without distortion.
    pub fn camera_info(stamp_ns: i64, frame_id: &str, k: &psg4d_geometry::Intrinsics) -> Vec<u8> {
        let mut s = Ser::new();
        s.header(stamp_ns, frame_id);
        s.u32(k.height);
        s.u32(k.width);
        s.string("plumb_bob");
        s.u32(5);
        let f64s = |s: &mut Ser, v: &[f64]| {
            s.align(8);
            for x in v {
                s.0.extend_from_slice(&x.to_le_bytes());
            }
        };
        f64s(&mut s, &[0.0; 5]);
        f64s(&mut s, &[k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0]);
        f64s(&mut s, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        f64s(
            &mut s,
            &[
                k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
        );
        s.u32(0);
        s.u32(0);
        for _ in 0..4 {
            s.u32(0);
        }
        s.0.push(0);
        s.0
    }

    /// `geometry_msgs/PoseStamped`: a position and a quaternion `x, y, z, w`.
    pub fn pose_stamped(stamp_ns: i64, frame_id: &str, position: [f64; 3], q: [f64; 4]) -> Vec<u8> {
        let mut s = Ser::new();
        s.header(stamp_ns, frame_id);
        s.align(8);
        for v in position.iter().chain(&q) {
            s.0.extend_from_slice(&v.to_le_bytes());
        }
        s.0
    }

    /// `std_msgs/String`.
    pub fn string(text: &str) -> Vec<u8> {
        let mut s = Ser::new();
        s.string(text);
        s.0
    }

    /// `visualization_msgs/Marker`'s `type` of a sphere.
    pub const SPHERE: i32 = 2;
    /// `visualization_msgs/Marker`'s `type` of text that faces the viewer.
    pub const TEXT_VIEW_FACING: i32 = 9;
    /// `visualization_msgs/Marker`'s `action`: add or replace.
    pub const ADD: i32 = 0;
    /// `visualization_msgs/Marker`'s `action`: remove every marker first.
    pub const DELETEALL: i32 = 3;

    /// One `visualization_msgs/Marker` (no points, texture or mesh).
    #[derive(Debug, Clone, PartialEq)]
    pub struct Marker {
        pub ns: String,
        pub id: i32,
        pub kind: i32,
        pub action: i32,
        pub position: [f64; 3],
        pub scale: [f64; 3],
        pub color: [f32; 4],
        pub text: String,
    }

    /// `visualization_msgs/MarkerArray`, every marker under one header.
    pub fn marker_array(stamp_ns: i64, frame_id: &str, markers: &[Marker]) -> Vec<u8> {
        let mut s = Ser::new();
        s.u32(markers.len() as u32);
        for m in markers {
            s.header(stamp_ns, frame_id);
            s.string(&m.ns);
            for v in [m.id, m.kind, m.action] {
                s.u32(v as u32);
            }
            s.align(8);
            for v in m
                .position
                .iter()
                .chain(&[0.0, 0.0, 0.0, 1.0])
                .chain(&m.scale)
            {
                s.0.extend_from_slice(&v.to_le_bytes());
            }
            for v in m.color {
                s.0.extend_from_slice(&v.to_le_bytes());
            }
            s.u32(0); // lifetime: forever (the next array's DELETEALL clears it)
            s.u32(0);
            s.0.push(0); // frame_locked
            s.u32(0); // points
            s.u32(0); // colors
            s.string(""); // texture_resource
            s.header(0, ""); // texture: an empty CompressedImage
            s.string("");
            s.u32(0);
            s.u32(0); // uv_coordinates
            s.string(&m.text);
            s.string(""); // mesh_resource
            s.string(""); // mesh_file
            s.u32(0);
            s.0.push(0); // mesh_use_embedded_materials
        }
        s.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::{msg, Bag, Serialization};

    #[test]
    fn what_is_written_reads_back() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("out.mcap");
        let mut w = McapWriter::create(&p).unwrap();
        let img = w
            .channel("/psg4d/panoptic", "sensor_msgs/msg/Image")
            .unwrap();
        let txt = w
            .channel("/psg4d/scene_graph", "std_msgs/msg/String")
            .unwrap();
        let px: Vec<u8> = (0..12).collect();
        w.message(
            img,
            5_000_000_001,
            &cdr::image(5_000_000_001, "camera", 3, 2, "16UC1", 6, &px),
        )
        .unwrap();
        w.message(txt, 5_000_000_002, &cdr::string("{\"a\": 1}"))
            .unwrap();
        let e = w
            .message(txt, 5, &cdr::string("late"))
            .unwrap_err()
            .to_string();
        assert!(e.ends_with("a message at 5 ns on /psg4d/scene_graph after one at 5000000002 ns: times must not go backwards"), "{e}");
        assert!(!p.exists(), "the final name appears only when finished");
        assert_eq!(w.finish().unwrap(), 2);
        let b = crate::ros::mcap::open(&p).unwrap();
        assert_eq!(b.notes(), Vec::<String>::new());
        let c = b.connections();
        assert_eq!(
            (c[0].topic.as_str(), c[0].msgtype.as_str()),
            ("/psg4d/panoptic", "sensor_msgs/msg/Image")
        );
        assert_eq!(
            (c[1].topic.as_str(), c[1].msgtype.as_str()),
            ("/psg4d/scene_graph", "std_msgs/msg/String")
        );
        let m = b.messages();
        assert_eq!(m.len(), 2);
        assert_eq!(m[0].header_stamp, Some(5_000_000_001));
        let bytes = b.read(&m[0]).unwrap();
        let i = msg::image(&bytes, Serialization::Cdr).unwrap();
        assert_eq!(
            (i.width, i.height, i.step, i.encoding.as_str()),
            (3, 2, 6, "16UC1")
        );
        assert_eq!(i.header.frame_id, "camera");
        assert_eq!(i.data, &px[..]);
        let s = b.read(&m[1]).unwrap();
        let mut de = msg::De::new(&s, Serialization::Cdr).unwrap();
        assert_eq!(de.string("data").unwrap(), "{\"a\": 1}");
    }
}
