//! The `gta` preset's `Drink` act (cast by `GtaScene::new`).

use super::{ballistic, fwd, held_pose, left, on_foot, standing, walk, Clock, Ctx};
use crate::math::{add, lerp, scale, smooth, Transform};

/// How a drink ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum DrinkEnd {
    /// Put down on the ground in front, standing.
    Ground,
    /// Dropped from the chest; the person walks away.
    Drop,
    /// Kept in the hand; the person walks away carrying it.
    Keep,
    /// Put down on a table top of this height in front; the person walks
    /// away.
    Table(f64),
}

/// Drink from a bottle or cup, then drop it, keep it or put it down.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Drink {
    pub(super) p: usize,
    pub(super) obj: usize,
    pub(super) c: [f64; 2],
    pub(super) end: DrinkEnd,
}

/// The heading of a drinker standing at the act's spot.
pub(super) const HEADING: f64 = -std::f64::consts::FRAC_PI_2 + 0.6;

impl Drink {
    pub(super) fn play(&self, ctx: &mut Ctx, clock: &Clock) {
        let Drink { p, obj, c, end } = *self;
        let drop = end == DrinkEnd::Drop;
        // Put down somewhere (the ground or a table) and at what height.
        let put = match end {
            DrinkEnd::Ground => Some(0.0),
            DrinkEnd::Table(h) => Some(h),
            DrinkEnd::Drop | DrinkEnd::Keep => None,
        };
        let Clock { u, dur, .. } = *clock;
        let ground = ctx.ground;
        let spec = ctx.spec(obj);
        let heading = HEADING;
        let at = [c[0], c[1]];
        let leave_to = [c[0] - 3.5, c[1] + 1.5];
        let (ppos, ph, moving) = match end {
            DrinkEnd::Drop => walk(at, leave_to, 0.82, 1.0, u),
            // Across the view, the bottle in the hand on the camera's side.
            DrinkEnd::Keep => walk(at, [c[0] + 2.2, c[1] + 0.2], 0.78, 1.0, u),
            DrinkEnd::Table(_) => walk(at, leave_to, 0.9, 1.0, u),
            DrinkEnd::Ground => (at, heading, false),
        };
        let ph = if moving { ph } else { heading };
        let mut pose = clock.walking(standing(ppos, ph, 1.0), moving);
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
        let release_u = match end {
            DrinkEnd::Drop => 0.78,
            DrinkEnd::Keep => f64::INFINITY,
            DrinkEnd::Ground | DrinkEnd::Table(_) => 0.83,
        };
        let released = u >= release_u;
        let tilt = 1.25 * k;
        // Without a drop, the drink is put down in front: on the ground,
        // bending down, or on a table top, reaching forward.
        let (put_h, bend) = match put {
            Some(h) if h > 0.0 => (h, 0.15),
            _ => (0.0, 0.55),
        };
        let ground_at = add(
            add([at[0], at[1], put_h], scale(fwd(heading), 0.5)),
            [0.0, 0.0, spec.size[2] * 0.4],
        );
        let obj_pose = if !released {
            let mut hand = lerp(chest, mouth, k);
            if put.is_some() && u >= 0.74 {
                let k2 = smooth((u - 0.74) / 0.08);
                pose.tilt = bend * k2;
                hand = lerp(chest, ground_at, k2);
            }
            pose.hands[1] = Some(hand);
            pose.look = None;
            // Tilt the top towards the face.
            Transform::translate(hand)
                .then(&Transform::axis_angle(left(ph), -tilt))
                .then(&Transform::yaw(ph, [0.0, 0.0, -spec.size[2] * 0.4]))
        } else if !drop {
            pose.tilt = bend * (1.0 - smooth((u - 0.83) / 0.08));
            Transform::yaw(heading, [ground_at[0], ground_at[1], put_h])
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
            so.released = Some((p, clock.rel_frame(release_u)));
        } else {
            so.held_by = Some(p);
        }
    }
}
