//! Depth-sensor models for the written depth: noise growing with the
//! square of the distance, disparity quantisation, range limits, missing
//! values at depth edges (or mixed "flying" pixels), the emitter's shadow
//! beside nearer surfaces, and dropouts on dark surfaces. Deterministic per
//! (seed, frame, pixel). The kinds and where their parameters come from
//! are in `docs/formats.md` ("Sensor models").

use super::math::hash01;
use super::{ColourModel, SensorModel};

/// Presets' default sensor (`--sensor-noise`): a structured-light camera
/// (HOI) or a stereo rig (GTA), depth noise, quantisation and edges only.
pub fn default_model(preset: super::Preset) -> SensorModel {
    match preset {
        super::Preset::Hoi => SensorModel {
            noise_at_1m: 0.0015,
            max_range: 4.0,
            edge_jump: 0.06,
            disparity_step: 0.002,
            ..IDEAL_EXTRAS
        },
        super::Preset::Gta => SensorModel {
            noise_at_1m: 0.002,
            max_range: 60.0,
            edge_jump: 0.08,
            disparity_step: 0.0005,
            ..IDEAL_EXTRAS
        },
    }
}

/// The fields a [`default_model`] leaves off.
const IDEAL_EXTRAS: SensorModel = SensorModel {
    noise_at_1m: 0.0,
    max_range: f64::INFINITY,
    edge_jump: f64::INFINITY,
    disparity_step: 0.0,
    min_range: 0.0,
    shadow_baseline: 0.0,
    flying_pixels: 0.0,
    dark_dropout: 0.0,
    colour: None,
};

/// The colour camera every `--sensor` kind has: a small consumer RGB
/// sensor behind an 8-bit JPEG pipeline.
pub const CONSUMER_COLOUR: ColourModel = ColourModel {
    read_noise: 2.0,
    shot_noise: 0.25,
    white_balance: 0.04,
    exposure: 0.08,
    jpeg_quality: 85,
    shutter: 0.0,
};

/// The kinds of `psg4d simulate --sensor`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SensorKind {
    /// Exact depth (no model).
    Ideal,
    /// A projected-pattern camera (Kinect v1 / PrimeSense class): noise
    /// σ = 1.4 mm · z², 7.5 cm emitter baseline, 0.5–4.5 m, 1/8-pixel
    /// disparity steps at 580 px focal length, edges missing, dark
    /// surfaces dropping out.
    StructuredLight,
    /// An active stereo pair (RealSense D435 class): σ = z² · 0.08 px /
    /// (383 px · 0.05 m) = 4.2 mm · z², 5 cm baseline, 0.3–10 m, edges
    /// missing, little dark dropout (its projector adds texture).
    Stereo,
    /// Time of flight (Kinect v2 / Azure Kinect class): σ = 1.5 mm · z²,
    /// no baseline shadow, 0.5–4.5 m, mixed pixels at edges, dark surfaces
    /// dropping out.
    Tof,
}

/// The realistic models (structured light, stereo, time of flight) that a
/// `--sensor mixed` dataset draws one of per video.
pub fn mixed() -> Vec<SensorModel> {
    [
        SensorKind::StructuredLight,
        SensorKind::Stereo,
        SensorKind::Tof,
    ]
    .into_iter()
    .filter_map(model_of)
    .collect()
}

/// What `--sensor` (and `psg4d.simulate(sensor=…)`) takes, resolved: one
/// model for every video (`sensor`, `None` for exact depth), or a mix
/// (`sensors`, not empty) that each video draws one entry of.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorChoice {
    pub sensor: Option<SensorModel>,
    pub sensors: Vec<Option<SensorModel>>,
}

/// The kinds by their `--sensor` names; `mixed` (the three realistic
/// ones, [`mixed`]) is the one other name `--sensor` takes.
pub const KINDS: [(&str, SensorKind); 4] = [
    ("ideal", SensorKind::Ideal),
    ("structured-light", SensorKind::StructuredLight),
    ("stereo", SensorKind::Stereo),
    ("tof", SensorKind::Tof),
];

/// Parses a `--sensor` value: a name of [`KINDS`], `mixed`, or a
/// comma-separated list of them. One kind is used for every video; `mixed`
/// alone is the three realistic models in turn ([`mixed`]); a list is a mix
/// in which every entry is equally likely per video and `mixed` stands for
/// its three models: `ideal,mixed` gives a quarter of the videos exact
/// depth. `mixed` alone and `structured-light,stereo,tof` are the same mix.
pub fn parse_choice(spec: &str) -> Result<SensorChoice, String> {
    let expected = || {
        let names: Vec<&str> = KINDS.iter().map(|k| k.0).chain(["mixed"]).collect();
        format!(
            "expected {} or a comma-separated list of them",
            names.join(", ")
        )
    };
    let parts: Vec<&str> = spec.split(',').map(str::trim).collect();
    let mut entries = Vec::new();
    for part in &parts {
        match (*part, KINDS.iter().find(|k| k.0 == *part)) {
            (_, Some(&(_, kind))) => entries.push(model_of(kind)),
            ("mixed", None) => entries.extend(mixed().into_iter().map(Some)),
            ("", None) => return Err(format!("{}, got an empty entry in {spec:?}", expected())),
            (other, None) => return Err(format!("{}, got {other:?}", expected())),
        }
    }
    Ok(if parts.len() == 1 && parts[0] != "mixed" {
        SensorChoice {
            sensor: entries[0],
            sensors: Vec::new(),
        }
    } else {
        SensorChoice {
            sensor: None,
            sensors: entries,
        }
    })
}

/// The `--sensor` name of a video's model: `ideal` for exact depth, the
/// kind whose model it is (whatever its shutter), or `custom` (such as
/// `--sensor-noise`'s milder model).
pub fn name_of(m: Option<&SensorModel>) -> &'static str {
    let Some(m) = m else { return "ideal" };
    let no_shutter = SensorModel {
        colour: m.colour.map(|c| ColourModel { shutter: 0.0, ..c }),
        ..*m
    };
    KINDS
        .iter()
        .find(|(_, k)| model_of(*k) == Some(no_shutter))
        .map_or("custom", |(name, _)| name)
}

/// The model of a kind (`None` for ideal).
pub fn model_of(kind: SensorKind) -> Option<SensorModel> {
    let m = match kind {
        SensorKind::Ideal => return None,
        SensorKind::StructuredLight => SensorModel {
            noise_at_1m: 0.0014,
            max_range: 4.5,
            edge_jump: 0.05,
            disparity_step: 1.0 / (8.0 * 580.0 * 0.075),
            min_range: 0.5,
            shadow_baseline: 0.075,
            flying_pixels: 0.0,
            dark_dropout: 0.8,
            colour: Some(CONSUMER_COLOUR),
        },
        SensorKind::Stereo => SensorModel {
            noise_at_1m: 0.08 / (383.0 * 0.05),
            max_range: 10.0,
            edge_jump: 0.05,
            disparity_step: 1.0 / (32.0 * 383.0 * 0.05),
            min_range: 0.3,
            shadow_baseline: 0.05,
            flying_pixels: 0.0,
            dark_dropout: 0.2,
            colour: Some(CONSUMER_COLOUR),
        },
        SensorKind::Tof => SensorModel {
            noise_at_1m: 0.0015,
            max_range: 4.5,
            edge_jump: 0.05,
            disparity_step: 1.0e-4,
            min_range: 0.5,
            shadow_baseline: 0.0,
            flying_pixels: 0.5,
            dark_dropout: 0.6,
            colour: Some(CONSUMER_COLOUR),
        },
    };
    Some(m)
}

/// One rendered frame as the sensor sees it: exact depth (row-major, 0 =
/// nothing), the colour image (RGB bytes) and the focal length in pixels.
pub struct Capture<'a> {
    pub depth: &'a [f32],
    pub rgb: &'a [u8],
    pub width: u32,
    pub height: u32,
    pub fx: f64,
}

/// Pixels the emitter at `baseline` along +x cannot see: a z-buffer in the
/// emitter's image row by row (a point at column `x` and depth `z` lands at
/// `x − fx·baseline/z` there); a pixel more than 1 % behind the nearest
/// point landing on its emitter column is in shadow.
fn shadowed(c: &Capture, baseline: f64) -> Vec<bool> {
    let (w, h) = (c.width as usize, c.height as usize);
    let mut out = vec![false; w * h];
    if baseline <= 0.0 {
        return out;
    }
    let zmin = c
        .depth
        .iter()
        .copied()
        .filter(|&z| z > 0.0)
        .fold(f32::INFINITY, f32::min) as f64;
    if !zmin.is_finite() {
        return out;
    }
    let pad = (c.fx * baseline / zmin).ceil() as usize + 1;
    let mut zbuf = vec![f64::INFINITY; w + 2 * pad];
    let col = |x: usize, z: f64| -> usize {
        let u = x as f64 - c.fx * baseline / z + pad as f64;
        (u.round().max(0.0) as usize).min(w + 2 * pad - 1)
    };
    for y in 0..h {
        let row = &c.depth[y * w..(y + 1) * w];
        zbuf.iter_mut().for_each(|v| *v = f64::INFINITY);
        for (x, &z) in row.iter().enumerate() {
            if z > 0.0 {
                let u = col(x, z as f64);
                zbuf[u] = zbuf[u].min(z as f64);
            }
        }
        for (x, &z) in row.iter().enumerate() {
            if z > 0.0 && z as f64 > 1.01 * zbuf[col(x, z as f64)] {
                out[y * w + x] = true;
            }
        }
    }
    out
}

/// A standard normal draw from two uniform hashes.
fn gauss(key: u64, i: u64, c: u64) -> f64 {
    let u1 = hash01(key, i, c).max(1e-12);
    let u2 = hash01(key, i, c + 1);
    (-2.0 * libm::log(u1)).sqrt() * libm::cos(std::f64::consts::TAU * u2)
}

/// The colour image `rgb` (RGB bytes, row-major) as the colour camera `c`
/// writes it: per-video white balance and per-frame exposure gains, shot
/// and read noise, then JPEG compression. Deterministic per (seed, frame,
/// pixel).
pub fn colour(
    c: &ColourModel,
    rgb: &mut [u8],
    width: u32,
    height: u32,
    seed: u64,
    t: u32,
) -> image::ImageResult<()> {
    let key = seed ^ ((t as u64) << 40);
    let wb: [f64; 3] =
        std::array::from_fn(|ch| 1.0 + c.white_balance * gauss(seed, 7, 20 + 2 * ch as u64));
    let exposure = libm::exp(c.exposure * gauss(key, 7, 30));
    for (i, v) in rgb.iter_mut().enumerate() {
        let signal = *v as f64 * wb[i % 3] * exposure;
        let sd = (c.read_noise * c.read_noise + c.shot_noise * signal.max(0.0)).sqrt();
        let noisy = signal + sd * gauss(key, i as u64, 40);
        *v = noisy.round().clamp(0.0, 255.0) as u8;
    }
    if c.jpeg_quality > 0 {
        let mut bytes = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, c.jpeg_quality).encode(
            rgb,
            width,
            height,
            image::ExtendedColorType::Rgb8,
        )?;
        let back = image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg)?.to_rgb8();
        rgb.copy_from_slice(back.as_raw());
    }
    Ok(())
}

/// The depth a sensor would report for the capture `c`.
pub fn apply(m: &SensorModel, c: &Capture, seed: u64, t: u32) -> Vec<f32> {
    let (w, h) = (c.width as usize, c.height as usize);
    let depth = c.depth;
    let mut out = vec![0f32; depth.len()];
    let shadow = shadowed(c, m.shadow_baseline);
    let key = seed ^ ((t as u64) << 40);
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let z = depth[i] as f64;
            if z <= 0.0 || z > m.max_range || z < m.min_range || shadow[i] {
                continue;
            }
            if m.dark_dropout > 0.0 && i * 3 + 2 < c.rgb.len() {
                let p = &c.rgb[i * 3..i * 3 + 3];
                let lum = (0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64) / 255.0;
                if lum < 0.15 && hash01(key, i as u64, 3) < m.dark_dropout * (1.0 - lum / 0.15) {
                    continue;
                }
            }
            // The neighbour across a depth edge, if any.
            let mut across: Option<f64> = None;
            for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let zn = depth[ny as usize * w + nx as usize] as f64;
                if zn <= 0.0 || (zn - z).abs() > m.edge_jump * z {
                    across = Some(zn);
                }
            }
            let z = match across {
                None => z,
                Some(zn) if zn > 0.0 && hash01(key, i as u64, 4) < m.flying_pixels => {
                    z + hash01(key, i as u64, 5) * (zn - z)
                }
                Some(_) => continue,
            };
            let noisy = z + m.noise_at_1m * z * z * gauss(key, i as u64, 1);
            let d = 1.0 / noisy.max(1e-3);
            let dq = if m.disparity_step > 0.0 {
                (d / m.disparity_step).round() * m.disparity_step
            } else {
                d
            };
            if dq > 0.0 {
                out[i] = (1.0 / dq) as f32;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_values_are_one_kind_or_a_mix_of_kinds() {
        let stereo = model_of(SensorKind::Stereo);
        assert_eq!(
            parse_choice("stereo").unwrap(),
            SensorChoice {
                sensor: stereo,
                sensors: vec![]
            }
        );
        let ideal = parse_choice("ideal").unwrap();
        assert_eq!((ideal.sensor, ideal.sensors.len()), (None, 0));
        let three: Vec<_> = mixed().into_iter().map(Some).collect();
        assert_eq!(parse_choice("mixed").unwrap().sensors, three);
        assert_eq!(
            parse_choice("structured-light, stereo,tof")
                .unwrap()
                .sensors,
            three
        );
        let with_ideal = parse_choice("ideal,mixed").unwrap();
        assert_eq!(with_ideal.sensor, None);
        assert_eq!(with_ideal.sensors[0], None);
        assert_eq!(with_ideal.sensors[1..], three[..]);
        assert_eq!(parse_choice("ideal,ideal").unwrap().sensors, [None, None]);
        let names: Vec<&str> = with_ideal
            .sensors
            .iter()
            .map(|m| name_of(m.as_ref()))
            .collect();
        assert_eq!(names, ["ideal", "structured-light", "stereo", "tof"]);
        let mut blurred = model_of(SensorKind::Tof).unwrap();
        blurred.colour.as_mut().unwrap().shutter = 0.02;
        assert_eq!(name_of(Some(&blurred)), "tof");
        assert_eq!(name_of(Some(&default_model(crate::Preset::Gta))), "custom");
        assert_eq!(
            parse_choice("ideal,lidar").unwrap_err(),
            "expected ideal, structured-light, stereo, tof, mixed or a comma-separated list of them, got \"lidar\""
        );
        assert_eq!(
            parse_choice("ideal,").unwrap_err(),
            "expected ideal, structured-light, stereo, tof, mixed or a comma-separated list of them, got an empty entry in \"ideal,\""
        );
    }

    #[test]
    fn far_and_edge_pixels_go_missing_and_noise_grows_with_depth() {
        let m = default_model(crate::Preset::Hoi);
        // A 6×1 row: near plane, a jump, a far plane, beyond range.
        let depth = [1.0f32, 1.0, 1.0, 3.0, 3.0, 5.0];
        fn cap(d: &[f32], w: u32, h: u32) -> Capture<'_> {
            Capture {
                depth: d,
                rgb: &[],
                width: w,
                height: h,
                fx: 100.0,
            }
        }
        let out = apply(&m, &cap(&depth, 6, 1), 7, 0);
        assert_eq!(out[2], 0.0, "edge before the jump");
        assert_eq!(out[3], 0.0, "edge after the jump");
        assert_eq!(out[5], 0.0, "beyond max range");
        assert!((out[0] - 1.0).abs() < 0.01 && out[0] > 0.0);
        assert_eq!(apply(&m, &cap(&depth, 6, 1), 7, 0), out, "deterministic");
        // Over many pixels, the spread at 3 m is about 9× the spread at 1 m.
        let spread = |z: f32| {
            let d = vec![z; 4096];
            let o = apply(
                &SensorModel {
                    disparity_step: 1e-9,
                    ..m
                },
                &cap(&d, 64, 64),
                3,
                1,
            );
            let v: Vec<f64> = o
                .iter()
                .filter(|&&x| x > 0.0)
                .map(|&x| (x - z) as f64)
                .collect();
            (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
        };
        let ratio = spread(3.0) / spread(1.0);
        assert!((7.5..10.5).contains(&ratio), "{ratio}");
    }
}

#[cfg(test)]
mod kinds {
    use super::*;

    fn capture<'a>(depth: &'a [f32], rgb: &'a [u8], w: u32, h: u32) -> Capture<'a> {
        Capture {
            depth,
            rgb,
            width: w,
            height: h,
            fx: 100.0,
        }
    }

    /// Each kind's noise on a flat wall at 1 m and 3 m (quantisation off)
    /// has the standard deviation of its formula, `noise_at_1m · z²`, to
    /// within 10 %; the range limits leave pixels out.
    #[test]
    fn noise_follows_each_kinds_formula_and_range_limits_apply() {
        let (w, h) = (64u32, 64u32);
        let white = vec![255u8; (w * h * 3) as usize];
        for kind in [
            SensorKind::StructuredLight,
            SensorKind::Stereo,
            SensorKind::Tof,
        ] {
            let m = SensorModel {
                disparity_step: 0.0,
                ..model_of(kind).unwrap()
            };
            for z in [1.0f32, 3.0] {
                let d = vec![z; (w * h) as usize];
                let o = apply(&m, &capture(&d, &white, w, h), 11, 2);
                let v: Vec<f64> = o
                    .iter()
                    .filter(|&&x| x > 0.0)
                    .map(|&x| (x - z) as f64)
                    .collect();
                assert_eq!(v.len(), o.len(), "{kind:?} at {z} m: every pixel valid");
                let sd = (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
                let want = m.noise_at_1m * (z as f64).powi(2);
                assert!(
                    (sd / want - 1.0).abs() < 0.10,
                    "{kind:?} at {z} m: σ {sd:.5} vs {want:.5}"
                );
            }
            for z in [m.min_range as f32 * 0.9, m.max_range as f32 * 1.1] {
                let d = vec![z; 16];
                let o = apply(&m, &capture(&d, &white[..48], 4, 4), 1, 0);
                assert!(
                    o.iter().all(|&x| x == 0.0),
                    "{kind:?}: {z} m is out of range"
                );
            }
        }
        assert_eq!(model_of(SensorKind::Ideal), None);
    }

    /// A wall at 2 m on the left, a box at 1 m on the right: the emitter
    /// 7.5 cm to the right cannot light the wall's last fx·b·(1/1 − 1/2) =
    /// 3.75 columns before the box (structured light), and a time-of-flight
    /// camera (no baseline) mixes the two depths at the edge instead of
    /// dropping it.
    #[test]
    fn shadows_beside_nearer_surfaces_and_flying_pixels_at_edges() {
        let (w, h) = (40usize, 32usize);
        let edge = 20;
        let d: Vec<f32> = (0..w * h)
            .map(|i| if i % w < edge { 2.0 } else { 1.0 })
            .collect();
        let white = vec![255u8; w * h * 3];
        let c = capture(&d, &white, w as u32, h as u32);
        let sl = apply(&model_of(SensorKind::StructuredLight).unwrap(), &c, 5, 0);
        let missing = |o: &[f32], cols: std::ops::Range<usize>| {
            let n = (0..h)
                .flat_map(|y| cols.clone().map(move |x| y * w + x))
                .filter(|&i| o[i] == 0.0)
                .count();
            n as f64 / (h * cols.len()) as f64
        };
        assert_eq!(missing(&sl, edge - 3..edge), 1.0, "the shadow band");
        assert_eq!(missing(&sl, 0..edge - 5), 0.0, "the lit wall");
        assert_eq!(missing(&sl, edge + 1..w), 0.0, "the box");
        let tof = apply(&model_of(SensorKind::Tof).unwrap(), &c, 5, 0);
        assert_eq!(
            missing(&tof, 0..edge - 1),
            0.0,
            "no shadow without a baseline"
        );
        let mixed = (0..h)
            .flat_map(|y| [y * w + edge - 1, y * w + edge])
            .filter(|&i| tof[i] > 1.05 && tof[i] < 1.95)
            .count() as f64
            / (2 * h) as f64;
        assert!(
            (0.25..0.75).contains(&mixed),
            "{mixed} of the edge pixels mixed"
        );
        let sl_mixed = (0..h)
            .flat_map(|y| [y * w + edge - 1, y * w + edge])
            .filter(|&i| sl[i] > 0.0)
            .count();
        assert_eq!(sl_mixed, 0, "structured light drops its edges");
    }

    /// Black surfaces drop out with the kind's probability; white ones never.
    #[test]
    fn dark_surfaces_drop_out() {
        let (w, h) = (64u32, 64u32);
        let d = vec![1.5f32; (w * h) as usize];
        for kind in [
            SensorKind::StructuredLight,
            SensorKind::Stereo,
            SensorKind::Tof,
        ] {
            let m = model_of(kind).unwrap();
            let black = vec![0u8; (w * h * 3) as usize];
            let o = apply(&m, &capture(&d, &black, w, h), 9, 4);
            let dropped = o.iter().filter(|&&x| x == 0.0).count() as f64 / o.len() as f64;
            assert!(
                (dropped - m.dark_dropout).abs() < 0.05,
                "{kind:?}: {dropped}"
            );
        }
    }
}

#[cfg(test)]
mod colour_tests {
    use super::*;

    /// Noise on a flat grey image has σ = √(read² + shot·signal) to within
    /// 10 %; white balance holds for a whole video and exposure changes by
    /// frame; JPEG changes the image a little; everything is repeatable.
    #[test]
    fn colour_noise_gains_and_jpeg() {
        let (w, h) = (64u32, 64u32);
        let grey = vec![128u8; (w * h * 3) as usize];
        let plain = ColourModel {
            white_balance: 0.0,
            exposure: 0.0,
            jpeg_quality: 0,
            ..CONSUMER_COLOUR
        };
        let mut a = grey.clone();
        colour(&plain, &mut a, w, h, 3, 1).unwrap();
        let sd =
            (a.iter().map(|&v| (v as f64 - 128.0).powi(2)).sum::<f64>() / a.len() as f64).sqrt();
        let want = (plain.read_noise.powi(2) + plain.shot_noise * 128.0).sqrt();
        assert!((sd / want - 1.0).abs() < 0.10, "σ {sd:.3} vs {want:.3}");
        // Gains only: one video's channel ratios stay, its frames' levels move.
        let gains = ColourModel {
            read_noise: 0.0,
            shot_noise: 0.0,
            jpeg_quality: 0,
            ..CONSUMER_COLOUR
        };
        let frame = |seed: u64, t: u32| {
            let mut v = grey.clone();
            colour(&gains, &mut v, w, h, seed, t).unwrap();
            [v[0], v[1], v[2]]
        };
        let (f0, f1) = (frame(5, 0), frame(5, 1));
        assert_ne!(f0, f1, "exposure moves between frames");
        assert_ne!(f0, frame(6, 0), "another video, other gains");
        // One video's channel ratios stay (white balance), to rounding.
        let ratio = |f: [u8; 3]| f[0] as f64 / f[2] as f64;
        assert!((ratio(f0) - ratio(f1)).abs() < 0.02, "{f0:?} {f1:?}");
        // JPEG at quality 85 smooths part of the noise away: it changes the
        // noisy image by less than the noise itself, and never leaves it as
        // it was.
        let mut jpeg = a.clone();
        let only_jpeg = ColourModel {
            read_noise: 0.0,
            shot_noise: 0.0,
            white_balance: 0.0,
            exposure: 0.0,
            jpeg_quality: 85,
            shutter: 0.0,
        };
        colour(&only_jpeg, &mut jpeg, w, h, 3, 1).unwrap();
        let mae = jpeg
            .iter()
            .zip(&a)
            .map(|(x, y)| (*x as f64 - *y as f64).abs())
            .sum::<f64>()
            / a.len() as f64;
        assert!(
            mae > 0.5 && mae < sd,
            "JPEG mean absolute change {mae} (noise σ {sd})"
        );
        let mut again = grey.clone();
        colour(&CONSUMER_COLOUR, &mut again, w, h, 3, 1).unwrap();
        let mut twice = grey.clone();
        colour(&CONSUMER_COLOUR, &mut twice, w, h, 3, 1).unwrap();
        assert_eq!(again, twice);
    }
}
