//! The messages psg4d reads, decoded from ROS 2's CDR or ROS 1's
//! serialisation: `std_msgs/Header`, `sensor_msgs/Image`,
//! `sensor_msgs/CompressedImage` and `sensor_msgs/CameraInfo`. Both are
//! little-endian field by field in declaration order; CDR aligns each
//! primitive to its size (relative to the end of its 4-byte encapsulation
//! header) and ends strings with a NUL counted in their length, ROS 1 does
//! neither and puts a `seq` before the header's stamp.

use super::Serialization;

/// A decoding error: which field, and what was wrong.
pub type MsgResult<T> = std::result::Result<T, String>;

/// A cursor over one serialised message.
pub struct De<'a> {
    b: &'a [u8],
    pos: usize,
    base: usize,
    cdr: bool,
}

impl<'a> De<'a> {
    /// Starts after CDR's encapsulation header (little-endian CDR only).
    pub fn new(b: &'a [u8], s: Serialization) -> MsgResult<Self> {
        match s {
            Serialization::Ros1 => Ok(De {
                b,
                pos: 0,
                base: 0,
                cdr: false,
            }),
            Serialization::Cdr => {
                let head = b.get(..4).ok_or("shorter than CDR's 4-byte header")?;
                match head[1] {
                    0x01 | 0x03 => {}
                    0x00 | 0x02 => return Err("big-endian CDR, which psg4d does not read".into()),
                    k => return Err(format!("CDR representation 0x{k:02x}; expected CDR_LE")),
                }
                Ok(De {
                    b,
                    pos: 4,
                    base: 4,
                    cdr: true,
                })
            }
        }
    }

    fn align(&mut self, n: usize) {
        if self.cdr {
            let rel = self.pos - self.base;
            self.pos = self.base + rel.div_ceil(n) * n;
        }
    }

    fn take(&mut self, n: usize, what: &str) -> MsgResult<&'a [u8]> {
        let left = self.b.len().saturating_sub(self.pos);
        if left < n {
            return Err(format!(
                "{what}: needs {n} bytes at byte {} but the message has {left} left",
                self.pos
            ));
        }
        let s = &self.b[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    pub fn u8(&mut self, what: &str) -> MsgResult<u8> {
        Ok(self.take(1, what)?[0])
    }
    pub fn u32(&mut self, what: &str) -> MsgResult<u32> {
        self.align(4);
        Ok(u32::from_le_bytes(
            self.take(4, what)?.try_into().unwrap_or([0; 4]),
        ))
    }
    pub fn i32(&mut self, what: &str) -> MsgResult<i32> {
        Ok(self.u32(what)? as i32)
    }
    pub fn f32(&mut self, what: &str) -> MsgResult<f32> {
        self.align(4);
        Ok(f32::from_le_bytes(
            self.take(4, what)?.try_into().unwrap_or([0; 4]),
        ))
    }
    pub fn f64(&mut self, what: &str) -> MsgResult<f64> {
        self.align(8);
        Ok(f64::from_le_bytes(
            self.take(8, what)?.try_into().unwrap_or([0; 8]),
        ))
    }
    pub fn string(&mut self, what: &str) -> MsgResult<String> {
        let n = self.u32(what)? as usize;
        let mut s = self.take(n, what)?;
        if self.cdr {
            s = s.strip_suffix(&[0]).unwrap_or(s);
        }
        String::from_utf8(s.to_vec()).map_err(|_| format!("{what}: not UTF-8"))
    }
    /// A `uint8[]`: its length, then the bytes (borrowed).
    pub fn bytes(&mut self, what: &str) -> MsgResult<&'a [u8]> {
        let n = self.u32(what)? as usize;
        self.take(n, what)
    }
    pub fn f64_seq(&mut self, what: &str) -> MsgResult<Vec<f64>> {
        let n = self.u32(what)? as usize;
        if n > self.b.len() / 8 {
            return Err(format!("{what}: {n} numbers cannot fit in the message"));
        }
        (0..n).map(|_| self.f64(what)).collect()
    }
    pub fn f64_array<const N: usize>(&mut self, what: &str) -> MsgResult<[f64; N]> {
        let mut a = [0.0; N];
        for x in &mut a {
            *x = self.f64(what)?;
        }
        Ok(a)
    }
}

/// `std_msgs/Header`: the stamp in nanoseconds and the frame id.
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    pub stamp_ns: i64,
    pub frame_id: String,
}

pub fn header(d: &mut De) -> MsgResult<Header> {
    if !d.cdr {
        d.u32("header.seq")?;
    }
    let sec = d.i32("header.stamp.sec")? as i64;
    let nsec = d.u32("header.stamp.nanosec")? as i64;
    let frame_id = d.string("header.frame_id")?;
    let sec = if d.cdr { sec } else { sec as u32 as i64 };
    Ok(Header {
        stamp_ns: sec * 1_000_000_000 + nsec,
        frame_id,
    })
}

/// `sensor_msgs/Image`.
#[derive(Debug, Clone, PartialEq)]
pub struct Image<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: bool,
    pub step: u32,
    pub data: &'a [u8],
}

pub fn image<'a>(b: &'a [u8], s: Serialization) -> MsgResult<Image<'a>> {
    let mut d = De::new(b, s)?;
    Ok(Image {
        header: header(&mut d)?,
        height: d.u32("height")?,
        width: d.u32("width")?,
        encoding: d.string("encoding")?,
        is_bigendian: d.u8("is_bigendian")? != 0,
        step: d.u32("step")?,
        data: d.bytes("data")?,
    })
}

/// `sensor_msgs/CompressedImage`.
#[derive(Debug, Clone, PartialEq)]
pub struct CompressedImage<'a> {
    pub header: Header,
    pub format: String,
    pub data: &'a [u8],
}

pub fn compressed_image<'a>(b: &'a [u8], s: Serialization) -> MsgResult<CompressedImage<'a>> {
    let mut d = De::new(b, s)?;
    Ok(CompressedImage {
        header: header(&mut d)?,
        format: d.string("format")?,
        data: d.bytes("data")?,
    })
}

/// `sensor_msgs/CameraInfo` (the fields psg4d uses).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
}

pub fn camera_info(b: &[u8], s: Serialization) -> MsgResult<CameraInfo> {
    let mut d = De::new(b, s)?;
    Ok(CameraInfo {
        header: header(&mut d)?,
        height: d.u32("height")?,
        width: d.u32("width")?,
        distortion_model: d.string("distortion_model")?,
        d: d.f64_seq("d")?,
        k: d.f64_array("k")?,
        r: d.f64_array("r")?,
        p: d.f64_array("p")?,
    })
}

/// One `geometry_msgs/TransformStamped` of a `tf2_msgs/TFMessage`: the
/// pose of `child` in `parent` (`p_parent = R(q) p_child + t`).
#[derive(Debug, Clone, PartialEq)]
pub struct Transform {
    pub stamp_ns: i64,
    pub parent: String,
    pub child: String,
    pub t: [f64; 3],
    /// `x, y, z, w`.
    pub q: [f64; 4],
}

/// `tf2_msgs/TFMessage` (ROS 1's `tf/tfMessage` has the same layout).
pub fn tf_message(b: &[u8], s: Serialization) -> MsgResult<Vec<Transform>> {
    let mut d = De::new(b, s)?;
    let n = d.u32("transforms")? as usize;
    if n > b.len() / 16 {
        return Err(format!("transforms: {n} cannot fit in the message"));
    }
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let h = header(&mut d)?;
        let child = d.string("child_frame_id")?;
        let t = d.f64_array::<3>("transform.translation")?;
        let q = d.f64_array::<4>("transform.rotation")?;
        out.push(Transform {
            stamp_ns: h.stamp_ns,
            parent: h.frame_id,
            child,
            t,
            q,
        });
    }
    Ok(out)
}

/// Message types by their ROS 2 names.
pub const IMAGE: &str = "sensor_msgs/msg/Image";
pub const COMPRESSED_IMAGE: &str = "sensor_msgs/msg/CompressedImage";
pub const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
