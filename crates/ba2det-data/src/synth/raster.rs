//! The triangle rasteriser: near-plane clipping, perspective-correct texturing, a z-buffer and an object-id buffer.
//!
//! Pixel centres sit on integer coordinates (the [`ba2det_geom::camera`] convention). A pixel belongs to a
//! triangle when its centre passes all three edge tests (`≥ 0`); the edge functions of two triangles that share
//! an edge are exact negatives of each other, so shared edges leave no cracks. Depth is stored as `1/z` (larger is
//! nearer); the first triangle drawn wins ties, and triangles are always drawn in the same order, so the output
//! is deterministic. The image is split into horizontal bands rendered in parallel; every band sees the same
//! triangle order.

use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;

use ba2det_geom::PinholeCamera;

use super::mesh::{Shading, Tri};
use super::texture::TextureSet;

/// Nearest depth drawn (metres in front of the camera).
pub(crate) const NEAR: f64 = 0.1;
/// Rows per parallel band.
const BAND_ROWS: usize = 16;
/// Mip bias: negative values sharpen (the isotropic mip choice over-blurs surfaces seen at grazing angles).
const LOD_BIAS: f32 = 0.3;
/// Largest spread of the mip level over a triangle for which one level is used for all its pixels.
const CONSTANT_LOD_SPREAD: f32 = 0.2;
/// Id of pixels that show no object.
pub(crate) const NO_OBJECT: u32 = 0;

/// Sun and ambient light, in the road frame.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Light {
    /// Unit vector towards the sun (y down, so its y is negative).
    pub to_sun: Vector3<f64>,
    /// Ambient level.
    pub ambient: f64,
    /// Sun level.
    pub diffuse: f64,
}

impl Light {
    fn shade(&self, normal: &Vector3<f64>) -> f64 {
        self.ambient + self.diffuse * normal.dot(&self.to_sun).max(0.0)
    }
}

/// A plane over the image, `f(x, y) = a·x + b·y + c`.
#[derive(Debug, Clone, Copy)]
struct Plane {
    a: f64,
    b: f64,
    c: f64,
}

impl Plane {
    #[inline]
    fn at(&self, x: f64, y: f64) -> f64 {
        self.a * x + self.b * y + self.c
    }
}

/// A projected triangle ready to rasterise.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ScreenTri {
    edges: [Plane; 3],
    inv_z: Plane,
    u_over_z: Plane,
    v_over_z: Plane,
    x_min: i32,
    x_max: i32,
    y_min: i32,
    y_max: i32,
    /// The mip level for the whole triangle when it varies by less than [`CONSTANT_LOD_SPREAD`] across it.
    constant_lod: Option<f32>,
    /// Texture id.
    tex: u16,
    /// Tint × lighting.
    color: [f32; 3],
    shading: Shading,
    /// Object id written to the id buffer ([`NO_OBJECT`] for the static scene).
    pub object: u32,
}

/// Per-row parts of the edge functions.
#[derive(Debug, Clone, Copy)]
struct Row {
    y: f64,
    r: [f64; 3],
}

impl ScreenTri {
    /// The mip level at pixel `(x, y)` where the interpolated `1/z` is `w`: log2 of the larger texel footprint
    /// of a pixel step along x or y, from the analytic derivatives of the perspective-correct texture mapping.
    #[inline]
    fn lod(&self, x: f64, y: f64, w: f64) -> f32 {
        let inv = 1.0 / w;
        let u = self.u_over_z.at(x, y) * inv;
        let v = self.v_over_z.at(x, y) * inv;
        let dudx = (self.u_over_z.a - u * self.inv_z.a) * inv;
        let dvdx = (self.v_over_z.a - v * self.inv_z.a) * inv;
        let dudy = (self.u_over_z.b - u * self.inv_z.b) * inv;
        let dvdy = (self.v_over_z.b - v * self.inv_z.b) * inv;
        let rho2 = (dudx * dudx + dvdx * dvdx).max(dudy * dudy + dvdy * dvdy) as f32;
        if rho2 > 1e-12 {
            0.5 * fast_log2(rho2) - LOD_BIAS
        } else {
            0.0
        }
    }

    #[inline]
    fn row(&self, y: i32) -> Row {
        let y = y as f64;
        Row {
            y,
            r: [0, 1, 2].map(|i| self.edges[i].b * y + self.edges[i].c),
        }
    }

    /// The inclusive x range of row `row` that can hold covered pixels (conservative; `covers` decides).
    #[inline]
    fn span(&self, row: &Row) -> (i32, i32) {
        let (mut lo, mut hi) = (self.x_min as f64, self.x_max as f64);
        for i in 0..3 {
            let a = self.edges[i].a;
            if a.abs() > 1e-12 {
                let x = -row.r[i] / a;
                if a > 0.0 {
                    lo = lo.max(x.floor() - 1.0);
                } else {
                    hi = hi.min(x.ceil() + 1.0);
                }
            } else if row.r[i] < 0.0 {
                return (1, 0);
            }
        }
        (lo.max(self.x_min as f64) as i32, hi.min(self.x_max as f64) as i32)
    }

    #[inline]
    fn covers(&self, row: &Row, x: i32) -> bool {
        let x = x as f64;
        self.edges[0].a * x + row.r[0] >= 0.0
            && self.edges[1].a * x + row.r[1] >= 0.0
            && self.edges[2].a * x + row.r[2] >= 0.0
    }

    /// Pixel bounds `(x_min, y_min, x_max, y_max)`, inclusive, inside the image.
    pub(crate) fn bounds(&self) -> (i32, i32, i32, i32) {
        (self.x_min, self.y_min, self.x_max, self.y_max)
    }
}

/// A camera-frame vertex during clipping.
#[derive(Debug, Clone, Copy)]
struct ClipVertex {
    p: Point3<f64>,
    uv: [f32; 2],
}

fn clip_near(input: &[ClipVertex; 3]) -> ([ClipVertex; 4], usize) {
    let mut out = [input[0]; 4];
    let mut n = 0;
    for i in 0..3 {
        let (a, b) = (input[i], input[(i + 1) % 3]);
        let (ina, inb) = (a.p.z >= NEAR, b.p.z >= NEAR);
        if ina {
            out[n] = a;
            n += 1;
        }
        if ina != inb {
            let t = (NEAR - a.p.z) / (b.p.z - a.p.z);
            let p = a.p + (b.p - a.p) * t;
            let tf = t as f32;
            let uv = [
                a.uv[0] + (b.uv[0] - a.uv[0]) * tf,
                a.uv[1] + (b.uv[1] - a.uv[1]) * tf,
            ];
            out[n] = ClipVertex {
                p: Point3::new(p.x, p.y, NEAR.max(p.z)),
                uv,
            };
            n += 1;
        }
    }
    (out, n)
}

/// Everything [`project_mesh`] needs to know about the view.
pub(crate) struct View<'a> {
    /// The camera (pixels).
    pub camera: &'a PinholeCamera,
    /// Farthest depth drawn, metres.
    pub far: f64,
    /// Lighting, in the road frame.
    pub light: &'a Light,
}

/// Transforms, culls, clips, shades and projects `tris` (given in a local frame) and appends them to `out`.
///
/// `camera_from_local` places the mesh in the camera; `road_from_local` rotates normals into the road frame
/// for lighting.
pub(crate) fn project_mesh(
    tris: &[Tri],
    camera_from_local: &Isometry3<f64>,
    road_from_local: &Isometry3<f64>,
    object: u32,
    view: &View<'_>,
    out: &mut Vec<ScreenTri>,
) {
    let cam = view.camera;
    let k = cam.intrinsics;
    let (w, h) = (cam.width as f64, cam.height as f64);
    for t in tris {
        let p = t.p.map(|p| camera_from_local * p + cam.offset);
        if p.iter().all(|q| q.z < NEAR) || p.iter().all(|q| q.z > view.far) {
            continue;
        }
        let normal_cam = camera_from_local.rotation * t.normal;
        let facing = normal_cam.dot(&p[0].coords) < 0.0;
        if !facing && !t.mat.two_sided && t.mat.shading != Shading::Shadow {
            continue;
        }
        let shade = match t.mat.shading {
            Shading::Lit => {
                let n_road = road_from_local.rotation * t.normal;
                view.light.shade(&if facing { n_road } else { -n_road }) as f32
            }
            _ => 1.0,
        };
        let color = t.mat.tint.map(|c| c * shade);
        let input = [0, 1, 2].map(|i| ClipVertex { p: p[i], uv: t.uv[i] });
        let (poly, n) = clip_near(&input);
        if n < 3 {
            continue;
        }
        let projected: Vec<[f64; 5]> = poly[..n]
            .iter()
            .map(|v| {
                let iz = 1.0 / v.p.z;
                [
                    k.fx * v.p.x * iz + k.cx,
                    k.fy * v.p.y * iz + k.cy,
                    iz,
                    v.uv[0] as f64 * iz,
                    v.uv[1] as f64 * iz,
                ]
            })
            .collect();
        // Reject polygons entirely off-screen.
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for q in &projected {
            x0 = x0.min(q[0]);
            x1 = x1.max(q[0]);
            y0 = y0.min(q[1]);
            y1 = y1.max(q[1]);
        }
        if x1 < -0.5 || y1 < -0.5 || x0 > w - 0.5 || y0 > h - 0.5 {
            continue;
        }
        for i in 1..n - 1 {
            if let Some(st) = setup(
                [projected[0], projected[i], projected[i + 1]],
                t.mat.tex,
                color,
                t.mat.shading,
                object,
                cam.width,
                cam.height,
            ) {
                out.push(st);
            }
        }
    }
}

fn edge(a: &[f64; 5], b: &[f64; 5]) -> Plane {
    Plane {
        a: a[1] - b[1],
        b: b[0] - a[0],
        c: a[0] * b[1] - a[1] * b[0],
    }
}

fn setup(
    mut v: [[f64; 5]; 3],
    tex: u16,
    color: [f32; 3],
    shading: Shading,
    object: u32,
    width: u32,
    height: u32,
) -> Option<ScreenTri> {
    let area = (v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) - (v[2][0] - v[0][0]) * (v[1][1] - v[0][1]);
    if !area.is_finite() || area.abs() < 1e-9 {
        return None;
    }
    if area < 0.0 {
        v.swap(1, 2);
    }
    let area = area.abs();
    let edges = [edge(&v[1], &v[2]), edge(&v[2], &v[0]), edge(&v[0], &v[1])];
    let plane = |i: usize| {
        let f = [v[0][i], v[1][i], v[2][i]];
        Plane {
            a: (edges[0].a * f[0] + edges[1].a * f[1] + edges[2].a * f[2]) / area,
            b: (edges[0].b * f[0] + edges[1].b * f[1] + edges[2].b * f[2]) / area,
            c: (edges[0].c * f[0] + edges[1].c * f[1] + edges[2].c * f[2]) / area,
        }
    };
    let xs = [v[0][0], v[1][0], v[2][0]];
    let ys = [v[0][1], v[1][1], v[2][1]];
    let x_min = xs.iter().cloned().fold(f64::MAX, f64::min).ceil().max(0.0);
    let x_max = xs
        .iter()
        .cloned()
        .fold(f64::MIN, f64::max)
        .floor()
        .min(width as f64 - 1.0);
    let y_min = ys.iter().cloned().fold(f64::MAX, f64::min).ceil().max(0.0);
    let y_max = ys
        .iter()
        .cloned()
        .fold(f64::MIN, f64::max)
        .floor()
        .min(height as f64 - 1.0);
    if x_min > x_max || y_min > y_max {
        return None;
    }
    let mut tri = ScreenTri {
        edges,
        inv_z: plane(2),
        u_over_z: plane(3),
        v_over_z: plane(4),
        constant_lod: None,
        x_min: x_min as i32,
        x_max: x_max as i32,
        y_min: y_min as i32,
        y_max: y_max as i32,
        tex,
        color,
        shading,
        object,
    };
    let lods = v.map(|p| tri.lod(p[0], p[1], p[2]));
    let (lo, hi) = lods
        .iter()
        .fold((f32::MAX, f32::MIN), |(lo, hi), &l| (lo.min(l), hi.max(l)));
    if lo.is_finite() && hi.is_finite() && hi - lo < CONSTANT_LOD_SPREAD {
        tri.constant_lod = Some(0.5 * (lo + hi));
    }
    Some(tri)
}

/// log2 for positive, normal `x`, accurate to about 0.01 (enough to pick a mip level).
#[inline]
fn fast_log2(x: f32) -> f32 {
    let bits = x.to_bits();
    // The polynomial approximates log2(m) + 1 for the mantissa m in [1, 2), hence the exponent bias of 128.
    let exponent = ((bits >> 23) & 0xff) as f32 - 128.0;
    let mantissa = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    exponent + (-0.344_848_43 * mantissa + 2.024_665_8) * mantissa - 0.674_877_6
}

/// The colour, depth and id buffers of one rendered frame.
#[derive(Debug, Clone)]
pub(crate) struct Buffers {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Linear-ish RGB in `[0, 1]` before exposure and noise.
    pub color: Vec<[f32; 3]>,
    /// `1/z` of the nearest surface; 0 where nothing was drawn (sky).
    pub inv_depth: Vec<f32>,
    /// Object id per pixel ([`NO_OBJECT`] for the static scene and the sky).
    pub ids: Vec<u32>,
}

/// Rasterises `tris` (opaque triangles first, then shadow decals) into fresh buffers.
pub(crate) fn rasterize(tris: &[ScreenTri], textures: &TextureSet, width: usize, height: usize) -> Buffers {
    let n = width * height;
    let mut color = vec![[0.0f32; 3]; n];
    let mut inv_depth = vec![0.0f32; n];
    let mut ids = vec![NO_OBJECT; n];
    let band = BAND_ROWS * width;
    color
        .par_chunks_mut(band)
        .zip(inv_depth.par_chunks_mut(band))
        .zip(ids.par_chunks_mut(band))
        .enumerate()
        .for_each(|(b, ((color, depth), ids))| {
            let y0 = (b * BAND_ROWS) as i32;
            let y1 = y0 + (color.len() / width) as i32 - 1;
            for pass_shadow in [false, true] {
                for t in tris {
                    if (t.shading == Shading::Shadow) != pass_shadow || t.y_max < y0 || t.y_min > y1 {
                        continue;
                    }
                    for y in t.y_min.max(y0)..=t.y_max.min(y1) {
                        let row = t.row(y);
                        let (xa, xb) = t.span(&row);
                        let base = (y - y0) as usize * width;
                        for x in xa..=xb {
                            if !t.covers(&row, x) {
                                continue;
                            }
                            let fx = x as f64;
                            let w = t.inv_z.at(fx, row.y);
                            let i = base + x as usize;
                            if w as f32 <= depth[i] {
                                continue;
                            }
                            if pass_shadow {
                                // Shadow decal: u, v run over [-1, 1] across the footprint.
                                let inv = 1.0 / w;
                                let u = (t.u_over_z.at(fx, row.y) * inv) as f32;
                                let v = (t.v_over_z.at(fx, row.y) * inv) as f32;
                                let r = (u.abs().powi(4) + v.abs().powi(4)).sqrt().sqrt();
                                let s = ((1.0 - r) / 0.35).clamp(0.0, 1.0);
                                let k = 1.0 - t.color[0] * s * s * (3.0 - 2.0 * s);
                                color[i] = color[i].map(|c| c * k);
                                continue;
                            }
                            let inv = 1.0 / w;
                            let uz = t.u_over_z.at(fx, row.y);
                            let vz = t.v_over_z.at(fx, row.y);
                            let (u, v) = (uz * inv, vz * inv);
                            let lod = match t.constant_lod {
                                Some(l) => l,
                                None => t.lod(fx, row.y, w),
                            };
                            let texel = textures.get(t.tex).sample(u as f32, v as f32, lod);
                            color[i] = [
                                texel[0] * t.color[0],
                                texel[1] * t.color[1],
                                texel[2] * t.color[2],
                            ];
                            depth[i] = w as f32;
                            ids[i] = t.object;
                        }
                    }
                }
            }
        });
    Buffers {
        width,
        height,
        color,
        inv_depth,
        ids,
    }
}

/// How many pixels the triangles `tris` cover together (the silhouette area of an object seen alone).
pub(crate) fn coverage(tris: &[ScreenTri], width: usize, height: usize) -> u32 {
    let Some((x0, y0, x1, y1)) = tris
        .iter()
        .map(|t| t.bounds())
        .reduce(|a, b| (a.0.min(b.0), a.1.min(b.1), a.2.max(b.2), a.3.max(b.3)))
    else {
        return 0;
    };
    let (x0, y0) = (x0.max(0), y0.max(0));
    let (x1, y1) = (x1.min(width as i32 - 1), y1.min(height as i32 - 1));
    if x1 < x0 || y1 < y0 {
        return 0;
    }
    let bw = (x1 - x0 + 1) as usize;
    let mut mask = vec![false; bw * (y1 - y0 + 1) as usize];
    for t in tris.iter().filter(|t| t.shading != Shading::Shadow) {
        for y in t.y_min..=t.y_max {
            let row = t.row(y);
            let (xa, xb) = t.span(&row);
            for x in xa..=xb {
                if t.covers(&row, x) {
                    mask[(y - y0) as usize * bw + (x - x0) as usize] = true;
                }
            }
        }
    }
    mask.iter().filter(|&&m| m).count() as u32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::mesh::{Material, Mesh};
    use crate::synth::texture::tex;
    use ba2det_geom::Intrinsics;
    use rand::SeedableRng;

    fn camera() -> PinholeCamera {
        PinholeCamera::new(
            Intrinsics {
                fx: 100.0,
                fy: 100.0,
                cx: 49.5,
                cy: 29.5,
            },
            100,
            60,
        )
    }

    #[test]
    fn fast_log2_is_close() {
        for x in [0.01f32, 0.5, 1.0, 3.7, 1000.0] {
            assert!(
                (fast_log2(x) - x.log2()).abs() < 0.01,
                "{x}: {} vs {}",
                fast_log2(x),
                x.log2()
            );
        }
    }

    #[test]
    fn a_quad_split_in_two_triangles_covers_each_pixel_once() {
        // Two triangles sharing a diagonal: coverage of the pair equals the rectangle's pixel count exactly.
        let mut m = Mesh::default();
        let mat = Material::lit(tex::METAL, [1.0; 3]);
        let p = [
            Point3::new(-1.03, -0.71, 5.0),
            Point3::new(1.11, -0.57, 5.0),
            Point3::new(0.93, 0.66, 5.0),
            Point3::new(-0.87, 0.77, 5.0),
        ];
        m.polygon(&p, &[[0.0, 0.0]; 4], -Vector3::z(), mat);
        let cam = camera();
        let light = Light {
            to_sun: -Vector3::y(),
            ambient: 0.5,
            diffuse: 0.5,
        };
        let view = View {
            camera: &cam,
            far: 100.0,
            light: &light,
        };
        let mut tris = Vec::new();
        project_mesh(
            &m.tris,
            &Isometry3::identity(),
            &Isometry3::identity(),
            7,
            &view,
            &mut tris,
        );
        assert_eq!(tris.len(), 2);
        let textures = TextureSet::generate(&mut rand_chacha::ChaCha8Rng::seed_from_u64(0));
        let buffers = rasterize(&tris, &textures, 100, 60);
        let drawn = buffers.ids.iter().filter(|&&i| i == 7).count() as u32;
        let union = coverage(&tris, 100, 60);
        let separate: u32 = tris
            .iter()
            .map(|t| coverage(std::slice::from_ref(t), 100, 60))
            .sum();
        assert_eq!(drawn, union);
        // Pixels on the shared diagonal count in both triangles; no pixel is missed.
        assert!(
            separate >= union && separate - union < 40,
            "separate {separate}, union {union}"
        );
    }

    #[test]
    fn the_nearer_surface_wins_and_the_far_plane_culls() {
        let mat = Material::lit(tex::METAL, [1.0; 3]);
        let mut near = Mesh::default();
        near.cuboid(Point3::new(-0.2, -0.2, 3.0), Point3::new(0.2, 0.2, 3.4), mat);
        let mut far = Mesh::default();
        far.cuboid(Point3::new(-1.0, -1.0, 10.0), Point3::new(1.0, 1.0, 10.4), mat);
        let cam = camera();
        let light = Light {
            to_sun: -Vector3::y(),
            ambient: 0.5,
            diffuse: 0.5,
        };
        let view = View {
            camera: &cam,
            far: 100.0,
            light: &light,
        };
        let mut tris = Vec::new();
        project_mesh(
            &far.tris,
            &Isometry3::identity(),
            &Isometry3::identity(),
            2,
            &view,
            &mut tris,
        );
        project_mesh(
            &near.tris,
            &Isometry3::identity(),
            &Isometry3::identity(),
            1,
            &view,
            &mut tris,
        );
        let textures = TextureSet::generate(&mut rand_chacha::ChaCha8Rng::seed_from_u64(0));
        let b = rasterize(&tris, &textures, 100, 60);
        assert_eq!(b.ids[29 * 100 + 49], 1, "centre pixel shows the near box");
        assert_eq!(b.ids[29 * 100 + 49 + 8], 2, "beside it the far box");
        let short = View {
            camera: &cam,
            far: 5.0,
            light: &light,
        };
        let mut culled = Vec::new();
        project_mesh(
            &far.tris,
            &Isometry3::identity(),
            &Isometry3::identity(),
            2,
            &short,
            &mut culled,
        );
        assert!(culled.is_empty());
    }
}
