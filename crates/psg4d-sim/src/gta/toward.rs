//! The `gta` preset's `Toward` act (cast by `GtaScene::new`).

use super::{on_foot, standing, walk, Clock, Ctx};
use crate::math::atan2;
use crate::world::Posture;

/// A walker approaches (or leaves) someone standing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Toward {
    pub(super) stander: usize,
    pub(super) walker: usize,
    pub(super) c: [f64; 2],
    pub(super) away: bool,
}

impl Toward {
    pub(super) fn play(&self, ctx: &mut Ctx, clock: &Clock) {
        let Toward {
            stander,
            walker,
            c,
            away,
        } = *self;
        let Clock { u, .. } = *clock;
        let ground = ctx.ground;
        let at = [c[0] + 1.2, c[1]];
        let (wp, wh, moving) = if away {
            walk([c[0], c[1]], [c[0] - 3.6, c[1] - 0.6], 0.25, 0.92, u)
        } else {
            walk([c[0] - 3.6, c[1] + 0.4], [c[0], c[1]], 0.08, 0.75, u)
        };
        let heading = if moving {
            wh
        } else {
            atan2(at[1] - wp[1], at[0] - wp[0])
        };
        let mut wpose = clock.walking(standing(wp, heading, 1.0), moving);
        wpose.look = if moving && away {
            None
        } else {
            Some([at[0], at[1], 1.6])
        };
        ctx.person(walker, wpose, on_foot(moving), Some(ground));
        let wh_pos = ctx.states[walker].head.expect("person");
        let mut spose = standing(at, atan2(wp[1] - at[1], wp[0] - at[0]), 1.0);
        spose.look = Some(wh_pos);
        ctx.person(stander, spose, Posture::Stand, Some(ground));
    }
}
