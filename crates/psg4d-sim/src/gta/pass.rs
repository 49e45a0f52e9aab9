//! The `gta` preset's `Pass` act (the robot scenes' `walk-by`).

use super::{on_foot, standing, walk, Clock, Ctx};

/// Walk from one place to another, touching nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Pass {
    pub(super) p: usize,
    pub(super) from: [f64; 2],
    pub(super) to: [f64; 2],
}

impl Pass {
    pub(super) fn play(&self, ctx: &mut Ctx, clock: &Clock) {
        let Pass { p, from, to } = *self;
        let ground = ctx.ground;
        let (pos, heading, moving) = walk(from, to, 0.1, 0.9, clock.u);
        let pose = clock.walking(standing(pos, heading, 1.0), moving);
        ctx.person(p, pose, on_foot(moving), Some(ground));
    }
}
