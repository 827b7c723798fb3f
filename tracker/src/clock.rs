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
    /// The sample follows a gap longer than `max_gap_s`: nothing is integrated across it.
    Gap(Sample),
    /// An ordinary sample, `dt` (s) after the last (0 for the first).
    Next(Sample, f64),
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
