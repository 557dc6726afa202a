//! Settings of the ground-contact candidates ([`super::fit_track`]).

use serde::{Deserialize, Serialize};

use crate::GeometryError;

/// Settings of [`super::fit_track`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ContactConfig {
    /// Whether candidates are computed at all.
    pub enabled: bool,
    /// Whether complete box fits get a candidate too, which replaces the fitted box when it agrees with the 2D
    /// boxes by at least [`Self::complete_margin`] more (the `gba` stage decides): in parked rows seen end-on
    /// the points of a passed car can make a "complete" cluster a metre off, where its 2D boxes still place it.
    pub challenge_complete: bool,
    /// How much better (trimmed mean 2D IoU of the projections) a candidate must agree with the 2D boxes than a
    /// complete box fit to replace it.
    pub complete_margin: f64,
    /// Fewer usable 2D boxes (registered frame, at least `min_box_height_px` tall) than this give no candidate.
    pub min_boxes: usize,
    /// Fewer 2D boxes that show the whole object (not marked occluded, no edge hidden by a nearer object or at
    /// the image border) than this give no candidate: boxes that only bound the object leave it undetermined.
    pub min_clear_boxes: usize,
    /// An object with at least this many cluster points needs no unoccluded box (its points hold the box).
    pub min_points_for_occluded: usize,
    /// Whether a box the annotation marks fully visible (KITTI occlusion level 0) keeps all four edges even where
    /// they lie inside the box of a nearer object ([`super::hidden_edges`]): two boxes overlap where the objects'
    /// outlines do not (a car in the next lane beside the van ahead), and an edge taken for hidden only bounds the
    /// projection, which leaves the box free to grow and turn there. Off by default: the label format for one's
    /// own boxes (README, "Run on your own video") writes 0 for every box, and on rendered jams it bought recall
    /// at the cost of precision (README, "How the defaults were chosen"). Turn it on for annotations whose
    /// occlusion field was filled in (KITTI's own).
    pub visible_flag_clears_edges: bool,
    /// Whether a box marked occluded (KITTI occlusion level 1 or 2) whose one side edge lies inside the box of a
    /// nearer object ([`super::hidden_edges`]) and whose other does not keeps that other edge as the object's own.
    /// Off, both side edges of an occluded box only bound the projection, which leaves a car seen as a sliver
    /// beside the car that hides it free to slide sideways. On, one occluder is assumed: where a second one with
    /// no 2D box (a pole, a wall) hides the other side too, that side is taken for the object's own.
    pub occluded_keeps_free_side: bool,
    /// Standard deviation of a cluster point's distance outside the static box's footprint, metres.
    pub point_sigma_m: f64,
    /// How a point's distance outside the footprint costs ([`PointLoss`]).
    pub point_loss: PointLoss,
    /// 2D boxes lower than this are not used, pixels.
    pub min_box_height_px: f64,
    /// Edge errors up to this many pixels cost quadratically, larger ones linearly (Huber), pixels.
    pub edge_huber_px: f64,
    /// A 2D box edge nearer than this to the image border is truncated: it only bounds the projection, pixels.
    pub border_margin_px: f64,
    /// Standard deviation of the size prior in log space (height, width, length): 0.1 ≈ 10 %.
    pub size_log_sigma: [f64; 3],
    /// A static box is kept when its trimmed mean 2D IoU with the track's boxes reaches this.
    pub static_min_agreement: f64,
    /// A moving trajectory is kept when its trimmed mean 2D IoU with the track's boxes reaches this.
    pub moving_min_agreement: f64,
    /// Whether tracks that no static box explains get the moving model.
    pub moving: bool,
    /// Frame rate of the video, frames per second (KITTI: 10).
    pub fps: f64,
    /// Standard deviation of the acceleration, m/s².
    pub accel_sigma_mps2: f64,
    /// Standard deviation of the yaw rate, rad/s, at speed (see [`Self::turn_sigma_rad_per_m`]).
    pub yaw_rate_sigma: f64,
    /// Standard deviation of the yaw change per metre travelled, rad/m: a car turns only while it moves, so the
    /// yaw rate's standard deviation is the smaller of [`Self::yaw_rate_sigma`] and this × the speed (plus
    /// 0.02 rad/s). A car queued beside the ego car that stops with it keeps the heading it drove in, where its
    /// 2D boxes alone (the same view frame after frame) would let a turned, wider box explain them as well.
    /// 0 switches it off (the yaw rate's standard deviation is [`Self::yaw_rate_sigma`] at any speed).
    pub turn_sigma_rad_per_m: f64,
    /// Standard deviation of the change of yaw rate, rad/s².
    pub yaw_accel_sigma: f64,
    /// Standard deviation of the sideways velocity (cars move along their heading), m/s.
    pub lateral_sigma_mps: f64,
    /// Standard deviation of the static model's pull towards the road direction, on `sin(yaw − road yaw)`
    /// (parked and queued cars mostly stand along the road; the 2D boxes of a car seen from behind hardly tell
    /// its yaw); 0 switches it off.
    pub road_yaw_sigma: f64,
    /// The same pull for an object none of whose boxes shows where it meets the road (every bottom edge hidden
    /// by a nearer object, occluded or at the border: a car in a parked row). Its partial boxes and points leave
    /// the yaw loose; standing along the road is then the likelier pose.
    pub hidden_road_yaw_sigma: f64,
    /// A static box across the road (yaw more than 30° off the road direction) is refitted standing along the
    /// road, and that fit is kept when its agreement with the 2D boxes is at most this much lower: a car in a
    /// parked row seen end-on shows only slivers, which a box across the road at the size prior's bounds explains
    /// as well. Likewise a moving trajectory whose boxes stand more than 30° off its own direction of travel in a
    /// fifth of its frames is refitted along it: a car queued beside the ego car is seen the same way frame after
    /// frame, and a turned, wider box explains those views as well. 0 switches both off.
    pub along_road_tolerance: f64,
    /// A moving trajectory that travelled less than this is a static object the static model could not explain:
    /// no candidate, metres.
    pub min_moving_travel_m: f64,
    /// The heading (not only the yaw modulo π) is taken from the motion once the track travelled this far, metres.
    pub min_heading_travel_m: f64,
    /// A track whose ground contacts (where the bottom edges of its unoccluded boxes meet the road, world frame)
    /// drift by more than this fraction of their distance from the camera gets no static box: the largest distance
    /// between the medians of any two runs of five consecutive contacts. A car queued ahead moves with the ego
    /// car: its boxes hardly change while the camera travels metres, which a static box far ahead can still match
    /// in most frames, those of the stop above all (README, "How the defaults were chosen"). A contact's noise
    /// grows with the distance squared; the fraction leaves room for it up to 50 m. 0 switches the test off.
    pub static_max_contact_drift: f64,
    /// Whether a box (static or moving) that needs both the largest plausible width and the largest plausible
    /// length of its class ([`crate::boxfit::ClassPrior::max`], within 1 %), or both the smallest, is rejected.
    /// Such a box is not held by one object of the class: its 2D boxes are slivers between occluders or
    /// truncated at the border and its points reach into a neighbour, or it is a car queued ahead that moves
    /// with the ego car while the camera stands (README, "How the defaults were chosen").
    pub reject_at_footprint_bound: bool,
    /// A static box none of whose 2D boxes shows where the object meets the road (every bottom edge hidden,
    /// occluded or at the border: [`super::ContactFit::ground_contacts`] 0) must agree with them at least this well,
    /// and is rejected when it needs its class's largest length (within 1 %, with
    /// [`Self::reject_at_footprint_bound`]). Its distance then rests on the top and side edges and the size prior
    /// alone, and a longer box farther or a shorter one nearer explains slivers between occluders as well. 0
    /// switches the agreement test off.
    pub hidden_bottom_min_agreement: f64,
    /// A box (static) or trajectory (moving) is rejected when, in more than this share of the track's frames, it
    /// lies mostly beside its 2D box as seen from the camera: less than half of the 2D box's horizontal angle range
    /// lies within the 3D box's. This scores the frames the trimmed 2D IoU leaves out, boxes cut off by the image
    /// border and boxes that reach behind the camera: a car that drives beside the ego car is seen whole while
    /// the ego car stands, and cut off while both drive, where a static box left behind is passed. 1 switches
    /// the test off.
    pub max_contradicted_share: f64,
    /// Trajectories faster than this anywhere are dropped, m/s.
    pub max_speed_mps: f64,
    /// Objects whose initial ground contact is farther than this are not fitted, metres.
    pub max_distance_m: f64,
    /// Levenberg–Marquardt iterations per start.
    pub max_iterations: usize,
}

/// The robust loss of a cluster point outside the static box's footprint, on its distance `r` in units of
/// [`ContactConfig::point_sigma_m`], with the scale `c` = [`ContactConfig::edge_huber_px`] (2: 0.3 m).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PointLoss {
    /// Quadratic up to `c`, then linear: every stray point keeps pulling the box towards it.
    Huber,
    /// `c²/2 · ln(1 + (r/c)²)`: a point far outside (a neighbour's, the road's behind a parked car) stops
    /// pulling. Urban 931 / 932 precision 0.847 → 0.876 (README, "How the defaults were chosen").
    Cauchy,
}

impl Default for ContactConfig {
    /// Tuned on rendered synthetic videos (seed 401, 3 × 80 frames, ba2det-train's `examples/gba_ablation`) at
    /// KITTI's frame rate: 2 px Huber, a 10 % size prior (6 % on the width), static boxes at agreement 0.7 with a
    /// pull of σ 0.2 towards the road direction, at least 3 unoccluded boxes unless 20 cluster points hold the
    /// box, moving ones at agreement 0.6 after 1 m of travel, accelerations of 2 m/s², no sideways slip beyond
    /// 0.3 m/s; the dense-traffic settings (drift, footprint bound, hidden bottoms, turning, refits) on rendered
    /// jams (README, "How the defaults were chosen").
    fn default() -> Self {
        Self {
            enabled: true,
            challenge_complete: true,
            complete_margin: 0.0,
            min_boxes: 3,
            min_clear_boxes: 3,
            min_points_for_occluded: 20,
            visible_flag_clears_edges: false,
            occluded_keeps_free_side: true,
            point_sigma_m: 0.15,
            point_loss: PointLoss::Cauchy,
            min_box_height_px: 8.0,
            edge_huber_px: 2.0,
            border_margin_px: 3.0,
            size_log_sigma: [0.1, 0.06, 0.1],
            static_min_agreement: 0.7,
            moving_min_agreement: 0.6,
            moving: true,
            fps: 10.0,
            accel_sigma_mps2: 2.0,
            yaw_rate_sigma: 0.5,
            turn_sigma_rad_per_m: 0.1,
            yaw_accel_sigma: 1.0,
            lateral_sigma_mps: 0.3,
            road_yaw_sigma: 0.2,
            hidden_road_yaw_sigma: 0.05,
            along_road_tolerance: 0.06,
            min_moving_travel_m: 1.0,
            min_heading_travel_m: 2.0,
            static_max_contact_drift: 0.3,
            reject_at_footprint_bound: true,
            hidden_bottom_min_agreement: 0.9,
            max_contradicted_share: 0.1,
            max_speed_mps: 40.0,
            max_distance_m: 80.0,
            max_iterations: 30,
        }
    }
}

impl ContactConfig {
    /// Checks that every number is finite and in range.
    ///
    /// # Errors
    /// [`GeometryError::Invalid`] naming the first bad field and its value.
    pub fn validate(&self) -> Result<(), GeometryError> {
        let positive = |v: f64| v > 0.0;
        let unit = |v: f64| (0.0..=1.0).contains(&v);
        let checks: [(&'static str, f64, bool); 26] = [
            (
                "contact point_sigma_m (> 0)",
                self.point_sigma_m,
                positive(self.point_sigma_m),
            ),
            (
                "contact road_yaw_sigma (≥ 0)",
                self.road_yaw_sigma,
                self.road_yaw_sigma >= 0.0,
            ),
            (
                "contact hidden_road_yaw_sigma (≥ 0)",
                self.hidden_road_yaw_sigma,
                self.hidden_road_yaw_sigma >= 0.0,
            ),
            (
                "contact complete_margin (in [0, 1])",
                self.complete_margin,
                unit(self.complete_margin),
            ),
            (
                "contact along_road_tolerance (in [0, 1])",
                self.along_road_tolerance,
                unit(self.along_road_tolerance),
            ),
            (
                "contact min_moving_travel_m (≥ 0)",
                self.min_moving_travel_m,
                self.min_moving_travel_m >= 0.0,
            ),
            (
                "contact min_box_height_px (≥ 0)",
                self.min_box_height_px,
                self.min_box_height_px >= 0.0,
            ),
            (
                "contact edge_huber_px (> 0)",
                self.edge_huber_px,
                positive(self.edge_huber_px),
            ),
            (
                "contact border_margin_px (≥ 0)",
                self.border_margin_px,
                self.border_margin_px >= 0.0,
            ),
            (
                "contact size_log_sigma height (> 0)",
                self.size_log_sigma[0],
                positive(self.size_log_sigma[0]),
            ),
            (
                "contact size_log_sigma width (> 0)",
                self.size_log_sigma[1],
                positive(self.size_log_sigma[1]),
            ),
            (
                "contact size_log_sigma length (> 0)",
                self.size_log_sigma[2],
                positive(self.size_log_sigma[2]),
            ),
            (
                "contact hidden_bottom_min_agreement (in [0, 1])",
                self.hidden_bottom_min_agreement,
                unit(self.hidden_bottom_min_agreement),
            ),
            (
                "contact max_contradicted_share (in [0, 1])",
                self.max_contradicted_share,
                unit(self.max_contradicted_share),
            ),
            (
                "contact static_min_agreement (in [0, 1])",
                self.static_min_agreement,
                unit(self.static_min_agreement),
            ),
            (
                "contact moving_min_agreement (in [0, 1])",
                self.moving_min_agreement,
                unit(self.moving_min_agreement),
            ),
            ("contact fps (> 0)", self.fps, positive(self.fps)),
            (
                "contact accel_sigma_mps2 (> 0)",
                self.accel_sigma_mps2,
                positive(self.accel_sigma_mps2),
            ),
            (
                "contact turn_sigma_rad_per_m (≥ 0)",
                self.turn_sigma_rad_per_m,
                self.turn_sigma_rad_per_m >= 0.0,
            ),
            (
                "contact yaw_rate_sigma (> 0)",
                self.yaw_rate_sigma,
                positive(self.yaw_rate_sigma),
            ),
            (
                "contact yaw_accel_sigma (> 0)",
                self.yaw_accel_sigma,
                positive(self.yaw_accel_sigma),
            ),
            (
                "contact lateral_sigma_mps (> 0)",
                self.lateral_sigma_mps,
                positive(self.lateral_sigma_mps),
            ),
            (
                "contact min_heading_travel_m (≥ 0)",
                self.min_heading_travel_m,
                self.min_heading_travel_m >= 0.0,
            ),
            (
                "contact static_max_contact_drift (≥ 0)",
                self.static_max_contact_drift,
                self.static_max_contact_drift >= 0.0,
            ),
            (
                "contact max_speed_mps (> 0)",
                self.max_speed_mps,
                positive(self.max_speed_mps),
            ),
            (
                "contact max_distance_m (> 0)",
                self.max_distance_m,
                positive(self.max_distance_m),
            ),
        ];
        crate::boxfit::agreement::first_invalid(&checks)
    }
}
