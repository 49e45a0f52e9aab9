//! Motion blur: the colour camera integrates light while its shutter is
//! open, so whatever moves during the exposure is smeared along its path.
//! The simulator renders the scene at [`SAMPLES`] instants spread evenly
//! over the exposure, centred on the frame's time, and averages their
//! colour. Between two frames every shape (and the camera) moves on the
//! straight line between its poses at those frames, so the smear follows
//! the simulated velocities, including the camera's own. Masks and depth
//! stay those of the frame's instant: the labels are exact, the colour is
//! what a camera with that shutter records.

use crate::math::{lerp, Transform};
use crate::raster::{self, Frame, Light, Shape, View};

/// Instants rendered per blurred frame.
pub const SAMPLES: usize = 8;

/// The poses of one frame that blur needs: its shapes and its camera.
pub struct Poses<'a> {
    pub shapes: &'a [Shape],
    pub view: &'a View,
}

/// `a + s·(b − a)`, element by element (rotations too: the poses of two
/// consecutive frames differ by a small rotation, for which this is close
/// to the rotation between them).
fn lerp_transform(a: &Transform, b: &Transform, s: f64) -> Transform {
    Transform {
        r: std::array::from_fn(|i| lerp(a.r[i], b.r[i], s)),
        t: lerp(a.t, b.t, s),
    }
}

/// `cur`'s shapes moved `s` of the way towards `other` (`s` may be
/// negative: away from it). Shapes are paired by entity id and by their
/// order within the entity. A shape stays where it is at `cur` when its
/// entity has another number of shapes in `other` (it appears, vanishes
/// or changes form) or its partner there is another primitive.
fn shapes_towards(cur: &[Shape], other: &[Shape], s: f64) -> Vec<Shape> {
    use std::collections::HashMap;
    let mut groups: HashMap<u32, Vec<&Shape>> = HashMap::new();
    for sh in other {
        groups.entry(sh.id).or_default().push(sh);
    }
    let mut counts: HashMap<u32, usize> = HashMap::new();
    for sh in cur {
        *counts.entry(sh.id).or_default() += 1;
    }
    let mut seen: HashMap<u32, usize> = HashMap::new();
    cur.iter()
        .map(|sh| {
            let k = seen.entry(sh.id).or_default();
            let i = *k;
            *k += 1;
            let partner = groups
                .get(&sh.id)
                .filter(|g| g.len() == counts[&sh.id])
                .map(|g| g[i])
                .filter(|o| o.prim == sh.prim);
            match partner {
                Some(o) => Shape {
                    transform: lerp_transform(&sh.transform, &o.transform, s),
                    ..*sh
                },
                None => *sh,
            }
        })
        .collect()
}

/// The poses at `s` frames from `cur` (−½·exposure ≤ s ≤ ½·exposure):
/// towards `next` for s > 0 and towards `prev` for s < 0, extrapolating
/// from the other neighbour at the first and last frame.
fn poses_at(prev: Option<&Poses>, cur: &Poses, next: Option<&Poses>, s: f64) -> (Vec<Shape>, View) {
    let (other, k) = match (s >= 0.0, prev, next) {
        (true, _, Some(n)) => (n, s),
        (true, Some(p), None) => (p, -s),
        (false, Some(p), _) => (p, -s),
        (false, None, Some(n)) => (n, s),
        (_, None, None) => return (cur.shapes.to_vec(), *cur.view),
    };
    let view = View {
        world_to_camera: lerp_transform(&cur.view.world_to_camera, &other.view.world_to_camera, k),
        ..*cur.view
    };
    (shapes_towards(cur.shapes, other.shapes, k), view)
}

/// The colour image of `cur` with the shutter open for `exposure` frame
/// intervals (shutter time × frame rate), rendered into `scratch` (whose
/// size and background must be the frame's). Where nothing moves the
/// result equals the frame's own render exactly.
pub fn blurred_rgb(
    prev: Option<&Poses>,
    cur: &Poses,
    next: Option<&Poses>,
    exposure: f64,
    light: &Light,
    scratch: &mut Frame,
) -> Vec<u8> {
    let mut sum = vec![0u32; scratch.rgb.len()];
    for i in 0..SAMPLES {
        let s = ((i as f64 + 0.5) / SAMPLES as f64 - 0.5) * exposure;
        let (shapes, view) = poses_at(prev, cur, next, s);
        raster::render(&shapes, &view, light, scratch);
        for (acc, &v) in sum.iter_mut().zip(&scratch.rgb) {
            *acc += v as u32;
        }
    }
    let n = SAMPLES as u32;
    sum.into_iter().map(|v| ((v + n / 2) / n) as u8).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raster::{Material, Prim};
    use psg4d_geometry::Intrinsics;

    const W: u32 = 160;
    const H: u32 = 120;

    fn view() -> View {
        View {
            intrinsics: Intrinsics {
                fx: 100.0,
                fy: 100.0,
                cx: 80.0,
                cy: 60.0,
                width: W,
                height: H,
            },
            world_to_camera: Transform::IDENTITY,
            near: 0.05,
        }
    }

    fn light() -> Light {
        Light {
            towards: [0.0, 0.0, -1.0],
            ambient: 1.0,
            colour: [1.0, 1.0, 1.0],
        }
    }

    /// A white 0.4 m square facing the camera at 2 m, centred `x` metres right.
    fn square(x: f64) -> Vec<Shape> {
        vec![Shape {
            prim: Prim::Quad,
            transform: Transform::translate([x, 0.0, 2.0])
                .then(&Transform::scaling([0.4, 0.4, 1.0])),
            material: Material::plain([1.0, 1.0, 1.0]),
            id: 1,
        }]
    }

    fn frame() -> Frame {
        Frame::new(W, H)
    }

    fn row(rgb: &[u8], y: u32) -> Vec<u8> {
        (0..W).map(|x| rgb[((y * W + x) * 3) as usize]).collect()
    }

    #[test]
    fn nothing_moving_gives_the_plain_render_exactly() {
        let (shapes, v) = (square(0.0), view());
        let mut plain = frame();
        raster::render(&shapes, &v, &light(), &mut plain);
        let p = Poses {
            shapes: &shapes,
            view: &v,
        };
        let blurred = blurred_rgb(Some(&p), &p, Some(&p), 0.5, &light(), &mut frame());
        assert_eq!(blurred, plain.rgb);
    }

    /// The square moves 0.2 m a frame across the view at 2 m: 10 px a frame
    /// at fx = 100. With the shutter open for half a frame, each vertical
    /// edge becomes a ramp 5 px wide, and the light it spreads is the light
    /// the square sends (the row's sum of brightness is kept).
    #[test]
    fn a_moving_square_leaves_a_ramp_as_long_as_its_path_during_the_exposure() {
        let v = view();
        let (a, b, c) = (square(-0.2), square(0.0), square(0.2));
        fn pose<'a>(shapes: &'a [Shape], view: &'a View) -> Poses<'a> {
            Poses { shapes, view }
        }
        let blurred = blurred_rgb(
            Some(&pose(&a, &v)),
            &pose(&b, &v),
            Some(&pose(&c, &v)),
            0.5,
            &light(),
            &mut frame(),
        );
        let mut sharp = frame();
        raster::render(&b, &v, &light(), &mut sharp);
        let (rb, rs) = (row(&blurred, 60), row(&sharp.rgb, 60));
        let lit = *rs.iter().max().unwrap();
        assert!(lit > 100, "the box is lit: {lit}");
        // The sharp square's edge: no pixel between background and box.
        let partial = |r: &[u8]| r.iter().filter(|&&p| p > 0 && p < lit).count();
        assert_eq!(partial(&rs), 0);
        // The 8 instants put each edge at 8 places 0.625 px apart, from
        // 2.19 px before its sharp place (a pixel centre) to 2.19 px after:
        // the 5 pixel centres in that span are covered at some instants
        // only.
        assert_eq!(partial(&rb), 10, "{rb:?}");
        // The light is kept: the row sums to the square's width, 0.4 m ·
        // 100 px / 2 m = 20 px, of full brightness (the sharp render has 21
        // lit pixels: both edges fall on pixel centres).
        let sum: u32 = rb.iter().map(|&p| p as u32).sum();
        assert!(
            sum.abs_diff(20 * lit as u32) * 100 <= 20 * lit as u32,
            "{sum}: {rb:?}"
        );
        // Pixels the square covers for the whole exposure stay fully lit.
        assert_eq!(rb[80], lit);
    }

    #[test]
    fn a_moving_camera_blurs_a_still_scene() {
        let shapes = square(0.0);
        let v0 = view();
        let mut moved = view();
        moved.world_to_camera = Transform::translate([0.2, 0.0, 0.0]);
        let cur = Poses {
            shapes: &shapes,
            view: &v0,
        };
        let next = Poses {
            shapes: &shapes,
            view: &moved,
        };
        // Only a following frame (the first frame of a video): the
        // motion before it is extrapolated backwards.
        let blurred = blurred_rgb(None, &cur, Some(&next), 0.5, &light(), &mut frame());
        let mut sharp = frame();
        raster::render(&shapes, &v0, &light(), &mut sharp);
        let lit = *row(&sharp.rgb, 60).iter().max().unwrap();
        let partial = row(&blurred, 60)
            .iter()
            .filter(|&&p| p > 0 && p < lit)
            .count();
        assert_eq!(partial, 10);
    }

    #[test]
    fn an_entity_that_changes_its_shapes_is_not_moved() {
        let mut two = square(0.2);
        two.extend(square(0.3));
        let moved = shapes_towards(&square(0.0), &two, 0.5);
        assert_eq!(moved, square(0.0));
        let moved = shapes_towards(&square(0.0), &square(0.2), 0.5);
        assert_eq!(moved, square(0.1));
    }
}
