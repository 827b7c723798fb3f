//! Swing-phase drift correction (Section III-D).
//!
//! A swing's samples are kept (in a buffer allocated once) until the next stance is
//! confirmed. Then two "biases" are estimated from what the stance says the end of the
//! swing must be, and the swing is integrated again without them:
//! - a constant gyro bias, from the mismatch between the attitude the gyro carried to the
//!   stance and the attitude gravity (and the compass) measure there; the DCM is recomputed;
//! - a constant global-acceleration bias, from the velocity left at the swing's end (it must
//!   be zero); velocity and displacement are recomputed. With the rectangular rule of
//!   eqs. (8)-(9) that is exact: `v_k -= b tau_k` and `s_end -= b sum(tau_k dt_k)`.

use crate::mechanization::{Integrator, increment, project};
use nalgebra::{Matrix3, Rotation3, Vector3};

/// One buffered sample: its time step (s), specific force (m/s^2), bias-corrected angular
/// rate (rad/s) and field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SwingSample {
    pub(crate) dt: f64,
    pub(crate) f: Vector3<f64>,
    pub(crate) w: Vector3<f64>,
    pub(crate) m: Option<Vector3<f64>>,
    /// Axes on the gyro's rail (bit k for axis k): their rate is only a lower bound.
    pub(crate) sat: u8,
}

/// The most samples a buffer is made for, whatever the settings ask (the ranges of
/// [`TrackerConfig::validate`](crate::TrackerConfig::validate) stay within it).
pub(crate) const MAX_BUFFER_SAMPLES: f64 = 200_000.0;

/// The swing's samples, in a buffer whose capacity is fixed at construction.
#[derive(Debug, Clone)]
pub(crate) struct SwingBuffer {
    samples: Vec<SwingSample>,
    duration_s: f64,
}

impl SwingBuffer {
    pub(crate) fn with_capacity(n: usize) -> Self {
        Self {
            samples: Vec::with_capacity(n),
            duration_s: 0.0,
        }
    }

    pub(crate) fn clear(&mut self) {
        self.samples.clear();
        self.duration_s = 0.0;
    }

    /// Adds a sample; `false` (and nothing added) when the buffer is full.
    pub(crate) fn push(&mut self, s: SwingSample) -> bool {
        if self.samples.len() == self.samples.capacity() {
            return false;
        }
        self.duration_s += s.dt;
        self.samples.push(s);
        true
    }

    /// Removes a rate bias (rad/s) from every buffered sample.
    pub(crate) fn subtract_rate(&mut self, bias: &Vector3<f64>) {
        self.samples.iter_mut().for_each(|s| s.w -= bias);
    }

    /// Drops the first `n` samples, keeping the rest (and the capacity).
    pub(crate) fn drop_front(&mut self, n: usize) {
        let n = n.min(self.samples.len());
        self.samples.drain(..n);
        self.duration_s = self.samples.iter().map(|s| s.dt).sum();
    }

    pub(crate) fn len(&self) -> usize {
        self.samples.len()
    }

    pub(crate) fn duration_s(&self) -> f64 {
        self.duration_s
    }

    pub(crate) fn samples(&self) -> &[SwingSample] {
        &self.samples
    }
}

/// A stance sample is quiet when its angular rate is under this (rad/s) and its specific
/// force within this fraction of gravity: only then is it gravity alone that the
/// accelerometer reads (heel strike and heel-off are not).
pub(crate) const QUIET_RATE_RAD_S: f64 = 0.5;
pub(crate) const QUIET_ACCEL_FRACTION: f64 = 0.1;

/// Whether a stance sample is quiet enough to measure the attitude from.
pub(crate) fn is_quiet(w: &Vector3<f64>, f: &Vector3<f64>, gravity: f64) -> bool {
    w.norm() < QUIET_RATE_RAD_S && (f.norm() - gravity).abs() < QUIET_ACCEL_FRACTION * gravity
}

/// Sums of the navigation-frame specific force and field over a stance's quiet samples,
/// from which its attitude is measured. A stance without a quiet moment (a running foot)
/// measures none, and the gyro carries the attitude instead.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StanceSums {
    f_nav: Vector3<f64>,
    n: usize,
    m_nav: Vector3<f64>,
    n_mag: usize,
}

impl StanceSums {
    pub(crate) fn new() -> Self {
        Self {
            f_nav: Vector3::zeros(),
            n: 0,
            m_nav: Vector3::zeros(),
            n_mag: 0,
        }
    }

    /// Adds a sample with attitude `r`, if it is `quiet`.
    pub(crate) fn add(
        &mut self,
        r: &Rotation3<f64>,
        f: &Vector3<f64>,
        m: Option<&Vector3<f64>>,
        quiet: bool,
    ) {
        if !quiet {
            return;
        }
        self.f_nav += project(r, f);
        self.n += 1;
        if let Some(m) = m {
            self.m_nav += r * m;
            self.n_mag += 1;
        }
    }

    /// Drops the samples so far (the foot turned out to be still settling).
    pub(crate) fn forget(&mut self) {
        *self = Self::new();
    }

    pub(crate) fn mean_f(&self) -> Option<Vector3<f64>> {
        (self.n > 0).then(|| self.f_nav / self.n as f64)
    }

    pub(crate) fn mean_m(&self) -> Option<Vector3<f64>> {
        (self.n_mag > 0).then(|| self.m_nav / self.n_mag as f64)
    }
}

/// The result of integrating a swing (and the stance window after it) from `r0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SwingPass {
    /// Attitude after the last sample (the confirmation of the stance).
    pub(crate) r_end: Rotation3<f64>,
    /// `sum(R_k dt_k)` over all samples: how a constant body-rate bias turns into attitude
    /// error (s).
    pub(crate) j: Matrix3<f64>,
    /// Velocity and displacement at the swing's end: the stillest sample of the window.
    pub(crate) motion: Integrator,
    /// Swing duration `T` (s) and `sum(tau_k dt_k)` (s^2).
    pub(crate) duration_s: f64,
    pub(crate) sum_tau_dt: f64,
    /// Index of the sample where the swing ends, its attitude, and its angular rate (rad/s).
    pub(crate) end_index: usize,
    pub(crate) r_at_end: Rotation3<f64>,
    pub(crate) min_rate: f64,
    /// Navigation-frame sums over the stance window, from its stillest sample on.
    pub(crate) window: StanceSums,
}

/// Integrates `samples[..split]` as swing (attitude, velocity, displacement) and
/// `samples[split..]` as the start of the stance (attitude and the window's sums), from
/// attitude `r0` and velocity `v0` (m/s; zero after a zero-velocity update), with
/// `gyro_bias` (rad/s) removed and `gravity_w` the resting reading.
pub(crate) fn integrate(
    samples: &[SwingSample],
    split: usize,
    r0: &Rotation3<f64>,
    v0: &Vector3<f64>,
    gyro_bias: &Vector3<f64>,
    gravity_w: &Vector3<f64>,
) -> SwingPass {
    let mut r = *r0;
    let mut j = Matrix3::zeros();
    let mut motion = Integrator {
        v: *v0,
        s: Vector3::zeros(),
    };
    let mut tau = 0.0;
    let mut sum_tau_dt = 0.0;
    let mut window = StanceSums::new();
    // the swing ends where the foot is stillest: the stance window's least angular rate
    let mut end = (
        f64::INFINITY,
        motion,
        tau,
        sum_tau_dt,
        samples.len().saturating_sub(1),
        r,
    );
    for (k, s) in samples.iter().enumerate() {
        let w = s.w - gyro_bias;
        r *= increment(&w, s.dt);
        j += r.matrix() * s.dt;
        motion.step(&project(&r, &s.f), gravity_w, s.dt);
        tau += s.dt;
        sum_tau_dt += tau * s.dt;
        if k >= split {
            let rate = w.norm();
            if rate < end.0 {
                // the foot is at rest from its stillest sample on: the stance's attitude
                // is measured from there, not from the heel strike before it
                end = (rate, motion, tau, sum_tau_dt, k, r);
                window = StanceSums::new();
            }
            window.add(&r, &s.f, s.m.as_ref(), is_quiet(&w, &s.f, gravity_w.norm()));
        }
    }
    if !end.0.is_finite() {
        end = (
            0.0,
            motion,
            tau,
            sum_tau_dt,
            samples.len().saturating_sub(1),
            r,
        );
    }
    SwingPass {
        r_end: r,
        j,
        motion: end.1,
        duration_s: end.2,
        sum_tau_dt: end.3,
        end_index: end.4,
        r_at_end: end.5,
        min_rate: end.0,
        window,
    }
}

/// The swing's displacement (m, navigation frame) with the constant acceleration bias
/// `v_end / T` removed: the velocity must be zero at both ends of a swing.
pub(crate) fn dedrifted_displacement(pass: &SwingPass) -> Vector3<f64> {
    if pass.duration_s <= 0.0 {
        return pass.motion.s;
    }
    let bias = pass.motion.v / pass.duration_s;
    pass.motion.s - bias * pass.sum_tau_dt
}

/// The constant body-frame gyro bias (rad/s) that explains the attitude mismatch `phi`
/// (a navigation-frame rotation vector, rad, with `R_measured = Exp(phi) R_gyro`) at the
/// end of a pass: to first order `R_gyro = Exp(J b) R_true`, so `b = -J^-1 phi`.
pub(crate) fn gyro_bias_from_mismatch(
    pass: &SwingPass,
    phi: &Vector3<f64>,
) -> Option<Vector3<f64>> {
    let t: f64 = pass.j.column(0).norm().max(1e-9);
    // a well-conditioned J has |det| near t^3; refuse near-singular ones
    if pass.j.determinant().abs() < 1e-3 * t * t * t {
        return None;
    }
    pass.j.try_inverse().map(|inv| -(inv * phi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    const G: Vector3<f64> = Vector3::new(0.0, 0.0, -9.8);

    fn still(n: usize, dt: f64, f: Vector3<f64>, w: Vector3<f64>) -> Vec<SwingSample> {
        vec![
            SwingSample {
                dt,
                f,
                w,
                m: None,
                sat: 0
            };
            n
        ]
    }

    #[test]
    fn a_constant_global_acceleration_bias_is_removed_exactly() {
        // the foot does not move, but the accelerometer reads 0.05 m/s^2 too much north
        let samples = still(120, 0.005, Vector3::new(0.05, 0.0, -9.8), Vector3::zeros());
        let pass = integrate(
            &samples,
            samples.len(),
            &Rotation3::identity(),
            &Vector3::zeros(),
            &Vector3::zeros(),
            &G,
        );
        assert!(pass.motion.s.x > 0.008, "raw drift {}", pass.motion.s.x);
        assert_relative_eq!(
            dedrifted_displacement(&pass),
            Vector3::zeros(),
            epsilon = 1e-12
        );
    }

    #[test]
    fn a_move_that_ends_at_rest_keeps_its_length() {
        // accelerate north at 2 m/s^2 for 0.3 s, decelerate for 0.3 s: 0.18 m
        let dt = 0.001;
        let mut samples = still(300, dt, Vector3::new(2.0, 0.0, -9.8), Vector3::zeros());
        samples.extend(still(
            300,
            dt,
            Vector3::new(-2.0, 0.0, -9.8),
            Vector3::zeros(),
        ));
        let pass = integrate(
            &samples,
            samples.len(),
            &Rotation3::identity(),
            &Vector3::zeros(),
            &Vector3::zeros(),
            &G,
        );
        let d = dedrifted_displacement(&pass);
        assert_relative_eq!(d.x, 0.18, epsilon = 1e-3);
        assert_relative_eq!(d.y, 0.0);
    }

    #[test]
    fn a_gyro_bias_is_recovered_from_the_attitude_mismatch() {
        let bias = Vector3::new(0.02, -0.01, 0.03);
        let dt = 0.005;
        // the foot pitches to and fro (true rate sums to zero); the gyro adds a bias
        let mut samples = vec![];
        for k in 0..160 {
            let true_rate = (k as f64 / 160.0 * std::f64::consts::TAU).sin() * 4.0;
            samples.push(SwingSample {
                dt,
                f: -G,
                w: Vector3::new(0.0, true_rate, 0.0) + bias,
                m: None,
                sat: 0,
            });
        }
        let pass = integrate(
            &samples,
            samples.len(),
            &Rotation3::identity(),
            &Vector3::zeros(),
            &Vector3::zeros(),
            &G,
        );
        // the true attitude at the end is the start's (the pitch motion returned): measure it
        let mismatch = (Rotation3::identity() * pass.r_end.inverse()).scaled_axis();
        let b = gyro_bias_from_mismatch(&pass, &mismatch).unwrap();
        assert_relative_eq!(b, bias, epsilon = 2e-3);
        let again = integrate(
            &samples,
            samples.len(),
            &Rotation3::identity(),
            &Vector3::zeros(),
            &b,
            &G,
        );
        assert!(again.r_end.angle() < 1e-4, "{}", again.r_end.angle());
    }

    #[test]
    fn stance_sums_are_taken_in_the_navigation_frame_over_quiet_samples() {
        let mut sums = StanceSums::new();
        let r = Rotation3::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        sums.add(&r, &Vector3::new(5.0, 0.0, 0.0), Some(&Vector3::x()), false);
        assert!(sums.mean_f().is_none());
        sums.add(&r, &Vector3::new(1.0, 0.0, 0.0), Some(&Vector3::y()), true);
        sums.add(&r, &Vector3::new(1.0, 0.0, 0.0), None, true);
        assert_relative_eq!(sums.mean_f().unwrap(), Vector3::y(), epsilon = 1e-12);
        assert_relative_eq!(sums.mean_m().unwrap(), -Vector3::x(), epsilon = 1e-12);
        sums.forget();
        assert!(sums.mean_f().is_none());
    }

    #[test]
    fn the_buffer_refuses_samples_beyond_its_capacity() {
        let mut b = SwingBuffer::with_capacity(2);
        let s = SwingSample {
            dt: 0.1,
            f: G,
            w: Vector3::zeros(),
            m: None,
            sat: 0,
        };
        assert!(b.push(s) && b.push(s));
        assert!(!b.push(s));
        assert_eq!(b.len(), 2);
        assert_relative_eq!(b.duration_s(), 0.2);
    }
}
