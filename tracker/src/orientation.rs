//! Quasi-static orientation (Section III-B): attitude from gravity and a tilt-compensated
//! compass, and the linear-phase FIR low-pass that isolates gravity.
//!
//! Everything here works in the paper's North-East-Down navigation frame. The gravity
//! direction `down_b` is the unit vector pointing *down*, expressed in the body frame: for
//! an accelerometer that measures specific force `f` at rest, `down_b = -f / |f|`.

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use std::f64::consts::PI;

/// Wraps an angle to (-pi, pi] (rad).
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI { w + 2.0 * PI } else { w }
}

/// eq. (1): the direction-cosine matrix from the body frame to NED for yaw `psi`, pitch
/// `theta` and roll `phi` (rad), `R = R1(psi, z) R2(theta, y) R3(phi, x)`.
pub fn dcm_from_euler(psi: f64, theta: f64, phi: f64) -> Rotation3<f64> {
    let (sps, cps) = psi.sin_cos();
    let (sth, cth) = theta.sin_cos();
    let (sph, cph) = phi.sin_cos();
    #[rustfmt::skip]
    let m = Matrix3::new(
        cth * cps, -cph * sps + sph * sth * cps,  sph * sps + cph * sth * cps,
        cth * sps,  cph * cps + sph * sth * sps, -sph * cps + cph * sth * sps,
        -sth,       sph * cth,                    cph * cth,
    );
    Rotation3::from_matrix_unchecked(m)
}

/// Takes the rounding out of `r` as nalgebra's `Rotation3::renormalize` does (the same
/// guess, the same tolerance), in at most 64 iterations: nalgebra's own iterates until it
/// converges, which a matrix that is not finite never does, and it would hang.
pub(crate) fn renormalize(r: &mut Rotation3<f64>) {
    let m = *r.matrix();
    if m.iter().all(|x| x.is_finite()) {
        let mut guess = nalgebra::UnitQuaternion::from_rotation_matrix(r);
        guess.renormalize();
        *r = Rotation3::from_matrix_eps(&m, f64::EPSILON, 64, guess.into());
    }
}

/// The yaw, pitch and roll (rad) of a body-to-NED DCM: the inverse of eq. (1).
pub fn euler_from_dcm(r: &Rotation3<f64>) -> (f64, f64, f64) {
    let m = r.matrix();
    let theta = (-m[(2, 0)]).clamp(-1.0, 1.0).asin();
    let psi = m[(1, 0)].atan2(m[(0, 0)]);
    let phi = m[(2, 1)].atan2(m[(2, 2)]);
    (psi, theta, phi)
}

/// eqs. (13)-(15): pitch and roll (rad) from the body-frame gravity direction.
///
/// eq. (13) gives `down_b = [-sin(theta), sin(phi) cos(theta), cos(phi) cos(theta)]`; the
/// pitch follows as `atan2(-g_x, sqrt(g_y^2 + g_z^2))`. (The paper prints eq. (14) without
/// the minus sign, which contradicts its own eq. (13); we follow (13).) The second argument
/// is never negative, so `cos(theta) >= 0` and eq. (15) reduces to `atan2(g_y, g_z)`.
pub fn pitch_roll(down_b: &Unit<Vector3<f64>>) -> (f64, f64) {
    let g = down_b.as_ref();
    let theta = (-g.x).atan2((g.y * g.y + g.z * g.z).sqrt());
    let s = if theta.cos() >= 0.0 { 1.0 } else { -1.0 };
    let phi = (g.y * s).atan2(g.z * s);
    (theta, phi)
}

/// eqs. (18)-(20): the magnetic field `m_b` (body frame) rotated into the local level frame
/// for pitch `theta` and roll `phi` (rad): `h = R2(theta) R3(phi) m_b`.
///
/// The paper prints eq. (20) with `+ m_x sin(theta)`; the rotation it derives from gives
/// `- m_x sin(theta)`, which is what this computes. Only `h_x` and `h_y` enter the heading.
pub fn tilt_compensate(m_b: &Vector3<f64>, theta: f64, phi: f64) -> Vector3<f64> {
    let (sth, cth) = theta.sin_cos();
    let (sph, cph) = phi.sin_cos();
    let hx = m_b.x * cth + m_b.y * sth * sph + m_b.z * sth * cph;
    let hy = m_b.y * cph - m_b.z * sph;
    let hz = -m_b.x * sth + m_b.y * cth * sph + m_b.z * cth * cph;
    Vector3::new(hx, hy, hz)
}

/// eq. (21): the compass heading (rad, clockwise from magnetic north) of the body x axis
/// from the tilt-compensated field `h`.
pub fn magnetic_heading(h: &Vector3<f64>) -> f64 {
    (-h.y).atan2(h.x)
}

/// eq. (22): true heading from the compass heading `psi_m` and the declination (rad).
///
/// Here the declination is positive when magnetic north lies east of true north (the usual
/// convention of magnetic models), so `psi_T = psi_m + declination`; the paper's `D` in
/// `psi_T = psi - D` is the same angle with the opposite sign.
pub fn true_heading(psi_m: f64, declination_east_rad: f64) -> f64 {
    wrap_angle(psi_m + declination_east_rad)
}

/// The field's dip (inclination) angle (rad, positive when it points below the horizon)
/// given the body-frame gravity direction.
pub fn dip_angle(m_b: &Vector3<f64>, down_b: &Unit<Vector3<f64>>) -> f64 {
    let n = m_b.norm();
    if n == 0.0 {
        return 0.0;
    }
    (m_b.dot(down_b) / n).clamp(-1.0, 1.0).asin()
}

/// The whole quasi-static attitude of Section III-B: pitch and roll from gravity by
/// (14)-(15), yaw from the tilt-compensated compass by (18)-(22) when a field is given,
/// else `yaw_without_mag`; combined by eq. (1).
pub fn quasi_static_attitude(
    down_b: &Unit<Vector3<f64>>,
    mag_b: Option<&Vector3<f64>>,
    declination_east_rad: f64,
    yaw_without_mag: f64,
) -> Rotation3<f64> {
    let (theta, phi) = pitch_roll(down_b);
    let psi = match mag_b {
        Some(m) => true_heading(
            magnetic_heading(&tilt_compensate(m, theta, phi)),
            declination_east_rad,
        ),
        None => yaw_without_mag,
    };
    dcm_from_euler(psi, theta, phi)
}

/// A linear-phase (symmetric) FIR low-pass filter: a Hamming-windowed sinc.
///
/// The paper low-passes the accelerometer below 1 Hz to isolate the gravity vector without
/// shifting its phase. A symmetric filter of `n` taps delays every frequency by the same
/// `(n - 1) / 2` samples, which [`LowPassFir::delay_samples`] reports. The ring buffer is
/// allocated once, so filtering allocates nothing per sample.
#[derive(Debug, Clone)]
pub struct LowPassFir {
    taps: Vec<f64>,
    ring: Vec<Vector3<f64>>,
    next: usize,
    filled: usize,
}

impl LowPassFir {
    /// A filter with cut-off `cutoff_hz` for samples at `rate_hz`, `n_taps` long (made odd
    /// so that the delay is a whole number of samples). DC gain is exactly 1.
    pub fn new(cutoff_hz: f64, rate_hz: f64, n_taps: usize) -> Self {
        let n = n_taps.max(3) | 1;
        let fc = (cutoff_hz / rate_hz).clamp(1e-6, 0.5);
        let mid = (n - 1) as f64 / 2.0;
        let mut taps: Vec<f64> = (0..n)
            .map(|i| {
                let k = i as f64 - mid;
                let sinc = if k == 0.0 {
                    2.0 * fc
                } else {
                    (2.0 * PI * fc * k).sin() / (PI * k)
                };
                let window = 0.54 - 0.46 * (2.0 * PI * i as f64 / (n - 1) as f64).cos();
                sinc * window
            })
            .collect();
        let sum: f64 = taps.iter().sum();
        taps.iter_mut().for_each(|t| *t /= sum);
        Self {
            ring: vec![Vector3::zeros(); n],
            taps,
            next: 0,
            filled: 0,
        }
    }

    /// The filter's group delay (samples), the same at every frequency.
    pub fn delay_samples(&self) -> usize {
        (self.taps.len() - 1) / 2
    }

    /// The coefficients (symmetric, summing to 1).
    pub fn taps(&self) -> &[f64] {
        &self.taps
    }

    /// Feeds one sample; returns the filtered value for the sample `delay_samples()` ago,
    /// once the filter is full.
    pub fn push(&mut self, x: Vector3<f64>) -> Option<Vector3<f64>> {
        let n = self.taps.len();
        self.ring[self.next] = x;
        self.next = (self.next + 1) % n;
        self.filled = (self.filled + 1).min(n);
        if self.filled < n {
            return None;
        }
        // the oldest sample sits at `next`
        let mut acc = Vector3::zeros();
        for (i, tap) in self.taps.iter().enumerate() {
            acc += self.ring[(self.next + i) % n] * *tap;
        }
        Some(acc)
    }
}

/// The gain of `taps` at frequency `f_hz` for samples at `rate_hz` (for tests and docs).
pub fn fir_gain(taps: &[f64], f_hz: f64, rate_hz: f64) -> f64 {
    let w = 2.0 * PI * f_hz / rate_hz;
    let (re, im) = taps
        .iter()
        .enumerate()
        .fold((0.0, 0.0), |(re, im), (k, t)| {
            (re + t * (w * k as f64).cos(), im - t * (w * k as f64).sin())
        });
    (re * re + im * im).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn down_of(r: &Rotation3<f64>) -> Unit<Vector3<f64>> {
        Unit::new_normalize(r.inverse() * Vector3::z())
    }

    #[test]
    fn eq1_matches_three_sequential_rotations() {
        let (psi, theta, phi) = (0.7, -0.3, 0.2);
        let r = dcm_from_euler(psi, theta, phi);
        let expected = Rotation3::from_euler_angles(phi, theta, psi);
        assert_relative_eq!(r.matrix(), expected.matrix(), epsilon = 1e-12);
        let (a, b, c) = euler_from_dcm(&r);
        assert_relative_eq!(a, psi, epsilon = 1e-12);
        assert_relative_eq!(b, theta, epsilon = 1e-12);
        assert_relative_eq!(c, phi, epsilon = 1e-12);
    }

    #[test]
    fn level_sensor_has_zero_pitch_and_roll() {
        let (theta, phi) = pitch_roll(&Unit::new_normalize(Vector3::z()));
        assert_relative_eq!(theta, 0.0);
        assert_relative_eq!(phi, 0.0);
    }

    #[test]
    fn upside_down_sensor_reads_a_roll_of_pi() {
        // a device whose z axis points up at rest (+9.8 on z) sees gravity on -z
        let (theta, phi) = pitch_roll(&Unit::new_normalize(-Vector3::z()));
        assert_relative_eq!(theta, 0.0);
        assert_relative_eq!(phi.abs(), PI);
    }

    #[test]
    fn nose_up_30_degrees_gives_pitch_30_degrees() {
        // nose (x) up by 30 deg: gravity leans onto -x... down_b = [-sin 30, 0, cos 30]
        let d = Unit::new_normalize(Vector3::new(-0.5, 0.0, 3f64.sqrt() / 2.0));
        let (theta, phi) = pitch_roll(&d);
        assert_relative_eq!(theta, 30f64.to_radians(), epsilon = 1e-12);
        assert_relative_eq!(phi, 0.0, epsilon = 1e-12);
    }

    #[test]
    fn pitch_and_roll_invert_eq13_for_any_tilt() {
        for &(theta, phi) in &[(0.4, -1.0), (-1.2, 2.5), (0.1, 3.0), (1.4, -2.9)] {
            let d = down_of(&dcm_from_euler(0.3, theta, phi));
            let (t, p) = pitch_roll(&d);
            assert_relative_eq!(t, theta, epsilon = 1e-12);
            assert_relative_eq!(p, phi, epsilon = 1e-12);
        }
    }

    #[test]
    fn tilted_compass_recovers_the_yaw() {
        // Earth field 50 uT horizontal north, 40 uT down; any attitude
        let m_w = Vector3::new(0.5, 0.0, 0.4);
        for &(psi, theta, phi) in &[(0.0, 0.0, 0.0), (1.0, 0.3, -0.2), (-2.5, -0.6, 2.8)] {
            let r = dcm_from_euler(psi, theta, phi);
            let m_b = r.inverse() * m_w;
            let h = tilt_compensate(&m_b, theta, phi);
            assert_relative_eq!(h.z, 0.4, epsilon = 1e-12);
            assert_relative_eq!(magnetic_heading(&h), psi, epsilon = 1e-12);
            let r2 = quasi_static_attitude(&down_of(&r), Some(&m_b), 0.0, 0.0);
            assert_relative_eq!(r2.matrix(), r.matrix(), epsilon = 1e-12);
        }
    }

    #[test]
    fn declination_east_adds_to_the_compass_heading() {
        assert_relative_eq!(true_heading(0.1, 0.2), 0.3, epsilon = 1e-12);
        assert_relative_eq!(true_heading(3.0, 0.5), 3.5 - 2.0 * PI, epsilon = 1e-12);
    }

    #[test]
    fn dip_of_a_field_40_below_the_horizon() {
        let m = Vector3::new(40f64.to_radians().cos(), 0.0, 40f64.to_radians().sin());
        let dip = dip_angle(&m, &Unit::new_normalize(Vector3::z()));
        assert_relative_eq!(dip, 40f64.to_radians(), epsilon = 1e-12);
    }

    #[test]
    fn wrap_angle_stays_in_half_open_range() {
        assert_relative_eq!(wrap_angle(3.0 * PI), PI, epsilon = 1e-12);
        assert_relative_eq!(wrap_angle(-PI), PI, epsilon = 1e-12);
        assert_relative_eq!(wrap_angle(0.5), 0.5);
    }

    #[test]
    fn fir_is_linear_phase_with_unit_dc_gain_and_stops_walking_frequencies() {
        let f = LowPassFir::new(0.8, 200.0, 401);
        let taps = f.taps();
        for i in 0..taps.len() {
            assert_relative_eq!(taps[i], taps[taps.len() - 1 - i], epsilon = 1e-15);
        }
        assert_relative_eq!(fir_gain(taps, 0.0, 200.0), 1.0, epsilon = 1e-12);
        assert!(fir_gain(taps, 0.2, 200.0) > 0.95);
        // a stride takes about a second: 2 Hz and above is the walking motion
        assert!(fir_gain(taps, 2.0, 200.0) < 0.01);
        assert_eq!(f.delay_samples(), 200);
    }

    #[test]
    fn fir_passes_a_constant_after_its_delay() {
        let mut f = LowPassFir::new(1.0, 100.0, 101);
        let g = Vector3::new(0.1, -0.2, 9.8);
        let mut out = None;
        for _ in 0..100 {
            assert!(f.push(g).is_none());
        }
        for _ in 0..10 {
            out = f.push(g);
        }
        assert_relative_eq!(out.unwrap(), g, epsilon = 1e-12);
    }
}
