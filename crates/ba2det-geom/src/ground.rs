//! The road plane: RANSAC plane fits to points below the camera, and the metric scale that puts the camera at
//! a known height above it.

use nalgebra::{Point3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::{GeometryError, Plane};

/// Settings of [`fit_plane_ransac`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlaneRansacConfig {
    /// Largest point-to-plane distance of an inlier, in the units of the points.
    pub inlier_distance: f64,
    /// RANSAC iterations.
    pub iterations: usize,
    /// Fewest inliers for a plane to be accepted.
    pub min_inliers: usize,
    /// Seed of the sampler (results are reproducible).
    pub seed: u64,
}

impl Default for PlaneRansacConfig {
    /// 5 cm inlier band for metric road points; 200 iterations.
    fn default() -> Self {
        Self {
            inlier_distance: 0.05,
            iterations: 200,
            min_inliers: 15,
            seed: 0,
        }
    }
}

/// A fitted plane and the indices of its inliers.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneFit {
    /// The plane (normal as oriented by the caller, see [`fit_plane_ransac`]).
    pub plane: Plane,
    /// Indices of the inliers in the input.
    pub inliers: Vec<usize>,
}

fn plane_through(points: &[Point3<f64>]) -> Option<Plane> {
    let n = points.len() as f64;
    let c = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let mut cov = nalgebra::Matrix3::zeros();
    for p in points {
        let d = p.coords - c;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let (i, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let normal = Unit::try_new(eig.eigenvectors.column(i).into_owned(), 1e-12)?;
    Some(Plane {
        normal,
        offset: -normal.dot(&c),
    })
}

/// Fits a plane by RANSAC over 3-point samples, refitted to its inliers by least squares. The normal is
/// oriented so that `towards` lies on its positive side.
///
/// # Errors
/// [`GeometryError::Degenerate`] when fewer than `config.min_inliers` points support any plane.
pub fn fit_plane_ransac(
    points: &[Point3<f64>],
    towards: &Point3<f64>,
    config: &PlaneRansacConfig,
) -> Result<PlaneFit, GeometryError> {
    if points.len() < config.min_inliers.max(3) {
        return Err(GeometryError::Degenerate {
            reason: format!(
                "{} candidate ground points, need {}",
                points.len(),
                config.min_inliers.max(3)
            ),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut best: Vec<usize> = Vec::new();
    for _ in 0..config.iterations {
        let s = [0, 1, 2].map(|_| points[rng.random_range(0..points.len())]);
        let Some(plane) = plane_through(&s) else { continue };
        let inliers: Vec<usize> = (0..points.len())
            .filter(|&i| plane.signed_distance(&points[i]).abs() <= config.inlier_distance)
            .collect();
        if inliers.len() > best.len() {
            best = inliers;
        }
    }
    if best.len() < config.min_inliers {
        return Err(GeometryError::Degenerate {
            reason: format!(
                "best plane has {} inliers of {}, need {}",
                best.len(),
                points.len(),
                config.min_inliers
            ),
        });
    }
    let support: Vec<Point3<f64>> = best.iter().map(|&i| points[i]).collect();
    let mut plane = plane_through(&support).ok_or_else(|| GeometryError::Degenerate {
        reason: "inliers of the ground plane are collinear".into(),
    })?;
    if plane.signed_distance(towards) < 0.0 {
        plane = Plane {
            normal: -plane.normal,
            offset: -plane.offset,
        };
    }
    let inliers = (0..points.len())
        .filter(|&i| plane.signed_distance(&points[i]).abs() <= config.inlier_distance)
        .collect();
    Ok(PlaneFit { plane, inliers })
}

/// Refits `plane` to `points` by iteratively reweighted least squares (Tukey weights, zero beyond twice
/// `inlier_distance`) with a Gaussian prior of standard deviation `roll_sigma_rad` on the plane's tilt about the
/// direction of travel: the component of its normal along `lateral` (a unit vector across the road, e.g. the
/// cameras' mean x axis). A car-mounted camera sees the road in a band a few metres wide, across which a few
/// centimetres of noise or a kerb tilt a free fit by degrees; a level-mounted camera's road has nearly no roll.
/// `inlier_distance` is also the points' standard deviation in the fit. Returns `plane` unchanged with fewer
/// than 3 weighted points; the normal keeps `plane`'s orientation.
pub fn refine_plane_with_roll_prior(
    points: &[Point3<f64>],
    plane: Plane,
    lateral: &Vector3<f64>,
    inlier_distance: f64,
    roll_sigma_rad: f64,
) -> Plane {
    let c = 2.0 * inlier_distance;
    let prior = lateral * lateral.transpose() * (inlier_distance / roll_sigma_rad).powi(2);
    let mut current = plane;
    for _ in 0..5 {
        let weights: Vec<f64> = points
            .iter()
            .map(|p| {
                let r = current.signed_distance(p) / c;
                if r.abs() < 1.0 { (1.0 - r * r).powi(2) } else { 0.0 }
            })
            .collect();
        let total: f64 = weights.iter().sum();
        if weights.iter().filter(|&&w| w > 0.0).count() < 3 || total <= 0.0 {
            return current;
        }
        let centre = points
            .iter()
            .zip(&weights)
            .fold(Vector3::zeros(), |a, (p, w)| a + p.coords * *w)
            / total;
        let mut m = prior;
        for (p, w) in points.iter().zip(&weights) {
            let d = p.coords - centre;
            m += d * d.transpose() * *w;
        }
        let eig = m.symmetric_eigen();
        let Some((i, _)) = eig
            .eigenvalues
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
        else {
            return current;
        };
        let mut normal = eig.eigenvectors.column(i).into_owned();
        if normal.dot(&plane.normal) < 0.0 {
            normal = -normal;
        }
        let Some(normal) = Unit::try_new(normal, 1e-12) else {
            return current;
        };
        current = Plane {
            normal,
            offset: -normal.dot(&centre),
        };
    }
    current
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tilted_road_is_found_among_clutter_and_the_camera_height_measured() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let normal = Unit::new_normalize(Vector3::new(0.02, -1.0, 0.03));
        // Road: normal · x + 1.65 = 0 (camera at the origin is 1.65 above it).
        let mut points = Vec::new();
        for _ in 0..300 {
            let (x, z) = (rng.random_range(-5.0..5.0), rng.random_range(4.0..30.0));
            let y = -(normal.x * x + normal.z * z + 1.65) / normal.y + rng.random_range(-0.01..0.01);
            points.push(Point3::new(x, y, z));
        }
        for _ in 0..150 {
            points.push(Point3::new(
                rng.random_range(-5.0..5.0),
                rng.random_range(-2.0..1.5),
                rng.random_range(4.0..30.0),
            ));
        }
        let fit = fit_plane_ransac(&points, &Point3::origin(), &PlaneRansacConfig::default()).unwrap();
        let height = fit.plane.signed_distance(&Point3::origin());
        assert!((height - 1.65).abs() < 0.01, "camera height {height}");
        assert!(
            fit.inliers.len() >= 300 && fit.inliers.len() < 330,
            "{} inliers",
            fit.inliers.len()
        );
    }

    #[test]
    fn the_roll_prior_levels_a_road_seen_in_a_narrow_band_but_keeps_a_real_tilt_seen_widely() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let lateral = Vector3::x();
        // A level road 1.65 m below the camera, seen ±1.5 m across, 5 cm noise, and a raised strip on one side
        // (kerb-like points 10 cm high) that tilts a free fit.
        let mut points: Vec<Point3<f64>> = (0..80)
            .map(|_| {
                let (x, z) = (rng.random_range(-1.5..1.5), rng.random_range(5.0..30.0));
                Point3::new(x, 1.65 + rng.random_range(-0.05..0.05), z)
            })
            .collect();
        points.extend(
            (0..15).map(|_| Point3::new(rng.random_range(1.0..1.5), 1.57, rng.random_range(5.0..30.0))),
        );
        let fit = fit_plane_ransac(&points, &Point3::origin(), &PlaneRansacConfig::default()).unwrap();
        let roll = |p: &Plane| p.normal.x.atan2(-p.normal.y).to_degrees().abs();
        let refined = refine_plane_with_roll_prior(&points, fit.plane, &lateral, 0.05, 0.2f64.to_radians());
        assert!(
            roll(&refined) < 0.5,
            "roll {:.2}° (RANSAC {:.2}°)",
            roll(&refined),
            roll(&fit.plane)
        );
        assert!(
            roll(&refined) < roll(&fit.plane),
            "{:.2}° vs {:.2}°",
            roll(&refined),
            roll(&fit.plane)
        );
        assert!((refined.signed_distance(&Point3::origin()) - 1.65).abs() < 0.03);
        // A road really rolled by 2°, seen 10 m across: the data outweigh the prior.
        let tilt = 2f64.to_radians();
        let wide: Vec<Point3<f64>> = (0..300)
            .map(|_| {
                let (x, z) = (rng.random_range(-5.0..5.0), rng.random_range(5.0..30.0));
                Point3::new(x, 1.65 + x * tilt.tan() + rng.random_range(-0.02..0.02), z)
            })
            .collect();
        let fit = fit_plane_ransac(&wide, &Point3::origin(), &PlaneRansacConfig::default()).unwrap();
        let refined = refine_plane_with_roll_prior(&wide, fit.plane, &lateral, 0.05, 0.2f64.to_radians());
        assert!((roll(&refined) - 2.0).abs() < 0.3, "roll {:.2}°", roll(&refined));
    }

    #[test]
    fn too_few_points_give_a_degenerate_error() {
        let pts = vec![Point3::origin(); 4];
        assert!(fit_plane_ransac(&pts, &Point3::origin(), &PlaneRansacConfig::default()).is_err());
    }
}
