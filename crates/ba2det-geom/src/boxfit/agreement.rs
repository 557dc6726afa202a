//! How well a 3D box explains the 2D boxes it was fitted for: the box projected into every frame that saw the
//! object, compared with the annotated 2D box there.
//!
//! A 3D pseudo box is only as good as its agreement with the 2D boxes, the one supervision the method has. The
//! measure needs no 3D ground truth, so it can gate box fits and learned completions alike. Frames whose 2D box
//! touches the image border are skipped (the annotation shows only the visible part of a truncated object), and
//! both summaries over the remaining frames — the median, and the mean without the worst quarter — ignore the
//! few where the object was partly occluded. [`refine_to_boxes`] moves a box's side faces to agree better.

use serde::{Deserialize, Serialize};

use crate::pose::CameraFromCamera;
use crate::{Box2d, Box3d, Cabin, Reconstruction};

/// Settings of [`box_agreement`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AgreementConfig {
    /// A 2D box nearer than this to the image border is truncated and not scored, pixels.
    pub border_margin_px: f64,
    /// Fewer scored frames than this give no verdict.
    pub min_frames: usize,
    /// The trimmed mean leaves out this lowest-agreeing fraction of the frames (views where the object was
    /// partly occluded, so that its annotated box shows only a part of it).
    pub trim_fraction: f64,
    /// The annotated box of an unoccluded object is this fraction (width, height) of its 3D box's projection;
    /// the projection is scaled about its centre by it before comparing. Real KITTI: 1.007 / 1.002 (so 1, 1);
    /// the synthetic renderer: 0.966 / 0.936 (its cars are rounder than their boxes). Measured with
    /// `cargo run --release -p ba2det-pipeline --example box_projection_bias -- DATA_ROOT`.
    pub silhouette_scale: [f64; 2],
    /// Edge errors up to this many pixels between the (scaled) projection and the 2D box cost nothing in the
    /// verdict of [`box_agreement`] ([`crate::Box2d::iou_with_tolerance`]): annotated and detected boxes are
    /// looser and noisier than the projection of a 3D box, and at 20–40 px wide a 5 px error alone would take a
    /// good fit below the completeness gate. [`refine_to_boxes`] still searches on the plain IoU. 0: the plain
    /// IoU (projected synthetic boxes).
    pub edge_tolerance_px: f64,
    /// The vehicle outline projected instead of the plain box ([`crate::Box3d::outline_points`]): the body's
    /// clearance above the road, metres, and the tyres' inset from the box ends, fraction of the length. `[0, 0]`
    /// (the default) projects the box. The synthetic renderer's cars: `[0.17, 0.19]`; real cars are similar
    /// (0.15–0.2 m, overhangs 17–22 % of the length). With the outline, what is left of the silhouette ratio is
    /// the rounding of the body, about the same in width and height.
    pub outline: [f64; 2],
    /// The vehicle's cabin in the outline ([`crate::Cabin`]): where the body ends and how long and wide the roof
    /// is. The default is the box's top. The synthetic renderer's cars: [`crate::Cabin::RENDERED_CAR`], with which
    /// the silhouette ratio is 1 (the shape, not a ratio, explains why a car seen close and at an angle fills its
    /// box differently from one seen far and end-on).
    pub cabin: Cabin,
    /// The annotated box's edges lie this many pixels inside the (scaled) projection's: 0.5 for boxes of
    /// inclusive pixel indices around a rasterised silhouette (a pixel counts when its centre is covered, so the
    /// outermost covered centres lie half a pixel inside the outline on average), as the synthetic renderer's
    /// are. 0 (the default) compares the projection as it is.
    pub edge_inset_px: f64,
}

impl Default for AgreementConfig {
    /// 3 px from the border (annotations of truncated objects end at the border), at least 3 frames, the worst
    /// quarter of the frames left out of the trimmed mean, projections compared as they are (real KITTI).
    fn default() -> Self {
        Self {
            border_margin_px: 3.0,
            min_frames: 3,
            trim_fraction: 0.25,
            silhouette_scale: [1.0, 1.0],
            edge_tolerance_px: 0.0,
            outline: [0.0, 0.0],
            cabin: Cabin::default(),
            edge_inset_px: 0.0,
        }
    }
}

impl AgreementConfig {
    /// Checks that every number is finite and in range.
    ///
    /// # Errors
    /// [`crate::GeometryError::Invalid`] naming the first bad field and its value.
    pub fn validate(&self) -> Result<(), crate::GeometryError> {
        let checks = [
            (
                "agreement border_margin_px (≥ 0)",
                self.border_margin_px,
                self.border_margin_px >= 0.0,
            ),
            (
                "agreement trim_fraction (in [0, 0.9])",
                self.trim_fraction,
                (0.0..=0.9).contains(&self.trim_fraction),
            ),
            (
                "agreement silhouette_scale width (in (0, 2])",
                self.silhouette_scale[0],
                self.silhouette_scale[0] > 0.0 && self.silhouette_scale[0] <= 2.0,
            ),
            (
                "agreement silhouette_scale height (in (0, 2])",
                self.silhouette_scale[1],
                self.silhouette_scale[1] > 0.0 && self.silhouette_scale[1] <= 2.0,
            ),
            (
                "agreement edge_tolerance_px (in [0, 50])",
                self.edge_tolerance_px,
                (0.0..=50.0).contains(&self.edge_tolerance_px),
            ),
            (
                "agreement outline clearance (in [0, 1] m)",
                self.outline[0],
                (0.0..=1.0).contains(&self.outline[0]),
            ),
            (
                "agreement outline wheel inset (in [0, 0.5))",
                self.outline[1],
                (0.0..0.5).contains(&self.outline[1]),
            ),
            (
                "agreement cabin belt (in [0, 1])",
                self.cabin.belt,
                (0.0..=1.0).contains(&self.cabin.belt),
            ),
            (
                "agreement cabin front (in [0, 1))",
                self.cabin.front,
                (0.0..1.0).contains(&self.cabin.front),
            ),
            (
                "agreement cabin rear (in [0, 1))",
                self.cabin.rear,
                (0.0..1.0).contains(&self.cabin.rear),
            ),
            (
                "agreement cabin front + rear (< 1)",
                self.cabin.front + self.cabin.rear,
                self.cabin.front + self.cabin.rear < 1.0,
            ),
            (
                "agreement cabin body_side_inset_m (in [0, 1] m)",
                self.cabin.body_side_inset_m,
                (0.0..=1.0).contains(&self.cabin.body_side_inset_m),
            ),
            (
                "agreement cabin roof_side_inset_m (in [0, 1] m)",
                self.cabin.roof_side_inset_m,
                (0.0..=1.0).contains(&self.cabin.roof_side_inset_m),
            ),
            (
                "agreement edge_inset_px (in [0, 5])",
                self.edge_inset_px,
                (0.0..=5.0).contains(&self.edge_inset_px),
            ),
        ];
        first_invalid(&checks)
    }
}

impl RefineConfig {
    /// Checks that every number is finite and in range.
    ///
    /// # Errors
    /// [`crate::GeometryError::Invalid`] naming the first bad field and its value.
    pub fn validate(&self) -> Result<(), crate::GeometryError> {
        let checks = [
            (
                "refine min_view_span_deg (≥ 0)",
                self.min_view_span_deg,
                self.min_view_span_deg >= 0.0,
            ),
            (
                "refine max_shift_m (≥ 0)",
                self.max_shift_m,
                self.max_shift_m >= 0.0,
            ),
            ("refine step_m (> 0)", self.step_m, self.step_m > 0.0),
            (
                "refine min_inside_fraction (in [0, 1])",
                self.min_inside_fraction,
                (0.0..=1.0).contains(&self.min_inside_fraction),
            ),
            ("refine min_gain (≥ 0)", self.min_gain, self.min_gain >= 0.0),
            (
                "refine keep_above (in [0, 1])",
                self.keep_above,
                (0.0..=1.0).contains(&self.keep_above),
            ),
        ];
        first_invalid(&checks)
    }
}

/// The first `(what, value, in range)` check that fails (or has a non-finite value), as an error.
pub(crate) fn first_invalid(checks: &[(&'static str, f64, bool)]) -> Result<(), crate::GeometryError> {
    match checks.iter().find(|(_, v, ok)| !(v.is_finite() && *ok)) {
        Some((what, v, _)) => Err(crate::GeometryError::Invalid {
            what,
            value: format!("{v}"),
        }),
        None => Ok(()),
    }
}

/// The agreement of one 3D box with an object's 2D boxes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoxAgreement {
    /// Frames scored (registered, not truncated).
    pub frames: usize,
    /// Median 2D IoU between the projected 3D box and the annotated box over those frames; `None` with fewer
    /// than [`AgreementConfig::min_frames`].
    pub median_iou: Option<f64>,
    /// Mean of the same IoUs without the lowest [`AgreementConfig::trim_fraction`]; `None` likewise.
    pub trimmed_mean_iou: Option<f64>,
}

/// Projects `box_in_world` into each frame of `boxes` (`(frame index, annotated 2D box)`) and compares it with
/// the annotated box; see the module docs.
///
/// The reconstruction's world frame is y-down like a camera frame, so its camera-from-world poses move boxes.
pub fn box_agreement(
    box_in_world: &Box3d,
    reconstruction: &Reconstruction,
    boxes: impl IntoIterator<Item = (usize, Box2d)>,
    config: &AgreementConfig,
) -> BoxAgreement {
    let scored = ScoredFrames::new(reconstruction, boxes, config);
    let ious = scored.ious(box_in_world);
    let enough = ious.len() >= config.min_frames.max(1);
    let n = ious.len();
    let median_iou = enough.then(|| {
        if n % 2 == 1 {
            ious[n / 2]
        } else {
            0.5 * (ious[n / 2 - 1] + ious[n / 2])
        }
    });
    BoxAgreement {
        frames: n,
        median_iou,
        trimmed_mean_iou: enough.then(|| trimmed_mean(&ious, config.trim_fraction)),
    }
}

/// Settings of [`refine_to_boxes`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineConfig {
    /// Whether box fitting refines its boxes at all.
    pub enabled: bool,
    /// Only objects seen over at least this span of bearings are refined, degrees: from a narrow range of
    /// views the 2D boxes cannot tell a face's depth, and moving faces along the rays makes things worse.
    pub min_view_span_deg: f64,
    /// How far each face may move from where the points put it, metres.
    pub max_shift_m: f64,
    /// Step of the search, metres.
    pub step_m: f64,
    /// Coordinate-descent sweeps over the four side faces (each alone, and opposite pairs together).
    pub sweeps: usize,
    /// At least this fraction of the cluster's points must stay inside the refined box (0.2 m margin).
    pub min_inside_fraction: f64,
    /// The refined box replaces the fitted one only when it raises the objective by at least this much: the
    /// projection of a box is a little larger than the silhouette of a real car, so small gains come from
    /// shrinking good boxes, large ones from moving misplaced faces.
    pub min_gain: f64,
    /// A box that already agrees at least this well is left as it is (its faces are where the points put
    /// them; what is left is mostly the difference between a car's silhouette and its box). The price: a box
    /// misplaced by a metre can agree this well too (0.78 in the unit test) and is then not corrected; 1 refines
    /// every box.
    pub keep_above: f64,
}

impl Default for RefineConfig {
    /// Objects seen over ≥ 30°, faces moving up to 1.5 m in 5 cm steps, up to 10 sweeps, 70 % of the points kept
    /// inside, a gain of ≥ 0.05 needed, boxes already agreeing ≥ 0.7 left alone: refinement helps boxes seen
    /// over a wide angle and hurts those seen over a narrow one, and without `keep_above` it shrinks good
    /// complete boxes towards the cars' silhouettes. Chosen with ba2det-pipeline's `examples/pseudo_synth`
    /// (`--diag` prints each object); the measurements are in the README ("How the defaults were chosen").
    fn default() -> Self {
        Self {
            enabled: true,
            min_view_span_deg: 30.0,
            max_shift_m: 1.5,
            step_m: 0.05,
            sweeps: 10,
            min_inside_fraction: 0.7,
            min_gain: MIN_GAIN,
            keep_above: 0.7,
        }
    }
}

const MIN_GAIN: f64 = 0.05;

/// The box an annotation of the silhouette whose outline projects to `projection` should have: scaled about its
/// centre by `scale` (width, height), then `inset_px` taken off every edge (never past the centre).
pub(crate) fn silhouette_box(projection: &Box2d, scale: [f64; 2], inset_px: f64) -> Box2d {
    let c = projection.center();
    let hw = (0.5 * scale[0] * projection.width() - inset_px).max(0.0);
    let hh = (0.5 * scale[1] * projection.height() - inset_px).max(0.0);
    Box2d::new(c.x - hw, c.y - hh, c.x + hw, c.y + hh)
}

/// The frames a box is scored in: camera poses and annotated boxes of the untruncated, registered frames.
struct ScoredFrames<'a> {
    reconstruction: &'a Reconstruction,
    frames: Vec<(CameraFromCamera, Box2d)>,
    silhouette_scale: [f64; 2],
    edge_tolerance_px: f64,
    outline: [f64; 2],
    cabin: Cabin,
    edge_inset_px: f64,
}

impl<'a> ScoredFrames<'a> {
    fn new(
        reconstruction: &'a Reconstruction,
        boxes: impl IntoIterator<Item = (usize, Box2d)>,
        config: &AgreementConfig,
    ) -> Self {
        let border_margin_px = config.border_margin_px;
        let camera = &reconstruction.camera;
        let (width, height) = (f64::from(camera.width), f64::from(camera.height));
        let m = border_margin_px;
        let frames = boxes
            .into_iter()
            .filter(|(_, b)| !b.touches_border(width, height, m))
            .filter_map(|(frame, b)| Some((reconstruction.camera_from_world(frame)?.relabel(), b)))
            .collect();
        Self {
            reconstruction,
            frames,
            silhouette_scale: config.silhouette_scale,
            edge_tolerance_px: config.edge_tolerance_px,
            outline: config.outline,
            cabin: config.cabin,
            edge_inset_px: config.edge_inset_px,
        }
    }

    /// Per-frame IoU of the projected box with the annotated one, ascending.
    fn ious(&self, box_in_world: &Box3d) -> Vec<f64> {
        let camera = &self.reconstruction.camera;
        let mut ious: Vec<f64> = self
            .frames
            .iter()
            .map(|(camera_from_world, annotated)| {
                box_in_world
                    .transformed(camera_from_world)
                    .project_outline_to_image(camera, self.outline[0], self.outline[1], &self.cabin)
                    .map_or(0.0, |p| {
                        silhouette_box(&p, self.silhouette_scale, self.edge_inset_px)
                            .iou_with_tolerance(annotated, self.edge_tolerance_px)
                    })
            })
            .collect();
        ious.sort_by(f64::total_cmp);
        ious
    }

    /// Mean IoU over the frames, leaving out the lowest `trim` fraction.
    fn trimmed_mean(&self, box_in_world: &Box3d, trim: f64) -> f64 {
        trimmed_mean(&self.ious(box_in_world), trim)
    }
}

/// Mean of ascending `values` without their lowest `trim` fraction; 0 when empty.
fn trimmed_mean(values: &[f64], trim: f64) -> f64 {
    let skip = ((values.len() as f64) * trim.clamp(0.0, 0.9)).floor() as usize;
    let kept = &values[skip.min(values.len())..];
    if kept.is_empty() {
        0.0
    } else {
        kept.iter().sum::<f64>() / kept.len() as f64
    }
}

/// Moves the four side faces of `box_in_world` so that its projections agree best with the annotated 2D boxes
/// (the trimmed mean IoU of [`box_agreement`], coordinate descent over single faces and opposite pairs), keeping the length and width within `size_range`
/// (`(min, max)` of each) and most of `points` inside. Yaw, height and the bottom stay as fitted.
///
/// Returns the refined box and its objective, or `None` when fewer than `agreement.min_frames` frames can be
/// scored. The input box is returned unchanged when no move raises the objective by
/// [`RefineConfig::min_gain`].
pub fn refine_to_boxes(
    box_in_world: &Box3d,
    reconstruction: &Reconstruction,
    boxes: impl IntoIterator<Item = (usize, Box2d)>,
    points: &[nalgebra::Point3<f64>],
    size_range: ((f64, f64), (f64, f64)),
    agreement: &AgreementConfig,
    config: &RefineConfig,
) -> Option<(Box3d, f64)> {
    // The search compares candidate boxes by the plain IoU: within an edge tolerance the objective is flat, and
    // a face moving along the viewing rays (metres for a pixel) would slide there for free.
    let plain = AgreementConfig {
        edge_tolerance_px: 0.0,
        ..agreement.clone()
    };
    let scored = ScoredFrames::new(reconstruction, boxes, &plain);
    if scored.frames.len() < agreement.min_frames.max(1) {
        return None;
    }
    let ((min_length, max_length), (min_width, max_width)) = size_range;
    let heading = box_in_world.heading();
    let side = crate::pose::rotation_about_y(box_in_world.yaw) * nalgebra::Vector3::z();
    let d = box_in_world.dimensions;
    // Face offsets from the original bottom centre: [rear, front] along the heading, [right, left] across.
    let original = [-0.5 * d.length, 0.5 * d.length, -0.5 * d.width, 0.5 * d.width];
    let make = |faces: &[f64; 4]| {
        let center = box_in_world.bottom_center
            + heading * (0.5 * (faces[0] + faces[1]))
            + side * (0.5 * (faces[2] + faces[3]));
        Box3d::new(
            center,
            crate::Dimensions::new(d.height, faces[3] - faces[2], faces[1] - faces[0]),
            box_in_world.yaw,
        )
    };
    let inside_needed = (config.min_inside_fraction * points.len() as f64).ceil() as usize;
    let feasible = |faces: &[f64; 4]| {
        let (length, width) = (faces[1] - faces[0], faces[3] - faces[2]);
        if length < min_length - 1e-9 || length > max_length + 1e-9 {
            return false;
        }
        if width < min_width - 1e-9 || width > max_width + 1e-9 {
            return false;
        }
        let candidate = make(faces);
        points.iter().filter(|p| candidate.contains(p, 0.2)).count() >= inside_needed
    };
    let mut faces = original;
    let initial = scored.trimmed_mean(&make(&faces), agreement.trim_fraction);
    if initial >= config.keep_above {
        return Some((*box_in_world, initial));
    }
    let mut best = initial;
    let steps = (config.max_shift_m / config.step_m.max(1e-3)).round() as i64;
    // Moves: each face alone, then each pair of opposite faces together (a shift of the box, which a single face
    // cannot make without passing through worse boxes when size and position trade off in the projections).
    const MOVES: [&[usize]; 6] = [&[0], &[1], &[2], &[3], &[0, 1], &[2, 3]];
    let clamp = |v: f64, face: usize| {
        v.clamp(
            original[face] - config.max_shift_m,
            original[face] + config.max_shift_m,
        )
    };
    for _ in 0..config.sweeps {
        let mut moved = false;
        for faces_moved in MOVES {
            let mut best_faces = faces;
            for k in -steps..=steps {
                if k == 0 {
                    continue;
                }
                let mut candidate = faces;
                for &face in faces_moved {
                    candidate[face] = clamp(faces[face] + k as f64 * config.step_m, face);
                }
                if candidate == faces || !feasible(&candidate) {
                    continue;
                }
                let value = scored.trimmed_mean(&make(&candidate), agreement.trim_fraction);
                if value > best + 1e-9 {
                    best = value;
                    best_faces = candidate;
                }
            }
            if best_faces != faces {
                faces = best_faces;
                moved = true;
            }
        }
        if !moved {
            break;
        }
    }
    if best < initial + config.min_gain {
        return Some((*box_in_world, initial));
    }
    Some((make(&faces), best))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cluster::synthetic::kitti_like_camera;
    use crate::pose::{WorldFromCamera, rotation_about_y};
    use crate::{Dimensions, ReconstructedFrame, ScaleSource};
    use nalgebra::{Point3, Vector3};

    /// A camera driving 30 m along +z past a car parked 4 m to its right, and the car.
    fn drive_past() -> (Reconstruction, Box3d) {
        let frames = (0..30)
            .map(|index| ReconstructedFrame {
                index,
                camera_from_world: Some(
                    WorldFromCamera::from_parts(
                        rotation_about_y(0.0),
                        Vector3::new(0.0, 0.0, index as f64 * 1.0),
                    )
                    .inverse(),
                ),
            })
            .collect();
        let reconstruction = Reconstruction {
            camera: kitti_like_camera(),
            frames,
            points: Vec::new(),
            ground_plane: None,
            scale_source: ScaleSource::GivenPoses,
        };
        let car = Box3d::new(
            Point3::new(4.0, 1.65, 28.0),
            Dimensions::new(1.5, 1.7, 4.2),
            -std::f64::consts::FRAC_PI_2, // heading along +z
        );
        (reconstruction, car)
    }

    /// The car's projection in every frame that sees it: the annotated boxes of a perfect labeller.
    fn annotate(reconstruction: &Reconstruction, car: &Box3d) -> Vec<(usize, Box2d)> {
        (0..reconstruction.frames.len())
            .filter_map(|f| {
                let camera_from_world: CameraFromCamera = reconstruction.camera_from_world(f)?.relabel();
                let b = car
                    .transformed(&camera_from_world)
                    .project_to_image(&reconstruction.camera)?;
                Some((f, b))
            })
            .collect()
    }

    /// Points on the car's near side face and rear face (what a camera passing on its left sees).
    fn surface_points(car: &Box3d) -> Vec<Point3<f64>> {
        let heading = car.heading();
        let side = rotation_about_y(car.yaw) * Vector3::z();
        let d = car.dimensions;
        let mut points = Vec::new();
        for i in 0..20 {
            for j in 0..4 {
                let along = -0.5 * d.length + d.length * (i as f64 + 0.5) / 20.0;
                let up = -0.2 - 0.3 * j as f64;
                let toward_camera = if side.x < 0.0 { 0.5 } else { -0.5 } * d.width;
                points.push(car.bottom_center + heading * along + side * toward_camera + Vector3::y() * up);
            }
        }
        points
    }

    #[test]
    fn the_defaults_are_valid_and_bad_values_are_named() {
        assert!(AgreementConfig::default().validate().is_ok());
        assert!(RefineConfig::default().validate().is_ok());
        let bad = AgreementConfig {
            silhouette_scale: [-1.0, 1.0],
            ..AgreementConfig::default()
        };
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains("silhouette_scale") && e.contains("-1"), "{e}");
        let bad = RefineConfig {
            step_m: 0.0,
            ..RefineConfig::default()
        };
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains("step_m"), "{e}");
        let bad = RefineConfig {
            keep_above: f64::NAN,
            ..RefineConfig::default()
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn with_an_edge_tolerance_loose_2d_boxes_still_agree_with_the_true_box_and_a_shifted_one_does_not() {
        let (reconstruction, car) = drive_past();
        // Annotated boxes 5 px looser on every side than the projection, as an annotator draws them.
        let loose: Vec<(usize, Box2d)> = annotate(&reconstruction, &car)
            .into_iter()
            .map(|(f, b)| (f, Box2d::new(b.x1 - 5.0, b.y1 - 5.0, b.x2 + 5.0, b.y2 + 5.0)))
            .collect();
        let strict = AgreementConfig::default();
        let tolerant = AgreementConfig {
            edge_tolerance_px: 5.0,
            ..AgreementConfig::default()
        };
        let agreement = |b: &Box3d, config: &AgreementConfig| {
            box_agreement(b, &reconstruction, loose.clone(), config)
                .trimmed_mean_iou
                .unwrap()
        };
        let (plain, forgiving) = (agreement(&car, &strict), agreement(&car, &tolerant));
        assert!(
            plain < 0.95,
            "no tolerance: the loose boxes cost agreement ({plain:.3})"
        );
        assert!(forgiving > 0.999, "5 px tolerance: {forgiving:.3}");
        let shifted = Box3d {
            bottom_center: car.bottom_center - car.heading() * 1.5,
            ..car
        };
        let off = agreement(&shifted, &tolerant);
        assert!(off < forgiving - 0.1, "shifted {off:.3} vs true {forgiving:.3}");
        let bad = AgreementConfig {
            edge_tolerance_px: -1.0,
            ..AgreementConfig::default()
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("edge_tolerance_px")
        );
    }

    #[test]
    fn the_true_box_agrees_fully_and_a_shifted_one_less() {
        let (reconstruction, car) = drive_past();
        let annotated = annotate(&reconstruction, &car);
        let config = AgreementConfig::default();
        let truth = box_agreement(&car, &reconstruction, annotated.clone(), &config);
        assert!(truth.frames >= config.min_frames, "{truth:?}");
        assert!(truth.median_iou.is_some_and(|v| v > 0.999), "{truth:?}");
        assert!(truth.trimmed_mean_iou.is_some_and(|v| v > 0.999), "{truth:?}");
        let shifted = Box3d {
            bottom_center: car.bottom_center - car.heading() * 1.5,
            ..car
        };
        let off = box_agreement(&shifted, &reconstruction, annotated, &config);
        let (t, o) = (truth.trimmed_mean_iou.unwrap(), off.trimmed_mean_iou.unwrap());
        assert!(o < t - 0.1, "shifted {o:.3} vs true {t:.3}");
    }

    #[test]
    fn truncated_boxes_are_not_scored_and_too_few_frames_give_no_verdict() {
        let (reconstruction, car) = drive_past();
        let annotated = annotate(&reconstruction, &car);
        let (width, height) = (
            f64::from(reconstruction.camera.width),
            f64::from(reconstruction.camera.height),
        );
        let truncated = annotated
            .iter()
            .filter(|(_, b)| b.x1 < 3.0 || b.y1 < 3.0 || b.x2 > width - 3.0 || b.y2 > height - 3.0)
            .count();
        assert!(
            truncated > 0,
            "the drive should cut the car at the border in some frames"
        );
        let config = AgreementConfig::default();
        let a = box_agreement(&car, &reconstruction, annotated.clone(), &config);
        assert_eq!(a.frames, annotated.len() - truncated);
        let few = box_agreement(&car, &reconstruction, annotated.into_iter().take(0), &config);
        assert_eq!(
            (few.frames, few.median_iou, few.trimmed_mean_iou),
            (0, None, None)
        );
    }

    #[test]
    fn the_silhouette_scale_makes_a_smaller_annotation_agree() {
        let (reconstruction, car) = drive_past();
        let shrunk: Vec<(usize, Box2d)> = annotate(&reconstruction, &car)
            .into_iter()
            .map(|(f, b)| {
                let c = b.center();
                let (hw, hh) = (0.45 * b.width(), 0.45 * b.height());
                (f, Box2d::new(c.x - hw, c.y - hh, c.x + hw, c.y + hh))
            })
            .collect();
        let plain = AgreementConfig::default();
        let scaled = AgreementConfig {
            silhouette_scale: [0.9, 0.9],
            ..plain.clone()
        };
        let a = box_agreement(&car, &reconstruction, shrunk.clone(), &plain)
            .median_iou
            .unwrap();
        let b = box_agreement(&car, &reconstruction, shrunk, &scaled)
            .median_iou
            .unwrap();
        assert!(a < 0.85 && b > 0.999, "unscaled {a:.3}, scaled {b:.3}");
    }

    #[test]
    fn refinement_moves_a_misplaced_face_back_to_where_the_boxes_put_it() {
        let (reconstruction, car) = drive_past();
        let annotated = annotate(&reconstruction, &car);
        // Points on the true car plus a trail of drifted points 0.3–2.5 m behind its rear, as KLT leaves them.
        let mut points = surface_points(&car);
        let rear = car.bottom_center - car.heading() * (0.5 * car.dimensions.length);
        for k in 0..12 {
            points.push(rear - car.heading() * (0.3 + 0.2 * k as f64) + Vector3::new(-0.8, -0.5, 0.0));
        }
        // The fit the trail drags back: 1.2 m behind, 0.6 m too short.
        let dragged = Box3d {
            bottom_center: car.bottom_center - car.heading() * 1.2,
            dimensions: Dimensions::new(1.5, 1.7, 3.6),
            ..car
        };
        let before = crate::iou::bev_iou(&dragged, &car);
        // With perfect annotations this box still agrees 0.78, above the default `keep_above` (0.7, set for the
        // renderer's silhouettes): by default it is left alone, the trade-off that setting makes.
        let (kept, initial) = refine_to_boxes(
            &dragged,
            &reconstruction,
            annotated.clone(),
            &points,
            ((3.2, 5.2), (1.4, 2.0)),
            &AgreementConfig::default(),
            &RefineConfig::default(),
        )
        .unwrap();
        assert!(
            kept == dragged && initial >= 0.7,
            "initial agreement {initial:.3}"
        );
        let (refined, objective) = refine_to_boxes(
            &dragged,
            &reconstruction,
            annotated,
            &points,
            ((3.2, 5.2), (1.4, 2.0)),
            &AgreementConfig::default(),
            &RefineConfig {
                keep_above: 1.0,
                ..RefineConfig::default()
            },
        )
        .unwrap();
        let after = crate::iou::bev_iou(&refined, &car);
        assert!(before < 0.6, "start BEV IoU {before:.3}");
        assert!(
            after > 0.85,
            "BEV IoU {before:.3} → {after:.3}, objective {objective:.3}: {refined:?}"
        );
        let centre_error = (refined.bottom_center - car.bottom_center).norm();
        assert!(centre_error < 0.2, "centre error {centre_error:.3} m");
    }

    #[test]
    fn refinement_keeps_a_good_box_and_respects_the_size_range() {
        let (reconstruction, car) = drive_past();
        let annotated = annotate(&reconstruction, &car);
        let points = surface_points(&car);
        let (kept, _) = refine_to_boxes(
            &car,
            &reconstruction,
            annotated.clone(),
            &points,
            ((3.2, 5.2), (1.4, 2.0)),
            &AgreementConfig::default(),
            &RefineConfig::default(),
        )
        .unwrap();
        assert_eq!(kept, car, "a box that already agrees must not move");
        // A size range that excludes the true length: the refined length stays inside it.
        let short = Box3d {
            dimensions: Dimensions::new(1.5, 1.7, 3.4),
            ..car
        };
        let (refined, _) = refine_to_boxes(
            &short,
            &reconstruction,
            annotated,
            &points,
            ((3.2, 3.8), (1.4, 2.0)),
            &AgreementConfig::default(),
            &RefineConfig {
                min_inside_fraction: 0.0,
                ..RefineConfig::default()
            },
        )
        .unwrap();
        assert!(
            refined.dimensions.length <= 3.8 + 1e-9,
            "length {:.3}",
            refined.dimensions.length
        );
    }
}
