//! The `gta` preset: third-person street and garage scenes with people,
//! vehicles, animals and everyday objects, using PSG4D-GTA category names.
//!
//! A video is a set of *acts* played at the same time in different parts of
//! the scene (walking toward someone, following, talking, sitting down,
//! riding and falling off a motorcycle, driving, carrying and dropping or
//! throwing things, drinking, pushing), plus static dressing and an animal.
//! Acts only move bodies; the relations are read off the resulting state.
//! Each kind of act is its own file under `gta/` (its data and its
//! `play`); this file casts the acts, builds the set and films it.

mod carry;
mod drink;
mod drive;
mod follow;
mod pass;
mod push;
mod ride;
mod sit;
mod talk;
mod toward;

use super::body::{self, PersonJoints, PersonPose};
use super::math::{add, atan2, cos, normalize, scale, sin, smooth, Transform, V3};
use super::objects::{self, Spec};
use super::predicates as pred;
use super::raster::{Light, Material, Prim, Shape, Texture, View};
use super::world::{self, EntState, Posture, Role, SimEntity, WorldFrame};
use super::Scene;
use carry::{Carry, End};
use drink::{Drink, DrinkEnd};
use drive::Drive;
use follow::Follow;
use pass::Pass;
use psg4d_core::Rng;
use push::Push;
use ride::Ride;
use sit::Sit;
use talk::Talk;
use toward::Toward;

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
    pred::GETTING_ON,
    pred::GETTING_OFF,
    pred::WALKING_TOWARD,
    pred::WALKING_AWAY_FROM,
    pred::PICKING_UP,
    pred::PUTTING_DOWN,
    pred::PUSHING,
];
pub const PREDICATES: &[&str] = &[
    pred::WALKING_ON,
    pred::STANDING_ON,
    pred::SITTING_ON,
    pred::LYING_ON,
    pred::RIDING,
    pred::GETTING_ON,
    pred::GETTING_OFF,
    pred::FALLING_OFF,
    pred::TALKING_TO,
    pred::LOOKING_AT,
    pred::WALKING_TOWARD,
    pred::WALKING_AWAY_FROM,
    pred::FOLLOWING,
    pred::HOLDING,
    pred::CARRYING,
    pred::DRINKING_FROM,
    pred::DROPPING,
    pred::THROWING,
    pred::PICKING_UP,
    pred::PUTTING_DOWN,
    pred::PUSHING,
    pred::DRIVING,
    pred::ON,
    pred::NEXT_TO,
    pred::IN_FRONT_OF,
    pred::BEHIND,
];

const G: f64 = 9.81;

/// One scripted act of a video; each kind is its own file under `gta/`,
/// with its data and its `play`.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Act {
    /// A walker approaches (or leaves) someone standing.
    Toward(Toward),
    /// One person follows another along a path.
    Follow(Follow),
    /// Two people face each other and talk; one may leave.
    Talk(Talk),
    /// Walk to a seat, sit, stand up.
    Sit(Sit),
    /// Walk to a motorcycle, get on, ride; stop and get off, or fall off.
    Ride(Ride),
    /// Drive a car across the lane.
    Drive(Drive),
    /// Pick something up, carry it, then put it down, drop or throw it.
    Carry(Carry),
    /// Drink from a bottle or cup, then drop it, keep it or put it down.
    Drink(Drink),
    /// Walk past, touching nothing.
    Pass(Pass),
    /// Push a box, bin or suitcase along the ground.
    Push(Push),
}

impl Act {
    /// Poses the act's bodies and things at `clock`.
    fn play(&self, ctx: &mut Ctx, clock: &Clock) {
        match self {
            Act::Toward(a) => a.play(ctx, clock),
            Act::Follow(a) => a.play(ctx, clock),
            Act::Talk(a) => a.play(ctx, clock),
            Act::Sit(a) => a.play(ctx, clock),
            Act::Ride(a) => a.play(ctx, clock),
            Act::Drive(a) => a.play(ctx, clock),
            Act::Carry(a) => a.play(ctx, clock),
            Act::Drink(a) => a.play(ctx, clock),
            Act::Pass(a) => a.play(ctx, clock),
            Act::Push(a) => a.play(ctx, clock),
        }
    }
}

/// Where a frame falls in the video, as the acts see it.
#[derive(Debug, Clone, Copy)]
struct Clock {
    /// The frame's position in the video, 0 at the first frame, 1 at the last.
    u: f64,
    /// Seconds since the first frame.
    secs: f64,
    /// The video's length in seconds (first to last frame).
    dur: f64,
    fps: f64,
}

impl Clock {
    /// `p` with the walking gait at this time when `on`.
    fn walking(&self, mut p: PersonPose, on: bool) -> PersonPose {
        if on {
            p.phase = self.secs * 2.0 * std::f64::consts::PI * 1.7;
            p.stride = 0.45;
        }
        p
    }

    /// The frame at `u_rel` of the video.
    fn rel_frame(&self, u_rel: f64) -> u32 {
        (u_rel * self.dur * self.fps).round() as u32
    }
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
    /// The ambient share and colour of the light (0.38 and white in v1).
    ambient: f32,
    tint: [f32; 3],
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
            ambient: 0.38,
            tint: [1.0; 3],
        };
        s.build_stuff(rng, outdoor);
        if let Some(scene) = scene {
            // The robot scenes. Close, as a robot in the room would watch:
            // the person about 3 m away.
            s.eye = [0.7, -4.8, 1.5];
            s.target = [-0.2, -1.8, 0.8];
            let c = [0.0, -2.0];
            let p = s.add_person(rng);
            let bottle = s.add_thing("bottle", Role::Object, rng);
            let end = match scene {
                // `robot` is resolved to one of the others per video
                // (`Scene::for_video`) before a scene is built.
                Scene::DrinkDrop | Scene::Robot => Some(DrinkEnd::Drop),
                Scene::DrinkKeep => Some(DrinkEnd::Keep),
                Scene::DrinkTable | Scene::WalkBy => None,
            };
            match end {
                Some(end) => s.acts.push(Act::Drink(Drink {
                    p,
                    obj: bottle,
                    c,
                    end,
                })),
                None => {
                    // A table in front of the spot, the drinker's heading
                    // its long side's normal.
                    let table = s.add_thing("table", Role::Object, rng);
                    let h = objects::spec_of("table").size[2];
                    let centre = add([c[0], c[1], 0.0], scale(fwd(drink::HEADING), 0.8));
                    s.statics.push(Static {
                        ent: table,
                        pose: Transform::yaw(drink::HEADING, centre),
                    });
                    if scene == Scene::DrinkTable {
                        s.acts.push(Act::Drink(Drink {
                            p,
                            obj: bottle,
                            c,
                            end: DrinkEnd::Table(h),
                        }));
                    } else {
                        // The bottle stands on the table all along; a
                        // person walks past it.
                        let spot = add([c[0], c[1], h], scale(fwd(drink::HEADING), 0.5));
                        s.statics.push(Static {
                            ent: bottle,
                            pose: Transform::yaw(drink::HEADING, spot),
                        });
                        s.acts.push(Act::Pass(Pass {
                            p,
                            from: [c[0] - 2.6, c[1] - 0.6],
                            to: [c[0] + 2.2, c[1] + 0.9],
                        }));
                    }
                }
            }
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
                    Act::Sit(Sit { p, seat, c: *c })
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
                    Act::Drink(Drink {
                        p,
                        obj,
                        c: *c,
                        end: if (index / 2).is_multiple_of(2) {
                            DrinkEnd::Ground
                        } else {
                            DrinkEnd::Drop
                        },
                    })
                }
                4 => {
                    let (leader, follower) = (s.add_person(rng), s.add_person(rng));
                    Act::Follow(Follow {
                        leader,
                        follower,
                        c: *c,
                    })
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
                    Act::Talk(Talk {
                        a,
                        b,
                        c: *c,
                        leave: (index / 2).is_multiple_of(2),
                    })
                }
                8 => {
                    let p = s.add_person(rng);
                    let obj = s.add_thing(["box", "bin", "suitcase"][index % 3], Role::Object, rng);
                    Act::Push(Push { p, obj, c: *c })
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
                    Act::Drive(Drive {
                        p,
                        car,
                        y: if outdoor { 4.6 } else { 3.6 },
                        dir: if rng.chance(0.5) { 1.0 } else { -1.0 },
                    })
                }
                _ => {
                    let (stander, walker) = (s.add_person(rng), s.add_person(rng));
                    Act::Toward(Toward {
                        stander,
                        walker,
                        c: *c,
                        away: !(index / 2).is_multiple_of(2),
                    })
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
        Act::Ride(Ride { p, moto, c, fall })
    }

    fn carry(&mut self, rng: &mut Rng, c: [f64; 2], choices: &[&str], end: End) -> Act {
        let p = self.add_person(rng);
        let obj = self.add_thing(rng.pick::<&str>(choices), Role::Object, rng);
        Act::Carry(Carry { p, obj, c, end })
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
        Light {
            ambient: self.ambient,
            colour: self.tint,
            ..world::light(self.sun)
        }
    }

    /// Scenes v2: this video's camera and light drawn from `rng` — focal
    /// length within ±12 % (the field of view with it), the camera 0.4 m
    /// lower to 0.8 m higher, the sun anywhere above the horizon in front,
    /// the ambient share 0.25–0.5, and a warm to cool light colour.
    pub fn vary_appearance(&mut self, rng: &mut Rng) {
        let f = rng.range(0.88, 1.12);
        self.intr.fx *= f;
        self.intr.fy *= f;
        self.eye[2] += rng.range(-0.4, 0.8);
        self.sun = normalize([
            rng.range(-0.9, 0.9),
            rng.range(-0.9, 0.1),
            rng.range(0.3, 1.2),
        ]);
        self.ambient = rng.range(0.25, 0.5) as f32;
        let warmth = rng.range(-1.0, 1.0) as f32;
        self.tint = [1.0 + 0.12 * warmth, 1.0, 1.0 - 0.12 * warmth];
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
        let clock = Clock {
            u,
            secs,
            dur,
            fps: self.fps,
        };
        for act in &self.acts {
            act.play(&mut ctx, &clock);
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
