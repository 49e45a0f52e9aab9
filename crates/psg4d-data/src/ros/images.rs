//! Image messages to psg4d's frames: colour to 8-bit RGB, depth to metres
//! (0 = no depth). Raw `sensor_msgs/Image` in the encodings RGB-D cameras
//! publish, honouring `step` (row padding) and `is_bigendian`;
//! `CompressedImage` as JPEG or PNG; and image_transport's
//! `compressedDepth` (a 12-byte header, then a 16-bit PNG of millimetres,
//! or of quantised inverse depth for `32FC1`).

use super::msg::{CompressedImage, Image};
use crate::frame::{DepthMap, RgbImage};

/// The encodings psg4d reads, as `doctor` lists them.
pub const COLOUR_ENCODINGS: [&str; 5] = ["rgb8", "bgr8", "rgba8", "bgra8", "mono8"];
pub const DEPTH_ENCODINGS: [&str; 3] = ["16UC1", "mono16", "32FC1"];

/// What an image stream carries, judged from one message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Colour,
    Depth,
    /// An encoding psg4d does not read.
    Unsupported,
}

pub fn kind_of_encoding(enc: &str) -> Kind {
    if COLOUR_ENCODINGS.contains(&enc) {
        Kind::Colour
    } else if DEPTH_ENCODINGS.contains(&enc) {
        Kind::Depth
    } else {
        Kind::Unsupported
    }
}

/// A `CompressedImage`'s kind from its `format` (`jpeg`, `png`,
/// `bgr8; jpeg compressed bgr8`, `16UC1; compressedDepth png`, …).
pub fn kind_of_format(format: &str) -> Kind {
    let f = format.to_ascii_lowercase();
    if f.contains("compresseddepth") {
        Kind::Depth
    } else if f.contains("jpeg") || f.contains("jpg") || f.contains("png") {
        Kind::Colour
    } else {
        Kind::Unsupported
    }
}

fn rows<'a>(img: &Image<'a>, bpp: usize) -> Result<impl Iterator<Item = &'a [u8]>, String> {
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    if w == 0 || h == 0 {
        return Err(format!("an empty {w}x{h} image"));
    }
    if step < w * bpp {
        return Err(format!(
            "step {step} is less than width {w} × {bpp} bytes per pixel of {}",
            img.encoding
        ));
    }
    let need = step * (h - 1) + w * bpp;
    if img.data.len() < need {
        return Err(format!(
            "{} bytes of data where {w}x{h} {} with step {step} needs {need}",
            img.data.len(),
            img.encoding
        ));
    }
    let data = img.data;
    Ok((0..h).map(move |y| &data[y * step..y * step + w * bpp]))
}

/// A raw colour image as RGB.
pub fn colour(img: &Image) -> Result<RgbImage, String> {
    let (order, bpp): ([usize; 3], usize) = match img.encoding.as_str() {
        "rgb8" => ([0, 1, 2], 3),
        "bgr8" => ([2, 1, 0], 3),
        "rgba8" => ([0, 1, 2], 4),
        "bgra8" => ([2, 1, 0], 4),
        "mono8" => ([0, 0, 0], 1),
        e => {
            return Err(format!(
                "encoding {e:?} is not a colour encoding psg4d reads; expected one of {}",
                COLOUR_ENCODINGS.join(", ")
            ))
        }
    };
    // The rows first: they check the data holds the declared size, so a
    // corrupt width or height is refused before anything is allocated.
    let rows = rows(img, bpp)?;
    let mut out = Vec::with_capacity(img.width as usize * img.height as usize * 3);
    for row in rows {
        for px in row.chunks_exact(bpp) {
            out.extend_from_slice(&[px[order[0]], px[order[1]], px[order[2]]]);
        }
    }
    RgbImage::from_raw(img.width, img.height, out).ok_or_else(|| "image size".to_string())
}

/// A raw depth image in metres; 16-bit values are multiplied by `unit`
/// (metres per count: 0.001 for millimetres).
pub fn depth(img: &Image, unit: f64) -> Result<DepthMap, String> {
    let float = match img.encoding.as_str() {
        "16UC1" | "mono16" => false,
        "32FC1" => true,
        e => {
            return Err(format!(
                "encoding {e:?} is not a depth encoding psg4d reads; expected one of {}",
                DEPTH_ENCODINGS.join(", ")
            ))
        }
    };
    let bpp = if float { 4 } else { 2 };
    // As for colour: the rows check the data's size before the allocation.
    let rows = rows(img, bpp)?;
    let mut metres = Vec::with_capacity(img.width as usize * img.height as usize);
    let unit = unit as f32;
    for row in rows {
        for px in row.chunks_exact(bpp) {
            metres.push(if float {
                let b = [px[0], px[1], px[2], px[3]];
                let v = if img.is_bigendian {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                };
                if v.is_finite() && v > 0.0 {
                    v
                } else {
                    0.0
                }
            } else {
                let v = if img.is_bigendian {
                    u16::from_be_bytes([px[0], px[1]])
                } else {
                    u16::from_le_bytes([px[0], px[1]])
                };
                v as f32 * unit
            });
        }
    }
    Ok(DepthMap {
        width: img.width,
        height: img.height,
        metres,
    })
}

/// A JPEG or PNG `CompressedImage` as RGB.
pub fn compressed_colour(img: &CompressedImage) -> Result<RgbImage, String> {
    let mut dec = image::ImageReader::new(std::io::Cursor::new(img.data))
        .with_guessed_format()
        .map_err(|e| format!("format {:?}: {e}", img.format))?;
    dec.limits(frame_limits());
    let im = dec
        .decode()
        .map_err(|e| format!("format {:?}: {e}", img.format))?;
    Ok(im.to_rgb8())
}

/// The size limits on a decoded frame (8192² pixels, 1 GiB).
fn frame_limits() -> image::Limits {
    let mut l = image::Limits::default();
    l.max_image_width = Some(8192);
    l.max_image_height = Some(8192);
    l.max_alloc = Some(1 << 30);
    l
}

/// image_transport's `compressedDepth`: `format` is
/// `"<encoding>; compressedDepth[ png]"`; the data a 12-byte header
/// (`int32` format, two `float32` quantisation parameters), then a 16-bit
/// PNG: millimetres for `16UC1` (times `unit`), inverse depth for `32FC1`
/// (`depth = a / (v − b)`, 0 where `v` is 0).
pub fn compressed_depth(img: &CompressedImage, unit: f64) -> Result<DepthMap, String> {
    let f = img.format.to_ascii_lowercase();
    if f.contains("rvl") {
        return Err(format!(
            "format {:?}: RVL-coded compressedDepth is not supported yet; record with the png format",
            img.format
        ));
    }
    let enc = img
        .format
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_string();
    if img.data.len() < 12 {
        return Err(format!(
            "format {:?}: {} bytes, shorter than compressedDepth's 12-byte header",
            img.format,
            img.data.len()
        ));
    }
    let a = f32::from_le_bytes(img.data[4..8].try_into().unwrap_or([0; 4]));
    let b = f32::from_le_bytes(img.data[8..12].try_into().unwrap_or([0; 4]));
    let mut dec = image::ImageReader::with_format(
        std::io::Cursor::new(&img.data[12..]),
        image::ImageFormat::Png,
    );
    dec.limits(frame_limits());
    let im = dec
        .decode()
        .map_err(|e| format!("format {:?}: the PNG after the header: {e}", img.format))?;
    let im = match im {
        image::DynamicImage::ImageLuma16(i) => i,
        other => {
            return Err(format!(
                "format {:?}: the PNG is {:?}, expected 16-bit grey",
                img.format,
                other.color()
            ))
        }
    };
    let (w, h) = im.dimensions();
    let metres = match enc.as_str() {
        "16UC1" | "mono16" => im
            .as_raw()
            .iter()
            .map(|&v| v as f32 * unit as f32)
            .collect(),
        "32FC1" => im
            .as_raw()
            .iter()
            .map(|&v| {
                if v == 0 {
                    0.0
                } else {
                    let d = a / (v as f32 - b);
                    if d.is_finite() && d > 0.0 {
                        d
                    } else {
                        0.0
                    }
                }
            })
            .collect(),
        e => {
            return Err(format!(
                "format {:?}: depth encoding {e:?}; expected 16UC1 or 32FC1",
                img.format
            ))
        }
    };
    Ok(DepthMap {
        width: w,
        height: h,
        metres,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::msg::Header;

    fn img<'a>(enc: &str, w: u32, h: u32, step: u32, data: &'a [u8]) -> Image<'a> {
        Image {
            header: Header {
                stamp_ns: 0,
                frame_id: String::new(),
            },
            height: h,
            width: w,
            encoding: enc.into(),
            is_bigendian: false,
            step,
            data,
        }
    }

    /// Found by the fuzz suite: a corrupt size was allocated before the
    /// data's length was checked (256 GB for this one).
    #[test]
    fn a_declared_size_the_data_cannot_hold_is_refused_before_allocating() {
        let d = [0u8; 12];
        let e = depth(&img("16UC1", 1 << 18, 1 << 18, 1 << 19, &d), 0.001).unwrap_err();
        assert_eq!(
            e,
            "12 bytes of data where 262144x262144 16UC1 with step 524288 needs 137438953472"
        );
        let e = colour(&img("rgb8", 1 << 18, 1 << 18, 3 << 18, &d)).unwrap_err();
        assert_eq!(
            e,
            "12 bytes of data where 262144x262144 rgb8 with step 786432 needs 206158430208"
        );
    }

    #[test]
    fn rows_honour_step_and_byte_order() {
        // 2x2 16UC1, big-endian, 2 bytes of padding per row.
        let d = [0x01, 0x00, 0x00, 0x02, 9, 9, 0x00, 0x00, 0xff, 0xff, 9, 9];
        let mut i = img("16UC1", 2, 2, 6, &d);
        i.is_bigendian = true;
        let m = depth(&i, 0.001).unwrap();
        assert_eq!(
            m.metres,
            [256.0 * 0.001f32, 2.0 * 0.001, 0.0, 65535.0 * 0.001]
        );
        // 2x1 bgra8: channels reordered, alpha dropped.
        let d = [1, 2, 3, 4, 5, 6, 7, 8];
        let c = colour(&img("bgra8", 2, 1, 8, &d)).unwrap();
        assert_eq!(c.as_raw(), &[3, 2, 1, 7, 6, 5]);
        let e = colour(&img("yuv422", 2, 1, 4, &d)).unwrap_err();
        assert_eq!(
            e,
            "encoding \"yuv422\" is not a colour encoding psg4d reads; expected one of rgb8, bgr8, rgba8, bgra8, mono8"
        );
    }
}
