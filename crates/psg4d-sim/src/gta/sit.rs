//! The `gta` preset's `Sit` act (cast by `GtaScene::new`).

use super::{fwd, standing, walk, Clock, Ctx};
use crate::math::{lerp, smooth, Transform};
use crate::world::Posture;

/// Walk to a seat, sit, stand up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Sit {
    pub(super) p: usize,
    pub(super) seat: usize,
    pub(super) c: [f64; 2],
}

impl Sit {
    pub(super) fn play(&self, ctx: &mut Ctx, clock: &Clock) {
        let Sit { p, seat, c } = *self;
        let Clock { u, .. } = *clock;
        let ground = ctx.ground;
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
        let mut pose = clock.walking(standing(xy, heading, 1.0), moving);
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
}
