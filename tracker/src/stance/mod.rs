//! Stance-phase detection (Section III-A): the foot's angular rate stays under a threshold
//! for a minimum time.
//!
//! The paper thresholds its module's y gyro, for how the module sat on its shoe. Real mounts
//! differ, so the rate compared is the norm of all three axes by default; the pitch axis
//! (the principal axis of the swing's rate, found from the data) or a body axis can be asked
//! for instead.
//!
//! The threshold follows the gait ([`AdaptiveThreshold`], on by default): a running foot
//! never stills and a crawling one barely turns, and one fixed threshold serves neither.
//! Fixed, it is the paper's. The detector also takes the engine's word that the foot cannot
//! be at rest whatever its rate says (its estimated velocity is far from zero mid-swing).
//!
//! The SHOE detector ([`StanceMetric::Shoe`]) of Skog, Händel, Nilsson and Rantakokko,
//! "Zero-velocity detection — an algorithm evaluation" (IEEE Trans. Biomed. Eng., 2010), a
//! likelihood-ratio test over a short window of accelerometer and gyro samples, is offered
//! beside it (feed it with [`StanceDetector::update_imu`]).

mod adaptive;
mod pitch_axis;
mod shock;
mod shoe;

pub use adaptive::AdaptiveThreshold;
use adaptive::GaitThreshold;
use nalgebra::{Unit, Vector3};
pub use pitch_axis::PitchAxisEstimator;
use serde::{Deserialize, Serialize};
use shock::Gravity;
pub use shoe::ShoeConfig;
use shoe::ShoeWindow;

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

/// Settings of the stance detector. Thresholds are physical: rad/s and seconds, so the same
/// values serve any sample rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StanceConfig {
    /// What is thresholded.
    pub metric: StanceMetric,
    /// Angular-rate threshold (rad/s); with an adaptive threshold, its value until the
    /// gait has been seen.
    pub threshold_rad_s: f64,
    /// How long the rate must stay under the threshold before a stance is confirmed (s);
    /// with an adaptive threshold, in a walk (shorter as the threshold rises).
    pub min_stance_s: f64,
    /// A threshold that follows the gait (the default); `None` keeps it fixed.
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
            min_stance_s: 0.04,
            adaptive: Some(AdaptiveThreshold::default()),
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

/// The stance detector: a step function over bias-corrected angular rates (and, for SHOE,
/// specific forces). It allocates only at construction.
#[derive(Debug, Clone)]
pub struct StanceDetector {
    config: StanceConfig,
    phase: GaitPhase,
    below_since: Option<f64>,
    estimator: PitchAxisEstimator,
    axis: Option<Unit<Vector3<f64>>>,
    gait: Option<GaitThreshold>,
    shoe: Option<ShoeWindow>,
    gravity: Gravity,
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
                .map(|a| GaitThreshold::new(a, config.threshold_rad_s, config.shoe.max_rate_hz)),
            shoe,
            gravity: Gravity::default(),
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
            .map_or(self.config.threshold_rad_s, GaitThreshold::threshold)
    }

    /// How long the rate must stay under the threshold (s): the configured minimum in a
    /// walk, shorter as the threshold rises with a faster gait (a running foot is on the
    /// ground for a tenth of a second, and still for less).
    pub fn min_stance_s(&self) -> f64 {
        let base = self.config.min_stance_s;
        match (&self.gait, self.config.adaptive) {
            (Some(g), Some(a)) if g.threshold() > a.min_rad_s => base * a.min_rad_s / g.threshold(),
            _ => base,
        }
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
        self.step(t_s, omega, None, true)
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
        self.step(t_s, omega, Some(accel), true)
    }

    /// As [`Self::update_imu`], with `plausible` false where the foot cannot be at rest
    /// whatever its rate says: no stance starts there.
    pub fn update_gated(
        &mut self,
        t_s: f64,
        omega: &Vector3<f64>,
        accel: &Vector3<f64>,
        plausible: bool,
    ) -> DetectorEvent {
        self.step(t_s, omega, Some(accel), plausible)
    }

    /// Whether this sample is under the threshold.
    fn below(&mut self, t_s: f64, omega: &Vector3<f64>, accel: Option<&Vector3<f64>>) -> bool {
        let mut raw = self.metric(omega);
        if let (Some(a), Some(f)) = (self.config.adaptive, accel)
            && a.accel_scale_m_s2 > 0.0
        {
            // a foot landing is struck, not still: the shock's specific force far from
            // gravity's counts as rate
            let g = self
                .gravity
                .learn(t_s, f.norm(), self.phase == GaitPhase::Stance);
            let shock = (f.norm() - g) / a.accel_scale_m_s2;
            raw = raw.hypot(shock);
        }
        let rate = match self.gait.as_mut() {
            Some(g) => g.step(t_s, raw),
            None => raw,
        };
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
        plausible: bool,
    ) -> DetectorEvent {
        let below = self.below(t_s, omega, accel) && plausible;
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
                Some(since_s) if t_s - since_s >= self.min_stance_s() => {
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

    /// Lets a gentle gait (a crawl) lower the threshold's bound: once the track has
    /// started, not while the foot stands before its first stride.
    pub fn allow_gentle(&mut self, allowed: bool) {
        if let Some(g) = self.gait.as_mut() {
            g.allow_gentle(allowed);
        }
    }

    /// Forgets any stance in progress (after a gap in the data): the next stance must be
    /// seen afresh.
    pub fn reset_phase(&mut self) {
        self.phase = GaitPhase::Swing;
        self.below_since = None;
        if let Some(gait) = self.gait.as_mut() {
            gait.clear();
        }
        if let Some(shoe) = self.shoe.as_mut() {
            shoe.clear();
        }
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
            adaptive: None,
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
                let s = ((phase - stance) / (period - stance) * std::f64::consts::PI).sin();
                Vector3::new(residual * (1.0 - s), peak * s, 0.0)
            }
        }
    }

    fn fixed() -> StanceConfig {
        StanceConfig {
            adaptive: None,
            min_stance_s: 0.06,
            ..StanceConfig::default()
        }
    }

    #[test]
    fn json_without_the_newer_options_parses_to_a_fixed_threshold() {
        let json = r#"{"metric":"gyro-norm","threshold_rad_s":0.9,"min_stance_s":0.06}"#;
        let c: StanceConfig = serde_json::from_str(json).expect("an old config parses");
        assert_eq!(c, fixed());
        let mut det = StanceDetector::new(c);
        run(&mut det, 200.0, 10.0, gait(0.7, 0.15, 12.0, 1.2));
        assert_eq!(det.threshold_rad_s(), 0.9);
    }

    #[test]
    fn a_run_whose_stance_never_stills_keeps_its_stances_by_default() {
        // a standing start, then 20 s of running with stances of 0.12 s at 1.2 rad/s: the
        // foot rolls over and is never under the fixed 0.9 rad/s
        let rolling = gait(0.7, 0.12, 12.0, 1.2);
        let rate = |t: f64| {
            if t < 1.0 {
                Vector3::zeros()
            } else {
                rolling(t - 1.0)
            }
        };
        let late = |found: Vec<f64>| found.into_iter().filter(|t| *t > 3.0).count();
        let mut fixed_det = StanceDetector::new(fixed());
        assert_eq!(late(run(&mut fixed_det, 200.0, 23.0, rate)), 0);
        // stances start at 1 + 0.7 k: from 3.1 to 22.7 s, 29 of them
        let mut adapt = StanceDetector::new(StanceConfig::default());
        assert_eq!(late(run(&mut adapt, 200.0, 23.0, rate)), 29);
        assert!(
            (2.0..3.0).contains(&adapt.threshold_rad_s()),
            "{}",
            adapt.threshold_rad_s()
        );
    }

    #[test]
    fn a_crawl_whose_swing_barely_turns_keeps_its_strides_by_default() {
        // 3 s a stride: a still second, then 2 s of dragging the shoe at up to 0.8 rad/s,
        // under the fixed threshold throughout
        let crawl = gait(3.0, 1.0, 0.8, 0.0);
        let rate = |t: f64| {
            if t < 2.0 {
                Vector3::zeros()
            } else {
                crawl(t - 2.0)
            }
        };
        let mut fixed_det = StanceDetector::new(fixed());
        assert_eq!(run(&mut fixed_det, 200.0, 32.0, rate).len(), 1);
        // once the track has started, one stance a stride: the standing start and ten more
        let mut adapt = StanceDetector::new(StanceConfig::default());
        adapt.allow_gentle(true);
        assert_eq!(run(&mut adapt, 200.0, 32.0, rate).len(), 11);
    }

    #[test]
    fn the_adaptive_threshold_adds_no_stance_to_a_walk() {
        // 1.1 s strides with a 6 rad/s swing and a 40 ms mid-swing zero crossing
        let walk = gait(1.1, 0.45, 6.0, 0.0);
        let mut fixed_det = StanceDetector::new(fixed());
        let mut adapt = StanceDetector::new(StanceConfig::default());
        let a = run(&mut fixed_det, 200.0, 14.0, &walk);
        let b = run(&mut adapt, 200.0, 14.0, &walk);
        assert_eq!(a.len(), 13);
        assert_eq!(b.len(), 13);
    }

    #[test]
    fn an_implausible_rest_starts_no_stance() {
        let mut det = StanceDetector::new(StanceConfig::default());
        let mut found = 0;
        for k in 0..400 {
            let t = k as f64 / 200.0;
            // still throughout, but the engine says the foot moves for the first second
            let e = det.update_gated(t, &Vector3::zeros(), &Vector3::new(0.0, 0.0, 9.8), t >= 1.0);
            if let DetectorEvent::StanceConfirmed { since_s } = e {
                assert!(since_s >= 1.0);
                found += 1;
            }
        }
        assert_eq!(found, 1);
    }

    fn shoe() -> StanceConfig {
        StanceConfig {
            metric: StanceMetric::Shoe,
            adaptive: None,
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
}
