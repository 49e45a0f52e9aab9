//! The `gta` preset's `Carry` act (cast by `GtaScene::new`).

use super::{ballistic, fwd, held_pose, left, on_foot, standing, walk, Clock, Ctx};
use crate::math::{add, atan2, lerp, scale, smooth, Transform};

/// How a carried thing leaves the hand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum End {
    PutDown,
    Drop,
    Throw,
}

/// Pick something up, carry it, then put it down, drop or throw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Carry {
    pub(super) p: usize,
    pub(super) obj: usize,
    pub(super) c: [f64; 2],
    pub(super) end: End,
}

impl Carry {
    pub(super) fn play(&self, ctx: &mut Ctx, clock: &Clock) {
        let Carry { p, obj, c, end } = *self;
        let Clock { u, dur, .. } = *clock;
        let ground = ctx.ground;
        let spec = ctx.spec(obj);
        let o0 = [c[0] + 0.6, c[1] + 0.2];
        let heading = 0.0;
        let stand_at = [o0[0] - 0.45, o0[1]];
        let dest = [stand_at[0] + 2.4, stand_at[1] + 0.9];
        let start = [c[0] - 2.4, c[1] - 0.5];
        let (grip_top, rest_z) = (spec.size[2], 0.0);
        let carry_hand = |pp: [f64; 2], h: f64| {
            add(
                [pp[0], pp[1], 0.0],
                add(scale(left(h), -0.26), [0.0, 0.0, 0.78]),
            )
        };
        let obj_ground = |xy: [f64; 2]| [xy[0], xy[1], rest_z];
        let (ppos, ph, moving) = if u < 0.25 {
            walk(start, stand_at, 0.0, 0.25, u)
        } else if u < 0.45 {
            (stand_at, heading, false)
        } else {
            let (q, hh, m) = walk(stand_at, dest, 0.45, 0.72, u);
            (
                q,
                if m {
                    hh
                } else {
                    atan2(dest[1] - stand_at[1], dest[0] - stand_at[0])
                },
                m,
            )
        };
        let mut pose = clock.walking(standing(ppos, ph, 1.0), moving);
        let mut held = false;
        let mut released: Option<f64> = None;
        let top = add(obj_ground(o0), [0.0, 0.0, grip_top]);
        let obj_pose;
        if u < 0.25 {
            obj_pose = Transform::yaw(heading, obj_ground(o0));
        } else if u < 0.33 {
            let k = smooth((u - 0.25) / 0.08);
            pose.tilt = 0.55 * k;
            pose.hands[1] = Some(lerp(carry_hand(ppos, ph), top, k));
            obj_pose = Transform::yaw(heading, obj_ground(o0));
        } else if u < 0.72
            || (end == End::Throw && u < 0.78)
            || (end == End::Drop && u < 0.78)
            || (end == End::PutDown && u < 0.83)
        {
            held = true;
            let k = smooth((u - 0.33) / 0.1);
            let mut hand = lerp(top, carry_hand(ppos, ph), k);
            pose.tilt = 0.55 * (1.0 - k);
            if u >= 0.72 {
                match end {
                    End::PutDown => {
                        let k2 = smooth((u - 0.74) / 0.07);
                        pose.tilt = 0.55 * k2;
                        let down = add(
                            [ppos[0], ppos[1], 0.0],
                            add(scale(fwd(ph), 0.45), [0.0, 0.0, grip_top]),
                        );
                        hand = lerp(carry_hand(ppos, ph), down, k2);
                    }
                    End::Throw => {
                        let k2 = smooth((u - 0.72) / 0.06);
                        hand = lerp(
                            carry_hand(ppos, ph),
                            add(
                                [ppos[0], ppos[1], 0.0],
                                add(scale(fwd(ph), -0.3), [0.0, 0.0, 1.6]),
                            ),
                            k2,
                        );
                    }
                    End::Drop => {}
                }
            }
            pose.hands[1] = Some(hand);
            obj_pose = held_pose(hand, &spec, ph, 0.0);
        } else {
            // Released: put down, dropped or thrown.
            let ur = match end {
                End::PutDown => 0.83,
                _ => 0.78,
            };
            released = Some(ur);
            let hand_at = match end {
                End::PutDown => add(
                    [ppos[0], ppos[1], 0.0],
                    add(scale(fwd(ph), 0.45), [0.0, 0.0, grip_top]),
                ),
                End::Throw => add(
                    [ppos[0], ppos[1], 0.0],
                    add(scale(fwd(ph), -0.3), [0.0, 0.0, 1.6]),
                ),
                End::Drop => carry_hand(ppos, ph),
            };
            let start_pose = held_pose(hand_at, &spec, ph, 0.0);
            let b0 = start_pose.t;
            let tau = (u - ur) * dur;
            let (v_h, v_z) = match end {
                End::Throw => (4.5, 2.5),
                _ => (0.0, 0.0),
            };
            let (z, land) = ballistic(b0[2], v_z, tau);
            let tt = tau.min(land);
            let xy = add(b0, scale(fwd(ph), v_h * tt));
            obj_pose = Transform::yaw(
                ph,
                [xy[0], xy[1], if end == End::PutDown { 0.0 } else { z }],
            );
            if end == End::PutDown {
                let k2 = smooth((u - 0.83) / 0.08);
                pose.tilt = 0.55 * (1.0 - k2);
            }
        }
        ctx.person(p, pose, on_foot(moving), Some(ground));
        ctx.object(obj, obj_pose, 0.0);
        let so = &mut ctx.states[obj];
        if held {
            so.held_by = Some(p);
        }
        if let Some(ur) = released {
            so.released = Some((p, clock.rel_frame(ur)));
        }
    }
}
