//! Live ROS 2 for psg4d, with no ROS installation: a DDS participant
//! (RustDDS, a pure-Rust implementation of DDS and RTPS) that subscribes
//! to a camera's colour, depth and `CameraInfo` topics and publishes
//! psg4d's results, all under ROS 2's naming rules: topic `/a/b` is the
//! DDS topic `rt/a/b`, type `pkg/msg/Name` is `pkg::msg::dds_::Name_`,
//! and messages are CDR with the 4-byte encapsulation header.
//!
//! Messages cross this crate as raw CDR bytes ([`Raw`]); decoding and
//! encoding are `psg4d-data`'s (`ros::msg`, `ros::images`,
//! `ros::mcap_write::cdr`), the same code that reads and writes
//! recordings, so a live frame and a recorded one take one path.
//!
//! - [`live`]: the subscriber, the stamp pairing (newest frame wins, every
//!   drop counted) and [`live::LiveVideo`], a `Video` of the current frame;
//! - [`publish`]: the writers of `/psg4d/*`.

pub mod live;
pub mod publish;

use bytes::Bytes;
use rustdds::no_key::{Decode, DefaultDecoder, DeserializerAdapter, SerializerAdapter};
use rustdds::policy::{Durability, History, Reliability, ResourceLimits};
use rustdds::{DomainParticipant, QosPolicies, QosPolicyBuilder, RepresentationIdentifier};

/// What went wrong, with the topic or option it concerns.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error("DDS: {0}")]
    Dds(String),
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Data(#[from] psg4d_data::DataError),
}

pub type Result<T> = std::result::Result<T, Ros2Error>;

fn dds<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> Ros2Error + '_ {
    move |e| Ros2Error::Dds(format!("{what}: {e:?}"))
}

/// One serialised message: the CDR encapsulation header, then the body.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Raw(pub Vec<u8>);

/// Raw bytes in and out (no serde): RustDDS hands over the body and its
/// representation id, and [`RawAdapter`] puts the 4-byte header back.
pub struct RawAdapter;

#[derive(Debug)]
pub struct RawError(String);

impl std::fmt::Display for RawError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for RawError {}

#[derive(Clone)]
pub struct RawDecoder;

impl Decode<'_, Raw> for RawDecoder {
    type Error = RawError;
    fn decode_bytes(
        self,
        b: &[u8],
        enc: RepresentationIdentifier,
    ) -> std::result::Result<Raw, RawError> {
        let mut v = Vec::with_capacity(b.len() + 4);
        v.extend_from_slice(&enc.to_bytes());
        v.extend_from_slice(&[0, 0]);
        v.extend_from_slice(b);
        Ok(Raw(v))
    }
}

impl DeserializerAdapter<Raw> for RawAdapter {
    type Error = RawError;
    type Decoded = Raw;
    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &[
            RepresentationIdentifier::CDR_LE,
            RepresentationIdentifier::CDR_BE,
        ]
    }
    fn transform_decoded(d: Raw) -> Raw {
        d
    }
}

impl DefaultDecoder<Raw> for RawAdapter {
    type Decoder = RawDecoder;
    const DECODER: RawDecoder = RawDecoder;
}

impl SerializerAdapter<Raw> for RawAdapter {
    type Error = RawError;
    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }
    fn to_bytes(v: &Raw) -> std::result::Result<Bytes, RawError> {
        match v.0.get(..2) {
            Some([0x00, 0x01]) => Ok(Bytes::copy_from_slice(&v.0[4..])),
            _ => Err(RawError(
                "psg4d writes little-endian CDR only (header 00 01 00 00)".into(),
            )),
        }
    }
}

/// ROS 2's DDS topic name of `topic` (`/a/b` → `rt/a/b`).
pub fn dds_topic(topic: &str) -> String {
    format!("rt/{}", topic.trim_start_matches('/'))
}

/// ROS 2's DDS type name of `msgtype` (`sensor_msgs/msg/Image` →
/// `sensor_msgs::msg::dds_::Image_`).
pub fn dds_type(msgtype: &str) -> String {
    let parts: Vec<&str> = msgtype.split('/').collect();
    match parts.as_slice() {
        [pkg, kind, name] => format!("{pkg}::{kind}::dds_::{name}_"),
        [pkg, name] => format!("{pkg}::msg::dds_::{name}_"),
        _ => msgtype.to_string(),
    }
}

/// A profile: `reliability`, the last `depth` samples, `durability`, and
/// a topic cache of no more than `depth` samples. Without that limit
/// RustDDS keeps up to 64 samples a topic whatever the depth (its default
/// `max_samples`): 64 colour and 64 depth images at 320×240, 24 MB held
/// for nothing. With it a live run's peak resident memory at 1 000 frames
/// went from 163 to 121 MiB (`tools/ros/bench_live.py`, docs/robots.md).
fn profile(reliability: Reliability, depth: i32, durability: Durability) -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(reliability)
        .history(History::KeepLast { depth })
        .resource_limits(ResourceLimits {
            max_samples: depth,
            max_instances: depth,
            max_samples_per_instance: depth,
        })
        .durability(durability)
        .build()
}

/// Reliable, blocking a writer at most 100 ms.
fn reliable() -> Reliability {
    Reliability::Reliable {
        max_blocking_time: rustdds::Duration::from_millis(100),
    }
}

/// ROS 2's sensor-data profile: best effort, the last 5, volatile.
pub fn sensor_qos() -> QosPolicies {
    profile(Reliability::BestEffort, 5, Durability::Volatile)
}

/// What `CameraInfo` is read with: best effort (which matches a driver's
/// reliable or latched writer too), the newest only, volatile.
pub fn camera_info_qos() -> QosPolicies {
    profile(Reliability::BestEffort, 1, Durability::Volatile)
}

/// Reliable, the last `depth`, volatile: ROS 2's default profile (with
/// depth 10); a reliable writer also serves best-effort readers.
pub fn reliable_qos(depth: i32) -> QosPolicies {
    profile(reliable(), depth, Durability::Volatile)
}

/// A latched topic: reliable, transient local, the last message only, so
/// a subscriber that joins late still gets it.
pub fn latched_qos() -> QosPolicies {
    profile(reliable(), 1, Durability::TransientLocal)
}

/// What `/tf` is read with: best effort (which also matches tf2's
/// reliable broadcasters), the last 100, volatile.
pub fn tf_qos() -> QosPolicies {
    profile(Reliability::BestEffort, 100, Durability::Volatile)
}

/// What `/tf_static` is read with: latched (reliable, transient local),
/// the last 100, so every static broadcaster's transforms sent before
/// psg4d started still arrive.
pub fn tf_static_qos() -> QosPolicies {
    profile(reliable(), 100, Durability::TransientLocal)
}

/// Below this, the kernel's default UDP receive buffer loses large images.
pub const SOCKET_BUFFER: u64 = 4 << 20;

/// A note when the kernel's default UDP receive buffer is small: RustDDS
/// opens its sockets with the default, and an image larger than the
/// buffer arriving while the receiver is busy is lost whole (at 320×240,
/// 35 % of colour frames with Linux's 208 KiB default; none with 4 MiB).
pub fn socket_buffer_note() -> Option<String> {
    let now: u64 = std::fs::read_to_string("/proc/sys/net/core/rmem_default")
        .ok()?
        .trim()
        .parse()
        .ok()?;
    (now < SOCKET_BUFFER).then(|| {
        format!(
            "the kernel's default socket receive buffer is {} KiB, so large images can be lost in bursts; raise it as for any DDS with large messages: sudo sysctl -w net.core.rmem_max={SOCKET_BUFFER} net.core.rmem_default={SOCKET_BUFFER}",
            now / 1024
        )
    })
}

/// A DDS participant in one ROS 2 domain.
pub struct Node {
    dp: DomainParticipant,
    sub: rustdds::Subscriber,
    publ: rustdds::Publisher,
    pub domain: u16,
}

pub type RawReader = rustdds::no_key::DataReader<Raw, RawAdapter>;
pub type RawWriter = rustdds::no_key::DataWriter<Raw, RawAdapter>;

impl Node {
    /// Joins `domain` (ROS 2's `ROS_DOMAIN_ID`, 0 by default).
    pub fn new(domain: u16) -> Result<Self> {
        if domain > 232 {
            return Err(Ros2Error::Input(format!(
                "--domain: expected a ROS 2 domain id 0..=232, got {domain}"
            )));
        }
        let dp = DomainParticipant::new(domain).map_err(dds("joining the domain"))?;
        let qos = QosPolicyBuilder::new().build();
        let sub = dp.create_subscriber(&qos).map_err(dds("a subscriber"))?;
        let publ = dp.create_publisher(&qos).map_err(dds("a publisher"))?;
        Ok(Node {
            dp,
            sub,
            publ,
            domain,
        })
    }

    /// The domain from `ROS_DOMAIN_ID`, else 0.
    pub fn domain_from_env() -> Result<u16> {
        match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) if !v.trim().is_empty() => v.trim().parse().map_err(|_| {
                Ros2Error::Input(format!(
                    "ROS_DOMAIN_ID: expected a domain id 0..=232, got {v:?}"
                ))
            }),
            _ => Ok(0),
        }
    }

    fn topic(&self, topic: &str, msgtype: &str, qos: &QosPolicies) -> Result<rustdds::Topic> {
        self.dp
            .create_topic(
                dds_topic(topic),
                dds_type(msgtype),
                qos,
                rustdds::TopicKind::NoKey,
            )
            .map_err(dds(topic))
    }

    /// A reader of `topic`'s raw messages.
    pub fn reader(&self, topic: &str, msgtype: &str, qos: &QosPolicies) -> Result<RawReader> {
        let t = self.topic(topic, msgtype, qos)?;
        self.sub
            .create_datareader_no_key::<Raw, RawAdapter>(&t, Some(qos.clone()))
            .map_err(dds(topic))
    }

    /// A writer of raw messages on `topic`.
    pub fn writer(&self, topic: &str, msgtype: &str, qos: &QosPolicies) -> Result<RawWriter> {
        let t = self.topic(topic, msgtype, qos)?;
        self.publ
            .create_datawriter_no_key::<Raw, RawAdapter>(&t, Some(qos.clone()))
            .map_err(dds(topic))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_names_map_to_dds_names() {
        assert_eq!(
            dds_topic("/camera/color/image_raw"),
            "rt/camera/color/image_raw"
        );
        assert_eq!(dds_topic("psg4d/action"), "rt/psg4d/action");
        assert_eq!(
            dds_type("sensor_msgs/msg/Image"),
            "sensor_msgs::msg::dds_::Image_"
        );
        assert_eq!(
            dds_type("visualization_msgs/msg/MarkerArray"),
            "visualization_msgs::msg::dds_::MarkerArray_"
        );
        assert_eq!(dds_type("std_msgs/String"), "std_msgs::msg::dds_::String_");
    }

    #[test]
    fn raw_bytes_keep_their_header_both_ways() {
        let body = [7u8, 0, 0, 0, 1, 2, 3];
        let got = RawDecoder
            .decode_bytes(&body, RepresentationIdentifier::CDR_LE)
            .unwrap();
        assert_eq!(got.0, [0, 1, 0, 0, 7, 0, 0, 0, 1, 2, 3]);
        assert_eq!(&RawAdapter::to_bytes(&got).unwrap()[..], &body);
        let be = RawDecoder
            .decode_bytes(&body, RepresentationIdentifier::CDR_BE)
            .unwrap();
        assert_eq!(&be.0[..4], &[0, 0, 0, 0]);
        assert_eq!(
            RawAdapter::to_bytes(&be).unwrap_err().to_string(),
            "psg4d writes little-endian CDR only (header 00 01 00 00)"
        );
    }
}
