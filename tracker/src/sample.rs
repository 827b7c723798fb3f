//! One IMU sample, validated once at the boundary: inside the tracker nothing re-checks it.

use nalgebra::Vector3;

/// One reading of a foot-mounted IMU, in the sensor (body) frame.
///
/// Built only through [`Sample::new`], which rejects NaN and infinities, so the rest of the
/// tracker can trust every field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    t_s: f64,
    accel: Vector3<f64>,
    gyro: Vector3<f64>,
    mag: Option<Vector3<f64>>,
}

/// Why a sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SampleError {
    /// A field is NaN or infinite.
    #[error("{field} is not a finite number ({value})")]
    NotFinite {
        /// The field's name (`t_s`, `ax`, ..., `mz`).
        field: &'static str,
        /// The value that was refused.
        value: f64,
    },
}

const NAMES: [[&str; 3]; 3] = [["ax", "ay", "az"], ["gx", "gy", "gz"], ["mx", "my", "mz"]];

fn check(field: &'static str, value: f64) -> Result<(), SampleError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(SampleError::NotFinite { field, value })
    }
}

fn check_vec(names: [&'static str; 3], v: &Vector3<f64>) -> Result<(), SampleError> {
    for (name, value) in names.into_iter().zip(v.iter()) {
        check(name, *value)?;
    }
    Ok(())
}

impl Sample {
    /// A sample at time `t_s` (seconds, the input's clock) with specific force `accel`
    /// (m/s^2), angular rate `gyro` (rad/s) and, where the device has one, the magnetic
    /// field `mag` (any consistent unit; the recordings use Gauss).
    pub fn new(
        t_s: f64,
        accel: Vector3<f64>,
        gyro: Vector3<f64>,
        mag: Option<Vector3<f64>>,
    ) -> Result<Self, SampleError> {
        check("t_s", t_s)?;
        check_vec(NAMES[0], &accel)?;
        check_vec(NAMES[1], &gyro)?;
        if let Some(m) = &mag {
            check_vec(NAMES[2], m)?;
        }
        Ok(Self {
            t_s,
            accel,
            gyro,
            mag,
        })
    }

    /// Time of the sample (s).
    pub fn t_s(&self) -> f64 {
        self.t_s
    }

    /// Specific force in the body frame (m/s^2).
    pub fn accel(&self) -> &Vector3<f64> {
        &self.accel
    }

    /// Angular rate in the body frame (rad/s).
    pub fn gyro(&self) -> &Vector3<f64> {
        &self.gyro
    }

    /// Magnetic field in the body frame, if the device has a magnetometer.
    pub fn mag(&self) -> Option<&Vector3<f64>> {
        self.mag.as_ref()
    }

    /// The same sample with its vectors replaced (used by calibration, which keeps values
    /// finite for finite inputs).
    pub(crate) fn with_vectors(
        &self,
        accel: Vector3<f64>,
        gyro: Vector3<f64>,
        mag: Option<Vector3<f64>>,
    ) -> Self {
        Self {
            t_s: self.t_s,
            accel,
            gyro,
            mag,
        }
    }

    /// The same sample without its magnetometer reading.
    pub fn without_mag(&self) -> Self {
        Self { mag: None, ..*self }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_nan_and_infinity_and_names_the_field() {
        let ok = Vector3::new(0.0, 0.0, 9.81);
        let bad = Vector3::new(0.0, f64::NAN, 0.0);
        assert!(Sample::new(0.0, ok, ok, None).is_ok());
        let err = Sample::new(0.0, ok, bad, None).unwrap_err();
        assert!(matches!(err, SampleError::NotFinite { field: "gy", .. }));
        let err = Sample::new(f64::INFINITY, ok, ok, None).unwrap_err();
        assert!(matches!(err, SampleError::NotFinite { field: "t_s", .. }));
        let err =
            Sample::new(0.0, ok, ok, Some(Vector3::new(0.0, 0.0, f64::NEG_INFINITY))).unwrap_err();
        assert!(matches!(err, SampleError::NotFinite { field: "mz", .. }));
    }
}
