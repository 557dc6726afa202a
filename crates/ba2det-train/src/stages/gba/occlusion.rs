//! Training samples without 3D ground truth: the evidence of a completely seen object, made incomplete the way
//! real occlusion and distance make it.
//!
//! 1. keep a contiguous window of its frames (an object is usually hidden, or out of view, over a run of
//!    frames) — sometimes all of them;
//! 2. drop the points no kept frame observed;
//! 3. sometimes cut the object by an image border: in one kept frame, drop the points projecting beyond a
//!    vertical line through its box, and clip that box there;
//! 4. thin the points (as a farther or less textured object would give fewer) and add a little noise.

use ba2det_geom::{Box2d, PinholeCamera};
use nalgebra::Point3;
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::evidence::{ObjectEvidence, View};

/// How the evidence of complete objects is degraded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OcclusionConfig {
    /// Probability of keeping every frame (only thinning).
    pub all_frames_probability: f64,
    /// Probability of an image-border cut.
    pub border_cut_probability: f64,
    /// Fewest and most of the points kept by thinning, fractions.
    pub keep_fraction: (f64, f64),
    /// Standard deviation of the noise added to the kept points, metres.
    pub position_noise: f64,
    /// A degraded sample needs at least this many points.
    pub min_points: usize,
}

impl Default for OcclusionConfig {
    /// A fifth of the samples keep every frame, a quarter are cut by a border, 15–100 % of the points kept,
    /// 2 cm noise (on top of the reconstruction's own), at least 6 points.
    fn default() -> Self {
        Self {
            all_frames_probability: 0.2,
            border_cut_probability: 0.25,
            keep_fraction: (0.15, 1.0),
            position_noise: 0.02,
            min_points: 6,
        }
    }
}

fn gaussian(rng: &mut impl Rng) -> f64 {
    rng.sample(rand_distr::StandardNormal)
}

/// A degraded copy of `evidence` (see the module docs); `None` when too little would be left.
pub fn degrade(
    evidence: &ObjectEvidence,
    camera: &PinholeCamera,
    config: &OcclusionConfig,
    rng: &mut impl Rng,
) -> Option<ObjectEvidence> {
    let n = evidence.views.len();
    if n == 0 {
        return None;
    }
    let (start, len) = if rng.random_bool(config.all_frames_probability.clamp(0.0, 1.0)) {
        (0, n)
    } else {
        let len = rng.random_range(1..=n);
        (rng.random_range(0..=n - len), len)
    };
    let mut views: Vec<View> = evidence.views[start..start + len].to_vec();
    let kept_frames: Vec<usize> = views.iter().map(|v| v.frame).collect();
    let mut keep: Vec<bool> = evidence
        .point_frames
        .iter()
        .map(|frames| frames.iter().any(|f| kept_frames.binary_search(f).is_ok()))
        .collect();

    if rng.random_bool(config.border_cut_probability.clamp(0.0, 1.0)) {
        let k = rng.random_range(0..views.len());
        let view = views[k];
        let fraction: f64 = rng.random_range(0.3..0.8);
        let from_left = rng.random_bool(0.5);
        let b = view.bbox;
        let cut = if from_left {
            b.x1 + fraction * (b.x2 - b.x1)
        } else {
            b.x2 - fraction * (b.x2 - b.x1)
        };
        for (keep, p) in keep.iter_mut().zip(&evidence.points_in_world) {
            if !*keep {
                continue;
            }
            let in_camera = view.camera_from_world.transform_point(p);
            if let Some(pixel) = camera.project(&in_camera)
                && ((from_left && pixel.x < cut) || (!from_left && pixel.x > cut))
            {
                *keep = false;
            }
        }
        views[k].bbox = if from_left {
            Box2d::new(cut, b.y1, b.x2, b.y2)
        } else {
            Box2d::new(b.x1, b.y1, cut, b.y2)
        };
    }

    let (lo, hi) = config.keep_fraction;
    let fraction = if hi > lo { rng.random_range(lo..hi) } else { hi };
    let mut points_in_world = Vec::new();
    let mut point_frames = Vec::new();
    for ((p, frames), kept) in evidence
        .points_in_world
        .iter()
        .zip(&evidence.point_frames)
        .zip(keep)
    {
        if !kept || !rng.random_bool(fraction.clamp(0.0, 1.0)) {
            continue;
        }
        let noise = config.position_noise;
        points_in_world.push(Point3::new(
            p.x + noise * gaussian(rng),
            p.y + noise * gaussian(rng),
            p.z + noise * gaussian(rng),
        ));
        point_frames.push(
            frames
                .iter()
                .copied()
                .filter(|f| kept_frames.binary_search(f).is_ok())
                .collect(),
        );
    }
    if points_in_world.len() < config.min_points {
        return None;
    }
    Some(ObjectEvidence {
        points_in_world,
        point_frames,
        views,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stages::gba::evidence::tests::scene;
    use ba2det_geom::cluster::synthetic::kitti_like_camera;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn degraded_evidence_is_a_subset_seen_from_a_window_of_the_frames() {
        let (mut evidence, _, _) = scene(5.0, 15.0, 0.2);
        // Points seen in frames 0–1 or 4–5 only, so the frame window decides which survive.
        for (i, frames) in evidence.point_frames.iter_mut().enumerate() {
            *frames = if i % 2 == 0 { vec![0, 1] } else { vec![4, 5] };
        }
        let camera = kitti_like_camera();
        let config = OcclusionConfig {
            all_frames_probability: 0.0,
            border_cut_probability: 0.0,
            keep_fraction: (1.0, 1.0),
            position_noise: 0.0,
            min_points: 1,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut saw_partial = false;
        for _ in 0..50 {
            let Some(d) = degrade(&evidence, &camera, &config, &mut rng) else {
                continue;
            };
            let frames: Vec<usize> = d.views.iter().map(|v| v.frame).collect();
            assert!(
                frames.windows(2).all(|w| w[1] == w[0] + 1),
                "not contiguous: {frames:?}"
            );
            for (p, f) in d.points_in_world.iter().zip(&d.point_frames) {
                assert!(evidence.points_in_world.contains(p), "a new point appeared");
                assert!(
                    !f.is_empty() && f.iter().all(|x| frames.contains(x)),
                    "{f:?} vs kept {frames:?}"
                );
            }
            saw_partial |= d.points_in_world.len() < evidence.points_in_world.len();
        }
        assert!(saw_partial, "no sample lost points in 50 tries");
    }

    #[test]
    fn thinning_keeps_about_the_drawn_fraction_and_too_few_points_give_none() {
        let (evidence, _, _) = scene(5.0, 15.0, 0.2);
        let camera = kitti_like_camera();
        let config = OcclusionConfig {
            all_frames_probability: 1.0,
            border_cut_probability: 0.0,
            keep_fraction: (0.5, 0.5),
            position_noise: 0.0,
            min_points: 1,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let total: usize = (0..200)
            .filter_map(|_| degrade(&evidence, &camera, &config, &mut rng))
            .map(|d| d.points_in_world.len())
            .sum();
        let mean = total as f64 / 200.0 / evidence.points_in_world.len() as f64;
        assert!(
            (mean - 0.5).abs() < 0.05,
            "kept {mean:.3} of the points on average"
        );
        let strict = OcclusionConfig {
            min_points: 1000,
            ..config
        };
        assert!(degrade(&evidence, &camera, &strict, &mut rng).is_none());
    }
}
