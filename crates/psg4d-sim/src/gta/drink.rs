//! The `gta` preset's `Drink` act (cast by `GtaScene::new`).

use super::{ballistic, fwd, held_pose, left, on_foot, standing, walk, Clock, Ctx};
use crate::math::{add, lerp, scale, smooth, Transform};

/// Drink from a bottle or cup; optionally drop it and walk away.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Drink {
    pub(super) p: usize,
    pub(super) obj: usize,
    pub(super) c: [f64; 2],
    pub(super) drop: bool,
}

impl Drink {
    pub(super) fn play(&self, ctx: &mut Ctx, clock: &Clock) {
        let Drink { p, obj, c, drop } = *self;
        let Clock { u, dur, .. } = *clock;
        let ground = ctx.ground;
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
            so.released = Some((p, clock.rel_frame(release_u)));
        } else {
            so.held_by = Some(p);
        }
    }
}
