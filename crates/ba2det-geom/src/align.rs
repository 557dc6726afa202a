//! Similarity (7-DoF, Umeyama) alignment of two point sets and the absolute trajectory error after it.

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::GeometryError;

/// `target ≈ scale · rotation · source + translation`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Similarity {
    /// Rotation.
    pub rotation: Rotation3<f64>,
    /// Translation.
    pub translation: Vector3<f64>,
    /// Scale factor.
    pub scale: f64,
}

impl Similarity {
    /// Applies the similarity to a point.
    pub fn transform_point(&self, p: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.scale * (self.rotation * p.coords) + self.translation)
    }
}

/// Least-squares similarity mapping `source` onto `target` (Umeyama 1991).
///
/// # Errors
/// [`GeometryError::Degenerate`] with fewer than three pairs, different lengths, or all source points equal.
pub fn umeyama(
    source: &[Point3<f64>],
    target: &[Point3<f64>],
    with_scale: bool,
) -> Result<Similarity, GeometryError> {
    if source.len() != target.len() || source.len() < 3 {
        return Err(GeometryError::Degenerate {
            reason: format!(
                "umeyama needs ≥ 3 pairs of equal length, got {} and {}",
                source.len(),
                target.len()
            ),
        });
    }
    let n = source.len() as f64;
    let mean = |ps: &[Point3<f64>]| ps.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let (ms, mt) = (mean(source), mean(target));
    let mut cov = Matrix3::zeros();
    let mut var_s = 0.0;
    for (s, t) in source.iter().zip(target) {
        let (ds, dt) = (s.coords - ms, t.coords - mt);
        cov += dt * ds.transpose();
        var_s += ds.norm_squared();
    }
    cov /= n;
    var_s /= n;
    if var_s < 1e-18 {
        return Err(GeometryError::Degenerate {
            reason: "source points coincide".into(),
        });
    }
    let svd = cov.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(GeometryError::Degenerate {
            reason: "SVD failed".into(),
        });
    };
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * v_t;
    let scale = if with_scale {
        (svd.singular_values.component_mul(&d.diagonal())).sum() / var_s
    } else {
        1.0
    };
    let rotation = Rotation3::from_matrix_unchecked(r);
    let translation = mt - scale * (rotation * ms);
    Ok(Similarity {
        rotation,
        translation,
        scale,
    })
}

/// Absolute trajectory error after alignment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryError {
    /// The alignment found.
    pub alignment: Similarity,
    /// RMSE of the aligned positions, metres.
    pub rmse: f64,
    /// Largest aligned position error, metres.
    pub max: f64,
    /// Length of the target path, metres.
    pub path_length: f64,
}

impl TrajectoryError {
    /// RMSE as a percentage of the path length.
    pub fn percent_of_path(&self) -> f64 {
        100.0 * self.rmse / self.path_length.max(1e-12)
    }
}

/// Aligns `estimated` camera centres to `reference` ones (similarity when `with_scale`, else rigid) and reports
/// the residual error.
///
/// # Errors
/// As [`umeyama`].
pub fn trajectory_error(
    estimated: &[Point3<f64>],
    reference: &[Point3<f64>],
    with_scale: bool,
) -> Result<TrajectoryError, GeometryError> {
    let alignment = umeyama(estimated, reference, with_scale)?;
    let errors: Vec<f64> = estimated
        .iter()
        .zip(reference)
        .map(|(e, r)| (alignment.transform_point(e) - r).norm())
        .collect();
    let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let max = errors.iter().copied().fold(0.0, f64::max);
    let path_length = reference.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    Ok(TrajectoryError {
        alignment,
        rmse,
        max,
        path_length,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn umeyama_recovers_a_known_similarity() {
        let truth = Similarity {
            rotation: Rotation3::from_scaled_axis(Vector3::new(0.2, -0.5, 0.1)),
            translation: Vector3::new(1.0, -2.0, 3.0),
            scale: 2.5,
        };
        let src: Vec<Point3<f64>> = (0..20)
            .map(|i| Point3::new((i as f64).sin() * 3.0, i as f64 * 0.1, (i as f64 * 0.7).cos()))
            .collect();
        let dst: Vec<Point3<f64>> = src.iter().map(|p| truth.transform_point(p)).collect();
        let s = umeyama(&src, &dst, true).unwrap();
        assert!((s.scale - 2.5).abs() < 1e-9, "scale {}", s.scale);
        let diff = (s.rotation.matrix() - truth.rotation.matrix()).norm();
        assert!(diff < 1e-9, "rotation differs by {diff} (Frobenius)");
        assert!((s.translation - truth.translation).norm() < 1e-9);
        let ate = trajectory_error(&src, &dst, true).unwrap();
        assert!(ate.rmse < 1e-9, "rmse {}", ate.rmse);
    }

    #[test]
    fn too_few_points_are_refused() {
        let p = [Point3::origin(), Point3::new(1.0, 0.0, 0.0)];
        assert!(umeyama(&p, &p, true).is_err());
    }
}
