//! The error-state Kalman filter (ESKF) engine: beyond the paper.
//!
//! The nominal state is a strap-down INS (position, velocity, attitude; NED) with
//! accelerometer and gyro biases; the filter carries the covariance of 15 error states
//!
//! ```text
//!   dx = [ dp (3) | dv (3) | dtheta (3, navigation frame) | dba (3) | dbg (3) ]
//! ```
//!
//! with `R_true = exp([dtheta]x) R`, `b_true = b + db`. Between samples
//! `dp' = dv`, `dv' = -[R f]x dtheta - R dba`, `dtheta' = -R dbg`, the biases random walks.
//! In every stance sample: a zero-velocity update (ZUPT) and, on quiet samples (the foot
//! really still), a zero-angular-rate update (ZARU) that observes the gyro bias directly.
//! When a stance ends, its mean field (levelled) updates the heading, if it passes the same
//! gates as the paper engine's compass. Tilt is observed through the ZUPTs (a tilt error
//! leaks gravity into the velocity), the horizontal gyro biases through the tilt, and the
//! heading only through the compass.
//!
//! Smoothing: a stance is known only once it is confirmed, some tens of milliseconds after
//! it began. The samples of a candidate stance wait in a short buffer; at confirmation they
//! are filtered as stance samples (ZUPTs from its first sample), and a backward pass over
//! them (the modified Bryson-Frazier form of the Rauch-Tung-Striebel smoother, which needs
//! no matrix inverse) carries their information back to the stance's first sample. The
//! emitted stride ends at that smoothed position: the filter counterpart of the paper's
//! swing correction, still with one stride of latency.
//!
//! Covariance propagation uses the block structure of the transition matrix (a few 3 x 3
//! blocks), not a dense 15 x 15 product.

use crate::compass::Compass;
use crate::config::TrackerConfig;
use crate::engine::{Engine, Start};
use crate::history::History;
use crate::mechanization::increment;
use crate::output::{Output, StrideEnd};
use crate::sample::Sample;
use crate::stance::DetectorEvent;
use crate::standing::STILL_FORGET_RAD_S2;
use crate::stride::{HeadingSource, NorthReference, Stride, StrideFlags};
use crate::swing::{MAX_BUFFER_SAMPLES, StanceSums, SwingBuffer, SwingSample, is_quiet};
use filter::{BG, Filter, P, Step, TH, V, roll_velocity, smoothed_position_correction};
use nalgebra::{Rotation3, SMatrix, Vector3};

mod filter;

/// After a start in motion, this many stances measure gravity before their median is
/// taken.
const STANCE_GRAVITY_COUNT: usize = 3;

/// How uncertain the attitude is after a gap (rad): the foot may have turned any way.
const GAP_ATTITUDE_SIGMA_RAD: f64 = 0.5;

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    Stance,
    Swing,
    /// After a gap or a timeout: attitude only, until the next stance.
    Lost,
}

/// The ESKF engine (see the module documentation).
#[derive(Debug, Clone)]
pub(crate) struct EkfEngine {
    config: TrackerConfig,
    state: State,
    /// After a start in motion, gravity's magnitude as the stances read it (m/s^2).
    stance_gravity: Option<History>,
    stance_min_rate: f64,
    still_margin: f64,
    filter: Filter,
    /// A candidate stance's samples, filtered once it is confirmed or dropped.
    pending: SwingBuffer,
    steps: Vec<Step>,
    stance: StanceSums,
    swing_s: f64,
    /// The current swing's peak speed (m/s) and peak rate (rad/s).
    swing_peak_speed: f64,
    swing_peak_rate: f64,
    /// Recent swings' durations (s) and peak rates (rad/s).
    swing_durations: History,
    swing_peaks: History,
    /// How long the current stance has lasted (s).
    stance_s: f64,
    compass: Compass,
    building: crate::building::BuildingHeading,
    heading_source: HeadingSource,
    innovation: Option<f64>,
    out: Output,
}

impl EkfEngine {
    pub(crate) fn new(config: TrackerConfig) -> Self {
        let pending_capacity = (4.0 * config.stance.min_stance_s * config.max_rate_hz)
            .ceil()
            .clamp(16.0, MAX_BUFFER_SAMPLES) as usize;
        Self {
            config,
            state: State::Swing,
            stance_gravity: None,
            stance_min_rate: f64::INFINITY,
            still_margin: config.still_margin_rad_s,
            filter: Filter::new(
                9.81,
                Rotation3::identity(),
                Vector3::zeros(),
                &config.filter,
                false,
            ),
            pending: SwingBuffer::with_capacity(pending_capacity),
            // a propagation and up to two updates per sample
            steps: Vec::with_capacity(3 * pending_capacity + 8),
            stance: StanceSums::new(),
            swing_s: 0.0,
            swing_peak_speed: 0.0,
            swing_peak_rate: 0.0,
            swing_durations: History::new(),
            swing_peaks: History::new(),
            stance_s: 0.0,
            compass: Compass::new(config.heading),
            building: crate::building::BuildingHeading::new(config.building),
            heading_source: HeadingSource::Gyroscope,
            innovation: None,
            out: Output::new(),
        }
    }
}

impl Engine for EkfEngine {
    fn gyro_bias(&self) -> &Vector3<f64> {
        &self.filter.bg
    }

    fn attitude_ned(&self) -> &Rotation3<f64> {
        &self.filter.r
    }

    fn north(&self) -> NorthReference {
        self.compass.north()
    }

    /// The filter carries the gyro bias as a state and removes it itself.
    fn integrates_raw_rates(&self) -> bool {
        true
    }

    /// Whether the foot may be at rest, as far as the filter's velocity says: always
    /// outside a swing; in one, when the speed is under the gate, or well under the
    /// swing's peak speed, or the swing has gone on far longer than the recent ones.
    fn plausibly_still(&self) -> bool {
        let c = &self.config.filter;
        if c.zv_gate_m_s <= 0.0 || self.state != State::Swing {
            return true;
        }
        let v = self.filter.v.norm();
        let Some(typical) = self.swing_durations.median() else {
            // no stride yet: the filter has not settled enough to be believed
            return true;
        };
        let long = self.swing_s > c.zv_gate_escape * typical;
        let gentle = self.swing_peak_rate < c.zv_gate_min_peak_rad_s;
        v <= c.zv_gate_m_s || v <= c.zv_gate_ratio * self.swing_peak_speed || long || gentle
    }

    fn output(&mut self) -> &mut Output {
        &mut self.out
    }

    fn compass(&mut self) -> &mut Compass {
        &mut self.compass
    }

    /// A filter from the standing start's gravity, attitude and gyro bias (confident in
    /// the bias when it was measured); the samples since the foot was last still, and the
    /// one that ended the standing start, are its first stride's.
    fn start(&mut self, start: Start<'_>) {
        let m = start.measured;
        self.still_margin = start.still_margin;
        self.stance_min_rate = start.stance_min_rate;
        if start.moving {
            self.stance_gravity = Some(History::new());
        }
        self.filter = Filter::new(
            m.start.gravity_m_s2,
            m.attitude,
            m.start.gyro_bias_rad_s,
            &self.config.filter,
            m.bias_measured,
        );
        if m.start.field.is_some() {
            self.heading_source = HeadingSource::Magnetometer;
        }
        self.out.depart_t = start.sample.t_s();
        let _ = start.recent.push(*start.x);
        let c = self.config.filter;
        for x in start.recent.samples() {
            self.filter.propagate(x, &c);
        }
        start.recent.clear();
        self.swing_s = 0.0;
        self.state = State::Swing;
    }

    fn step(&mut self, s: &Sample, x: &SwingSample, event: DetectorEvent) -> Option<Stride> {
        match self.state {
            State::Lost => self.in_lost(x, event),
            State::Stance | State::Swing => self.tracking(x, s.t_s(), event),
        }
    }

    fn gap(&mut self, _s: &Sample, last_t: Option<f64>) -> Option<Stride> {
        self.filter.lose_attitude(GAP_ATTITUDE_SIGMA_RAD);
        match self.state {
            State::Swing => Some(self.abandon(StrideFlags::GAP, last_t.unwrap_or(0.0))),
            State::Stance | State::Lost => {
                self.state = State::Lost;
                None
            }
        }
    }

    fn finish(&mut self, last_t: Option<f64>) -> Option<Stride> {
        match self.state {
            State::Swing => {
                self.flush_pending(false);
                self.out.flags.insert(StrideFlags::SWING_TIMEOUT);
                let t_end = last_t.unwrap_or(self.out.stride_start_t);
                self.state = State::Lost;
                Some(self.emit(self.filter.p, t_end, false))
            }
            _ => None,
        }
    }
}

impl EkfEngine {
    fn tracking(&mut self, x: &SwingSample, t: f64, event: DetectorEvent) -> Option<Stride> {
        match (self.state, event) {
            (State::Swing, DetectorEvent::Candidate) => {
                self.flush_pending(false);
                if !self.pending.push(*x) {
                    self.swing_step(x);
                }
            }
            (State::Swing, DetectorEvent::CandidateDropped) => {
                self.flush_pending(false);
                self.swing_step(x);
            }
            (State::Swing, DetectorEvent::StanceConfirmed { .. }) if !self.was_a_stride() => {
                // no foot swings that fast: the rate rose for an instant within one stance
                // (a forefoot landing on a stair), which goes on
                self.flush_pending(true);
                self.stance_step(x, false);
                self.state = State::Stance;
            }
            (State::Swing, DetectorEvent::StanceConfirmed { since_s }) => {
                self.swing_durations.push(self.swing_s);
                self.swing_peaks.push(self.swing_peak_rate);
                return Some(self.confirm(x, since_s));
            }
            (State::Swing, _) => {
                if self.pending.len() > 0 {
                    if !self.pending.push(*x) {
                        // longer than a candidate can be: the oldest is swing after all
                        self.flush_pending(false);
                        self.swing_step(x);
                    }
                } else {
                    self.swing_step(x);
                }
                if self.swing_s > self.config.max_swing_s {
                    return Some(self.abandon(StrideFlags::SWING_TIMEOUT, t));
                }
            }
            (State::Stance, DetectorEvent::StanceEnded) => {
                self.end_stance();
                // measured once: a stance that turns out to go on starts its sums afresh
                self.stance = StanceSums::new();
                self.out.depart_t = t;
                self.state = State::Swing;
                self.swing_s = 0.0;
                self.swing_peak_speed = 0.0;
                self.swing_peak_rate = 0.0;
                self.swing_step(x);
            }
            (State::Stance, _) => self.stance_step(x, false),
            _ => {}
        }
        None
    }

    /// Whether the swing that just ended was a stride: long enough, and with a peak
    /// rate near the recent strides'.
    fn was_a_stride(&self) -> bool {
        let c = &self.config.filter;
        if self.swing_s < c.min_swing_s {
            return false;
        }
        match self.swing_peaks.median() {
            Some(p) if c.min_swing_peak_ratio > 0.0 => {
                self.swing_peak_rate >= c.min_swing_peak_ratio * p
            }
            _ => true,
        }
    }

    fn swing_step(&mut self, x: &SwingSample) {
        self.filter.propagate(x, &self.config.filter);
        self.swing_s += x.dt;
        self.swing_peak_speed = self.swing_peak_speed.max(self.filter.v.norm());
        self.swing_peak_rate = self.swing_peak_rate.max((x.w - self.filter.bg).norm());
    }

    /// Propagates and applies the stance updates; records the steps when `record`.
    fn stance_step(&mut self, x: &SwingSample, record: bool) {
        let c = self.config.filter;
        self.filter.propagate(x, &c);
        if record {
            self.steps.push(Step::Propagate {
                dt: x.dt,
                a: self.filter.last_a,
                r: self.filter.last_r,
            });
        }
        let w = x.w - self.filter.bg;
        let rate = w.norm();
        self.stance_min_rate = (self.stance_min_rate + STILL_FORGET_RAD_S2 * x.dt).min(rate);
        let still = rate <= self.stance_min_rate + self.still_margin;
        let quiet = still && is_quiet(&w, &x.f, self.filter.g.z);
        // the foot is at rest near the stance's least rate; as it rolls off (or lands) it
        // moves, and those samples are integrated, not held at zero velocity
        let resting = rate <= self.stance_min_rate + c.zupt_rate_margin_rad_s;
        if self.config.methods.zero_velocity_update && resting {
            let nu = if c.roll_height_m == 0.0 {
                -self.filter.v
            } else {
                roll_velocity(&self.filter.r, &w, c.roll_height_m) - self.filter.v
            };
            // a foot that rolls over its stance moves the sensor by the rate times its
            // height over the point of contact
            let var = c.zupt_sigma_m_s.powi(2) + (c.zupt_lever_m * rate).powi(2);
            let step = self.filter.update3(V, &nu, var);
            if record {
                self.steps.push(step);
            }
        }
        self.stance_s += x.dt;
        if quiet
            && c.zero_rate_update
            && rate <= c.zaru_max_rate_rad_s
            && self.stance_s >= c.zaru_after_s
        {
            // the rate of a still foot is the gyro's bias
            let nu = w;
            let step = self.filter.update3(BG, &nu, c.zaru_sigma_rad_s.powi(2));
            if record {
                self.steps.push(step);
            }
        }
        let r = self.filter.r;
        self.stance
            .add(&r, &(x.f - self.filter.ba), x.m.as_ref(), quiet);
    }

    /// Filters the candidate stance's samples as swing samples (`stance` false) or as
    /// stance samples.
    fn flush_pending(&mut self, stance: bool) {
        for k in 0..self.pending.len() {
            let x = self.pending.samples()[k];
            if stance {
                self.stance_step(&x, false);
            } else {
                self.swing_step(&x);
            }
        }
        self.pending.clear();
    }

    /// A stance is confirmed: filter its samples with the stance updates, smooth back to
    /// its first sample, emit the stride ending there.
    fn confirm(&mut self, x: &SwingSample, since_s: f64) -> Stride {
        self.state = State::Stance;
        self.stance = StanceSums::new();
        self.stance_min_rate = f64::INFINITY;
        self.stance_s = 0.0;
        self.steps.clear();
        // the candidate's samples, then this one; the first is the stance's first sample
        let n = self.pending.len();
        let at = |pending: &SwingBuffer, k: usize| {
            if k < n { pending.samples()[k] } else { *x }
        };
        // the foot comes to rest at the stillest of them: before it, it was still landing
        let bg = self.filter.bg;
        let rate = |s: &SwingSample| (s.w - bg).norm();
        let stillest = (0..=n)
            .min_by(|&a, &b| rate(&at(&self.pending, a)).total_cmp(&rate(&at(&self.pending, b))))
            .unwrap_or(0);
        for k in 0..stillest {
            let s = at(&self.pending, k);
            self.swing_step(&s);
        }
        let rest = at(&self.pending, stillest);
        self.stance_min_rate = rate(&rest);
        self.stance_step(&rest, false);
        let rows: SMatrix<f64, 3, 15> = self
            .filter
            .covariance()
            .fixed_view::<3, 15>(P, 0)
            .into_owned();
        let p_onset = self.filter.p;
        for k in stillest + 1..=n {
            let s = at(&self.pending, k);
            self.stance_step(&s, true);
        }
        self.pending.clear();
        let smoothed = if self.config.filter.smoothing {
            p_onset + smoothed_position_correction(&rows, &self.steps)
        } else {
            self.filter.p
        };
        self.emit(smoothed, since_s, true)
    }

    /// The stance is over: its quiet samples' gravity updates the tilt, and the compass
    /// the heading if its field passes the gates.
    fn end_stance(&mut self) {
        let sums = self.stance;
        let c = self.config.filter;
        if let (Some(h), Some(a)) = (self.stance_gravity.as_mut(), sums.mean_f()) {
            // a start in motion measured gravity over one rolling stance: the walk's
            // stances measure it again, and their median replaces it
            h.push(a.norm());
            if let Some(g) = h.median().filter(|_| h.len() >= STANCE_GRAVITY_COUNT) {
                self.filter.g.z = g;
            }
        }
        if c.tilt_update
            && let Some(a) = sums.mean_f()
        {
            self.filter.update_tilt(&a, c.tilt_sigma_m_s2.powi(2));
        }
        let Some(measured) = self.compass.measure(&sums) else {
            return;
        };
        let Some((innovation, trusted)) = measured.heading else {
            self.heading_source = HeadingSource::Gyroscope;
            return;
        };
        self.innovation = Some(innovation);
        if trusted {
            let var = self.config.filter.heading_sigma_rad.powi(2);
            self.filter.update1(TH + 2, innovation, var);
            self.heading_source = HeadingSource::Magnetometer;
        } else {
            self.out.flags.insert(StrideFlags::MAG_REJECTED);
            self.heading_source = HeadingSource::Gyroscope;
        }
    }

    fn in_lost(&mut self, x: &SwingSample, event: DetectorEvent) -> Option<Stride> {
        // attitude only: the velocity is unknown
        let w = x.w - self.filter.bg;
        self.filter.r *= increment(&w, x.dt);
        self.filter.grow_attitude(x.dt);
        match event {
            DetectorEvent::StanceConfirmed { since_s } => {
                self.out.flags.insert(StrideFlags::UNTRACKED);
                self.filter.restart_velocity();
                let stride = self.emit(*self.out.last_ned(), since_s, false);
                self.state = State::Stance;
                self.stance = StanceSums::new();
                self.stance_min_rate = f64::INFINITY;
                self.stance_s = 0.0;
                self.pending.clear();
                self.stance_step(x, false);
                Some(stride)
            }
            _ => None,
        }
    }

    fn abandon(&mut self, flag: StrideFlags, t_end: f64) -> Stride {
        self.flush_pending(false);
        self.out.flags.insert(flag);
        let stride = self.emit(self.filter.p, t_end, false);
        self.out.flags.insert(StrideFlags::UNTRACKED);
        self.state = State::Lost;
        stride
    }

    /// Emits the stride ending at `position` (NED). A stride that ends at a stance
    /// (`at_stance`) is held level first when its height change is within the level band;
    /// one closed mid-swing or after a gap is not (the foot is not on the floor there).
    fn emit(&mut self, position: Vector3<f64>, t_end: f64, at_stance: bool) -> Stride {
        let mut position = position;
        if let Some(z) = self
            .out
            .level_height(&position, self.config.level_band_m)
            .filter(|_| at_stance)
        {
            // the foot stands where it stood a stride ago, height-wise: a measurement
            let nu = z - position.z;
            self.filter
                .update1(P + 2, nu, self.config.filter.level_sigma_m.powi(2));
            position.z = z;
        }
        if at_stance {
            let d = position - self.out.last_ned();
            if let Some(nu) = self.building.observe(d.x, d.y, &self.filter.r) {
                let var = self.config.building.sigma_rad.powi(2);
                self.filter.update1_keep_position(TH + 2, nu, var);
            }
        }
        self.out.emit(StrideEnd {
            position_ned: position,
            t_end_s: t_end,
            heading_source: self.heading_source,
            innovation: self.innovation.take(),
            north: self.north(),
            swing_peak_rad_s: self.swing_peak_rate,
            level_band_m: self.config.level_band_m,
        })
    }
}
