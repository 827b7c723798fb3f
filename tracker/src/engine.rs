//! What an engine is: the part of the tracker that turns a started track's samples into
//! strides. The front end ([`crate::tracker::Tracker`]) owns what every engine shares (the
//! input clock, the stance detector and the standing start) and hands each engine the
//! samples after the track has started, with the detector's verdict on them.
//!
//! Two engines implement it: the paper's ([`crate::paper`]) and the error-state Kalman
//! filter ([`crate::ekf`]).

use crate::compass::Compass;
use crate::output::Output;
use crate::sample::Sample;
use crate::stance::DetectorEvent;
use crate::standing::Measured;
use crate::stride::{NorthReference, Stride};
use crate::swing::{SwingBuffer, SwingSample};
use nalgebra::{Rotation3, Vector3};

/// How the track starts: what the standing start measured, and what the front end saw
/// while waiting for it.
#[derive(Debug)]
pub(crate) struct Start<'a> {
    /// The standing start's measurements and the initial attitude.
    pub(crate) measured: &'a Measured,
    /// Whether the track starts in motion (from a stance within a walk).
    pub(crate) moving: bool,
    /// Rates within this (rad/s) of a stance's least count as still.
    pub(crate) still_margin: f64,
    /// The least rate (rad/s) of the stance the track starts from.
    pub(crate) stance_min_rate: f64,
    /// The samples since the foot was last still, before the bias was known (the first
    /// stride starts with them). The engine may take them (by swapping buffers).
    pub(crate) recent: &'a mut SwingBuffer,
    /// The sample that ended the standing start: the first of the first swing.
    pub(crate) sample: &'a Sample,
    /// The same as a swing sample: its interval's mean rate, with no bias removed.
    pub(crate) x: &'a SwingSample,
}

/// A tracking engine (see the module documentation). The front end calls [`Engine::start`]
/// once, then [`Engine::step`] for every sample, [`Engine::gap`] when the input broke off,
/// and [`Engine::finish`] at the end.
pub(crate) trait Engine {
    /// The gyro bias being removed now (rad/s).
    fn gyro_bias(&self) -> &Vector3<f64>;

    /// The current attitude, body to North-East-Down.
    fn attitude_ned(&self) -> &Rotation3<f64>;

    /// What north means in this track.
    fn north(&self) -> NorthReference;

    /// Whether the engine integrates raw rates and removes its bias estimate itself (a
    /// filter with the bias as a state) rather than being handed bias-corrected rates.
    fn integrates_raw_rates(&self) -> bool;

    /// Whether the foot may be at rest as far as the engine's own state says: where it
    /// cannot, the detector starts no stance whatever the rate.
    fn plausibly_still(&self) -> bool {
        true
    }

    /// The strides' output (flags, timing) and the compass, which the front end sets up at
    /// the standing start.
    fn output(&mut self) -> &mut Output;

    /// The compass, whose reference the standing start sets.
    fn compass(&mut self) -> &mut Compass;

    /// Starts the track. The front end has already flagged a start in motion, set the
    /// compass's reference and the output's start time.
    fn start(&mut self, start: Start<'_>);

    /// One sample of the started track: `s` as read, `x` its interval (mean rate, raw or
    /// bias-corrected as [`Engine::integrates_raw_rates`] says), `event` the detector's.
    fn step(&mut self, s: &Sample, x: &SwingSample, event: DetectorEvent) -> Option<Stride>;

    /// The input broke off before `s` (the front end has flagged the gap and reset the
    /// detector); `last_t` is the time of the last sample the clock accepted.
    fn gap(&mut self, s: &Sample, last_t: Option<f64>) -> Option<Stride>;

    /// The input ended; `last_t` is the time of its last sample.
    fn finish(&mut self, last_t: Option<f64>) -> Option<Stride>;
}
