//! The standing start (Section III-E's "still period"): gravity's magnitude and direction,
//! the gyro bias and the gyro's noise, measured over quarter-second blocks of the first
//! stance in constant memory, however long the responder stands.

use crate::config::TrackerConfig;
use crate::orientation::{dip_angle, quasi_static_attitude};
use crate::sample::Sample;
use nalgebra::{Rotation3, Unit, Vector3};

/// What the standing start measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StandingStart {
    /// When the standing start began (s): the time of the track's first position.
    pub t_s: f64,
    /// When it ended: the foot's first movement (s).
    pub end_s: f64,
    /// Magnitude of gravity as this device reads it (m/s^2).
    pub gravity_m_s2: f64,
    /// Direction of gravity (down) in the body frame.
    pub down_body: Unit<Vector3<f64>>,
    /// Gyro bias measured while standing (rad/s), after any calibration file's; zero when
    /// the standing start was not still enough to measure it.
    pub gyro_bias_rad_s: Vector3<f64>,
    /// Spread of the angular rate over the standing start's stillest second (rad/s).
    pub gyro_noise_rad_s: f64,
    /// Field strength and dip angle (rad) at the start, when a magnetometer is used.
    pub field: Option<(f64, f64)>,
}

/// What both engines start from: the standing start, the attitude it gives by eqs.
/// (14)-(15) and (18)-(22), whether the gyro bias was measured, and the still margin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Measured {
    pub(crate) start: StandingStart,
    pub(crate) attitude: Rotation3<f64>,
    pub(crate) bias_measured: bool,
    /// Rates within this (rad/s) of a stance's least count as still.
    pub(crate) still_margin: f64,
}

/// Body-frame statistics of one block of the standing start.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Block {
    t0: f64,
    t1: f64,
    f: Vector3<f64>,
    w: Vector3<f64>,
    /// Sum of the squared rate norms ((rad/s)^2).
    w2: f64,
    m: Vector3<f64>,
    n: usize,
    n_mag: usize,
}

impl Block {
    pub(crate) fn new(t0: f64) -> Self {
        Self {
            t0,
            t1: t0,
            f: Vector3::zeros(),
            w: Vector3::zeros(),
            w2: 0.0,
            m: Vector3::zeros(),
            n: 0,
            n_mag: 0,
        }
    }

    pub(crate) fn add(&mut self, s: &Sample) {
        self.t1 = s.t_s();
        self.f += s.accel();
        self.w += s.gyro();
        self.w2 += s.gyro().norm_squared();
        self.n += 1;
        if let Some(m) = s.mag() {
            self.m += m;
            self.n_mag += 1;
        }
    }

    fn merged(&self, o: &Self) -> Self {
        Self {
            t0: self.t0.min(o.t0),
            t1: self.t1.max(o.t1),
            f: self.f + o.f,
            w: self.w + o.w,
            w2: self.w2 + o.w2,
            m: self.m + o.m,
            n: self.n + o.n,
            n_mag: self.n_mag + o.n_mag,
        }
    }
}

/// A standing start's specific force must lie in this range (m/s^2) to be taken for
/// gravity (9.78 to 9.83 on Earth, and some per cent of accelerometer error): outside it the
/// samples are in other units (g reads 1.0) or the accelerometer is broken.
pub const GRAVITY_RANGE_M_S2: std::ops::RangeInclusive<f64> = 8.0..=12.0;

/// Length of one block of the standing start (s), and how many make the window over which
/// gravity and the gyro bias are measured.
const STANDING_BLOCK_S: f64 = 0.25;
const STANDING_WINDOW_BLOCKS: usize = 4;
/// The window's block means must agree within this (rad/s) for its mean to be taken as the
/// gyro bias: a foot that drifts by 0.23 deg/s is moving, not still.
const STILL_SPREAD_RAD_S: f64 = 0.004;
/// The gyro bias is taken from a still second that ended at least this long (s) before the
/// foot moved off.
const SETTLED_S: f64 = 0.5;
/// Still seconds remembered: enough, a block apart, to reach `SETTLED_S` back.
const RECENT_STILL: usize = 4;

/// A rate this many times the standing start's gyro noise above a stance's least is still
/// noise, not motion (both engines).
pub(crate) const STILL_NOISE_FACTOR: f64 = 3.0;
/// How fast a stance's least rate forgets ((rad/s) per second), so that a foot that
/// shifts its weight for seconds still finds a still moment near the end (both engines).
pub(crate) const STILL_FORGET_RAD_S2: f64 = 0.05;

/// A standing start comes down to this rate (rad/s) at its stillest.
const STANDING_LEAST_RAD_S: f64 = 0.3;
/// A recording whose foot turned faster than this (rad/s) before its first stance began
/// in motion ...
const MOVING_START_RATE_RAD_S: f64 = 2.0;
/// ... unless it stops for this long (s), a standing start after all ...
const MOVING_START_STANDING_S: f64 = 1.0;
/// ... and starts from a stance at least this long (s) ...
const MOVING_START_MIN_S: f64 = 0.05;
/// ... in which the foot came down to this rate (rad/s) ...
const MOVING_START_LEAST_RAD_S: f64 = 1.0;
/// ... and whose stillest samples (within a fifth of a rad/s of its least rate) last at
/// least this (s): a foot that rolled through all of it was never still enough to measure
/// gravity ...
pub(crate) const MOVING_START_STILL_CORE_S: f64 = 0.05;
/// ... and whose still margin is at most this (rad/s): a walking stance's spread of rates
/// is the foot rolling, not the gyro's noise.
pub(crate) const MOVING_START_STILL_MARGIN_RAD_S: f64 = 0.05;

/// Whether a stance of `lasted` (s) in which the rate fell to `least` (rad/s), after the foot
/// turned at up to `peak` (rad/s), starts the track: `Some(false)` for a standing start,
/// one of `min_standing_s` or more before the foot moved (or a long stop in a walk),
/// `Some(true)` for a start in motion: the recording began mid-walk, and this is a real
/// stance of it. `None`: no start here.
pub(crate) fn start_kind(lasted: f64, least: f64, peak: f64, min_standing_s: f64) -> Option<bool> {
    let walking = peak >= MOVING_START_RATE_RAD_S;
    let standing_s = if walking {
        min_standing_s.max(MOVING_START_STANDING_S)
    } else {
        min_standing_s
    };
    if lasted >= standing_s && least <= STANDING_LEAST_RAD_S {
        Some(false)
    } else if walking && lasted >= MOVING_START_MIN_S && least <= MOVING_START_LEAST_RAD_S {
        Some(true)
    } else {
        None
    }
}

/// The standing start: its stillest second (the one whose quarter-second mean rates agree
/// best) is where gravity and the gyro bias are measured, so a foot that shifts its weight
/// before walking off does not bias them; a bias is only taken from a second that is
/// really still. Constant memory, whatever the stance's length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StandingWindow {
    pub(crate) t0: f64,
    blocks: [Block; STANDING_WINDOW_BLOCKS],
    filled: usize,
    current: Block,
    best: Option<(Block, f64)>,
    recent_still: [Option<Block>; RECENT_STILL],
    /// The stance's stillest samples: the least rate so far (rad/s), and the sum and count
    /// of the specific forces read within `STILLEST_BAND_RAD_S` of it, for a stance too
    /// short to have a stillest second (a start in motion).
    least_rate: f64,
    stillest_f: Vector3<f64>,
    stillest_n: usize,
    /// How long the stillest samples lasted (s), summed over their intervals.
    stillest_s: f64,
    last_t: Option<f64>,
}

/// Samples within this (rad/s) of a short stance's least rate are its stillest.
const STILLEST_BAND_RAD_S: f64 = 0.2;

impl StandingWindow {
    pub(crate) fn new(t0: f64) -> Self {
        Self {
            t0,
            blocks: [Block::new(t0); STANDING_WINDOW_BLOCKS],
            filled: 0,
            current: Block::new(t0),
            best: None,
            recent_still: [None; RECENT_STILL],
            least_rate: f64::INFINITY,
            stillest_f: Vector3::zeros(),
            stillest_n: 0,
            stillest_s: 0.0,
            last_t: None,
        }
    }

    pub(crate) fn add(&mut self, s: &Sample) {
        let rate = s.gyro().norm();
        let dt = self.last_t.map_or(0.0, |t0| (s.t_s() - t0).max(0.0));
        self.last_t = Some(s.t_s());
        if rate < self.least_rate - STILLEST_BAND_RAD_S {
            self.stillest_f = Vector3::zeros();
            self.stillest_n = 0;
            self.stillest_s = 0.0;
        }
        self.least_rate = self.least_rate.min(rate);
        if rate <= self.least_rate + STILLEST_BAND_RAD_S {
            self.stillest_f += s.accel();
            self.stillest_n += 1;
            self.stillest_s += dt;
        }
        if self.current.n > 0 && s.t_s() - self.current.t0 >= STANDING_BLOCK_S {
            self.blocks.rotate_left(1);
            self.blocks[STANDING_WINDOW_BLOCKS - 1] = self.current;
            self.filled = (self.filled + 1).min(STANDING_WINDOW_BLOCKS);
            self.current = Block::new(s.t_s());
            if self.filled == STANDING_WINDOW_BLOCKS {
                self.consider(self.window());
            }
        }
        self.current.add(s);
    }

    fn window(&self) -> Block {
        let start = STANDING_WINDOW_BLOCKS - self.filled;
        self.blocks[start..]
            .iter()
            .fold(Block::new(self.t0), |acc, b| {
                if acc.n == 0 { *b } else { acc.merged(b) }
            })
    }

    fn consider(&mut self, candidate: Block) {
        // a still foot's blocks agree on the mean rate; a shifting foot's do not
        let mean = candidate.w / candidate.n.max(1) as f64;
        let spread = self
            .blocks
            .iter()
            .map(|b| (b.w / b.n.max(1) as f64 - mean).norm())
            .fold(0.0, f64::max);
        if candidate.n > 0 && spread <= STILL_SPREAD_RAD_S {
            // the newest still seconds, a block apart, newest last
            self.recent_still.rotate_left(1);
            self.recent_still[RECENT_STILL - 1] = Some(candidate);
        }
        if self.best.is_none_or(|(_, s)| spread < s) && candidate.n > 0 {
            self.best = Some((candidate, spread));
        }
    }

    /// The rate noise (rad/s): the spread of the angular rate about its mean over the
    /// stillest window.
    pub(crate) fn gyro_noise(&self) -> f64 {
        let b = self.quietest();
        let n = b.n.max(1) as f64;
        (b.w2 / n - (b.w / n).norm_squared()).max(0.0).sqrt()
    }

    /// The gyro bias (rad/s) from the newest still second that ended at least half a
    /// second before the foot moved off at `end_s` (a bias drifts, so the newest is the
    /// truest, but the last instants before walking off are rarely still).
    pub(crate) fn gyro_bias(&self, end_s: f64) -> Option<Vector3<f64>> {
        let newest = self.recent_still.iter().rev().flatten();
        let settled = newest.clone().find(|b| b.t1 <= end_s - SETTLED_S);
        settled.or(newest.last()).map(|b| b.w / b.n as f64)
    }

    /// The quietest window, or the whole stance when it is shorter than a window.
    fn quietest(&self) -> Block {
        match self.best {
            Some((b, _)) => b,
            None => {
                let w = self.window();
                if w.n == 0 {
                    self.current
                } else {
                    w.merged(&self.current)
                }
            }
        }
    }

    /// Mean specific force over the stillest second (m/s^2, body frame).
    pub(crate) fn specific_force(&self) -> Vector3<f64> {
        let b = self.quietest();
        b.f / b.n.max(1) as f64
    }

    /// How long the stance's stillest samples lasted (s): a walking stance has a still core
    /// of a tenth of a second or so, a foot that only slows in passing none.
    pub(crate) fn stillest_s(&self) -> f64 {
        self.stillest_s
    }

    /// Mean specific force over the stance's stillest samples (m/s^2, body frame): a
    /// walking or running stance lands with a shock and rolls off, and only its stillest
    /// moments read gravity alone.
    fn stillest_specific_force(&self) -> Vector3<f64> {
        if self.stillest_n == 0 {
            return self.specific_force();
        }
        self.stillest_f / self.stillest_n as f64
    }

    /// Mean field over the stillest second (body frame), if the device has a magnetometer
    /// that reads one: a field of exactly zero is a dead or absent sensor, not north.
    pub(crate) fn field(&self) -> Option<Vector3<f64>> {
        let b = self.quietest();
        (b.n_mag > 0)
            .then(|| b.m / b.n_mag as f64)
            .filter(|m| m.norm() > 0.0)
    }

    /// The standing start that ended at `end_s`: gravity's magnitude and direction, the
    /// gyro bias (when it was still enough and `standing_gyro_bias` is on), the noise, the
    /// field, and the attitude they give, all over its quietest second (over its stillest
    /// samples when the start is `moving`, from a stance within a walk). `None` when the
    /// specific force it measured is not gravity's: that (m/s^2) goes into `refused`.
    pub(crate) fn measure(
        &self,
        end_s: f64,
        config: &TrackerConfig,
        moving: bool,
        refused: &mut Option<f64>,
    ) -> Option<Measured> {
        let f = if moving {
            self.stillest_specific_force()
        } else {
            self.specific_force()
        };
        if !GRAVITY_RANGE_M_S2.contains(&f.norm()) {
            *refused = Some(f.norm());
            return None;
        }
        let down = Unit::new_normalize(-f);
        let measured = self
            .gyro_bias(end_s)
            .filter(|_| config.methods.standing_gyro_bias);
        let mag = self.field();
        let attitude =
            quasi_static_attitude(&down, mag.as_ref(), config.heading.declination_rad, 0.0);
        Some(Measured {
            start: StandingStart {
                t_s: self.t0,
                end_s,
                gravity_m_s2: f.norm(),
                down_body: down,
                gyro_bias_rad_s: measured.unwrap_or_else(Vector3::zeros),
                gyro_noise_rad_s: self.gyro_noise(),
                field: mag.map(|m| (m.norm(), dip_angle(&m, &down))),
            },
            attitude,
            bias_measured: measured.is_some(),
            still_margin: (STILL_NOISE_FACTOR * self.gyro_noise()).max(config.still_margin_rad_s),
        })
    }

    pub(crate) fn samples(&self) -> usize {
        self.blocks[STANDING_WINDOW_BLOCKS - self.filled..]
            .iter()
            .map(|b| b.n)
            .sum::<usize>()
            + self.current.n
            + self.best.map_or(0, |(b, _)| b.n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn stand(w: &mut StandingWindow, from: f64, to: f64, rate: impl Fn(f64) -> Vector3<f64>) {
        let mut t = from;
        while t < to {
            w.add(&Sample::new(t, Vector3::new(0.0, 0.0, 9.8), rate(t), None).unwrap());
            t += 0.005;
        }
    }

    #[test]
    fn a_still_standing_start_measures_bias_gravity_and_noise() {
        let bias = Vector3::new(0.003, -0.002, 0.001);
        let mut w = StandingWindow::new(0.0);
        // a deterministic +-0.01 rad/s dither on x
        stand(&mut w, 0.0, 3.0, |t| {
            bias + Vector3::new(
                if (t * 200.0).round() as i64 % 2 == 0 {
                    0.01
                } else {
                    -0.01
                },
                0.0,
                0.0,
            )
        });
        let b = w.gyro_bias(3.0).expect("a still second");
        assert_relative_eq!(b, bias, epsilon = 1e-3);
        assert_relative_eq!(
            w.specific_force(),
            Vector3::new(0.0, 0.0, 9.8),
            epsilon = 1e-12
        );
        assert!((w.gyro_noise() - 0.01).abs() < 1e-3, "{}", w.gyro_noise());
    }

    #[test]
    fn a_weight_shift_before_walking_off_does_not_bias_the_gyro() {
        let mut w = StandingWindow::new(0.0);
        // still for 2 s, then the foot rolls slowly (0.05 rad/s) for the last second
        stand(&mut w, 0.0, 3.0, |t| {
            if t < 2.0 {
                Vector3::zeros()
            } else {
                Vector3::new(0.05, 0.0, 0.0)
            }
        });
        let b = w.gyro_bias(3.0).expect("the still part");
        // a block edge may take in a sample or two of the roll, no more
        assert!(b.norm() < 0.002, "{b:?}");
    }

    #[test]
    fn a_foot_that_never_settles_gives_no_bias() {
        let mut w = StandingWindow::new(0.0);
        // the rate wanders by 0.02 rad/s from quarter-second to quarter-second
        stand(&mut w, 0.0, 2.0, |t| {
            Vector3::new(0.02 * (t * 9.0).sin(), 0.0, 0.0)
        });
        assert!(w.gyro_bias(2.0).is_none());
    }
}
