//! Ground-contact candidates: a 3D box for a 2D-boxed object from its 2D boxes, the road plane and the class size
//! prior alone — no point of the object is needed.
//!
//! Monocular scale comes from the ground: the bottom edge of an object's 2D box lies on the road, so with the
//! camera poses and the fitted road plane of a reconstruction its distance is fixed in metres, and the box's width
//! and height then constrain its size and heading. One object seen in several frames is fitted over its whole
//! track:
//!
//! ```text
//!  2D boxes of a track ─ bottom edges on the road plane ─ initial positions
//!      │
//!      ├─ static model: one box (x, z, yaw, size) projecting onto every 2D box       (4 yaw starts, robust LM)
//!      │     agrees with the 2D boxes (trimmed mean IoU ≥ static_min_agreement) ─▶ ContactMotion::Static
//!      │
//!      └─ otherwise the moving model: one pose per frame + one size, with a constant-velocity / turn-rate
//!         prior (no turning while standing) and no sideways slip (the car moves along its heading); boxes
//!         standing across the trajectory's own direction of travel are refitted along it ─▶ ContactMotion::Moving
//!            (heading from motion once the track travelled min_heading_travel_m)
//! ```
//!
//! A track none of whose boxes shows where it meets the road (every bottom hidden, occluded or at the border)
//! rests on the size prior for its distance: its static box must agree better (`hidden_bottom_min_agreement`)
//! and may not need the class's largest length, and it gets no trajectory. Either model is also checked against
//! the boxes the 2D IoU leaves out (cut off by the image border, or where the box reaches behind the camera): one
//! that lies mostly beside them, as seen from the camera, in more than `max_contradicted_share` of the frames is
//! rejected (a car beside the ego car that drives along with it, cut off while both drive).
//!
//! The decision is made per track, not per frame: a track whose boxes one static box explains is static; a
//! moving object gets a smooth, metric trajectory. Edges touching the image border (truncated), edges inside the
//! box of a nearer object of the same frame ([`hidden_edges`]: parked cars in a row hide each other's bottom and
//! sides) and the side edges of boxes marked occluded only bound the projection from inside (the projection must
//! cover them); the size prior is a soft residual in log space, clamped to the prior's range.
//!
//! Assumptions: the reconstruction is metric (given poses or the camera-height scale), its world frame is y-down
//! like a camera frame, and objects stand upright on a locally flat road.
//!
//! Split: [`config`] (settings), `problem.rs` (the residuals and their Levenberg–Marquardt solver), [`fit`] (the
//! two models and the decision).

pub mod config;
pub mod fit;
mod problem;

pub use config::{ContactConfig, PointLoss};
pub use fit::{ContactFit, ContactMotion, ContactObservation, ContactRejection, fit_track, hidden_edges};

#[cfg(test)]
mod tests;
