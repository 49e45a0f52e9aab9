//! The synthetic 4D world: procedural scenes rendered by a software
//! rasteriser into RGB-D videos with exact panoptic masks, and dynamic scene
//! graphs whose relations are computed from the simulated state, written in
//! the native, PSG4D-GTA or PSG4D-HOI layout.
//!
//! Deterministic: a video depends only on (preset, seed, split, index,
//! options), all maths that could differ between platforms goes through
//! `libm`, and videos are generated independently (in parallel), so the
//! same command gives byte-identical trees anywhere.
//!
//! Generates data only: reading datasets and the layouts' file formats are
//! `psg4d-data`'s (whose writers this crate uses), the seeded random
//! generator is `psg4d-core`'s ([`psg4d_core::Rng`]), and nothing here
//! knows about models (`psg4d-model`) or scoring (`psg4d-eval`).

pub mod benchmark;
pub mod blur;
pub mod body;
pub mod gta;
pub mod hoi;
pub mod math;
pub mod objects;
pub mod predicates;
pub mod raster;
pub mod relations;
pub mod sensor;
pub mod world;
pub mod write;

use psg4d_core::{Entity, Mask, MaskTube, Modality, Rle, Rng, SceneGraph4D, Vocabulary};
use psg4d_data::{DataError, Result};
use raster::Frame;
use relations::{Rules, Seen};
use std::path::Path;
use world::{EntState, SimEntity, WorldFrame};

/// Which world to build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// Egocentric table-top with hands (HOI4D-like).
    Hoi,
    /// Third-person street and indoor scenes with people and vehicles (GTA-like).
    Gta,
}

impl Preset {
    pub fn name(self) -> &'static str {
        match self {
            Preset::Hoi => "hoi",
            Preset::Gta => "gta",
        }
    }

    /// The preset's vocabulary (fixed, so every video shares it).
    /// Its predicates come in two groups: `temporal`, the pairs that only
    /// the order of frames tells apart (picking up / putting down, opening
    /// / closing, pushing / pulling, getting on / off, walking toward /
    /// away from), and `static`, the rest (decided by one frame's
    /// geometry or contact, or by a short event).
    pub fn vocabulary(self) -> Vocabulary {
        let (things, stuff, predicates, temporal) = match self {
            Preset::Hoi => (hoi::THINGS, hoi::STUFF, hoi::PREDICATES, hoi::TEMPORAL),
            Preset::Gta => (gta::THINGS, gta::STUFF, gta::PREDICATES, gta::TEMPORAL),
        };
        let mut v = Vocabulary::from_strs(things, stuff, predicates);
        let fixed: Vec<&str> = predicates
            .iter()
            .copied()
            .filter(|p| !temporal.contains(p))
            .collect();
        v.set_predicate_groups(&[("temporal", temporal), ("static", &fixed)]);
        v
    }
}

/// Named scripted scenes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scene {
    /// The paper's robot demo: a person drinks from a bottle, drops it on
    /// the floor and walks away (gta preset).
    DrinkDrop,
    /// The same, but the person keeps the bottle and walks away carrying
    /// it (a negative for the robot: nothing to pick up).
    DrinkKeep,
    /// The person drinks, puts the bottle on a table in front and walks
    /// away (a negative).
    DrinkTable,
    /// A bottle stands on a table; a person walks past it (a negative).
    WalkBy,
    /// The four robot scenes in turn by video index (drink-drop,
    /// drink-keep, drink-table, walk-by, drink-drop, …): training data for
    /// a robot that must tell a drop from the rest.
    Robot,
}

impl Scene {
    /// Every robot scene, the demo's first.
    pub const ALL: [Scene; 4] = [
        Scene::DrinkDrop,
        Scene::DrinkKeep,
        Scene::DrinkTable,
        Scene::WalkBy,
    ];

    /// The scene's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Scene::DrinkDrop => "drink-drop",
            Scene::DrinkKeep => "drink-keep",
            Scene::DrinkTable => "drink-table",
            Scene::WalkBy => "walk-by",
            Scene::Robot => "robot",
        }
    }

    /// The scene a name gives.
    pub fn from_name(name: &str) -> Option<Scene> {
        Scene::ALL
            .into_iter()
            .chain([Scene::Robot])
            .find(|s| s.name() == name)
    }

    /// The scene video `index` plays (`robot` takes turns).
    pub fn for_video(self, index: usize) -> Scene {
        match self {
            Scene::Robot => Scene::ALL[index % Scene::ALL.len()],
            s => s,
        }
    }
}

/// Which scene generator draws each video's content.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scenes {
    /// The first generator: `hoi` table objects are a window over the
    /// category list chosen by the video's index, episode kinds and `gta`
    /// acts and dressing rotate with the index. Existing datasets and the
    /// numbers measured on them reproduce with it. It is the default of
    /// this type so that run files written before the field existed read
    /// as what made them; `psg4d simulate` and `psg4d.simulate` default to
    /// [`Scenes::V2`].
    #[default]
    V1,
    /// Drawn from the seed: `hoi` tables hold 3 to 8 objects dealt from a
    /// per-split shuffled deck of the categories (every category as often
    /// as the others over a split, in combinations no index fixes), episode
    /// kinds from the video's own stream; `gta` acts and dressing start at
    /// a phase drawn from the video's stream.
    V2,
    /// v2's compositions (objects dealt, episodes and `gta` rotations
    /// drawn) with v1's appearance (fixed camera, light and proportions):
    /// the benchmark's *novel compositions* set.
    #[serde(rename = "v2-compositions")]
    V2Compositions,
    /// v1's compositions with v2's appearance (cameras, lights and object
    /// proportions drawn): the benchmark's *novel appearance* set.
    #[serde(rename = "v2-appearance")]
    V2Appearance,
}

impl Scenes {
    pub fn is_v1(&self) -> bool {
        *self == Scenes::V1
    }

    /// The generators' names, as `--scenes` and run files spell them.
    pub const NAMES: [&'static str; 4] = ["v1", "v2", "v2-compositions", "v2-appearance"];

    /// The generator called `name` (one of [`Scenes::NAMES`]).
    pub fn from_name(name: &str) -> std::result::Result<Self, String> {
        Ok(match name {
            "v1" => Scenes::V1,
            "v2" => Scenes::V2,
            "v2-compositions" => Scenes::V2Compositions,
            "v2-appearance" => Scenes::V2Appearance,
            _ => {
                return Err(format!(
                    "scenes: expected one of {}, got {name:?}",
                    Self::NAMES.join(", ")
                ))
            }
        })
    }

    /// Whether objects, episodes and acts are drawn from the seed.
    pub fn draws_compositions(&self) -> bool {
        matches!(self, Scenes::V2 | Scenes::V2Compositions)
    }

    /// Whether cameras, lights and proportions are drawn per video.
    pub fn draws_appearance(&self) -> bool {
        matches!(self, Scenes::V2 | Scenes::V2Appearance)
    }
}

/// Depth sensor model applied to the written depth (masks stay exact).
/// The fields after `disparity_step` are 0 (off) unless set, and are left
/// out of run files when they are, so datasets written before they
/// existed read and resume unchanged.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SensorModel {
    /// Noise standard deviation at 1 m (grows with depth squared), metres.
    pub noise_at_1m: f64,
    /// Depth beyond which the sensor returns nothing, metres.
    pub max_range: f64,
    /// Relative depth jump between neighbours that makes an edge pixel missing.
    pub edge_jump: f64,
    /// Quantisation step of the disparity (1/z), 1/metres.
    pub disparity_step: f64,
    /// Depth below which the sensor returns nothing, metres.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub min_range: f64,
    /// Baseline between the camera and the emitter (structured light) or
    /// the second camera (stereo) along the camera's +x, metres: a surface
    /// point the emitter cannot see (behind a nearer surface, as seen from
    /// there) has no depth.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub shadow_baseline: f64,
    /// At a depth edge, the chance that a pixel reports a depth between the
    /// two surfaces (a time-of-flight camera's mixed pixels) instead of none.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub flying_pixels: f64,
    /// The chance that a black pixel reports no depth (too little returned
    /// light), falling linearly to 0 at 15 % luminance.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub dark_dropout: f64,
    /// The colour camera's noise and processing (none unless set).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour: Option<ColourModel>,
}

/// The colour camera of a sensor: what the written RGB goes through. The
/// depth model sees the clean image (its dark-surface dropout is about
/// reflectance, not noise).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ColourModel {
    /// Read noise, standard deviation in 8-bit levels.
    pub read_noise: f64,
    /// Shot noise: the variance in levels² per level of signal.
    pub shot_noise: f64,
    /// White balance: standard deviation of each channel's gain, drawn once
    /// per video.
    pub white_balance: f64,
    /// Exposure: standard deviation of the log of the frame's gain, drawn
    /// per frame.
    pub exposure: f64,
    /// JPEG quality the frame is compressed with before it is written (as
    /// a PNG of the decompressed image); 0 = no compression.
    pub jpeg_quality: u8,
    /// Shutter time, seconds: the colour integrates the scene over this
    /// long around the frame's instant, so moving things blur along their
    /// simulated paths ([`blur`]); 0 = an instantaneous shutter (no blur).
    /// At most one frame interval.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub shutter: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// The split fractions of `psg4d simulate`: every video in `split` when
/// one is named, else train / val / test at 70 / 15 / 15 %.
pub fn split_fractions(split: Option<String>) -> Vec<(String, f64)> {
    match split {
        Some(name) => vec![(name, 1.0)],
        None => vec![
            ("train".into(), 0.7),
            ("val".into(), 0.15),
            ("test".into(), 0.15),
        ],
    }
}

/// Options of one `psg4d simulate` run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SimConfig {
    pub preset: Preset,
    pub videos: usize,
    pub frames: u32,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    pub seed: u64,
    /// Split names and the fraction of videos each gets (in order).
    pub splits: Vec<(String, f64)>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene: Option<Scene>,
    /// With a scene: only every N-th video of each split (index 0, N, 2N…)
    /// plays it; the others are the preset's ordinary random scenes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene_every: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor: Option<SensorModel>,
    /// When not empty, each video's sensor is one of these, drawn from a
    /// stream of its own (`--sensor mixed`, or a list such as
    /// `ideal,mixed`); `None` is exact depth (`null` in the run file).
    /// `sensor` is then unset.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sensors: Vec<Option<SensorModel>>,
    /// The scene generator (v1 unless set; absent from the run files of
    /// v1 datasets, which therefore read and resume as before).
    #[serde(default, skip_serializing_if = "Scenes::is_v1")]
    pub scenes: Scenes,
}

impl SimConfig {
    /// Checks every option before any work starts.
    pub fn check(&self) -> std::result::Result<(), String> {
        if self.videos == 0 {
            return Err("--videos: expected at least 1 video".into());
        }
        if self.frames < 2 {
            return Err(format!(
                "--frames: expected at least 2 frames, got {}",
                self.frames
            ));
        }
        if self.width < 16 || self.height < 16 || self.width > 4096 || self.height > 4096 {
            return Err(format!(
                "--size: expected WxH between 16x16 and 4096x4096, got {}x{}",
                self.width, self.height
            ));
        }
        if !(self.fps.is_finite() && self.fps > 0.0 && self.fps <= 240.0) {
            return Err(format!(
                "--fps: expected a frame rate in (0, 240], got {}",
                self.fps
            ));
        }
        if let Some(scene) = self.scene.filter(|_| self.preset != Preset::Gta) {
            return Err(format!("--scene {}: needs --preset gta", scene.name()));
        }
        match (self.scene, self.scene_every) {
            (_, Some(0)) => return Err("--scene-every: expected at least 1".into()),
            (None, Some(_)) => return Err("--scene-every: needs --scene".into()),
            _ => {}
        }
        if self.splits.is_empty()
            || self
                .splits
                .iter()
                .any(|(_, f)| !(f.is_finite() && *f >= 0.0))
        {
            return Err("splits: expected names with non-negative fractions".into());
        }
        for m in self.sensor.iter().chain(self.sensors.iter().flatten()) {
            if let Some(c) = &m.colour {
                if !(c.shutter.is_finite() && c.shutter >= 0.0 && c.shutter * self.fps <= 1.0) {
                    return Err(format!(
                        "--shutter: expected 0 to one frame interval (1/{} s), got {} s",
                        self.fps, c.shutter
                    ));
                }
            }
        }
        Ok(())
    }

    /// Sets the shutter time of every colour camera this run's sensors
    /// have (`--shutter`); false, changing nothing, when none has one.
    pub fn set_shutter(&mut self, seconds: f64) -> bool {
        let mut any = false;
        for c in self
            .sensor
            .iter_mut()
            .chain(self.sensors.iter_mut().flatten())
            .filter_map(|m| m.colour.as_mut())
        {
            c.shutter = seconds;
            any = true;
        }
        any
    }

    /// `(split, index within split)` of every video, in order.
    pub fn plan(&self) -> Vec<(String, usize)> {
        // Largest remainders, after giving each non-empty split one video
        // when there are enough to go round.
        let total: f64 = self.splits.iter().map(|s| s.1).sum();
        let exact: Vec<f64> = self
            .splits
            .iter()
            .map(|s| s.1 / total * self.videos as f64)
            .collect();
        let mut counts: Vec<usize> = exact.iter().map(|x| x.floor() as usize).collect();
        let mut left = self.videos - counts.iter().sum::<usize>();
        for (i, c) in counts.iter_mut().enumerate() {
            if left > 0 && *c == 0 && exact[i] > 0.0 {
                *c = 1;
                left -= 1;
            }
        }
        let mut order: Vec<usize> = (0..counts.len()).collect();
        order.sort_by(|&a, &b| {
            (exact[b] - exact[b].floor())
                .total_cmp(&(exact[a] - exact[a].floor()))
                .then(a.cmp(&b))
        });
        for &i in order.iter().cycle().take(left) {
            counts[i] += 1;
        }
        let mut out = Vec::new();
        for ((name, _), n) in self.splits.iter().zip(counts) {
            for j in 0..n {
                out.push((name.clone(), j));
            }
        }
        out
    }

    /// The random stream of one video: splits get disjoint streams.
    pub fn rng(&self, split: &str, index: usize) -> Rng {
        Rng::derive(self.seed ^ split_hash(split), index as u64 + 1)
    }

    /// The sensor model of one video: `sensor`, or with a mix one of
    /// `sensors` drawn from a stream disjoint from the video's own (so the
    /// scene is the same with and without the mix).
    pub fn sensor_for(&self, split: &str, index: usize) -> Option<&SensorModel> {
        if self.sensors.is_empty() {
            return self.sensor.as_ref();
        }
        let mut r = Rng::derive(
            self.seed ^ split_hash(split) ^ 0x5e45_0a11_0c8e_0002,
            index as u64,
        );
        self.sensors[r.below(self.sensors.len())].as_ref()
    }

    /// With a mix of sensors: per split (in plan order), how many videos
    /// got each model, by [`sensor::name_of`] in the order the mix lists
    /// them (each name once). Empty without a mix.
    pub fn sensor_counts(&self) -> Vec<(String, Vec<(&'static str, usize)>)> {
        if self.sensors.is_empty() {
            return Vec::new();
        }
        let mut names: Vec<&'static str> = Vec::new();
        for m in &self.sensors {
            let n = sensor::name_of(m.as_ref());
            if !names.contains(&n) {
                names.push(n);
            }
        }
        let mut out: Vec<(String, Vec<(&'static str, usize)>)> = Vec::new();
        for (split, i) in self.plan() {
            if out.last().is_none_or(|(s, _)| *s != split) {
                out.push((split.clone(), names.iter().map(|&n| (n, 0)).collect()));
            }
            let n = sensor::name_of(self.sensor_for(&split, i));
            let row = &mut out.last_mut().expect("pushed above").1;
            if let Some(c) = row.iter_mut().find(|(name, _)| *name == n) {
                c.1 += 1;
            }
        }
        out
    }

    /// The split-level stream that deals `hoi` table objects with
    /// [`Scenes::V2`] (disjoint from every video's stream).
    pub fn deck_rng(&self, split: &str) -> Rng {
        Rng::derive(self.seed ^ split_hash(split) ^ 0xdec4_0bec_5eed_0001, 0)
    }

    fn rules(&self) -> Rules {
        Rules {
            fps: self.fps,
            scale: match self.preset {
                Preset::Hoi => 1.0,
                Preset::Gta => 8.0,
            },
            speed: match self.preset {
                Preset::Hoi => 1.0,
                Preset::Gta => 0.6,
            },
            min_pixels: ((self.width * self.height) / 16000).max(3),
        }
    }
}

/// FNV-1a of a split's name: what makes the splits' streams disjoint.
fn split_hash(split: &str) -> u64 {
    split.bytes().fold(0xcbf2_9ce4_8422_2325u64, |a, b| {
        (a ^ b as u64).wrapping_mul(0x100_0000_01b3)
    })
}

/// A scenario being played.
pub enum Scenario {
    Hoi(Box<hoi::HoiScene>),
    Gta(Box<gta::GtaScene>),
}

impl Scenario {
    pub fn new(cfg: &SimConfig, split: &str, index: usize) -> Self {
        let mut rng = cfg.rng(split, index);
        let scene = cfg
            .scene
            .filter(|_| cfg.scene_every.is_none_or(|n| index.is_multiple_of(n)))
            .map(|s| s.for_video(index));
        match cfg.preset {
            Preset::Hoi => {
                let dealt = cfg
                    .scenes
                    .draws_compositions()
                    .then(|| hoi::dealt_objects(&mut cfg.deck_rng(split), index));
                Scenario::Hoi(Box::new(hoi::HoiScene::new(
                    &mut rng,
                    index,
                    cfg.frames,
                    cfg.width,
                    cfg.height,
                    dealt,
                    cfg.scenes.draws_appearance(),
                )))
            }
            Preset::Gta => {
                // v2: the index-driven rotations start at a phase of the
                // video's own drawing.
                let phase = if cfg.scenes.draws_compositions() {
                    rng.below(1 << 20)
                } else {
                    index
                };
                let mut s = gta::GtaScene::new(
                    &mut rng, phase, cfg.frames, cfg.width, cfg.height, cfg.fps, scene,
                );
                if cfg.scenes.draws_appearance() {
                    s.vary_appearance(&mut rng);
                }
                Scenario::Gta(Box::new(s))
            }
        }
    }

    pub fn entities(&self) -> &[SimEntity] {
        match self {
            Scenario::Hoi(s) => &s.entities,
            Scenario::Gta(s) => &s.entities,
        }
    }

    pub fn frame(&mut self, t: u32) -> WorldFrame {
        match self {
            Scenario::Hoi(s) => s.frame(t),
            Scenario::Gta(s) => s.frame(t),
        }
    }

    pub fn light(&self) -> raster::Light {
        match self {
            Scenario::Hoi(s) => s.light(),
            Scenario::Gta(s) => s.light(),
        }
    }

    pub fn background(&self) -> [u8; 3] {
        match self {
            Scenario::Hoi(s) => s.background(),
            Scenario::Gta(_) => [150, 190, 230],
        }
    }
}

/// One finished frame handed to a writer.
pub struct FrameOut<'a> {
    pub t: u32,
    pub frame: &'a Frame,
    /// Depth as written (after the sensor model), metres, 0 = missing.
    pub depth: &'a [f32],
    pub world: &'a WorldFrame,
    pub entities: &'a [SimEntity],
}

/// Renders one video, handing each frame to `sink`, and returns its scene
/// graph (relations computed from the states of all frames).
pub fn run_video(
    cfg: &SimConfig,
    split: &str,
    index: usize,
    id: &str,
    sink: &mut dyn FnMut(&FrameOut) -> Result<()>,
) -> Result<SceneGraph4D> {
    let mut scenario = Scenario::new(cfg, split, index);
    let entities = scenario.entities().to_vec();
    let light = scenario.light();
    let sensor = cfg.sensor_for(split, index);
    let mut frame = Frame::new(cfg.width, cfg.height);
    frame.background = scenario.background();
    let mut tubes: Vec<MaskTube> = vec![MaskTube::new(); entities.len()];
    let mut states: Vec<Vec<EntState>> = Vec::with_capacity(cfg.frames as usize);
    let mut seen: Vec<Vec<Seen>> = Vec::with_capacity(cfg.frames as usize);
    // Camera-space centroid of each entity's visible pixels, per tube frame.
    let mut centroids: Vec<Vec<Option<[f64; 3]>>> = vec![Vec::new(); entities.len()];
    let by_id: std::collections::HashMap<u32, usize> = entities
        .iter()
        .enumerate()
        .map(|(i, e)| (e.id, i))
        .collect();
    // With motion blur, each frame is rendered between its neighbours'
    // poses: the scenario runs one frame ahead, and the previous frame's
    // poses are kept.
    // The exposure in frame intervals, and the frame the instants render into.
    let mut shutter = sensor
        .and_then(|m| m.colour.as_ref())
        .map(|c| c.shutter * cfg.fps)
        .filter(|e| *e > 0.0)
        .map(|e| {
            let mut scratch = Frame::new(cfg.width, cfg.height);
            scratch.background = frame.background;
            (e, scratch)
        });
    let mut ahead: Option<WorldFrame> = None;
    let mut before: Option<(Vec<raster::Shape>, raster::View)> = None;
    for t in 0..cfg.frames {
        let wf = match ahead.take() {
            Some(wf) => wf,
            None => scenario.frame(t),
        };
        if shutter.is_some() && t + 1 < cfg.frames {
            ahead = Some(scenario.frame(t + 1));
        }
        raster::render(&wf.shapes, &wf.view, &light, &mut frame);
        let depth = match sensor {
            Some(m) => sensor::apply(
                m,
                &sensor::Capture {
                    depth: &frame.depth,
                    rgb: &frame.rgb,
                    width: cfg.width,
                    height: cfg.height,
                    fx: wf.view.intrinsics.fx,
                },
                cfg.seed ^ (index as u64) << 20,
                t,
            ),
            None => frame.depth.clone(),
        };
        if let Some((e, scratch)) = shutter.as_mut() {
            let poses = |shapes, view| blur::Poses { shapes, view };
            let prev = before.as_ref().map(|(s, v)| poses(s, v));
            let next = ahead.as_ref().map(|w| poses(&w.shapes, &w.view));
            let cur = poses(&wf.shapes, &wf.view);
            frame.rgb = blur::blurred_rgb(prev.as_ref(), &cur, next.as_ref(), *e, &light, scratch);
        }
        if let Some(c) = sensor.and_then(|m| m.colour.as_ref()) {
            sensor::colour(
                c,
                &mut frame.rgb,
                cfg.width,
                cfg.height,
                cfg.seed ^ (index as u64) << 20,
                t,
            )
            .map_err(|e| DataError::Sim(e.to_string()))?;
        }
        let masks = Rle::encode_labels(cfg.height, cfg.width, &frame.ids)
            .map_err(|e| DataError::Sim(e.to_string()))?;
        let mut fs = vec![Seen::default(); entities.len()];
        let mut sums = vec![0f64; entities.len()];
        let mut xyz = vec![[0f64; 3]; entities.len()];
        let k = wf.view.intrinsics;
        for (i, &id) in frame.ids.iter().enumerate() {
            if id == 0 {
                continue;
            }
            let e = by_id[&id];
            let (x, y) = ((i as u32) % cfg.width, (i as u32) / cfg.width);
            let s = &mut fs[e];
            if s.pixels == 0 {
                s.bbox = [x, y, x, y];
            } else {
                s.bbox = [
                    s.bbox[0].min(x),
                    s.bbox[1].min(y),
                    s.bbox[2].max(x),
                    s.bbox[3].max(y),
                ];
            }
            s.pixels += 1;
            let z = frame.depth[i] as f64;
            sums[e] += z;
            let p = k.back_project(x as f64, y as f64, z);
            for c in 0..3 {
                xyz[e][c] += p[c];
            }
        }
        for (e, s) in fs.iter_mut().enumerate() {
            if s.pixels > 0 {
                s.depth = sums[e] / s.pixels as f64;
                let n = s.pixels as f64;
                centroids[e].push(Some([xyz[e][0] / n, xyz[e][1] / n, xyz[e][2] / n]));
            }
        }
        for (id, rle) in masks {
            let e = by_id[&id];
            tubes[e]
                .push(t, Mask::Pixels(rle))
                .map_err(|e| DataError::Sim(e.to_string()))?;
        }
        sink(&FrameOut {
            t,
            frame: &frame,
            depth: &depth,
            world: &wf,
            entities: &entities,
        })?;
        states.push(wf.states);
        seen.push(fs);
        if shutter.is_some() {
            before = Some((wf.shapes, wf.view));
        }
    }
    let vocab = cfg.preset.vocabulary();
    let predicates: Vec<&str> = vocab.predicates().iter().map(String::as_str).collect();
    let relations = relations::extract(&entities, &states, &seen, &cfg.rules(), &predicates);
    let mut g = SceneGraph4D::new(
        id,
        cfg.frames,
        cfg.height,
        cfg.width,
        Modality::Rgbd,
        vocab.clone(),
    );
    g.fps = Some(cfg.fps);
    for ((e, tube), c) in entities.iter().zip(tubes).zip(centroids) {
        if tube.is_empty() {
            continue;
        }
        let mut ent = Entity::new(e.id, &e.category, tube);
        ent.centroids = Some(c);
        g.entities.push(ent);
    }
    let present: std::collections::HashSet<u32> = g.entities.iter().map(|e| e.id).collect();
    g.relations = relations
        .into_iter()
        .filter(|r| present.contains(&r.subject) && present.contains(&r.object))
        .collect();
    Ok(g)
}

/// Counts of one finished simulation.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SimReport {
    pub generated: usize,
    pub skipped: usize,
}

/// Simulates a dataset into `out` in `layout`; finished videos are skipped
/// (resumable). `progress` is told about every frame.
pub fn simulate(
    cfg: &SimConfig,
    layout: write::OutLayout,
    out: &Path,
    progress: &dyn psg4d_data::Progress,
) -> Result<SimReport> {
    cfg.check().map_err(DataError::Sim)?;
    write::simulate(cfg, layout, out, progress)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_predicate_is_in_exactly_one_group() {
        for preset in [Preset::Hoi, Preset::Gta] {
            let v = preset.vocabulary();
            let g = v.predicate_groups();
            assert_eq!(g.keys().collect::<Vec<_>>(), ["static", "temporal"]);
            assert!(v.predicate_group_problems().is_empty());
            for p in v.predicates() {
                let n = g.values().filter(|list| list.contains(p)).count();
                assert_eq!(n, 1, "{p}");
            }
        }
        assert_eq!(
            Preset::Hoi.vocabulary().predicate_groups()["temporal"],
            [
                "picking up",
                "putting down",
                "opening",
                "closing",
                "pushing",
                "pulling"
            ]
        );
    }

    fn cfg(videos: usize) -> SimConfig {
        SimConfig {
            preset: Preset::Hoi,
            videos,
            frames: 4,
            width: 32,
            height: 24,
            fps: 15.0,
            seed: 0,
            splits: vec![
                ("train".into(), 0.7),
                ("val".into(), 0.15),
                ("test".into(), 0.15),
            ],
            scene: None,
            scene_every: None,
            sensor: None,
            sensors: Vec::new(),
            scenes: Default::default(),
        }
    }

    #[test]
    fn splits_get_largest_remainders_and_one_video_each_when_possible() {
        let count = |n: usize, s: &str| cfg(n).plan().iter().filter(|(x, _)| x == s).count();
        assert_eq!(
            (count(4, "train"), count(4, "val"), count(4, "test")),
            (2, 1, 1)
        );
        assert_eq!(
            (count(50, "train"), count(50, "val"), count(50, "test")),
            (35, 8, 7)
        );
        assert_eq!(
            (count(1, "train"), count(1, "val"), count(1, "test")),
            (1, 0, 0)
        );
        assert_eq!(
            (count(10, "train"), count(10, "val"), count(10, "test")),
            (7, 2, 1)
        );
    }

    #[test]
    fn splits_draw_disjoint_random_streams() {
        let c = cfg(4);
        let mut a = c.rng("train", 0);
        let mut b = c.rng("val", 0);
        let mut a2 = c.rng("train", 0);
        assert_ne!(a.next_u64(), b.next_u64());
        assert_eq!(c.rng("train", 0).next_u64(), a2.next_u64());
    }

    /// A shutter changes the colour only: depth, masks and the scene graph
    /// are those of the instant, and the scenario run one frame ahead plays
    /// the same video. Blur moves light, it adds none: each frame's mean
    /// brightness stays within half a level.
    #[test]
    fn the_shutter_blurs_colour_only_and_keeps_its_brightness() {
        let camera = |shutter: f64| ColourModel {
            jpeg_quality: 0,
            shutter,
            ..sensor::CONSUMER_COLOUR
        };
        let base = SimConfig {
            frames: 12,
            width: 96,
            height: 72,
            sensor: sensor::model_of(sensor::SensorKind::Stereo).map(|m| SensorModel {
                colour: Some(camera(0.0)),
                ..m
            }),
            ..cfg(1)
        };
        let mut blurred = base.clone();
        blurred.sensor.as_mut().unwrap().colour = Some(camera(1.0 / 30.0));
        let run = |c: &SimConfig| {
            let mut frames = Vec::new();
            let g = run_video(c, "train", 0, "v", &mut |f| {
                frames.push((f.frame.rgb.clone(), f.depth.to_vec(), f.frame.ids.clone()));
                Ok(())
            })
            .unwrap();
            (g, frames)
        };
        let ((g0, f0), (g1, f1)) = (run(&base), run(&blurred));
        assert_eq!(g0, g1);
        let mut changed = 0;
        for ((rgb0, d0, ids0), (rgb1, d1, ids1)) in f0.iter().zip(&f1) {
            assert_eq!((d0, ids0), (d1, ids1));
            changed += rgb0.iter().zip(rgb1).filter(|(a, b)| a != b).count();
            let mean = |v: &[u8]| v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
            assert!((mean(rgb0) - mean(rgb1)).abs() < 0.5);
        }
        // The head sways and the hands drift: every frame moves a little.
        assert!(changed > 0);
        let mut bad = blurred;
        bad.sensor.as_mut().unwrap().colour = Some(camera(0.1));
        assert_eq!(
            bad.check().unwrap_err(),
            "--shutter: expected 0 to one frame interval (1/15 s), got 0.1 s"
        );
    }
}
