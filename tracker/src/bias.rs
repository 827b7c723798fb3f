//! Gyro bias tracked across strides from the stance tilt mismatches: the paper's swing
//! "bias" of III-D, accumulated over many strides instead of re-estimated from each alone.
//!
//! A constant body-frame bias `b` turns, over an interval, into the navigation-frame
//! attitude error `J b` with `J = sum(R_k dt_k)` (s). Each stance measures the horizontal
//! part of that error (gravity shows the tilt, not the heading), two equations in three
//! unknowns; as the foot pitches, turns and rolls, the strides' `J` differ and together
//! make all three components observable. A recursive least-squares fit with a prior keeps
//! the estimate sane before that.

use nalgebra::{Matrix2x3, Matrix3, Vector2, Vector3};

/// Recursive least-squares estimate of a constant gyro bias (rad/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GyroBiasTracker {
    info: Matrix3<f64>,
    rhs: Vector3<f64>,
    limit: f64,
    prior: Vector3<f64>,
}

impl GyroBiasTracker {
    /// Starts from `prior` (rad/s) with the weight of `prior_weight_s2` (s^2: about that
    /// many seconds squared of evidence); the estimate never leaves `prior` by more than
    /// `limit_rad_s`.
    pub(crate) fn new(prior: Vector3<f64>, prior_weight_s2: f64, limit_rad_s: f64) -> Self {
        Self {
            info: Matrix3::identity() * prior_weight_s2,
            rhs: prior * prior_weight_s2,
            limit: limit_rad_s,
            prior,
        }
    }

    /// One stance's evidence: the attitude was carried over an interval with `j` (s) using
    /// the bias `used` (rad/s), and the stance found the nav-frame correction `phi` (rad,
    /// `R_measured = Exp(phi) R_gyro`), of which only the horizontal part is measured.
    pub(crate) fn observe(&mut self, j: &Matrix3<f64>, used: &Vector3<f64>, phi: &Vector3<f64>) {
        // R_gyro = Exp(J (b - used)) R_true, so phi = -J (b - used): J b = J used - phi
        let h: Matrix2x3<f64> = j.fixed_rows::<2>(0).into_owned();
        let target: Vector2<f64> = h * used - phi.xy();
        self.info += h.transpose() * h;
        self.rhs += h.transpose() * target;
    }

    /// The current estimate (rad/s).
    pub(crate) fn estimate(&self) -> Vector3<f64> {
        let b = self
            .info
            .try_inverse()
            .map_or(self.prior, |inv| inv * self.rhs);
        let d = b - self.prior;
        if d.norm() > self.limit {
            self.prior + d * (self.limit / d.norm())
        } else {
            b
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mechanization::increment;
    use approx::assert_relative_eq;
    use nalgebra::Rotation3;

    #[test]
    fn a_bias_is_found_from_tilt_alone_once_the_foot_has_turned() {
        let bias = Vector3::new(0.004, -0.003, 0.006);
        let mut tracker = GyroBiasTracker::new(Vector3::zeros(), 1e-3, 0.1);
        let dt = 0.005;
        let mut heading = 0.0f64;
        for stride in 0..40 {
            // each stride: the foot pitches up and back about its y axis on a new heading
            heading += 0.7;
            let r0 = Rotation3::from_euler_angles(0.0, 0.0, heading);
            let (mut r_true, mut r_gyro, mut j) = (r0, r0, Matrix3::zeros());
            // a swing of varying vigour, then 0.3 s flat on the ground
            let peak = 2.0 + (stride % 3) as f64 * 1.5;
            for k in 0..260 {
                let phase = (k as f64 / 200.0).min(1.0) * std::f64::consts::TAU;
                let w = Vector3::new(0.0, peak * phase.sin(), 0.0);
                r_true *= increment(&w, dt);
                r_gyro *= increment(&(w + bias), dt);
                j += r_gyro.matrix() * dt;
            }
            let phi = (r_true * r_gyro.inverse()).scaled_axis();
            tracker.observe(&j, &Vector3::zeros(), &Vector3::new(phi.x, phi.y, 0.0));
        }
        assert_relative_eq!(tracker.estimate(), bias, epsilon = 3e-4);
    }

    #[test]
    fn without_evidence_the_prior_stands_and_the_limit_holds() {
        let prior = Vector3::new(0.01, 0.0, 0.0);
        let t = GyroBiasTracker::new(prior, 1.0, 0.05);
        assert_relative_eq!(t.estimate(), prior, epsilon = 1e-12);
        let mut t = GyroBiasTracker::new(Vector3::zeros(), 1e-6, 0.05);
        // a wild measurement cannot push the estimate past the limit
        t.observe(
            &Matrix3::identity(),
            &Vector3::zeros(),
            &Vector3::new(-10.0, 0.0, 0.0),
        );
        assert!(t.estimate().norm() <= 0.05 + 1e-12);
    }
}
