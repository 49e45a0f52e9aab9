//! The `gta` preset's `Talk` act (cast by `GtaScene::new`).

use super::{fwd, left, standing, walk, Clock, Ctx};
use crate::math::{add, scale, sin, V3};
use crate::world::Posture;

/// Two people face each other and talk; one may leave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Talk {
    pub(super) a: usize,
    pub(super) b: usize,
    pub(super) c: [f64; 2],
    pub(super) leave: bool,
}

impl Talk {
    pub(super) fn play(&self, ctx: &mut Ctx, clock: &Clock) {
        let Talk { a, b, c, leave } = *self;
        let Clock { u, secs, .. } = *clock;
        let ground = ctx.ground;
        let (pa, pb0) = ([c[0] - 0.7, c[1]], [c[0] + 0.7, c[1]]);
        let (pb, bh, bm) = if leave {
            walk(pb0, [c[0] + 4.0, c[1] + 0.8], 0.72, 1.0, u)
        } else {
            (pb0, std::f64::consts::PI, false)
        };
        let talking = !bm && u < 0.72;
        let gest = |h: f64, p: [f64; 2], k: f64| -> Option<V3> {
            talking.then(|| {
                add(
                    add([p[0], p[1], 1.25], scale(fwd(h), 0.38)),
                    add(
                        scale(left(h), -0.12),
                        [0.0, 0.0, 0.08 * sin(secs * 6.0 + k)],
                    ),
                )
            })
        };
        let ah = 0.0;
        let mut ap = standing(pa, ah, 1.0);
        ap.hands[1] = gest(ah, pa, 0.0);
        ap.look = Some([pb[0], pb[1], 1.6]);
        ctx.person(a, ap, Posture::Stand, Some(ground));
        ctx.states[a].gesturing = talking;
        let bh2 = if bm { bh } else { std::f64::consts::PI };
        let mut bp = clock.walking(standing(pb, bh2, 1.0), bm);
        bp.hands[1] = gest(bh2, pb, 1.5);
        bp.look = if bm { None } else { Some([pa[0], pa[1], 1.6]) };
        ctx.person(
            b,
            bp,
            if bm { Posture::Walk } else { Posture::Stand },
            Some(ground),
        );
        ctx.states[b].gesturing = talking;
    }
}
