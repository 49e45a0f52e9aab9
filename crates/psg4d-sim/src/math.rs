//! Small vector maths for the simulator (its random generator is
//! [`psg4d_core::Rng`]).
//!
//! Transcendental functions come from `libm` (a pure-Rust port of musl's),
//! never from the platform's C library, so the same seed renders the same
//! bytes on every machine.

use psg4d_core::Rng;

pub type V3 = [f64; 3];

pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
pub fn normalize(a: V3) -> V3 {
    let n = norm(a);
    if n == 0.0 {
        a
    } else {
        scale(a, 1.0 / n)
    }
}
pub fn lerp(a: V3, b: V3, t: f64) -> V3 {
    add(a, scale(sub(b, a), t))
}
pub fn sin(x: f64) -> f64 {
    libm::sin(x)
}
pub fn cos(x: f64) -> f64 {
    libm::cos(x)
}
pub fn atan2(y: f64, x: f64) -> f64 {
    libm::atan2(y, x)
}
/// Smooth 0→1 ramp of `t` over `[0, 1]`.
pub fn smooth(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// A rotation (row-major 3×3) and a translation: `x ↦ R·x + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    pub r: [[f64; 3]; 3],
    pub t: V3,
}

impl Transform {
    pub const IDENTITY: Transform = Transform {
        r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        t: [0.0; 3],
    };

    pub fn translate(t: V3) -> Self {
        Transform {
            t,
            ..Self::IDENTITY
        }
    }

    /// Rotation about +Z (yaw) by `a` radians, then translation.
    pub fn yaw(a: f64, t: V3) -> Self {
        let (s, c) = (sin(a), cos(a));
        Transform {
            r: [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
            t,
        }
    }

    /// Rotation about +X by `a` radians.
    pub fn roll_x(a: f64) -> Self {
        let (s, c) = (sin(a), cos(a));
        Transform {
            r: [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
            t: [0.0; 3],
        }
    }

    /// Rotation about +Y by `a` radians.
    pub fn pitch_y(a: f64) -> Self {
        let (s, c) = (sin(a), cos(a));
        Transform {
            r: [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
            t: [0.0; 3],
        }
    }

    /// Rotation by `angle` about the unit `axis` through the origin (Rodrigues).
    pub fn axis_angle(axis: V3, angle: f64) -> Self {
        let [x, y, z] = normalize(axis);
        let (s, c) = (sin(angle), cos(angle));
        let k = 1.0 - c;
        Transform {
            r: [
                [c + x * x * k, x * y * k - z * s, x * z * k + y * s],
                [y * x * k + z * s, c + y * y * k, y * z * k - x * s],
                [z * x * k - y * s, z * y * k + x * s, c + z * z * k],
            ],
            t: [0.0; 3],
        }
    }

    /// Non-uniform scale (as a linear map in `r`).
    pub fn scaling(s: V3) -> Self {
        Transform {
            r: [[s[0], 0.0, 0.0], [0.0, s[1], 0.0], [0.0, 0.0, s[2]]],
            t: [0.0; 3],
        }
    }

    /// Maps the unit segment along local Z (from z=-0.5 to 0.5) onto `a→b`,
    /// with `w` the width in the two other axes.
    pub fn segment(a: V3, b: V3, w: f64) -> Self {
        let d = sub(b, a);
        let len = norm(d).max(1e-9);
        let z = scale(d, 1.0 / len);
        let helper = if z[2].abs() < 0.9 {
            [0.0, 0.0, 1.0]
        } else {
            [1.0, 0.0, 0.0]
        };
        let x = normalize(cross(helper, z));
        let y = cross(z, x);
        Transform {
            r: [
                [x[0] * w, y[0] * w, z[0] * len],
                [x[1] * w, y[1] * w, z[1] * len],
                [x[2] * w, y[2] * w, z[2] * len],
            ],
            t: lerp(a, b, 0.5),
        }
    }

    pub fn apply(&self, p: V3) -> V3 {
        let r = &self.r;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + self.t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + self.t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + self.t[2],
        ]
    }

    /// `self ∘ other`: apply `other` first.
    pub fn then(&self, other: &Transform) -> Transform {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, c) in row.iter_mut().enumerate() {
                *c = (0..3).map(|k| self.r[i][k] * other.r[k][j]).sum();
            }
        }
        Transform {
            r,
            t: self.apply(other.t),
        }
    }
}

/// A hash of integers to `[0, 1)`, for textures and per-pixel noise.
pub fn hash01(a: u64, b: u64, c: u64) -> f64 {
    let mut r = Rng::new(
        a.wrapping_mul(0x9E37_79B9)
            .wrapping_add(b.wrapping_mul(0x85EB_CA6B))
            ^ c.wrapping_mul(0xC2B2_AE35),
    );
    r.f()
}
