//! Rigid objects and vehicles built from primitives, each in a local frame
//! with the origin at the bottom centre, +X forward, +Z up.

use super::math::{Transform, V3};
use super::raster::{Material, Prim, Shape};

/// How an object opens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hinge {
    None,
    /// A lid hinged along the back top edge (rotates up).
    Lid,
    /// A door hinged along the left front edge (rotates out about Z).
    Door,
}

/// What the simulator knows about a category of object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spec {
    pub category: &'static str,
    /// Extent along local X, Y, Z (metres).
    pub size: V3,
    pub hinge: Hinge,
    /// Things can be put into it.
    pub container: bool,
    /// It can pour (tilted over a container).
    pub pours: bool,
}

const fn spec(
    category: &'static str,
    size: V3,
    hinge: Hinge,
    container: bool,
    pours: bool,
) -> Spec {
    Spec {
        category,
        size,
        hinge,
        container,
        pours,
    }
}

/// Every object the presets use.
pub const SPECS: &[Spec] = &[
    spec("bottle", [0.07, 0.07, 0.24], Hinge::None, false, true),
    spec("mug", [0.09, 0.09, 0.1], Hinge::None, true, true),
    spec("bowl", [0.16, 0.16, 0.07], Hinge::None, true, false),
    spec("kettle", [0.15, 0.15, 0.2], Hinge::None, false, true),
    spec("bucket", [0.2, 0.2, 0.22], Hinge::None, true, false),
    spec("laptop", [0.24, 0.32, 0.02], Hinge::Lid, false, false),
    spec("toy car", [0.14, 0.07, 0.06], Hinge::None, false, false),
    spec("scissors", [0.16, 0.06, 0.02], Hinge::None, false, false),
    spec("knife", [0.2, 0.03, 0.02], Hinge::None, false, false),
    spec("box", [0.16, 0.2, 0.12], Hinge::Lid, false, false),
    spec("trash can", [0.3, 0.3, 0.55], Hinge::None, true, false),
    spec("chair", [0.45, 0.45, 0.9], Hinge::None, false, false),
    spec("lamp", [0.14, 0.14, 0.35], Hinge::None, false, false),
    spec("stapler", [0.15, 0.05, 0.05], Hinge::Lid, false, false),
    spec("safe", [0.26, 0.26, 0.26], Hinge::Door, false, false),
    spec("drawer", [0.3, 0.3, 0.22], Hinge::None, false, false),
    spec("cup", [0.08, 0.08, 0.11], Hinge::None, true, true),
    spec("bag", [0.3, 0.14, 0.35], Hinge::None, false, false),
    spec("handbag", [0.26, 0.1, 0.2], Hinge::None, false, false),
    spec("suitcase", [0.42, 0.22, 0.6], Hinge::None, false, false),
    spec("sofa", [0.9, 1.9, 0.85], Hinge::None, false, false),
    spec("bench", [0.5, 1.6, 0.85], Hinge::None, false, false),
    spec("table", [0.8, 1.2, 0.75], Hinge::None, false, false),
    spec("tv", [0.15, 0.9, 0.75], Hinge::None, false, false),
    spec(
        "cell phone",
        [0.15, 0.075, 0.012],
        Hinge::None,
        false,
        false,
    ),
    spec("bin", [0.5, 0.5, 0.9], Hinge::None, true, false),
    spec("door", [0.08, 0.95, 2.1], Hinge::None, false, false),
    spec("road barrier", [0.3, 1.6, 0.9], Hinge::None, false, false),
    spec("car", [4.2, 1.8, 1.45], Hinge::None, false, false),
    spec("motorcycle", [2.0, 0.5, 1.0], Hinge::None, false, false),
    spec("truck", [6.5, 2.4, 3.0], Hinge::None, false, false),
    spec("dog", [0.8, 0.25, 0.6], Hinge::None, false, false),
    spec("bird", [0.25, 0.12, 0.15], Hinge::None, false, false),
];

/// The spec of a category (panics on a name not in [`SPECS`]: a programming error).
pub fn spec_of(category: &str) -> &'static Spec {
    SPECS
        .iter()
        .find(|s| s.category == category)
        .unwrap_or_else(|| panic!("no object spec for {category}"))
}

struct Builder<'a> {
    pose: Transform,
    id: u32,
    out: &'a mut Vec<Shape>,
}

impl Builder<'_> {
    /// A primitive at local `centre` with local extents `size`.
    fn part(&mut self, prim: Prim, centre: V3, size: V3, m: Material) {
        self.part_t(
            prim,
            Transform::translate(centre).then(&Transform::scaling(size)),
            m,
        );
    }

    fn part_t(&mut self, prim: Prim, local: Transform, m: Material) {
        self.out.push(Shape {
            prim,
            transform: self.pose.then(&local),
            material: m,
            id: self.id,
        });
    }

    /// A wheel: a cylinder with its axis along local Y.
    fn wheel(&mut self, centre: V3, r: f64, w: f64, m: Material) {
        let t = Transform::translate(centre)
            .then(&Transform::roll_x(std::f64::consts::FRAC_PI_2))
            .then(&Transform::scaling([2.0 * r, 2.0 * r, w]));
        self.part_t(Prim::Cylinder, t, m);
    }
}

/// Appends the shapes of an object of `spec` placed by `pose` (local →
/// world), with its hinge opened by `open` radians.
pub fn shapes(
    spec: &Spec,
    pose: Transform,
    open: f64,
    main: Material,
    accent: Material,
    id: u32,
    out: &mut Vec<Shape>,
) {
    let [sx, sy, sz] = spec.size;
    let mut b = Builder { pose, id, out };
    let dark = Material::plain([0.12, 0.12, 0.13]);
    match spec.category {
        "bottle" => {
            b.part(
                Prim::Cylinder,
                [0.0, 0.0, sz * 0.36],
                [sx, sy, sz * 0.72],
                main,
            );
            b.part(
                Prim::Cylinder,
                [0.0, 0.0, sz * 0.86],
                [sx * 0.4, sy * 0.4, sz * 0.28],
                accent,
            );
        }
        "mug" | "cup" => {
            b.part(Prim::Cylinder, [0.0, 0.0, sz / 2.0], [sx, sy, sz], main);
            if spec.category == "mug" {
                b.part(
                    Prim::Box,
                    [0.0, sy * 0.6, sz * 0.5],
                    [0.015, sy * 0.3, sz * 0.6],
                    accent,
                );
            }
        }
        "bowl" => {
            b.part(
                Prim::Cylinder,
                [0.0, 0.0, sz * 0.6],
                [sx, sy, sz * 0.8],
                main,
            );
            b.part(
                Prim::Cylinder,
                [0.0, 0.0, sz * 0.1],
                [sx * 0.6, sy * 0.6, sz * 0.2],
                accent,
            );
        }
        "kettle" => {
            b.part(
                Prim::Cylinder,
                [0.0, 0.0, sz * 0.4],
                [sx, sy, sz * 0.8],
                main,
            );
            b.part(
                Prim::Sphere,
                [0.0, 0.0, sz * 0.8],
                [sx * 0.8, sy * 0.8, sz * 0.3],
                main,
            );
            b.part_t(
                Prim::Cylinder,
                Transform::segment(
                    [sx * 0.4, 0.0, sz * 0.4],
                    [sx * 0.75, 0.0, sz * 0.75],
                    0.025,
                ),
                accent,
            );
            b.part(
                Prim::Box,
                [-sx * 0.55, 0.0, sz * 0.6],
                [0.02, 0.03, sz * 0.5],
                accent,
            );
        }
        "bucket" | "trash can" | "bin" => {
            b.part(Prim::Cylinder, [0.0, 0.0, sz / 2.0], [sx, sy, sz], main);
            b.part(
                Prim::Cylinder,
                [0.0, 0.0, sz * 0.97],
                [sx * 1.04, sy * 1.04, sz * 0.06],
                accent,
            );
        }
        "laptop" => {
            b.part(Prim::Box, [0.0, 0.0, 0.008], [sx, sy, 0.016], main);
            // The lid hinges on the back edge (local −X) and opens up.
            let hinge =
                Transform::translate([-sx / 2.0, 0.0, 0.016]).then(&Transform::pitch_y(-open));
            b.part_t(
                Prim::Box,
                hinge
                    .then(&Transform::translate([sx / 2.0, 0.0, 0.005]))
                    .then(&Transform::scaling([sx, sy, 0.01])),
                accent,
            );
        }
        "toy car" => {
            b.part(Prim::Box, [0.0, 0.0, sz * 0.45], [sx, sy, sz * 0.45], main);
            b.part(
                Prim::Box,
                [-sx * 0.1, 0.0, sz * 0.8],
                [sx * 0.5, sy * 0.85, sz * 0.35],
                accent,
            );
            for (x, y) in [(0.32, 0.5), (0.32, -0.5), (-0.32, 0.5), (-0.32, -0.5)] {
                b.wheel([x * sx, y * sy, sz * 0.22], sz * 0.22, 0.012, dark);
            }
        }
        "scissors" => {
            b.part_t(
                Prim::Box,
                Transform::yaw(0.15, [sx * 0.15, 0.0, sz / 2.0]).then(&Transform::scaling([
                    sx * 0.7,
                    0.012,
                    sz * 0.5,
                ])),
                main,
            );
            b.part_t(
                Prim::Box,
                Transform::yaw(-0.15, [sx * 0.15, 0.0, sz / 2.0]).then(&Transform::scaling([
                    sx * 0.7,
                    0.012,
                    sz * 0.5,
                ])),
                main,
            );
            b.part(
                Prim::Cylinder,
                [-sx * 0.35, sy * 0.25, sz / 2.0],
                [sy * 0.45, sy * 0.45, sz],
                accent,
            );
            b.part(
                Prim::Cylinder,
                [-sx * 0.35, -sy * 0.25, sz / 2.0],
                [sy * 0.45, sy * 0.45, sz],
                accent,
            );
        }
        "knife" => {
            b.part(
                Prim::Box,
                [sx * 0.2, 0.0, sz * 0.3],
                [sx * 0.6, sy, sz * 0.4],
                main,
            );
            b.part(
                Prim::Box,
                [-sx * 0.3, 0.0, sz / 2.0],
                [sx * 0.4, sy * 1.1, sz],
                accent,
            );
        }
        "box" => {
            b.part(Prim::Box, [0.0, 0.0, sz * 0.45], [sx, sy, sz * 0.9], main);
            let hinge =
                Transform::translate([-sx / 2.0, 0.0, sz * 0.9]).then(&Transform::pitch_y(-open));
            b.part_t(
                Prim::Box,
                hinge
                    .then(&Transform::translate([sx / 2.0, 0.0, sz * 0.05]))
                    .then(&Transform::scaling([sx * 1.02, sy * 1.02, sz * 0.1])),
                accent,
            );
        }
        "stapler" => {
            b.part(Prim::Box, [0.0, 0.0, sz * 0.2], [sx, sy, sz * 0.4], accent);
            let hinge =
                Transform::translate([-sx / 2.0, 0.0, sz * 0.4]).then(&Transform::pitch_y(-open));
            b.part_t(
                Prim::Box,
                hinge
                    .then(&Transform::translate([sx * 0.48, 0.0, sz * 0.3]))
                    .then(&Transform::scaling([sx * 0.96, sy * 0.9, sz * 0.6])),
                main,
            );
        }
        "safe" => {
            b.part(Prim::Box, [0.0, 0.0, sz / 2.0], [sx, sy, sz], main);
            // The door on the front face (+X), hinged at its +Y edge.
            let hinge = Transform::yaw(open, [sx / 2.0, sy / 2.0, 0.0]);
            b.part_t(
                Prim::Box,
                hinge
                    .then(&Transform::translate([0.01, -sy / 2.0, sz / 2.0]))
                    .then(&Transform::scaling([0.02, sy * 0.9, sz * 0.9])),
                accent,
            );
        }
        "drawer" => {
            b.part(Prim::Box, [0.0, 0.0, sz / 2.0], [sx, sy, sz], main);
            b.part(
                Prim::Box,
                [sx / 2.0 + 0.01, 0.0, sz * 0.5],
                [0.02, sy * 0.8, sz * 0.35],
                accent,
            );
            b.part(
                Prim::Box,
                [sx / 2.0 + 0.03, 0.0, sz * 0.5],
                [0.02, sy * 0.3, 0.02],
                dark,
            );
        }
        "chair" => {
            b.part(Prim::Box, [0.0, 0.0, 0.45], [sx, sy, 0.05], main);
            b.part(
                Prim::Box,
                [-sx / 2.0 + 0.025, 0.0, 0.68],
                [0.05, sy, 0.45],
                main,
            );
            for (x, y) in [(0.45, 0.45), (0.45, -0.45), (-0.45, 0.45), (-0.45, -0.45)] {
                b.part(
                    Prim::Box,
                    [x * sx, y * sy, 0.21],
                    [0.04, 0.04, 0.42],
                    accent,
                );
            }
        }
        "lamp" => {
            b.part(
                Prim::Cylinder,
                [0.0, 0.0, 0.01],
                [sx * 0.8, sy * 0.8, 0.02],
                accent,
            );
            b.part(
                Prim::Cylinder,
                [0.0, 0.0, sz * 0.4],
                [0.015, 0.015, sz * 0.8],
                accent,
            );
            b.part(
                Prim::Cylinder,
                [0.0, 0.0, sz * 0.85],
                [sx, sy, sz * 0.3],
                main,
            );
        }
        "bag" | "handbag" | "suitcase" => {
            b.part(Prim::Box, [0.0, 0.0, sz * 0.45], [sx, sy, sz * 0.9], main);
            b.part_t(
                Prim::Cylinder,
                Transform::segment(
                    [-sx * 0.25, 0.0, sz * 0.9],
                    [sx * 0.25, 0.0, sz * 0.9],
                    0.03,
                ),
                accent,
            );
        }
        "sofa" => {
            b.part(Prim::Box, [0.0, 0.0, 0.22], [sx, sy, 0.44], main);
            b.part(Prim::Box, [-sx * 0.4, 0.0, 0.55], [sx * 0.2, sy, 0.6], main);
            b.part(
                Prim::Box,
                [0.0, sy * 0.46, 0.5],
                [sx, sy * 0.08, 0.25],
                accent,
            );
            b.part(
                Prim::Box,
                [0.0, -sy * 0.46, 0.5],
                [sx, sy * 0.08, 0.25],
                accent,
            );
        }
        "bench" => {
            b.part(Prim::Box, [0.0, 0.0, 0.45], [sx, sy, 0.05], main);
            b.part(Prim::Box, [-sx * 0.45, 0.0, 0.68], [0.04, sy, 0.35], main);
            for y in [0.45, -0.45] {
                b.part(
                    Prim::Box,
                    [0.0, y * sy, 0.21],
                    [sx * 0.8, 0.05, 0.42],
                    accent,
                );
            }
        }
        "table" => {
            b.part(Prim::Box, [0.0, 0.0, sz - 0.02], [sx, sy, 0.04], main);
            for (x, y) in [(0.45, 0.45), (0.45, -0.45), (-0.45, 0.45), (-0.45, -0.45)] {
                b.part(
                    Prim::Box,
                    [x * sx, y * sy, (sz - 0.04) / 2.0],
                    [0.05, 0.05, sz - 0.04],
                    accent,
                );
            }
        }
        "tv" => {
            b.part(Prim::Box, [0.0, 0.0, sz * 0.6], [0.05, sy, sz * 0.75], dark);
            b.part(
                Prim::Box,
                [0.03, 0.0, sz * 0.6],
                [0.01, sy * 0.94, sz * 0.68],
                main,
            );
            b.part(
                Prim::Box,
                [0.0, 0.0, sz * 0.1],
                [sx, sy * 0.3, sz * 0.2],
                accent,
            );
        }
        "cell phone" => {
            b.part(Prim::Box, [0.0, 0.0, sz / 2.0], [sx, sy, sz], dark);
            b.part(
                Prim::Box,
                [0.0, 0.0, sz],
                [sx * 0.9, sy * 0.85, 0.002],
                main,
            );
        }
        "door" => {
            b.part(Prim::Box, [0.0, 0.0, sz / 2.0], [sx, sy, sz], main);
            b.part(
                Prim::Sphere,
                [sx * 0.7, -sy * 0.4, sz * 0.48],
                [0.06, 0.06, 0.06],
                accent,
            );
        }
        "road barrier" => {
            b.part(Prim::Box, [0.0, 0.0, sz * 0.75], [0.05, sy, sz * 0.3], main);
            for y in [0.4, -0.4] {
                b.part(
                    Prim::Box,
                    [0.0, y * sy, sz * 0.35],
                    [sx, 0.06, sz * 0.7],
                    accent,
                );
            }
        }
        "car" => {
            // An open-top car: body, bonnet, windscreen, seat backs; the
            // driver stays visible.
            b.part(Prim::Box, [0.0, 0.0, 0.55], [sx, sy, 0.5], main);
            b.part(
                Prim::Box,
                [sx * 0.08, 0.0, 0.95],
                [0.06, sy * 0.9, 0.35],
                accent,
            );
            b.part(
                Prim::Box,
                [-sx * 0.2, 0.0, 0.95],
                [0.12, sy * 0.8, 0.35],
                main,
            );
            for (x, y) in [(0.32, 0.5), (0.32, -0.5), (-0.32, 0.5), (-0.32, -0.5)] {
                b.wheel([x * sx, y * sy, 0.33], 0.33, 0.22, dark);
            }
        }
        "truck" => {
            b.part(
                Prim::Box,
                [sx * 0.38, 0.0, 1.35],
                [sx * 0.24, sy, 1.9],
                accent,
            );
            b.part(
                Prim::Box,
                [-sx * 0.12, 0.0, 1.75],
                [sx * 0.74, sy, 2.4],
                main,
            );
            for (x, y) in [(0.38, 0.5), (0.38, -0.5), (-0.3, 0.5), (-0.3, -0.5)] {
                b.wheel([x * sx, y * sy, 0.48], 0.48, 0.3, dark);
            }
        }
        "motorcycle" => {
            b.wheel([sx * 0.35, 0.0, 0.32], 0.32, 0.1, dark);
            b.wheel([-sx * 0.35, 0.0, 0.32], 0.32, 0.1, dark);
            b.part(Prim::Box, [0.0, 0.0, 0.6], [sx * 0.55, 0.25, 0.3], main);
            b.part(
                Prim::Box,
                [-sx * 0.1, 0.0, 0.8],
                [sx * 0.35, 0.3, 0.08],
                accent,
            );
            b.part_t(
                Prim::Cylinder,
                Transform::segment([sx * 0.3, -0.35, 1.0], [sx * 0.3, 0.35, 1.0], 0.03),
                dark,
            );
        }
        "dog" => {
            b.part_t(
                Prim::Cylinder,
                Transform::segment([-sx * 0.3, 0.0, sz * 0.62], [sx * 0.25, 0.0, sz * 0.62], sy),
                main,
            );
            b.part(
                Prim::Sphere,
                [sx * 0.4, 0.0, sz * 0.85],
                [0.2, 0.17, 0.17],
                main,
            );
            b.part(
                Prim::Sphere,
                [sx * 0.52, 0.0, sz * 0.8],
                [0.1, 0.08, 0.07],
                accent,
            );
            for (x, y) in [(0.25, 0.3), (0.25, -0.3), (-0.3, 0.3), (-0.3, -0.3)] {
                b.part(
                    Prim::Cylinder,
                    [x * sx, y * sy, sz * 0.28],
                    [0.06, 0.06, sz * 0.56],
                    main,
                );
            }
            b.part_t(
                Prim::Cylinder,
                Transform::segment(
                    [-sx * 0.35, 0.0, sz * 0.65],
                    [-sx * 0.55, 0.0, sz * 0.85],
                    0.04,
                ),
                accent,
            );
        }
        "bird" => {
            b.part(
                Prim::Sphere,
                [0.0, 0.0, sz * 0.5],
                [sx * 0.7, sy, sz * 0.8],
                main,
            );
            b.part(
                Prim::Sphere,
                [sx * 0.35, 0.0, sz * 0.85],
                [0.07, 0.07, 0.07],
                main,
            );
            b.part(
                Prim::Box,
                [-sx * 0.05, 0.0, sz * 0.65],
                [
                    sx * 0.5,
                    sy * 2.5 * (0.6 + 0.4 * open.clamp(0.0, 1.0)),
                    0.01,
                ],
                accent,
            );
        }
        other => panic!("no mesh for {other}"),
    }
}
