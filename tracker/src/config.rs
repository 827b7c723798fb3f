//! The tracker's settings, fixed at construction, with defaults that work on every
//! recording in `../shared/data` at its own rate.

use crate::calibration::Calibration;
use crate::stance::StanceConfig;
use serde::{Deserialize, Serialize};

/// Heading updates from the magnetometer (Sections III-B and III-C).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HeadingConfig {
    /// Use the magnetometer when the samples carry one.
    pub use_magnetometer: bool,
    /// Magnetic declination (rad), positive when magnetic north is east of true north.
    pub declination_rad: f64,
    /// Fraction of the heading error seen in a stance that is corrected there: 1 is the
    /// paper's full reset, smaller values trust the gyroscope more. Indoors the field is
    /// bent by the building, so the default trusts the gyroscope more.
    pub gain: f64,
    /// A stance's field is disturbed when its strength differs from the reference by more
    /// than this fraction.
    pub max_strength_deviation: f64,
    /// ... or its dip angle differs from the reference by more than this (rad).
    pub max_dip_deviation_rad: f64,
    /// ... or the compass disagrees with the gyro's heading by more than this (rad).
    pub max_innovation_rad: f64,
}

impl Default for HeadingConfig {
    fn default() -> Self {
        Self {
            use_magnetometer: true,
            declination_rad: 0.0,
            gain: 0.1,
            max_strength_deviation: 0.08,
            max_dip_deviation_rad: 4f64.to_radians(),
            max_innovation_rad: 10f64.to_radians(),
        }
    }
}

/// Which of the paper's drift reductions are on (all of them by default; switching one off
/// is for ablation studies).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Methods {
    /// Zero-velocity update in every stance (III-C). Off (for ablation) the velocity is
    /// carried through stances and the swing de-drift, which rests on it, is off too.
    pub zero_velocity_update: bool,
    /// Attitude reset from gravity (and the compass, when used) in every stance (III-C).
    pub attitude_update: bool,
    /// Constant global-acceleration "bias" removed from each swing (III-D).
    pub swing_accel_correction: bool,
    /// Constant gyro "bias" removed from each swing from the attitude mismatch (III-D).
    /// Off by default: on the real recordings the tilt measured in the first instants of a
    /// stance (heel strike) is too noisy for it, and it lengthens no track's accuracy (see
    /// `docs/accuracy.md`).
    pub swing_gyro_correction: bool,
    /// Gyro bias estimated from the standing start (III-E).
    pub standing_gyro_bias: bool,
    /// Gyro bias tracked across strides from the stance tilt mismatches (III-D's gyro
    /// "bias", accumulated over strides).
    pub gyro_bias_tracking: bool,
}

impl Default for Methods {
    fn default() -> Self {
        Self {
            zero_velocity_update: true,
            attitude_update: true,
            swing_accel_correction: true,
            swing_gyro_correction: false,
            standing_gyro_bias: true,
            gyro_bias_tracking: true,
        }
    }
}

/// All the tracker's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackerConfig {
    /// Stance detection.
    pub stance: StanceConfig,
    /// Magnetometer heading.
    pub heading: HeadingConfig,
    /// Which corrections run.
    pub methods: Methods,
    /// Corrections applied to every sample.
    pub calibration: Calibration,
    /// The standing start must last at least this long (s); gravity and the gyro bias are
    /// measured over it.
    pub min_standing_start_s: f64,
    /// In stance, a sample whose angular rate is within a margin of the stance's least is
    /// still, and the next stride's integration starts from the latest such sample. The
    /// margin is three times the gyro noise measured at the standing start, and at least
    /// this (rad/s).
    pub still_margin_rad_s: f64,
    /// A swing longer than this (s) is closed without correction and flagged.
    pub max_swing_s: f64,
    /// A gap between samples longer than this (s) is never integrated across.
    pub max_gap_s: f64,
    /// The highest sample rate the swing buffer is sized for (Hz); at higher rates long
    /// swings are closed earlier, and flagged.
    pub max_rate_hz: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            stance: StanceConfig::default(),
            heading: HeadingConfig::default(),
            methods: Methods::default(),
            calibration: Calibration::default(),
            min_standing_start_s: 0.4,
            still_margin_rad_s: 0.0,
            max_swing_s: 4.0,
            max_gap_s: 0.5,
            max_rate_hz: 1000.0,
        }
    }
}
