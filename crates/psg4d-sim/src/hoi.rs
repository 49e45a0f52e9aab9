//! The `hoi` preset: an egocentric table-top in the spirit of HOI4D. A
//! head-mounted camera looks down at a table; one or two hands reach for
//! objects and pick them up, put them down, pour, open and close lids and
//! doors, push and pull, and put things into containers.

use super::body;
use super::math::{add, lerp, normalize, smooth, sub, Transform, V3};
use super::objects::{self, Hinge, Spec};
use super::predicates as pred;
use super::raster::{Material, Prim, Shape, View};
use super::world::{self, EntState, Role, SimEntity, WorldFrame};
use psg4d_core::Rng;

/// Categories of the `hoi` preset (things, then stuff).
pub const THINGS: &[&str] = &[
    "hand",
    "bottle",
    "mug",
    "bowl",
    "kettle",
    "bucket",
    "laptop",
    "toy car",
    "scissors",
    "knife",
    "box",
    "trash can",
    "chair",
    "lamp",
    "stapler",
    "safe",
    "drawer",
];
pub const STUFF: &[&str] = &["floor", "wall", "table"];
/// The predicates only time tells apart (see `Preset::vocabulary`).
pub const TEMPORAL: &[&str] = &[
    pred::PICKING_UP,
    pred::PUTTING_DOWN,
    pred::OPENING,
    pred::CLOSING,
    pred::PUSHING,
    pred::PULLING,
];
pub const PREDICATES: &[&str] = &[
    pred::REACHING_FOR,
    pred::PICKING_UP,
    pred::PUTTING_DOWN,
    pred::HOLDING,
    pred::POURING_INTO,
    pred::OPENING,
    pred::CLOSING,
    pred::PUSHING,
    pred::PULLING,
    pred::TOUCHING,
    pred::ON,
    pred::IN,
    pred::NEXT_TO,
    pred::IN_FRONT_OF,
    pred::BEHIND,
];

/// Table-top objects, in the order the per-video window walks them.
/// The categories that stand on the `hoi` table.
pub const TABLE: &[&str] = &[
    "bottle", "bowl", "laptop", "scissors", "kettle", "mug", "box", "toy car", "knife", "bucket",
    "stapler", "safe", "drawer", "lamp",
];

const TABLE_Z: f64 = 0.75;
const TABLE_LO: [f64; 2] = [-0.62, 0.0];
const TABLE_HI: [f64; 2] = [0.62, 0.75];

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    PickPlace { dest: [f64; 2] },
    Pour { target: usize },
    OpenClose,
    PushPull,
    PutIn { container: usize },
    Touch,
}

#[derive(Debug, Clone, Copy)]
struct Episode {
    start: u32,
    end: u32,
    hand: usize,
    obj: usize,
    kind: Kind,
}

#[derive(Debug, Clone)]
struct Obj {
    ent: usize,
    /// Its category's spec, its sizes varied per video under scenes v2.
    spec: Spec,
    pos: V3,
    yaw: f64,
    tilt: f64,
    tilt_axis: V3,
    hinge: f64,
    main: Material,
    accent: Material,
    held: Option<usize>,
    touched: Option<usize>,
    released: Option<(usize, u32)>,
}

impl Obj {
    fn pose(&self) -> Transform {
        Transform::translate(self.pos)
            .then(&Transform::axis_angle(self.tilt_axis, self.tilt))
            .then(&Transform::yaw(self.yaw, [0.0; 3]))
    }
    fn top(&self) -> V3 {
        self.pose().apply([0.0, 0.0, self.spec.size[2]])
    }
    fn radius(&self) -> f64 {
        self.spec.size[0].max(self.spec.size[1]) / 2.0
    }
    /// Where a hand takes hold of it (world), for a pose.
    fn grasp(&self) -> V3 {
        let h = self.spec.size[2];
        self.pose().apply([0.0, 0.0, (h * 0.55).min(0.12)])
    }
    /// Where a hand meets the lid or door edge.
    fn edge(&self) -> V3 {
        let [sx, sy, sz] = self.spec.size;
        let local = match self.spec.hinge {
            Hinge::Lid => {
                let top = if self.spec.category == "laptop" {
                    0.026
                } else {
                    sz
                };
                let (s, c) = (super::math::sin(self.hinge), super::math::cos(self.hinge));
                // The front edge rotates about the back edge.
                [-sx / 2.0 + sx * c, 0.0, top + sx * s]
            }
            Hinge::Door => {
                let (s, c) = (super::math::sin(self.hinge), super::math::cos(self.hinge));
                [sx / 2.0 + sy * s, sy / 2.0 - sy * c, sz / 2.0]
            }
            Hinge::None => [sx / 2.0, 0.0, sz / 2.0],
        };
        Transform::translate(self.pos)
            .then(&Transform::yaw(self.yaw, [0.0; 3]))
            .apply(local)
    }
}

#[derive(Debug, Clone)]
struct Hand {
    ent: usize,
    side: f64,
    rest: V3,
    grasp: V3,
    grip: f64,
    skin: Material,
    sleeve: Material,
}

/// A generated `hoi` video: entities and their scripted activity.
pub struct HoiScene {
    pub entities: Vec<SimEntity>,
    objs: Vec<Obj>,
    hands: Vec<Hand>,
    episodes: Vec<Episode>,
    intr: psg4d_geometry::Intrinsics,
    stuff_mat: [Material; 3],
    eye_phase: f64,
    look: V3,
    /// Where the head-mounted camera sways around.
    eye_base: V3,
    light: crate::raster::Light,
    background: [u8; 3],
    /// Episode-start snapshots: grasp point of the hand and object position.
    start_hand: Vec<Option<V3>>,
    start_obj: Vec<Option<(V3, f64)>>,
}

/// The table objects of video `index` of a split under scenes v2: every
/// video before it, in order, takes 3 to 8 categories from a deck of all
/// table categories, reshuffled (from `deck`, the split's stream) each time
/// it runs out, and never the same category twice on one table. Over a
/// split each category is dealt as often as any other, give or take one
/// round of the deck, in combinations the index does not fix.
pub fn dealt_objects(deck: &mut Rng, index: usize) -> Vec<&'static str> {
    let shuffled = |rng: &mut Rng| {
        let mut d: Vec<&'static str> = TABLE.to_vec();
        for i in (1..d.len()).rev() {
            d.swap(i, rng.below(i + 1));
        }
        d
    };
    let mut cards: Vec<&'static str> = Vec::new();
    let mut mine = Vec::new();
    for _ in 0..=index {
        let n = 3 + deck.below(6);
        mine.clear();
        while mine.len() < n {
            match cards.iter().position(|c| !mine.contains(c)) {
                Some(k) => mine.push(cards.remove(k)),
                None => cards.extend(shuffled(deck)),
            }
        }
    }
    mine
}

fn free_spot(rng: &mut Rng, placed: &[(f64, f64, f64)], r: f64) -> Option<[f64; 2]> {
    for _ in 0..60 {
        let x = rng.range(TABLE_LO[0] + r + 0.03, TABLE_HI[0] - r - 0.03);
        let y = rng.range(TABLE_LO[1] + r + 0.12, TABLE_HI[1] - r - 0.03);
        if placed
            .iter()
            .all(|&(px, py, pr)| ((px - x).powi(2) + (py - y).powi(2)).sqrt() > pr + r + 0.04)
        {
            return Some([x, y]);
        }
    }
    None
}

impl HoiScene {
    /// Builds video `index` of a split from its own random stream. With
    /// `dealt` (scenes v2, [`dealt_objects`]) its table objects are those
    /// and its episode kinds are drawn; without (v1) objects and episodes
    /// follow the index. With `appearance` (v2) its camera, light and
    /// object proportions are drawn; without (v1) they are fixed.
    pub fn new(
        rng: &mut Rng,
        index: usize,
        frames: u32,
        width: u32,
        height: u32,
        dealt: Option<Vec<&'static str>>,
        appearance: bool,
    ) -> Self {
        let v2 = dealt.is_some();
        let mut entities = Vec::new();
        let mut add_ent = |category: &str, thing: bool, role: Role| {
            let container = thing && role == Role::Object && objects::spec_of(category).container;
            entities.push(SimEntity {
                id: entities.len() as u32 + 1,
                category: category.into(),
                thing,
                role,
                container,
            });
            entities.len() - 1
        };
        add_ent("floor", false, Role::Surface);
        add_ent("wall", false, Role::Backdrop);
        add_ent("table", false, Role::Surface);
        let skin = Material::plain(*rng.pick(&[
            [0.87, 0.68, 0.55],
            [0.62, 0.43, 0.3],
            [0.95, 0.8, 0.7],
            [0.45, 0.3, 0.2],
        ]));
        let mut hands = Vec::new();
        let two = rng.chance(0.5);
        for (k, side) in [1.0, -1.0].into_iter().enumerate() {
            if k == 1 && !two {
                break;
            }
            let ent = add_ent("hand", true, Role::Hand);
            let rest = [side * 0.22, -0.12, 0.84];
            hands.push(Hand {
                ent,
                side,
                rest,
                grasp: rest,
                grip: 0.0,
                skin,
                sleeve: world::material("sleeve", rng),
            });
        }
        // v1: five table objects, a window over the category list, so every
        // category appears equally often across a split; v2: as dealt.
        let mut objs: Vec<Obj> = Vec::new();
        let mut placed = Vec::new();
        let mut cats: Vec<&str> = match dealt {
            Some(d) => d,
            None => {
                let start = (index * 5 + rng.below(2)) % TABLE.len();
                (0..5).map(|j| TABLE[(start + j) % TABLE.len()]).collect()
            }
        };
        // v1: every table has something to pour and something to pour or
        // put into (v2 leaves the deal as it is, for balanced classes; the
        // episodes fall back to what the objects allow).
        if !v2 && !cats.iter().any(|c| objects::spec_of(c).pours) {
            cats.push(if index.is_multiple_of(2) {
                "bottle"
            } else {
                "kettle"
            });
        }
        if !v2
            && !cats
                .iter()
                .any(|c| objects::spec_of(c).container && *c != "mug")
        {
            cats.push(if index.is_multiple_of(2) {
                "bowl"
            } else {
                "bucket"
            });
        }
        // Largest first, so the table fits them all: by area in v1, by
        // the footprint's radius in v2 (what placement needs room for, so
        // long thin objects such as the knife are not crowded out of full
        // tables).
        cats.sort_by(|a, b| {
            let f = |c: &str| {
                let s = objects::spec_of(c).size;
                if v2 {
                    s[0].max(s[1])
                } else {
                    s[0] * s[1]
                }
            };
            f(b).total_cmp(&f(a))
        });
        if rng.chance(0.35) {
            cats.push("trash can");
        }
        if rng.chance(0.3) {
            cats.push("chair");
        }
        for cat in cats {
            let mut spec = *objects::spec_of(cat);
            if appearance {
                // This instance's proportions: footprint and height each
                // within ±15 % of the category's (a wider or taller mug, a
                // longer knife).
                let (s_xy, s_z) = (rng.range(0.85, 1.15), rng.range(0.85, 1.15));
                spec.size = [spec.size[0] * s_xy, spec.size[1] * s_xy, spec.size[2] * s_z];
            }
            let r = spec.size[0].max(spec.size[1]) / 2.0;
            let (pos, support_floor) = match cat {
                "trash can" => ([0.72, rng.range(0.1, 0.5), 0.0], true),
                "chair" => ([rng.range(-0.3, 0.3), 1.0, 0.0], true),
                _ => match free_spot(rng, &placed, r) {
                    Some([x, y]) => ([x, y, TABLE_Z], false),
                    None => continue,
                },
            };
            if !support_floor {
                placed.push((pos[0], pos[1], r));
            }
            let yaw = match (cat, spec.hinge) {
                ("chair", _) => std::f64::consts::FRAC_PI_2,
                (_, Hinge::None) => -std::f64::consts::FRAC_PI_2 + rng.range(-0.35, 0.35),
                _ => -std::f64::consts::FRAC_PI_2,
            };
            let ent = add_ent(cat, true, Role::Object);
            objs.push(Obj {
                ent,
                spec,
                pos,
                yaw,
                tilt: 0.0,
                tilt_axis: [1.0, 0.0, 0.0],
                hinge: 0.0,
                main: world::material(cat, rng),
                accent: world::material("accent", rng),
                held: None,
                touched: None,
                released: None,
            });
        }
        // Episodes: three to five, types rotating with the video index,
        // falling back to what the objects allow.
        let table_objs: Vec<usize> = (0..objs.len()).filter(|&i| objs[i].pos[2] > 0.1).collect();
        let n_ep = ((frames as usize) / 24).clamp(1, 5);
        let len = frames / n_ep as u32;
        let mut episodes = Vec::new();
        let kinds = 6;
        // A container takes an object narrower than its opening and not much taller.
        let fits = |c: &Obj, o: &Obj| {
            c.spec.container
                && c.ent != o.ent
                && c.spec.size[0] > o.spec.size[1]
                && c.spec.size[2] > 0.5 * o.spec.size[2]
        };
        for e in 0..n_ep {
            let hand = if hands.len() == 2 { rng.below(2) } else { 0 };
            let first = if v2 {
                rng.below(kinds)
            } else {
                (index * 2 + e) % kinds
            };
            let mut chosen = None;
            for k in 0..kinds {
                let want = (first + k) % kinds;
                let pick = |rng: &mut Rng, f: &dyn Fn(&Obj) -> bool| -> Option<usize> {
                    let c: Vec<usize> = table_objs
                        .iter()
                        .copied()
                        .filter(|&i| f(&objs[i]))
                        .collect();
                    (!c.is_empty()).then(|| c[rng.below(c.len())])
                };
                let small = |o: &Obj| {
                    o.spec.hinge == Hinge::None
                        && o.spec.size[0].max(o.spec.size[1]) <= 0.2
                        && !o.spec.container
                };
                chosen = match want {
                    0 => pick(rng, &|o| o.spec.pours).and_then(|obj| {
                        let t: Vec<usize> = (0..objs.len())
                            .filter(|&i| {
                                i != obj
                                    && objs[i].spec.container
                                    && objs[i].spec.category != "trash can"
                            })
                            .collect();
                        (!t.is_empty()).then(|| {
                            (
                                obj,
                                Kind::Pour {
                                    target: t[rng.below(t.len())],
                                },
                            )
                        })
                    }),
                    1 => pick(rng, &|o| o.spec.hinge != Hinge::None).map(|o| (o, Kind::OpenClose)),
                    2 => pick(rng, &|o| {
                        matches!(
                            o.spec.category,
                            "laptop"
                                | "box"
                                | "toy car"
                                | "safe"
                                | "drawer"
                                | "bucket"
                                | "kettle"
                                | "lamp"
                                | "bowl"
                        )
                    })
                    .map(|o| (o, Kind::PushPull)),
                    3 => pick(rng, &|o| small(o) && objs.iter().any(|c| fits(c, o))).and_then(
                        |obj| {
                            let t: Vec<usize> = (0..objs.len())
                                .filter(|&i| {
                                    i != obj && objs[i].spec.container && fits(&objs[i], &objs[obj])
                                })
                                .collect();
                            (!t.is_empty()).then(|| {
                                (
                                    obj,
                                    Kind::PutIn {
                                        container: t[rng.below(t.len())],
                                    },
                                )
                            })
                        },
                    ),
                    4 => pick(rng, &|o| {
                        o.spec.hinge == Hinge::None && o.spec.category != "drawer"
                    })
                    .map(|o| (o, Kind::PickPlace { dest: [0.0, 0.0] })),
                    _ => pick(rng, &|_| true).map(|o| (o, Kind::Touch)),
                };
                if chosen.is_some() {
                    break;
                }
            }
            if let Some((obj, kind)) = chosen {
                let s = e as u32 * len;
                episodes.push(Episode {
                    start: s,
                    end: (s + len).min(frames),
                    hand,
                    obj,
                    kind,
                });
            }
        }
        // Destinations of pick-and-place: a free spot at the time.
        let mut placed_now: Vec<(f64, f64, f64)> = objs
            .iter()
            .filter(|o| o.pos[2] > 0.1)
            .map(|o| (o.pos[0], o.pos[1], o.radius()))
            .collect();
        for ep in episodes.iter_mut() {
            if let Kind::PickPlace { dest } = &mut ep.kind {
                let r = objs[ep.obj].radius();
                let others: Vec<(f64, f64, f64)> = placed_now
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| table_objs.get(*i) != Some(&ep.obj))
                    .map(|(_, v)| *v)
                    .collect();
                let spot = free_spot(rng, &others, r)
                    .unwrap_or([objs[ep.obj].pos[0], objs[ep.obj].pos[1]]);
                *dest = spot;
                if let Some(k) = table_objs.iter().position(|&i| i == ep.obj) {
                    placed_now[k] = (spot[0], spot[1], r);
                }
            }
        }
        let stuff_mat = [
            Material {
                colour: *rng.pick(&world::POOL),
                texture: super::raster::Texture::Checker {
                    colour: *rng.pick(&world::POOL),
                    size: 0.08,
                },
            },
            world::material("wall", rng),
            world::material("table", rng),
        ];
        let n_ep = episodes.len();
        let eye_phase = rng.range(0.0, std::f64::consts::TAU);
        // v2: the camera (field of view 61–80°, height, distance, so pitch),
        // the light (direction, ambient share, warm or cool colour) and the
        // room's darkness drawn from the video's stream; v1: fixed.
        let (f_rel, eye_base, light, background) = if appearance {
            let f_rel = rng.range(0.6, 0.85);
            let eye = [
                rng.range(-0.05, 0.05),
                rng.range(-0.55, -0.32),
                rng.range(1.32, 1.55),
            ];
            let (az, el) = (rng.range(0.0, std::f64::consts::TAU), rng.range(0.5, 1.4));
            let towards = [
                super::math::cos(el) * super::math::cos(az),
                super::math::cos(el) * super::math::sin(az),
                super::math::sin(el),
            ];
            let warmth = rng.range(-1.0, 1.0) as f32;
            let light = crate::raster::Light {
                towards,
                ambient: rng.range(0.25, 0.5) as f32,
                colour: [1.0 + 0.12 * warmth, 1.0, 1.0 - 0.12 * warmth],
            };
            let g = rng.range(8.0, 60.0) as u8;
            (f_rel, eye, light, [g, g, g.saturating_add(4)])
        } else {
            (
                0.72,
                [0.0, -0.42, 1.42],
                world::light([0.3, -0.6, 1.0]),
                [20, 20, 24],
            )
        };
        HoiScene {
            entities,
            objs,
            hands,
            episodes,
            intr: world::intrinsics(width, height, f_rel),
            stuff_mat,
            eye_phase,
            look: [0.0, 0.4, TABLE_Z],
            eye_base,
            light,
            background,
            start_hand: vec![None; n_ep],
            start_obj: vec![None; n_ep],
        }
    }

    /// The scene's light.
    pub fn light(&self) -> crate::raster::Light {
        self.light
    }

    /// The colour where nothing is drawn.
    pub fn background(&self) -> [u8; 3] {
        self.background
    }

    /// Advances to frame `t` (call with t = 0, 1, 2, … in order).
    pub fn frame(&mut self, t: u32) -> WorldFrame {
        // Hands default to resting, with a small idle drift.
        for h in self.hands.iter_mut() {
            let drift = [
                0.01 * super::math::sin(t as f64 * 0.11 + h.side),
                0.0,
                0.008 * super::math::cos(t as f64 * 0.07),
            ];
            let target = add(h.rest, drift);
            h.grasp = lerp(h.grasp, target, 0.25);
            h.grip = (h.grip - 0.2).max(0.0);
        }
        for o in self.objs.iter_mut() {
            o.touched = None;
        }
        for ei in 0..self.episodes.len() {
            let ep = self.episodes[ei];
            if t < ep.start || t >= ep.end {
                continue;
            }
            if self.start_hand[ei].is_none() {
                self.start_hand[ei] = Some(self.hands[ep.hand].grasp);
                self.start_obj[ei] = Some((self.objs[ep.obj].pos, self.objs[ep.obj].yaw));
            }
            let u = (t - ep.start) as f64 / (ep.end - ep.start) as f64;
            self.step_episode(ei, u, t);
        }
        self.render_state(t)
    }

    fn step_episode(&mut self, ei: usize, u: f64, t: u32) {
        let ep = self.episodes[ei];
        let h0 = self.start_hand[ei].expect("snapshot");
        let (p0, _) = self.start_obj[ei].expect("snapshot");
        let hand_ent = self.hands[ep.hand].ent;
        let seg = |a: f64, b: f64| smooth((u - a) / (b - a));
        let rest = self.hands[ep.hand].rest;
        let mut grasp;
        let mut grip = 0.0;
        let mut held = false;
        let mut touched = false;
        let o = &mut self.objs[ep.obj];
        let pick_lift = |o: &mut Obj, z: f64| {
            o.pos = [o.pos[0], o.pos[1], z];
        };
        match ep.kind {
            Kind::PickPlace { .. } | Kind::Pour { .. } | Kind::PutIn { .. } => {
                let lift = 0.16;
                // Where the object ends up and how.
                let (stages, end_pos): ([f64; 8], V3) = match ep.kind {
                    Kind::PickPlace { dest } => (
                        [0.2, 0.27, 0.42, 0.6, 0.74, 0.8, 0.8, 0.8],
                        [dest[0], dest[1], p0[2]],
                    ),
                    Kind::Pour { .. } => ([0.15, 0.2, 0.28, 0.66, 0.78, 0.84, 0.84, 0.84], p0),
                    _ => ([0.2, 0.27, 0.4, 0.56, 0.7, 0.78, 0.78, 0.78], p0),
                };
                let [reach, grab, up, over, down, release, _, _] = stages;
                let g_off = sub(o.grasp(), o.pos);
                if u < reach {
                    let pre = add(add(p0, g_off), [0.0, -0.08, 0.08]);
                    grasp = lerp(h0, pre, seg(0.0, reach));
                } else if u < grab {
                    let pre = add(add(p0, g_off), [0.0, -0.08, 0.08]);
                    grasp = lerp(pre, add(p0, g_off), seg(reach, grab));
                    grip = seg(reach, grab);
                    touched = true;
                } else if u < release {
                    held = true;
                    grip = 1.0;
                    let up_pos = [p0[0], p0[1], p0[2] + lift];
                    if u < up {
                        pick_lift(o, p0[2] + lift * seg(grab, up));
                    } else if u < over {
                        let goal = match ep.kind {
                            Kind::PickPlace { .. } => [end_pos[0], end_pos[1], p0[2] + lift],
                            _ => up_pos,
                        };
                        o.pos = lerp(up_pos, goal, seg(up, over));
                    } else if u < down {
                        let top = [end_pos[0], end_pos[1], p0[2] + lift];
                        o.pos = lerp(top, end_pos, seg(over, down));
                    } else {
                        o.pos = end_pos;
                    }
                    grasp = add(o.pos, g_off);
                    if u >= down {
                        grip = 1.0 - seg(down, release);
                        held = grip > 0.5;
                        touched = true;
                    }
                } else {
                    o.pos = end_pos;
                    let from = add(end_pos, g_off);
                    grasp = lerp(from, rest, seg(release, 1.0));
                    if u < release + 0.04 {
                        touched = true;
                    }
                }
            }
            Kind::OpenClose => {
                let open_max = match o.spec.category {
                    "laptop" => 1.9,
                    "stapler" => 0.9,
                    "safe" => 1.5,
                    _ => 1.7,
                };
                if u < 0.22 {
                    o.hinge = 0.0;
                    grasp = lerp(h0, add(o.edge(), [0.0, -0.04, 0.03]), seg(0.0, 0.22));
                } else {
                    touched = u < 0.84;
                    grip = if touched { 0.6 } else { 0.0 };
                    o.hinge = if u < 0.28 {
                        0.0
                    } else if u < 0.48 {
                        open_max * seg(0.28, 0.48)
                    } else if u < 0.6 {
                        open_max
                    } else if u < 0.8 {
                        open_max * (1.0 - seg(0.6, 0.8))
                    } else {
                        0.0
                    };
                    let at = add(o.edge(), [0.0, -0.02, 0.015]);
                    grasp = if u < 0.84 {
                        at
                    } else {
                        lerp(at, rest, seg(0.84, 1.0))
                    };
                }
            }
            Kind::PushPull => {
                let dist = 0.13;
                let front = |pos: V3, o: &Obj| {
                    [
                        pos[0],
                        pos[1] - o.radius() - 0.025,
                        pos[2] + (o.spec.size[2] * 0.5).min(0.08),
                    ]
                };
                if u < 0.22 {
                    grasp = lerp(h0, front(p0, o), seg(0.0, 0.22));
                } else {
                    let y = if u < 0.28 {
                        0.0
                    } else if u < 0.48 {
                        dist * seg(0.28, 0.48)
                    } else if u < 0.58 {
                        dist
                    } else if u < 0.78 {
                        dist * (1.0 - seg(0.58, 0.78))
                    } else {
                        0.0
                    };
                    o.pos = [p0[0], p0[1] + y, p0[2]];
                    touched = u < 0.8;
                    grip = if (0.5..0.8).contains(&u) { 0.8 } else { 0.2 };
                    let at = front(o.pos, o);
                    grasp = if u < 0.8 {
                        at
                    } else {
                        lerp(at, rest, seg(0.8, 1.0))
                    };
                }
            }
            Kind::Touch => {
                let top = add(o.top(), [0.0, -0.03, 0.02]);
                grasp = if u < 0.25 {
                    lerp(h0, top, seg(0.0, 0.25))
                } else if u < 0.75 {
                    touched = true;
                    top
                } else {
                    lerp(top, rest, seg(0.75, 1.0))
                };
            }
        }
        // Pouring: carried over the target, tilted, brought back.
        if let Kind::Pour { target } = ep.kind {
            let tp = self.objs[target].pos;
            let tr = self.objs[target].radius();
            let th = self.objs[target].spec.size[2];
            let o = &mut self.objs[ep.obj];
            let dir = normalize([tp[0] - p0[0], tp[1] - p0[1], 0.0]);
            let over = [
                tp[0] - dir[0] * (tr + 0.03),
                tp[1] - dir[1] * (tr + 0.03),
                tp[2] + th + 0.05,
            ];
            let up_pos = [p0[0], p0[1], p0[2] + 0.16];
            if (0.28..0.66).contains(&u) {
                let k = if u < 0.38 {
                    seg(0.28, 0.38)
                } else if u < 0.6 {
                    1.0
                } else {
                    1.0 - seg(0.6, 0.66)
                };
                o.pos = lerp(up_pos, over, k);
                o.tilt_axis = [-dir[1], dir[0], 0.0];
                o.tilt = if u < 0.38 {
                    0.0
                } else if u < 0.44 {
                    1.9 * seg(0.38, 0.44)
                } else if u < 0.54 {
                    1.9
                } else if u < 0.6 {
                    1.9 * (1.0 - seg(0.54, 0.6))
                } else {
                    0.0
                };
                grasp = o.grasp();
            } else {
                o.tilt = 0.0;
            }
        }
        // Putting into a container: the way down ends inside it.
        if let Kind::PutIn { container } = ep.kind {
            let c = self.objs[container].clone();
            let o = &mut self.objs[ep.obj];
            let lift = c.spec.size[2] + 0.12;
            let above = [c.pos[0], c.pos[1], c.pos[2] + lift];
            let inside = [c.pos[0], c.pos[1], c.pos[2] + 0.02];
            let g_off = [0.0, 0.0, (o.spec.size[2] * 0.55).min(0.12)];
            if (0.27..0.78).contains(&u) {
                let up_pos = [p0[0], p0[1], p0[2] + 0.16];
                o.pos = if u < 0.4 {
                    lerp(p0, up_pos, seg(0.27, 0.4))
                } else if u < 0.56 {
                    lerp(up_pos, above, seg(0.4, 0.56))
                } else if u < 0.7 {
                    lerp(above, inside, seg(0.56, 0.7))
                } else {
                    inside
                };
                grasp = add(o.pos, g_off);
            } else if u >= 0.78 {
                o.pos = inside;
                grasp = lerp(add(inside, g_off), rest, seg(0.78, 1.0));
            }
        }
        let o = &mut self.objs[ep.obj];
        if held {
            o.held = Some(hand_ent);
        } else if o.held == Some(hand_ent) {
            o.held = None;
            o.released = Some((hand_ent, t));
        }
        if touched || held {
            o.touched = Some(hand_ent);
        }
        let h = &mut self.hands[ep.hand];
        h.grasp = grasp;
        h.grip = grip;
    }

    fn render_state(&mut self, t: u32) -> WorldFrame {
        let mut shapes: Vec<Shape> = Vec::new();
        let mut states = vec![EntState::default(); self.entities.len()];
        let push = |shapes: &mut Vec<Shape>,
                    states: &mut Vec<EntState>,
                    ent: usize,
                    f: &mut dyn FnMut(&mut Vec<Shape>)| {
            let a = shapes.len();
            f(shapes);
            world::set_bounds(&mut states[ent], &shapes[a..]);
        };
        let [floor_m, wall_m, table_m] = self.stuff_mat;
        push(&mut shapes, &mut states, 0, &mut |s| {
            s.push(Shape {
                prim: Prim::Quad,
                transform: Transform::translate([0.0, 0.8, 0.0])
                    .then(&Transform::scaling([6.0, 6.0, 1.0])),
                material: floor_m,
                id: 1,
            });
        });
        push(&mut shapes, &mut states, 1, &mut |s| {
            s.push(Shape {
                prim: Prim::Quad,
                transform: Transform::translate([0.0, 1.6, 1.5])
                    .then(&Transform::roll_x(std::f64::consts::FRAC_PI_2))
                    .then(&Transform::scaling([6.0, 3.0, 1.0])),
                material: wall_m,
                id: 2,
            });
        });
        push(&mut shapes, &mut states, 2, &mut |s| {
            let c = [
                (TABLE_LO[0] + TABLE_HI[0]) / 2.0,
                (TABLE_LO[1] + TABLE_HI[1]) / 2.0,
            ];
            let size = [TABLE_HI[0] - TABLE_LO[0], TABLE_HI[1] - TABLE_LO[1]];
            s.push(Shape {
                prim: Prim::Box,
                transform: Transform::translate([c[0], c[1], TABLE_Z - 0.02])
                    .then(&Transform::scaling([size[0], size[1], 0.04])),
                material: table_m,
                id: 3,
            });
            for (x, y) in [(0.47, 0.45), (0.47, -0.45), (-0.47, 0.45), (-0.47, -0.45)] {
                s.push(Shape {
                    prim: Prim::Box,
                    transform: Transform::translate([
                        c[0] + x * size[0],
                        c[1] + y * size[1],
                        (TABLE_Z - 0.04) / 2.0,
                    ])
                    .then(&Transform::scaling([0.05, 0.05, TABLE_Z - 0.04])),
                    material: table_m,
                    id: 3,
                });
            }
        });
        // The table's state box is its top only (what things rest on).
        states[2].lo[2] = TABLE_Z - 0.04;
        for o in &self.objs {
            let id = self.entities[o.ent].id;
            push(&mut shapes, &mut states, o.ent, &mut |s| {
                objects::shapes(&o.spec, o.pose(), o.hinge, o.main, o.accent, id, s)
            });
            let st = &mut states[o.ent];
            st.held_by = o.held;
            st.hinge = o.hinge;
            st.tilt = o.tilt;
            st.released = o.released;
            if let Some(h) = o.touched {
                st.contacts.push(h);
            }
        }
        let mut active = None;
        for h in &self.hands {
            let id = self.entities[h.ent].id;
            let shoulder = [h.side * 0.2, -0.55, 1.25];
            let dir = normalize(sub(h.grasp, shoulder));
            let wrist = sub(h.grasp, super::math::scale(dir, 0.1));
            let elbow = sub(wrist, super::math::scale(dir, 0.3));
            push(&mut shapes, &mut states, h.ent, &mut |s| {
                body::hand(elbow, wrist, h.grip, h.skin, h.sleeve, id, s);
            });
            states[h.ent].pos = h.grasp;
            if super::math::norm(sub(h.grasp, h.rest)) > 0.08 {
                active = Some(h.grasp);
            }
        }
        for o in &self.objs {
            if let Some(h) = o.touched {
                states[h].contacts.push(o.ent);
            }
        }
        // Head-mounted camera: sways a little and turns towards the active hand.
        let goal = match active {
            Some(g) => lerp([0.0, 0.4, TABLE_Z], g, 0.6),
            None => [0.0, 0.4, TABLE_Z],
        };
        self.look = lerp(self.look, goal, 0.15);
        let ph = self.eye_phase + t as f64 * 0.05;
        let b = self.eye_base;
        let eye = [
            b[0] + 0.04 * super::math::sin(ph),
            b[1] + 0.02 * super::math::cos(ph * 0.7),
            b[2] + 0.015 * super::math::sin(ph * 1.3),
        ];
        let (c2w, w2c) = world::look_at(eye, self.look);
        WorldFrame {
            shapes,
            states,
            view: View {
                intrinsics: self.intr,
                world_to_camera: w2c,
                near: 0.05,
            },
            camera_to_world: c2w,
        }
    }
}
