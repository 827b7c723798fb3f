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
    /// stance (heel strike) is too noisy for it, and it improved no track of issue 8's
    /// study (`git show 4387902:docs/accuracy.md`).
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

/// Which engine turns samples into strides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Engine {
    /// The method of the paper: swing integration with its drift corrections, attitude
    /// reset in every stance.
    Paper,
    /// The error-state Kalman filter with zero-velocity, zero-rate and compass updates
    /// and a smoothing pass per stride. The default: it wins on the real recordings
    /// (`docs/accuracy.md`).
    #[default]
    Ekf,
}

impl Engine {
    /// The name used on the command line and in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::Ekf => "ekf",
        }
    }
}

/// The filter engine's noise model and updates. Noise densities are continuous-time, so
/// the same values serve any sample rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FilterConfig {
    /// Accelerometer white noise, as the model sees it (m/s^2/sqrt(Hz)): the sensor's and
    /// the strap-down model's errors in a moving foot.
    pub accel_noise: f64,
    /// Gyro white noise (rad/s/sqrt(Hz)).
    pub gyro_noise: f64,
    /// Accelerometer bias random walk (m/s^3/sqrt(Hz)).
    pub accel_bias_walk: f64,
    /// Gyro bias random walk (rad/s^2/sqrt(Hz)).
    pub gyro_bias_walk: f64,
    /// Zero-velocity update noise (m/s) ...
    pub zupt_sigma_m_s: f64,
    /// ... and the sensor's height over the foot's point of contact (m): a foot rolling at
    /// rate w moves the sensor at up to w times this, which adds to the noise.
    pub zupt_lever_m: f64,
    /// The sensor's height over the point the foot rolls about in stance (m): the
    /// zero-velocity update expects the velocity a foot rolling at the measured rate gives
    /// a sensor that high, `(R w) x up` times it, instead of zero (0: expects zero).
    pub roll_height_m: f64,
    /// Stance samples whose rate exceeds the stance's least by more than this (rad/s) are
    /// the foot landing or rolling off: no zero-velocity update there.
    pub zupt_rate_margin_rad_s: f64,
    /// Zero-angular-rate update on the still samples of a stance.
    pub zero_rate_update: bool,
    /// Its noise (rad/s).
    pub zaru_sigma_rad_s: f64,
    /// ... applied only where the bias-corrected rate is under this (rad/s): a foot that
    /// still rolls over its stance is not at rest.
    pub zaru_max_rate_rad_s: f64,
    /// ... and only once the stance has lasted this long (s): a standing pause, not the
    /// instants of a walking stance, whose slow roll is always the same way.
    pub zaru_after_s: f64,
    /// At the end of each stance, update the tilt from the mean specific force of its
    /// quiet samples (the paper's attitude update, as a measurement) ...
    pub tilt_update: bool,
    /// ... with this noise on each horizontal component (m/s^2).
    pub tilt_sigma_m_s2: f64,
    /// Compass heading update noise (rad).
    pub heading_sigma_rad: f64,
    /// Height pseudo-measurement noise for a level stride (m).
    pub level_sigma_m: f64,
    /// Initial uncertainty of the tilt from the standing start (rad).
    pub initial_tilt_sigma_rad: f64,
    /// Initial uncertainty of the heading (rad); without a compass the heading defines
    /// north and is exact by definition.
    pub initial_heading_sigma_rad: f64,
    /// Initial accelerometer bias uncertainty (m/s^2).
    pub initial_accel_bias_sigma_m_s2: f64,
    /// Initial gyro bias uncertainty when the standing start measured it (rad/s) ...
    pub initial_gyro_bias_sigma_rad_s: f64,
    /// ... and when it did not.
    pub unknown_gyro_bias_sigma_rad_s: f64,
    /// A stance confirmed less than this (s) after the last one ended is the same stance:
    /// the rate rose for an instant within it. A running foot swings for 0.3 s or more.
    pub min_swing_s: f64,
    /// The covariance is carried forward in steps of at least this (s), with the step's
    /// mean specific force and attitude, and always before an update: in a swing that
    /// halves its cost at 200 Hz (and more at higher rates); 0 is every sample.
    pub covariance_step_s: f64,
    /// Smooth each stance's first position with the samples until it is confirmed.
    pub smoothing: bool,
    /// A swing sample whose estimated speed exceeds this (m/s) starts no stance, however
    /// still the gyro (0: no gate) ...
    pub zv_gate_m_s: f64,
    /// ... unless its speed is under this fraction of the swing's peak speed so far ...
    pub zv_gate_ratio: f64,
    /// ... or the swing has lasted this many times the recent swings' median ...
    pub zv_gate_escape: f64,
    /// ... or its peak rate so far is under this (rad/s): no gate in a gentle swing.
    pub zv_gate_min_peak_rad_s: f64,
    /// The rate a gyro on its rail may be missing (rad/s): the attitude's uncertainty grows
    /// by it about a saturated axis (0: saturation ignored).
    pub saturation_sigma_rad_s: f64,
    /// A swing whose peak rate is under this fraction of the recent swings' median peak
    /// is the foot shifting within one stance, not a stride (0: no such rule).
    pub min_swing_peak_ratio: f64,
}

/// The noise settings were chosen by a search over the nine recordings of `../shared/data`
/// at once (issue 8; `git show 4387902:docs/accuracy.md`, "How the defaults were chosen");
/// the gates, the roll height and the saturation noise on both folders, checked by
/// cross-validation (`docs/accuracy.md`, "Per class").
impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            accel_noise: 0.25,
            gyro_noise: 0.004,
            accel_bias_walk: 1e-3,
            gyro_bias_walk: 1e-4,
            zupt_sigma_m_s: 0.01,
            zupt_lever_m: 0.2,
            roll_height_m: 0.045,
            zupt_rate_margin_rad_s: 0.02,
            zero_rate_update: true,
            zaru_sigma_rad_s: 0.005,
            zaru_max_rate_rad_s: 0.05,
            zaru_after_s: 1.0,
            tilt_update: true,
            tilt_sigma_m_s2: 0.5,
            heading_sigma_rad: 0.09,
            level_sigma_m: 0.01,
            initial_tilt_sigma_rad: 1f64.to_radians(),
            initial_heading_sigma_rad: 0.1f64.to_radians(),
            initial_accel_bias_sigma_m_s2: 0.05,
            initial_gyro_bias_sigma_rad_s: 0.002,
            unknown_gyro_bias_sigma_rad_s: 0.02,
            smoothing: true,
            covariance_step_s: 0.01,
            min_swing_s: 0.2,
            zv_gate_m_s: 0.5,
            zv_gate_ratio: 0.3,
            zv_gate_escape: 0.75,
            zv_gate_min_peak_rad_s: 3.0,
            min_swing_peak_ratio: 0.3,
            saturation_sigma_rad_s: 10.0,
        }
    }
}

/// All the tracker's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackerConfig {
    /// The engine.
    #[serde(default)]
    pub engine: Engine,
    /// The filter engine's settings.
    #[serde(default)]
    pub filter: FilterConfig,
    /// A stride whose height changes by no more than this (m) is level: its height change
    /// is held at zero (0 switches the hold off). On the real recordings flat strides
    /// change by at most 0.06 m (a few outliers to 0.14 m), stair strides by 0.12 m (a
    /// first or last step) to 0.39 m. Ramps gentler than about 1 in 14 are held flat (a
    /// ramp at the usual 1 in 12 limit rises 0.12 m over a 1.4 m stride, and is kept).
    #[serde(default = "default_level_band_m")]
    pub level_band_m: f64,
    /// Stance detection.
    pub stance: StanceConfig,
    /// Magnetometer heading.
    pub heading: HeadingConfig,
    /// Building heading: straight strides along a corridor measure the heading's drift.
    #[serde(default)]
    pub building: crate::building::BuildingConfig,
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
            engine: Engine::default(),
            filter: FilterConfig::default(),
            level_band_m: default_level_band_m(),
            stance: StanceConfig::default(),
            heading: HeadingConfig::default(),
            building: crate::building::BuildingConfig::default(),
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

fn default_level_band_m() -> f64 {
    0.10
}

/// A setting out of its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the setting `{field}` = {} is out of range: it must be {expected}", shown(*.value))]
pub struct ConfigError {
    /// The setting, as the configuration's fields name it.
    pub field: &'static str,
    /// Its value.
    pub value: f64,
    /// What it must be.
    pub expected: Range,
}

/// The values a setting may take (each also finite).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Range {
    /// Over 0.
    Positive,
    /// 0 or more.
    NonNegative,
    /// Over 0 and at most the bound, in the unit.
    UpTo(f64, &'static str),
    /// From 0 to the bound, in the unit.
    ZeroTo(f64, &'static str),
    /// An angle between -pi and pi (rad).
    Angle,
    /// A calibration coefficient, at most 1e6 in size.
    Coefficient,
}

impl Range {
    fn holds(self, v: f64) -> bool {
        v.is_finite()
            && match self {
                Self::Positive => v > 0.0,
                Self::NonNegative => v >= 0.0,
                Self::UpTo(max, _) => v > 0.0 && v <= max,
                Self::ZeroTo(max, _) => (0.0..=max).contains(&v),
                Self::Angle => v.abs() <= std::f64::consts::PI,
                Self::Coefficient => v.abs() <= 1e6,
            }
    }
}

impl std::fmt::Display for Range {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Positive => write!(f, "positive"),
            Self::NonNegative => write!(f, "0 or more"),
            Self::UpTo(max, unit) => write!(f, "over 0 and at most {max}{}", spaced(unit)),
            Self::ZeroTo(max, unit) => write!(f, "between 0 and {max}{}", spaced(unit)),
            Self::Angle => write!(f, "between -pi and pi"),
            Self::Coefficient => write!(f, "finite, at most 1e6 in size"),
        }
    }
}

impl TrackerConfig {
    /// Checks that every setting is finite and in a range the tracker can work in. The
    /// buffers are sized from the durations and the rate: within these ranges they hold
    /// at most 200,000 samples each.
    pub fn validate(&self) -> Result<(), ConfigError> {
        use Range::{Angle, Coefficient, NonNegative, Positive, UpTo, ZeroTo};
        let (st, h, f, c) = (&self.stance, &self.heading, &self.filter, &self.calibration);
        let mut checks = vec![
            ("level_band_m", self.level_band_m, ZeroTo(10.0, "m")),
            (
                "min_standing_start_s",
                self.min_standing_start_s,
                ZeroTo(60.0, "s"),
            ),
            (
                "still_margin_rad_s",
                self.still_margin_rad_s,
                ZeroTo(10.0, "rad/s"),
            ),
            ("max_swing_s", self.max_swing_s, UpTo(20.0, "s")),
            ("max_gap_s", self.max_gap_s, UpTo(60.0, "s")),
            ("max_rate_hz", self.max_rate_hz, UpTo(10_000.0, "Hz")),
            (
                "stance.threshold_rad_s",
                st.threshold_rad_s,
                UpTo(100.0, "rad/s"),
            ),
            ("stance.min_stance_s", st.min_stance_s, UpTo(5.0, "s")),
            ("stance.shoe.window_s", st.shoe.window_s, UpTo(1.0, "s")),
            (
                "stance.shoe.sigma_accel_m_s2",
                st.shoe.sigma_accel_m_s2,
                Positive,
            ),
            (
                "stance.shoe.sigma_gyro_rad_s",
                st.shoe.sigma_gyro_rad_s,
                Positive,
            ),
            ("stance.shoe.gamma", st.shoe.gamma, Positive),
            (
                "stance.shoe.max_rate_hz",
                st.shoe.max_rate_hz,
                UpTo(10_000.0, "Hz"),
            ),
            ("heading.declination_rad", h.declination_rad, Angle),
            ("heading.gain", h.gain, ZeroTo(1.0, "")),
            (
                "heading.max_strength_deviation",
                h.max_strength_deviation,
                NonNegative,
            ),
            (
                "heading.max_dip_deviation_rad",
                h.max_dip_deviation_rad,
                NonNegative,
            ),
            (
                "heading.max_innovation_rad",
                h.max_innovation_rad,
                NonNegative,
            ),
            ("filter.accel_noise", f.accel_noise, NonNegative),
            ("filter.gyro_noise", f.gyro_noise, NonNegative),
            ("filter.accel_bias_walk", f.accel_bias_walk, NonNegative),
            ("filter.gyro_bias_walk", f.gyro_bias_walk, NonNegative),
            ("filter.zupt_lever_m", f.zupt_lever_m, NonNegative),
            ("filter.roll_height_m", f.roll_height_m, NonNegative),
            (
                "filter.zupt_rate_margin_rad_s",
                f.zupt_rate_margin_rad_s,
                NonNegative,
            ),
            (
                "filter.zaru_max_rate_rad_s",
                f.zaru_max_rate_rad_s,
                NonNegative,
            ),
            ("filter.zaru_after_s", f.zaru_after_s, NonNegative),
            (
                "filter.initial_tilt_sigma_rad",
                f.initial_tilt_sigma_rad,
                NonNegative,
            ),
            (
                "filter.initial_heading_sigma_rad",
                f.initial_heading_sigma_rad,
                NonNegative,
            ),
            (
                "filter.initial_accel_bias_sigma_m_s2",
                f.initial_accel_bias_sigma_m_s2,
                NonNegative,
            ),
            (
                "filter.initial_gyro_bias_sigma_rad_s",
                f.initial_gyro_bias_sigma_rad_s,
                NonNegative,
            ),
            (
                "filter.unknown_gyro_bias_sigma_rad_s",
                f.unknown_gyro_bias_sigma_rad_s,
                NonNegative,
            ),
            ("filter.min_swing_s", f.min_swing_s, NonNegative),
            // the noises of measurements: a zero would make an update exact, and singular
            ("filter.zupt_sigma_m_s", f.zupt_sigma_m_s, Positive),
            ("filter.zaru_sigma_rad_s", f.zaru_sigma_rad_s, Positive),
            ("filter.tilt_sigma_m_s2", f.tilt_sigma_m_s2, Positive),
            ("filter.heading_sigma_rad", f.heading_sigma_rad, Positive),
            ("filter.level_sigma_m", f.level_sigma_m, Positive),
            (
                "filter.covariance_step_s",
                f.covariance_step_s,
                ZeroTo(1.0, "s"),
            ),
        ];
        if let Some(a) = &st.adaptive {
            checks.extend([
                (
                    "stance.adaptive.floor_ratio",
                    a.floor_ratio,
                    UpTo(100.0, ""),
                ),
                (
                    "stance.adaptive.floor_window_s",
                    a.floor_window_s,
                    UpTo(60.0, "s"),
                ),
                (
                    "stance.adaptive.min_rad_s",
                    a.min_rad_s,
                    UpTo(100.0, "rad/s"),
                ),
                (
                    "stance.adaptive.max_rad_s",
                    a.max_rad_s,
                    UpTo(100.0, "rad/s"),
                ),
                (
                    "stance.adaptive.gentle_ratio",
                    a.gentle_ratio,
                    ZeroTo(1.0, ""),
                ),
                (
                    "stance.adaptive.peak_window_s",
                    a.peak_window_s,
                    UpTo(60.0, "s"),
                ),
                (
                    "stance.adaptive.peak_cap_ratio",
                    a.peak_cap_ratio,
                    UpTo(1.0, ""),
                ),
                (
                    "stance.adaptive.floor_rad_s",
                    a.floor_rad_s,
                    UpTo(100.0, "rad/s"),
                ),
                (
                    "stance.adaptive.smoothing_s",
                    a.smoothing_s,
                    ZeroTo(1.0, "s"),
                ),
            ]);
        }
        for (field, values) in [
            ("calibration.gyro_bias_rad_s", c.gyro_bias_rad_s.as_slice()),
            ("calibration.accel_bias_m_s2", c.accel_bias_m_s2.as_slice()),
            ("calibration.mag_hard_iron", c.mag_hard_iron.as_slice()),
            ("calibration.mag_soft_iron", c.mag_soft_iron.as_slice()),
        ] {
            checks.extend(values.iter().map(|&v| (field, v, Coefficient)));
        }
        match checks.into_iter().find(|(_, v, range)| !range.holds(*v)) {
            Some((field, value, expected)) => Err(ConfigError {
                field,
                value,
                expected,
            }),
            None => Ok(()),
        }
    }
}

/// A unit after a number: nothing for none.
fn spaced(unit: &str) -> String {
    if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    }
}

/// A number as a person reads it: exponent notation when it is huge or tiny.
fn shown(v: f64) -> String {
    if v.is_finite() && v != 0.0 && !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_of_both_engines_are_valid() {
        let mut c = TrackerConfig::default();
        assert_eq!(c.validate(), Ok(()));
        c.engine = Engine::Paper;
        c.stance.adaptive = Some(Default::default());
        assert_eq!(c.validate(), Ok(()));
    }

    #[test]
    fn a_setting_out_of_range_is_named_with_its_value() {
        let mut c = TrackerConfig::default();
        c.stance.min_stance_s = 1e300;
        let e = c.validate().unwrap_err();
        assert_eq!(e.field, "stance.min_stance_s");
        assert_eq!(
            e.to_string(),
            "the setting `stance.min_stance_s` = 1e300 is out of range: it must be over 0 and at most 5 s"
        );
        let mut c = TrackerConfig::default();
        c.heading.declination_rad = f64::NAN;
        assert_eq!(c.validate().unwrap_err().field, "heading.declination_rad");
        let mut c = TrackerConfig::default();
        c.filter.zupt_sigma_m_s = 0.0;
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("= 0 is out of range: it must be positive")
        );
        let mut c = TrackerConfig::default();
        c.calibration.mag_soft_iron[(1, 2)] = f64::INFINITY;
        assert_eq!(c.validate().unwrap_err().field, "calibration.mag_soft_iron");
    }

    #[test]
    fn settings_outside_the_ranges_still_build_a_tracker_without_aborting() {
        // a caller that skips validate gets buffers of bounded size, not an abort
        let mut c = TrackerConfig::default();
        c.stance.min_stance_s = 1e300;
        c.max_swing_s = f64::INFINITY;
        for engine in [Engine::Ekf, Engine::Paper] {
            c.engine = engine;
            let _ = crate::Tracker::new(c);
        }
    }
}
