//! Vehicle models: cars, vans and trucks built from shaded, textured parts, sized from realistic distributions.
//!
//! Models are built in the KITTI object frame: origin at the centre of the bottom face, x along the heading (the
//! front at `+length/2`), y down, z across. The parts span exactly `[−l/2, l/2] × [−h, 0] × [−w/2, w/2]`, so the
//! ground-truth [`ba2det_geom::Box3d`] with these dimensions contains the geometry tightly (a test checks it).

use ba2det_geom::Dimensions;
use nalgebra::{Point3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::kitti::ObjectClass;

use super::mesh::{Material, Mesh, Shading};
use super::texture::tex;

/// The vehicle body colours, with a realistic share of white, grey and black.
const PAINTS: [[f32; 3]; 12] = [
    [0.92, 0.92, 0.92],
    [0.88, 0.88, 0.9],
    [0.62, 0.63, 0.66],
    [0.55, 0.56, 0.58],
    [0.12, 0.12, 0.13],
    [0.15, 0.15, 0.17],
    [0.1, 0.18, 0.42],
    [0.6, 0.08, 0.07],
    [0.35, 0.05, 0.05],
    [0.2, 0.32, 0.6],
    [0.3, 0.36, 0.3],
    [0.72, 0.66, 0.52],
];

/// Draws a class for a new vehicle: mostly cars, some vans, few trucks (`allow_trucks` false on parking strips).
pub(crate) fn sample_class(rng: &mut ChaCha8Rng, allow_trucks: bool) -> ObjectClass {
    let r: f64 = rng.random();
    if r < 0.12 {
        ObjectClass::Van
    } else if allow_trucks && r < 0.18 {
        ObjectClass::Truck
    } else {
        ObjectClass::Car
    }
}

/// Draws a class with the given van and truck shares (0–1 each, summing to at most 1), cars otherwise.
pub(crate) fn sample_class_weighted(rng: &mut ChaCha8Rng, van: f64, truck: f64) -> ObjectClass {
    let r: f64 = rng.random();
    if r < van {
        ObjectClass::Van
    } else if r < van + truck {
        ObjectClass::Truck
    } else {
        ObjectClass::Car
    }
}

fn normal(rng: &mut ChaCha8Rng, mean: f64, sd: f64, lo: f64, hi: f64) -> f64 {
    Normal::new(mean, sd)
        .map_or(mean, |d| d.sample(rng))
        .clamp(lo, hi)
}

/// Draws dimensions for a vehicle of `class` (cars: length 3.9 ± 0.4 m, width 1.6 ± 0.1 m, height 1.5 ± 0.15 m).
pub(crate) fn sample_dimensions(rng: &mut ChaCha8Rng, class: &ObjectClass) -> Dimensions {
    match class {
        ObjectClass::Van => Dimensions::new(
            normal(rng, 2.1, 0.12, 1.85, 2.4),
            normal(rng, 1.9, 0.07, 1.75, 2.05),
            normal(rng, 5.0, 0.3, 4.4, 5.6),
        ),
        ObjectClass::Truck => Dimensions::new(
            rng.random_range(2.9..3.5),
            normal(rng, 2.4, 0.05, 2.3, 2.5),
            rng.random_range(6.5..9.0),
        ),
        _ => Dimensions::new(
            normal(rng, 1.5, 0.15, 1.25, 1.85),
            normal(rng, 1.6, 0.1, 1.4, 1.85),
            normal(rng, 3.9, 0.4, 3.2, 4.8),
        ),
    }
}

/// A vehicle model: its visible parts and its blob shadow (a decal, not part of the object).
#[derive(Debug, Clone)]
pub(crate) struct VehicleModel {
    /// Body, cabin, windows, wheels, lights, plates.
    pub body: Mesh,
    /// The dark blob under the vehicle.
    pub shadow: Mesh,
}

fn p(x: f64, up: f64, z: f64) -> Point3<f64> {
    Point3::new(x, -up, z)
}

/// A rectangle on a face of constant x (`x`, facing `+x` when `sign > 0`), spanning `up` and `z` ranges.
fn x_face(mesh: &mut Mesh, x: f64, sign: f64, up: (f64, f64), z: (f64, f64), mat: Material) {
    // Seen from outside: left-to-right runs along −z·sign for a +x face.
    let (z_left, z_right) = if sign > 0.0 { (z.1, z.0) } else { (z.0, z.1) };
    mesh.quad_unit(
        [
            p(x, up.0, z_left),
            p(x, up.0, z_right),
            p(x, up.1, z_right),
            p(x, up.1, z_left),
        ],
        Vector3::new(sign, 0.0, 0.0),
        mat,
    );
}

/// Builds the model of a vehicle; `rng` picks its colour.
pub(crate) fn build_model(class: &ObjectClass, d: &Dimensions, rng: &mut ChaCha8Rng) -> VehicleModel {
    let paint = PAINTS[rng.random_range(0..PAINTS.len())];
    let (l, w, h) = (d.length, d.width, d.height);
    let (hl, hw) = (0.5 * l, 0.5 * w);
    let body_mat = Material::lit(tex::CAR_PAINT, paint);
    let glass = Material::lit(tex::GLASS, [1.0; 3]);
    let trim = Material::lit(tex::CAR_PAINT, [0.12, 0.12, 0.12]);
    let light = Material::lit(tex::HEADLIGHT, [1.0; 3]);
    let tail = Material::lit(tex::TAILLIGHT, [1.0; 3]);
    let plate = Material::lit(tex::PLATE, [1.0; 3]);
    let grille = Material::lit(tex::GRILLE, [1.0; 3]);
    let tyre = Material::lit(tex::TYRE, [1.0; 3]);
    let hub = Material::lit(tex::HUB, [1.0; 3]);
    // Body and cabin stop 3 mm short of the box ends and 2 cm short of its sides: the lamps sit exactly on the
    // ends and the wheels exactly on the sides, which makes the model span the box without coplanar faces.
    let (bx, bz) = (hl - 0.003, hw - 0.02);
    let mut m = Mesh::default();
    let (clearance, wheel_r, wheel_x) = match class {
        ObjectClass::Truck => (0.35, 0.46, (hl - 1.1, -hl + 1.4)),
        ObjectClass::Van => (0.22, 0.34, (hl - 0.85, -hl + 0.95)),
        _ => (0.17, (0.21 * h).clamp(0.28, 0.35), (hl - 0.18 * l, -hl + 0.2 * l)),
    };
    let c = clearance;
    let belt;
    match class {
        ObjectClass::Truck => {
            // Chassis, cab with windscreen, cargo box.
            let top = c + 0.55;
            belt = top;
            m.extrude(
                &[(-bx, c), (bx, c), (bx, top), (-bx, top)],
                -bz,
                bz,
                trim,
                c + 2.0,
                |_| trim,
            );
            let cab_back = hl - 2.1;
            let (cab_top, cab_belt) = (0.8 * h, 0.6 * h);
            m.extrude(
                &[
                    (cab_back, top),
                    (bx, top),
                    (bx, cab_belt),
                    (hl - 0.35, cab_top),
                    (cab_back, cab_top),
                ],
                -bz,
                bz,
                body_mat,
                cab_top + 0.2,
                |i| if i == 2 { glass } else { body_mat },
            );
            let cargo = Material::lit(
                tex::CARGO,
                [0.9 + 0.1 * paint[0], 0.9 + 0.1 * paint[1], 0.9 + 0.1 * paint[2]],
            );
            m.extrude(
                &[
                    (-hl, top + 0.05),
                    (hl - 2.25, top + 0.05),
                    (hl - 2.25, h),
                    (-hl, h),
                ],
                -hw,
                hw,
                cargo,
                h,
                |_| cargo,
            );
            // Side windows of the cab.
            for s in [-1.0, 1.0] {
                let z = s * (bz + 0.002);
                let (x0, x1) = (cab_back + 0.3, hl - 0.5);
                let (u0, u1) = (cab_belt + 0.05, cab_top - 0.1);
                m.polygon_metric(
                    &[p(x0, u0, z), p(x1, u0, z), p(x1, u1, z), p(x0, u1, z)],
                    &[[x0, -u0], [x1, -u0], [x1, -u1], [x0, -u1]],
                    Vector3::new(0.0, 0.0, s),
                    glass,
                );
            }
        }
        ObjectClass::Van => {
            belt = 0.45 * h;
            m.extrude(
                &[
                    (-bx, c),
                    (bx, c),
                    (bx, belt - 0.1),
                    (hl - 0.15, belt),
                    (-bx, belt),
                ],
                -bz,
                bz,
                body_mat,
                c + 2.0,
                |_| body_mat,
            );
            let (front_base, front_top) = (hl - 0.55, hl - 1.25);
            m.extrude(
                &[(-bx, belt), (front_base, belt), (front_top, h), (-bx, h)],
                -(hw - 0.06),
                hw - 0.06,
                body_mat,
                h + 0.3,
                |i| if i == 1 { glass } else { body_mat },
            );
            for s in [-1.0, 1.0] {
                let z = s * (hw - 0.06 + 0.002);
                let (x0, x1) = (front_top - 0.9, front_top - 0.05);
                let (u0, u1) = (belt + 0.08, h - 0.12);
                m.polygon_metric(
                    &[p(x0, u0, z), p(x1, u0, z), p(x1, u1, z), p(x0, u1, z)],
                    &[[x0, -u0], [x1, -u0], [x1, -u1], [x0, -u1]],
                    Vector3::new(0.0, 0.0, s),
                    glass,
                );
            }
        }
        _ => {
            belt = 0.55 * h;
            m.extrude(
                &[
                    (-bx, c),
                    (bx, c),
                    (bx, belt - 0.12),
                    (hl - 0.3, belt),
                    (-hl + 0.2, belt),
                    (-bx, belt - 0.06),
                ],
                -bz,
                bz,
                body_mat,
                c + 2.0,
                |_| body_mat,
            );
            let rise = h - belt;
            let front_base = hl - 0.3 - 0.2 * l;
            let rear_base = -hl + 0.2 + 0.12 * l;
            let (front_top, rear_top) = (front_base - 0.6 * rise, rear_base + 0.45 * rise);
            let cz = hw - 0.09;
            m.extrude(
                &[
                    (rear_base, belt),
                    (front_base, belt),
                    (front_top, h),
                    (rear_top, h),
                ],
                -cz,
                cz,
                glass,
                h + 0.3,
                |i| if i == 2 { body_mat } else { glass },
            );
            // B-pillars and the roof rails over the side windows.
            for s in [-1.0, 1.0] {
                let z = s * (cz + 0.002);
                let mid = 0.5 * (front_top + rear_top) - 0.1;
                m.polygon_metric(
                    &[
                        p(mid - 0.05, belt, z),
                        p(mid + 0.05, belt, z),
                        p(mid + 0.05, h - 0.02, z),
                        p(mid - 0.05, h - 0.02, z),
                    ],
                    &[[0.0, 0.0], [0.1, 0.0], [0.1, rise], [0.0, rise]],
                    Vector3::new(0.0, 0.0, s),
                    trim,
                );
            }
        }
    }
    // Lamps, grille and plates on the ends (exactly at ±l/2).
    let lamp_z = (hw - 0.38, hw - 0.08);
    let front_up = match class {
        ObjectClass::Truck => (c + 0.2, c + 0.45),
        _ => (belt - 0.28, belt - 0.14),
    };
    for s in [-1.0, 1.0] {
        let z = if s > 0.0 { lamp_z } else { (-lamp_z.1, -lamp_z.0) };
        x_face(&mut m, hl, 1.0, front_up, z, light);
        x_face(&mut m, -hl, -1.0, (belt - 0.26, belt - 0.1), z, tail);
    }
    x_face(
        &mut m,
        hl,
        1.0,
        (front_up.0 - 0.02, front_up.1),
        (-(hw - 0.42), hw - 0.42),
        grille,
    );
    x_face(&mut m, hl, 1.0, (c + 0.1, c + 0.21), (-0.26, 0.26), plate);
    x_face(&mut m, -hl, -1.0, (c + 0.14, c + 0.25), (-0.26, 0.26), plate);
    // Wheels touch the ground (y = 0) and the box sides.
    for x in [wheel_x.0, wheel_x.1] {
        for s in [-1.0, 1.0] {
            let (z0, z1) = if s > 0.0 {
                (hw - 0.22, hw)
            } else {
                (-hw, -hw + 0.22)
            };
            m.cylinder_z(x, wheel_r, wheel_r, z0, z1, 12, tyre, hub);
        }
    }
    let mut shadow = Mesh::default();
    let (sx, sz) = (hl + 0.35, hw + 0.3);
    shadow.polygon(
        &[
            p(-sx, 0.01, -sz),
            p(sx, 0.01, -sz),
            p(sx, 0.01, sz),
            p(-sx, 0.01, sz),
        ],
        &[[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]],
        -Vector3::y(),
        Material {
            tex: tex::ASPHALT,
            tint: [0.6; 3],
            shading: Shading::Shadow,
            two_sided: true,
        },
    );
    VehicleModel { body: m, shadow }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn models_fill_their_boxes_exactly() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for class in [ObjectClass::Car, ObjectClass::Van, ObjectClass::Truck] {
            for _ in 0..5 {
                let d = sample_dimensions(&mut rng, &class);
                let model = build_model(&class, &d, &mut rng);
                let (lo, hi) = model.body.bounds().unwrap();
                let expected_lo = Point3::new(-0.5 * d.length, -d.height, -0.5 * d.width);
                let expected_hi = Point3::new(0.5 * d.length, 0.0, 0.5 * d.width);
                assert!(
                    (lo - expected_lo).abs().max() < 2e-3,
                    "{class:?} {d:?}: min {lo} vs {expected_lo}"
                );
                assert!(
                    (hi - expected_hi).abs().max() < 2e-3,
                    "{class:?} {d:?}: max {hi} vs {expected_hi}"
                );
            }
        }
    }

    #[test]
    fn car_sizes_follow_the_documented_distribution() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let n = 4000;
        let dims: Vec<Dimensions> = (0..n)
            .map(|_| sample_dimensions(&mut rng, &ObjectClass::Car))
            .collect();
        let mean = |f: fn(&Dimensions) -> f64| dims.iter().map(f).sum::<f64>() / n as f64;
        let (l, w, h) = (mean(|d| d.length), mean(|d| d.width), mean(|d| d.height));
        assert!(
            (l - 3.9).abs() < 0.03 && (w - 1.6).abs() < 0.01 && (h - 1.5).abs() < 0.01,
            "{l} {w} {h}"
        );
    }
}
