//! The paper's engine: the foot-mounted INS + PDR method of Huang, Liao and Zhao (2010),
//! from the standing start on.
//!
//! ```text
//!   swing ──stance confirmed──▶ stance ──stance ends──▶ swing …
//!     │  (emit the corrected stride)                      ▲
//!     └─ timeout / gap ──▶ lost ──stance confirmed────────┘
//! ```
//!
//! In stance the velocity is zero (ZUPT) and, when the stance ends, the attitude is reset
//! from the stance's gravity (pitch and roll) and, if the field is trusted, the compass
//! (heading). In swing the samples are buffered; when the next stance is confirmed the swing
//! is corrected (Section III-D) and its stride emitted.

use crate::bias::GyroBiasTracker;
use crate::compass::Compass;
use crate::config::TrackerConfig;
use crate::engine::{Engine, Start};
use crate::mechanization::increment;
use crate::output::{Output, StrideEnd};
use crate::sample::Sample;
use crate::stance::DetectorEvent;
use crate::standing::STILL_FORGET_RAD_S2;
use crate::stride::{HeadingSource, NorthReference, Stride, StrideFlags};
use crate::swing::{
    StanceSums, SwingBuffer, SwingPass, SwingSample, dedrifted_displacement,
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
    Stance,
    Swing,
    /// After a gap or a timeout: nothing is integrated until the next stance.
    Lost,
}

/// The paper's engine: the foot-mounted INS + PDR method of Huang, Liao and Zhao (2010).
#[derive(Debug, Clone)]
pub(crate) struct PaperEngine {
    config: TrackerConfig,
    state: State,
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
        Self {
            config,
            state: State::Swing,
            gyro_bias: Vector3::zeros(),
            gravity_w: Vector3::zeros(),
            r: Rotation3::identity(),
            r_swing_start: Rotation3::identity(),
            // the front end's buffer of the samples before the start, swapped in by `start`
            swing: SwingBuffer::with_capacity(0),
            candidate: None,
            carried_v: Vector3::zeros(),
            stance_min_rate: f64::INFINITY,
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
}

impl Engine for PaperEngine {
    fn gyro_bias(&self) -> &Vector3<f64> {
        &self.gyro_bias
    }

    fn attitude_ned(&self) -> &Rotation3<f64> {
        &self.r
    }

    fn north(&self) -> NorthReference {
        self.compass.north()
    }

    fn integrates_raw_rates(&self) -> bool {
        false
    }

    fn output(&mut self) -> &mut Output {
        &mut self.out
    }

    fn compass(&mut self) -> &mut Compass {
        &mut self.compass
    }

    /// Takes the standing start's gyro bias (the prior of the bias tracker, weighted by
    /// whether it was measured), gravity and attitude; corrects the samples buffered since
    /// the foot was last still, which were taken before the bias was known, and starts the
    /// first stride there.
    fn start(&mut self, start: Start<'_>) {
        let m = start.measured;
        self.still_margin = start.still_margin;
        self.stance_min_rate = start.stance_min_rate;
        self.gyro_bias = m.start.gyro_bias_rad_s;
        let weight = if m.bias_measured {
            BIAS_PRIOR_WEIGHT_MEASURED_S2
        } else {
            BIAS_PRIOR_WEIGHT_UNMEASURED_S2
        };
        self.bias_tracker = GyroBiasTracker::new(self.gyro_bias, weight, BIAS_LIMIT_RAD_S);
        self.gravity_w = Vector3::new(0.0, 0.0, -m.start.gravity_m_s2);
        self.r = m.attitude;
        self.heading_source = if m.start.field.is_some() {
            HeadingSource::Magnetometer
        } else {
            HeadingSource::Gyroscope
        };
        std::mem::swap(&mut self.swing, start.recent);
        self.swing.subtract_rate(&self.gyro_bias);
        self.r_swing_start = self.r;
        let x = SwingSample {
            w: start.x.w - self.gyro_bias,
            ..*start.x
        };
        self.start_swing(start.sample, &x);
    }

    fn step(&mut self, s: &Sample, x: &SwingSample, event: DetectorEvent) -> Option<Stride> {
        match self.state {
            State::Stance => {
                self.in_stance(s, x, event);
                None
            }
            State::Swing => self.in_swing(s, x, event),
            State::Lost => self.in_lost(s, x, event),
        }
    }

    /// A gap longer than the limit: whatever was in flight is closed uncorrected, and
    /// nothing is integrated until the next stance.
    fn gap(&mut self, s: &Sample, _last_t: Option<f64>) -> Option<Stride> {
        match self.state {
            State::Swing => Some(self.abandon_swing(StrideFlags::GAP, s.t_s())),
            State::Stance | State::Lost => {
                self.state = State::Lost;
                None
            }
        }
    }

    /// A recording that stops mid-swing yields one last stride, uncorrected and flagged;
    /// one that stops standing yields nothing more.
    fn finish(&mut self, last_t: Option<f64>) -> Option<Stride> {
        match self.state {
            State::Swing if self.swing.len() > 0 => {
                let pass = self.integrate_swing(self.swing.len(), &Vector3::zeros());
                self.out.flags.insert(StrideFlags::SWING_TIMEOUT);
                let t_end = last_t.unwrap_or(self.out.stride_start_t);
                let stride = self.emit(pass.motion.s, t_end);
                self.swing.clear();
                self.state = State::Lost;
                Some(stride)
            }
            _ => None,
        }
    }
}

impl PaperEngine {
    /// Keeps `x` for the next stride unless the foot is still at it: a still sample (rate
    /// within the still margin of the stance's least) restarts the buffer there. Returns
    /// whether the sample was still.
    fn keep_if_moving(&mut self, x: &SwingSample) -> bool {
        let rate = x.w.norm();
        // the least rate forgets slowly, so a foot that shifts its weight for seconds
        // before walking off still finds a still moment near the end
        self.stance_min_rate = (self.stance_min_rate + STILL_FORGET_RAD_S2 * x.dt).min(rate);
        let margin = self.still_margin.max(self.config.still_margin_rad_s);
        let still = rate <= self.stance_min_rate + margin;
        // without zero-velocity updates nothing is still: every sample is integrated
        let restart = still && self.config.methods.zero_velocity_update;
        if restart || !self.push_swing(x) {
            self.swing.clear();
            self.r_swing_start = self.r;
        }
        still
    }

    /// In stance the foot is still wherever its angular rate is near the stance's least:
    /// the next stride starts from the latest such sample (its velocity zero), and only the
    /// samples after it are kept.
    fn in_stance(&mut self, s: &Sample, x: &SwingSample, event: DetectorEvent) {
        if event == DetectorEvent::StanceEnded {
            self.end_stance();
            self.start_swing(s, x);
            return;
        }
        let w = &x.w;
        self.r *= increment(w, x.dt);
        self.j_since_update += self.r.matrix() * x.dt;
        let before = self.stance_min_rate;
        let still = self.keep_if_moving(x);
        // a clearly stiller sample means the foot was still settling before it
        if w.norm() + self.still_margin < before {
            self.stance.forget();
        }
        let quiet = still && is_quiet(w, s.accel(), -self.gravity_w.z);
        self.stance.add(&self.r, s.accel(), s.mag(), quiet);
    }

    fn start_swing(&mut self, s: &Sample, x: &SwingSample) {
        self.state = State::Swing;
        self.swing_peak = 0.0;
        self.out.depart_t = s.t_s();
        self.candidate = None;
        if !self.push_swing(x) {
            self.swing.clear();
            self.push_swing(x);
        }
    }

    fn push_swing(&mut self, x: &SwingSample) -> bool {
        self.swing_peak = self.swing_peak.max(x.w.norm());
        self.swing.push(*x)
    }

    fn in_swing(&mut self, s: &Sample, x: &SwingSample, event: DetectorEvent) -> Option<Stride> {
        if !self.push_swing(x) || self.swing.duration_s() > self.config.max_swing_s {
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

    fn in_lost(&mut self, s: &Sample, x: &SwingSample, event: DetectorEvent) -> Option<Stride> {
        let w = &x.w;
        self.r *= increment(w, x.dt);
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
        crate::orientation::renormalize(&mut self.r);
        self.r_swing_start = correction * self.r_swing_start;
        crate::orientation::renormalize(&mut self.r_swing_start);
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
