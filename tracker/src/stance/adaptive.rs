//! A stance threshold that follows the gait.
//!
//! A walking foot's stance is nearly still (0.1 to 0.3 rad/s at its stillest, the swing
//! 6 to 9 rad/s); a running foot never stills (1 to 3 rad/s at its stillest stance, 8 to
//! 12 in swing); a crawling knee-walker's shoe turns at under 1 rad/s even in its swing,
//! and rests at 0.01. One fixed threshold misses the run's stances or merges the crawl's
//! strides. So the threshold is set from what the foot did in the last few seconds:
//!
//! - the *floor*: the least (low-passed) rate of the last `floor_window_s`, which covers a
//!   gait cycle at any pace, so it is the stillest moment of the latest stance. A stance is
//!   wherever the rate comes within `floor_ratio` of it: 0.9 rad/s (the lower bound) in a
//!   walk, 3 to 4 rad/s in a run;
//! - the lower bound itself falls when the whole gait is gentle: to `gentle_ratio` of the
//!   largest rate of the last `peak_window_s` (a crawl's swing), but never under
//!   `floor_rad_s`;
//! - and the threshold never exceeds `peak_cap_ratio` of that largest rate: a stance is a
//!   dip between swings, and a foot turning steadily has none.
//!
//! Both windows are sliding extremes kept by monotonic queues of fixed capacity: O(1) a
//! sample, no allocation after construction.

use serde::{Deserialize, Serialize};

/// Settings of the gait-following threshold (rad/s and seconds, so they serve any rate).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AdaptiveThreshold {
    /// Threshold per unit of the floor (dimensionless).
    pub floor_ratio: f64,
    /// The window the floor is the least rate of (s).
    pub floor_window_s: f64,
    /// The lowest threshold (rad/s) of a vigorous gait ...
    pub min_rad_s: f64,
    /// ... and the highest of any (rad/s).
    pub max_rad_s: f64,
    /// In a gentle gait the lowest threshold is this fraction of the largest rate ...
    pub gentle_ratio: f64,
    /// ... of this window (s) ...
    pub peak_window_s: f64,
    /// ... but never under this (rad/s).
    pub floor_rad_s: f64,
    /// The threshold never exceeds this fraction of the largest rate of the peak window: a
    /// foot that turns steadily (in a lift, on the spot) is not standing, however steady,
    /// while a running foot's stance is a dip between swings several times faster.
    pub peak_cap_ratio: f64,
    /// Time constant of the low-pass on the rate before it is compared (s; 0: none): an
    /// instant's dip through zero mid-swing is not a stance.
    pub smoothing_s: f64,
    /// A specific force this far from gravity's (m/s^2) counts as 1 rad/s of rate (0: the
    /// rate alone): a running foot's rate passes through zero as it strikes the floor,
    /// with a shock of 3 to 15 g, a tenth of a second before it is still.
    pub accel_scale_m_s2: f64,
}

impl Default for AdaptiveThreshold {
    fn default() -> Self {
        Self {
            floor_ratio: 2.0,
            floor_window_s: 1.5,
            min_rad_s: 0.9,
            max_rad_s: 4.0,
            gentle_ratio: 0.15,
            peak_window_s: 3.0,
            floor_rad_s: 0.1,
            peak_cap_ratio: 0.35,
            smoothing_s: 0.015,
            accel_scale_m_s2: 10.0,
        }
    }
}

/// The least (or largest) value of a signal over a sliding window of time, by a monotonic
/// queue in a ring of fixed capacity.
#[derive(Debug, Clone)]
pub(crate) struct WindowExtreme {
    window_s: f64,
    /// +1 keeps the least, -1 the largest.
    sign: f64,
    /// (t_s, sign * value), increasing from `head`.
    buf: Vec<(f64, f64)>,
    head: usize,
    len: usize,
}

impl WindowExtreme {
    fn new(window_s: f64, max_rate_hz: f64, sign: f64) -> Self {
        let cap = (window_s * max_rate_hz).ceil().clamp(2.0, 200_000.0) as usize + 1;
        Self {
            window_s,
            sign,
            buf: vec![(0.0, 0.0); cap],
            head: 0,
            len: 0,
        }
    }

    /// Keeps the least value.
    pub(crate) fn least(window_s: f64, max_rate_hz: f64) -> Self {
        Self::new(window_s, max_rate_hz, 1.0)
    }

    /// Keeps the largest value.
    pub(crate) fn largest(window_s: f64, max_rate_hz: f64) -> Self {
        Self::new(window_s, max_rate_hz, -1.0)
    }

    /// The extreme of the window that ends before `t_s` (none when it is empty), then
    /// adds `value` at `t_s`.
    pub(crate) fn push(&mut self, t_s: f64, value: f64) -> Option<f64> {
        let cap = self.buf.len();
        while self.len > 0 && self.buf[self.head].0 < t_s - self.window_s {
            self.head = (self.head + 1) % cap;
            self.len -= 1;
        }
        let extreme = (self.len > 0).then(|| self.buf[self.head].1 * self.sign);
        let v = value * self.sign;
        while self.len > 0 && self.buf[(self.head + self.len - 1) % cap].1 >= v {
            self.len -= 1;
        }
        if self.len == cap {
            // samples closer in time than the capacity allows: the oldest goes early
            self.head = (self.head + 1) % cap;
            self.len -= 1;
        }
        self.buf[(self.head + self.len) % cap] = (t_s, v);
        self.len += 1;
        extreme
    }

    pub(crate) fn clear(&mut self) {
        self.len = 0;
    }
}

/// The threshold as it follows the gait.
#[derive(Debug, Clone)]
pub(crate) struct GaitThreshold {
    config: AdaptiveThreshold,
    smoothed: Option<(f64, f64)>,
    floor: WindowExtreme,
    peak: WindowExtreme,
    initial: f64,
    threshold: f64,
    /// Whether a gentle gait may lower the bound: not while the foot stands before its
    /// first stride, when a weight shift is as gentle as a crawl's swing.
    gentle_allowed: bool,
}

impl GaitThreshold {
    /// A threshold that starts at `initial_rad_s`, for samples up to `max_rate_hz`.
    pub(crate) fn new(config: AdaptiveThreshold, initial_rad_s: f64, max_rate_hz: f64) -> Self {
        Self {
            config,
            smoothed: None,
            floor: WindowExtreme::least(config.floor_window_s, max_rate_hz),
            peak: WindowExtreme::largest(config.peak_window_s, max_rate_hz),
            initial: initial_rad_s,
            threshold: initial_rad_s,
            gentle_allowed: false,
        }
    }

    /// Lets a gentle gait lower the bound (once the track has started), or not.
    pub(crate) fn allow_gentle(&mut self, allowed: bool) {
        self.gentle_allowed = allowed;
    }

    /// The threshold in use (rad/s).
    pub(crate) fn threshold(&self) -> f64 {
        self.threshold
    }

    /// Takes the rate (rad/s) at `t_s` (s); returns it low-passed, the value to compare
    /// with [`Self::threshold`], which it updates from the windows before this sample.
    pub(crate) fn step(&mut self, t_s: f64, rate: f64) -> f64 {
        let c = self.config;
        let smoothed = match self.smoothed {
            Some((t0, s)) if c.smoothing_s > 0.0 => {
                let k = (-(t_s - t0).max(0.0) / c.smoothing_s).exp();
                k * s + (1.0 - k) * rate
            }
            _ => rate,
        };
        self.smoothed = Some((t_s, smoothed));
        let largest = self.peak.push(t_s, smoothed);
        if let Some(least) = self.floor.push(t_s, smoothed) {
            let gentle = largest
                .filter(|_| self.gentle_allowed)
                .map_or(c.min_rad_s, |p| (c.gentle_ratio * p).max(c.floor_rad_s));
            let lo = c.min_rad_s.min(gentle);
            let cap = largest.map_or(c.max_rad_s, |p| c.max_rad_s.min(c.peak_cap_ratio * p));
            self.threshold = (c.floor_ratio * least).min(cap).max(lo);
        }
        smoothed
    }

    /// Forgets the gait (after a gap): the threshold starts again from its initial value.
    pub(crate) fn clear(&mut self) {
        self.smoothed = None;
        self.floor.clear();
        self.peak.clear();
        self.threshold = self.initial;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sliding_window_keeps_its_least_and_largest() {
        let mut lo = WindowExtreme::least(1.0, 10.0);
        let mut hi = WindowExtreme::largest(1.0, 10.0);
        let values = [5.0, 3.0, 4.0, 8.0, 1.0, 6.0, 7.0, 2.0];
        let mut got = vec![];
        for (k, v) in values.iter().enumerate() {
            // one sample every 0.4 s: the window before each holds the last two
            let t = 0.4 * k as f64;
            got.push((lo.push(t, *v), hi.push(t, *v)));
        }
        assert_eq!(got[0], (None, None));
        assert_eq!(got[1], (Some(5.0), Some(5.0)));
        assert_eq!(got[3], (Some(3.0), Some(4.0)));
        assert_eq!(got[5], (Some(1.0), Some(8.0)));
        assert_eq!(got[7], (Some(6.0), Some(7.0)));
    }

    /// Feeds 10 s of a gait of `period` s whose rate is `still` for `stance` s and rises to
    /// `peak` rad/s in the swing, at 200 Hz; returns the last threshold.
    fn settle(c: AdaptiveThreshold, period: f64, stance: f64, still: f64, peak: f64) -> f64 {
        let mut g = GaitThreshold::new(c, 0.9, 1000.0);
        g.allow_gentle(true);
        for k in 0..2000 {
            let t = k as f64 / 200.0;
            let phase = t % period;
            let rate = if phase < stance {
                still
            } else {
                let s = ((phase - stance) / (period - stance) * std::f64::consts::PI).sin();
                still + (peak - still) * s
            };
            g.step(t, rate);
        }
        g.threshold()
    }

    #[test]
    fn the_threshold_follows_a_walk_a_run_and_a_crawl() {
        let c = AdaptiveThreshold {
            smoothing_s: 0.0,
            ..AdaptiveThreshold::default()
        };
        // a walk: its stance at 0.2 rad/s gives 0.4, under the lowest vigorous threshold
        assert!((settle(c, 1.1, 0.4, 0.2, 7.0) - 0.9).abs() < 1e-9);
        // a run: a stance that never stills below 1.5 rad/s, so 3 rad/s
        assert!((settle(c, 0.7, 0.08, 1.5, 11.0) - 3.0).abs() < 1e-9);
        // a run so violent it would pass the highest threshold
        assert!((settle(c, 0.7, 0.08, 2.5, 11.0) - 3.85).abs() < 1e-9);
        assert!((settle(c, 0.7, 0.08, 2.5, 13.0) - 4.0).abs() < 1e-9);
        // a foot turning steadily at 2 rad/s: the cap keeps it a swing
        assert!(settle(c, 1.0, 1.0, 2.0, 2.0) < 1.0);
        // a crawl: a swing of at most 0.8 rad/s lowers the bound to 0.12
        assert!((settle(c, 3.0, 1.0, 0.01, 0.8) - 0.12).abs() < 1e-9);
        // standing still: the bound falls to its floor
        assert!((settle(c, 3.0, 3.0, 0.01, 0.0) - 0.1).abs() < 1e-9);
        // ... but not before the track has started
        let mut g = GaitThreshold::new(c, 0.9, 1000.0);
        for k in 0..1000 {
            g.step(k as f64 / 200.0, 0.3);
        }
        assert!((g.threshold() - 0.9).abs() < 1e-9);
    }

    #[test]
    fn the_low_pass_fills_an_instants_dip() {
        let c = AdaptiveThreshold::default();
        let mut g = GaitThreshold::new(c, 0.9, 1000.0);
        let mut least = f64::INFINITY;
        for k in 0..200 {
            let t = k as f64 / 200.0;
            // 6 rad/s with a 10 ms dip to zero at 0.5 s
            let rate = if (0.5..0.51).contains(&t) { 0.0 } else { 6.0 };
            least = least.min(g.step(t, rate));
        }
        assert!(least > 2.0, "{least}");
    }
}
