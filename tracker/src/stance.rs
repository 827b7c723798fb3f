//! Stance-phase detection (Section III-A): the angular rate about the foot's pitch axis
//! stays under a threshold for a minimum time.
//!
//! The paper thresholds its module's y gyro because of how the module sat on the shoe. Real
//! mounts differ, so the pitch axis is found from the data: the foot swings mostly about
//! one axis, the principal axis of the angular rate seen in swing. The gyro-norm form
//! (all three axes) is offered beside it.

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
}

/// Settings of the stance detector. Thresholds are physical: rad/s and seconds, so the same
/// values serve any sample rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StanceConfig {
    /// What is thresholded.
    pub metric: StanceMetric,
    /// Angular-rate threshold (rad/s).
    pub threshold_rad_s: f64,
    /// How long the rate must stay under the threshold before a stance is confirmed (s).
    pub min_stance_s: f64,
}

impl Default for StanceConfig {
    fn default() -> Self {
        Self {
            metric: StanceMetric::GyroNorm,
            threshold_rad_s: 0.9,
            min_stance_s: 0.06,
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

/// The stance detector: a step function over bias-corrected angular rates.
#[derive(Debug, Clone)]
pub struct StanceDetector {
    config: StanceConfig,
    phase: GaitPhase,
    below_since: Option<f64>,
    estimator: PitchAxisEstimator,
    axis: Option<Unit<Vector3<f64>>>,
}

impl StanceDetector {
    /// A detector that starts in swing: the first stance must be seen, not assumed.
    pub fn new(config: StanceConfig) -> Self {
        let axis = match config.metric {
            StanceMetric::PitchAxis(a) => Unit::try_new(a, 1e-9),
            _ => None,
        };
        Self {
            config,
            phase: GaitPhase::Swing,
            below_since: None,
            estimator: PitchAxisEstimator::new(),
            axis,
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

    /// The thresholded quantity for `omega` (rad/s). With the automatic pitch axis the
    /// norm stands in until enough swing has been seen to find the axis.
    pub fn metric(&self, omega: &Vector3<f64>) -> f64 {
        match (self.config.metric, self.axis) {
            (StanceMetric::GyroNorm, _) | (_, None) => omega.norm(),
            (_, Some(axis)) => omega.dot(&axis).abs(),
        }
    }

    /// Feeds one bias-corrected angular rate `omega` (rad/s) at time `t_s` (s).
    pub fn update(&mut self, t_s: f64, omega: &Vector3<f64>) -> DetectorEvent {
        let below = self.metric(omega) < self.config.threshold_rad_s;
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
    }

    fn learn(&mut self, omega: &Vector3<f64>) {
        if self.config.metric == StanceMetric::PitchAxisAuto {
            self.estimator.add(omega);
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
}
