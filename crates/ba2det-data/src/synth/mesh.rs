//! Triangle meshes and the primitives the scene is built from (quads, extruded profiles, cylinders, blobs).
//!
//! Coordinates follow the camera convention (x right, y **down**, z forward); helper arguments named `up` are
//! heights above the local ground (`y = −up`). Every triangle carries its outward normal, used for back-face
//! culling and Lambert shading, so primitives never depend on vertex winding.

use nalgebra::{Isometry3, Point3, Vector3};

use super::noise::{hash32, unit};
use super::texture::INFO;

/// How a surface is lit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Shading {
    /// Ambient + Lambert from the sun.
    Lit,
    /// Shown at texture brightness (lamps, lit windows).
    Emissive,
    /// A darkening decal (the blob shadow under a vehicle): multiplies what is behind it, writes no depth or id.
    Shadow,
}

/// Surface appearance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Material {
    /// Texture id ([`super::texture::tex`]).
    pub tex: u16,
    /// Colour multiplied with the texture.
    pub tint: [f32; 3],
    /// Lighting model.
    pub shading: Shading,
    /// Drawn from both sides (thin surfaces); closed meshes are back-face culled.
    pub two_sided: bool,
}

impl Material {
    /// A lit, back-face-culled material.
    pub(crate) const fn lit(tex: u16, tint: [f32; 3]) -> Self {
        Self {
            tex,
            tint,
            shading: Shading::Lit,
            two_sided: false,
        }
    }

    /// An emissive material.
    pub(crate) const fn emissive(tex: u16) -> Self {
        Self {
            tex,
            tint: [1.0, 1.0, 1.0],
            shading: Shading::Emissive,
            two_sided: false,
        }
    }

    /// The same material drawn from both sides.
    pub(crate) const fn two_sided(self) -> Self {
        Self {
            two_sided: true,
            ..self
        }
    }

    /// Texels per metre of this material's texture.
    pub(crate) fn texels_per_metre(&self) -> f64 {
        INFO[self.tex as usize].texels_per_metre as f64
    }

    /// Texture size in texels.
    pub(crate) fn texture_size(&self) -> (f32, f32) {
        let i = INFO[self.tex as usize];
        (i.width as f32, i.height as f32)
    }
}

/// One triangle.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Tri {
    /// Vertices.
    pub p: [Point3<f64>; 3],
    /// Texture coordinates, level-0 texels.
    pub uv: [[f32; 2]; 3],
    /// Outward unit normal.
    pub normal: Vector3<f64>,
    /// Appearance.
    pub mat: Material,
}

/// A list of triangles in one frame of reference.
#[derive(Debug, Clone, Default)]
pub(crate) struct Mesh {
    /// The triangles.
    pub tris: Vec<Tri>,
}

fn p3(x: f64, up: f64, z: f64) -> Point3<f64> {
    Point3::new(x, -up, z)
}

impl Mesh {
    /// Adds a convex polygon (fan-triangulated) with texel coordinates `uv` and outward `normal`.
    pub(crate) fn polygon(
        &mut self,
        p: &[Point3<f64>],
        uv: &[[f32; 2]],
        normal: Vector3<f64>,
        mat: Material,
    ) {
        let normal = normal.try_normalize(1e-12).unwrap_or_else(Vector3::y);
        for i in 1..p.len().saturating_sub(1) {
            self.tris.push(Tri {
                p: [p[0], p[i], p[i + 1]],
                uv: [uv[0], uv[i], uv[i + 1]],
                normal,
                mat,
            });
        }
    }

    /// Adds a convex polygon whose texture coordinates are metric surface coordinates (metres), scaled by the
    /// texture's texels per metre.
    pub(crate) fn polygon_metric(
        &mut self,
        p: &[Point3<f64>],
        uv_m: &[[f64; 2]],
        normal: Vector3<f64>,
        mat: Material,
    ) {
        let k = mat.texels_per_metre();
        let uv: Vec<[f32; 2]> = uv_m
            .iter()
            .map(|[u, v]| [(u * k) as f32, (v * k) as f32])
            .collect();
        self.polygon(p, &uv, normal, mat);
    }

    /// Adds a quad `p` (convex, in order) whose texture spans the whole image once (unit-mapped: signs, lamps).
    pub(crate) fn quad_unit(&mut self, p: [Point3<f64>; 4], normal: Vector3<f64>, mat: Material) {
        let (w, h) = mat.texture_size();
        // p[0] bottom-left, p[1] bottom-right, p[2] top-right, p[3] top-left (texture row 0 is the top).
        self.polygon(&p, &[[0.0, h], [w, h], [w, 0.0], [0.0, 0.0]], normal, mat);
    }

    /// Extrudes a convex profile in the x–up plane (counter-clockwise) from `z0` to `z1`.
    ///
    /// `side` textures the two flat sides (metric, `v = v_top − up`); `band(i)` gives the material of the band
    /// between profile points `i` and `i + 1`, textured metrically along the edge and across z.
    pub(crate) fn extrude(
        &mut self,
        profile: &[(f64, f64)],
        z0: f64,
        z1: f64,
        side: Material,
        v_top: f64,
        band: impl Fn(usize) -> Material,
    ) {
        let n = profile.len();
        for (z, nz) in [(z0, -1.0), (z1, 1.0)] {
            let pts: Vec<Point3<f64>> = profile.iter().map(|&(x, up)| p3(x, up, z)).collect();
            let uv: Vec<[f64; 2]> = profile.iter().map(|&(x, up)| [x * nz, v_top - up]).collect();
            self.polygon_metric(&pts, &uv, Vector3::new(0.0, 0.0, nz), side);
        }
        let mut along = 0.0;
        for i in 0..n {
            let (a, b) = (profile[i], profile[(i + 1) % n]);
            let (dx, dup) = (b.0 - a.0, b.1 - a.1);
            let len = (dx * dx + dup * dup).sqrt();
            if len < 1e-9 {
                continue;
            }
            let normal = Vector3::new(dup, dx, 0.0);
            let pts = [
                p3(a.0, a.1, z0),
                p3(b.0, b.1, z0),
                p3(b.0, b.1, z1),
                p3(a.0, a.1, z1),
            ];
            let uv = [[along, z0], [along + len, z0], [along + len, z1], [along, z1]];
            self.polygon_metric(&pts, &uv, normal, band(i));
            along += len;
        }
    }

    /// A cylinder with its axis along z (a wheel): centre `(x, up)`, radius `r`, from `z0` to `z1`; `tread` on the
    /// curved surface (metric), `face` unit-mapped on the two discs.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn cylinder_z(
        &mut self,
        x: f64,
        up: f64,
        r: f64,
        z0: f64,
        z1: f64,
        segments: usize,
        tread: Material,
        face: Material,
    ) {
        let angles: Vec<f64> = (0..segments)
            .map(|i| i as f64 / segments as f64 * std::f64::consts::TAU)
            .collect();
        let (w, h) = face.texture_size();
        for (z, nz) in [(z0, -1.0), (z1, 1.0)] {
            let pts: Vec<Point3<f64>> = angles
                .iter()
                .map(|a| p3(x + r * a.cos(), up + r * a.sin(), z))
                .collect();
            let uv: Vec<[f32; 2]> = angles
                .iter()
                .map(|a| {
                    [
                        (0.5 + 0.5 * a.cos() * nz) as f32 * w,
                        (0.5 - 0.5 * a.sin()) as f32 * h,
                    ]
                })
                .collect();
            self.polygon(&pts, &uv, Vector3::new(0.0, 0.0, nz), face);
        }
        let k = tread.texels_per_metre();
        for i in 0..segments {
            let (a, b) = (angles[i], angles[(i + 1) % segments]);
            let mid = 0.5 * (a + b)
                + if i + 1 == segments {
                    std::f64::consts::PI
                } else {
                    0.0
                };
            let normal = Vector3::new(mid.cos(), -mid.sin(), 0.0);
            let pts = [
                p3(x + r * a.cos(), up + r * a.sin(), z0),
                p3(x + r * b.cos(), up + r * b.sin(), z0),
                p3(x + r * b.cos(), up + r * b.sin(), z1),
                p3(x + r * a.cos(), up + r * a.sin(), z1),
            ];
            let (ua, ub) = (
                (i as f64 * r * 0.6 * k) as f32,
                ((i + 1) as f64 * r * 0.6 * k) as f32,
            );
            let (va, vb) = ((z0 * k) as f32, (z1 * k) as f32);
            self.polygon(&pts, &[[ua, va], [ub, va], [ub, vb], [ua, vb]], normal, tread);
        }
    }

    /// A vertical cylinder (trunk, pole): centre `(x, z)`, radius `r`, from height `up0` to `up1`, with a top cap.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn cylinder_y(
        &mut self,
        x: f64,
        z: f64,
        r: f64,
        up0: f64,
        up1: f64,
        segments: usize,
        mat: Material,
    ) {
        let angles: Vec<f64> = (0..=segments)
            .map(|i| i as f64 / segments as f64 * std::f64::consts::TAU)
            .collect();
        for i in 0..segments {
            let (a, b) = (angles[i], angles[i + 1]);
            let mid = 0.5 * (a + b);
            let normal = Vector3::new(mid.cos(), 0.0, mid.sin());
            let pts = [
                p3(x + r * a.cos(), up0, z + r * a.sin()),
                p3(x + r * b.cos(), up0, z + r * b.sin()),
                p3(x + r * b.cos(), up1, z + r * b.sin()),
                p3(x + r * a.cos(), up1, z + r * a.sin()),
            ];
            let uv = [[a * r, -up0], [b * r, -up0], [b * r, -up1], [a * r, -up1]];
            self.polygon_metric(&pts, &uv, normal, mat);
        }
        let cap: Vec<Point3<f64>> = angles[..segments]
            .iter()
            .map(|a| p3(x + r * a.cos(), up1, z + r * a.sin()))
            .collect();
        let uv: Vec<[f64; 2]> = angles[..segments]
            .iter()
            .map(|a| [r * a.cos(), r * a.sin()])
            .collect();
        self.polygon_metric(&cap, &uv, -Vector3::y(), mat);
    }

    /// An axis-aligned box from `min` to `max` (camera-convention coordinates) with one material on every face.
    pub(crate) fn cuboid(&mut self, min: Point3<f64>, max: Point3<f64>, mat: Material) {
        let c = |x: bool, y: bool, z: bool| {
            Point3::new(
                if x { max.x } else { min.x },
                if y { max.y } else { min.y },
                if z { max.z } else { min.z },
            )
        };
        // (corners, outward normal, coordinate used as u, coordinate used as v)
        type Face = ([Point3<f64>; 4], Vector3<f64>, usize, usize);
        let faces: [Face; 6] = [
            (
                [
                    c(true, true, false),
                    c(true, true, true),
                    c(true, false, true),
                    c(true, false, false),
                ],
                Vector3::x(),
                2,
                1,
            ),
            (
                [
                    c(false, true, true),
                    c(false, true, false),
                    c(false, false, false),
                    c(false, false, true),
                ],
                -Vector3::x(),
                2,
                1,
            ),
            (
                [
                    c(false, true, false),
                    c(true, true, false),
                    c(true, true, true),
                    c(false, true, true),
                ],
                Vector3::y(),
                0,
                2,
            ),
            (
                [
                    c(false, false, false),
                    c(true, false, false),
                    c(true, false, true),
                    c(false, false, true),
                ],
                -Vector3::y(),
                0,
                2,
            ),
            (
                [
                    c(false, true, true),
                    c(true, true, true),
                    c(true, false, true),
                    c(false, false, true),
                ],
                Vector3::z(),
                0,
                1,
            ),
            (
                [
                    c(true, true, false),
                    c(false, true, false),
                    c(false, false, false),
                    c(true, false, false),
                ],
                -Vector3::z(),
                0,
                1,
            ),
        ];
        for (pts, normal, ua, va) in faces {
            let uv: Vec<[f64; 2]> = pts.iter().map(|p| [p[ua], p[va]]).collect();
            self.polygon_metric(&pts, &uv, normal, mat);
        }
    }

    /// A lumpy ellipsoid (tree crown) around `center` with radii `(rx, ry, rz)`; `seed` jitters the surface.
    pub(crate) fn blob(&mut self, center: Point3<f64>, radii: Vector3<f64>, seed: u32, mat: Material) {
        const LAT: usize = 6;
        const LON: usize = 10;
        let vertex = |i: usize, j: usize| {
            let theta = i as f64 / LAT as f64 * std::f64::consts::PI;
            let phi = (j % LON) as f64 / LON as f64 * std::f64::consts::TAU;
            let jitter = if i == 0 || i == LAT {
                1.0
            } else {
                0.8 + 0.35 * unit(hash32(seed ^ (i * 31 + (j % LON)) as u32)) as f64
            };
            center
                + Vector3::new(
                    radii.x * theta.sin() * phi.cos() * jitter,
                    -radii.y * theta.cos() * jitter,
                    radii.z * theta.sin() * phi.sin() * jitter,
                )
        };
        let k = mat.texels_per_metre();
        for i in 0..LAT {
            for j in 0..LON {
                let pts = [
                    vertex(i, j),
                    vertex(i, j + 1),
                    vertex(i + 1, j + 1),
                    vertex(i + 1, j),
                ];
                let centroid =
                    Point3::from((pts[0].coords + pts[1].coords + pts[2].coords + pts[3].coords) * 0.25);
                let normal = centroid - center;
                let uv = [(j, i), (j + 1, i), (j + 1, i + 1), (j, i + 1)].map(|(a, b)| {
                    [
                        (a as f64 * radii.x * 0.63 * k) as f32,
                        (b as f64 * radii.y * 0.52 * k) as f32,
                    ]
                });
                self.polygon(&pts, &uv, normal, mat);
            }
        }
    }

    /// Appends another mesh.
    pub(crate) fn append(&mut self, other: Mesh) {
        self.tris.extend(other.tris);
    }

    /// This mesh moved by `iso` (vertices and normals).
    pub(crate) fn transformed(&self, iso: &Isometry3<f64>) -> Mesh {
        let tris = self
            .tris
            .iter()
            .map(|t| Tri {
                p: t.p.map(|p| iso * p),
                normal: iso.rotation * t.normal,
                ..*t
            })
            .collect();
        Mesh { tris }
    }

    /// The axis-aligned bounds of the non-decal triangles, or `None` for an empty mesh.
    pub(crate) fn bounds(&self) -> Option<(Point3<f64>, Point3<f64>)> {
        let mut it = self
            .tris
            .iter()
            .filter(|t| t.mat.shading != Shading::Shadow)
            .flat_map(|t| t.p.iter());
        let first = *it.next()?;
        Some(it.fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p))))
    }
}

#[cfg(test)]
mod tests {
    use super::super::texture::tex;
    use super::*;

    #[test]
    fn extruded_profile_normals_point_outwards() {
        let mut m = Mesh::default();
        let profile = [(-1.0, 0.0), (1.0, 0.0), (1.0, 1.0), (-1.0, 1.0)];
        m.extrude(
            &profile,
            -0.5,
            0.5,
            Material::lit(tex::METAL, [1.0; 3]),
            1.0,
            |_| Material::lit(tex::METAL, [1.0; 3]),
        );
        let center = Point3::new(0.0, -0.5, 0.0);
        for t in &m.tris {
            let c = Point3::from((t.p[0].coords + t.p[1].coords + t.p[2].coords) / 3.0);
            assert!(
                t.normal.dot(&(c - center)) > 0.0,
                "normal {:?} at {c:?}",
                t.normal
            );
        }
        let (lo, hi) = m.bounds().unwrap();
        assert_eq!(
            (lo, hi),
            (Point3::new(-1.0, -1.0, -0.5), Point3::new(1.0, 0.0, 0.5))
        );
    }

    #[test]
    fn cuboid_and_cylinder_normals_point_outwards() {
        let mut m = Mesh::default();
        m.cuboid(
            Point3::new(-1.0, -2.0, -3.0),
            Point3::new(1.0, 0.0, 3.0),
            Material::lit(tex::WALL, [1.0; 3]),
        );
        m.cylinder_z(
            5.0,
            1.0,
            0.5,
            -0.1,
            0.1,
            10,
            Material::lit(tex::TYRE, [1.0; 3]),
            Material::lit(tex::HUB, [1.0; 3]),
        );
        for t in &m.tris {
            let c = Point3::from((t.p[0].coords + t.p[1].coords + t.p[2].coords) / 3.0);
            let center = if c.x > 2.0 {
                Point3::new(5.0, -1.0, 0.0)
            } else {
                Point3::new(0.0, -1.0, 0.0)
            };
            assert!(
                t.normal.dot(&(c - center)) > 0.0,
                "normal {:?} at {c:?}",
                t.normal
            );
        }
    }
}
