//! Strap-down mechanisation (Section II): the DCM update of eq. (6), the projection of
//! eq. (7), and gravity removal with rectangular-rule integration, eqs. (8)-(9).
//!
//! Frames: body to North-East-Down. `gravity_w` is the specific force a resting
//! accelerometer reads, projected into NED: `[0, 0, -|g|]`, with `|g|` measured at the
//! standing start (never assumed to be 9.81).

use nalgebra::{Rotation3, Vector3};

/// eq. (6): the DCM after one gyro sample `omega` (rad/s, body frame) held for `dt` (s):
/// `R(t+dt) = R(t) (I + sin(w dt)/w Omega + (1 - cos(w dt))/w^2 Omega^2)`, with
/// `Omega = [omega]x` (nalgebra's `cross_matrix`) and `w = |omega|`.
pub fn dcm_update(r: &Rotation3<f64>, omega: &Vector3<f64>, dt: f64) -> Rotation3<f64> {
    r * increment(omega, dt)
}

/// The rotation of eq. (6) for one sample: the exact exponential of `Omega dt`, which is
/// nalgebra's rotation of the scaled axis `omega dt` (Rodrigues' formula).
pub fn increment(omega: &Vector3<f64>, dt: f64) -> Rotation3<f64> {
    Rotation3::from_scaled_axis(omega * dt)
}

/// eq. (7): the specific force `f_b` (m/s^2, body) projected into the navigation frame.
pub fn project(r: &Rotation3<f64>, f_b: &Vector3<f64>) -> Vector3<f64> {
    r * f_b
}

/// Velocity (m/s) and displacement (m) in the navigation frame, integrated by the
/// rectangular rule of eqs. (8)-(9).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Integrator {
    /// Velocity `v^w` (m/s).
    pub v: Vector3<f64>,
    /// Displacement `s^w` since the integration began (m).
    pub s: Vector3<f64>,
}

impl Integrator {
    /// At rest at the origin.
    pub fn at_rest() -> Self {
        Self {
            v: Vector3::zeros(),
            s: Vector3::zeros(),
        }
    }

    /// eqs. (8)-(9): `v += (a_w - g_w) dt`, then `s += v dt`, with `a_w` the projected
    /// specific force of the new sample (m/s^2) and `gravity_w` the resting reading (m/s^2).
    pub fn step(&mut self, a_w: &Vector3<f64>, gravity_w: &Vector3<f64>, dt: f64) {
        self.v += (a_w - gravity_w) * dt;
        self.s += self.v * dt;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::Matrix3;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn a_quarter_turn_about_z_in_100_steps_is_exact() {
        let mut r = Rotation3::identity();
        let omega = Vector3::new(0.0, 0.0, FRAC_PI_2); // 90 deg/s
        for _ in 0..100 {
            r = dcm_update(&r, &omega, 0.01);
        }
        // body x now points east
        assert_relative_eq!(r * Vector3::x(), Vector3::y(), epsilon = 1e-12);
    }

    #[test]
    fn eq6_is_rodrigues_for_any_axis_and_stays_orthonormal() {
        let omega = Vector3::new(3.0, -5.0, 1.5);
        let step = increment(&omega, 0.005);
        let expected = Rotation3::from_scaled_axis(omega * 0.005);
        assert_relative_eq!(step.matrix(), expected.matrix(), epsilon = 1e-14);
        let mut r = Rotation3::identity();
        for _ in 0..100_000 {
            r = dcm_update(&r, &omega, 0.005);
        }
        let m = r.matrix();
        assert_relative_eq!(m * m.transpose(), Matrix3::identity(), epsilon = 1e-9);
    }

    #[test]
    fn tiny_rates_use_the_series_without_losing_accuracy() {
        let omega = Vector3::new(1e-7, 0.0, 0.0);
        let step = increment(&omega, 0.01);
        let expected = Rotation3::from_scaled_axis(omega * 0.01);
        assert_relative_eq!(step.matrix(), expected.matrix(), epsilon = 1e-18);
    }

    #[test]
    fn a_resting_accelerometer_integrates_to_nothing() {
        let g = Vector3::new(0.0, 0.0, -9.79);
        let mut int = Integrator::at_rest();
        for _ in 0..1000 {
            int.step(&g, &g, 0.005);
        }
        assert_relative_eq!(int.v, Vector3::zeros());
        assert_relative_eq!(int.s, Vector3::zeros());
    }

    #[test]
    fn constant_acceleration_follows_the_rectangular_rule() {
        // 1 m/s^2 north for 1 s in N steps: v = 1, s = dt^2 * N(N+1)/2
        let g = Vector3::new(0.0, 0.0, -9.8);
        let a = Vector3::new(1.0, 0.0, -9.8);
        let n = 200;
        let dt = 1.0 / n as f64;
        let mut int = Integrator::at_rest();
        for _ in 0..n {
            int.step(&a, &g, dt);
        }
        assert_relative_eq!(int.v.x, 1.0, epsilon = 1e-12);
        let expected = dt * dt * (n * (n + 1)) as f64 / 2.0;
        assert_relative_eq!(int.s.x, expected, epsilon = 1e-12);
        assert_relative_eq!(int.s.x, 0.5, epsilon = 0.003);
    }

    #[test]
    fn projection_of_a_pitched_sensor_puts_gravity_back_on_down() {
        // sensor pitched nose-up 30 deg at rest reads specific force up in its own frame
        let r = Rotation3::from_euler_angles(0.0, 30f64.to_radians(), 0.0);
        let f_b = r.inverse() * Vector3::new(0.0, 0.0, -9.8);
        assert_relative_eq!(
            project(&r, &f_b),
            Vector3::new(0.0, 0.0, -9.8),
            epsilon = 1e-12
        );
    }
}
