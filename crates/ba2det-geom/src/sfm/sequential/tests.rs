//! Tests of the sequential reconstruction on synthetic textures: skip reasons, featureless splits, box lookup.

use nalgebra::{Point2, Rotation3, Vector3};

use super::*;
use crate::sfm::config::PoseMode;
use crate::sfm::report::{SfmOutcome, SkipReason, SplitReason};
use crate::sfm::tracker::GrayImage;
use crate::{Intrinsics, PinholeCamera, Reconstruction, WorldFromCamera};

fn camera() -> PinholeCamera {
    PinholeCamera::new(
        Intrinsics {
            fx: 300.0,
            fy: 300.0,
            cx: 160.0,
            cy: 100.0,
        },
        320,
        200,
    )
}

fn texture(dx: f64) -> Vec<u8> {
    let (w, h) = (320usize, 200usize);
    let mut out = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let (u, v) = (x as f64 - dx, y as f64);
            let cell = ((u / 16.0).floor() as i64 * 7919 + (v / 16.0).floor() as i64 * 104_729) & 0xff;
            let s = (u * 0.31).sin() * (v * 0.23).cos() * 40.0 + cell as f64 * 0.6;
            out[y * w + x] = (s + 100.0).clamp(0.0, 255.0) as u8;
        }
    }
    out
}

fn run(frames: &[Vec<u8>], config: SfmConfig, poses: Option<&[WorldFromCamera]>) -> SfmOutcome {
    let mut sfm = SequentialSfm::new(camera(), config);
    for (i, f) in frames.iter().enumerate() {
        let pose = poses.map(|p| p[i]);
        sfm.add_frame(GrayImage::new(320, 200, f).unwrap(), &[], pose)
            .unwrap();
    }
    sfm.finish()
}

#[test]
fn a_camera_that_does_not_move_is_skipped_with_no_ego_motion() {
    let frames = vec![texture(0.0); 6];
    let outcome = run(&frames, SfmConfig::default(), None);
    assert!(
        matches!(outcome, SfmOutcome::Skipped(SkipReason::NoEgoMotion { .. })),
        "{outcome:?}"
    );
}

#[test]
fn given_poses_that_do_not_move_are_skipped_with_no_ego_motion() {
    let frames = vec![texture(0.0); 4];
    let poses = vec![WorldFromCamera::identity(); 4];
    let config = SfmConfig {
        pose_mode: PoseMode::Given,
        ..SfmConfig::default()
    };
    let outcome = run(&frames, config, Some(&poses));
    assert!(
        matches!(outcome, SfmOutcome::Skipped(SkipReason::NoEgoMotion { .. })),
        "{outcome:?}"
    );
}

#[test]
fn featureless_frames_are_skipped_with_too_few_features() {
    let frames = vec![vec![128u8; 320 * 200]; 4];
    let outcome = run(&frames, SfmConfig::default(), None);
    assert!(
        matches!(
            outcome,
            SfmOutcome::Skipped(SkipReason::TooFewFeatures { frame: 0, .. })
        ),
        "{outcome:?}"
    );
}

#[test]
fn blank_frames_in_the_middle_split_the_sequence_into_typed_segments() {
    // A fronto-parallel texture 10 m ahead, the camera moving 0.2 m left per frame (6 px of image shift),
    // poses given; frames 5 and 6 are uniform grey.
    let n = 12;
    let frames: Vec<Vec<u8>> = (0..n)
        .map(|i| {
            if i == 5 || i == 6 {
                vec![128u8; 320 * 200]
            } else {
                texture(6.0 * i as f64)
            }
        })
        .collect();
    let poses: Vec<WorldFromCamera> = (0..n)
        .map(|i| WorldFromCamera::from_parts(Rotation3::identity(), Vector3::new(-0.2 * i as f64, 0.0, 0.0)))
        .collect();
    let config = SfmConfig {
        pose_mode: PoseMode::Given,
        ..SfmConfig::default()
    };
    let SfmOutcome::Reconstructed(result) = run(&frames, config, Some(&poses)) else {
        panic!("a sequence with two good segments was skipped");
    };
    let segments = &result.stats.segments;
    let ranges: Vec<(usize, usize, bool)> = segments
        .iter()
        .map(|s| (s.first_frame, s.end_frame, s.skipped.is_some()))
        .collect();
    assert_eq!(
        ranges,
        vec![(0, 5, false), (5, 7, true), (7, 12, false)],
        "{segments:?}"
    );
    assert!(
        matches!(
            segments[0].ended_by,
            Some(SplitReason::Featureless {
                first: 5,
                last: 6,
                ..
            })
        ),
        "{:?}",
        segments[0].ended_by
    );
    assert!(matches!(
        segments[1].skipped,
        Some(SkipReason::TooFewFeatures { frame: 5, .. })
    ));
    assert_eq!(segments.iter().filter(|s| s.main).count(), 1);
    assert_eq!(result.other_segments.len(), 1);
    let recon = &result.reconstruction;
    assert_eq!(recon.frames.len(), n);
    assert_eq!(result.stats.frames, n);
    let main = segments.iter().find(|s| s.main).unwrap();
    for f in &recon.frames {
        let inside = f.index >= main.first_frame && f.index < main.end_frame;
        assert_eq!(
            f.camera_from_world.is_some(),
            inside,
            "frame {} in main {main:?}",
            f.index
        );
    }
    assert!(
        !recon.points.is_empty(),
        "no point triangulated in the main segment"
    );
    let other = &result.other_segments[0].reconstruction;
    assert_eq!(other.frames.len(), n);
    let frame_range = |r: &Reconstruction| {
        let f: Vec<usize> = r
            .points
            .iter()
            .flat_map(|p| p.observations.iter().map(|o| o.frame))
            .collect();
        (f.iter().min().copied(), f.iter().max().copied())
    };
    let (lo, hi) = frame_range(other);
    let other_segment = segments.iter().find(|s| !s.main && s.skipped.is_none()).unwrap();
    assert!(
        lo.is_none_or(|lo| lo >= other_segment.first_frame)
            && hi.is_none_or(|hi| hi < other_segment.end_frame),
        "observations of the other segment in frames {lo:?}..={hi:?}, segment {other_segment:?}"
    );
}

#[test]
fn a_single_frame_is_too_few() {
    let outcome = run(&[texture(0.0)], SfmConfig::default(), None);
    assert!(
        matches!(
            outcome,
            SfmOutcome::Skipped(SkipReason::TooFewFrames { frames: 1, .. })
        ),
        "{outcome:?}"
    );
}

#[test]
fn missing_poses_in_the_given_mode_are_reported() {
    let frames = [texture(0.0), texture(2.0), texture(4.0)];
    let mut sfm = SequentialSfm::new(
        camera(),
        SfmConfig {
            pose_mode: PoseMode::Given,
            ..SfmConfig::default()
        },
    );
    for (i, f) in frames.iter().enumerate() {
        let pose = (i == 0).then(WorldFromCamera::identity);
        sfm.add_frame(GrayImage::new(320, 200, f).unwrap(), &[], pose)
            .unwrap();
    }
    assert!(matches!(
        sfm.finish(),
        SfmOutcome::Skipped(SkipReason::MissingPoses { frame: 1 })
    ));
}

#[test]
fn a_frame_of_the_wrong_size_is_an_error() {
    let mut sfm = SequentialSfm::new(camera(), SfmConfig::default());
    let data = vec![0u8; 64 * 64];
    assert!(
        sfm.add_frame(GrayImage::new(64, 64, &data).unwrap(), &[], None)
            .is_err()
    );
}

#[test]
fn the_nearest_box_wins_where_boxes_overlap() {
    let boxes = [
        Box2d::new(0.0, 0.0, 100.0, 80.0),
        Box2d::new(50.0, 20.0, 150.0, 120.0),
    ];
    assert_eq!(box_index_of(&boxes, &Point2::new(60.0, 50.0)), Some(1));
    assert_eq!(box_index_of(&boxes, &Point2::new(10.0, 10.0)), Some(0));
    assert_eq!(box_index_of(&boxes, &Point2::new(200.0, 10.0)), None);
}

/// The fronto-parallel texture 10 m ahead seen by a camera moving 0.2 m left per frame (6 px of image shift),
/// standing still in frames 5 to 9.
fn stop_and_go_frames() -> Vec<Vec<u8>> {
    (0..16)
        .map(|i| {
            let moved = if i < 5 {
                i
            } else if i < 10 {
                5
            } else {
                i - 4
            };
            texture(6.0 * moved as f64)
        })
        .collect()
}

#[test]
fn frames_where_the_camera_stands_still_keep_the_previous_pose_in_one_segment() {
    let SfmOutcome::Reconstructed(result) = run(&stop_and_go_frames(), SfmConfig::default(), None) else {
        panic!("the stop-and-go sequence was skipped");
    };
    let stats = &result.stats;
    assert_eq!(stats.registered, 16, "{stats:?}");
    assert_eq!(stats.segments.len(), 1, "{:?}", stats.segments);
    assert_eq!(stats.stationary_frames, 4, "{stats:?}");
    let frames = &result.reconstruction.frames;
    let centre = |f: usize| frames[f].camera_from_world.unwrap().inverse().translation();
    for f in 6..10 {
        assert!(
            (centre(f) - centre(5)).norm() < 1e-12,
            "frame {f} at {:?}, frame 5 at {:?}",
            centre(f),
            centre(5)
        );
    }
    // Motion resumes: frame 12 is two steps of 6 px further, as far from frame 10 as frame 2 from frame 0.
    let step = (centre(12) - centre(10)).norm();
    let before = (centre(2) - centre(0)).norm();
    assert!(
        (step - before).abs() < 0.05 * before,
        "two steps after the stop {step}, before it {before}"
    );
}

#[test]
fn an_invalid_setting_skips_the_sequence_naming_the_field() {
    let config = SfmConfig {
        init_min_parallax_px: f64::NAN,
        ..SfmConfig::default()
    };
    let outcome = run(&stop_and_go_frames()[..4], config, None);
    let SfmOutcome::Skipped(SkipReason::InvalidInput { detail }) = outcome else {
        panic!("{outcome:?}");
    };
    assert!(detail.contains("init_min_parallax_px"), "{detail}");
    let config = SfmConfig {
        box_track_min_views: 1,
        ..SfmConfig::default()
    };
    let error = config.validate().unwrap_err().to_string();
    assert!(error.contains("box_track_min_views"), "{error}");
}

#[test]
fn box_tracks_on_the_static_scene_join_pose_estimation_and_a_patch_moving_with_the_camera_does_not() {
    // The texture slides 6 px per frame (static scene, camera moving); columns 240..300 show a texture that stays
    // put in the image (an object moving with the camera). Box 0 covers static scene, box 1 the moving patch.
    let still = texture(0.0);
    let frames: Vec<Vec<u8>> = (0..10)
        .map(|i| {
            let mut f = texture(6.0 * i as f64);
            for y in 0..200 {
                f[y * 320 + 240..y * 320 + 300].copy_from_slice(&still[y * 320 + 240..y * 320 + 300]);
            }
            f
        })
        .collect();
    let boxes = [
        Box2d::new(20.0, 20.0, 80.0, 180.0),
        Box2d::new(236.0, 0.0, 304.0, 199.0),
    ];
    // A 320 × 200 image has about a hundred cells of the detection grid outside the boxes.
    let config = SfmConfig {
        box_tracks: crate::sfm::BoxTrackPolicy::Verified,
        init_min_inliers: 40,
        ..SfmConfig::default()
    };
    let mut sfm = SequentialSfm::new(camera(), config);
    for f in &frames {
        sfm.add_frame(GrayImage::new(320, 200, f).unwrap(), &boxes, None)
            .unwrap();
    }
    let SfmOutcome::Reconstructed(result) = sfm.finish() else {
        panic!("skipped");
    };
    let stats = &result.stats;
    assert_eq!(stats.registered, 10, "{stats:?}");
    assert!(stats.box_tracks.pose_points >= 20, "{:?}", stats.box_tracks);
    // Tracks on the patch stay put in the image: none of them may become a static point (box 1's 4 px margins
    // show the sliding scene, whose tracks there are static and move).
    let static_on_patch = result
        .reconstruction
        .points
        .iter()
        .filter(|p| p.status != crate::PointStatus::Dynamic)
        .filter(|p| p.observations.iter().any(|o| o.box_index == Some(1)))
        .filter(|p| {
            let xs = p.observations.iter().map(|o| o.pixel.x);
            xs.clone().fold(f64::MIN, f64::max) - xs.fold(f64::MAX, f64::min) < 3.0
        })
        .count();
    assert_eq!(static_on_patch, 0, "{:?}", stats.box_tracks);
}
