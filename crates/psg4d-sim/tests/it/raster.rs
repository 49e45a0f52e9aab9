//! The rasteriser against analytic answers: which surface owns each pixel,
//! and the depth along each pixel's ray.

use psg4d_geometry::Intrinsics;
use psg4d_sim::math::Transform;
use psg4d_sim::raster::{render, Frame, Light, Material, Prim, Shape, View};

const W: u32 = 64;
const H: u32 = 48;

fn view() -> View {
    View {
        intrinsics: Intrinsics {
            fx: 60.0,
            fy: 60.0,
            cx: 31.5,
            cy: 23.5,
            width: W,
            height: H,
        },
        // World coordinates are camera coordinates (+Z forward, +Y down).
        world_to_camera: Transform::IDENTITY,
        near: 0.05,
    }
}

fn light() -> Light {
    Light {
        towards: [0.0, 0.0, -1.0],
        ambient: 0.25,
        colour: [1.0; 3],
    }
}

fn cuboid(centre: [f64; 3], size: [f64; 3], colour: [f32; 3], id: u32) -> Shape {
    Shape {
        prim: Prim::Box,
        transform: Transform::translate(centre).then(&Transform::scaling(size)),
        material: Material::plain(colour),
        id,
    }
}

/// The camera-space direction of pixel (x, y) with z = 1.
fn ray(x: u32, y: u32) -> (f64, f64) {
    let k = view().intrinsics;
    ((x as f64 - k.cx) / k.fx, (y as f64 - k.cy) / k.fy)
}

#[test]
fn the_nearer_of_two_overlapping_boxes_owns_the_overlap() {
    let near = cuboid([0.0, 0.0, 3.0], [1.0, 1.0, 0.2], [0.5, 0.25, 1.0], 1);
    let far = cuboid([0.5, 0.2, 5.0], [2.0, 1.6, 0.2], [0.2, 0.8, 0.4], 2);
    for order in [vec![near, far], vec![far, near]] {
        let mut f = Frame::new(W, H);
        render(&order, &view(), &light(), &mut f);
        let mut counts = [0usize; 3];
        for y in 0..H {
            for x in 0..W {
                let (dx, dy) = ray(x, y);
                // Front faces: z = 2.9 for the near box, z = 4.9 for the far one.
                let on = |z: f64, cx: f64, cy: f64, hx: f64, hy: f64| {
                    (dx * z - cx).abs() < hx && (dy * z - cy).abs() < hy
                };
                let want = if on(2.9, 0.0, 0.0, 0.5, 0.5) {
                    1
                } else if on(4.9, 0.5, 0.2, 1.0, 0.8) {
                    2
                } else {
                    0
                };
                let i = (y * W + x) as usize;
                assert_eq!(f.ids[i], want, "pixel ({x}, {y})");
                counts[want as usize] += 1;
            }
        }
        // Both boxes and the background are really there, and they overlap.
        assert!(counts.iter().all(|&c| c > 100), "{counts:?}");
        let centre = (24 * W + 32) as usize;
        assert_eq!(f.ids[centre], 1);
        // Facing the light: full Lambert term, so colour = albedo exactly.
        assert_eq!(&f.rgb[3 * centre..3 * centre + 3], &[128, 64, 255]);
        assert_eq!(f.depth[centre], 2.9f32);
    }
}

#[test]
fn depth_is_the_analytic_ray_plane_distance() {
    // A plane through (0, 0, 4) tilted about X: points satisfy z + 0.5 y = 4.
    let tilt = (0.5f64).atan();
    let plane = Shape {
        prim: Prim::Quad,
        transform: Transform::translate([0.0, 0.0, 4.0])
            .then(&Transform::roll_x(-tilt))
            .then(&Transform::scaling([30.0, 30.0, 1.0])),
        material: Material::plain([0.7, 0.7, 0.7]),
        id: 9,
    };
    let mut f = Frame::new(W, H);
    render(&[plane], &view(), &light(), &mut f);
    let mut checked = 0;
    for y in 0..H {
        for x in 0..W {
            let (_, dy) = ray(x, y);
            let z = 4.0 / (1.0 + 0.5 * dy);
            let i = (y * W + x) as usize;
            assert_eq!(f.ids[i], 9, "pixel ({x}, {y})");
            let got = f.depth[i] as f64;
            assert!(
                (got - z).abs() <= 1e-6 * z,
                "pixel ({x}, {y}): depth {got}, ray-plane {z}"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, (W * H) as usize);
    // Nothing behind the camera or beyond the near plane leaks in.
    let behind = cuboid([0.0, 0.0, -2.0], [1.0, 1.0, 1.0], [1.0, 0.0, 0.0], 3);
    render(&[behind], &view(), &light(), &mut f);
    assert!(f.ids.iter().all(|&i| i == 0));
    assert!(f.depth.iter().all(|&d| d == 0.0));
}

/// A coloured light scales each channel of what it lights by its gain:
/// the same white box under white light and under a (1, 0.5, 0.25) light.
#[test]
fn a_light_colour_scales_each_channel() {
    let bx = cuboid([0.0, 0.0, 3.0], [1.0, 1.0, 0.2], [0.8, 0.8, 0.8], 1);
    let centre = 3 * (24 * W + 32) as usize;
    let lit = |colour: [f32; 3]| {
        let mut f = Frame::new(W, H);
        render(&[bx], &view(), &Light { colour, ..light() }, &mut f);
        [f.rgb[centre], f.rgb[centre + 1], f.rgb[centre + 2]]
    };
    let white = lit([1.0; 3]);
    let tinted = lit([1.0, 0.5, 0.25]);
    assert_eq!(tinted[0], white[0]);
    for (c, gain) in [(1, 0.5f32), (2, 0.25)] {
        let want = (white[c] as f32 * gain).round();
        assert!(
            (tinted[c] as f32 - want).abs() <= 1.0,
            "channel {c}: {tinted:?} vs {white:?}"
        );
    }
}
