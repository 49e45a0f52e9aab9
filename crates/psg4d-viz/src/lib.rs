//! Visual output for PSG-4D: each frame with its entities' masks tinted in
//! a colour per entity, outlined, and labelled `category-id`; under it a
//! relation timeline (a row per relation, bars over its spans, a cursor at
//! the current frame); sequences written as PNG frames and an animated GIF.
//!
//! Works on RGB buffers and scene graphs only; reading videos is the
//! caller's job (`psg4d-data`).

use image::{Rgb, RgbImage, Rgba, RgbaImage};
use psg4d_core::{Mask, SceneGraph4D};
use std::path::Path;

#[cfg(feature = "rerun")]
pub mod rrd;

/// Errors of writing visual output.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("{path}: {message}")]
    Write { path: String, message: String },
    #[error("frame {frame}: {message}")]
    Frame { frame: u32, message: String },
}

/// How frames are drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct VizOptions {
    /// Mask tint opacity.
    pub alpha: f32,
    /// Timeline rows at most (relations beyond are summarised).
    pub rows: usize,
    /// Draw `category-id` labels.
    pub labels: bool,
}

impl Default for VizOptions {
    fn default() -> Self {
        VizOptions {
            alpha: 0.45,
            rows: 10,
            labels: true,
        }
    }
}

/// A bright, distinct colour per entity id (golden-ratio hues).
pub fn entity_colour(id: u32) -> [u8; 3] {
    let h = (id as f64 * 0.618_033_988_749_895).fract();
    let (s, v) = (0.75, 0.95);
    let i = (h * 6.0).floor();
    let f = h * 6.0 - i;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - f * s), v * (1.0 - (1.0 - f) * s));
    let (r, g, b) = match i as i32 % 6 {
        0 => (v, t, p),
        1 => (q, v, p),
        2 => (p, v, t),
        3 => (p, q, v),
        4 => (t, p, v),
        _ => (v, p, q),
    };
    [
        (r * 255.0).round() as u8,
        (g * 255.0).round() as u8,
        (b * 255.0).round() as u8,
    ]
}

const ROW_H: u32 = 14;
const GLYPH: u32 = 8;

/// Draws `text` with the 8×8 font at (x, y) in `colour`, clipped to the image.
pub fn draw_text(img: &mut RgbImage, x: i64, y: i64, text: &str, colour: [u8; 3]) {
    for (k, c) in text.chars().enumerate() {
        let glyph = font8x8::legacy::BASIC_LEGACY
            .get(c as usize)
            .copied()
            .unwrap_or([0; 8]);
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0 {
                    let (px, py) = (x + (k as i64) * GLYPH as i64 + col, y + row as i64);
                    if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height()
                    {
                        img.put_pixel(px as u32, py as u32, Rgb(colour));
                    }
                }
            }
        }
    }
}

fn fill(img: &mut RgbImage, x0: u32, y0: u32, x1: u32, y1: u32, c: [u8; 3]) {
    for y in y0..y1.min(img.height()) {
        for x in x0..x1.min(img.width()) {
            img.put_pixel(x, y, Rgb(c));
        }
    }
}

fn name(g: &SceneGraph4D, id: u32) -> String {
    match g.entity(id) {
        Some(e) => format!("{}-{}", e.category, e.id),
        None => format!("?-{id}"),
    }
}

/// Relations shown in the timeline: events before static spatial facts,
/// then by first frame; at most `rows`.
pub fn timeline_rows(g: &SceneGraph4D, rows: usize) -> Vec<usize> {
    const SPATIAL: [&str; 6] = [
        "next to",
        "in front of",
        "behind",
        "on",
        "looking at",
        "standing on",
    ];
    let mut idx: Vec<usize> = (0..g.relations.len()).collect();
    idx.sort_by_key(|&i| {
        let r = &g.relations[i];
        (
            SPATIAL.contains(&r.predicate.as_str()),
            r.spans.first().map_or(u32::MAX, |s| s.start),
            r.subject,
            r.object,
        )
    });
    idx.truncate(rows);
    idx
}

/// One frame of visual output: the image with tinted, outlined, labelled
/// masks, and the timeline panel under it.
pub fn render_frame(
    rgb: &RgbImage,
    g: &SceneGraph4D,
    t: u32,
    opts: &VizOptions,
) -> Result<RgbImage, VizError> {
    let (w, h) = (rgb.width(), rgb.height());
    if (h, w) != (g.height, g.width) {
        return Err(VizError::Frame {
            frame: t,
            message: format!(
                "image is {w}x{h} but the graph's masks are {}x{}",
                g.width, g.height
            ),
        });
    }
    let rows = timeline_rows(g, opts.rows);
    let panel = ROW_H * (rows.len() as u32 + 1) + 4;
    let mut out = RgbImage::new(w, h + panel);
    for (x, y, p) in rgb.enumerate_pixels() {
        out.put_pixel(x, y, *p);
    }
    // Masks: tint, then outline.
    let mut owner = vec![0u32; (w * h) as usize];
    for e in &g.entities {
        let Some(Mask::Pixels(rle)) = e.tube.get(t) else {
            continue;
        };
        let bits = rle.decode_row_major();
        let c = entity_colour(e.id);
        for (i, &b) in bits.iter().enumerate() {
            if b != 0 {
                owner[i] = e.id;
                let (x, y) = (i as u32 % w, i as u32 / w);
                let p = out.get_pixel_mut(x, y);
                for k in 0..3 {
                    p[k] =
                        (p[k] as f32 * (1.0 - opts.alpha) + c[k] as f32 * opts.alpha).round() as u8;
                }
            }
        }
    }
    for y in 0..h {
        for x in 0..w {
            let id = owner[(y * w + x) as usize];
            if id == 0 {
                continue;
            }
            let edge = [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)]
                .iter()
                .any(|(dx, dy)| {
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    nx < 0
                        || ny < 0
                        || nx >= w as i64
                        || ny >= h as i64
                        || owner[(ny as u32 * w + nx as u32) as usize] != id
                });
            if edge {
                out.put_pixel(x, y, Rgb(entity_colour(id)));
            }
        }
    }
    if opts.labels {
        // Things only: stuff (floor, wall, …) is large and obvious.
        for e in g
            .entities
            .iter()
            .filter(|e| !g.vocabulary.is_stuff(&e.category))
        {
            let Some(Mask::Pixels(rle)) = e.tube.get(t) else {
                continue;
            };
            if rle.area() == 0 {
                continue;
            }
            let [bx, by, _, _] = rle.bbox();
            let text = format!("{}-{}", e.category, e.id);
            let tw = text.chars().count() as u32 * GLYPH;
            let (lx, ly) = (bx.min(w.saturating_sub(tw)), by.saturating_sub(GLYPH + 1));
            fill(&mut out, lx, ly, lx + tw, ly + GLYPH + 1, [0, 0, 0]);
            draw_text(
                &mut out,
                lx as i64,
                ly as i64 + 1,
                &text,
                entity_colour(e.id),
            );
        }
    }
    // Timeline: per row a label line and a bar over the video's frames; a cursor.
    let top = h;
    fill(&mut out, 0, top, w, h + panel, [24, 24, 28]);
    let (bar_x0, bar_x1) = (2u32.min(w), w.saturating_sub(2));
    let frames = g.num_frames.max(1);
    let fx = |f: u32| bar_x0 + ((bar_x1 - bar_x0) as u64 * f as u64 / frames as u64) as u32;
    let header = format!("frame {t}/{}", g.num_frames);
    draw_text(&mut out, 2, top as i64 + 3, &header, [220, 220, 220]);
    if g.relations.len() > rows.len() {
        let more = format!("+{} more relations", g.relations.len() - rows.len());
        draw_text(
            &mut out,
            (w / 2) as i64,
            top as i64 + 3,
            &more,
            [150, 150, 150],
        );
    }
    let max_chars = (w.saturating_sub(4) / GLYPH) as usize;
    for (row, &ri) in rows.iter().enumerate() {
        let r = &g.relations[ri];
        let y0 = top + ROW_H * (row as u32 + 1) + 2;
        let label = format!(
            "{} {} {}",
            name(g, r.subject),
            r.predicate,
            name(g, r.object)
        );
        let shown: String = if label.chars().count() > max_chars {
            label
                .chars()
                .take(max_chars.saturating_sub(1))
                .chain(['~'])
                .collect()
        } else {
            label
        };
        let active = r.spans.iter().any(|s| s.start <= t && t <= s.end);
        draw_text(
            &mut out,
            2,
            y0 as i64,
            &shown,
            if active {
                [255, 255, 255]
            } else {
                [140, 140, 140]
            },
        );
        fill(&mut out, bar_x0, y0 + 10, bar_x1, y0 + 11, [60, 60, 66]);
        let c = entity_colour(r.subject);
        for s in &r.spans {
            let (a, b) = (
                fx(s.start),
                fx(s.end.saturating_add(1).min(frames)).max(fx(s.start) + 1),
            );
            fill(&mut out, a, y0 + 9, b, y0 + 12, c);
        }
    }
    let cx = fx(t.min(frames - 1));
    fill(&mut out, cx, top + ROW_H, cx + 1, h + panel, [255, 60, 60]);
    Ok(out)
}

/// Writes an animated GIF of `frames` at `fps` (pure-Rust encoder, atomic).
pub fn write_gif(path: &Path, frames: &[RgbImage], fps: f64) -> Result<(), VizError> {
    use image::codecs::gif::{GifEncoder, Repeat};
    use image::{Delay, Frame};
    let err = |m: String| VizError::Write {
        path: path.display().to_string(),
        message: m,
    };
    let mut buf = Vec::new();
    {
        let mut enc = GifEncoder::new_with_speed(&mut buf, 10);
        enc.set_repeat(Repeat::Infinite)
            .map_err(|e| err(e.to_string()))?;
        let delay = Delay::from_numer_denom_ms((1000.0 / fps.max(0.1)).round() as u32, 1);
        for f in frames {
            let rgba: RgbaImage = RgbaImage::from_fn(f.width(), f.height(), |x, y| {
                let p = f.get_pixel(x, y);
                Rgba([p[0], p[1], p[2], 255])
            });
            enc.encode_frame(Frame::from_parts(rgba, 0, 0, delay))
                .map_err(|e| err(e.to_string()))?;
        }
    }
    psg4d_core::io::write_atomic(path, &buf).map_err(|e| err(e.to_string()))
}

/// The scene graph as readable lines: `frames 12–40: person-1 holding bottle-2`.
pub fn graph_lines(g: &SceneGraph4D) -> Vec<String> {
    let mut rows: Vec<(u32, String)> = Vec::new();
    for r in &g.relations {
        for s in &r.spans {
            rows.push((
                s.start,
                format!(
                    "frames {}–{}: {} {} {}",
                    s.start,
                    s.end,
                    name(g, r.subject),
                    r.predicate,
                    name(g, r.object)
                ),
            ));
        }
    }
    rows.sort();
    rows.into_iter().map(|(_, l)| l).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use psg4d_core::{Entity, MaskTube, Modality, Relation, Rle, Span, Vocabulary};

    fn graph() -> SceneGraph4D {
        let vocab = Vocabulary::from_strs(&["person", "bottle"], &[], &["holding"]);
        let mut g = SceneGraph4D::new("v", 10, 6, 40, Modality::Rgbd, vocab);
        let mut t = MaskTube::new();
        // Pixels (2..5, 1..4) of a 40×6 image, column-major.
        let bits: Vec<u8> = (0..240)
            .map(|i| {
                let (x, y) = (i % 40, i / 40);
                ((2..5).contains(&x) && (1..4).contains(&y)) as u8
            })
            .collect();
        for f in 0..10 {
            t.push(
                f,
                Mask::Pixels(Rle::encode_row_major(6, 40, &bits).unwrap()),
            )
            .unwrap();
        }
        g.entities.push(Entity::new(1, "person", t));
        g.relations
            .push(Relation::new(1, 1, "holding", vec![Span::new(2, 4)]));
        g
    }

    #[test]
    fn masks_are_tinted_and_outlined_and_the_timeline_marks_spans() {
        let g = graph();
        let rgb = RgbImage::from_pixel(40, 6, Rgb([100, 100, 100]));
        let opts = VizOptions {
            labels: false,
            ..VizOptions::default()
        };
        let out = render_frame(&rgb, &g, 3, &opts).unwrap();
        assert_eq!(out.height(), 6 + ROW_H * 2 + 4);
        let c = entity_colour(1);
        // The mask's centre pixel is tinted, its border drawn, the rest untouched.
        let tint = |k: usize| (100.0 * 0.55 + c[k] as f32 * 0.45).round() as u8;
        assert_eq!(out.get_pixel(3, 2).0, [tint(0), tint(1), tint(2)]);
        assert_eq!(out.get_pixel(2, 1).0, c);
        assert_eq!(out.get_pixel(20, 2).0, [100, 100, 100]);
        // Span [2, 4] of 10 frames on a bar from x=2 to x=38.
        let y = 6 + ROW_H + 2 + 10;
        let fx = |f: u32| 2 + 36 * f / 10;
        assert_eq!(out.get_pixel(fx(2), y).0, c);
        assert_eq!(out.get_pixel(fx(5) - 1, y).0, c);
        assert_ne!(out.get_pixel(fx(5) + 1, y).0, c);
        assert_ne!(out.get_pixel(fx(2) - 1, y).0, c);
        // The cursor at frame 3.
        assert_eq!(out.get_pixel(fx(3), 6 + ROW_H + 1).0, [255, 60, 60]);
        assert!(render_frame(&RgbImage::new(8, 8), &g, 0, &opts).is_err());
    }

    #[test]
    fn readable_lines_and_gif() {
        let g = graph();
        assert_eq!(
            graph_lines(&g),
            vec!["frames 2–4: person-1 holding person-1".to_string()]
        );
        let d = tempfile::tempdir().unwrap();
        let frames: Vec<RgbImage> = (0..3)
            .map(|t| render_frame(&RgbImage::new(40, 6), &g, t, &VizOptions::default()).unwrap())
            .collect();
        let p = d.path().join("a.gif");
        write_gif(&p, &frames, 5.0).unwrap();
        let dec = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
            std::fs::File::open(&p).unwrap(),
        ))
        .unwrap();
        use image::AnimationDecoder;
        let got: Vec<_> = dec.into_frames().collect::<Result<_, _>>().unwrap();
        assert_eq!(got.len(), 3);
        assert_eq!(got[0].buffer().dimensions(), (40, 6 + ROW_H * 2 + 4));
    }
}
