//! The tracker: a step function from samples to strides, and the front end every engine
//! shares.
//!
//! ```text
//!   waiting ──standing start──▶ the engine: swing ──stance confirmed──▶ stance ──▶ swing …
//!                                  │  (emit the stride)                            ▲
//!                                  └─ timeout / gap ──▶ lost ──stance confirmed────┘
//! ```
//!
//! The front end is written once: the input clock (time anomalies and gaps), the stance
//! detector fed with the bias-corrected rate, each interval's mean rate, and the wait for
//! the standing start, which measures gravity, the gyro bias and the initial attitude. Once
//! the track has started, every sample goes to the engine the configuration names
//! ([`crate::config::Engine`]), through the [`Engine`] trait.

use crate::clock::{Input, InputClock};
use crate::config::{Engine as EngineChoice, TrackerConfig};
use crate::ekf::EkfEngine;
use crate::engine::{Engine, Start};
use crate::paper::PaperEngine;
use crate::sample::Sample;
use crate::saturation::Rails;
use crate::stance::{DetectorEvent, StanceDetector};
pub use crate::standing::StandingStart;
use crate::standing::{
    MOVING_START_STILL_CORE_S, MOVING_START_STILL_MARGIN_RAD_S, STILL_FORGET_RAD_S2,
    STILL_NOISE_FACTOR, StandingWindow, start_kind,
};
use crate::stride::{NorthReference, Stride, StrideFlags};
use crate::swing::{MAX_BUFFER_SAMPLES, SwingBuffer, SwingSample};
use nalgebra::{Rotation3, Vector3};

#[derive(Debug, Clone)]
enum Engines {
    Paper(Box<PaperEngine>),
    Ekf(Box<EkfEngine>),
}

impl Engines {
    fn get(&self) -> &dyn Engine {
        match self {
            Self::Paper(e) => e.as_ref(),
            Self::Ekf(e) => e.as_ref(),
        }
    }

    fn get_mut(&mut self) -> &mut dyn Engine {
        match self {
            Self::Paper(e) => e.as_mut(),
            Self::Ekf(e) => e.as_mut(),
        }
    }
}

/// The wait for the standing start: the candidate stance being measured, and the samples
/// since the foot was last still.
#[derive(Debug, Clone)]
struct Waiting {
    body: StandingWindow,
    /// Whether a candidate stance is being measured.
    open: bool,
    /// The least rate of the candidate stance (rad/s), forgetting slowly.
    min_rate: f64,
    /// The largest rate seen outside a stance (rad/s).
    peak_rad_s: f64,
    /// The samples since the foot was last still: the first stride starts with them.
    recent: SwingBuffer,
}

/// Strider's tracker: samples in, strides out, by the engine the configuration names
/// ([`crate::config::Engine`]): the paper's method or the error-state Kalman filter.
///
/// Feed it samples in time order with [`Tracker::push`]; it answers with a [`Stride`] each
/// time a stance is confirmed (one stride of latency). It allocates only at construction.
#[derive(Debug, Clone)]
pub struct Tracker {
    config: TrackerConfig,
    clock: InputClock,
    detector: StanceDetector,
    /// The gyro's rails, watched for the filter engine only (the paper's ignores them).
    rails: Option<Rails>,
    /// Whether the engine integrates raw rates (its own bias removal): fixed by the engine.
    raw_rates: bool,
    /// The previous sample's raw and bias-corrected rates (rad/s).
    last_w: Option<(Vector3<f64>, Vector3<f64>)>,
    /// `None` once the track has started.
    waiting: Option<Waiting>,
    standing: Option<StandingStart>,
    /// The specific force of the last standing start refused for not being gravity's.
    implausible_gravity: Option<f64>,
    engine: Engines,
}

impl Tracker {
    /// A tracker with the given settings.
    pub fn new(config: TrackerConfig) -> Self {
        let capacity = (config.max_swing_s * config.max_rate_hz)
            .ceil()
            .clamp(16.0, MAX_BUFFER_SAMPLES) as usize;
        let engine = match config.engine {
            EngineChoice::Paper => Engines::Paper(Box::new(PaperEngine::new(config))),
            EngineChoice::Ekf => Engines::Ekf(Box::new(EkfEngine::new(config))),
        };
        Self {
            config,
            clock: InputClock::default(),
            detector: StanceDetector::new(config.stance),
            rails: matches!(engine, Engines::Ekf(_)).then(Rails::default),
            raw_rates: engine.get().integrates_raw_rates(),
            last_w: None,
            waiting: Some(Waiting {
                body: StandingWindow::new(0.0),
                open: false,
                min_rate: f64::INFINITY,
                peak_rad_s: 0.0,
                recent: SwingBuffer::with_capacity(capacity),
            }),
            standing: None,
            implausible_gravity: None,
            engine,
        }
    }

    /// The settings in use.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// What the standing start measured, once it has been seen.
    pub fn standing_start(&self) -> Option<&StandingStart> {
        self.standing.as_ref()
    }

    /// The specific force (m/s^2) of the last standing start refused because it was not
    /// gravity's ([`GRAVITY_RANGE_M_S2`](crate::GRAVITY_RANGE_M_S2)): the samples are not in
    /// m/s^2, or the accelerometer is broken. The tracker waits for a standing start that
    /// measures gravity; none will come from such samples.
    pub fn implausible_gravity(&self) -> Option<f64> {
        self.implausible_gravity
    }

    /// What north means in this track (true north when a compass is in use).
    pub fn north(&self) -> NorthReference {
        self.engine.get().north()
    }

    /// The gyro bias being removed now (rad/s).
    pub fn gyro_bias(&self) -> &Vector3<f64> {
        self.engine.get().gyro_bias()
    }

    /// The current attitude, body to North-East-Down.
    pub fn attitude_ned(&self) -> &Rotation3<f64> {
        self.engine.get().attitude_ned()
    }

    /// Feeds one sample; returns a stride when this sample confirms a stance.
    pub fn push(&mut self, raw: &Sample) -> Option<Stride> {
        let (s, dt) = match self.clock.step(&self.config, raw) {
            Input::TimeAnomaly => {
                let out = self.engine.get_mut().output();
                out.flags.insert(StrideFlags::TIME_ANOMALY);
                return None;
            }
            Input::Implausible => {
                let out = self.engine.get_mut().output();
                out.flags.insert(StrideFlags::UNTRACKED);
                return None;
            }
            Input::Gap(s) => {
                self.last_w = None;
                return self.on_gap(&s);
            }
            Input::Next(s, dt) => (s, dt),
        };
        let engine = self.engine.get_mut();
        let started = self.waiting.is_none();
        let bias = if started {
            *engine.gyro_bias()
        } else {
            Vector3::zeros()
        };
        let raw_now = *s.gyro();
        let w_now = raw_now - bias;
        let plausible = !started || engine.plausibly_still();
        let event = self
            .detector
            .update_gated(s.t_s(), &w_now, s.accel(), plausible);
        // eq. (6) turns by the interval's mean rate: the rate sampled at either end alone
        // would lead or lag the attitude by half a sample's rotation
        let (raw_prev, w_prev) = self
            .last_w
            .replace((raw_now, w_now))
            .unwrap_or((raw_now, w_now));
        let w = if self.raw_rates {
            (raw_prev + raw_now) * 0.5
        } else {
            (w_prev + w_now) * 0.5
        };
        let x = SwingSample {
            dt,
            f: *s.accel(),
            w,
            m: s.mag().copied(),
            sat: self
                .rails
                .as_mut()
                .map_or(0, |r| r.observe(s.t_s(), s.gyro())),
        };
        if started {
            return self.engine.get_mut().step(&s, &x, event);
        }
        self.wait(&s, &x, event);
        None
    }

    /// Ends the input. A recording that stops mid-swing yields one last stride, uncorrected
    /// and flagged; one that stops standing yields nothing more.
    pub fn finish(&mut self) -> Option<Stride> {
        if self.waiting.is_some() {
            return None;
        }
        let last_t = self.clock.last_t();
        self.engine.get_mut().finish(last_t)
    }

    /// A gap longer than the limit: the engine closes whatever was in flight, and the
    /// detector must see the next stance afresh.
    fn on_gap(&mut self, s: &Sample) -> Option<Stride> {
        self.engine
            .get_mut()
            .output()
            .flags
            .insert(StrideFlags::GAP);
        self.detector.reset_phase();
        if let Some(waiting) = self.waiting.as_mut() {
            waiting.open = false;
            return None;
        }
        let last_t = self.clock.last_t();
        self.engine.get_mut().gap(s, last_t)
    }

    /// Before the track starts: measures each candidate stance, and starts the track when
    /// one ends that was a standing start (or a stance of a walk already going).
    fn wait(&mut self, s: &Sample, x: &SwingSample, event: DetectorEvent) {
        let Some(waiting) = self.waiting.as_mut() else {
            return;
        };
        match event {
            DetectorEvent::Candidate => {
                waiting.body = StandingWindow::new(s.t_s());
                waiting.open = true;
                waiting.body.add(s);
                waiting.min_rate = f64::INFINITY;
                waiting.keep_if_moving(x, &self.config);
            }
            DetectorEvent::StanceEnded => {
                let start = start_kind(
                    s.t_s() - waiting.body.t0,
                    waiting.min_rate,
                    waiting.peak_rad_s,
                    self.config.min_standing_start_s,
                )
                .filter(|_| waiting.open && waiting.body.samples() > 0);
                waiting.open = false;
                if let Some(moving) = start
                    && self.initialise(s, x, moving)
                {
                    self.waiting = None;
                    return;
                }
            }
            DetectorEvent::Nothing | DetectorEvent::StanceConfirmed { .. } => {
                if waiting.open {
                    waiting.body.add(s);
                    waiting.keep_if_moving(x, &self.config);
                }
            }
            DetectorEvent::CandidateDropped => waiting.open = false,
        }
        if let Some(waiting) = self.waiting.as_mut()
            && !waiting.open
        {
            waiting.peak_rad_s = waiting.peak_rad_s.max(x.w.norm());
        }
    }

    /// The standing start: gravity's magnitude and direction, the gyro bias, and the
    /// initial attitude by eqs. (14)-(15) and (18)-(22), all over its quietest second.
    /// False, and the tracker still waiting, when it did not measure gravity. A start
    /// `moving` (from a stance within a walk) has no bias to measure and a stance too short
    /// to say what still is.
    fn initialise(&mut self, s: &Sample, x: &SwingSample, moving: bool) -> bool {
        let Some(waiting) = self.waiting.as_mut() else {
            return false;
        };
        let Some(m) =
            waiting
                .body
                .measure(s.t_s(), &self.config, moving, &mut self.implausible_gravity)
        else {
            return false;
        };
        if moving && waiting.body.stillest_s() < MOVING_START_STILL_CORE_S {
            // the foot rolled through the whole stance: no still moment to measure from
            return false;
        }
        let still_margin = if moving {
            m.still_margin.min(MOVING_START_STILL_MARGIN_RAD_S)
        } else {
            m.still_margin
        };
        let engine = self.engine.get_mut();
        let out = engine.output();
        if moving {
            out.flags.insert(StrideFlags::MOVING_START);
        }
        if m.start.field.is_some() {
            out.fix_north();
        }
        out.stride_start_t = m.start.t_s;
        engine.compass().set_reference(m.start.field);
        engine.start(Start {
            measured: &m,
            moving,
            still_margin,
            stance_min_rate: waiting.min_rate,
            recent: &mut waiting.recent,
            sample: s,
            x,
        });
        self.standing = Some(m.start);
        self.detector.allow_gentle(true);
        true
    }
}

impl Waiting {
    /// Keeps `x` for the first stride unless the foot is still at it: a still sample (rate
    /// within a few times the standing start's noise of the stance's least) restarts the
    /// buffer there.
    fn keep_if_moving(&mut self, x: &SwingSample, config: &TrackerConfig) {
        let rate = x.w.norm();
        // the least rate forgets slowly, so a foot that shifts its weight for seconds
        // before walking off still finds a still moment near the end
        self.min_rate = (self.min_rate + STILL_FORGET_RAD_S2 * x.dt).min(rate);
        let margin = (STILL_NOISE_FACTOR * self.body.gyro_noise()).max(config.still_margin_rad_s);
        let still = rate <= self.min_rate + margin;
        // without zero-velocity updates nothing is still: every sample is integrated
        let restart = still && config.methods.zero_velocity_update;
        if restart || !self.recent.push(*x) {
            self.recent.clear();
        }
    }
}
