//! The input's clock, as both engines read it: calibration applied, the magnetometer
//! dropped when it is not to be used, time that does not advance refused, and gaps told
//! apart from steps.

use crate::config::TrackerConfig;
use crate::sample::Sample;

/// What one raw sample is to an engine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Input {
    /// Time did not advance: the sample is not integrated (and the stride is flagged).
    TimeAnomaly,
    /// A reading no sensor on a foot makes (see [`plausible`]): the sample is not
    /// integrated, the next one bridges its interval, and the stride is flagged.
    Implausible,
    /// The sample follows a gap longer than `max_gap_s`: nothing is integrated across it.
    Gap(Sample),
    /// An ordinary sample, `dt` (s) after the last (0 for the first).
    Next(Sample, f64),
}

/// Largest angular rate accepted on an axis (rad/s): over 11 000 deg/s, past the range of
/// any MEMS gyroscope (the widest read 4000 deg/s, 70 rad/s) and of any foot.
pub(crate) const MAX_RATE_RAD_S: f64 = 200.0;
/// Largest specific force accepted on an axis (m/s^2): about 200 g, past a foot's impacts
/// and the range of the accelerometers made for one (16 g, a few 200 g high-g parts).
pub(crate) const MAX_ACCEL_M_S2: f64 = 2000.0;
/// Largest field accepted on an axis, in the recording's unit: 10 million, beyond the
/// Earth's field in any unit a magnetometer reports (0.6 Gauss, 60 uT, 60 000 nT).
pub(crate) const MAX_FIELD: f64 = 1e7;

/// Whether every reading of `s` is one a sensor on a foot could make. Beyond, a reading is
/// a glitch (a corrupted line, a wrong unit), and integrating it would overflow the
/// attitude; the engines never see it.
pub(crate) fn plausible(s: &Sample) -> bool {
    let within = |v: &nalgebra::Vector3<f64>, limit: f64| v.iter().all(|c| c.abs() <= limit);
    within(s.gyro(), MAX_RATE_RAD_S)
        && within(s.accel(), MAX_ACCEL_M_S2)
        && s.mag().is_none_or(|m| within(m, MAX_FIELD))
}

/// The last accepted sample's time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct InputClock {
    last_t: Option<f64>,
}

impl InputClock {
    /// The time of the last accepted sample (s).
    pub(crate) fn last_t(&self) -> Option<f64> {
        self.last_t
    }

    /// Takes a raw sample: calibrated, its field dropped when the magnetometer is not used.
    pub(crate) fn step(&mut self, config: &TrackerConfig, raw: &Sample) -> Input {
        let mut s = config.calibration.apply(raw);
        if !config.heading.use_magnetometer {
            s = s.without_mag();
        }
        if !plausible(&s) {
            return Input::Implausible;
        }
        let dt = match self.last_t {
            Some(t0) => s.t_s() - t0,
            None => 0.0,
        };
        if self.last_t.is_some() && dt <= 0.0 {
            return Input::TimeAnomaly;
        }
        self.last_t = Some(s.t_s());
        if dt > config.max_gap_s {
            Input::Gap(s)
        } else {
            Input::Next(s, dt)
        }
    }
}
