//! The `gta` preset's `Drive` act (cast by `GtaScene::new`).

use super::{standing, Clock, Ctx};
use crate::math::Transform;
use crate::world::Posture;

/// Drive a car across the lane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Drive {
    pub(super) p: usize,
    pub(super) car: usize,
    pub(super) y: f64,
    pub(super) dir: f64,
}

impl Drive {
    pub(super) fn play(&self, ctx: &mut Ctx, clock: &Clock) {
        let Drive { p, car, y, dir } = *self;
        let Clock { u, .. } = *clock;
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
}
