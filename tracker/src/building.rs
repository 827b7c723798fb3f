//! Building heading: responders walk corridors, and corridors run along a building's few
//! principal directions. When the last few strides are straight and close to one of those
//! directions, the difference is taken as a measurement of the heading's error (heuristic
//! drift elimination, Borenstein, Ojeda and Kwanmuang, "Heuristic reduction of gyro drift
//! in IMU-based personnel tracking systems", SPIE 2009; Abdulrahim, Hide, Moore and Hill,
//! "Aiding low cost inertial navigation with building heading for pedestrian navigation",
//! Journal of Navigation 2011).
//!
//! The principal directions are learned from the walk itself: the straight stretches'
//! headings, folded modulo a quarter turn (a building's corridors meet at right angles),
//! vote for one direction weighted by their length. A walk with no straight stretch along
//! one direction (a spiral, zig-zags, circles in a room) gives no measurement: a straight
//! stride far from every principal direction is left alone.

use nalgebra::Rotation3;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_4, PI};

/// Settings of the building-heading measurement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BuildingConfig {
    /// Use building heading at all.
    pub enabled: bool,
    /// Strides that must be straight in a row (the current one included).
    pub straight_strides: usize,
    /// ... each within this of their mean heading (rad).
    pub straight_tolerance_rad: f64,
    /// Strides shorter than this (m) say nothing of a heading, and break a straight run.
    pub min_stride_m: f64,
    /// Straight walking (m) along the principal direction before it is trusted.
    pub learn_m: f64,
    /// A straight stride further than this from every principal direction (rad) is not
    /// along a corridor: no measurement.
    pub gate_rad: f64,
    /// The measurement's noise (rad): how far a straight stride along a corridor strays
    /// from the corridor's direction.
    pub sigma_rad: f64,
    /// A long gentle curve has straight-looking strides, but the foot turns a little the
    /// same way at every one: no measurement when it has over this many strides ...
    pub turn_strides: usize,
    /// ... and by more than this in all (rad). 0 strides: no such test.
    pub turn_tolerance_rad: f64,
}

impl Default for BuildingConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            straight_strides: 3,
            straight_tolerance_rad: 6f64.to_radians(),
            min_stride_m: 0.4,
            learn_m: 5.0,
            gate_rad: 10f64.to_radians(),
            sigma_rad: 0.15,
            turn_strides: 4,
            turn_tolerance_rad: 4f64.to_radians(),
        }
    }
}

/// Strides remembered for the straightness test (the most `straight_strides` can ask).
const RECENT: usize = 8;

/// An angle wrapped into `[-half, half)` of a period `2 half`.
fn wrap(a: f64, half: f64) -> f64 {
    (a + half).rem_euclid(2.0 * half) - half
}

/// How far the foot turned about the vertical from attitude `a` to `b` (rad, clockwise
/// seen from above): the yaw of `b aᵀ`, whatever way the sensor is mounted on the shoe.
fn turned(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    let d = b * a.inverse();
    let m = d.matrix();
    (m[(1, 0)] - m[(0, 1)]).atan2(m[(0, 0)] + m[(1, 1)])
}

/// The building's principal direction as the walk shows it, and the recent strides.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BuildingHeading {
    config: BuildingConfig,
    /// Recent stride headings (rad, clockwise from north), newest last; NaN for a stride
    /// too short to have one.
    recent: [f64; RECENT],
    /// The foot's attitude (body to NED) at the stances that ended them.
    attitudes: [Rotation3<f64>; RECENT],
    len: usize,
    /// Length-weighted sum of `exp(4 i heading)` over straight strides.
    votes: (f64, f64),
    weight_m: f64,
}

impl BuildingHeading {
    pub(crate) fn new(config: BuildingConfig) -> Self {
        Self {
            config,
            recent: [f64::NAN; RECENT],
            attitudes: [Rotation3::identity(); RECENT],
            len: 0,
            votes: (0.0, 0.0),
            weight_m: 0.0,
        }
    }

    /// The principal direction modulo a quarter turn (rad, in `[-pi/4, pi/4)`), once
    /// enough straight walking has voted for it.
    pub(crate) fn principal(&self) -> Option<f64> {
        (self.weight_m >= self.config.learn_m).then(|| self.votes.1.atan2(self.votes.0) / 4.0)
    }

    /// Whether the foot has turned steadily over the last `m` strides: every stride's
    /// turn the same way and gentle (within the straightness tolerance: a sharper curve
    /// fails the straightness test itself), and more than the turn tolerance in all. A
    /// corridor's strides weave either way of straight, and a corner is one or two sharp
    /// turns; a long curve turns a little the same way at every stride.
    fn turning(&self, m: usize) -> bool {
        let c = &self.config;
        let a = &self.attitudes[RECENT - 1 - m..];
        let (mut left, mut right, mut sharp) = (0.0, 0.0, false);
        for w in a.windows(2) {
            let t = turned(&w[0], &w[1]);
            sharp |= t.is_nan() || t.abs() > c.straight_tolerance_rad;
            if t < 0.0 {
                left -= t;
            } else {
                right += t;
            }
        }
        !sharp && (left == 0.0 || right == 0.0) && left + right > c.turn_tolerance_rad
    }

    /// A stride of `north`, `east` (m) ended at a stance where the foot stands at
    /// `attitude` (body to NED). Returns the heading error it measures (rad, the
    /// correction to add to the heading) when it is straight and along a corridor.
    pub(crate) fn observe(
        &mut self,
        north: f64,
        east: f64,
        attitude: &Rotation3<f64>,
    ) -> Option<f64> {
        let c = self.config;
        if !c.enabled {
            return None;
        }
        let length = north.hypot(east);
        let heading = if length >= c.min_stride_m {
            east.atan2(north)
        } else {
            f64::NAN
        };
        self.recent.rotate_left(1);
        self.recent[RECENT - 1] = heading;
        self.attitudes.rotate_left(1);
        self.attitudes[RECENT - 1] = *attitude;
        self.len = (self.len + 1).min(RECENT);
        let n = c.straight_strides.clamp(1, RECENT);
        if self.len < n {
            return None;
        }
        // (a steady turn takes `m` strides to show: the walk's first strides are not
        // held back)
        let m = c.turn_strides.min(RECENT - 1);
        if m > 0 && self.len > m && self.turning(m) {
            return None;
        }
        let run = &self.recent[RECENT - n..];
        if run.iter().any(|h| h.is_nan()) {
            return None;
        }
        let (s, co) = run
            .iter()
            .fold((0.0, 0.0), |(s, co), h| (s + h.sin(), co + h.cos()));
        let mean = s.atan2(co);
        if run
            .iter()
            .any(|h| wrap(h - mean, PI).abs() > c.straight_tolerance_rad)
        {
            return None;
        }
        let innovation = self
            .principal()
            .map(|p| wrap(p - heading, FRAC_PI_4))
            .filter(|nu| nu.abs() <= c.gate_rad);
        // a straight stride votes for its direction, unless it is clearly off the one the
        // walk has settled on (a diagonal passage)
        if self.principal().is_none() || innovation.is_some() {
            self.votes.0 += length * (4.0 * heading).cos();
            self.votes.1 += length * (4.0 * heading).sin();
            self.weight_m += length;
        }
        innovation
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    /// A quarter turn (rad), the period of a building's principal directions.
    const QUARTER: f64 = FRAC_PI_2;

    fn on() -> BuildingConfig {
        BuildingConfig::default()
    }

    /// One stride of `l` m along `h_deg`, the foot pointing the same way.
    fn step(b: &mut BuildingHeading, h_deg: f64, l: f64) -> Option<f64> {
        let h = h_deg.to_radians();
        // the sensor on the shoe's side, its x axis up: a yaw of the foot is no yaw of
        // the sensor's x axis
        let mount = Rotation3::from_euler_angles(0.0, -FRAC_PI_2, 0.0);
        let foot = Rotation3::from_euler_angles(0.03, -0.02, h);
        b.observe(l * h.cos(), l * h.sin(), &(foot * mount))
    }

    #[test]
    fn a_corridor_walk_learns_its_direction_then_measures_the_drift() {
        let mut b = BuildingHeading::new(on());
        // 6 straight strides at 30 degrees: the last four vote 5.2 m, and the corridor is
        // known
        for _ in 0..6 {
            assert_eq!(step(&mut b, 30.0, 1.3), None);
        }
        let p = b.principal().expect("learned");
        assert!((p - 30f64.to_radians()).abs() < 1e-9, "{p}");
        // the heading drifts 3 degrees: each stride measures it
        let nu = step(&mut b, 33.0, 1.3).expect("a measurement");
        assert!((nu + 3f64.to_radians()).abs() < 1e-9, "{nu}");
        // a right-angle turn into the next corridor: after three straight strides there,
        // the same direction, a quarter turn on
        let before = b.principal().expect("learned");
        for _ in 0..2 {
            assert_eq!(step(&mut b, 30.0 + 90.0 + 2.0, 1.3), None);
        }
        let last = step(&mut b, 30.0 + 90.0 + 2.0, 1.3);
        // the 33-degree stride voted too: the direction moved a little towards it
        assert!(before > p && before < 31f64.to_radians());
        let expected = before + QUARTER - 122f64.to_radians();
        assert!(
            (last.expect("measured") - expected).abs() < 1e-2,
            "{last:?}"
        );
    }

    #[test]
    fn curves_diagonals_and_short_shuffles_give_no_measurement() {
        let mut b = BuildingHeading::new(on());
        for _ in 0..11 {
            step(&mut b, 0.0, 1.2);
        }
        assert!(step(&mut b, 0.0, 1.2).is_some());
        // a circle: 20 degrees a stride
        for k in 1..=10 {
            assert_eq!(step(&mut b, 20.0 * k as f64, 1.0), None);
        }
        // a straight diagonal passage at 45 degrees
        for _ in 0..10 {
            assert_eq!(step(&mut b, 45.0, 1.2), None);
        }
        // short steps on the spot
        for _ in 0..5 {
            assert_eq!(step(&mut b, 1.0, 0.1), None);
        }
        // the diagonals did not move the learned direction
        assert!(b.principal().expect("learned").abs() < 1e-9);
    }

    #[test]
    fn a_long_gentle_curve_gives_no_measurement() {
        let mut b = BuildingHeading::new(on());
        for _ in 0..6 {
            step(&mut b, 0.0, 1.3);
        }
        // round a 37 m radius: 2 degrees a stride, each three strides straight to within
        // 2 degrees; the first is measured (the foot has hardly turned yet), then nothing,
        // for the foot turns the same way at every stride, over 4 degrees in four
        let per_stride = (1.3f64 / 36.8).to_degrees();
        assert!(step(&mut b, per_stride, 1.3).is_some());
        for k in 2..=40 {
            let h = per_stride * k as f64;
            assert_eq!(step(&mut b, h, 1.3), None, "stride {k} at {h:.1} deg");
        }
    }

    #[test]
    fn switched_off_it_measures_nothing() {
        let mut b = BuildingHeading::new(BuildingConfig {
            enabled: false,
            ..BuildingConfig::default()
        });
        for _ in 0..10 {
            assert_eq!(b.observe(1.0, 0.05, &Rotation3::identity()), None);
        }
    }

    #[test]
    fn a_weaving_corridor_walk_and_a_corner_are_still_measured() {
        let mut b = BuildingHeading::new(on());
        let weave = |k: i32| 3.0 * f64::from(k % 2 * 2 - 1);
        let measured = (0..20)
            .filter(|&k| step(&mut b, weave(k), 1.3).is_some())
            .count();
        assert!(measured >= 14, "{measured} of 20");
        // a corner, then the foot keeps turning a little the same way: the corner's turn
        // is no gentle curve
        for h in [45.0, 88.0, 89.0, 90.0] {
            step(&mut b, h, 1.3);
        }
        assert!(step(&mut b, 91.0, 1.3).is_some());
    }

    #[test]
    fn the_turn_is_about_the_vertical_however_the_sensor_sits() {
        let a = Rotation3::from_euler_angles(0.2, -0.1, 0.3);
        for (mount, turn) in [(0.0, 0.1), (1.2, -0.2), (-FRAC_PI_2, 3.0)] {
            let m = Rotation3::from_euler_angles(mount, 0.5, -0.7);
            let b = Rotation3::from_euler_angles(0.0, 0.0, turn) * a;
            let t = turned(&(a * m), &(b * m));
            assert!((t - turn).abs() < 1e-12, "{t} against {turn}");
        }
    }

    #[test]
    fn wrapping_keeps_the_nearest_direction() {
        assert!((wrap(100f64.to_radians(), FRAC_PI_4) - 10f64.to_radians()).abs() < 1e-12);
        assert!((wrap(-50f64.to_radians(), FRAC_PI_4) - 40f64.to_radians()).abs() < 1e-12);
        assert!((wrap(QUARTER, FRAC_PI_4)).abs() < 1e-12);
    }
}
