//! The foot's pitch axis, found from the data: the principal axis of the swing's angular
//! rate. The paper thresholds the rate about it (its module's y gyro, for how the module
//! sat on its shoe); a real mount's axis has to be found.

use nalgebra::{Matrix3, SymmetricEigen, Unit, Vector3};

/// Principal axis of the swing's angular rate: the foot's pitch axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PitchAxisEstimator {
    scatter: Matrix3<f64>,
    count: usize,
}

/// Swing samples needed before the estimated pitch axis is trusted.
const PITCH_AXIS_MIN_SAMPLES: usize = 200;

impl PitchAxisEstimator {
    /// Nothing seen yet.
    pub fn new() -> Self {
        Self {
            scatter: Matrix3::zeros(),
            count: 0,
        }
    }

    /// Adds one swing sample's angular rate (rad/s).
    pub fn add(&mut self, omega: &Vector3<f64>) {
        self.scatter += omega * omega.transpose();
        self.count += 1;
    }

    /// The pitch axis (body frame, sign arbitrary), once enough swing has been seen.
    pub fn axis(&self) -> Option<Unit<Vector3<f64>>> {
        if self.count < PITCH_AXIS_MIN_SAMPLES {
            return None;
        }
        let eig = SymmetricEigen::new(self.scatter);
        let i = eig.eigenvalues.imax();
        Some(Unit::new_normalize(eig.eigenvectors.column(i).into_owned()))
    }
}

impl Default for PitchAxisEstimator {
    fn default() -> Self {
        Self::new()
    }
}
