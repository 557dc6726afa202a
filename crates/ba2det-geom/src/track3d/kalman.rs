//! The constant-velocity Kalman filter on one box's state.

use nalgebra::{Point3, SMatrix, SVector, Vector3};

use crate::pose::wrap_angle;
use crate::track3d::config::KalmanNoise;
use crate::{Box3d, Dimensions};

/// State dimension: `[x, y, z, yaw, l, w, h, vx, vy, vz]`.
pub const STATE_DIM: usize = 10;
/// Measurement dimension: `[x, y, z, yaw, l, w, h]`.
pub const MEASUREMENT_DIM: usize = 7;

type State = SVector<f64, STATE_DIM>;
type Covariance = SMatrix<f64, STATE_DIM, STATE_DIM>;
type Measurement = SVector<f64, MEASUREMENT_DIM>;

/// The Kalman state of one box in the world frame: its geometric centre (metres), yaw about the world y axis
/// (radians), size (metres) and centre velocity (m/s).
#[derive(Debug, Clone, PartialEq)]
pub struct BoxKalman {
    state: State,
    covariance: Covariance,
}

/// The measurement vector of a box (geometric centre, yaw, l, w, h).
fn measurement_from_box(b: &Box3d) -> Measurement {
    let c = b.center();
    let d = b.dimensions;
    Measurement::from_column_slice(&[c.x, c.y, c.z, b.yaw, d.length, d.width, d.height])
}

fn measurement_noise(noise: &KalmanNoise) -> SMatrix<f64, MEASUREMENT_DIM, MEASUREMENT_DIM> {
    let p = noise.position_std_m.powi(2);
    let s = noise.size_std_m.powi(2);
    SMatrix::<f64, MEASUREMENT_DIM, MEASUREMENT_DIM>::from_diagonal(&Measurement::from_column_slice(&[
        p,
        p,
        p,
        noise.yaw_std_rad.powi(2),
        s,
        s,
        s,
    ]))
}

impl BoxKalman {
    /// A new track from its first detection (world frame), at rest with a wide velocity prior.
    pub fn new(box_in_world: &Box3d, noise: &KalmanNoise) -> Self {
        let z = measurement_from_box(box_in_world);
        let mut state = State::zeros();
        state.fixed_rows_mut::<MEASUREMENT_DIM>(0).copy_from(&z);
        state[3] = wrap_angle(state[3]);
        let mut covariance = Covariance::zeros();
        covariance
            .fixed_view_mut::<MEASUREMENT_DIM, MEASUREMENT_DIM>(0, 0)
            .copy_from(&measurement_noise(noise));
        for i in 7..10 {
            covariance[(i, i)] = noise.initial_velocity_std.powi(2);
        }
        Self { state, covariance }
    }

    /// Moves the state `dt` seconds forward with constant velocity.
    pub fn predict(&mut self, dt: f64, noise: &KalmanNoise) {
        let mut f = Covariance::identity();
        for i in 0..3 {
            f[(i, 7 + i)] = dt;
        }
        let mut q = Covariance::zeros();
        let a2 = noise.acceleration_std.powi(2);
        for i in 0..3 {
            q[(i, i)] = a2 * dt.powi(4) / 4.0;
            q[(i, 7 + i)] = a2 * dt.powi(3) / 2.0;
            q[(7 + i, i)] = a2 * dt.powi(3) / 2.0;
            q[(7 + i, 7 + i)] = a2 * dt * dt;
        }
        q[(3, 3)] = (noise.yaw_rate_std * dt).powi(2);
        for i in 4..7 {
            q[(i, i)] = noise.size_drift_std.powi(2) * dt;
        }
        self.state = f * self.state;
        self.state[3] = wrap_angle(self.state[3]);
        self.covariance = f * self.covariance * f.transpose() + q;
    }

    /// Fuses a detection (world frame). Its yaw is first flipped by π when it differs from the predicted yaw by more
    /// than 90° (a detector's heading is often only known modulo π). Returns whether it was flipped.
    pub fn update(&mut self, box_in_world: &Box3d, noise: &KalmanNoise) -> bool {
        let mut z = measurement_from_box(box_in_world);
        let flipped = wrap_angle(z[3] - self.state[3]).abs() > std::f64::consts::FRAC_PI_2;
        if flipped {
            z[3] += std::f64::consts::PI;
        }
        let h = SMatrix::<f64, MEASUREMENT_DIM, STATE_DIM>::identity();
        let mut innovation = z - h * self.state;
        innovation[3] = wrap_angle(innovation[3]);
        let s = h * self.covariance * h.transpose() + measurement_noise(noise);
        // S is a covariance plus a positive diagonal, so it is symmetric positive definite.
        let Some(s_chol) = s.cholesky() else {
            return flipped;
        };
        let gain = self.covariance * h.transpose() * s_chol.inverse();
        self.state += gain * innovation;
        self.state[3] = wrap_angle(self.state[3]);
        // Joseph form keeps the covariance symmetric positive semi-definite.
        let i_kh = Covariance::identity() - gain * h;
        self.covariance =
            i_kh * self.covariance * i_kh.transpose() + gain * measurement_noise(noise) * gain.transpose();
        flipped
    }

    /// The box the state describes, in the world frame.
    pub fn box_in_world(&self) -> Box3d {
        let s = &self.state;
        let dims = Dimensions::new(s[6].max(1e-3), s[5].max(1e-3), s[4].max(1e-3));
        Box3d::from_center(Point3::new(s[0], s[1], s[2]), dims, s[3])
    }

    /// The centre velocity in the world frame, m/s.
    pub fn velocity(&self) -> Vector3<f64> {
        Vector3::new(self.state[7], self.state[8], self.state[9])
    }

    /// The state covariance.
    pub fn covariance(&self) -> &SMatrix<f64, STATE_DIM, STATE_DIM> {
        &self.covariance
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(x: f64, z: f64, yaw: f64) -> Box3d {
        Box3d::new(Point3::new(x, 1.6, z), Dimensions::new(1.5, 1.6, 3.9), yaw)
    }

    #[test]
    fn filter_learns_a_constant_velocity_from_exact_positions() {
        let noise = KalmanNoise::default();
        let mut kf = BoxKalman::new(&car(0.0, 10.0, 0.0), &noise);
        for k in 1..30 {
            kf.predict(0.1, &noise);
            kf.update(&car(0.8 * k as f64, 10.0, 0.0), &noise);
        }
        let v = kf.velocity();
        assert!(
            (v.x - 8.0).abs() < 0.1 && v.z.abs() < 0.1,
            "velocity {v:?}, expected (8, 0, 0) m/s"
        );
    }

    #[test]
    fn yaw_measured_the_other_way_round_is_flipped() {
        let noise = KalmanNoise::default();
        let mut kf = BoxKalman::new(&car(0.0, 10.0, 0.1), &noise);
        kf.predict(0.1, &noise);
        let flipped = kf.update(&car(0.0, 10.0, 0.1 + std::f64::consts::PI), &noise);
        let yaw = kf.box_in_world().yaw;
        assert!(
            flipped && (yaw - 0.1).abs() < 1e-6,
            "flipped {flipped}, yaw {yaw}"
        );
    }
}
