//! What a scenario tells the renderer and the relation extractor each frame.

use super::math::{cross, normalize, sub, Transform, V3};
use super::raster::{Light, Material, Shape, View};
use psg4d_geometry::Intrinsics;

/// An entity of a simulated video.
#[derive(Debug, Clone, PartialEq)]
pub struct SimEntity {
    /// Entity id (1-based; the panoptic value).
    pub id: u32,
    pub category: String,
    pub thing: bool,
    pub role: Role,
    /// Things can be put into it.
    pub container: bool,
}

/// What kind of body an entity is, for the relation rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Person,
    Hand,
    Animal,
    Vehicle,
    Object,
    /// A surface others stand or rest on (floor, ground, table top, stair).
    Surface,
    /// Other stuff (wall, sky, window, …).
    Backdrop,
}

/// What a person is doing with their body (from the pose, not a label).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Posture {
    #[default]
    Stand,
    Walk,
    Sit,
    Lie,
}

/// The physical state of one entity at one frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EntState {
    /// Reference point (centre of the body), world.
    pub pos: V3,
    /// World bounding box.
    pub lo: V3,
    pub hi: V3,
    /// The hand or person holding it.
    pub held_by: Option<usize>,
    /// Entities it touches (hand on an object, person on a vehicle).
    pub contacts: Vec<usize>,
    /// What it rests on.
    pub support: Option<usize>,
    /// Hinge opening, radians.
    pub hinge: f64,
    /// Tilt from upright, radians.
    pub tilt: f64,
    /// People: head position, gaze direction, posture, gesturing.
    pub head: Option<V3>,
    pub gaze: Option<V3>,
    pub posture: Posture,
    pub gesturing: bool,
    /// Who last let go of it, and the frame.
    pub released: Option<(usize, u32)>,
    /// Seated inside (vehicles).
    pub inside: Option<usize>,
}

/// One frame of a scenario: the shapes to draw, per-entity states, camera.
pub struct WorldFrame {
    pub shapes: Vec<Shape>,
    pub states: Vec<EntState>,
    pub view: View,
    pub camera_to_world: Transform,
}

/// A camera at `eye` looking at `target` (world Z up), as camera-to-world
/// (+X right, +Y down, +Z forward) and world-to-camera transforms.
pub fn look_at(eye: V3, target: V3) -> (Transform, Transform) {
    let f = normalize(sub(target, eye));
    let r = normalize(cross(f, [0.0, 0.0, 1.0]));
    let d = cross(f, r);
    let c2w = Transform {
        r: [[r[0], d[0], f[0]], [r[1], d[1], f[1]], [r[2], d[2], f[2]]],
        t: eye,
    };
    let rt = [[r[0], r[1], r[2]], [d[0], d[1], d[2]], [f[0], f[1], f[2]]];
    let w2c = Transform {
        r: rt,
        t: [
            -(rt[0][0] * eye[0] + rt[0][1] * eye[1] + rt[0][2] * eye[2]),
            -(rt[1][0] * eye[0] + rt[1][1] * eye[1] + rt[1][2] * eye[2]),
            -(rt[2][0] * eye[0] + rt[2][1] * eye[1] + rt[2][2] * eye[2]),
        ],
    };
    (c2w, w2c)
}

/// Pinhole intrinsics for a horizontal focal length of `f_rel × width`,
/// principal point at the image centre (pixel-centre convention).
pub fn intrinsics(width: u32, height: u32, f_rel: f64) -> Intrinsics {
    Intrinsics {
        fx: f_rel * width as f64,
        fy: f_rel * width as f64,
        cx: (width as f64 - 1.0) / 2.0,
        cy: (height as f64 - 1.0) / 2.0,
        width,
        height,
    }
}

/// World bounding box of shapes with a given id (unit primitives fit in
/// the unit cube).
pub fn bounds(shapes: &[Shape]) -> (V3, V3) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for s in shapes {
        let r = &s.transform.r;
        // A quad is flat: its local Z has no extent.
        let dz = if s.prim == super::raster::Prim::Quad {
            0.0
        } else {
            1.0
        };
        for i in 0..3 {
            let h = 0.5 * (r[i][0].abs() + r[i][1].abs() + dz * r[i][2].abs());
            lo[i] = lo[i].min(s.transform.t[i] - h);
            hi[i] = hi[i].max(s.transform.t[i] + h);
        }
    }
    (lo, hi)
}

/// Sets a state's bounding box and centre from the shapes drawn for it.
pub fn set_bounds(state: &mut EntState, shapes: &[Shape]) {
    let (lo, hi) = bounds(shapes);
    state.lo = lo;
    state.hi = hi;
    state.pos = [
        (lo[0] + hi[0]) / 2.0,
        (lo[1] + hi[1]) / 2.0,
        (lo[2] + hi[2]) / 2.0,
    ];
}

/// Default lighting of the presets.
pub fn light(towards: V3) -> Light {
    Light {
        towards,
        ambient: 0.38,
        colour: [1.0; 3],
    }
}

/// Colour palettes: categories draw from overlapping subsets of one pool,
/// so colour alone does not give the class away.
pub const POOL: [[f32; 3]; 16] = [
    [0.80, 0.20, 0.18],
    [0.20, 0.45, 0.80],
    [0.25, 0.65, 0.30],
    [0.90, 0.75, 0.20],
    [0.55, 0.30, 0.65],
    [0.90, 0.50, 0.15],
    [0.30, 0.70, 0.75],
    [0.75, 0.75, 0.72],
    [0.35, 0.35, 0.38],
    [0.60, 0.40, 0.25],
    [0.85, 0.55, 0.60],
    [0.45, 0.55, 0.20],
    [0.15, 0.20, 0.40],
    [0.95, 0.92, 0.85],
    [0.50, 0.15, 0.20],
    [0.65, 0.80, 0.45],
];

/// A random material for a category: a colour from the category's palette
/// (six pool entries chosen by the name, overlapping other categories'),
/// plain or with stripes, checkers or noise.
pub fn material(category: &str, rng: &mut psg4d_core::Rng) -> Material {
    let h = category
        .bytes()
        .fold(7u64, |a, b| a.wrapping_mul(31).wrapping_add(b as u64));
    let pick = (h as usize + 3 * rng.below(6)) % POOL.len();
    let colour = POOL[pick];
    let second = POOL[(pick + 5 + rng.below(4)) % POOL.len()];
    use super::raster::Texture;
    let texture = match rng.below(4) {
        0 => Texture::Plain,
        1 => Texture::Stripes {
            colour: second,
            period: rng.range(0.15, 0.4) as f32,
            axis: rng.below(3) as u8,
        },
        2 => Texture::Checker {
            colour: second,
            size: rng.range(0.15, 0.35) as f32,
        },
        _ => Texture::Noise {
            amp: 0.25,
            size: rng.range(0.08, 0.2) as f32,
            seed: rng.next_u64() as u32,
        },
    };
    Material { colour, texture }
}
