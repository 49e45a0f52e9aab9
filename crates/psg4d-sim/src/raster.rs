//! A software rasteriser: triangle meshes of primitives, a perspective
//! pinhole camera, a z-buffer, flat Lambertian shading with an ambient term
//! and procedural textures. One pass gives RGB, metric depth (camera Z) and
//! the entity id of the visible surface at every pixel.
//!
//! Pixel `(x, y)` samples the ray through image point `(x, y)` exactly, the
//! convention of [`psg4d_geometry::Intrinsics::back_project`], so a rendered
//! depth back-projects onto the surface it came from.

use super::math::{cross, dot, hash01, normalize, sub, Transform, V3};
use psg4d_geometry::Intrinsics;
use std::sync::OnceLock;

/// A unit primitive, scaled and placed by a [`Shape`]'s transform.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prim {
    /// `[-0.5, 0.5]³`.
    Box,
    /// Radius 0.5, axis Z from −0.5 to 0.5.
    Cylinder,
    /// Radius 0.5.
    Sphere,
    /// `[-0.5, 0.5]²` at z = 0, two-sided.
    Quad,
}

/// Surface pattern, evaluated in the primitive's local coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Texture {
    Plain,
    /// Bands across local `axis` with the given period (local units).
    Stripes {
        colour: [f32; 3],
        period: f32,
        axis: u8,
    },
    /// A 3D checkerboard of cell size `size` (local units).
    Checker {
        colour: [f32; 3],
        size: f32,
    },
    /// Value noise of amplitude `amp` on a lattice of `size`.
    Noise {
        amp: f32,
        size: f32,
        seed: u32,
    },
}

/// Colour and pattern of a surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    pub colour: [f32; 3],
    pub texture: Texture,
}

impl Material {
    pub fn plain(colour: [f32; 3]) -> Self {
        Material {
            colour,
            texture: Texture::Plain,
        }
    }

    fn albedo(&self, p: [f32; 3]) -> [f32; 3] {
        match self.texture {
            Texture::Plain => self.colour,
            Texture::Stripes {
                colour,
                period,
                axis,
            } => {
                let v = p[axis as usize % 3] / period;
                if (v - v.floor()) < 0.5 {
                    self.colour
                } else {
                    colour
                }
            }
            Texture::Checker { colour, size } => {
                let c = (p[0] / size).floor() + (p[1] / size).floor() + (p[2] / size).floor();
                if (c as i64).rem_euclid(2) == 0 {
                    self.colour
                } else {
                    colour
                }
            }
            Texture::Noise { amp, size, seed } => {
                let cell = |i: usize| (p[i] / size).floor() as i64 as u64;
                let n = hash01(cell(0) ^ ((seed as u64) << 32), cell(1), cell(2)) as f32;
                let k = 1.0 + amp * (2.0 * n - 1.0);
                [self.colour[0] * k, self.colour[1] * k, self.colour[2] * k]
            }
        }
    }
}

/// One placed primitive belonging to an entity (`id`, 0 for void).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shape {
    pub prim: Prim,
    pub transform: Transform,
    pub material: Material,
    pub id: u32,
}

struct Mesh {
    verts: Vec<V3>,
    tris: Vec<[u32; 3]>,
    closed: bool,
}

fn orient_outward(verts: &[V3], tris: &mut [[u32; 3]]) {
    for t in tris.iter_mut() {
        let (a, b, c) = (
            verts[t[0] as usize],
            verts[t[1] as usize],
            verts[t[2] as usize],
        );
        let n = cross(sub(b, a), sub(c, a));
        let centre = [
            (a[0] + b[0] + c[0]) / 3.0,
            (a[1] + b[1] + c[1]) / 3.0,
            (a[2] + b[2] + c[2]) / 3.0,
        ];
        if dot(n, centre) < 0.0 {
            t.swap(1, 2);
        }
    }
}

fn build(prim: Prim) -> Mesh {
    use super::math::{cos, sin};
    let tau = std::f64::consts::TAU;
    let mut verts = Vec::new();
    let mut tris = Vec::new();
    match prim {
        Prim::Box => {
            for i in 0..8 {
                verts.push([
                    if i & 1 == 0 { -0.5 } else { 0.5 },
                    if i & 2 == 0 { -0.5 } else { 0.5 },
                    if i & 4 == 0 { -0.5 } else { 0.5 },
                ]);
            }
            let faces = [
                [0, 1, 3, 2],
                [4, 5, 7, 6],
                [0, 1, 5, 4],
                [2, 3, 7, 6],
                [0, 2, 6, 4],
                [1, 3, 7, 5],
            ];
            for f in faces {
                tris.push([f[0], f[1], f[2]]);
                tris.push([f[0], f[2], f[3]]);
            }
        }
        Prim::Cylinder => {
            let n = 12;
            for i in 0..n {
                let a = tau * i as f64 / n as f64;
                verts.push([0.5 * cos(a), 0.5 * sin(a), -0.5]);
                verts.push([0.5 * cos(a), 0.5 * sin(a), 0.5]);
            }
            let (bot, top) = (verts.len() as u32, verts.len() as u32 + 1);
            verts.push([0.0, 0.0, -0.5]);
            verts.push([0.0, 0.0, 0.5]);
            for i in 0..n {
                let j = (i + 1) % n;
                let (a0, a1, b0, b1) = (2 * i, 2 * i + 1, 2 * j, 2 * j + 1);
                tris.push([a0, b0, b1]);
                tris.push([a0, b1, a1]);
                tris.push([bot, a0, b0]);
                tris.push([top, a1, b1]);
            }
        }
        Prim::Sphere => {
            let (seg, rings) = (12u32, 7u32);
            verts.push([0.0, 0.0, -0.5]);
            for r in 1..rings {
                let phi = std::f64::consts::PI * r as f64 / rings as f64;
                for s in 0..seg {
                    let th = tau * s as f64 / seg as f64;
                    verts.push([
                        0.5 * sin(phi) * cos(th),
                        0.5 * sin(phi) * sin(th),
                        -0.5 * cos(phi),
                    ]);
                }
            }
            let last = verts.len() as u32;
            verts.push([0.0, 0.0, 0.5]);
            let at = |r: u32, s: u32| 1 + (r - 1) * seg + s % seg;
            for s in 0..seg {
                tris.push([0, at(1, s), at(1, s + 1)]);
                tris.push([last, at(rings - 1, s), at(rings - 1, s + 1)]);
            }
            for r in 1..rings - 1 {
                for s in 0..seg {
                    tris.push([at(r, s), at(r, s + 1), at(r + 1, s + 1)]);
                    tris.push([at(r, s), at(r + 1, s + 1), at(r + 1, s)]);
                }
            }
        }
        Prim::Quad => {
            verts = vec![
                [-0.5, -0.5, 0.0],
                [0.5, -0.5, 0.0],
                [0.5, 0.5, 0.0],
                [-0.5, 0.5, 0.0],
            ];
            tris = vec![[0, 1, 2], [0, 2, 3]];
        }
    }
    let closed = prim != Prim::Quad;
    if closed {
        orient_outward(&verts, &mut tris);
    }
    Mesh {
        verts,
        tris,
        closed,
    }
}

fn mesh(prim: Prim) -> &'static Mesh {
    static MESHES: OnceLock<[Mesh; 4]> = OnceLock::new();
    let m = MESHES.get_or_init(|| {
        [
            build(Prim::Box),
            build(Prim::Cylinder),
            build(Prim::Sphere),
            build(Prim::Quad),
        ]
    });
    &m[prim as usize]
}

/// A camera: intrinsics and the world-to-camera transform (+X right, +Y
/// down, +Z forward).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    pub intrinsics: Intrinsics,
    pub world_to_camera: Transform,
    pub near: f64,
}

/// Lighting: a directional light (unit vector towards the light, world) and
/// an ambient fraction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    pub towards: V3,
    pub ambient: f32,
    /// The light's colour, a gain per channel (white: 1, 1, 1).
    pub colour: [f32; 3],
}

/// One rendered frame. `depth` is camera Z in metres (0 where nothing was
/// drawn), `ids` the entity id (0 = void).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
    pub depth: Vec<f32>,
    pub ids: Vec<u32>,
    /// Background colour (sky or black) for pixels nothing covers.
    pub background: [u8; 3],
    zbuf: Vec<f32>,
    shape: Vec<u32>,
    shade: Vec<f32>,
    local: Vec<[f32; 3]>,
}

impl Frame {
    pub fn new(width: u32, height: u32) -> Self {
        let n = (width * height) as usize;
        Frame {
            width,
            height,
            rgb: vec![0; 3 * n],
            depth: vec![0.0; n],
            ids: vec![0; n],
            background: [0, 0, 0],
            zbuf: vec![f32::INFINITY; n],
            shape: vec![u32::MAX; n],
            shade: vec![0.0; n],
            local: vec![[0.0; 3]; n],
        }
    }
}

#[derive(Clone, Copy)]
struct Vtx {
    cam: V3,
    local: V3,
}

fn clip_near(poly: &[Vtx], near: f64, out: &mut Vec<Vtx>) {
    out.clear();
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        let (ina, inb) = (a.cam[2] >= near, b.cam[2] >= near);
        if ina {
            out.push(a);
        }
        if ina != inb {
            let t = (near - a.cam[2]) / (b.cam[2] - a.cam[2]);
            let l = |x: V3, y: V3| super::math::lerp(x, y, t);
            out.push(Vtx {
                cam: l(a.cam, b.cam),
                local: l(a.local, b.local),
            });
        }
    }
}

/// Renders shapes into `frame` (cleared first).
pub fn render(shapes: &[Shape], view: &View, light: &Light, frame: &mut Frame) {
    let (w, h) = (frame.width as i64, frame.height as i64);
    frame.zbuf.iter_mut().for_each(|z| *z = f32::INFINITY);
    frame.shape.iter_mut().for_each(|s| *s = u32::MAX);
    let k = view.intrinsics;
    let light_dir = normalize(light.towards);
    let mut clipped = Vec::with_capacity(8);
    let mut cam_verts: Vec<Vtx> = Vec::new();
    for (si, shape) in shapes.iter().enumerate() {
        let m = mesh(shape.prim);
        let to_cam = view.world_to_camera.then(&shape.transform);
        cam_verts.clear();
        cam_verts.extend(m.verts.iter().map(|&v| Vtx {
            cam: to_cam.apply(v),
            local: v,
        }));
        // Culling needs a non-mirroring transform.
        let r = &shape.transform.r;
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
            - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        let cull = m.closed && det > 0.0;
        for t in &m.tris {
            let tri = [
                cam_verts[t[0] as usize],
                cam_verts[t[1] as usize],
                cam_verts[t[2] as usize],
            ];
            if tri.iter().all(|v| v.cam[2] < view.near) {
                continue;
            }
            let n_cam = cross(sub(tri[1].cam, tri[0].cam), sub(tri[2].cam, tri[0].cam));
            if cull && dot(n_cam, tri[0].cam) >= 0.0 {
                continue;
            }
            // Flat Lambert: the world normal of the face, facing the viewer.
            let wn = {
                let lw = shape.transform;
                let (a, b, c) = (
                    lw.apply(m.verts[t[0] as usize]),
                    lw.apply(m.verts[t[1] as usize]),
                    lw.apply(m.verts[t[2] as usize]),
                );
                let mut n = normalize(cross(sub(b, a), sub(c, a)));
                if dot(n_cam, tri[0].cam) > 0.0 {
                    n = [-n[0], -n[1], -n[2]];
                }
                n
            };
            let diffuse = dot(wn, light_dir).max(0.0) as f32;
            let shade = light.ambient + (1.0 - light.ambient) * diffuse;
            clip_near(&tri, view.near, &mut clipped);
            for i in 1..clipped.len().saturating_sub(1) {
                raster_tri(
                    [clipped[0], clipped[i], clipped[i + 1]],
                    &k,
                    w,
                    h,
                    si as u32,
                    shade,
                    frame,
                );
            }
        }
    }
    // Shading pass: each visible pixel once.
    let bg = frame.background;
    for i in 0..(w * h) as usize {
        let s = frame.shape[i];
        if s == u32::MAX {
            frame.rgb[3 * i..3 * i + 3].copy_from_slice(&bg);
            frame.depth[i] = 0.0;
            frame.ids[i] = 0;
            continue;
        }
        let shape = &shapes[s as usize];
        let a = shape.material.albedo(frame.local[i]);
        let sh = frame.shade[i];
        for ((out, ch), tint) in frame.rgb[3 * i..3 * i + 3]
            .iter_mut()
            .zip(a)
            .zip(light.colour)
        {
            *out = (ch * sh * tint * 255.0).round().clamp(0.0, 255.0) as u8;
        }
        frame.depth[i] = frame.zbuf[i];
        frame.ids[i] = shape.id;
    }
}

#[allow(clippy::too_many_arguments)]
fn raster_tri(t: [Vtx; 3], k: &Intrinsics, w: i64, h: i64, si: u32, shade: f32, frame: &mut Frame) {
    let p: Vec<[f64; 2]> = t.iter().map(|v| k.project(v.cam)).collect();
    let area =
        (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]);
    if area.abs() < 1e-12 || !area.is_finite() {
        return;
    }
    let xmin = p
        .iter()
        .map(|q| q[0])
        .fold(f64::INFINITY, f64::min)
        .ceil()
        .max(0.0) as i64;
    let xmax = (p
        .iter()
        .map(|q| q[0])
        .fold(f64::NEG_INFINITY, f64::max)
        .floor() as i64)
        .min(w - 1);
    let ymin = p
        .iter()
        .map(|q| q[1])
        .fold(f64::INFINITY, f64::min)
        .ceil()
        .max(0.0) as i64;
    let ymax = (p
        .iter()
        .map(|q| q[1])
        .fold(f64::NEG_INFINITY, f64::max)
        .floor() as i64)
        .min(h - 1);
    if xmin > xmax || ymin > ymax {
        return;
    }
    let inv_area = 1.0 / area;
    let iz = [1.0 / t[0].cam[2], 1.0 / t[1].cam[2], 1.0 / t[2].cam[2]];
    // Edge functions e_i(x, y) = A_i x + B_i y + C_i, weights of vertex i.
    let edge = |a: [f64; 2], b: [f64; 2]| {
        let (ea, eb) = (a[1] - b[1], b[0] - a[0]);
        (
            ea * inv_area,
            eb * inv_area,
            (a[0] * b[1] - a[1] * b[0]) * inv_area,
        )
    };
    let e = [edge(p[1], p[2]), edge(p[2], p[0]), edge(p[0], p[1])];
    for y in ymin..=ymax {
        let yf = y as f64;
        let row = (y * w) as usize;
        for x in xmin..=xmax {
            let xf = x as f64;
            let b0 = e[0].0 * xf + e[0].1 * yf + e[0].2;
            let b1 = e[1].0 * xf + e[1].1 * yf + e[1].2;
            let b2 = 1.0 - b0 - b1;
            if b0 < 0.0 || b1 < 0.0 || b2 < 0.0 {
                continue;
            }
            let inv_z = b0 * iz[0] + b1 * iz[1] + b2 * iz[2];
            let z = 1.0 / inv_z;
            let i = row + x as usize;
            let zf = z as f32;
            if zf < frame.zbuf[i] {
                frame.zbuf[i] = zf;
                frame.shape[i] = si;
                frame.shade[i] = shade;
                let (c0, c1, c2) = (b0 * iz[0] * z, b1 * iz[1] * z, b2 * iz[2] * z);
                let l = |j: usize| {
                    (c0 * t[0].local[j] + c1 * t[1].local[j] + c2 * t[2].local[j]) as f32
                };
                frame.local[i] = [l(0), l(1), l(2)];
            }
        }
    }
}
