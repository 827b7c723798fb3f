//! The sensor: how the foot's exact motion becomes accelerometer, gyroscope and
//! magnetometer readings, mount rotation and errors included.
//!
//! # Mounting
//!
//! The sensor's body frame is forward-left-up on a flat foot (x towards the toes, z up, so
//! at rest the accelerometer reads `+|g|` on z), then turned by the [`Mount`]: a yaw offset
//! about the foot's vertical, a tilt (nose up) and a roll, applied in that order. The
//! sensor's origin is the point whose position the truth gives.
//!
//! Specific force `f_b = R_bn (a_n − g_n)` with `g_n = (0, 0, +g)` in North-East-Down;
//! angular rate in the body frame; magnetic field `m_b = R_bn m_n`. Sensor errors are then
//!
//! ```text
//! accel = clip( (I + S + M) f_b + b + b_rw(t) + n )       (gyro alike)
//! mag   = clip( A m_b + h + n )
//! ```
//!
//! with `S` the diagonal scale-factor error, `M` the off-diagonal misalignment, `b` a constant
//! bias drawn once per seed, `b_rw` a bias random walk, `n` white noise, `A` the symmetric
//! soft-iron matrix and `h` the hard-iron offset. Each constant is drawn uniformly within
//! `±` its preset's figure, per axis. White noise is given as a density: the per-sample
//! standard deviation is `density · √rate`. Timestamps carry Gaussian jitter (clipped at 40 %
//! of a sample period, so they never go backwards).
//!
//! # Presets
//!
//! | figure | `tactical` | `mems` | `consumer` |
//! |---|---|---|---|
//! | gyro noise density (rad/s/√Hz) | 3e-5 (0.1 °/√h) | 3.5e-4 (0.02 °/s/√Hz) | 1.2e-3 (0.07 °/s/√Hz) |
//! | gyro bias, constant (rad/s) | ±5e-6 (1 °/h) | ±0.005 (0.29 °/s) | ±0.02 (1.1 °/s) |
//! | gyro bias random walk (rad/s/√s) | 1e-7 | 2e-5 | 1e-4 |
//! | gyro scale factor | ±0.01 % | ±0.2 % | ±1 % |
//! | gyro saturation (rad/s) | 17.5 (1000 °/s) | 34.9 (2000 °/s) | 34.9 (2000 °/s) |
//! | accel noise density (m/s²/√Hz) | 2.5e-4 (25 µg/√Hz) | 1e-3 (100 µg/√Hz) | 3e-3 (300 µg/√Hz) |
//! | accel bias, constant (m/s²) | ±0.01 (1 mg) | ±0.05 (5 mg) | ±0.15 (15 mg) |
//! | accel bias random walk (m/s²/√s) | 1e-5 | 1e-4 | 5e-4 |
//! | accel scale factor | ±0.01 % | ±0.2 % | ±1 % |
//! | accel saturation (m/s²) | 176 (18 g) | 157 (16 g) | 78.5 (8 g) |
//! | axis misalignment (deg) | ±0.01 | ±0.1 | ±0.5 |
//! | mag noise density (G/√Hz) | 5e-5 | 2e-4 | 5e-4 |
//! | mag hard iron (G) | ±0.005 | ±0.05 | ±0.2 |
//! | mag soft iron (matrix entries) | ±0.2 % | ±3 % | ±8 % |
//! | mag saturation (G) | 8 | 8 | 4 |
//! | timestamp jitter, std (s) | 0 | 5e-5 | 1e-3 |
//!
//! At 200 Hz the `mems` per-sample noise is 0.0049 rad/s (gyro), 0.014 m/s² (accel) and
//! 0.0028 G (mag). `none` is exact: no noise, bias, scale, misalignment, iron, clipping or
//! jitter.

use crate::SimError;
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// How the sensor sits on the foot.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Mount {
    /// Nose-up tilt of the sensor relative to the flat foot (degrees).
    pub tilt_deg: f64,
    /// Roll of the sensor about its forward axis, right side down (degrees).
    pub roll_deg: f64,
    /// Yaw offset of the sensor's x axis from the foot's forward direction, clockwise seen
    /// from above (degrees).
    pub yaw_deg: f64,
}

impl Mount {
    /// The rotation from the body (sensor) frame to the foot frame (forward-right-down).
    pub fn body_to_foot(&self) -> Rotation3<f64> {
        let offset = Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw_deg.to_radians())
            * Rotation3::from_axis_angle(&Vector3::y_axis(), self.tilt_deg.to_radians())
            * Rotation3::from_axis_angle(&Vector3::x_axis(), self.roll_deg.to_radians());
        // Forward-left-up to forward-right-down: a half turn about x.
        let flu_to_frd = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        offset * flu_to_frd
    }

    /// Checks that every angle is finite and within ±180°.
    pub fn validate(&self) -> Result<(), SimError> {
        for (name, v) in [
            ("mount tilt (deg)", self.tilt_deg),
            ("mount roll (deg)", self.roll_deg),
            ("mount yaw (deg)", self.yaw_deg),
        ] {
            if !(v.is_finite() && v.abs() <= 180.0) {
                return Err(SimError::InvalidParameter {
                    name,
                    value: v,
                    expected: "-180 to 180",
                });
            }
        }
        Ok(())
    }
}

/// Error figures for one three-axis inertial sensor. Units are those of the sensor:
/// m/s² for the accelerometer, rad/s for the gyroscope.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TriadErrors {
    /// White-noise density (unit/√Hz).
    pub noise_density: f64,
    /// Constant bias bound: each axis uniform in `±` this (unit).
    pub bias: f64,
    /// Bias random walk (unit/√s).
    pub bias_random_walk: f64,
    /// Scale-factor error bound, each axis uniform in `±` this (fraction, 0.002 = 0.2 %).
    pub scale: f64,
    /// Misalignment bound, each off-diagonal term uniform in `±` this (rad).
    pub misalignment_rad: f64,
    /// Clipping level (unit); `None` = never clips.
    pub saturation: Option<f64>,
}

/// Error figures for the magnetometer (Gauss).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MagErrors {
    /// White-noise density (G/√Hz).
    pub noise_density: f64,
    /// Hard-iron offset bound, each axis uniform in `±` this (G).
    pub hard_iron: f64,
    /// Soft-iron bound: each entry of the symmetric matrix `A − I` uniform in `±` this.
    pub soft_iron: f64,
    /// Clipping level (G); `None` = never clips.
    pub saturation: Option<f64>,
}

/// Every sensor error figure.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ErrorModel {
    /// Accelerometer (m/s²).
    pub accel: TriadErrors,
    /// Gyroscope (rad/s).
    pub gyro: TriadErrors,
    /// Magnetometer (Gauss).
    pub mag: MagErrors,
    /// Standard deviation of the timestamp jitter (s).
    pub jitter_s: f64,
}

/// A named set of error figures (see the module's table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ErrorPreset {
    /// Exact: no errors at all.
    None,
    /// A tactical-grade IMU.
    Tactical,
    /// An industrial MEMS IMU.
    Mems,
    /// A consumer (phone or hobby board) IMU.
    Consumer,
}

impl ErrorPreset {
    /// Every preset.
    pub const ALL: [ErrorPreset; 4] = [
        ErrorPreset::None,
        ErrorPreset::Tactical,
        ErrorPreset::Mems,
        ErrorPreset::Consumer,
    ];

    /// The preset's name as the CLI spells it.
    pub fn name(self) -> &'static str {
        match self {
            ErrorPreset::None => "none",
            ErrorPreset::Tactical => "tactical",
            ErrorPreset::Mems => "mems",
            ErrorPreset::Consumer => "consumer",
        }
    }

    /// The preset's figures.
    pub fn model(self) -> ErrorModel {
        let deg = 1f64.to_radians();
        let g = 9.80665;
        match self {
            ErrorPreset::None => ErrorModel::default(),
            ErrorPreset::Tactical => ErrorModel {
                accel: TriadErrors {
                    noise_density: 2.5e-4,
                    bias: 0.01,
                    bias_random_walk: 1e-5,
                    scale: 1e-4,
                    misalignment_rad: 0.01 * deg,
                    saturation: Some(18.0 * g),
                },
                gyro: TriadErrors {
                    noise_density: 3e-5,
                    bias: 5e-6,
                    bias_random_walk: 1e-7,
                    scale: 1e-4,
                    misalignment_rad: 0.01 * deg,
                    saturation: Some(1000.0 * deg),
                },
                mag: MagErrors {
                    noise_density: 5e-5,
                    hard_iron: 0.005,
                    soft_iron: 0.002,
                    saturation: Some(8.0),
                },
                jitter_s: 0.0,
            },
            ErrorPreset::Mems => ErrorModel {
                accel: TriadErrors {
                    noise_density: 1e-3,
                    bias: 0.05,
                    bias_random_walk: 1e-4,
                    scale: 0.002,
                    misalignment_rad: 0.1 * deg,
                    saturation: Some(16.0 * g),
                },
                gyro: TriadErrors {
                    noise_density: 3.5e-4,
                    bias: 0.005,
                    bias_random_walk: 2e-5,
                    scale: 0.002,
                    misalignment_rad: 0.1 * deg,
                    saturation: Some(2000.0 * deg),
                },
                mag: MagErrors {
                    noise_density: 2e-4,
                    hard_iron: 0.05,
                    soft_iron: 0.03,
                    saturation: Some(8.0),
                },
                jitter_s: 5e-5,
            },
            ErrorPreset::Consumer => ErrorModel {
                accel: TriadErrors {
                    noise_density: 3e-3,
                    bias: 0.15,
                    bias_random_walk: 5e-4,
                    scale: 0.01,
                    misalignment_rad: 0.5 * deg,
                    saturation: Some(8.0 * g),
                },
                gyro: TriadErrors {
                    noise_density: 1.2e-3,
                    bias: 0.02,
                    bias_random_walk: 1e-4,
                    scale: 0.01,
                    misalignment_rad: 0.5 * deg,
                    saturation: Some(2000.0 * deg),
                },
                mag: MagErrors {
                    noise_density: 5e-4,
                    hard_iron: 0.2,
                    soft_iron: 0.08,
                    saturation: Some(4.0),
                },
                jitter_s: 1e-3,
            },
        }
    }
}

impl fmt::Display for ErrorPreset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ErrorPreset {
    type Err = SimError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        ErrorPreset::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| SimError::UnknownName {
                what: "errors preset",
                name: s.to_owned(),
                expected: "none, tactical, mems or consumer",
            })
    }
}

fn uniform(rng: &mut ChaCha8Rng, bound: f64) -> f64 {
    if bound == 0.0 {
        0.0
    } else {
        rng.random_range(-bound..=bound)
    }
}

fn uniform3(rng: &mut ChaCha8Rng, bound: f64) -> Vector3<f64> {
    Vector3::new(
        uniform(rng, bound),
        uniform(rng, bound),
        uniform(rng, bound),
    )
}

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(
        rng.sample(StandardNormal),
        rng.sample(StandardNormal),
        rng.sample(StandardNormal),
    )
}

fn clip(v: Vector3<f64>, limit: Option<f64>) -> Vector3<f64> {
    match limit {
        Some(l) => v.map(|x| x.clamp(-l, l)),
        None => v,
    }
}

/// One sensor triad's drawn errors and running state.
#[derive(Debug, Clone, PartialEq)]
pub struct TriadRealisation {
    /// `I + S + M`: scale factor and misalignment (dimensionless).
    pub matrix: Matrix3<f64>,
    /// Constant bias (sensor unit).
    pub bias: Vector3<f64>,
    walk: Vector3<f64>,
    figures: TriadErrors,
}

impl TriadRealisation {
    fn draw(figures: TriadErrors, rng: &mut ChaCha8Rng) -> Self {
        let mut matrix = Matrix3::identity();
        for i in 0..3 {
            matrix[(i, i)] += uniform(rng, figures.scale);
        }
        for i in 0..3 {
            for j in 0..3 {
                if i != j {
                    matrix[(i, j)] = uniform(rng, figures.misalignment_rad);
                }
            }
        }
        TriadRealisation {
            matrix,
            bias: uniform3(rng, figures.bias),
            walk: Vector3::zeros(),
            figures,
        }
    }

    /// The bias now: constant plus random walk (sensor unit).
    pub fn current_bias(&self) -> Vector3<f64> {
        self.bias + self.walk
    }

    fn measure(
        &mut self,
        truth: Vector3<f64>,
        dt: f64,
        rate: f64,
        rng: &mut ChaCha8Rng,
    ) -> Vector3<f64> {
        let f = self.figures;
        if f.bias_random_walk > 0.0 && dt > 0.0 {
            self.walk += normal3(rng) * (f.bias_random_walk * dt.sqrt());
        }
        let noise = if f.noise_density > 0.0 {
            normal3(rng) * (f.noise_density * rate.sqrt())
        } else {
            Vector3::zeros()
        };
        clip(
            self.matrix * truth + self.current_bias() + noise,
            f.saturation,
        )
    }
}

/// The magnetometer's drawn errors.
#[derive(Debug, Clone, PartialEq)]
pub struct MagRealisation {
    /// Soft-iron matrix `A` (symmetric, dimensionless).
    pub soft_iron: Matrix3<f64>,
    /// Hard-iron offset (G).
    pub hard_iron: Vector3<f64>,
    figures: MagErrors,
}

impl MagRealisation {
    fn draw(figures: MagErrors, rng: &mut ChaCha8Rng) -> Self {
        let mut a = Matrix3::identity();
        for i in 0..3 {
            for j in i..3 {
                let e = uniform(rng, figures.soft_iron);
                a[(i, j)] += e;
                if i != j {
                    a[(j, i)] += e;
                }
            }
        }
        MagRealisation {
            soft_iron: a,
            hard_iron: uniform3(rng, figures.hard_iron),
            figures,
        }
    }

    fn measure(&self, truth: Vector3<f64>, rate: f64, rng: &mut ChaCha8Rng) -> Vector3<f64> {
        let noise = if self.figures.noise_density > 0.0 {
            normal3(rng) * (self.figures.noise_density * rate.sqrt())
        } else {
            Vector3::zeros()
        };
        clip(
            self.soft_iron * truth + self.hard_iron + noise,
            self.figures.saturation,
        )
    }
}

/// The errors of one simulated device, drawn from a seed, with one random stream per
/// sensor so that switching the magnetometer off leaves the inertial readings unchanged.
#[derive(Debug, Clone)]
pub struct Device {
    /// Accelerometer errors (m/s²).
    pub accel: TriadRealisation,
    /// Gyroscope errors (rad/s).
    pub gyro: TriadRealisation,
    /// Magnetometer errors (G).
    pub mag: MagRealisation,
    jitter_s: f64,
    rng_accel: ChaCha8Rng,
    rng_gyro: ChaCha8Rng,
    rng_mag: ChaCha8Rng,
    rng_time: ChaCha8Rng,
}

impl Device {
    /// Draws a device's constant errors from `seed`.
    pub fn draw(model: &ErrorModel, seed: u64) -> Device {
        use rand::SeedableRng;
        let stream = |n: u64| {
            let mut r = ChaCha8Rng::seed_from_u64(seed);
            r.set_stream(n);
            r
        };
        let mut constants = stream(0);
        Device {
            accel: TriadRealisation::draw(model.accel, &mut constants),
            gyro: TriadRealisation::draw(model.gyro, &mut constants),
            mag: MagRealisation::draw(model.mag, &mut constants),
            jitter_s: model.jitter_s,
            rng_accel: stream(1),
            rng_gyro: stream(2),
            rng_mag: stream(3),
            rng_time: stream(4),
        }
    }

    /// The accelerometer's reading of a true specific force (m/s²), `dt` after the last.
    pub(crate) fn accel(&mut self, f: Vector3<f64>, dt: f64, rate: f64) -> Vector3<f64> {
        self.accel.measure(f, dt, rate, &mut self.rng_accel)
    }

    /// The gyroscope's reading of a true angular rate (rad/s), `dt` after the last.
    pub(crate) fn gyro(&mut self, w: Vector3<f64>, dt: f64, rate: f64) -> Vector3<f64> {
        self.gyro.measure(w, dt, rate, &mut self.rng_gyro)
    }

    /// The magnetometer's reading of a true field (G).
    pub(crate) fn mag(&mut self, m: Vector3<f64>, rate: f64) -> Vector3<f64> {
        self.mag.measure(m, rate, &mut self.rng_mag)
    }

    /// The timestamp error of the next sample (s), within 40 % of a period.
    pub(crate) fn jitter(&mut self, rate: f64) -> f64 {
        if self.jitter_s == 0.0 {
            return 0.0;
        }
        let limit = 0.4 / rate;
        let j: f64 = self.rng_time.sample(StandardNormal);
        (j * self.jitter_s).clamp(-limit, limit)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flat_default_mount_reads_gravity_up_on_z() {
        let r = Mount::default().body_to_foot();
        // Foot frame is forward-right-down; the body's z must be the foot's -z.
        let z = r * Vector3::z();
        assert!((z + Vector3::z()).norm() < 1e-12);
        assert!((r * Vector3::x() - Vector3::x()).norm() < 1e-12);
    }

    #[test]
    fn the_same_seed_draws_the_same_device() {
        let m = ErrorPreset::Mems.model();
        let (a, b) = (Device::draw(&m, 7), Device::draw(&m, 7));
        assert_eq!(a.accel, b.accel);
        assert_eq!(a.mag, b.mag);
        assert_ne!(Device::draw(&m, 8).gyro, a.gyro);
        assert!(a.gyro.bias.amax() <= 0.005);
    }

    #[test]
    fn the_exact_preset_changes_nothing() {
        let mut d = Device::draw(&ErrorPreset::None.model(), 1);
        let v = Vector3::new(1.0, -2.0, 3.0);
        assert_eq!(d.accel(v, 0.01, 100.0), v);
        assert_eq!(d.gyro(v, 0.01, 100.0), v);
        assert_eq!(d.mag(v, 100.0), v);
        assert!(d.jitter(100.0) == 0.0);
    }
}
