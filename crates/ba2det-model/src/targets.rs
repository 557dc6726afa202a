//! Target encoding with 2D-guided label assignment.
//!
//! Every labelled object paints a Gaussian peak on its class heatmap and is never background:
//! - an object with a 3D box whose projected 3D centre lies in the image is assigned at that centre
//!   ([`Assignment::Center3d`]) and supervises every head;
//! - an object with a 3D box whose projected 3D centre lies outside the image (a truncated object) is assigned
//!   at its 2D box centre and, with [`DetectorConfig::truncated_3d`], still supervises every head
//!   ([`Assignment::Truncated3d`]): the offset head then points from that cell to the centre outside the image;
//! - an object with only a 2D box (or a truncated one without `truncated_3d`) is assigned at its 2D box centre
//!   ([`Assignment::Center2d`]) and supervises the heatmap and the 2D box head only.
//!
//! Coordinates: a pixel `u` of the network input lies at `u / 4` on the stride-4 output; an object's peak cell
//! is `floor(u / 4)` and the offset head predicts the remaining fraction. Everything here is host-side f64
//! geometry turned into f32 target values; [`crate::loss::DetectionTargets`] makes the tensors.

use ba2det_geom::{Box2d, Box3d, PinholeCamera, pose::wrap_angle};
use nalgebra::Point2;

use crate::config::{DetectorConfig, OUTPUT_STRIDE};
use crate::head::ORIENTATION_BINS;

/// How well the heading of a 3D label is known.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Heading {
    /// The heading is known (ground truth, or a tracked moving object): ordinary orientation loss.
    #[default]
    Known,
    /// The heading is known only modulo π (a pseudo label from a static cluster): the orientation loss takes
    /// the better of θ and θ + π.
    ModuloPi,
}

/// One labelled object of one image, in the network-input image (pixels) and its camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectLabel {
    /// Class index into [`DetectorConfig::classes`].
    pub class: usize,
    /// 2D box in network-input pixels.
    pub box2d: Box2d,
    /// 3D box in the camera frame, when the object has a 3D label.
    pub box3d: Option<Box3d>,
    /// How well the heading is known (only used with a 3D box).
    pub heading: Heading,
}

impl ObjectLabel {
    /// Whether the object carries a 3D label.
    pub fn has_3d(&self) -> bool {
        self.box3d.is_some()
    }
}

/// Where an object was assigned on the heatmap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Assignment {
    /// At the projected 3D centre; every head is supervised.
    Center3d,
    /// At the 2D box centre of a truncated object whose projected 3D centre lies outside the image; every head
    /// is supervised, the offset reaching out of the image.
    Truncated3d,
    /// At the 2D box centre; heatmap and 2D box heads only.
    Center2d,
}

impl Assignment {
    /// Whether the 3D heads (offset, depth, dimensions, orientation) are supervised.
    pub fn supervises_3d(self) -> bool {
        matches!(self, Self::Center3d | Self::Truncated3d)
    }
}

/// Largest offset, in output cells along either axis, from a truncated object's 2D box centre to its projected
/// 3D centre for which it is still given 3D targets (half the default 96-cell output width): beyond it the
/// centre is so far outside the image that the object's visible part says little about it.
pub const MAX_TRUNCATED_OFFSET: f64 = 48.0;

/// Regression targets of one object at its peak cell.
#[derive(Debug, Clone, PartialEq)]
pub struct EncodedObject {
    /// Class index.
    pub class: usize,
    /// Peak cell (x, y) on the output map.
    pub cell: [usize; 2],
    /// Where the object was assigned.
    pub assignment: Assignment,
    /// Heading knowledge (meaningful for [`Assignment::Center3d`]).
    pub heading: Heading,
    /// Distances from the cell to the left, top, right, bottom sides, stride units.
    pub box2d: [f32; 4],
    /// Offset (x, y) from the cell to the projected 3D centre, stride units (zero for 2D-only).
    pub offset: [f32; 2],
    /// Camera-frame z of the 3D box centre, metres (zero for 2D-only).
    pub depth: f32,
    /// `ln(size / prior)` for height, width, length (zero for 2D-only).
    pub log_dimensions: [f32; 3],
    /// Observation angle α, radians (zero for 2D-only).
    pub alpha: f32,
}

/// All targets of one image.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageTargets {
    /// Output width.
    pub width: usize,
    /// Output height.
    pub height: usize,
    /// Number of classes.
    pub classes: usize,
    /// `[classes, height, width]` row-major Gaussian heatmap, peaks exactly 1.
    pub heatmap: Vec<f32>,
    /// Objects with regression targets (at most [`DetectorConfig::max_objects`], distinct cells).
    pub objects: Vec<EncodedObject>,
}

/// The centre angle of orientation bin `b` (0, π/2, π, −π/2).
pub fn bin_center(bin: usize) -> f64 {
    wrap_angle(bin as f64 * std::f64::consts::FRAC_PI_2)
}

/// The bin of α and the in-bin residual `α − centre` (in [−π/4, π/4]).
pub fn alpha_to_bin(alpha: f64) -> (usize, f64) {
    let k = (wrap_angle(alpha) / std::f64::consts::FRAC_PI_2).round() as i64;
    let bin = k.rem_euclid(ORIENTATION_BINS as i64) as usize;
    (bin, wrap_angle(alpha - bin_center(bin)))
}

/// CenterNet's Gaussian radius for a box of `height`×`width` output cells (IoU ≥ `min_overlap` corners).
pub fn gaussian_radius(height: f64, width: f64, min_overlap: f64) -> f64 {
    let (h, w, mo) = (height, width, min_overlap);
    let solve = |a: f64, b: f64, c: f64| (b + (b * b - 4.0 * a * c).max(0.0).sqrt()) / 2.0;
    let r1 = solve(1.0, h + w, w * h * (1.0 - mo) / (1.0 + mo));
    let r2 = solve(4.0, 2.0 * (h + w), (1.0 - mo) * w * h);
    let r3 = solve(4.0 * mo, -2.0 * mo * (h + w), (mo - 1.0) * w * h);
    r1.min(r2).min(r3)
}

/// Minimum IoU the Gaussian radius keeps (CenterNet's 0.7).
pub const GAUSSIAN_MIN_OVERLAP: f64 = 0.7;

/// Encodes the labels of one image.
///
/// `camera` is the camera of the network input (intrinsics already scaled to the input size). Labels whose
/// class is out of range or whose clipped 2D box is empty are skipped. When two objects fall on one cell, the
/// one with the larger 2D box keeps the regression targets; both paint the heatmap.
pub fn encode_targets(
    config: &DetectorConfig,
    camera: &PinholeCamera,
    labels: &[ObjectLabel],
) -> ImageTargets {
    let (w, h, classes) = (
        config.output_width(),
        config.output_height(),
        config.num_classes(),
    );
    let s = OUTPUT_STRIDE as f64;
    let mut heatmap = vec![0.0f32; classes * w * h];
    let mut order: Vec<&ObjectLabel> = labels.iter().filter(|l| l.class < classes).collect();
    order.sort_by(|a, b| b.box2d.area().total_cmp(&a.box2d.area()));
    let mut taken = vec![false; w * h];
    let mut objects = Vec::new();
    for label in order {
        let Some(b) = label
            .box2d
            .clipped(config.input_width as u32, config.input_height as u32)
        else {
            continue;
        };
        let b2 = Point2::new(b.center().x / s, b.center().y / s);
        // The projected 3D centre (output cells) of a 3D label, and where the object is assigned.
        let projected = label.box3d.as_ref().and_then(|b3| {
            let p = camera.project(&b3.center())?;
            Some((Point2::new(p.x / s, p.y / s), b3))
        });
        let (point, assignment) = match projected {
            Some((p, _)) if p.x >= 0.0 && p.y >= 0.0 && p.x < w as f64 && p.y < h as f64 => {
                (p, Assignment::Center3d)
            }
            Some((p, _))
                if config.truncated_3d
                    && (p.x - b2.x).abs() <= MAX_TRUNCATED_OFFSET
                    && (p.y - b2.y).abs() <= MAX_TRUNCATED_OFFSET =>
            {
                (b2, Assignment::Truncated3d)
            }
            _ => (b2, Assignment::Center2d),
        };
        let cx = (point.x.floor().max(0.0) as usize).min(w - 1);
        let cy = (point.y.floor().max(0.0) as usize).min(h - 1);
        let radius = gaussian_radius(b.height() / s, b.width() / s, GAUSSIAN_MIN_OVERLAP).max(0.0) as i64;
        draw_gaussian(
            &mut heatmap[label.class * w * h..(label.class + 1) * w * h],
            w,
            h,
            cx,
            cy,
            radius,
        );
        if taken[cy * w + cx] || objects.len() >= config.max_objects {
            continue;
        }
        taken[cy * w + cx] = true;
        let (fx, fy) = (cx as f64, cy as f64);
        let box2d = [fx - b.x1 / s, fy - b.y1 / s, b.x2 / s - fx, b.y2 / s - fy].map(|v| v as f32);
        let mut encoded = EncodedObject {
            class: label.class,
            cell: [cx, cy],
            assignment,
            heading: label.heading,
            box2d,
            offset: [0.0; 2],
            depth: 0.0,
            log_dimensions: [0.0; 3],
            alpha: 0.0,
        };
        if let (Some((centre, b3)), true) = (projected, assignment.supervises_3d()) {
            let prior = config.classes[label.class].prior_hwl;
            let d = b3.dimensions;
            encoded.offset = [(centre.x - fx) as f32, (centre.y - fy) as f32];
            encoded.depth = b3.center().z as f32;
            encoded.log_dimensions = [
                (d.height / prior[0]).ln() as f32,
                (d.width / prior[1]).ln() as f32,
                (d.length / prior[2]).ln() as f32,
            ];
            encoded.alpha = b3.alpha() as f32;
        }
        objects.push(encoded);
    }
    ImageTargets {
        width: w,
        height: h,
        classes,
        heatmap,
        objects,
    }
}

/// Paints `max(existing, gaussian)` around `(cx, cy)`; the centre gets exactly 1.
fn draw_gaussian(map: &mut [f32], w: usize, h: usize, cx: usize, cy: usize, radius: i64) {
    let sigma = (2 * radius + 1) as f64 / 6.0;
    for dy in -radius..=radius {
        for dx in -radius..=radius {
            let (x, y) = (cx as i64 + dx, cy as i64 + dy);
            if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                continue;
            }
            let g = (-((dx * dx + dy * dy) as f64) / (2.0 * sigma * sigma)).exp() as f32;
            let v = &mut map[y as usize * w + x as usize];
            *v = v.max(g);
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use ba2det_geom::{Dimensions, Intrinsics};
    use nalgebra::Point3;
    use std::f64::consts::FRAC_PI_2;

    pub(crate) fn camera() -> PinholeCamera {
        PinholeCamera::new(
            Intrinsics {
                fx: 200.0,
                fy: 200.0,
                cx: 191.5,
                cy: 63.5,
            },
            384,
            128,
        )
    }

    #[test]
    fn alpha_bins_cover_the_circle_and_residuals_stay_in_a_quarter() {
        for i in 0..200 {
            let alpha = -3.1 + i as f64 * 0.031;
            let (bin, r) = alpha_to_bin(alpha);
            assert!(
                r.abs() <= std::f64::consts::FRAC_PI_4 + 1e-9,
                "alpha {alpha}: bin {bin} residual {r}"
            );
            assert!(ba2det_geom::pose::angle_distance(bin_center(bin) + r, alpha) < 1e-9);
        }
        assert_eq!(alpha_to_bin(0.1).0, 0);
        assert_eq!(alpha_to_bin(1.6).0, 1);
        assert_eq!(alpha_to_bin(3.1).0, 2);
        assert_eq!(alpha_to_bin(-1.5).0, 3);
    }

    #[test]
    fn a_3d_object_is_assigned_at_its_projected_centre_and_a_2d_one_at_its_box_centre() {
        let config = DetectorConfig::default();
        let cam = camera();
        let b3 = Box3d::new(Point3::new(2.0, 1.5, 15.0), Dimensions::new(1.5, 1.6, 3.9), 0.3);
        let b2 = b3.project_to_image(&cam).unwrap();
        let labels = [
            ObjectLabel {
                class: 0,
                box2d: b2,
                box3d: Some(b3),
                heading: Heading::Known,
            },
            ObjectLabel {
                class: 0,
                box2d: Box2d::new(20.0, 40.0, 60.0, 70.0),
                box3d: None,
                heading: Heading::Known,
            },
        ];
        let t = encode_targets(&config, &cam, &labels);
        assert_eq!(t.objects.len(), 2);
        let o3 = t
            .objects
            .iter()
            .find(|o| o.assignment == Assignment::Center3d)
            .unwrap();
        let p = cam.project(&b3.center()).unwrap();
        assert_eq!(o3.cell, [(p.x / 4.0) as usize, (p.y / 4.0) as usize]);
        let o2 = t
            .objects
            .iter()
            .find(|o| o.assignment == Assignment::Center2d)
            .unwrap();
        assert_eq!(o2.cell, [10, 13]);
        // Both peaks are exactly 1 on the heatmap: the 2D-only object is not background.
        for o in &t.objects {
            assert_eq!(t.heatmap[o.cell[1] * t.width + o.cell[0]], 1.0, "{o:?}");
        }
    }

    #[test]
    fn a_truncated_car_is_assigned_at_its_2d_centre_with_3d_targets_reaching_out_of_the_image() {
        let cam = camera();
        // A car whose centre projects left of the image (u ≈ −21 px) but whose rear is seen.
        let b3 = Box3d::new(
            Point3::new(-8.5, 1.6, 8.0),
            Dimensions::new(1.5, 1.7, 4.1),
            FRAC_PI_2,
        );
        let label = ObjectLabel {
            class: 0,
            box2d: b3.project_to_image(&cam).unwrap(),
            box3d: Some(b3),
            heading: Heading::Known,
        };
        let p = cam.project(&b3.center()).unwrap();
        assert!(p.x < 0.0, "{p}");

        let config = DetectorConfig::default();
        let t = encode_targets(&config, &cam, std::slice::from_ref(&label));
        let o = &t.objects[0];
        assert_eq!(o.assignment, Assignment::Truncated3d);
        assert!(o.assignment.supervises_3d());
        let c = label.box2d.clipped(384, 128).unwrap().center();
        assert_eq!(o.cell, [(c.x / 4.0) as usize, (c.y / 4.0) as usize]);
        // The offset leads from the cell to the projected centre outside the image.
        let (ux, uy) = (
            (o.cell[0] as f64 + o.offset[0] as f64) * 4.0,
            (o.cell[1] as f64 + o.offset[1] as f64) * 4.0,
        );
        assert!(
            (ux - p.x).abs() < 1e-3 && (uy - p.y).abs() < 1e-3,
            "{ux} {uy} vs {p}"
        );
        assert_eq!(o.depth, 8.0);
        assert!((o.alpha as f64 - b3.alpha()).abs() < 1e-6);
        assert_eq!(t.heatmap[o.cell[1] * t.width + o.cell[0]], 1.0);

        // Without `truncated_3d` the same car trains the 2D heads only.
        let config = DetectorConfig {
            truncated_3d: false,
            ..DetectorConfig::default()
        };
        let t = encode_targets(&config, &cam, std::slice::from_ref(&label));
        assert_eq!(t.objects[0].assignment, Assignment::Center2d);
        assert!(!t.objects[0].assignment.supervises_3d());
        assert_eq!((t.objects[0].depth, t.objects[0].offset), (0.0, [0.0, 0.0]));
    }

    #[test]
    fn a_3d_centre_far_outside_the_image_falls_back_to_the_2d_centre() {
        let config = DetectorConfig::default();
        let cam = camera();
        // The centre projects ≈ 610 px left of the image, more than MAX_TRUNCATED_OFFSET cells from the box.
        let b3 = Box3d::new(Point3::new(-40.0, 1.5, 10.0), Dimensions::new(1.5, 1.6, 3.9), 0.0);
        let label = ObjectLabel {
            class: 0,
            box2d: Box2d::new(0.0, 50.0, 30.0, 90.0),
            box3d: Some(b3),
            heading: Heading::Known,
        };
        let t = encode_targets(&config, &cam, &[label]);
        assert_eq!(t.objects[0].assignment, Assignment::Center2d);
    }
}
