//! The `gta` preset: third-person street and garage scenes with people,
//! vehicles, animals and everyday objects, using PSG4D-GTA category names.
//!
//! A video is a set of *acts* played at the same time in different parts of
//! the scene (walking toward someone, following, talking, sitting down,
//! riding and falling off a motorcycle, driving, carrying and dropping or
//! throwing things, drinking, pushing), plus static dressing and an animal.
//! Acts only move bodies; the relations are read off the resulting state.

use super::body::{self, PersonJoints, PersonPose};
use super::math::{
    add, atan2, cos, lerp, norm, normalize, scale, sin, smooth, sub, Transform, V3,
};
use super::objects::{self, Spec};
use super::raster::{Light, Material, Prim, Shape, Texture, View};
use super::world::{self, EntState, Posture, Role, SimEntity, WorldFrame};
use super::Scene;
use psg4d_core::Rng;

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
/// The predicates only time tells apart (see `Preset::vocabulary`).
pub const TEMPORAL: &[&str] = &[
    "getting on",
    "getting off",
    "walking toward",
    "walking away from",
    "picking up",
    "putting down",
    "pushing",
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

const G: f64 = 9.81;

#[derive(Debug, Clone, Copy, PartialEq)]
enum End {
    PutDown,
    Drop,
    Throw,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Act {
    /// A walker approaches (or leaves) someone standing.
    Toward {
        stander: usize,
        walker: usize,
        c: [f64; 2],
        away: bool,
    },
    /// One person follows another along a path.
    Follow {
        leader: usize,
        follower: usize,
        c: [f64; 2],
    },
    /// Two people face each other and talk; one may leave.
    Talk {
        a: usize,
        b: usize,
        c: [f64; 2],
        leave: bool,
    },
    /// Walk to a seat, sit, stand up.
    Sit { p: usize, seat: usize, c: [f64; 2] },
    /// Walk to a motorcycle, get on, ride; stop and get off, or fall off.
    Ride {
        p: usize,
        moto: usize,
        c: [f64; 2],
        fall: bool,
    },
    /// Drive a car across the lane.
    Drive {
        p: usize,
        car: usize,
        y: f64,
        dir: f64,
    },
    /// Pick something up, carry it, then put it down, drop or throw it.
    Carry {
        p: usize,
        obj: usize,
        c: [f64; 2],
        end: End,
    },
    /// Drink from a bottle or cup; optionally drop it and walk away.
    Drink {
        p: usize,
        obj: usize,
        c: [f64; 2],
        drop: bool,
    },
    /// Push a box, bin or suitcase along the ground.
    Push { p: usize, obj: usize, c: [f64; 2] },
}

#[derive(Debug, Clone, Copy)]
struct Look {
    skin: Material,
    shirt: Material,
    trousers: Material,
    height: f64,
}

/// A placed static thing.
#[derive(Debug, Clone, Copy)]
struct Static {
    ent: usize,
    pose: Transform,
}

/// An animal: entity, walk start and end, and what a bird perches on.
type Animal = (usize, [f64; 2], [f64; 2], Option<usize>);

/// A generated `gta` video.
pub struct GtaScene {
    pub entities: Vec<SimEntity>,
    acts: Vec<Act>,
    statics: Vec<Static>,
    looks: Vec<Option<Look>>,
    mats: Vec<(Material, Material)>,
    stuff: Vec<(usize, Vec<(Prim, Transform)>)>,
    ground: usize,
    animal: Option<Animal>,
    frames: u32,
    fps: f64,
    intr: psg4d_geometry::Intrinsics,
    eye: V3,
    target: V3,
    pan: f64,
    sun: V3,
}

/// The rotation of slot acts across videos: every kind comes up equally often.
const ROTATION: [u8; 12] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11];
const SLOTS: [[f64; 2]; 6] = [
    [-3.2, -2.2],
    [0.2, -3.4],
    [3.4, -1.8],
    [-1.6, 1.2],
    [2.0, 1.6],
    [-0.4, -0.6],
];
const DRESSING: &[&str] = &[
    "bench",
    "bin",
    "road barrier",
    "door",
    "sofa",
    "chair",
    "suitcase",
    "bag",
    "handbag",
    "box",
];
const TABLE_TOP: &[&str] = &["laptop", "tv", "cup", "bottle", "cell phone"];

struct Ctx<'a> {
    shapes: &'a mut Vec<Shape>,
    states: &'a mut Vec<EntState>,
    ents: &'a [SimEntity],
    mats: &'a [(Material, Material)],
    looks: &'a [Option<Look>],
    ground: usize,
}

impl Ctx<'_> {
    fn id(&self, e: usize) -> u32 {
        self.ents[e].id
    }

    fn spec(&self, e: usize) -> Spec {
        gta_spec(&self.ents[e].category)
    }

    fn finish(&mut self, e: usize, from: usize) {
        world::set_bounds(&mut self.states[e], &self.shapes[from..]);
    }

    fn object(&mut self, e: usize, pose: Transform, open: f64) {
        let from = self.shapes.len();
        let (m, a) = self.mats[e];
        let id = self.id(e);
        objects::shapes(&self.spec(e), pose, open, m, a, id, self.shapes);
        self.finish(e, from);
    }

    fn person(
        &mut self,
        e: usize,
        pose: PersonPose,
        posture: Posture,
        support: Option<usize>,
    ) -> PersonJoints {
        let from = self.shapes.len();
        let look = self.looks[e].expect("a person");
        let id = self.id(e);
        let pose = PersonPose {
            height: look.height,
            ..pose
        };
        let j = body::person(&pose, look.skin, look.shirt, look.trousers, id, self.shapes);
        self.finish(e, from);
        let s = &mut self.states[e];
        s.pos = j.pelvis;
        s.head = Some(j.head);
        s.gaze = Some(j.gaze);
        s.posture = posture;
        s.support = support;
        s.tilt = pose.tilt;
        j
    }
}

/// Object sizes of this preset: hand-held things are drawn 1.6× larger
/// than life so they stay visible from a street camera at low resolution.
fn gta_spec(category: &str) -> Spec {
    let s = *objects::spec_of(category);
    match category {
        "bottle" | "cup" | "cell phone" | "handbag" => Spec {
            size: scale(s.size, 1.6),
            ..s
        },
        _ => s,
    }
}

/// Position along `from → to` during `[u0, u1]` (constant speed), the
/// heading, and whether the body is walking at `u`.
fn walk(from: [f64; 2], to: [f64; 2], u0: f64, u1: f64, u: f64) -> ([f64; 2], f64, bool) {
    let k = ((u - u0) / (u1 - u0)).clamp(0.0, 1.0);
    let p = [
        from[0] + (to[0] - from[0]) * k,
        from[1] + (to[1] - from[1]) * k,
    ];
    (p, atan2(to[1] - from[1], to[0] - from[0]), u > u0 && u < u1)
}

/// The posture of someone on their feet.
fn on_foot(moving: bool) -> Posture {
    if moving {
        Posture::Walk
    } else {
        Posture::Stand
    }
}

fn standing(xy: [f64; 2], heading: f64, h: f64) -> PersonPose {
    PersonPose {
        pelvis: [xy[0], xy[1], 0.92 * h],
        heading,
        phase: 0.0,
        stride: 0.0,
        sit: 0.0,
        tilt: 0.0,
        hands: [None, None],
        look: None,
        height: h,
    }
}

fn fwd(heading: f64) -> V3 {
    [cos(heading), sin(heading), 0.0]
}

fn left(heading: f64) -> V3 {
    [-sin(heading), cos(heading), 0.0]
}

/// Height of a free-falling body after `tau` seconds from `z0` with vertical speed `vz`, and the landing time.
fn ballistic(z0: f64, vz: f64, tau: f64) -> (f64, f64) {
    let land = (vz + (vz * vz + 2.0 * G * z0.max(0.0)).sqrt()) / G;
    let tt = tau.min(land);
    ((z0 + vz * tt - 0.5 * G * tt * tt).max(0.0), land)
}

impl GtaScene {
    pub fn new(
        rng: &mut Rng,
        index: usize,
        frames: u32,
        width: u32,
        height: u32,
        fps: f64,
        scene: Option<Scene>,
    ) -> Self {
        let outdoor = scene.is_none() && index % 3 != 2;
        let mut s = GtaScene {
            entities: Vec::new(),
            acts: Vec::new(),
            statics: Vec::new(),
            looks: Vec::new(),
            mats: Vec::new(),
            stuff: Vec::new(),
            ground: 0,
            animal: None,
            frames,
            fps,
            intr: world::intrinsics(width, height, if outdoor { 0.72 } else { 0.62 }),
            eye: if outdoor {
                [0.0, -12.5, 2.5]
            } else {
                [0.0, -11.0, 2.4]
            },
            target: [0.0, 0.0, 0.5],
            pan: rng.range(0.0, std::f64::consts::TAU),
            sun: normalize([rng.range(-0.6, 0.6), rng.range(-0.8, -0.2), 1.0]),
        };
        s.build_stuff(rng, outdoor);
        if scene == Some(Scene::DrinkDrop) {
            // Close, as a robot in the room would watch: the person about
            // 3 m away.
            s.eye = [0.7, -4.8, 1.5];
            s.target = [-0.2, -1.8, 0.8];
            let p = s.add_person(rng);
            let bottle = s.add_thing("bottle", Role::Object, rng);
            s.acts.push(Act::Drink {
                p,
                obj: bottle,
                c: [0.0, -2.0],
                drop: true,
            });
            s.dressing(rng, 1, index);
            return s;
        }
        // Six slot acts, rotating through the kinds with the video index.
        let mut drive_done = false;
        for (k, c) in SLOTS.iter().enumerate() {
            let kind = ROTATION[(index * SLOTS.len() + k) % ROTATION.len()];
            let act = match kind {
                0 => s.ride(rng, *c, true),
                1 => s.carry(
                    rng,
                    *c,
                    &["bag", "suitcase", "box", "handbag", "bottle"],
                    End::Drop,
                ),
                2 => {
                    let p = s.add_person(rng);
                    let seat =
                        s.add_thing(["chair", "bench", "sofa"][index % 3], Role::Object, rng);
                    Act::Sit { p, seat, c: *c }
                }
                3 => {
                    let p = s.add_person(rng);
                    let obj = s.add_thing(
                        if (index / 4).is_multiple_of(2) {
                            "bottle"
                        } else {
                            "cup"
                        },
                        Role::Object,
                        rng,
                    );
                    Act::Drink {
                        p,
                        obj,
                        c: *c,
                        drop: !(index / 2).is_multiple_of(2),
                    }
                }
                4 => {
                    let (leader, follower) = (s.add_person(rng), s.add_person(rng));
                    Act::Follow {
                        leader,
                        follower,
                        c: *c,
                    }
                }
                5 => s.ride(rng, *c, false),
                6 => s.carry(
                    rng,
                    *c,
                    &["bag", "box", "handbag", "bottle", "cup"],
                    End::Throw,
                ),
                7 => {
                    let (a, b) = (s.add_person(rng), s.add_person(rng));
                    Act::Talk {
                        a,
                        b,
                        c: *c,
                        leave: (index / 2).is_multiple_of(2),
                    }
                }
                8 => {
                    let p = s.add_person(rng);
                    let obj = s.add_thing(["box", "bin", "suitcase"][index % 3], Role::Object, rng);
                    Act::Push { p, obj, c: *c }
                }
                9 => s.carry(
                    rng,
                    *c,
                    &["bag", "suitcase", "box", "handbag"],
                    End::PutDown,
                ),
                10 if !drive_done => {
                    drive_done = true;
                    let p = s.add_person(rng);
                    let car = s.add_thing("car", Role::Vehicle, rng);
                    Act::Drive {
                        p,
                        car,
                        y: if outdoor { 4.6 } else { 3.6 },
                        dir: if rng.chance(0.5) { 1.0 } else { -1.0 },
                    }
                }
                _ => {
                    let (stander, walker) = (s.add_person(rng), s.add_person(rng));
                    Act::Toward {
                        stander,
                        walker,
                        c: *c,
                        away: !(index / 2).is_multiple_of(2),
                    }
                }
            };
            s.acts.push(act);
        }
        s.dressing(rng, 3, index);
        // Background traffic: a parked truck or car outdoors.
        if outdoor {
            let cat = if index.is_multiple_of(2) {
                "truck"
            } else {
                "car"
            };
            let v = s.add_thing(cat, Role::Vehicle, rng);
            let x = if rng.chance(0.5) { -7.5 } else { 7.5 };
            s.statics.push(Static {
                ent: v,
                pose: Transform::yaw(
                    std::f64::consts::FRAC_PI_2 * if x > 0.0 { 1.0 } else { -1.0 },
                    [x, 3.5, 0.0],
                ),
            });
        }
        // An animal: a dog walking across, or a bird perched that flies off.
        if index.is_multiple_of(2) {
            let dog = s.add_thing("dog", Role::Animal, rng);
            s.animal = Some((dog, [-6.0, -5.0], [6.0, -4.0], None));
        } else {
            let bird = s.add_thing("bird", Role::Animal, rng);
            let perch = s.statics.iter().map(|st| st.ent).find(|&e| {
                matches!(
                    s.entities[e].category.as_str(),
                    "table" | "bench" | "road barrier" | "bin"
                )
            });
            s.animal = Some((bird, [0.0, 0.0], [0.0, 0.0], perch));
        }
        s
    }

    fn ride(&mut self, rng: &mut Rng, c: [f64; 2], fall: bool) -> Act {
        let p = self.add_person(rng);
        let moto = self.add_thing("motorcycle", Role::Vehicle, rng);
        Act::Ride { p, moto, c, fall }
    }

    fn carry(&mut self, rng: &mut Rng, c: [f64; 2], choices: &[&str], end: End) -> Act {
        let p = self.add_person(rng);
        let obj = self.add_thing(rng.pick::<&str>(choices), Role::Object, rng);
        Act::Carry { p, obj, c, end }
    }

    fn add_entity(&mut self, category: &str, thing: bool, role: Role) -> usize {
        let container =
            thing && matches!(role, Role::Object) && objects::spec_of(category).container;
        self.entities.push(SimEntity {
            id: self.entities.len() as u32 + 1,
            category: category.into(),
            thing,
            role,
            container,
        });
        self.looks.push(None);
        self.mats
            .push((Material::plain([0.5; 3]), Material::plain([0.3; 3])));
        self.entities.len() - 1
    }

    fn add_person(&mut self, rng: &mut Rng) -> usize {
        let e = self.add_entity("person", true, Role::Person);
        let skin = Material::plain(*rng.pick(&[
            [0.87, 0.68, 0.55],
            [0.62, 0.43, 0.3],
            [0.95, 0.8, 0.7],
            [0.45, 0.3, 0.2],
        ]));
        self.looks[e] = Some(Look {
            skin,
            shirt: world::material("shirt", rng),
            trousers: world::material("trousers", rng),
            height: rng.range(0.9, 1.08),
        });
        e
    }

    fn add_thing(&mut self, category: &str, role: Role, rng: &mut Rng) -> usize {
        let e = self.add_entity(category, true, role);
        self.mats[e] = (
            world::material(category, rng),
            world::material("accent", rng),
        );
        e
    }

    fn dressing(&mut self, rng: &mut Rng, n: usize, index: usize) {
        // A table with things on it, then large items from a rotation.
        let table = self.add_thing("table", Role::Object, rng);
        let tpos = [rng.range(-1.5, 1.5), rng.range(2.8, 3.6)];
        let yaw = rng.range(-0.3, 0.3);
        self.statics.push(Static {
            ent: table,
            pose: Transform::yaw(yaw, [tpos[0], tpos[1], 0.0]),
        });
        for j in 0..2 {
            let cat = TABLE_TOP[(index * 2 + j) % TABLE_TOP.len()];
            let e = self.add_thing(cat, Role::Object, rng);
            let off = if j == 0 { -0.3 } else { 0.3 };
            let p = Transform::yaw(yaw, [tpos[0], tpos[1], 0.0]).apply([0.0, off, 0.75]);
            self.statics.push(Static {
                ent: e,
                pose: Transform::yaw(yaw - std::f64::consts::FRAC_PI_2, p),
            });
        }
        for j in 0..n {
            let cat = DRESSING[(index * n + j) % DRESSING.len()];
            let e = self.add_thing(cat, Role::Object, rng);
            let x = -6.5 + 13.0 * (j as f64 + rng.range(0.2, 0.8)) / n as f64;
            let y = rng.range(-0.8, 0.4) + if j % 2 == 0 { 0.0 } else { 2.4 };
            self.statics.push(Static {
                ent: e,
                pose: Transform::yaw(
                    -std::f64::consts::FRAC_PI_2 + rng.range(-0.4, 0.4),
                    [x, y, 0.0],
                ),
            });
        }
    }

    fn build_stuff(&mut self, rng: &mut Rng, outdoor: bool) {
        let quad = |c: V3, size: [f64; 2], rot: Transform| -> (Prim, Transform) {
            (
                Prim::Quad,
                Transform::translate(c)
                    .then(&rot)
                    .then(&Transform::scaling([size[0], size[1], 1.0])),
            )
        };
        let upright = Transform::roll_x(std::f64::consts::FRAC_PI_2);
        let side = Transform::pitch_y(std::f64::consts::FRAC_PI_2);
        let add = |s: &mut GtaScene,
                   cat: &str,
                   role: Role,
                   parts: Vec<(Prim, Transform)>,
                   rng: &mut Rng| {
            let e = s.add_entity(cat, false, role);
            let m = world::material(cat, rng);
            let base = match cat {
                "sky" => Material::plain([0.58, 0.74, 0.92]),
                "grass" => Material {
                    colour: [0.3, 0.6, 0.25],
                    texture: Texture::Noise {
                        amp: 0.3,
                        size: 0.01,
                        seed: 5,
                    },
                },
                _ => m,
            };
            s.mats[e] = (base, base);
            s.stuff.push((e, parts));
            e
        };
        if outdoor {
            self.ground = add(
                self,
                "ground",
                Role::Surface,
                vec![quad([0.0, 10.0, 0.0], [80.0, 60.0], Transform::IDENTITY)],
                rng,
            );
            add(
                self,
                "grass",
                Role::Surface,
                vec![quad([-10.0, -2.0, 0.004], [8.0, 14.0], Transform::IDENTITY)],
                rng,
            );
            add(
                self,
                "sky",
                Role::Backdrop,
                vec![quad([0.0, 60.0, 20.0], [260.0, 50.0], upright)],
                rng,
            );
            add(
                self,
                "wall",
                Role::Backdrop,
                vec![quad([0.0, 9.0, 4.0], [40.0, 8.0], upright)],
                rng,
            );
            let mut wins = Vec::new();
            for k in 0..6 {
                wins.push(quad(
                    [-10.0 + 4.0 * k as f64, 8.98, 4.6],
                    [1.4, 1.6],
                    upright,
                ));
            }
            add(self, "window", Role::Backdrop, wins, rng);
            let mut posts = Vec::new();
            for k in 0..13 {
                posts.push((
                    Prim::Box,
                    Transform::translate([-12.0 + 2.0 * k as f64, 6.5, 0.6])
                        .then(&Transform::scaling([0.08, 0.08, 1.2])),
                ));
            }
            posts.push((
                Prim::Box,
                Transform::translate([0.0, 6.5, 1.05])
                    .then(&Transform::scaling([24.0, 0.05, 0.12])),
            ));
            posts.push((
                Prim::Box,
                Transform::translate([0.0, 6.5, 0.5]).then(&Transform::scaling([24.0, 0.05, 0.12])),
            ));
            add(self, "fence", Role::Backdrop, posts, rng);
        } else {
            self.ground = add(
                self,
                "floor",
                Role::Surface,
                vec![quad([0.0, -2.0, 0.0], [20.0, 20.0], Transform::IDENTITY)],
                rng,
            );
            add(
                self,
                "wall",
                Role::Backdrop,
                vec![
                    quad([0.0, 7.0, 2.5], [20.0, 5.0], upright),
                    quad(
                        [-9.0, -2.0, 2.5],
                        [20.0, 5.0],
                        side.then(&Transform::roll_x(0.0)),
                    ),
                    quad([9.0, -2.0, 2.5], [20.0, 5.0], side),
                ],
                rng,
            );
            add(
                self,
                "ceiling",
                Role::Backdrop,
                vec![quad([0.0, -2.0, 5.0], [20.0, 20.0], Transform::IDENTITY)],
                rng,
            );
            add(
                self,
                "window",
                Role::Backdrop,
                vec![
                    quad([-4.0, 6.98, 3.0], [2.5, 1.5], upright),
                    quad([4.0, 6.98, 3.0], [2.5, 1.5], upright),
                ],
                rng,
            );
            let mut steps = Vec::new();
            for k in 0..6 {
                let h = 0.18 * (k + 1) as f64;
                steps.push((
                    Prim::Box,
                    Transform::translate([7.5, 6.6 - 0.3 * k as f64, h / 2.0])
                        .then(&Transform::scaling([2.2, 0.3, h])),
                ));
            }
            add(self, "stair", Role::Surface, steps, rng);
        }
    }

    pub fn light(&self) -> Light {
        world::light(self.sun)
    }

    pub fn frame(&mut self, t: u32) -> WorldFrame {
        let n = self.entities.len();
        let mut shapes = Vec::new();
        let mut states = vec![EntState::default(); n];
        let u = if self.frames > 1 {
            t as f64 / (self.frames - 1) as f64
        } else {
            0.0
        };
        let secs = t as f64 / self.fps;
        let dur = (self.frames.max(2) - 1) as f64 / self.fps;
        let mut ctx = Ctx {
            shapes: &mut shapes,
            states: &mut states,
            ents: &self.entities,
            mats: &self.mats,
            looks: &self.looks,
            ground: self.ground,
        };
        for (e, parts) in &self.stuff {
            let from = ctx.shapes.len();
            let id = ctx.id(*e);
            for (prim, tr) in parts {
                ctx.shapes.push(Shape {
                    prim: *prim,
                    transform: *tr,
                    material: self.mats[*e].0,
                    id,
                });
            }
            ctx.finish(*e, from);
        }
        for st in &self.statics {
            ctx.object(st.ent, st.pose, 0.0);
        }
        for act in &self.acts {
            play(act, &mut ctx, u, secs, dur, self.fps);
        }
        if let Some((a, from, to, perch)) = self.animal {
            match perch {
                None if ctx.ents[a].category == "dog" => {
                    let (p, h, _) = walk(from, to, 0.0, 1.0, u);
                    let bob = 0.03 * sin(secs * 12.0).abs();
                    ctx.object(a, Transform::yaw(h, [p[0], p[1], bob]), 0.0);
                    ctx.states[a].support = Some(ctx.ground);
                    ctx.states[a].posture = Posture::Walk;
                }
                _ => {
                    // Perched on top of something (or the ground), flies off at 70%.
                    let base = match perch {
                        Some(pe) => {
                            let s = &ctx.states[pe];
                            [
                                (s.lo[0] + s.hi[0]) / 2.0,
                                (s.lo[1] + s.hi[1]) / 2.0,
                                s.hi[2],
                            ]
                        }
                        None => [1.0, -1.0, 0.0],
                    };
                    let fly = smooth((u - 0.7) / 0.3);
                    let p = add(base, [3.0 * fly, 2.0 * fly, 4.0 * fly]);
                    ctx.object(
                        a,
                        Transform::yaw(0.6, p),
                        if fly > 0.0 {
                            0.5 + 0.5 * sin(secs * 30.0)
                        } else {
                            0.0
                        },
                    );
                }
            }
        }
        // Third-person camera with a slow pan.
        let ph = self.pan + secs * 0.25;
        let eye = add(self.eye, [0.8 * sin(ph), 0.0, 0.1 * cos(ph * 0.7)]);
        let target = add(self.target, [0.4 * sin(ph), 0.0, 0.0]);
        let (c2w, w2c) = world::look_at(eye, target);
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

/// A free object resting on the ground at `xy`, or held: the pose of a
/// hand-held object hanging from (or gripped at) the hand.
fn held_pose(hand: V3, spec: &Spec, heading: f64, tilt: f64) -> Transform {
    let grip = match spec.category {
        "bottle" | "cup" | "cell phone" => spec.size[2] * 0.4,
        _ => spec.size[2],
    };
    Transform::translate(hand)
        .then(&Transform::axis_angle(left(heading), tilt))
        .then(&Transform::yaw(heading, [0.0, 0.0, -grip]))
}

fn play(act: &Act, ctx: &mut Ctx, u: f64, secs: f64, dur: f64, fps: f64) {
    let ground = ctx.ground;
    let phase = secs * 2.0 * std::f64::consts::PI * 1.7;
    let walking = |mut p: PersonPose, on: bool| {
        if on {
            p.phase = phase;
            p.stride = 0.45;
        }
        p
    };
    let rel_frame = |u_rel: f64| -> u32 { (u_rel * dur * fps).round() as u32 };
    match *act {
        Act::Toward {
            stander,
            walker,
            c,
            away,
        } => {
            let at = [c[0] + 1.2, c[1]];
            let (wp, wh, moving) = if away {
                walk([c[0], c[1]], [c[0] - 3.6, c[1] - 0.6], 0.25, 0.92, u)
            } else {
                walk([c[0] - 3.6, c[1] + 0.4], [c[0], c[1]], 0.08, 0.75, u)
            };
            let heading = if moving {
                wh
            } else {
                atan2(at[1] - wp[1], at[0] - wp[0])
            };
            let mut wpose = walking(standing(wp, heading, 1.0), moving);
            wpose.look = if moving && away {
                None
            } else {
                Some([at[0], at[1], 1.6])
            };
            ctx.person(walker, wpose, on_foot(moving), Some(ground));
            let wh_pos = ctx.states[walker].head.expect("person");
            let mut spose = standing(at, atan2(wp[1] - at[1], wp[0] - at[0]), 1.0);
            spose.look = Some(wh_pos);
            ctx.person(stander, spose, Posture::Stand, Some(ground));
        }
        Act::Follow {
            leader,
            follower,
            c,
        } => {
            let (a, b) = ([c[0] - 3.0, c[1] - 0.8], [c[0] + 3.0, c[1] + 0.8]);
            let (lp, lh, lm) = walk(a, b, 0.0, 1.0, u);
            let back = 1.8 / norm(sub([b[0], b[1], 0.0], [a[0], a[1], 0.0]));
            let (fp, fh, fm) = walk(
                [a[0] - (b[0] - a[0]) * back, a[1] - (b[1] - a[1]) * back],
                [b[0] - (b[0] - a[0]) * back, b[1] - (b[1] - a[1]) * back],
                0.0,
                1.0,
                u,
            );
            ctx.person(
                leader,
                walking(standing(lp, lh, 1.0), lm),
                Posture::Walk,
                Some(ground),
            );
            let lhd = ctx.states[leader].pos;
            let mut fpose = walking(standing(fp, fh, 1.0), fm);
            fpose.look = Some(add(lhd, [0.0, 0.0, 0.5]));
            ctx.person(follower, fpose, Posture::Walk, Some(ground));
        }
        Act::Talk { a, b, c, leave } => {
            let (pa, pb0) = ([c[0] - 0.7, c[1]], [c[0] + 0.7, c[1]]);
            let (pb, bh, bm) = if leave {
                walk(pb0, [c[0] + 4.0, c[1] + 0.8], 0.72, 1.0, u)
            } else {
                (pb0, std::f64::consts::PI, false)
            };
            let talking = !bm && u < 0.72;
            let gest = |h: f64, p: [f64; 2], k: f64| -> Option<V3> {
                talking.then(|| {
                    add(
                        add([p[0], p[1], 1.25], scale(fwd(h), 0.38)),
                        add(
                            scale(left(h), -0.12),
                            [0.0, 0.0, 0.08 * sin(secs * 6.0 + k)],
                        ),
                    )
                })
            };
            let ah = 0.0;
            let mut ap = standing(pa, ah, 1.0);
            ap.hands[1] = gest(ah, pa, 0.0);
            ap.look = Some([pb[0], pb[1], 1.6]);
            ctx.person(a, ap, Posture::Stand, Some(ground));
            ctx.states[a].gesturing = talking;
            let bh2 = if bm { bh } else { std::f64::consts::PI };
            let mut bp = walking(standing(pb, bh2, 1.0), bm);
            bp.hands[1] = gest(bh2, pb, 1.5);
            bp.look = if bm { None } else { Some([pa[0], pa[1], 1.6]) };
            ctx.person(
                b,
                bp,
                if bm { Posture::Walk } else { Posture::Stand },
                Some(ground),
            );
            ctx.states[b].gesturing = talking;
        }
        Act::Sit { p, seat, c } => {
            let face = -std::f64::consts::FRAC_PI_2;
            let spos = [c[0], c[1] + 0.4];
            ctx.object(seat, Transform::yaw(face, [spos[0], spos[1], 0.0]), 0.0);
            let seat_top = if ctx.ents[seat].category == "sofa" {
                0.44
            } else {
                0.475
            };
            let front = [spos[0] + fwd(face)[0] * 0.55, spos[1] + fwd(face)[1] * 0.55];
            let start = [c[0] + 2.6, c[1] - 1.0];
            let (wp, wh, moving) = walk(start, front, 0.0, 0.3, u);
            let sit = if u < 0.32 {
                0.0
            } else if u < 0.42 {
                smooth((u - 0.32) / 0.1)
            } else if u < 0.8 {
                1.0
            } else {
                1.0 - smooth((u - 0.8) / 0.1)
            };
            let seated = [spos[0] + fwd(face)[0] * 0.05, spos[1] + fwd(face)[1] * 0.05];
            let xy = [
                lerp([wp[0], wp[1], 0.0], [seated[0], seated[1], 0.0], sit)[0],
                lerp([wp[0], wp[1], 0.0], [seated[0], seated[1], 0.0], sit)[1],
            ];
            let z = 0.92 * (1.0 - sit) + (seat_top + 0.07) * sit;
            let heading = if moving { wh } else { face };
            let mut pose = walking(standing(xy, heading, 1.0), moving);
            pose.pelvis[2] = z;
            pose.sit = sit;
            let posture = if sit >= 0.5 {
                Posture::Sit
            } else if moving {
                Posture::Walk
            } else {
                Posture::Stand
            };
            ctx.person(
                p,
                pose,
                posture,
                Some(if sit >= 0.5 { seat } else { ground }),
            );
        }
        Act::Ride { p, moto, c, fall } => {
            let heading = std::f64::consts::FRAC_PI_2;
            let m0 = [c[0] - 0.4, c[1] - 0.6];
            // The motorcycle: parked, then accelerating away from the camera.
            let ride0 = 0.32;
            let ride_end = if fall { 0.85 } else { 0.76 };
            let travel = |uu: f64| -> f64 {
                let tt = ((uu - ride0).max(0.0) * dur).min((ride_end - ride0) * dur);
                let tr = (ride_end - ride0) * dur;
                // Ease in and out over the ride.
                3.0 * (tt - tr / std::f64::consts::PI * sin(std::f64::consts::PI * tt / tr)) / 2.0
            };
            let my = m0[1] + travel(u);
            let mpose = Transform::yaw(heading, [m0[0], my, 0.0]);
            ctx.object(moto, mpose, 0.0);
            let seat = mpose.apply([-0.25, 0.0, 0.9]);
            let bar_l = mpose.apply([0.6, 0.3, 1.0]);
            let bar_r = mpose.apply([0.6, -0.3, 1.0]);
            let side = [m0[0] + 0.65, m0[1] - 0.25];
            let start = [c[0] + 2.4, c[1] - 1.8];
            let fall_u = 0.62;
            let mount = |k: f64, base_seat: V3| -> V3 {
                let a = [side[0], side[1], 0.92];
                let mut q = lerp(a, base_seat, smooth(k));
                q[2] += 0.25 * sin(std::f64::consts::PI * k);
                q
            };
            let (pose, posture, support, contact) = if u < 0.2 {
                let (wp, wh, m) = walk(start, side, 0.0, 0.2, u);
                (
                    walking(standing(wp, wh, 1.0), m),
                    Posture::Walk,
                    Some(ground),
                    false,
                )
            } else if u < ride0 {
                let k = (u - 0.2) / (ride0 - 0.2);
                let q = mount(k, seat);
                let mut pose = standing([q[0], q[1]], heading, 1.0);
                pose.pelvis = q;
                pose.sit = smooth(k);
                pose.hands = [Some(bar_l), Some(bar_r)].map(|h| if k > 0.5 { h } else { None });
                (pose, Posture::Stand, None, true)
            } else if fall && u >= fall_u {
                // Thrown forward off the seat, ending on the ground.
                let k = ((u - fall_u) / 0.08).clamp(0.0, 1.0);
                let s_at = mpose.apply([-0.25, 0.0, 0.9]);
                // `pelvis` is where an upright pelvis would be; the body
                // pivots forward about the point under it, onto the ground.
                let land = [s_at[0] + 0.3, s_at[1] + 0.4, 0.12 + 0.92];
                let q = lerp(s_at, land, smooth(k));
                let mut pose = standing([q[0], q[1]], heading, 1.0);
                pose.pelvis = q;
                pose.sit = 1.0 - k;
                pose.tilt = std::f64::consts::FRAC_PI_2 * smooth(k);
                (
                    pose,
                    if k >= 1.0 {
                        Posture::Lie
                    } else {
                        Posture::Stand
                    },
                    if k >= 1.0 { Some(ground) } else { None },
                    false,
                )
            } else if !fall && u >= 0.8 {
                let k = ((u - 0.8) / 0.1).clamp(0.0, 1.0);
                let off_side = mpose.apply([-0.25, -0.7, 0.92]);
                let mut q = lerp(seat, off_side, smooth(k));
                q[2] += 0.25 * sin(std::f64::consts::PI * k);
                let mut pose = standing([q[0], q[1]], heading, 1.0);
                pose.pelvis = q;
                pose.sit = 1.0 - smooth(k);
                if k < 0.5 {
                    pose.hands = [Some(bar_l), Some(bar_r)];
                }
                let done = k >= 1.0;
                (
                    pose,
                    Posture::Stand,
                    if done { Some(ground) } else { None },
                    !done,
                )
            } else {
                let mut pose = standing([seat[0], seat[1]], heading, 1.0);
                pose.pelvis = seat;
                pose.sit = 1.0;
                pose.hands = [Some(bar_l), Some(bar_r)];
                (pose, Posture::Sit, Some(moto), false)
            };
            ctx.person(p, pose, posture, support);
            if contact {
                ctx.states[p].contacts.push(moto);
            }
        }
        Act::Drive { p, car, y, dir } => {
            let x = dir * (-13.0 + 26.0 * u);
            let heading = if dir > 0.0 { 0.0 } else { std::f64::consts::PI };
            let cpose = Transform::yaw(heading, [x, y, 0.0]);
            ctx.object(car, cpose, 0.0);
            let seat = cpose.apply([-0.55, 0.4, 0.62]);
            let mut pose = standing([seat[0], seat[1]], heading, 1.0);
            pose.pelvis = seat;
            pose.sit = 1.0;
            pose.hands = [
                Some(cpose.apply([0.1, 0.55, 1.0])),
                Some(cpose.apply([0.1, 0.25, 1.0])),
            ];
            ctx.person(p, pose, Posture::Sit, Some(car));
            ctx.states[p].inside = Some(car);
        }
        Act::Carry { p, obj, c, end } => {
            let spec = ctx.spec(obj);
            let o0 = [c[0] + 0.6, c[1] + 0.2];
            let heading = 0.0;
            let stand_at = [o0[0] - 0.45, o0[1]];
            let dest = [stand_at[0] + 2.4, stand_at[1] + 0.9];
            let start = [c[0] - 2.4, c[1] - 0.5];
            let (grip_top, rest_z) = (spec.size[2], 0.0);
            let carry_hand = |pp: [f64; 2], h: f64| {
                add(
                    [pp[0], pp[1], 0.0],
                    add(scale(left(h), -0.26), [0.0, 0.0, 0.78]),
                )
            };
            let obj_ground = |xy: [f64; 2]| [xy[0], xy[1], rest_z];
            let (ppos, ph, moving) = if u < 0.25 {
                walk(start, stand_at, 0.0, 0.25, u)
            } else if u < 0.45 {
                (stand_at, heading, false)
            } else {
                let (q, hh, m) = walk(stand_at, dest, 0.45, 0.72, u);
                (
                    q,
                    if m {
                        hh
                    } else {
                        atan2(dest[1] - stand_at[1], dest[0] - stand_at[0])
                    },
                    m,
                )
            };
            let mut pose = walking(standing(ppos, ph, 1.0), moving);
            let mut held = false;
            let mut released: Option<f64> = None;
            let top = add(obj_ground(o0), [0.0, 0.0, grip_top]);
            let obj_pose;
            if u < 0.25 {
                obj_pose = Transform::yaw(heading, obj_ground(o0));
            } else if u < 0.33 {
                let k = smooth((u - 0.25) / 0.08);
                pose.tilt = 0.55 * k;
                pose.hands[1] = Some(lerp(carry_hand(ppos, ph), top, k));
                obj_pose = Transform::yaw(heading, obj_ground(o0));
            } else if u < 0.72
                || (end == End::Throw && u < 0.78)
                || (end == End::Drop && u < 0.78)
                || (end == End::PutDown && u < 0.83)
            {
                held = true;
                let k = smooth((u - 0.33) / 0.1);
                let mut hand = lerp(top, carry_hand(ppos, ph), k);
                pose.tilt = 0.55 * (1.0 - k);
                if u >= 0.72 {
                    match end {
                        End::PutDown => {
                            let k2 = smooth((u - 0.74) / 0.07);
                            pose.tilt = 0.55 * k2;
                            let down = add(
                                [ppos[0], ppos[1], 0.0],
                                add(scale(fwd(ph), 0.45), [0.0, 0.0, grip_top]),
                            );
                            hand = lerp(carry_hand(ppos, ph), down, k2);
                        }
                        End::Throw => {
                            let k2 = smooth((u - 0.72) / 0.06);
                            hand = lerp(
                                carry_hand(ppos, ph),
                                add(
                                    [ppos[0], ppos[1], 0.0],
                                    add(scale(fwd(ph), -0.3), [0.0, 0.0, 1.6]),
                                ),
                                k2,
                            );
                        }
                        End::Drop => {}
                    }
                }
                pose.hands[1] = Some(hand);
                obj_pose = held_pose(hand, &spec, ph, 0.0);
            } else {
                // Released: put down, dropped or thrown.
                let ur = match end {
                    End::PutDown => 0.83,
                    _ => 0.78,
                };
                released = Some(ur);
                let hand_at = match end {
                    End::PutDown => add(
                        [ppos[0], ppos[1], 0.0],
                        add(scale(fwd(ph), 0.45), [0.0, 0.0, grip_top]),
                    ),
                    End::Throw => add(
                        [ppos[0], ppos[1], 0.0],
                        add(scale(fwd(ph), -0.3), [0.0, 0.0, 1.6]),
                    ),
                    End::Drop => carry_hand(ppos, ph),
                };
                let start_pose = held_pose(hand_at, &spec, ph, 0.0);
                let b0 = start_pose.t;
                let tau = (u - ur) * dur;
                let (v_h, v_z) = match end {
                    End::Throw => (4.5, 2.5),
                    _ => (0.0, 0.0),
                };
                let (z, land) = ballistic(b0[2], v_z, tau);
                let tt = tau.min(land);
                let xy = add(b0, scale(fwd(ph), v_h * tt));
                obj_pose = Transform::yaw(
                    ph,
                    [xy[0], xy[1], if end == End::PutDown { 0.0 } else { z }],
                );
                if end == End::PutDown {
                    let k2 = smooth((u - 0.83) / 0.08);
                    pose.tilt = 0.55 * (1.0 - k2);
                }
            }
            ctx.person(p, pose, on_foot(moving), Some(ground));
            ctx.object(obj, obj_pose, 0.0);
            let so = &mut ctx.states[obj];
            if held {
                so.held_by = Some(p);
            }
            if let Some(ur) = released {
                so.released = Some((p, rel_frame(ur)));
            }
        }
        Act::Drink { p, obj, c, drop } => {
            let spec = ctx.spec(obj);
            let heading = -std::f64::consts::FRAC_PI_2 + 0.6;
            let at = [c[0], c[1]];
            let leave_to = [c[0] - 3.5, c[1] + 1.5];
            let (ppos, ph, moving) = if drop {
                walk(at, leave_to, 0.82, 1.0, u)
            } else {
                (at, heading, false)
            };
            let ph = if moving { ph } else { heading };
            let mut pose = walking(standing(ppos, ph, 1.0), moving);
            let pelvis = pose.pelvis;
            let chest = add(
                add(pelvis, scale(fwd(ph), 0.3)),
                add(scale(left(ph), -0.15), [0.0, 0.0, 0.3]),
            );
            let head = add(pelvis, [0.0, 0.0, 0.72 * 1.0]);
            let mouth = add(head, add(scale(fwd(ph), 0.16), [0.0, 0.0, -0.08]));
            let k = if u < 0.25 {
                0.0
            } else if u < 0.35 {
                smooth((u - 0.25) / 0.1)
            } else if u < 0.6 {
                1.0
            } else if u < 0.7 {
                1.0 - smooth((u - 0.6) / 0.1)
            } else {
                0.0
            };
            let release_u = if drop { 0.78 } else { 0.83 };
            let released = u >= release_u;
            let tilt = 1.25 * k;
            // Without a drop, the drink is put down on the ground in front.
            let ground_at = add(
                add([at[0], at[1], 0.0], scale(fwd(heading), 0.5)),
                [0.0, 0.0, spec.size[2] * 0.4],
            );
            let obj_pose = if !released {
                let mut hand = lerp(chest, mouth, k);
                if !drop && u >= 0.74 {
                    let k2 = smooth((u - 0.74) / 0.08);
                    pose.tilt = 0.55 * k2;
                    hand = lerp(chest, ground_at, k2);
                }
                pose.hands[1] = Some(hand);
                pose.look = None;
                // Tilt the top towards the face.
                Transform::translate(hand)
                    .then(&Transform::axis_angle(left(ph), -tilt))
                    .then(&Transform::yaw(ph, [0.0, 0.0, -spec.size[2] * 0.4]))
            } else if !drop {
                pose.tilt = 0.55 * (1.0 - smooth((u - 0.83) / 0.08));
                Transform::yaw(ph, [ground_at[0], ground_at[1], 0.0])
            } else {
                // Let go at the chest where the person stood, then falls straight down.
                let chest0 = add(
                    add([at[0], at[1], 0.92], scale(fwd(heading), 0.3)),
                    add(scale(left(heading), -0.15), [0.0, 0.0, 0.3]),
                );
                let b0 = held_pose(chest0, &spec, heading, 0.0).t;
                let tau = (u - 0.78) * dur;
                let (z, _) = ballistic(b0[2], 0.0, tau);
                Transform::yaw(heading, [b0[0], b0[1], z])
            };
            ctx.person(p, pose, on_foot(moving), Some(ground));
            ctx.object(obj, obj_pose, 0.0);
            let so = &mut ctx.states[obj];
            so.tilt = if released { 0.0 } else { tilt };
            if released {
                so.released = Some((p, rel_frame(release_u)));
            } else {
                so.held_by = Some(p);
            }
        }
        Act::Push { p, obj, c } => {
            let spec = ctx.spec(obj);
            let heading = 0.0;
            let o0 = [c[0] - 0.6, c[1]];
            let back = spec.size[0] / 2.0 + 0.42;
            let start = [o0[0] - back - 1.6, o0[1] - 0.3];
            let contact_at = [o0[0] - back, o0[1]];
            let dist = 2.6;
            let k = ((u - 0.3) / 0.55).clamp(0.0, 1.0);
            let ox = o0[0] + dist * k;
            let (ppos, ph, moving) = if u < 0.25 {
                walk(start, contact_at, 0.0, 0.25, u)
            } else {
                ([ox - back, o0[1]], heading, u > 0.3 && u < 0.85)
            };
            let mut pose = walking(standing(ppos, ph, 1.0), moving);
            let touching = (0.27..0.87).contains(&u);
            if touching {
                let face = ox - spec.size[0] / 2.0;
                let hz = (spec.size[2] * 0.8).min(1.1);
                pose.hands = [
                    Some([face, o0[1] + 0.15, hz]),
                    Some([face, o0[1] - 0.15, hz]),
                ];
            }
            ctx.person(p, pose, on_foot(moving), Some(ground));
            ctx.object(obj, Transform::yaw(heading, [ox, o0[1], 0.0]), 0.0);
            if touching {
                ctx.states[p].contacts.push(obj);
                ctx.states[obj].contacts.push(p);
            }
        }
    }
}
