//! The `gta` preset's `Ride` act (cast by `GtaScene::new`).

use super::{standing, walk, Clock, Ctx};
use crate::math::{lerp, sin, smooth, Transform, V3};
use crate::world::Posture;

/// Walk to a motorcycle, get on, ride; stop and get off, or fall off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Ride {
    pub(super) p: usize,
    pub(super) moto: usize,
    pub(super) c: [f64; 2],
    pub(super) fall: bool,
}

impl Ride {
    pub(super) fn play(&self, ctx: &mut Ctx, clock: &Clock) {
        let Ride { p, moto, c, fall } = *self;
        let Clock { u, dur, .. } = *clock;
        let ground = ctx.ground;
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
                clock.walking(standing(wp, wh, 1.0), m),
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
}
