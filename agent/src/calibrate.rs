//! Fitting a whole recording's calibration (Section III-E): the gyro bias from its still
//! periods, the accelerometer bias from still periods in several orientations, and the
//! magnetometer's hard and soft iron from the field seen while turning.

use strider_tracker::Calibration;
use strider_tracker::Sample;
use strider_tracker::calibration::{
    fit_accel_bias, fit_gyro_bias, fit_magnetometer, still_periods,
};

/// What a fit found: the calibration and one line per part, saying what was fitted or why not.
#[derive(Debug, Clone)]
pub struct Fitted {
    /// The corrections.
    pub calibration: Calibration,
    /// One line per part (gyro, accelerometer, magnetometer).
    pub report: Vec<String>,
    /// Whether anything at all was fitted.
    pub anything: bool,
}

/// Fits `samples`; still periods have the angular rate under `still_rad_s` for at least
/// `still_min_s`.
pub fn fit(samples: &[Sample], still_rad_s: f64, still_min_s: f64) -> Fitted {
    let periods = still_periods(samples, still_rad_s, still_min_s);
    let mut cal = Calibration::default();
    let mut report = vec![];
    let mut anything = false;
    match fit_gyro_bias(samples, &periods) {
        Some(b) => {
            cal.gyro_bias_rad_s = b;
            anything = true;
            report.push(format!(
                "gyro bias from {} still periods: {:.5?} rad/s",
                periods.len(),
                b.as_slice()
            ));
        }
        None => report.push(format!(
            "gyro bias: no still period of {still_min_s} s; left at zero"
        )),
    }
    match fit_accel_bias(samples, &periods) {
        Some((b, g)) => {
            cal.accel_bias_m_s2 = b;
            anything = true;
            report.push(format!("accelerometer bias {:.4?} m/s^2 (gravity {g:.4} m/s^2)", b.as_slice()));
        }
        None => report.push(
            "accelerometer bias: not observable (needs still periods in at least four orientations); left at zero".into(),
        ),
    }
    match fit_magnetometer(samples) {
        Ok((hard, soft)) => {
            cal.mag_hard_iron = hard;
            cal.mag_soft_iron = soft;
            anything = true;
            report.push(format!(
                "magnetometer hard iron {:.4?}, soft iron fitted",
                hard.as_slice()
            ));
        }
        Err(e) => report.push(format!("magnetometer: {e}; left uncorrected")),
    }
    Fitted {
        calibration: cal,
        report,
        anything,
    }
}
