//! Stance-phase detection (Section III-A): the angular rate about the foot's pitch axis
//! stays under a threshold for a minimum time.
//!
//! The paper thresholds its module's y gyro because of how the module sat on the shoe. Real
//! mounts differ, so the pitch axis is found from the data: the foot swings mostly about
//! one axis, the principal axis of the angular rate seen in swing. The gyro-norm form
//! (all three axes) is offered beside it.
//!
//! Two further options, both off by default:
//! - an adaptive threshold ([`AdaptiveThreshold`]) that follows the gait: in a fast gait the
//!   foot is never quite still in stance, so the threshold rises with the swing's peak rate
//!   and the stride frequency, within physical bounds;
//! - the SHOE detector ([`StanceMetric::Shoe`]) of Skog, Händel, Nilsson and Rantakokko,
//!   "Zero-velocity detection — an algorithm evaluation" (IEEE Trans. Biomed. Eng., 2010),
//!   a likelihood-ratio test over a short window of accelerometer and gyro samples. It needs
//!   the accelerometer: feed it with [`StanceDetector::update_imu`].

use nalgebra::{Matrix3, SymmetricEigen, Unit, Vector3};
use serde::{Deserialize, Serialize};

/// Which phase of the gait the foot is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum GaitPhase {
    /// Foot flat on the ground and (nearly) still.
    Stance,
    /// Foot in the air, or at least moving.
    Swing,
}

/// The quantity compared with the threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StanceMetric {
    /// `|omega . pitch_axis|` with the pitch axis found from the data (the paper's method).
    PitchAxisAuto,
    /// `|omega . axis|` about a body axis given by the configuration.
    PitchAxis(Vector3<f64>),
    /// `|omega|`, the norm of all three axes.
    GyroNorm,
    /// The SHOE statistic `T` (dimensionless), compared with [`ShoeConfig::gamma`] instead of
    /// the rate threshold. Fed by [`StanceDetector::update`] (no accelerometer) only its gyro
    /// term is used.
    Shoe,
}

/// A threshold that follows the gait (used with the rate metrics; with SHOE it scales
/// `gamma` by the square of its ratio to `StanceConfig::threshold_rad_s`).
///
/// `threshold = time_constant_s * swing_peak / stride_period`, clamped to
/// `[min_rad_s, max_rad_s]`: the swing's peak rate (rad/s) over the stance-to-stance period
/// (s) is the scale of the foot's angular acceleration, so the time the rate spends under the
/// threshold as it crosses zero in mid-swing stays about the same at any pace, while the
/// stance's residual rate (the foot rolls over, never quite still, in a fast gait) rises
/// under it. Both are the medians of the last [`GAIT_HISTORY`] strides, so one false or
/// missed stance does not move the threshold; before the first stride it is
/// `StanceConfig::threshold_rad_s`.
///
/// Off by default (`--adaptive-stance on`): with the filter engine it finds 47 of the fast
/// walk's 49 stances (45 fixed) and improves the fast walk, not the loops, but on the
/// stairs it confirms stances earlier, while the foot still rises onto the step, and the
/// climb per stride scatters (0.24 to 0.47 m where the fixed threshold measures 0.30 to
/// 0.39 m); `docs/accuracy.md`, "Stance detectors".
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdaptiveThreshold {
    /// Threshold per unit of `swing_peak / stride_period` (s).
    pub time_constant_s: f64,
    /// Lowest threshold (rad/s).
    pub min_rad_s: f64,
    /// Highest threshold (rad/s).
    pub max_rad_s: f64,
}

impl Default for AdaptiveThreshold {
    fn default() -> Self {
        Self {
            time_constant_s: 0.10,
            min_rad_s: 0.9,
            max_rad_s: 2.0,
        }
    }
}

/// Settings of the SHOE detector (Skog et al. 2010, the "SHOE" test of their Section III).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ShoeConfig {
    /// Length of the window the statistic is taken over (s): the paper's `W` samples are
    /// the samples of the last `window_s`.
    pub window_s: f64,
    /// Accelerometer noise standard deviation `sigma_a` (m/s^2).
    pub sigma_accel_m_s2: f64,
    /// Gyro noise standard deviation `sigma_g` (rad/s).
    pub sigma_gyro_rad_s: f64,
    /// Stance when the statistic is under this (dimensionless).
    pub gamma: f64,
    /// The highest sample rate the window is sized for (Hz); at higher rates the window
    /// holds fewer samples than `window_s` would.
    pub max_rate_hz: f64,
}

impl Default for ShoeConfig {
    fn default() -> Self {
        Self {
            window_s: 0.025,
            sigma_accel_m_s2: 0.01,
            sigma_gyro_rad_s: 0.1f64.to_radians(),
            gamma: 3e5,
            max_rate_hz: 1000.0,
        }
    }
}

/// Settings of the stance detector. Thresholds are physical: rad/s and seconds, so the same
/// values serve any sample rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StanceConfig {
    /// What is thresholded.
    pub metric: StanceMetric,
    /// Angular-rate threshold (rad/s); with an adaptive threshold, its value before the
    /// first stride.
    pub threshold_rad_s: f64,
    /// How long the rate must stay under the threshold before a stance is confirmed (s).
    pub min_stance_s: f64,
    /// A threshold that follows the gait; `None` (the default) keeps it fixed.
    #[serde(default)]
    pub adaptive: Option<AdaptiveThreshold>,
    /// Settings of the SHOE statistic, used when `metric` is [`StanceMetric::Shoe`].
    #[serde(default)]
    pub shoe: ShoeConfig,
}

impl Default for StanceConfig {
    fn default() -> Self {
        Self {
            metric: StanceMetric::GyroNorm,
            threshold_rad_s: 0.9,
            min_stance_s: 0.06,
            adaptive: None,
            shoe: ShoeConfig::default(),
        }
    }
}

/// What one sample changed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DetectorEvent {
    /// Nothing changed.
    Nothing,
    /// The rate fell under the threshold: a stance may be starting here.
    Candidate,
    /// The rate rose again before the minimum time: that candidate was a zero crossing.
    CandidateDropped,
    /// The rate stayed under the threshold long enough: a stance began at `since_s` (s).
    StanceConfirmed {
        /// Time of the first under-threshold sample of this stance (s).
        since_s: f64,
    },
    /// The stance is over; this sample is the first of the swing.
    StanceEnded,
}

/// Principal axis of the swing's angular rate: the foot's pitch axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PitchAxisEstimator {
    scatter: Matrix3<f64>,
    count: usize,
}

/// Swing samples needed before the estimated pitch axis is trusted.
const PITCH_AXIS_MIN_SAMPLES: usize = 200;

impl PitchAxisEstimator {
    /// Nothing seen yet.
    pub fn new() -> Self {
        Self {
            scatter: Matrix3::zeros(),
            count: 0,
        }
    }

    /// Adds one swing sample's angular rate (rad/s).
    pub fn add(&mut self, omega: &Vector3<f64>) {
        self.scatter += omega * omega.transpose();
        self.count += 1;
    }

    /// The pitch axis (body frame, sign arbitrary), once enough swing has been seen.
    pub fn axis(&self) -> Option<Unit<Vector3<f64>>> {
        if self.count < PITCH_AXIS_MIN_SAMPLES {
            return None;
        }
        let eig = SymmetricEigen::new(self.scatter);
        let i = eig.eigenvalues.imax();
        Some(Unit::new_normalize(eig.eigenvectors.column(i).into_owned()))
    }
}

impl Default for PitchAxisEstimator {
    fn default() -> Self {
        Self::new()
    }
}

/// Strides the adaptive threshold takes its medians over.
pub const GAIT_HISTORY: usize = 5;

/// Stance-to-stance periods outside this range (s) are pauses or glitches, not strides.
const STRIDE_PERIOD_RANGE_S: (f64, f64) = (0.25, 3.0);

/// How fast the gravity estimate of the SHOE test follows the stances (1/s).
const GRAVITY_RATE_PER_S: f64 = 0.5;

/// The last few values of a gait quantity, and their median. Fixed capacity.
#[derive(Debug, Clone, Copy, PartialEq)]
struct History {
    values: [f64; GAIT_HISTORY],
    len: usize,
    next: usize,
}

impl History {
    fn new() -> Self {
        Self {
            values: [0.0; GAIT_HISTORY],
            len: 0,
            next: 0,
        }
    }

    fn push(&mut self, v: f64) {
        self.values[self.next] = v;
        self.next = (self.next + 1) % GAIT_HISTORY;
        self.len = (self.len + 1).min(GAIT_HISTORY);
    }

    fn median(&self) -> Option<f64> {
        if self.len == 0 {
            return None;
        }
        let mut v = self.values;
        let v = &mut v[..self.len];
        v.sort_by(f64::total_cmp);
        Some(if self.len % 2 == 1 {
            v[self.len / 2]
        } else {
            0.5 * (v[self.len / 2 - 1] + v[self.len / 2])
        })
    }
}

/// What the adaptive threshold has seen of the gait.
#[derive(Debug, Clone, Copy, PartialEq)]
struct GaitWatch {
    config: AdaptiveThreshold,
    /// The current swing's largest rate (rad/s).
    swing_peak: f64,
    peaks: History,
    periods: History,
    last_stance_s: Option<f64>,
    threshold: f64,
}

impl GaitWatch {
    fn new(config: AdaptiveThreshold, initial_rad_s: f64) -> Self {
        Self {
            config,
            swing_peak: 0.0,
            peaks: History::new(),
            periods: History::new(),
            last_stance_s: None,
            threshold: initial_rad_s,
        }
    }

    fn swing(&mut self, rate: f64) {
        self.swing_peak = self.swing_peak.max(rate);
    }

    /// A stance that began at `since_s` (s) is confirmed: the swing before it is over.
    fn stance(&mut self, since_s: f64) {
        if let Some(last) = self.last_stance_s {
            let period = since_s - last;
            let (lo, hi) = STRIDE_PERIOD_RANGE_S;
            if (lo..=hi).contains(&period) {
                self.periods.push(period);
                self.peaks.push(self.swing_peak);
            }
        }
        self.last_stance_s = Some(since_s);
        self.swing_peak = 0.0;
        if let (Some(peak), Some(period)) = (self.peaks.median(), self.periods.median()) {
            let c = self.config;
            self.threshold = (c.time_constant_s * peak / period).clamp(c.min_rad_s, c.max_rad_s);
        }
    }

    /// After a gap: the next stance starts no stride.
    fn gap(&mut self) {
        self.last_stance_s = None;
        self.swing_peak = 0.0;
    }
}

/// The SHOE test's window of samples and its gravity estimate. Fixed capacity.
#[derive(Debug, Clone)]
struct ShoeWindow {
    config: ShoeConfig,
    /// (t_s, specific force m/s^2, angular rate rad/s), oldest first from `start`.
    samples: Vec<(f64, Vector3<f64>, Vector3<f64>)>,
    start: usize,
    len: usize,
    gravity: Option<f64>,
    last_t: Option<f64>,
}

impl ShoeWindow {
    fn new(config: ShoeConfig) -> Self {
        let capacity = (config.window_s * config.max_rate_hz).ceil().max(1.0) as usize + 1;
        Self {
            config,
            samples: vec![(0.0, Vector3::zeros(), Vector3::zeros()); capacity],
            start: 0,
            len: 0,
            gravity: None,
            last_t: None,
        }
    }

    fn push(&mut self, t_s: f64, accel: &Vector3<f64>, omega: &Vector3<f64>) {
        let cap = self.samples.len();
        if self.len == cap {
            self.start = (self.start + 1) % cap;
            self.len -= 1;
        }
        self.samples[(self.start + self.len) % cap] = (t_s, *accel, *omega);
        self.len += 1;
        while self.len > 1 && t_s - self.samples[self.start].0 >= self.config.window_s {
            self.start = (self.start + 1) % cap;
            self.len -= 1;
        }
    }

    fn iter(&self) -> impl Iterator<Item = &(f64, Vector3<f64>, Vector3<f64>)> {
        let cap = self.samples.len();
        (0..self.len).map(move |i| &self.samples[(self.start + i) % cap])
    }

    /// The statistic `T` of the SHOE test (dimensionless):
    /// `T = 1/W sum_k (|a_k - g mean_a/|mean_a||^2 / sigma_a^2 + |w_k|^2 / sigma_g^2)`,
    /// the accelerometer term left out when `with_accel` is false.
    fn statistic(&self, with_accel: bool) -> f64 {
        let w = self.len as f64;
        let gyro: f64 = self.iter().map(|(_, _, g)| g.norm_squared()).sum::<f64>()
            / self.config.sigma_gyro_rad_s.powi(2);
        if !with_accel {
            return gyro / w;
        }
        let mean_a = self.iter().map(|(_, a, _)| *a).sum::<Vector3<f64>>() / w;
        let g = self.gravity.unwrap_or_else(|| mean_a.norm());
        let up = mean_a.try_normalize(1e-9).unwrap_or_else(Vector3::zeros) * g;
        let accel: f64 = self
            .iter()
            .map(|(_, a, _)| (a - up).norm_squared())
            .sum::<f64>()
            / self.config.sigma_accel_m_s2.powi(2);
        (accel + gyro) / w
    }

    /// Follows the magnitude of the specific force while the foot stands (m/s^2): devices
    /// read 9.5-9.9 at rest, so it is measured, not assumed.
    fn learn_gravity(&mut self, t_s: f64, standing: bool) {
        let dt = self.last_t.map_or(0.0, |t0| (t_s - t0).max(0.0));
        self.last_t = Some(t_s);
        let w = self.len as f64;
        let norm = (self.iter().map(|(_, a, _)| *a).sum::<Vector3<f64>>() / w).norm();
        self.gravity = match self.gravity {
            None => Some(norm),
            Some(g) if standing => Some(g + (norm - g) * (GRAVITY_RATE_PER_S * dt).min(1.0)),
            Some(g) => Some(g),
        };
    }

    fn clear(&mut self) {
        self.start = 0;
        self.len = 0;
    }
}

/// The stance detector: a step function over bias-corrected angular rates (and, for SHOE,
/// specific forces). It allocates only at construction.
#[derive(Debug, Clone)]
pub struct StanceDetector {
    config: StanceConfig,
    phase: GaitPhase,
    below_since: Option<f64>,
    estimator: PitchAxisEstimator,
    axis: Option<Unit<Vector3<f64>>>,
    gait: Option<GaitWatch>,
    shoe: Option<ShoeWindow>,
}

impl StanceDetector {
    /// A detector that starts in swing: the first stance must be seen, not assumed.
    pub fn new(config: StanceConfig) -> Self {
        let axis = match config.metric {
            StanceMetric::PitchAxis(a) => Unit::try_new(a, 1e-9),
            _ => None,
        };
        let shoe = (config.metric == StanceMetric::Shoe).then(|| ShoeWindow::new(config.shoe));
        Self {
            config,
            phase: GaitPhase::Swing,
            below_since: None,
            estimator: PitchAxisEstimator::new(),
            axis,
            gait: config
                .adaptive
                .map(|a| GaitWatch::new(a, config.threshold_rad_s)),
            shoe,
        }
    }

    /// The current phase.
    pub fn phase(&self) -> GaitPhase {
        self.phase
    }

    /// The pitch axis in use (body frame), if the metric has one and it is known.
    pub fn pitch_axis(&self) -> Option<Unit<Vector3<f64>>> {
        self.axis
    }

    /// The rate threshold in use now (rad/s): the configured one, or the adaptive one.
    pub fn threshold_rad_s(&self) -> f64 {
        self.gait
            .as_ref()
            .map_or(self.config.threshold_rad_s, |g| g.threshold)
    }

    /// The SHOE test's gravity estimate (m/s^2), once it has seen a sample.
    pub fn gravity_m_s2(&self) -> Option<f64> {
        self.shoe.as_ref().and_then(|s| s.gravity)
    }

    /// The thresholded quantity for `omega` (rad/s). With the automatic pitch axis the
    /// norm stands in until enough swing has been seen to find the axis; for SHOE this is
    /// the rate's norm, what the adaptive threshold watches.
    pub fn metric(&self, omega: &Vector3<f64>) -> f64 {
        match (self.config.metric, self.axis) {
            (StanceMetric::GyroNorm | StanceMetric::Shoe, _) | (_, None) => omega.norm(),
            (_, Some(axis)) => omega.dot(&axis).abs(),
        }
    }

    /// Feeds one bias-corrected angular rate `omega` (rad/s) at time `t_s` (s). With the
    /// SHOE metric only the test's gyro term is used: feed it with [`Self::update_imu`].
    pub fn update(&mut self, t_s: f64, omega: &Vector3<f64>) -> DetectorEvent {
        self.step(t_s, omega, None)
    }

    /// Feeds one bias-corrected angular rate `omega` (rad/s) and specific force `accel`
    /// (m/s^2, sensor frame) at time `t_s` (s). The rate metrics ignore `accel`; SHOE uses
    /// both.
    pub fn update_imu(
        &mut self,
        t_s: f64,
        omega: &Vector3<f64>,
        accel: &Vector3<f64>,
    ) -> DetectorEvent {
        self.step(t_s, omega, Some(accel))
    }

    /// Whether this sample is under the threshold.
    fn below(&mut self, t_s: f64, omega: &Vector3<f64>, accel: Option<&Vector3<f64>>) -> bool {
        let rate = self.metric(omega);
        let Some(shoe) = self.shoe.as_mut() else {
            return rate < self.threshold_rad_s();
        };
        shoe.push(t_s, accel.unwrap_or(&Vector3::zeros()), omega);
        if accel.is_some() {
            shoe.learn_gravity(t_s, self.phase == GaitPhase::Stance);
        }
        let t = shoe.statistic(accel.is_some());
        let scale = self.threshold_rad_s() / self.config.threshold_rad_s;
        t < self.config.shoe.gamma * scale * scale
    }

    fn step(
        &mut self,
        t_s: f64,
        omega: &Vector3<f64>,
        accel: Option<&Vector3<f64>>,
    ) -> DetectorEvent {
        let below = self.below(t_s, omega, accel);
        match self.phase {
            GaitPhase::Stance if below => DetectorEvent::Nothing,
            GaitPhase::Stance => {
                self.phase = GaitPhase::Swing;
                self.below_since = None;
                self.learn(omega);
                DetectorEvent::StanceEnded
            }
            GaitPhase::Swing if below => match self.below_since {
                None => {
                    self.below_since = Some(t_s);
                    DetectorEvent::Candidate
                }
                Some(since_s) if t_s - since_s >= self.config.min_stance_s => {
                    self.phase = GaitPhase::Stance;
                    self.refresh_axis();
                    if let Some(gait) = self.gait.as_mut() {
                        gait.stance(since_s);
                    }
                    DetectorEvent::StanceConfirmed { since_s }
                }
                Some(_) => DetectorEvent::Nothing,
            },
            GaitPhase::Swing => {
                self.learn(omega);
                if self.below_since.take().is_some() {
                    DetectorEvent::CandidateDropped
                } else {
                    DetectorEvent::Nothing
                }
            }
        }
    }

    /// Forgets any stance in progress (after a gap in the data): the next stance must be
    /// seen afresh.
    pub fn reset_phase(&mut self) {
        self.phase = GaitPhase::Swing;
        self.below_since = None;
        if let Some(gait) = self.gait.as_mut() {
            gait.gap();
        }
        if let Some(shoe) = self.shoe.as_mut() {
            shoe.clear();
        }
    }

    fn learn(&mut self, omega: &Vector3<f64>) {
        if self.config.metric == StanceMetric::PitchAxisAuto {
            self.estimator.add(omega);
        }
        let rate = self.metric(omega);
        if let Some(gait) = self.gait.as_mut() {
            gait.swing(rate);
        }
    }

    fn refresh_axis(&mut self) {
        if self.config.metric == StanceMetric::PitchAxisAuto {
            self.axis = self.estimator.axis();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(metric: StanceMetric) -> StanceConfig {
        StanceConfig {
            metric,
            threshold_rad_s: 0.5,
            min_stance_s: 0.1,
            ..StanceConfig::default()
        }
    }

    /// Feeds `rate(t)` at `hz` for `secs`, returning the confirmed stance start times.
    fn run(
        det: &mut StanceDetector,
        hz: f64,
        secs: f64,
        rate: impl Fn(f64) -> Vector3<f64>,
    ) -> Vec<f64> {
        let n = (secs * hz) as usize;
        let mut found = vec![];
        for i in 0..n {
            let t = i as f64 / hz;
            if let DetectorEvent::StanceConfirmed { since_s } = det.update(t, &rate(t)) {
                found.push(since_s);
            }
        }
        found
    }

    /// A walk: 0.4 s of stance then a 0.6 s swing of 5 rad/s peak about body y, each second.
    fn walking(t: f64) -> Vector3<f64> {
        let phase = t.fract();
        if phase < 0.4 {
            Vector3::new(0.01, -0.02, 0.01)
        } else {
            let s = ((phase - 0.4) / 0.6 * 2.0 * std::f64::consts::PI).sin();
            Vector3::new(0.3 * s, 5.0 * s, 0.2 * s)
        }
    }

    #[test]
    fn finds_one_stance_per_second_of_walking_at_any_rate() {
        for hz in [100.0, 200.0, 820.0] {
            let mut det = StanceDetector::new(config(StanceMetric::GyroNorm));
            let found = run(&mut det, hz, 10.0, walking);
            assert_eq!(found.len(), 10, "at {hz} Hz");
            for (k, t) in found.iter().enumerate() {
                // the sine crosses 0.5 rad/s just before the stance begins
                assert!(
                    (t - k as f64).abs() < 0.02 || (t - (k as f64 + 1.0)).abs() < 0.02,
                    "{t}"
                );
            }
        }
    }

    #[test]
    fn a_zero_crossing_shorter_than_the_minimum_is_not_a_stance() {
        let mut det = StanceDetector::new(config(StanceMetric::GyroNorm));
        // swinging at 3 rad/s with a 50 ms dip through zero at t = 1 s
        let found = run(&mut det, 200.0, 2.0, |t| {
            let r = if (t - 1.0).abs() < 0.025 { 0.0 } else { 3.0 };
            Vector3::new(0.0, r, 0.0)
        });
        assert!(found.is_empty());
    }

    #[test]
    fn finds_the_pitch_axis_of_a_tilted_mount() {
        let mut det = StanceDetector::new(config(StanceMetric::PitchAxisAuto));
        // the foot pitches about body (x + z)/sqrt(2), as for a module mounted on its side
        let axis = Vector3::new(1.0, 0.0, 1.0).normalize();
        run(&mut det, 200.0, 5.0, |t| {
            let w = walking(t);
            axis * w.y + Vector3::new(0.0, w.x, 0.0)
        });
        let found = det.pitch_axis().expect("axis found after five strides");
        assert!(found.dot(&axis).abs() > 0.99, "{found:?}");
    }

    #[test]
    fn pitch_axis_metric_ignores_a_turn_on_the_spot() {
        let mut det = StanceDetector::new(config(StanceMetric::PitchAxis(Vector3::y())));
        // yawing at 1 rad/s with no pitch: under the pitch threshold, so a stance
        let found = run(&mut det, 200.0, 1.0, |_| Vector3::new(0.0, 0.0, 1.0));
        assert_eq!(found.len(), 1);
        let mut det = StanceDetector::new(config(StanceMetric::GyroNorm));
        let found = run(&mut det, 200.0, 1.0, |_| Vector3::new(0.0, 0.0, 1.0));
        assert!(found.is_empty());
    }

    #[test]
    fn stance_ends_on_the_first_sample_over_the_threshold() {
        let mut det = StanceDetector::new(config(StanceMetric::GyroNorm));
        let still = Vector3::zeros();
        let moving = Vector3::new(0.0, 2.0, 0.0);
        assert_eq!(det.update(0.0, &still), DetectorEvent::Candidate);
        assert_eq!(det.update(0.05, &still), DetectorEvent::Nothing);
        assert_eq!(
            det.update(0.1, &still),
            DetectorEvent::StanceConfirmed { since_s: 0.0 }
        );
        assert_eq!(det.phase(), GaitPhase::Stance);
        assert_eq!(det.update(0.15, &moving), DetectorEvent::StanceEnded);
        assert_eq!(det.phase(), GaitPhase::Swing);
    }

    /// A gait of `period` s: still (0.02 rad/s, or `residual` rad/s in stance) for
    /// `stance` s, then a swing of one sine period of `peak` rad/s about body y.
    fn gait(period: f64, stance: f64, peak: f64, residual: f64) -> impl Fn(f64) -> Vector3<f64> {
        move |t| {
            let phase = t % period;
            if phase < stance {
                Vector3::new(residual, 0.02, 0.0)
            } else {
                let s = ((phase - stance) / (period - stance) * 2.0 * std::f64::consts::PI).sin();
                Vector3::new(0.0, peak * s, 0.0)
            }
        }
    }

    fn adaptive() -> StanceConfig {
        StanceConfig {
            adaptive: Some(AdaptiveThreshold {
                time_constant_s: 0.13,
                ..AdaptiveThreshold::default()
            }),
            ..StanceConfig::default()
        }
    }

    #[test]
    fn the_default_threshold_is_fixed_and_json_without_the_new_options_parses() {
        let json = r#"{"metric":"gyro-norm","threshold_rad_s":0.9,"min_stance_s":0.06}"#;
        let c: StanceConfig = serde_json::from_str(json).expect("an old config parses");
        assert_eq!(c, StanceConfig::default());
        assert_eq!(c.adaptive, None);
        let mut det = StanceDetector::new(c);
        run(&mut det, 200.0, 10.0, gait(0.7, 0.15, 12.0, 1.2));
        assert_eq!(det.threshold_rad_s(), 0.9);
    }

    #[test]
    fn adaptive_threshold_rises_on_a_run_and_falls_back_on_a_slow_walk() {
        let mut det = StanceDetector::new(adaptive());
        // a run: 0.7 s strides with a 12 rad/s swing: 0.13 s * 12 / 0.7 = 2.2, capped at 2
        run(&mut det, 200.0, 10.0, gait(0.7, 0.15, 12.0, 0.0));
        assert!(
            (det.threshold_rad_s() - 2.0).abs() < 1e-9,
            "{}",
            det.threshold_rad_s()
        );
        // then a slow walk: 1.4 s strides, 5 rad/s: 0.13 * 5 / 1.4 = 0.46, floored at 0.9
        let slow = gait(1.4, 0.5, 5.0, 0.0);
        let n = (20.0 * 200.0) as usize;
        for i in 0..n {
            let t = i as f64 / 200.0;
            det.update(10.0 + t, &slow(t));
        }
        assert!(
            (det.threshold_rad_s() - 0.9).abs() < 1e-9,
            "{}",
            det.threshold_rad_s()
        );
    }

    #[test]
    fn adaptive_threshold_follows_peak_over_period_between_its_bounds() {
        let mut det = StanceDetector::new(adaptive());
        // 1 s strides, 10 rad/s peak: 0.13 * 10 / 1 = 1.3 rad/s
        run(&mut det, 400.0, 12.0, gait(1.0, 0.3, 10.0, 0.0));
        assert!(
            (det.threshold_rad_s() - 1.3).abs() < 0.01,
            "{}",
            det.threshold_rad_s()
        );
    }

    #[test]
    fn a_run_whose_stance_never_stills_keeps_its_stances_with_the_adaptive_threshold() {
        // a standing start, three strides of a run with still stances (the threshold
        // learns the gait from them), then 20 s of running with stances of 0.15 s at
        // 1.2 rad/s: the foot rolls over and is never under the fixed 0.9 rad/s
        let still = gait(0.7, 0.15, 12.0, 0.0);
        let rolling = gait(0.7, 0.15, 12.0, 1.2);
        let rate = |t: f64| match t {
            t if t < 1.0 => Vector3::zeros(),
            t if t < 3.1 => still(t - 1.0),
            t => rolling(t - 1.0),
        };
        let mut fixed = StanceDetector::new(StanceConfig::default());
        let mut adapt = StanceDetector::new(adaptive());
        let late = |found: Vec<f64>| found.into_iter().filter(|t| *t > 3.5).count();
        // rolling stances start at 1 + 0.7 k: from 3.8 to 22.7 s, 28 of them
        assert_eq!(late(run(&mut fixed, 200.0, 23.0, rate)), 0);
        assert_eq!(late(run(&mut adapt, 200.0, 23.0, rate)), 28);
    }

    #[test]
    fn adaptive_threshold_adds_no_stance_to_a_slow_walk() {
        // 1.4 s strides with a 6 rad/s swing: its mid-swing zero crossing spends 43 ms
        // under 0.9 rad/s, and 0.13 s * 6 / 1.4 = 0.56 rad/s is floored at 0.9
        let slow = gait(1.4, 0.5, 6.0, 0.0);
        let mut fixed = StanceDetector::new(StanceConfig::default());
        let mut adapt = StanceDetector::new(adaptive());
        let a = run(&mut fixed, 200.0, 14.0, &slow);
        let b = run(&mut adapt, 200.0, 14.0, &slow);
        assert_eq!(a.len(), 10);
        assert_eq!(a, b);
    }

    fn shoe() -> StanceConfig {
        StanceConfig {
            metric: StanceMetric::Shoe,
            ..StanceConfig::default()
        }
    }

    /// Feeds rate and specific force at `hz` for `secs`, returning confirmed stance starts.
    fn run_imu(
        det: &mut StanceDetector,
        hz: f64,
        secs: f64,
        imu: impl Fn(f64) -> (Vector3<f64>, Vector3<f64>),
    ) -> Vec<f64> {
        let mut found = vec![];
        for i in 0..(secs * hz) as usize {
            let t = i as f64 / hz;
            let (w, a) = imu(t);
            if let DetectorEvent::StanceConfirmed { since_s } = det.update_imu(t, &w, &a) {
                found.push(since_s);
            }
        }
        found
    }

    #[test]
    fn shoe_fires_on_a_still_foot_on_a_device_that_reads_9_6() {
        let mut det = StanceDetector::new(shoe());
        // gravity of 9.6 m/s^2 spread over x and z (a tilted mount), noise-free
        let g = Vector3::new(-2.5, 0.0, -9.6f64.powi(2).sub_sqrt(2.5));
        let found = run_imu(&mut det, 200.0, 1.0, |_| (Vector3::zeros(), g));
        assert_eq!(found.len(), 1);
        assert!(found[0] < 0.01, "{found:?}");
        assert!((det.gravity_m_s2().expect("measured") - 9.6).abs() < 1e-9);
    }

    trait SubSqrt {
        fn sub_sqrt(self, b: f64) -> f64;
    }

    impl SubSqrt for f64 {
        /// `sqrt(self - b^2)`.
        fn sub_sqrt(self, b: f64) -> f64 {
            (self - b * b).sqrt()
        }
    }

    #[test]
    fn shoe_does_not_fire_while_the_foot_accelerates_without_turning() {
        // after a standing second, the foot is pushed up at 8 m/s^2 without turning: the
        // gyro sees a stance, SHOE sees |a| 8 m/s^2 off gravity: T = 64 / 0.01^2 > gamma
        let g = Vector3::new(0.0, 0.0, 9.8);
        let imu = |t: f64| {
            let push = if t < 1.0 { 0.0 } else { 8.0 };
            (Vector3::zeros(), g * (1.0 + push / 9.8))
        };
        let mut det = StanceDetector::new(shoe());
        let found = run_imu(&mut det, 200.0, 2.0, imu);
        assert_eq!(found.len(), 1, "only the standing start: {found:?}");
        assert_eq!(det.phase(), GaitPhase::Swing);
        let mut gyro_only = StanceDetector::new(StanceConfig::default());
        run_imu(&mut gyro_only, 200.0, 2.0, imu);
        assert_eq!(gyro_only.phase(), GaitPhase::Stance);
    }

    #[test]
    fn shoe_finds_each_stance_of_a_walk_at_any_rate() {
        // the walk of `walking`, with the specific force of a foot that accelerates in swing
        for hz in [100.0, 200.0, 820.0] {
            let mut det = StanceDetector::new(shoe());
            let found = run_imu(&mut det, hz, 10.0, |t| {
                let w = walking(t);
                (w, Vector3::new(2.0 * w.y, 0.0, 9.7))
            });
            assert_eq!(found.len(), 10, "at {hz} Hz: {found:?}");
        }
    }

    #[test]
    fn update_without_the_accelerometer_leaves_the_rate_metrics_unchanged() {
        let mut a = StanceDetector::new(StanceConfig::default());
        let mut b = StanceDetector::new(StanceConfig::default());
        for i in 0..2000 {
            let t = i as f64 / 200.0;
            let w = walking(t);
            assert_eq!(
                a.update(t, &w),
                b.update_imu(t, &w, &Vector3::new(1.0, 2.0, 3.0))
            );
        }
    }

    #[test]
    fn the_shoe_window_holds_its_duration_of_samples() {
        let mut w = ShoeWindow::new(ShoeConfig::default());
        assert_eq!(w.samples.len(), 26);
        for i in 0..100 {
            w.push(i as f64 / 200.0, &Vector3::zeros(), &Vector3::zeros());
        }
        assert_eq!(w.len, 5, "0.025 s at 200 Hz");
        for i in 0..2000 {
            w.push(
                1.0 + i as f64 / 2000.0,
                &Vector3::zeros(),
                &Vector3::zeros(),
            );
        }
        assert_eq!(w.len, 26, "capped at the capacity sized for 1000 Hz");
    }
}
