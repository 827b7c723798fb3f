//! Gyro saturation: a foot that runs turns faster than many gyros measure. The hallway
//! recordings' MicroStrain reads at most about 8.8 rad/s (500 deg/s) on an axis, and a
//! running foot pitches past that for up to 0.2 s a swing: the samples sit on the rail
//! and the rotation beyond it is lost.
//!
//! The rails are learned from the data. A reading that stays flat (within a per cent) for
//! four hundredths of a second or more at several rad/s is on a rail: a turning foot's rate is
//! never flat at its peak, it rounds over, and it peaks at a different rate each stride.
//! Once three such plateaus have been seen at one level, every reading at that level marks its axis saturated, and the filter knows the
//! rotation about that axis only to within the rate it could not read.

use nalgebra::Vector3;

/// No foot-mounted gyro clips lower than this (rad/s) ...
const MIN_RAIL_RAD_S: f64 = 4.0;
/// ... a plateau's readings spread by at most this fraction ...
const FLAT_FRACTION: f64 = 0.005;
/// ... for at least this long (s) ...
const MIN_PLATEAU_S: f64 = 0.04;
/// ... and plateaus within this fraction of each other are one rail ...
const SAME_RAIL_FRACTION: f64 = 0.0075;
/// ... known once it has been reached this many times.
const MIN_PLATEAUS: u32 = 3;

/// One axis's rail, as far as its readings show.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Axis {
    /// The rail (rad/s, in size), once known.
    rail: Option<f64>,
    /// A plateau level seen, and how many times.
    candidate: Option<(f64, u32)>,
    /// The plateau in progress: its least and largest readings, when it began, and its
    /// sum and count of readings.
    run: Option<Plateau>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Plateau {
    least: f64,
    largest: f64,
    start_s: f64,
    sum: f64,
    n: u32,
}

impl Axis {
    fn observe(&mut self, t_s: f64, a: f64) -> bool {
        let flat = self.run.is_some_and(|p| {
            let (lo, hi) = (p.least.min(a), p.largest.max(a));
            hi - lo <= FLAT_FRACTION * lo
        });
        match self.run.as_mut() {
            Some(p) if flat => {
                p.least = p.least.min(a);
                p.largest = p.largest.max(a);
                p.sum += a;
                p.n += 1;
            }
            _ => {
                self.end_run(t_s);
                self.run = (a >= MIN_RAIL_RAD_S).then_some(Plateau {
                    least: a,
                    largest: a,
                    start_s: t_s,
                    sum: a,
                    n: 1,
                });
            }
        }
        self.rail
            .is_some_and(|r| a >= r * (1.0 - 2.0 * SAME_RAIL_FRACTION))
    }

    /// The plateau in progress ended before `t_s`: a rail's if it lasted.
    fn end_run(&mut self, t_s: f64) {
        let Some(p) = self.run.take() else {
            return;
        };
        if t_s - p.start_s < MIN_PLATEAU_S || p.n < 2 {
            return;
        }
        let level = p.sum / f64::from(p.n);
        let same = |c: f64| (level - c).abs() <= SAME_RAIL_FRACTION * c;
        self.candidate = match self.candidate {
            Some((c, k)) if same(c) => Some((c, k + 1)),
            _ => Some((level, 1)),
        };
        if let Some((c, k)) = self.candidate
            && k >= MIN_PLATEAUS
        {
            self.rail = Some(self.rail.map_or(c, |r| r.min(c)));
        }
    }
}

/// What the gyro's rails are, as far as the samples so far show.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Rails {
    axes: [Axis; 3],
}

impl Rails {
    /// Takes one raw reading (rad/s, sensor frame) at `t_s` (s); returns which axes it
    /// saturates (bit `k` for axis `k`).
    pub(crate) fn observe(&mut self, t_s: f64, w: &Vector3<f64>) -> u8 {
        let mut mask = 0;
        for k in 0..3 {
            if self.axes[k].observe(t_s, w[k].abs()) {
                mask |= 1 << k;
            }
        }
        mask
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// Runs `rate(t)` (y axis) at `hz` for `secs`; the samples flagged, and how many.
    fn flagged(hz: f64, secs: f64, rate: impl Fn(f64) -> f64) -> (Vec<f64>, usize) {
        let mut r = Rails::default();
        let mut at = vec![];
        for k in 0..(secs * hz) as usize {
            let t = k as f64 / hz;
            let m = r.observe(t, &Vector3::new(0.5, rate(t), -1.0));
            assert_eq!(m & 0b101, 0, "only y is on a rail");
            if m != 0 {
                at.push(t);
            }
        }
        let n = at.len();
        (at, n)
    }

    #[test]
    fn a_rail_is_found_once_two_plateaus_reach_it() {
        // a run: each second the y rate swings to -12 and +12 rad/s, read clipped at
        // 8.8 (and 8.75 the other way, as a real device's calibration leaves it)
        let clipped = |t: f64| {
            let w = 12.0 * (2.0 * PI * t).sin();
            w.clamp(-8.75, 8.8)
        };
        let (at, n) = flagged(200.0, 5.0, clipped);
        // 12 sin(x) > 8.8 for 0.26 s of each second, on either side: the first three
        // plateaus teach the rail, and every reading on it from then on is flagged
        assert!(n > 250, "{n}");
        assert!(at[0] > 1.0 && at[0] < 2.0, "{at:?}");
    }

    #[test]
    fn a_swing_that_rounds_over_its_peak_is_never_a_rail() {
        // the same device walking: rounded tops near 8.5 rad/s that differ a little from
        // stride to stride, at 200 and 400 Hz
        for hz in [200.0, 400.0] {
            let walk = |t: f64| {
                let stride = (t / 1.1).floor();
                let peak = 8.5 * (1.0 + 0.03 * (stride * 2.4).sin());
                peak * (2.0 * PI * t / 1.1).sin().powi(3)
            };
            assert_eq!(flagged(hz, 30.0, walk).1, 0, "at {hz} Hz");
        }
        // a slow gyro never has rails
        assert_eq!(flagged(200.0, 5.0, |_| 2.0).1, 0);
    }
}
