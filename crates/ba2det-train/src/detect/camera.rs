//! The camera assumed for an image that comes without calibration.

use ba2det_geom::{Intrinsics, PinholeCamera};

/// KITTI's focal length at its 1242-pixel width, pixels; used when an image comes without calibration.
pub const KITTI_FOCAL_AT_1242: f64 = ba2det_geom::KITTI_INTRINSICS.fx;

/// A KITTI-like camera for a `width`×`height` image: focal length [`KITTI_FOCAL_AT_1242`] scaled to the image
/// width (square pixels), principal point at the image centre.
pub fn default_camera(width: u32, height: u32) -> PinholeCamera {
    let f = KITTI_FOCAL_AT_1242 * width as f64 / 1242.0;
    let k = Intrinsics {
        fx: f,
        fy: f,
        cx: (width as f64 - 1.0) / 2.0,
        cy: (height as f64 - 1.0) / 2.0,
    };
    PinholeCamera::new(k, width, height)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_camera_is_kittis_at_kittis_width_and_scales_with_the_width() {
        let kitti = default_camera(1242, 375);
        assert_eq!((kitti.width, kitti.height), (1242, 375));
        assert_eq!(kitti.intrinsics.fx, KITTI_FOCAL_AT_1242);
        assert_eq!(kitti.intrinsics.fy, KITTI_FOCAL_AT_1242);
        assert_eq!((kitti.intrinsics.cx, kitti.intrinsics.cy), (620.5, 187.0));
        let half = default_camera(621, 188);
        assert!(
            (half.intrinsics.fx - KITTI_FOCAL_AT_1242 / 2.0).abs() < 1e-12,
            "fx {} at half the width",
            half.intrinsics.fx
        );
        assert_eq!((half.intrinsics.cx, half.intrinsics.cy), (310.0, 93.5));
    }
}
