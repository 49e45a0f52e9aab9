//! The `gta` preset's `Push` act (cast by `GtaScene::new`).

use super::{on_foot, standing, walk, Clock, Ctx};
use crate::math::Transform;

/// Push a box, bin or suitcase along the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Push {
    pub(super) p: usize,
    pub(super) obj: usize,
    pub(super) c: [f64; 2],
}

impl Push {
    pub(super) fn play(&self, ctx: &mut Ctx, clock: &Clock) {
        let Push { p, obj, c } = *self;
        let Clock { u, .. } = *clock;
        let ground = ctx.ground;
        let spec = ctx.spec(obj);
        let heading = 0.0;
        let o0 = [c[0] - 0.6, c[1]];
        let back = spec.size[0] / 2.0 + 0.42;
        let start = [o0[0] - back - 1.6, o0[1] - 0.3];
        let contact_at = [o0[0] - back, o0[1]];
        let dist = 2.6;
        let k = ((u - 0.3) / 0.55).clamp(0.0, 1.0);
        let ox = o0[0] + dist * k;
        let (ppos, ph, moving) = if u < 0.25 {
            walk(start, contact_at, 0.0, 0.25, u)
        } else {
            ([ox - back, o0[1]], heading, u > 0.3 && u < 0.85)
        };
        let mut pose = clock.walking(standing(ppos, ph, 1.0), moving);
        let touching = (0.27..0.87).contains(&u);
        if touching {
            let face = ox - spec.size[0] / 2.0;
            let hz = (spec.size[2] * 0.8).min(1.1);
            pose.hands = [
                Some([face, o0[1] + 0.15, hz]),
                Some([face, o0[1] - 0.15, hz]),
            ];
        }
        ctx.person(p, pose, on_foot(moving), Some(ground));
        ctx.object(obj, Transform::yaw(heading, [ox, o0[1], 0.0]), 0.0);
        if touching {
            ctx.states[p].contacts.push(obj);
            ctx.states[obj].contacts.push(p);
        }
    }
}
