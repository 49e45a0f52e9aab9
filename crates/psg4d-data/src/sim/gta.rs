//! The `gta` preset: third-person street and indoor scenes with people,
//! vehicles, animals and everyday objects, using PSG4D-GTA category names.

use super::body::{self, PersonPose};
use super::math::{Rng, Transform};
use super::raster::{Light, Material, Prim, Shape, View};
use super::world::{self, EntState, Posture, Role, SimEntity, WorldFrame};
use super::Scene;

pub const THINGS: &[&str] = &[
    "person",
    "car",
    "motorcycle",
    "truck",
    "dog",
    "bird",
    "bottle",
    "cup",
    "bag",
    "handbag",
    "suitcase",
    "chair",
    "sofa",
    "bench",
    "table",
    "tv",
    "laptop",
    "cell phone",
    "bin",
    "box",
    "door",
    "road barrier",
];
pub const STUFF: &[&str] = &[
    "sky", "floor", "ceiling", "ground", "wall", "grass", "fence", "stair", "window",
];
pub const PREDICATES: &[&str] = &[
    "walking on",
    "standing on",
    "sitting on",
    "lying on",
    "riding",
    "getting on",
    "getting off",
    "falling off",
    "talking to",
    "looking at",
    "walking toward",
    "walking away from",
    "following",
    "holding",
    "carrying",
    "drinking from",
    "dropping",
    "throwing",
    "picking up",
    "putting down",
    "pushing",
    "driving",
    "on",
    "next to",
    "in front of",
    "behind",
];

/// A generated `gta` video.
pub struct GtaScene {
    pub entities: Vec<SimEntity>,
    frames: u32,
    fps: f64,
    intr: psg4d_geometry::Intrinsics,
    mats: Vec<Material>,
    start: [f64; 2],
}

impl GtaScene {
    pub fn new(
        rng: &mut Rng,
        _index: usize,
        frames: u32,
        width: u32,
        height: u32,
        fps: f64,
        _scene: Option<Scene>,
    ) -> Self {
        let ent = |id: u32, c: &str, thing: bool, role: Role| SimEntity {
            id,
            category: c.into(),
            thing,
            role,
            container: false,
        };
        GtaScene {
            entities: vec![
                ent(1, "ground", false, Role::Surface),
                ent(2, "sky", false, Role::Backdrop),
                ent(3, "person", true, Role::Person),
            ],
            frames,
            fps,
            intr: world::intrinsics(width, height, 0.9),
            mats: vec![
                world::material("ground", rng),
                Material::plain([0.55, 0.7, 0.9]),
                world::material("shirt", rng),
            ],
            start: [rng.range(-3.0, 0.0), rng.range(-1.0, 1.0)],
        }
    }

    pub fn light(&self) -> Light {
        world::light([0.4, -0.3, 1.0])
    }

    pub fn frame(&mut self, t: u32) -> WorldFrame {
        let mut shapes = Vec::new();
        let mut states = vec![EntState::default(); 3];
        shapes.push(Shape {
            prim: Prim::Quad,
            transform: Transform::translate([10.0, 0.0, 0.0])
                .then(&Transform::scaling([80.0, 80.0, 1.0])),
            material: self.mats[0],
            id: 1,
        });
        shapes.push(Shape {
            prim: Prim::Quad,
            transform: Transform::translate([60.0, 0.0, 10.0])
                .then(&Transform::pitch_y(std::f64::consts::FRAC_PI_2))
                .then(&Transform::scaling([40.0, 200.0, 1.0])),
            material: self.mats[1],
            id: 2,
        });
        let secs = t as f64 / self.fps;
        let pelvis = [self.start[0] + 1.2 * secs, self.start[1], 0.92];
        let pose = PersonPose {
            pelvis,
            heading: 0.0,
            phase: secs * 7.0,
            stride: 0.45,
            sit: 0.0,
            tilt: 0.0,
            hands: [None, None],
            look: None,
            height: 1.0,
        };
        let skin = Material::plain([0.8, 0.6, 0.5]);
        let j = body::person(&pose, skin, self.mats[2], self.mats[0], 3, &mut shapes);
        let (lo, hi) = world::bounds(&shapes[2..]);
        states[2] = EntState {
            pos: j.pelvis,
            lo,
            hi,
            support: Some(0),
            posture: Posture::Walk,
            head: Some(j.head),
            gaze: Some(j.gaze),
            ..Default::default()
        };
        states[0].hi = [50.0, 40.0, 0.0];
        states[0].lo = [-30.0, -40.0, -0.01];
        let (c2w, w2c) = world::look_at([-6.0, -6.0, 2.2], [0.0, 0.0, 1.0]);
        let _ = self.frames;
        WorldFrame {
            shapes,
            states,
            view: View {
                intrinsics: self.intr,
                world_to_camera: w2c,
                near: 0.1,
            },
            camera_to_world: c2w,
        }
    }
}
