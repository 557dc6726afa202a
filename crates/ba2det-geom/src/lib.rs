//! # ba2det-geom
//!
//! The geometry of ba2det, in `f64` throughout: pinhole cameras, typed rigid transforms, KITTI-convention 3D
//! boxes and their exact overlaps, and (in later modules) structure-from-motion, bundle adjustment, point
//! clustering, box fitting and 3D tracking. This crate has no deep-learning dependency.
//!
//! ## Conventions
//! - Frames are right-handed and metric. The camera frame is KITTI's rectified reference camera: x right,
//!   y down, z forward. Transforms are named `b_from_a` ([`pose`]).
//! - 3D boxes ([`Box3d`]) carry the KITTI label fields: bottom-centre location, (h, w, l), yaw `ry` about y.
//! - Pixels are continuous coordinates with pixel centres on integers ([`camera`]).
//!
//! ```
//! use ba2det_geom::{Box3d, Dimensions, iou::bev_iou};
//! use nalgebra::Point3;
//!
//! let a = Box3d::new(Point3::new(0.0, 1.6, 20.0), Dimensions::new(1.5, 1.6, 3.9), 0.0);
//! let mut b = a;
//! b.yaw += std::f64::consts::PI; // the same box seen as heading the other way
//! assert!((bev_iou(&a, &b) - 1.0).abs() < 1e-9);
//! ```

#![deny(missing_docs)]

pub mod align;
pub mod assignment;
pub mod ba;
pub mod box2d;
pub mod box3d;
pub mod boxfit;
pub mod camera;
pub mod cluster;
pub mod contact;
mod error;
pub mod ground;
pub mod iou;
pub mod object_ba;
pub mod polygon;
pub mod pose;
pub mod reconstruction;
pub mod sfm;
pub mod track2d;
pub mod track3d;
pub mod triangulation;

pub use box2d::Box2d;
pub use box3d::{Box3d, Cabin, Dimensions, alpha_from_yaw, yaw_from_alpha};
pub use camera::{Intrinsics, KITTI_HEIGHT, KITTI_INTRINSICS, KITTI_WIDTH, PinholeCamera};
pub use error::GeometryError;
pub use object_ba::{ObjectBaConfig, ObjectBaResult, ObjectTrack, refine_object_track};
pub use pose::{
    Camera, CameraFromCamera, CameraFromObject, CameraFromWorld, Object, Pose, World, WorldFromCamera,
    WorldFromObject,
};
pub use reconstruction::{
    Plane, PointObservation, PointStatus, ReconstructedFrame, Reconstruction, ScaleSource, ScenePoint,
};
pub use track3d::{Detection3d, TrackedBox, Tracker3d, Tracker3dConfig};
