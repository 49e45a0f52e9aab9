//! The `gta` preset's `Follow` act (cast by `GtaScene::new`).

use super::{standing, walk, Clock, Ctx};
use crate::math::{add, norm, sub};
use crate::world::Posture;

/// One person follows another along a path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Follow {
    pub(super) leader: usize,
    pub(super) follower: usize,
    pub(super) c: [f64; 2],
}

impl Follow {
    pub(super) fn play(&self, ctx: &mut Ctx, clock: &Clock) {
        let Follow {
            leader,
            follower,
            c,
        } = *self;
        let Clock { u, .. } = *clock;
        let ground = ctx.ground;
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
            clock.walking(standing(lp, lh, 1.0), lm),
            Posture::Walk,
            Some(ground),
        );
        let lhd = ctx.states[leader].pos;
        let mut fpose = clock.walking(standing(fp, fh, 1.0), fm);
        fpose.look = Some(add(lhd, [0.0, 0.0, 0.5]));
        ctx.person(follower, fpose, Posture::Walk, Some(ground));
    }
}
