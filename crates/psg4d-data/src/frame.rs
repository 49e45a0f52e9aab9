//! Per-frame data: RGB, metric depth, camera, panoptic ids.

use crate::error::{DataError, Result};
use psg4d_geometry::{Intrinsics, Mat4};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub use image::RgbImage;

/// Metric depth per pixel, row-major, metres; `0.0` marks a missing value.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    pub width: u32,
    pub height: u32,
    pub metres: Vec<f32>,
}

impl DepthMap {
    /// Depth at pixel `(x, y)`; `None` when missing.
    pub fn at(&self, x: u32, y: u32) -> Option<f32> {
        let d = self.metres[(y * self.width + x) as usize];
        (d > 0.0).then_some(d)
    }
}

/// Entity id per pixel, row-major; `0` is void.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PanopticMap {
    pub width: u32,
    pub height: u32,
    pub ids: Vec<u32>,
}

/// The camera of one frame: intrinsics and camera-to-world pose, with
/// camera axes +X right, +Y down, +Z forward (the native convention).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    pub intrinsics: Intrinsics,
    pub camera_to_world: Mat4,
}

/// Opens an image file, its format guessed from its bytes.
fn open_image(path: &Path) -> Result<image::ImageReader<std::io::BufReader<std::fs::File>>> {
    image::ImageReader::open(path)
        .map_err(|e| DataError::io(path, e))?
        .with_guessed_format()
        .map_err(|e| DataError::io(path, e))
}

/// Opens and decodes an image file of the video's size, whatever its
/// format. The size is read from the header first, so a header declaring a
/// huge image is refused before any pixel memory is taken, and the decoder
/// runs under limits derived from that size.
fn decode(path: &Path, what: &str, width: u32, height: u32) -> Result<image::DynamicImage> {
    let (w, h) = image_size(path)?;
    if (w, h) != (width, height) {
        return Err(DataError::invalid(
            path,
            format!("{what} is {w}x{h}, expected {width}x{height} (the video's size)"),
        ));
    }
    // No image format we read packs more than about 1 000 pixels into a
    // byte (deflate's limit is 1 032:1 on bytes); a header claiming more is
    // not an honest file.
    let len = std::fs::metadata(path)
        .map_err(|e| DataError::io(path, e))?
        .len();
    if w as u64 * h as u64 > len.saturating_mul(2048) + (1 << 20) {
        return Err(DataError::invalid(
            path,
            format!("{what} declares {w}x{h} pixels, more than its {len} bytes can hold"),
        ));
    }
    let mut reader = open_image(path)?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(width);
    limits.max_image_height = Some(height);
    // Up to 4 channels of 16 bits, twice (decoder and output), plus slack.
    limits.max_alloc = Some(width as u64 * height as u64 * 16 + (1 << 20));
    reader.limits(limits);
    reader
        .decode()
        .map_err(|e| DataError::invalid(path, format!("cannot decode {what} ({e})")))
}

/// `(width, height)` of an image file, from its header alone.
pub fn image_size(path: &Path) -> Result<(u32, u32)> {
    open_image(path)?
        .into_dimensions()
        .map_err(|e| DataError::invalid(path, format!("cannot read the image size ({e})")))
}

/// Reads an 8-bit RGB image (PNG, BMP or JPEG) and checks its size.
pub fn read_rgb(path: &Path, width: u32, height: u32) -> Result<RgbImage> {
    Ok(decode(path, "image", width, height)?.to_rgb8())
}

/// Reads a 16-bit single-channel PNG and checks its size.
pub fn read_png16(path: &Path, width: u32, height: u32, what: &str) -> Result<Vec<u16>> {
    let img = decode(path, &format!("{what} image"), width, height)?;
    let image::DynamicImage::ImageLuma16(buf) = img else {
        return Err(DataError::invalid(
            path,
            format!(
                "{what}: expected a 16-bit grayscale PNG, found {:?}",
                img.color()
            ),
        ));
    };
    if buf.dimensions() != (width, height) {
        return Err(DataError::invalid(
            path,
            format!(
                "{what} image is {}x{}, expected {width}x{height} (the video's size)",
                buf.width(),
                buf.height()
            ),
        ));
    }
    Ok(buf.into_raw())
}

/// Writes a 16-bit single-channel PNG atomically.
pub fn write_png16(path: &Path, width: u32, height: u32, data: Vec<u16>) -> Result<()> {
    let buf = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(width, height, data)
        .ok_or_else(|| DataError::invalid(path, "pixel count does not match the size"))?;
    let mut bytes = std::io::Cursor::new(Vec::new());
    buf.write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(|e| DataError::invalid(path, format!("cannot encode PNG ({e})")))?;
    psg4d_core::io::write_atomic(path, bytes.get_ref()).map_err(|e| DataError::io(path, e))
}

/// Writes an 8-bit RGB image atomically; the format follows the extension.
pub fn write_rgb(path: &Path, img: &RgbImage) -> Result<()> {
    let format = image::ImageFormat::from_path(path)
        .map_err(|e| DataError::invalid(path, format!("unknown image format ({e})")))?;
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, format)
        .map_err(|e| DataError::invalid(path, format!("cannot encode image ({e})")))?;
    psg4d_core::io::write_atomic(path, bytes.get_ref()).map_err(|e| DataError::io(path, e))
}
