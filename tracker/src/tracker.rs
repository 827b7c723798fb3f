//! The tracker: a step function from samples to strides.
//!
//! ```text
//!   waiting ──standing start──▶ swing ──stance confirmed──▶ stance ──stance ends──▶ swing …
//!                                 │  (emit the corrected stride)                     ▲
//!                                 └─ timeout / gap ──▶ lost ──stance confirmed───────┘
//! ```
//!
//! In stance the velocity is zero (ZUPT) and, when the stance ends, the attitude is reset
//! from the stance's gravity (pitch and roll) and, if the field is trusted, the compass
//! (heading). In swing the samples are buffered; when the next stance is confirmed the swing
//! is corrected (Section III-D) and its stride emitted.

use crate::bias::GyroBiasTracker;
use crate::clock::{Input, InputClock};
use crate::compass::Compass;
use crate::config::{Engine, TrackerConfig};
use crate::ekf::EkfEngine;
use crate::output::{Output, StrideEnd};
use crate::sample::Sample;
use crate::stance::{DetectorEvent, StanceDetector};
pub use crate::standing::StandingStart;
use crate::standing::{
    MOVING_START_STILL_CORE_S, MOVING_START_STILL_MARGIN_RAD_S, STILL_FORGET_RAD_S2,
    STILL_NOISE_FACTOR, StandingWindow, start_kind,
};
use crate::stride::{HeadingSource, NorthReference, Stride, StrideFlags};
use crate::swing::{
    MAX_BUFFER_SAMPLES, StanceSums, SwingBuffer, SwingPass, SwingSample, dedrifted_displacement,
    gyro_bias_from_mismatch, integrate, is_quiet,
};
use nalgebra::{Matrix3, Rotation3, Vector3};

/// A gyro "bias" larger than this (rad/s) from one swing's mismatch is not a bias: the
/// correction is skipped and the stride flagged.
const MAX_SWING_GYRO_BIAS_RAD_S: f64 = 0.35;
/// Weight of the standing start's gyro bias against the strides' evidence (s^2): high when
/// the standing start was still enough to measure it, low when it was not and the prior is
/// only "a small bias"; and how far the tracked bias may move from it (rad/s).
const BIAS_PRIOR_WEIGHT_MEASURED_S2: f64 = 100.0;
const BIAS_PRIOR_WEIGHT_UNMEASURED_S2: f64 = 5.0;
const BIAS_LIMIT_RAD_S: f64 = 0.03;

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    /// No standing start yet.
    Waiting,
    Stance,
    Swing,
    /// After a gap or a timeout: nothing is integrated until the next stance.
    Lost,
}

/// The paper's engine: the foot-mounted INS + PDR method of Huang, Liao and Zhao (2010).
#[derive(Debug, Clone)]
pub(crate) struct PaperEngine {
    config: TrackerConfig,
    detector: StanceDetector,
    state: State,
    clock: InputClock,
    standing: Option<StandingStart>,
    body: StandingWindow,
    standing_open: bool,
    /// The specific force of the last standing start refused for not being gravity's.
    implausible_gravity: Option<f64>,
    /// The largest rate seen outside a stance before the track starts (rad/s).
    waiting_peak_rad_s: f64,
    gyro_bias: Vector3<f64>,
    gravity_w: Vector3<f64>,
    /// Attitude, body to NED.
    r: Rotation3<f64>,
    r_swing_start: Rotation3<f64>,
    swing: SwingBuffer,
    candidate: Option<usize>,
    /// Velocity carried into the next stride (m/s, NED): zero unless the zero-velocity
    /// update is switched off.
    carried_v: Vector3<f64>,
    /// The least angular rate seen in the current stance (rad/s).
    stance_min_rate: f64,
    /// The previous sample's bias-corrected rate (rad/s).
    last_w: Option<Vector3<f64>>,
    /// The compass's last disagreement with the gyro heading (rad).
    innovation: Option<f64>,
    /// Rates within this (rad/s) of a stance's least count as still: a few times the
    /// gyro's noise at the standing start, and at least the configured margin.
    still_margin: f64,
    /// Whether the last stance had no quiet moment to measure the attitude from.
    attitude_unmeasured: bool,
    /// `sum(R dt)` since the attitude was last measured (s), and the bias tracker.
    j_since_update: Matrix3<f64>,
    bias_tracker: GyroBiasTracker,
    stance: StanceSums,
    /// Position at the last stance, NED (m).
    position_ned: Vector3<f64>,
    /// The current swing's largest rate (rad/s).
    swing_peak: f64,
    heading_source: HeadingSource,
    compass: Compass,
    out: Output,
}

impl PaperEngine {
    /// An engine with the given settings.
    pub(crate) fn new(config: TrackerConfig) -> Self {
        let capacity = (config.max_swing_s * config.max_rate_hz)
            .ceil()
            .clamp(16.0, MAX_BUFFER_SAMPLES) as usize;
        Self {
            config,
            detector: StanceDetector::new(config.stance),
            state: State::Waiting,
            clock: InputClock::default(),
            standing: None,
            body: StandingWindow::new(0.0),
            standing_open: false,
            implausible_gravity: None,
            waiting_peak_rad_s: 0.0,
            gyro_bias: Vector3::zeros(),
            gravity_w: Vector3::zeros(),
            r: Rotation3::identity(),
            r_swing_start: Rotation3::identity(),
            swing: SwingBuffer::with_capacity(capacity),
            candidate: None,
            carried_v: Vector3::zeros(),
            stance_min_rate: f64::INFINITY,
            last_w: None,
            innovation: None,
            still_margin: config.still_margin_rad_s,
            attitude_unmeasured: false,
            j_since_update: Matrix3::zeros(),
            bias_tracker: GyroBiasTracker::new(
                Vector3::zeros(),
                BIAS_PRIOR_WEIGHT_UNMEASURED_S2,
                BIAS_LIMIT_RAD_S,
            ),
            stance: StanceSums::new(),
            position_ned: Vector3::zeros(),
            swing_peak: 0.0,
            heading_source: HeadingSource::Gyroscope,
            compass: Compass::new(config.heading),
            out: Output::new(),
        }
    }

    /// The settings in use.
    pub(crate) fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// What the standing start measured, once it has been seen.
    pub(crate) fn standing_start(&self) -> Option<&StandingStart> {
        self.standing.as_ref()
    }

    /// The specific force (m/s^2) of the last standing start refused because it was not
    /// gravity's: the tracker waits for one that is.
    pub(crate) fn implausible_gravity(&self) -> Option<f64> {
        self.implausible_gravity
    }

    /// What north means in this track (true north when a compass is in use).
    pub(crate) fn north(&self) -> NorthReference {
        self.compass.north()
    }

    /// The gyro bias being removed now (rad/s): the standing start's, refined across
    /// strides when bias tracking is on.
    pub(crate) fn gyro_bias(&self) -> &Vector3<f64> {
        &self.gyro_bias
    }

    /// The current attitude, body to North-East-Down.
    pub(crate) fn attitude_ned(&self) -> &Rotation3<f64> {
        &self.r
    }

    /// Feeds one sample; returns a stride when this sample confirms a stance.
    pub(crate) fn push(&mut self, raw: &Sample) -> Option<Stride> {
        let (s, dt) = match self.clock.step(&self.config, raw) {
            Input::TimeAnomaly => {
                self.out.flags.insert(StrideFlags::TIME_ANOMALY);
                return None;
            }
            Input::Gap(s) => {
                self.last_w = None;
                return self.on_gap(&s);
            }
            Input::Next(s, dt) => (s, dt),
        };
        let w_now = s.gyro() - self.gyro_bias;
        let event = self.detector.update_imu(s.t_s(), &w_now, s.accel());
        // eq. (6) turns by the interval's mean rate: the rate sampled at either end alone
        // would lead or lag the attitude by half a sample's rotation
        let w_prev = self.last_w.replace(w_now).unwrap_or(w_now);
        let w = (w_prev + w_now) * 0.5;
        match self.state {
            State::Waiting => self.wait(&s, &w, dt, event),
            State::Stance => {
                self.in_stance(&s, &w, dt, event);
                None
            }
            State::Swing => self.in_swing(&s, &w, dt, event),
            State::Lost => self.in_lost(&s, &w, dt, event),
        }
    }

    /// Ends the input. A recording that stops mid-swing yields one last stride, uncorrected
    /// and flagged; one that stops standing yields nothing more.
    pub(crate) fn finish(&mut self) -> Option<Stride> {
        match self.state {
            State::Swing if self.swing.len() > 0 => {
                let pass = self.integrate_swing(self.swing.len(), &Vector3::zeros());
                self.out.flags.insert(StrideFlags::SWING_TIMEOUT);
                let t_end = self.clock.last_t().unwrap_or(self.out.stride_start_t);
                let stride = self.emit(pass.motion.s, t_end);
                self.swing.clear();
                self.state = State::Lost;
                Some(stride)
            }
            _ => None,
        }
    }

    fn wait(
        &mut self,
        s: &Sample,
        w: &Vector3<f64>,
        dt: f64,
        event: DetectorEvent,
    ) -> Option<Stride> {
        match event {
            DetectorEvent::Candidate => {
                self.body = StandingWindow::new(s.t_s());
                self.standing_open = true;
                self.body.add(s);
                self.stance_min_rate = f64::INFINITY;
                let _ = self.keep_if_moving(s, w, dt);
            }
            DetectorEvent::StanceEnded => {
                let start = start_kind(
                    s.t_s() - self.body.t0,
                    self.stance_min_rate,
                    self.waiting_peak_rad_s,
                    self.config.min_standing_start_s,
                );
                if let Some(moving) = start
                    && self.standing_open
                    && self.body.samples() > 0
                    && self.initialise(s.t_s(), moving)
                {
                    // the samples since the foot was last still were buffered before the
                    // bias was known: correct them, and start the first stride there
                    self.swing.subtract_rate(&self.gyro_bias);
                    self.r_swing_start = self.r;
                    self.start_swing(s, &(w - self.gyro_bias), dt);
                }
                self.standing_open = false;
            }
            DetectorEvent::Nothing | DetectorEvent::StanceConfirmed { .. } => {
                if self.standing_open {
                    self.body.add(s);
                    let _ = self.keep_if_moving(s, w, dt);
                }
            }
            DetectorEvent::CandidateDropped => self.standing_open = false,
        }
        if !self.standing_open {
            self.waiting_peak_rad_s = self.waiting_peak_rad_s.max(w.norm());
        }
        None
    }

    /// Keeps `s` for the next stride unless the foot is still at it: a still sample (rate
    /// within the still margin of the stance's least) restarts the buffer there. Returns
    /// whether the sample was still.
    fn keep_if_moving(&mut self, s: &Sample, w: &Vector3<f64>, dt: f64) -> bool {
        let rate = w.norm();
        // the least rate forgets slowly, so a foot that shifts its weight for seconds
        // before walking off still finds a still moment near the end
        self.stance_min_rate = (self.stance_min_rate + STILL_FORGET_RAD_S2 * dt).min(rate);
        let margin = match self.state {
            // before the standing start is over, its noise is measured as it goes
            State::Waiting => STILL_NOISE_FACTOR * self.body.gyro_noise(),
            _ => self.still_margin,
        }
        .max(self.config.still_margin_rad_s);
        let still = rate <= self.stance_min_rate + margin;
        // without zero-velocity updates nothing is still: every sample is integrated
        let restart = still && self.config.methods.zero_velocity_update;
        if restart || !self.push_swing(s, w, dt) {
            self.swing.clear();
            self.r_swing_start = self.r;
        }
        still
    }

    /// The standing start: gravity's magnitude and direction, the gyro bias, and the
    /// initial attitude by eqs. (14)-(15) and (18)-(22), all over its quietest second.
    /// False, and the tracker still waiting, when it did not measure gravity. A start
    /// `moving` (from a stance within a walk) has no bias to measure and a stance too short
    /// to say what still is.
    fn initialise(&mut self, end_s: f64, moving: bool) -> bool {
        let Some(m) = self
            .body
            .measure(end_s, &self.config, moving, &mut self.implausible_gravity)
        else {
            return false;
        };
        if moving && self.body.stillest_s() < MOVING_START_STILL_CORE_S {
            return false;
        }
        self.still_margin = if moving {
            self.out.flags.insert(StrideFlags::MOVING_START);
            m.still_margin.min(MOVING_START_STILL_MARGIN_RAD_S)
        } else {
            m.still_margin
        };
        self.gyro_bias = m.start.gyro_bias_rad_s;
        let weight = if m.bias_measured {
            BIAS_PRIOR_WEIGHT_MEASURED_S2
        } else {
            BIAS_PRIOR_WEIGHT_UNMEASURED_S2
        };
        self.bias_tracker = GyroBiasTracker::new(self.gyro_bias, weight, BIAS_LIMIT_RAD_S);
        self.gravity_w = Vector3::new(0.0, 0.0, -m.start.gravity_m_s2);
        self.r = m.attitude;
        self.compass.set_reference(m.start.field);
        self.heading_source = if m.start.field.is_some() {
            self.out.fix_north();
            HeadingSource::Magnetometer
        } else {
            HeadingSource::Gyroscope
        };
        self.out.stride_start_t = m.start.t_s;
        self.standing = Some(m.start);
        self.detector.allow_gentle(true);
        true
    }

    /// In stance the foot is still wherever its angular rate is near the stance's least:
    /// the next stride starts from the latest such sample (its velocity zero), and only the
    /// samples after it are kept.
    fn in_stance(&mut self, s: &Sample, w: &Vector3<f64>, dt: f64, event: DetectorEvent) {
        if event == DetectorEvent::StanceEnded {
            self.end_stance();
            self.start_swing(s, w, dt);
            return;
        }
        self.r *= crate::mechanization::increment(w, dt);
        self.j_since_update += self.r.matrix() * dt;
        let before = self.stance_min_rate;
        let still = self.keep_if_moving(s, w, dt);
        // a clearly stiller sample means the foot was still settling before it
        if w.norm() + self.still_margin < before {
            self.stance.forget();
        }
        let quiet = still && is_quiet(w, s.accel(), -self.gravity_w.z);
        self.stance.add(&self.r, s.accel(), s.mag(), quiet);
    }

    fn start_swing(&mut self, s: &Sample, w: &Vector3<f64>, dt: f64) {
        self.state = State::Swing;
        self.swing_peak = 0.0;
        self.out.depart_t = s.t_s();
        self.candidate = None;
        if !self.push_swing(s, w, dt) {
            self.swing.clear();
            self.push_swing(s, w, dt);
        }
    }

    fn push_swing(&mut self, s: &Sample, w: &Vector3<f64>, dt: f64) -> bool {
        self.swing_peak = self.swing_peak.max(w.norm());
        self.swing.push(SwingSample {
            dt,
            f: *s.accel(),
            w: *w,
            m: s.mag().copied(),
            sat: 0,
        })
    }

    fn in_swing(
        &mut self,
        s: &Sample,
        w: &Vector3<f64>,
        dt: f64,
        event: DetectorEvent,
    ) -> Option<Stride> {
        if !self.push_swing(s, w, dt) || self.swing.duration_s() > self.config.max_swing_s {
            return Some(self.abandon_swing(StrideFlags::SWING_TIMEOUT, s.t_s()));
        }
        match event {
            DetectorEvent::Candidate => self.candidate = Some(self.swing.len() - 1),
            DetectorEvent::CandidateDropped => self.candidate = None,
            DetectorEvent::StanceConfirmed { since_s } => return Some(self.close_swing(since_s)),
            DetectorEvent::Nothing | DetectorEvent::StanceEnded => {}
        }
        None
    }

    fn in_lost(
        &mut self,
        s: &Sample,
        w: &Vector3<f64>,
        dt: f64,
        event: DetectorEvent,
    ) -> Option<Stride> {
        self.r *= crate::mechanization::increment(w, dt);
        match event {
            DetectorEvent::StanceConfirmed { since_s } => {
                self.out.flags.insert(StrideFlags::UNTRACKED);
                let stride = self.emit(Vector3::zeros(), since_s);
                self.state = State::Stance;
                self.stance = StanceSums::new();
                let quiet = is_quiet(w, s.accel(), -self.gravity_w.z);
                self.stance.add(&self.r, s.accel(), s.mag(), quiet);
                self.stance_min_rate = w.norm();
                self.swing.clear();
                self.r_swing_start = self.r;
                Some(stride)
            }
            _ => None,
        }
    }

    /// A gap longer than the limit: whatever was in flight is closed uncorrected, and
    /// nothing is integrated until the next stance.
    fn on_gap(&mut self, s: &Sample) -> Option<Stride> {
        self.out.flags.insert(StrideFlags::GAP);
        self.detector.reset_phase();
        match self.state {
            State::Waiting => {
                self.standing_open = false;
                None
            }
            State::Swing => Some(self.abandon_swing(StrideFlags::GAP, s.t_s())),
            State::Stance | State::Lost => {
                self.state = State::Lost;
                None
            }
        }
    }

    /// Closes a swing without correction (timeout or gap) and enters the lost state.
    fn abandon_swing(&mut self, flag: StrideFlags, t_end: f64) -> Stride {
        let pass = self.integrate_swing(self.swing.len(), &Vector3::zeros());
        self.r = pass.r_end;
        self.out.flags.insert(flag);
        let stride = self.emit(pass.motion.s, t_end);
        self.out.flags.insert(StrideFlags::UNTRACKED);
        self.swing.clear();
        self.state = State::Lost;
        stride
    }

    fn integrate_swing(&self, split: usize, bias: &Vector3<f64>) -> SwingPass {
        integrate(
            self.swing.samples(),
            split,
            &self.r_swing_start,
            &self.carried_v,
            bias,
            &self.gravity_w,
        )
    }

    /// The next stance is confirmed: correct the swing (Section III-D) and emit its stride.
    fn close_swing(&mut self, since_s: f64) -> Stride {
        let split = self.candidate.unwrap_or(self.swing.len());
        let methods = self.config.methods;
        let mut pass = self.integrate_swing(split, &Vector3::zeros());
        if methods.swing_gyro_correction {
            let (phi, _) = self.mismatch(&pass.window);
            match gyro_bias_from_mismatch(&pass, &phi) {
                Some(b) if b.norm() <= MAX_SWING_GYRO_BIAS_RAD_S => {
                    pass = self.integrate_swing(split, &b);
                }
                _ => self.out.flags.insert(StrideFlags::GYRO_CORRECTION_SKIPPED),
            }
        }
        // the de-drift rests on the velocity being zero at both ends of the swing
        let displacement = if methods.swing_accel_correction && methods.zero_velocity_update {
            dedrifted_displacement(&pass)
        } else {
            pass.motion.s
        };
        if !methods.zero_velocity_update {
            self.carried_v = pass.motion.v;
        }
        // the next stride starts where this one ended
        self.j_since_update = if self.attitude_unmeasured {
            self.j_since_update + pass.j
        } else {
            pass.j
        };
        self.r = pass.r_end;
        self.r_swing_start = pass.r_at_end;
        self.stance_min_rate = pass.min_rate;
        self.swing.drop_front(pass.end_index + 1);
        self.stance = pass.window;
        self.state = State::Stance;
        self.emit(displacement, since_s)
    }

    /// The stance is over: reset the attitude from its gravity and compass (III-C).
    fn end_stance(&mut self) {
        if !self.config.methods.attitude_update {
            return;
        }
        let sums = self.stance;
        if sums.mean_f().is_none() {
            // no quiet moment to measure the attitude from: the gyro carries it, and the
            // error it accumulates is measured at the next stance that has one
            self.attitude_unmeasured = true;
            return;
        }
        self.attitude_unmeasured = false;
        let (phi, source) = self.mismatch(&sums);
        if self.config.methods.gyro_bias_tracking {
            self.bias_tracker
                .observe(&self.j_since_update, &self.gyro_bias, &phi);
            let new_bias = self.bias_tracker.estimate();
            // samples kept for the next stride were corrected with the old bias
            self.swing.subtract_rate(&(new_bias - self.gyro_bias));
            self.gyro_bias = new_bias;
        }
        self.j_since_update = Matrix3::zeros();
        let correction = Rotation3::from_scaled_axis(phi);
        self.r = correction * self.r;
        self.r.renormalize();
        self.r_swing_start = correction * self.r_swing_start;
        self.r_swing_start.renormalize();
        self.heading_source = source;
    }

    /// The navigation-frame rotation that takes the attitude the gyro carried to the one
    /// the stance measures: tilt from the mean specific force (it must point straight up),
    /// heading from the mean field when the compass is trusted.
    fn mismatch(&mut self, sums: &StanceSums) -> (Vector3<f64>, HeadingSource) {
        let Some(measured) = self.compass.measure(sums) else {
            return (Vector3::zeros(), HeadingSource::Gyroscope);
        };
        let tilt = measured.tilt;
        let Some((innovation, trusted)) = measured.heading else {
            return (tilt.scaled_axis(), HeadingSource::Gyroscope);
        };
        self.innovation = Some(innovation);
        if !trusted {
            self.out.flags.insert(StrideFlags::MAG_REJECTED);
            return (tilt.scaled_axis(), HeadingSource::Gyroscope);
        }
        let d = innovation * self.config.heading.gain;
        let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), d);
        ((yaw * tilt).scaled_axis(), HeadingSource::Magnetometer)
    }

    /// Adds a displacement (NED, m) to the position and builds the stride ending at `t_end`.
    fn emit(&mut self, displacement_ned: Vector3<f64>, t_end: f64) -> Stride {
        self.position_ned += displacement_ned;
        if let Some(z) = self
            .out
            .level_height(&self.position_ned, self.config.level_band_m)
        {
            self.position_ned.z = z;
        }
        let stride = self.out.emit(StrideEnd {
            position_ned: self.position_ned,
            t_end_s: t_end,
            heading_source: self.heading_source,
            innovation: self.innovation.take(),
            north: self.north(),
            swing_peak_rad_s: self.swing_peak,
            level_band_m: self.config.level_band_m,
        });
        // a stride that broke (held, and flagged, by the output) does not break the next
        if !self.position_ned.iter().all(|c| c.is_finite()) {
            self.position_ned = *self.out.last_ned();
        }
        stride
    }
}

#[derive(Debug, Clone)]
enum Engines {
    Paper(Box<PaperEngine>),
    Ekf(Box<EkfEngine>),
}

/// Strider's tracker: samples in, strides out, by the engine the configuration names
/// ([`crate::config::Engine`]): the paper's method or the error-state Kalman filter.
///
/// Feed it samples in time order with [`Tracker::push`]; it answers with a [`Stride`] each
/// time a stance is confirmed (one stride of latency). It allocates only at construction.
#[derive(Debug, Clone)]
pub struct Tracker(Engines);

macro_rules! both {
    ($self:expr, $e:ident => $body:expr) => {
        match &$self.0 {
            Engines::Paper($e) => $body,
            Engines::Ekf($e) => $body,
        }
    };
    (mut $self:expr, $e:ident => $body:expr) => {
        match &mut $self.0 {
            Engines::Paper($e) => $body,
            Engines::Ekf($e) => $body,
        }
    };
}

impl Tracker {
    /// A tracker with the given settings.
    pub fn new(config: TrackerConfig) -> Self {
        Self(match config.engine {
            Engine::Paper => Engines::Paper(Box::new(PaperEngine::new(config))),
            Engine::Ekf => Engines::Ekf(Box::new(EkfEngine::new(config))),
        })
    }

    /// The settings in use.
    pub fn config(&self) -> &TrackerConfig {
        both!(self, e => e.config())
    }

    /// What the standing start measured, once it has been seen.
    pub fn standing_start(&self) -> Option<&StandingStart> {
        both!(self, e => e.standing_start())
    }

    /// The specific force (m/s^2) of the last standing start refused because it was not
    /// gravity's ([`GRAVITY_RANGE_M_S2`](crate::GRAVITY_RANGE_M_S2)): the samples are not in
    /// m/s^2, or the accelerometer is broken. The tracker waits for a standing start that
    /// measures gravity; none will come from such samples.
    pub fn implausible_gravity(&self) -> Option<f64> {
        both!(self, e => e.implausible_gravity())
    }

    /// What north means in this track (true north when a compass is in use).
    pub fn north(&self) -> NorthReference {
        both!(self, e => e.north())
    }

    /// The gyro bias being removed now (rad/s).
    pub fn gyro_bias(&self) -> &Vector3<f64> {
        both!(self, e => e.gyro_bias())
    }

    /// The current attitude, body to North-East-Down.
    pub fn attitude_ned(&self) -> &Rotation3<f64> {
        both!(self, e => e.attitude_ned())
    }

    /// Feeds one sample; returns a stride when this sample confirms a stance.
    pub fn push(&mut self, raw: &Sample) -> Option<Stride> {
        both!(mut self, e => e.push(raw))
    }

    /// Ends the input. A recording that stops mid-swing yields one last stride, uncorrected
    /// and flagged; one that stops standing yields nothing more.
    pub fn finish(&mut self) -> Option<Stride> {
        both!(mut self, e => e.finish())
    }
}
