//! Relations computed from the simulated state of every frame — contacts,
//! attachments, support, velocities, gaze, distances and depth order as
//! seen by the camera — and turned into spans. Nothing here is typed in per
//! video: a relation holds on a frame exactly when its rule holds on the
//! state of that frame (and its neighbours, for velocities), and both
//! entities are visible in the rendered image.

use super::math::{dot, norm, sub, V3};
use super::predicates as pred;
use super::world::{EntState, Posture, Role, SimEntity};
use psg4d_core::{Relation, Span};
use std::collections::BTreeMap;

/// What the renderer saw of one entity on one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Seen {
    pub pixels: u32,
    /// Pixel bounding box `[x0, y0, x1, y1]` (inclusive).
    pub bbox: [u32; 4],
    /// Mean camera depth of its visible pixels (metres).
    pub depth: f64,
}

/// Thresholds of a preset: `scale` multiplies distances (table-top vs street).
#[derive(Debug, Clone, Copy)]
pub struct Rules {
    pub fps: f64,
    /// Multiplies distance thresholds.
    pub scale: f64,
    /// Multiplies speed thresholds.
    pub speed: f64,
    /// Minimum visible pixels for an entity to take part in a relation.
    pub min_pixels: u32,
}

/// Per-frame predicate runs are cleaned before becoming spans: gaps of up
/// to this many frames are filled, then runs shorter than [`MIN_RUN`] dropped.
pub const FILL_GAP: usize = 2;
/// Shortest span kept, in frames.
pub const MIN_RUN: usize = 3;

fn horiz(v: V3) -> V3 {
    [v[0], v[1], 0.0]
}

/// Horizontal gap between two boxes (0 when they overlap).
fn gap(a: &EntState, b: &EntState) -> f64 {
    let dx = (a.lo[0] - b.hi[0]).max(b.lo[0] - a.hi[0]).max(0.0);
    let dy = (a.lo[1] - b.hi[1]).max(b.lo[1] - a.hi[1]).max(0.0);
    (dx * dx + dy * dy).sqrt()
}

fn inside_xy(p: V3, b: &EntState) -> bool {
    p[0] >= b.lo[0] && p[0] <= b.hi[0] && p[1] >= b.lo[1] && p[1] <= b.hi[1]
}

fn cosine(a: V3, b: V3) -> f64 {
    let (na, nb) = (norm(a), norm(b));
    if na == 0.0 || nb == 0.0 {
        0.0
    } else {
        dot(a, b) / (na * nb)
    }
}

/// Per-frame velocity of `pos` (m/s), backward differences, frame 0 copying frame 1.
fn velocities(states: &[Vec<EntState>], fps: f64, f: impl Fn(&EntState) -> V3) -> Vec<Vec<V3>> {
    let t_n = states.len();
    let n = states.first().map_or(0, Vec::len);
    let mut out = vec![vec![[0.0; 3]; n]; t_n];
    for t in 1..t_n {
        for e in 0..n {
            out[t][e] = super::math::scale(sub(f(&states[t][e]), f(&states[t - 1][e])), fps);
        }
    }
    if t_n > 1 {
        out[0] = out[1].clone();
    }
    out
}

/// Turns a per-frame boolean into cleaned spans.
pub fn spans_of(on: &[bool]) -> Vec<Span> {
    let mut v = on.to_vec();
    // Fill short gaps between runs.
    let mut i = 0;
    while i < v.len() {
        if !v[i] {
            let s = i;
            while i < v.len() && !v[i] {
                i += 1;
            }
            if s > 0 && i < v.len() && i - s <= FILL_GAP {
                v[s..i].iter_mut().for_each(|x| *x = true);
            }
        } else {
            i += 1;
        }
    }
    let mut out = Vec::new();
    let mut i = 0;
    while i < v.len() {
        if v[i] {
            let s = i;
            while i < v.len() && v[i] {
                i += 1;
            }
            if i - s >= MIN_RUN {
                out.push(Span::new(s as u32, (i - 1) as u32));
            }
        } else {
            i += 1;
        }
    }
    out
}

/// Every relation of a video. `predicates` is the preset's vocabulary;
/// rules whose predicate is not in it never fire.
pub fn extract(
    entities: &[SimEntity],
    states: &[Vec<EntState>],
    seen: &[Vec<Seen>],
    rules: &Rules,
    predicates: &[&str],
) -> Vec<Relation> {
    let t_n = states.len();
    let n = entities.len();
    let vel = velocities(states, rules.fps, |s| s.pos);
    let hinge_v = velocities(states, rules.fps, |s| [s.hinge, 0.0, 0.0]);
    let tilt_v = velocities(states, rules.fps, |s| [s.tilt, 0.0, 0.0]);
    let pidx: BTreeMap<&str, usize> = predicates
        .iter()
        .enumerate()
        .map(|(i, p)| (*p, i))
        .collect();
    let mut on: BTreeMap<(usize, usize, usize), Vec<bool>> = BTreeMap::new();
    let sc = rules.scale;
    for t in 0..t_n {
        let st = &states[t];
        let mut fire = |a: usize, b: usize, p: &str| {
            if let Some(&pi) = pidx.get(p) {
                on.entry((a, b, pi)).or_insert_with(|| vec![false; t_n])[t] = true;
            }
        };
        for a in 0..n {
            let ra = entities[a].role;
            let sa = &st[a];
            let va = vel[t][a];
            let speed_a = norm(horiz(va));
            for b in 0..n {
                if a == b {
                    continue;
                }
                let rb = entities[b].role;
                let sb = &st[b];
                let vb = vel[t][b];
                let d = sub(sb.pos, sa.pos);
                let contact = sb.contacts.contains(&a) || sa.contacts.contains(&b);
                let holding = sb.held_by == Some(a);
                let agent = matches!(ra, Role::Hand | Role::Person);
                if agent && matches!(rb, Role::Object | Role::Vehicle) {
                    if holding {
                        fire(a, b, pred::HOLDING);
                        // Lifting off a rest, or lowering onto one, within a second.
                        let win = rules.fps as usize;
                        let rested =
                            |u: usize| states[u][b].held_by.is_none() && norm(vel[u][b]) < 0.05;
                        if vb[2] > 0.25 * rules.speed && (t.saturating_sub(win)..t).any(rested) {
                            fire(a, b, pred::PICKING_UP);
                        } else if vb[2] < -0.25 * rules.speed
                            && (t + 1..(t + win).min(t_n)).any(rested)
                        {
                            fire(a, b, pred::PUTTING_DOWN);
                        }
                        if ra == Role::Person && sa.posture == Posture::Walk {
                            fire(a, b, pred::CARRYING);
                        }
                        if let Some(h) = sa.head {
                            if norm(sub([sb.pos[0], sb.pos[1], sb.hi[2]], h)) < 0.2 && sb.tilt > 0.6
                            {
                                fire(a, b, pred::DRINKING_FROM);
                            }
                        }
                    } else if contact {
                        let hv = hinge_v[t][b][0];
                        let hs = norm(horiz(vb));
                        if hv > 0.4 {
                            fire(a, b, pred::OPENING);
                        } else if hv < -0.4 {
                            fire(a, b, pred::CLOSING);
                        } else if hs > 0.12 * rules.speed && ra == Role::Hand {
                            if dot(horiz(vb), horiz(d)) > 0.0 {
                                fire(a, b, pred::PUSHING);
                            } else {
                                fire(a, b, pred::PULLING);
                            }
                        } else if hs > 0.3 * rules.speed
                            && ra == Role::Person
                            && dot(horiz(vb), horiz(d)) > 0.0
                        {
                            fire(a, b, pred::PUSHING);
                        } else if ra == Role::Hand {
                            fire(a, b, pred::TOUCHING);
                        }
                    } else if ra == Role::Hand {
                        let d3 = norm(d);
                        if norm(va) > 0.3 * rules.speed
                            && cosine(va, d) > 0.9
                            && d3 < 0.45
                            && d3 > 0.04
                        {
                            fire(a, b, pred::REACHING_FOR);
                        }
                    }
                    // Released recently: dropped (falling) or thrown (flying fast).
                    if let Some((who, f)) = sb.released {
                        let since = t as i64 - f as i64;
                        if who == a
                            && since >= 0
                            && (since as f64) < 1.5 * rules.fps
                            && sb.support.is_none()
                            && sb.held_by.is_none()
                        {
                            if norm(horiz(vb)) > 2.0 {
                                fire(a, b, pred::THROWING);
                            } else if vb[2] < -0.4 {
                                fire(a, b, pred::DROPPING);
                            }
                        }
                    }
                }
                // Support: resting on a surface or an object.
                if matches!(ra, Role::Object | Role::Animal | Role::Vehicle)
                    && matches!(rb, Role::Surface | Role::Object | Role::Vehicle)
                    && sa.held_by.is_none()
                {
                    let on_top = sa.support == Some(b)
                        || (sa.support.is_none()
                            && (sa.lo[2] - sb.hi[2]).abs() < 0.015 * sc.max(1.0)
                            && inside_xy(sa.pos, sb)
                            && rb != Role::Vehicle);
                    if on_top {
                        if ra == Role::Animal && speed_a > 0.3 {
                            fire(a, b, pred::WALKING_ON);
                        } else {
                            fire(a, b, pred::ON);
                        }
                    }
                    if entities[b].container
                        && rb == Role::Object
                        && inside_xy(sa.pos, sb)
                        && sa.pos[2] > sb.lo[2]
                        && sa.pos[2] < sb.hi[2] + 0.02
                        && sa.support.is_none()
                    {
                        fire(a, b, pred::IN);
                    }
                }
                // Pouring: tilted, held, just above and beside a container.
                if ra == Role::Object
                    && rb == Role::Object
                    && st[a].held_by.is_some()
                    && st[a].tilt > 1.0
                    && gap(sa, sb) < 0.03 * sc
                    && sa.pos[2] > sb.hi[2]
                    && entities[b].container
                {
                    fire(a, b, pred::POURING_INTO);
                }
                // Next to: two resting things close together on the same level.
                let things = matches!(
                    ra,
                    Role::Object | Role::Vehicle | Role::Animal | Role::Person
                ) && matches!(
                    rb,
                    Role::Object | Role::Vehicle | Role::Animal | Role::Person
                );
                if things
                    && entities[a].id < entities[b].id
                    && sa.held_by.is_none()
                    && sb.held_by.is_none()
                    && (sa.lo[2] - sb.lo[2]).abs() < 0.03 * sc.max(1.0)
                    && gap(sa, sb) < 0.1 * sc
                    && gap(sa, sb) > 0.0
                {
                    fire(a, b, pred::NEXT_TO);
                }
                // Depth order as the camera sees it.
                if things && entities[a].id < entities[b].id {
                    let (qa, qb) = (&seen[t][a], &seen[t][b]);
                    if qa.pixels >= rules.min_pixels
                        && qb.pixels >= rules.min_pixels
                        && norm(d) < 0.6 * sc
                    {
                        let ov = (qa.bbox[2].min(qb.bbox[2]) as i64
                            - qa.bbox[0].max(qb.bbox[0]) as i64
                            + 1)
                        .max(0) as f64;
                        let wmin =
                            ((qa.bbox[2] - qa.bbox[0] + 1).min(qb.bbox[2] - qb.bbox[0] + 1)) as f64;
                        if ov >= 0.3 * wmin {
                            if qa.depth < qb.depth - 0.1 * sc {
                                fire(a, b, pred::IN_FRONT_OF);
                            } else if qa.depth > qb.depth + 0.1 * sc {
                                fire(a, b, pred::BEHIND);
                            }
                        }
                    }
                }
                // People.
                if matches!(ra, Role::Person | Role::Animal) {
                    person_rules(a, b, t, entities, states, &vel, &tilt_v, rules, &mut fire);
                }
            }
        }
    }
    let mut out = Vec::new();
    for ((a, b, pi), frames) in on {
        let vis: Vec<bool> = frames
            .iter()
            .enumerate()
            .map(|(t, &x)| {
                x && seen[t][a].pixels >= rules.min_pixels && seen[t][b].pixels >= rules.min_pixels
            })
            .collect();
        let spans = spans_of(&vis);
        if !spans.is_empty() {
            out.push(Relation::new(
                entities[a].id,
                entities[b].id,
                predicates[pi],
                spans,
            ));
        }
    }
    out
}

#[allow(clippy::too_many_arguments)]
fn person_rules(
    a: usize,
    b: usize,
    t: usize,
    entities: &[SimEntity],
    states: &[Vec<EntState>],
    vel: &[Vec<V3>],
    tilt_v: &[Vec<V3>],
    rules: &Rules,
    fire: &mut dyn FnMut(usize, usize, &str),
) {
    let st = &states[t];
    let (sa, sb) = (&st[a], &st[b]);
    let rb = entities[b].role;
    let va = vel[t][a];
    let speed = norm(horiz(va));
    let d = sub(sb.pos, sa.pos);
    let dist = norm(horiz(d));
    if sa.support == Some(b) {
        match (sa.posture, rb) {
            (Posture::Walk, Role::Surface) => fire(a, b, pred::WALKING_ON),
            (Posture::Stand, Role::Surface) => fire(a, b, pred::STANDING_ON),
            (Posture::Lie, Role::Surface) => fire(a, b, pred::LYING_ON),
            (Posture::Sit, Role::Object) => fire(a, b, pred::SITTING_ON),
            (_, Role::Vehicle) => {
                let vb = norm(horiz(vel[t][b]));
                if sa.inside == Some(b) {
                    if vb > 0.5 {
                        fire(a, b, pred::DRIVING);
                    }
                } else if vb > 0.5 {
                    fire(a, b, pred::RIDING);
                } else if sa.posture == Posture::Sit {
                    fire(a, b, pred::SITTING_ON);
                }
            }
            _ => {}
        }
    }
    let contact = sa.contacts.contains(&b);
    if rb == Role::Vehicle && contact && sa.support != Some(b) {
        // Mounting or dismounting: the body moving onto or off the seat.
        let toward = dot(horiz(va), horiz(d));
        if speed > 0.1 && toward > 0.0 {
            fire(a, b, pred::GETTING_ON);
        } else if speed > 0.1 && toward < 0.0 {
            fire(a, b, pred::GETTING_OFF);
        }
    }
    // Falling off: just left a vehicle's seat and toppling.
    if rb == Role::Vehicle && sa.support != Some(b) && tilt_v[t][a][0] > 0.8 {
        let recent = (t.saturating_sub((1.5 * rules.fps) as usize)..t)
            .any(|u| states[u][a].support == Some(b));
        if recent {
            fire(a, b, pred::FALLING_OFF);
        }
    }
    if matches!(
        rb,
        Role::Person | Role::Object | Role::Vehicle | Role::Animal
    ) {
        if let (Some(g), Some(h)) = (sa.gaze, sa.head) {
            // Look at the head of a person, the middle of anything else.
            let to = sub(sb.head.unwrap_or(sb.pos), h);
            if cosine(g, to) > 0.96 && norm(to) < 8.0 {
                fire(a, b, pred::LOOKING_AT);
                if rb == Role::Person && sa.gesturing && dist < 2.5 && speed < 0.2 {
                    if let (Some(gb), Some(hb)) = (sb.gaze, sb.head) {
                        if cosine(gb, sub(h, hb)) > 0.9 {
                            fire(a, b, pred::TALKING_TO);
                        }
                    }
                }
            }
        }
        if sa.posture == Posture::Walk && speed > 0.5 && dist < 10.0 && dist > 0.8 {
            let c = cosine(horiz(va), horiz(d));
            let vb = vel[t][b];
            let following = matches!(rb, Role::Person | Role::Animal | Role::Vehicle)
                && norm(horiz(vb)) > 0.4
                && cosine(horiz(va), horiz(vb)) > 0.85
                && dist < 4.0
                && c > 0.85;
            if following {
                fire(a, b, pred::FOLLOWING);
            } else if c > 0.85 {
                fire(a, b, pred::WALKING_TOWARD);
            } else if c < -0.85 && dist < 8.0 {
                fire(a, b, pred::WALKING_AWAY_FROM);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_fill_short_gaps_and_drop_short_runs() {
        let f = |s: &str| s.chars().map(|c| c == '1').collect::<Vec<bool>>();
        assert_eq!(spans_of(&f("0111001110")), vec![Span::new(1, 8)]);
        assert_eq!(spans_of(&f("1100000111")), vec![Span::new(7, 9)]);
        assert_eq!(
            spans_of(&f("1110001111")),
            vec![Span::new(0, 2), Span::new(6, 9)]
        );
        assert_eq!(spans_of(&f("0000")), vec![]);
    }
}
