//! Articulated bodies: people built from capsules (head, torso, arms, legs,
//! hands) and egocentric hands (forearm, palm, fingers), posed
//! procedurally.

use super::math::{add, cos, lerp, norm, normalize, scale, sin, sub, Transform, V3};
use super::raster::{Material, Prim, Shape};

/// A capsule from `a` to `b` of radius `r`: a cylinder and two spheres.
pub fn capsule(a: V3, b: V3, r: f64, material: Material, id: u32, out: &mut Vec<Shape>) {
    out.push(Shape {
        prim: Prim::Cylinder,
        transform: Transform::segment(a, b, 2.0 * r),
        material,
        id,
    });
    for p in [a, b] {
        out.push(sphere(p, r, material, id));
    }
}

pub fn sphere(c: V3, r: f64, material: Material, id: u32) -> Shape {
    Shape {
        prim: Prim::Sphere,
        transform: Transform::translate(c).then(&Transform::scaling([2.0 * r; 3])),
        material,
        id,
    }
}

/// How a person stands at one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PersonPose {
    /// Pelvis position (world, Z up).
    pub pelvis: V3,
    /// Facing direction, radians about +Z (0 = +X).
    pub heading: f64,
    /// Walk cycle phase (radians) and stride amplitude (0 = standing).
    pub phase: f64,
    pub stride: f64,
    /// 0 = standing legs, 1 = seated (thighs forward).
    pub sit: f64,
    /// Body tilt forward about the feet (radians; π/2 = lying face down).
    pub tilt: f64,
    /// World targets for the left and right hands (None: arms hang/swing).
    pub hands: [Option<V3>; 2],
    /// Where the head looks (world point).
    pub look: Option<V3>,
    /// Body height scale (1 = 1.75 m).
    pub height: f64,
}

/// Joint positions a pose produces (for relations and attachments).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PersonJoints {
    pub head: V3,
    pub neck: V3,
    pub pelvis: V3,
    pub hands: [V3; 2],
    pub feet: [V3; 2],
    pub gaze: V3,
}

/// Two-bone reach: the elbow for a shoulder→hand pair of bone length `l`.
fn elbow(shoulder: V3, hand: V3, l: f64, bend_dir: V3) -> V3 {
    let d = sub(hand, shoulder);
    let dist = norm(d).min(2.0 * l * 0.999);
    let dirn = normalize(d);
    let mid = add(shoulder, scale(dirn, dist / 2.0));
    let off = (l * l - dist * dist / 4.0).max(0.0).sqrt();
    add(mid, scale(bend_dir, off))
}

/// Rotates a body-relative offset (x forward, y left, z up) by tilt and heading
/// around the pivot (feet), in world space.
fn place(p: &PersonPose, pivot: V3, local: V3) -> V3 {
    let (st, ct) = (sin(p.tilt), cos(p.tilt));
    // Tilt forward: rotate (x, z) about the pivot.
    let x = local[0] * ct + local[2] * st;
    let z = -local[0] * st + local[2] * ct;
    let (sh, ch) = (sin(p.heading), cos(p.heading));
    add(pivot, [x * ch - local[1] * sh, x * sh + local[1] * ch, z])
}

/// The shapes of a person and their joints.
pub fn person(
    p: &PersonPose,
    skin: Material,
    shirt: Material,
    trousers: Material,
    id: u32,
    out: &mut Vec<Shape>,
) -> PersonJoints {
    let s = p.height;
    let hip_h = 0.92 * s;
    // The pivot is the ground point under the pelvis (standing) or the pelvis itself.
    let pivot = [
        p.pelvis[0],
        p.pelvis[1],
        p.pelvis[2] - hip_h * (1.0 - p.sit) - (0.45 * s) * p.sit,
    ];
    let loc = |v: V3| place(p, pivot, v);
    let pelvis_l = [0.0, 0.0, hip_h * (1.0 - p.sit) + 0.45 * s * p.sit];
    let pelvis = loc(pelvis_l);
    let neck = loc(add(pelvis_l, [0.0, 0.0, 0.55 * s]));
    let head = loc(add(pelvis_l, [0.0, 0.0, 0.72 * s]));
    capsule(pelvis, neck, 0.15 * s, shirt, id, out);
    out.push(sphere(head, 0.11 * s, skin, id));
    // Legs.
    let mut feet = [[0.0; 3]; 2];
    for (i, side) in [1.0, -1.0].into_iter().enumerate() {
        let hip = add(pelvis_l, [0.0, side * 0.1 * s, -0.02]);
        let swing = p.stride * sin(p.phase + i as f64 * std::f64::consts::PI);
        let (knee, foot) = if p.sit > 0.5 {
            (
                add(hip, [0.45 * s, 0.0, 0.0]),
                add(hip, [0.5 * s, 0.0, -0.45 * s]),
            )
        } else {
            let knee = add(
                hip,
                [
                    0.46 * s * sin(swing * 0.9),
                    0.0,
                    -0.46 * s * cos(swing * 0.9),
                ],
            );
            let lift = (0.5 * swing.max(0.0)).min(0.3);
            (
                knee,
                add(
                    knee,
                    [
                        0.46 * s * sin(swing * 0.5 - lift),
                        0.0,
                        -0.46 * s * cos(swing * 0.5 - lift),
                    ],
                ),
            )
        };
        let (hip_w, knee_w, foot_w) = (loc(hip), loc(knee), loc(foot));
        capsule(hip_w, knee_w, 0.07 * s, trousers, id, out);
        capsule(knee_w, foot_w, 0.055 * s, trousers, id, out);
        feet[i] = foot_w;
    }
    // Arms: to a target if given, otherwise swinging.
    let mut hands = [[0.0; 3]; 2];
    for (i, side) in [1.0, -1.0].into_iter().enumerate() {
        let shoulder_l = add(pelvis_l, [0.0, side * 0.2 * s, 0.5 * s]);
        let shoulder = loc(shoulder_l);
        let hand = match p.hands[i] {
            Some(t) => t,
            None => {
                let swing = -p.stride * sin(p.phase + i as f64 * std::f64::consts::PI) * 0.8;
                loc(add(
                    shoulder_l,
                    [
                        0.55 * s * sin(swing),
                        side * 0.05 * s,
                        -0.55 * s * cos(swing),
                    ],
                ))
            }
        };
        let out_dir = normalize(sub(
            loc(add(shoulder_l, [-0.1, side * 0.3, -0.3])),
            shoulder,
        ));
        let el = elbow(shoulder, hand, 0.29 * s, out_dir);
        capsule(shoulder, el, 0.05 * s, shirt, id, out);
        capsule(el, hand, 0.042 * s, skin, id, out);
        out.push(sphere(hand, 0.055 * s, skin, id));
        hands[i] = hand;
    }
    let gaze = match p.look {
        Some(t) => normalize(sub(t, head)),
        None => normalize(sub(loc(add(pelvis_l, [1.0, 0.0, 0.62 * s])), head)),
    };
    // A nose makes the facing visible.
    out.push(sphere(add(head, scale(gaze, 0.1 * s)), 0.03 * s, skin, id));
    PersonJoints {
        head,
        neck,
        pelvis,
        hands,
        feet,
        gaze,
    }
}

/// An egocentric hand: the forearm enters from `elbow`, the palm is at
/// `wrist`, pointing along `dir`; `grip` 0 = open, 1 = closed.
pub fn hand(
    elbow_p: V3,
    wrist: V3,
    grip: f64,
    skin: Material,
    sleeve: Material,
    id: u32,
    out: &mut Vec<Shape>,
) -> V3 {
    let dir = normalize(sub(wrist, elbow_p));
    capsule(elbow_p, lerp(elbow_p, wrist, 0.75), 0.04, sleeve, id, out);
    capsule(lerp(elbow_p, wrist, 0.75), wrist, 0.032, skin, id, out);
    let side = normalize(super::math::cross(dir, [0.0, 0.0, 1.0]));
    let up = super::math::cross(side, dir);
    let palm = add(wrist, scale(dir, 0.05));
    out.push(Shape {
        prim: Prim::Box,
        transform: Transform {
            r: [
                [dir[0] * 0.09, side[0] * 0.085, up[0] * 0.03],
                [dir[1] * 0.09, side[1] * 0.085, up[1] * 0.03],
                [dir[2] * 0.09, side[2] * 0.085, up[2] * 0.03],
            ],
            t: palm,
        },
        material: skin,
        id,
    });
    for f in 0..4 {
        let o = (f as f64 - 1.5) * 0.021;
        let base = add(add(palm, scale(dir, 0.045)), scale(side, o));
        let bend = 0.3 + 1.1 * grip;
        let tip = add(
            base,
            add(scale(dir, 0.07 * cos(bend)), scale(up, -0.07 * sin(bend))),
        );
        capsule(base, tip, 0.009, skin, id, out);
    }
    let thumb_base = add(palm, scale(side, 0.045));
    let thumb_tip = add(
        thumb_base,
        add(scale(dir, 0.05), scale(side, 0.02 - 0.03 * grip)),
    );
    capsule(thumb_base, thumb_tip, 0.011, skin, id, out);
    // The grasp point, just below the palm.
    add(palm, scale(dir, 0.05))
}
