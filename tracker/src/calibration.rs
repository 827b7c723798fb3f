//! Sensor calibration (Section III-E): gyro bias from still periods, accelerometer bias
//! from still periods in several orientations, and the magnetometer's hard-iron offset and
//! soft-iron ellipse-to-circle correction fitted from a recording of the sensor being
//! turned.
//!
//! Fitting works on a whole recording (it is an offline step, `strider-agent calibrate`);
//! applying a [`Calibration`] is a per-sample step inside the tracker.

use crate::sample::Sample;
use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, SymmetricEigen, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Corrections applied to every sample before tracking.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Subtracted from the angular rate (rad/s).
    pub gyro_bias_rad_s: Vector3<f64>,
    /// Subtracted from the specific force (m/s^2).
    pub accel_bias_m_s2: Vector3<f64>,
    /// Hard-iron offset, subtracted from the field (field units, Gauss in the recordings).
    pub mag_hard_iron: Vector3<f64>,
    /// Soft-iron correction applied after the offset: `m' = W (m - hard_iron)`.
    pub mag_soft_iron: Matrix3<f64>,
}

impl Default for Calibration {
    fn default() -> Self {
        Self {
            gyro_bias_rad_s: Vector3::zeros(),
            accel_bias_m_s2: Vector3::zeros(),
            mag_hard_iron: Vector3::zeros(),
            mag_soft_iron: Matrix3::identity(),
        }
    }
}

impl Calibration {
    /// The corrected sample.
    pub fn apply(&self, s: &Sample) -> Sample {
        s.with_vectors(
            s.accel() - self.accel_bias_m_s2,
            s.gyro() - self.gyro_bias_rad_s,
            s.mag().map(|m| self.correct_mag(m)),
        )
    }

    /// The corrected magnetic field.
    pub fn correct_mag(&self, m: &Vector3<f64>) -> Vector3<f64> {
        self.mag_soft_iron * (m - self.mag_hard_iron)
    }
}

/// Why a calibration could not be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// No still period long enough was found.
    #[error(
        "no still period of at least {min_s} s (gyro under {gyro_rad_s} rad/s) in the recording"
    )]
    NoStillPeriod {
        /// Required length (s).
        min_s: f64,
        /// Gyro-norm threshold used (rad/s).
        gyro_rad_s: f64,
    },
    /// The recording has no magnetometer columns.
    #[error("the recording has no magnetometer")]
    NoMagnetometer,
    /// The magnetometer samples do not span enough directions for a fit.
    #[error("the magnetometer fit is degenerate: {0}")]
    Degenerate(&'static str),
}

/// A stretch of samples `start..end` during which the sensor was still.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StillPeriod {
    /// Index of the first sample.
    pub start: usize,
    /// One past the last sample.
    pub end: usize,
}

/// Finds the still periods: gyro norm under `gyro_rad_s` (rad/s) for at least `min_s` (s).
pub fn still_periods(samples: &[Sample], gyro_rad_s: f64, min_s: f64) -> Vec<StillPeriod> {
    let mut out = vec![];
    let mut start: Option<usize> = None;
    let close = |start: usize, end: usize, out: &mut Vec<StillPeriod>| {
        if samples[end - 1].t_s() - samples[start].t_s() >= min_s {
            out.push(StillPeriod { start, end });
        }
    };
    for (i, s) in samples.iter().enumerate() {
        let still = s.gyro().norm() < gyro_rad_s;
        match (still, start) {
            (true, None) => start = Some(i),
            (false, Some(s0)) => {
                close(s0, i, &mut out);
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s0) = start {
        close(s0, samples.len(), &mut out);
    }
    out
}

fn mean_of(samples: &[Sample], f: impl Fn(&Sample) -> Vector3<f64>) -> Vector3<f64> {
    samples.iter().map(f).sum::<Vector3<f64>>() / samples.len().max(1) as f64
}

/// The gyro bias (rad/s): the long-term average of the angular rate over all still periods.
pub fn fit_gyro_bias(samples: &[Sample], periods: &[StillPeriod]) -> Option<Vector3<f64>> {
    let n: usize = periods.iter().map(|p| p.end - p.start).sum();
    if n == 0 {
        return None;
    }
    let sum: Vector3<f64> = periods
        .iter()
        .flat_map(|p| &samples[p.start..p.end])
        .map(|s| *s.gyro())
        .sum();
    Some(sum / n as f64)
}

/// Accelerometer bias (m/s^2) and local gravity (m/s^2) from still periods in different
/// orientations: the mean specific forces lie on a sphere of radius |g| around the bias.
///
/// The orientation of each period need not be known, but at least four periods must point
/// gravity along clearly different axes; otherwise the bias is not observable and `None`
/// is returned.
pub fn fit_accel_bias(samples: &[Sample], periods: &[StillPeriod]) -> Option<(Vector3<f64>, f64)> {
    let means: Vec<Vector3<f64>> = periods
        .iter()
        .map(|p| mean_of(&samples[p.start..p.end], |s| *s.accel()))
        .collect();
    if means.len() < 4 {
        return None;
    }
    // spread of directions: the scatter of unit vectors must not be flat
    let scatter: Matrix3<f64> = means
        .iter()
        .map(|m| {
            let u = m.normalize();
            u * u.transpose()
        })
        .sum::<Matrix3<f64>>()
        / means.len() as f64;
    let eig = SymmetricEigen::new(scatter);
    if eig.eigenvalues.min() < 0.05 {
        return None;
    }
    // |f|^2 = 2 f.b + (g^2 - |b|^2): linear in (b, c)
    let a = DMatrix::from_fn(
        means.len(),
        4,
        |i, j| if j < 3 { 2.0 * means[i][j] } else { 1.0 },
    );
    let y = DVector::from_iterator(means.len(), means.iter().map(|m| m.norm_squared()));
    let p = a.svd(true, true).solve(&y, 1e-12).ok()?;
    let b = Vector3::new(p[0], p[1], p[2]);
    let g2 = p[3] + b.norm_squared();
    (g2 > 0.0).then(|| (b, g2.sqrt()))
}

/// Hard- and soft-iron correction from a recording of the sensor being turned.
///
/// When the field samples span all three dimensions, an ellipsoid
/// `(m - c)^T A (m - c) = 1` is fitted by linear least squares and `W = A^(1/2)` (scaled to
/// keep the mean radius, so the unit is unchanged) maps it onto a sphere. When the sensor
/// was turned in one plane only (the paper's method: rotate it on a horizontal plane), an
/// ellipse is fitted in that plane and made a circle by scaling along its axes, the
/// generalisation of the paper's rotate-by-45-degrees, scale, rotate-back.
pub fn fit_magnetometer(
    samples: &[Sample],
) -> Result<(Vector3<f64>, Matrix3<f64>), CalibrationError> {
    let m: Vec<Vector3<f64>> = samples.iter().filter_map(|s| s.mag().copied()).collect();
    if m.is_empty() {
        return Err(CalibrationError::NoMagnetometer);
    }
    if m.len() < 20 {
        return Err(CalibrationError::Degenerate("fewer than 20 field samples"));
    }
    let mean = m.iter().sum::<Vector3<f64>>() / m.len() as f64;
    let cov = m
        .iter()
        .map(|v| (v - mean) * (v - mean).transpose())
        .sum::<Matrix3<f64>>()
        / m.len() as f64;
    let eig = SymmetricEigen::new(cov);
    let (lo, hi) = (eig.eigenvalues.min(), eig.eigenvalues.max());
    if hi <= 0.0 {
        return Err(CalibrationError::Degenerate(
            "the field never changed: the sensor was not turned",
        ));
    }
    if lo / hi > 0.02 {
        fit_ellipsoid(&m, mean)
    } else {
        fit_planar_ellipse(&m, mean, &eig)
    }
}

/// How the directions of the field, corrected by `cal`, spread over the sphere: the
/// eigenvalues, smallest first, of the mean of `u u^T` over the unit corrected field
/// vectors `u`. They sum to 1: a third each when the sensor was turned to face every way,
/// (0, 1/2, 1/2) when it was turned about one axis only, (0, 0, 1) when it was not turned.
/// `None` without field samples.
pub fn field_spread(samples: &[Sample], cal: &Calibration) -> Option<[f64; 3]> {
    let mut n = 0usize;
    let mut scatter = Matrix3::zeros();
    for m in samples.iter().filter_map(Sample::mag) {
        let u = cal.correct_mag(m);
        let norm = u.norm();
        if norm > 0.0 {
            let u = u / norm;
            scatter += u * u.transpose();
            n += 1;
        }
    }
    if n == 0 {
        return None;
    }
    let mut e: Vec<f64> = SymmetricEigen::new(scatter / n as f64)
        .eigenvalues
        .iter()
        .copied()
        .collect();
    e.sort_by(f64::total_cmp);
    Some([e[0], e[1], e[2]])
}

/// The magnitude of a field over a recording: its mean and its coefficient of variation
/// (standard deviation over mean), summed as the samples come.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Magnitude {
    n: u64,
    sum: f64,
    sum_sq: f64,
}

impl Magnitude {
    /// Adds one field vector.
    pub fn add(&mut self, m: &Vector3<f64>) {
        let v = m.norm();
        self.n += 1;
        self.sum += v;
        self.sum_sq += v * v;
    }

    /// Field vectors added.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// The mean magnitude (0 with none).
    pub fn mean(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            self.sum / self.n as f64
        }
    }

    /// The coefficient of variation (0 with fewer than two, or a zero mean).
    pub fn variation(&self) -> f64 {
        let mean = self.mean();
        if self.n < 2 || mean <= 0.0 {
            return 0.0;
        }
        let var = (self.sum_sq / self.n as f64 - mean * mean).max(0.0);
        var.sqrt() / mean
    }
}

fn fit_ellipsoid(
    m: &[Vector3<f64>],
    mean: Vector3<f64>,
) -> Result<(Vector3<f64>, Matrix3<f64>), CalibrationError> {
    // centre the data for conditioning, fit, then shift back
    let scale = m.iter().map(|v| (v - mean).norm()).sum::<f64>() / m.len() as f64;
    let rows: Vec<[f64; 9]> = m
        .iter()
        .map(|v| {
            let p = (v - mean) / scale;
            [
                p.x * p.x,
                p.y * p.y,
                p.z * p.z,
                2.0 * p.x * p.y,
                2.0 * p.x * p.z,
                2.0 * p.y * p.z,
                2.0 * p.x,
                2.0 * p.y,
                2.0 * p.z,
            ]
        })
        .collect();
    let a = DMatrix::from_fn(rows.len(), 9, |i, j| rows[i][j]);
    let y = DVector::from_element(rows.len(), 1.0);
    let p = a
        .svd(true, true)
        .solve(&y, 1e-12)
        .map_err(|_| CalibrationError::Degenerate("least squares failed"))?;
    #[rustfmt::skip]
    let q = Matrix3::new(p[0], p[3], p[4],
                         p[3], p[1], p[5],
                         p[4], p[5], p[2]);
    let lin = Vector3::new(p[6], p[7], p[8]);
    let q_inv = q
        .try_inverse()
        .ok_or(CalibrationError::Degenerate("singular ellipsoid"))?;
    let c = -q_inv * lin;
    let k = 1.0 + c.dot(&(q * c));
    let shape = q / k;
    let eig = SymmetricEigen::new(shape);
    if eig.eigenvalues.min() <= 0.0 {
        return Err(CalibrationError::Degenerate(
            "the fitted surface is not an ellipsoid",
        ));
    }
    // W = shape^(1/2) * mean radius, so the corrected field keeps its magnitude
    let radii = eig.eigenvalues.map(|l| 1.0 / l.sqrt());
    let mean_radius = (radii.x * radii.y * radii.z).cbrt();
    let sqrt = eig.eigenvectors
        * Matrix3::from_diagonal(&eig.eigenvalues.map(f64::sqrt))
        * eig.eigenvectors.transpose();
    Ok((mean + c * scale, sqrt * mean_radius))
}

fn fit_planar_ellipse(
    m: &[Vector3<f64>],
    mean: Vector3<f64>,
    eig: &SymmetricEigen<f64, nalgebra::U3>,
) -> Result<(Vector3<f64>, Matrix3<f64>), CalibrationError> {
    // plane basis: the two largest principal directions
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let e1: Vector3<f64> = eig.eigenvectors.column(idx[0]).into_owned();
    let e2: Vector3<f64> = eig.eigenvectors.column(idx[1]).into_owned();
    let scale = m.iter().map(|v| (v - mean).norm()).sum::<f64>() / m.len() as f64;
    let pts: Vec<Vector2<f64>> = m
        .iter()
        .map(|v| Vector2::new((v - mean).dot(&e1), (v - mean).dot(&e2)) / scale)
        .collect();
    let a = DMatrix::from_fn(pts.len(), 5, |i, j| {
        let p = pts[i];
        [p.x * p.x, p.y * p.y, 2.0 * p.x * p.y, 2.0 * p.x, 2.0 * p.y][j]
    });
    let y = DVector::from_element(pts.len(), 1.0);
    let p = a
        .svd(true, true)
        .solve(&y, 1e-12)
        .map_err(|_| CalibrationError::Degenerate("least squares failed"))?;
    let q = Matrix2::new(p[0], p[2], p[2], p[1]);
    let lin = Vector2::new(p[3], p[4]);
    let q_inv = q
        .try_inverse()
        .ok_or(CalibrationError::Degenerate("singular ellipse"))?;
    let c = -q_inv * lin;
    let k = 1.0 + c.dot(&(q * c));
    let shape = q / k;
    let e = SymmetricEigen::new(shape);
    if e.eigenvalues.min() <= 0.0 {
        return Err(CalibrationError::Degenerate(
            "the fitted curve is not an ellipse",
        ));
    }
    let mean_radius = (1.0 / (e.eigenvalues.x * e.eigenvalues.y).sqrt()).sqrt();
    let sqrt2 = e.eigenvectors
        * Matrix2::from_diagonal(&e.eigenvalues.map(f64::sqrt))
        * e.eigenvectors.transpose()
        * mean_radius;
    // lift the in-plane correction to 3-D; the normal axis is left as it is
    let basis = Matrix3::from_columns(&[e1, e2, e1.cross(&e2)]);
    let mut w_local = Matrix3::identity();
    w_local.fixed_view_mut::<2, 2>(0, 0).copy_from(&sqrt2);
    let w = basis * w_local * basis.transpose();
    let centre = mean + (e1 * c.x + e2 * c.y) * scale;
    Ok((centre, w))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::Rotation3;

    fn sample(t: f64, a: Vector3<f64>, g: Vector3<f64>, m: Option<Vector3<f64>>) -> Sample {
        Sample::new(t, a, g, m).unwrap()
    }

    #[test]
    fn gyro_bias_is_the_mean_over_still_periods_only() {
        let bias = Vector3::new(0.01, -0.02, 0.005);
        let mut v = vec![];
        for i in 0..600 {
            let t = i as f64 * 0.01;
            let moving = (200..400).contains(&i);
            let g = if moving {
                Vector3::new(0.0, 3.0, 0.0)
            } else {
                bias
            };
            v.push(sample(t, Vector3::new(0.0, 0.0, 9.8), g, None));
        }
        let periods = still_periods(&v, 0.1, 1.0);
        assert_eq!(
            periods,
            vec![
                StillPeriod { start: 0, end: 200 },
                StillPeriod {
                    start: 400,
                    end: 600
                }
            ]
        );
        assert_relative_eq!(fit_gyro_bias(&v, &periods).unwrap(), bias, epsilon = 1e-12);
    }

    #[test]
    fn accel_bias_from_six_faces() {
        let bias = Vector3::new(0.05, -0.08, 0.12);
        let g = 9.79;
        let mut v = vec![];
        let faces = [
            Vector3::x(),
            -Vector3::x(),
            Vector3::y(),
            -Vector3::y(),
            Vector3::z(),
            -Vector3::z(),
        ];
        let mut t = 0.0;
        for face in faces {
            for _ in 0..100 {
                v.push(sample(t, face * g + bias, Vector3::zeros(), None));
                t += 0.01;
            }
            for _ in 0..10 {
                v.push(sample(
                    t,
                    face * g + bias,
                    Vector3::new(2.0, 0.0, 0.0),
                    None,
                ));
                t += 0.01;
            }
        }
        let periods = still_periods(&v, 0.1, 0.5);
        assert_eq!(periods.len(), 6);
        let (b, g_fit) = fit_accel_bias(&v, &periods).unwrap();
        assert_relative_eq!(b, bias, epsilon = 1e-9);
        assert_relative_eq!(g_fit, g, epsilon = 1e-9);
    }

    #[test]
    fn accel_bias_is_unobservable_from_one_orientation() {
        let v: Vec<Sample> = (0..300)
            .map(|i| {
                sample(
                    i as f64 * 0.01,
                    Vector3::new(0.0, 0.0, 9.8),
                    Vector3::zeros(),
                    None,
                )
            })
            .collect();
        let periods = still_periods(&v, 0.1, 0.5);
        assert!(fit_accel_bias(&v, &periods).is_none());
    }

    fn distorted_turns(planar: bool) -> (Vec<Sample>, Vector3<f64>, Matrix3<f64>, f64) {
        let earth = Vector3::new(0.2, 0.0, 0.45);
        let hard = Vector3::new(0.1, -0.05, 0.2);
        #[rustfmt::skip]
        let soft = Matrix3::new(1.2, 0.1, 0.0,
                                0.1, 0.85, 0.05,
                                0.0, 0.05, 1.0);
        let mut v = vec![];
        for i in 0..2000 {
            let t = i as f64 * 0.01;
            let r = if planar {
                Rotation3::from_euler_angles(0.0, 0.0, t * 0.7)
            } else {
                Rotation3::from_euler_angles(t * 0.31, t * 0.17, t * 0.7)
            };
            let m_true = r.inverse() * earth;
            v.push(sample(
                t,
                Vector3::new(0.0, 0.0, 9.8),
                Vector3::zeros(),
                Some(soft * m_true + hard),
            ));
        }
        (v, hard, soft, earth.norm())
    }

    #[test]
    fn ellipsoid_fit_undoes_hard_and_soft_iron() {
        let (v, hard, _soft, strength) = distorted_turns(false);
        let (c, w) = fit_magnetometer(&v).unwrap();
        assert_relative_eq!(c, hard, epsilon = 1e-6);
        let cal = Calibration {
            mag_hard_iron: c,
            mag_soft_iron: w,
            ..Default::default()
        };
        let norms: Vec<f64> = v
            .iter()
            .map(|s| cal.correct_mag(s.mag().unwrap()).norm())
            .collect();
        let mean = norms.iter().sum::<f64>() / norms.len() as f64;
        for n in &norms {
            assert_relative_eq!(*n, mean, max_relative = 1e-6);
        }
        // the fit keeps the unit: the mean radius is within 10 % of the true strength
        assert!((mean / strength - 1.0).abs() < 0.1, "{mean} vs {strength}");
    }

    #[test]
    fn planar_turns_make_the_ellipse_a_circle() {
        let (v, _, _, _) = distorted_turns(true);
        let (c, w) = fit_magnetometer(&v).unwrap();
        let cal = Calibration {
            mag_hard_iron: c,
            mag_soft_iron: w,
            ..Default::default()
        };
        // the corrected field lies on a circle about the origin
        let radii: Vec<f64> = v
            .iter()
            .map(|s| cal.correct_mag(s.mag().unwrap()).norm())
            .collect();
        let mean = radii.iter().sum::<f64>() / radii.len() as f64;
        for r in &radii {
            assert_relative_eq!(*r, mean, max_relative = 1e-6);
        }
    }

    #[test]
    fn a_sensor_never_turned_is_refused() {
        let v: Vec<Sample> = (0..100)
            .map(|i| sample(i as f64, Vector3::z(), Vector3::zeros(), Some(Vector3::x())))
            .collect();
        assert!(matches!(
            fit_magnetometer(&v),
            Err(CalibrationError::Degenerate(_))
        ));
        let v: Vec<Sample> = v.iter().map(Sample::without_mag).collect();
        assert_eq!(fit_magnetometer(&v), Err(CalibrationError::NoMagnetometer));
    }

    #[test]
    fn the_field_spread_tells_every_axis_from_one_axis_from_none() {
        let field = |dirs: &[Vector3<f64>]| -> Vec<Sample> {
            dirs.iter()
                .enumerate()
                .map(|(i, d)| {
                    sample(
                        i as f64 * 0.01,
                        Vector3::new(0.0, 0.0, 9.8),
                        Vector3::zeros(),
                        Some(d * 0.5),
                    )
                })
                .collect()
        };
        let cal = Calibration::default();
        // a spiral over the whole sphere
        let n = 2000;
        let sphere: Vec<Vector3<f64>> = (0..n)
            .map(|k| {
                let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
                let a = k as f64 * 2.399_963;
                let r = (1.0 - z * z).sqrt();
                Vector3::new(r * a.cos(), r * a.sin(), z)
            })
            .collect();
        let e = field_spread(&field(&sphere), &cal).unwrap();
        for v in e {
            assert!((v - 1.0 / 3.0).abs() < 0.01, "{e:?}");
        }
        let circle: Vec<Vector3<f64>> = (0..n)
            .map(|k| {
                let a = k as f64 / n as f64 * std::f64::consts::TAU;
                Vector3::new(a.cos(), a.sin(), 0.0)
            })
            .collect();
        let e = field_spread(&field(&circle), &cal).unwrap();
        assert!(
            e[0] < 1e-9 && (e[1] - 0.5).abs() < 0.01 && (e[2] - 0.5).abs() < 0.01,
            "{e:?}"
        );
        let e = field_spread(&field(&vec![Vector3::new(0.6, 0.0, 0.8); 100]), &cal).unwrap();
        assert!(
            e[0] < 1e-9 && e[1] < 1e-9 && (e[2] - 1.0).abs() < 1e-9,
            "{e:?}"
        );
        assert_eq!(field_spread(&[], &cal), None);
        let mut m = Magnitude::default();
        for v in [1.0, 1.2, 0.8] {
            m.add(&Vector3::new(v, 0.0, 0.0));
        }
        assert!((m.mean() - 1.0).abs() < 1e-12);
        assert!(
            (m.variation() - (0.08f64 / 3.0).sqrt()).abs() < 1e-12,
            "{}",
            m.variation()
        );
    }
}
