//! Gaits: how one instrumented foot moves from one footprint to the next.
//!
//! A *stride* is the instrumented foot's motion from one footprint to its next (two steps of
//! the walker). Each stride is a stance (foot flat and exactly still) followed by a swing
//! (heel-off, toe-off, forward swing, heel strike, foot-flat). The swing's pitch goes nose
//! down to `pitch_down_deg` near toe-off and nose up to `pitch_up_deg` before heel strike.
//!
//! | gait | stride (m) | cadence (steps/min) | stance (s) | swing (s) | lift (m) | pitch down / up (deg) |
//! |---|---|---|---|---|---|---|
//! | `walk` | 1.40 | 110 | 0.40 | 0.69 | 0.12 | 40 / 20 |
//! | `fast` | 1.60 | 130 | 0.25 | 0.67 | 0.14 | 50 / 25 |
//! | `run` | 2.40 | 165 | 0.12 | 0.60 | 0.20 | 60 / 25 |
//! | `shuffle` | 0.80 | 100 | 0.50 | 0.70 | 0.02 | 20 / 10 |
//!
//! Yaw wobble peaks at 3 degrees (4 running, 6 shuffling), roll at 2 (3 running). The
//! shuffle's larger wobble keeps its angular rate above 0.6 rad/s through mid-swing, where
//! the pitch rate passes through zero, for all but about 20 ms.
//!
//! Changing the cadence keeps the gait's stance *fraction* of the stride period; the
//! stance is clamped to 0.1-0.6 s.

use crate::SimError;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// A named gait.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Gait {
    /// Normal walking.
    Walk,
    /// Brisk walking.
    Fast,
    /// Running: short stance, long stride.
    Run,
    /// Shuffling: barely lifted feet, little pitch rotation.
    Shuffle,
}

impl Gait {
    /// Every gait, in the order of the table above.
    pub const ALL: [Gait; 4] = [Gait::Walk, Gait::Fast, Gait::Run, Gait::Shuffle];

    /// The gait's name as the CLI spells it.
    pub fn name(self) -> &'static str {
        match self {
            Gait::Walk => "walk",
            Gait::Fast => "fast",
            Gait::Run => "run",
            Gait::Shuffle => "shuffle",
        }
    }

    /// The gait's default parameters.
    pub fn params(self) -> GaitParams {
        let (stride, cadence, stance_fraction, lift, down, up, yaw, roll) = match self {
            Gait::Walk => (1.40, 110.0, 0.366_7, 0.12, 40.0, 20.0, 3.0, 2.0),
            Gait::Fast => (1.60, 130.0, 0.270_8, 0.14, 50.0, 25.0, 3.0, 2.0),
            Gait::Run => (2.40, 165.0, 0.165, 0.20, 60.0, 25.0, 4.0, 3.0),
            Gait::Shuffle => (0.80, 100.0, 0.416_7, 0.02, 20.0, 10.0, 6.0, 2.0),
        };
        GaitParams {
            gait: self,
            stride_length_m: stride,
            cadence_steps_per_min: cadence,
            stance_fraction,
            lift_m: lift,
            pitch_down_deg: down,
            pitch_up_deg: up,
            yaw_wobble_deg: yaw,
            roll_wobble_deg: roll,
        }
    }
}

impl fmt::Display for Gait {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Gait {
    type Err = SimError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Gait::ALL
            .into_iter()
            .find(|g| g.name() == s)
            .ok_or_else(|| SimError::UnknownName {
                what: "gait",
                name: s.to_owned(),
                expected: "walk, fast, run or shuffle",
            })
    }
}

/// The numbers behind a gait. Build with [`Gait::params`], then override.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GaitParams {
    /// The gait these started from.
    pub gait: Gait,
    /// Nominal stride length: one footprint of the instrumented foot to the next (m). Each
    /// leg of a path is split into whole strides as close to this as possible.
    pub stride_length_m: f64,
    /// Cadence, counting the steps of both feet (steps per minute); a stride lasts
    /// `120 / cadence` seconds.
    pub cadence_steps_per_min: f64,
    /// Fraction of the stride period with the foot flat and still (0-1).
    pub stance_fraction: f64,
    /// Height of the swing's apex above the straight line between footprints (m).
    pub lift_m: f64,
    /// Peak nose-down pitch near toe-off (degrees).
    pub pitch_down_deg: f64,
    /// Peak nose-up pitch before heel strike (degrees).
    pub pitch_up_deg: f64,
    /// Peak yaw wobble during a swing (degrees).
    pub yaw_wobble_deg: f64,
    /// Peak roll during a swing (degrees).
    pub roll_wobble_deg: f64,
}

impl Default for GaitParams {
    fn default() -> Self {
        Gait::Walk.params()
    }
}

impl GaitParams {
    /// Duration of one stride, stance plus swing (s).
    pub fn stride_period_s(&self) -> f64 {
        120.0 / self.cadence_steps_per_min
    }

    /// Duration of a stance between strides (s), clamped to 0.1-0.6 s.
    pub fn stance_s(&self) -> f64 {
        (self.stance_fraction * self.stride_period_s()).clamp(0.1, 0.6)
    }

    /// Duration of a swing (s).
    pub fn swing_s(&self) -> f64 {
        self.stride_period_s() - self.stance_s()
    }

    /// Checks that the numbers make a walk: every value finite, stride 0.1-4 m, cadence
    /// 20-300 steps/min, a swing of at least 0.2 s, angles under 80 degrees.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |name: &'static str, value: f64, expected: &'static str| {
            Err(SimError::InvalidParameter {
                name,
                value,
                expected,
            })
        };
        if !(self.stride_length_m.is_finite() && (0.1..=4.0).contains(&self.stride_length_m)) {
            return bad("stride length (m)", self.stride_length_m, "0.1 to 4");
        }
        if !(self.cadence_steps_per_min.is_finite()
            && (20.0..=300.0).contains(&self.cadence_steps_per_min))
        {
            return bad(
                "cadence (steps/min)",
                self.cadence_steps_per_min,
                "20 to 300",
            );
        }
        if !(self.stance_fraction.is_finite() && (0.0..1.0).contains(&self.stance_fraction)) {
            return bad("stance fraction", self.stance_fraction, "0 to 1");
        }
        if self.swing_s() < 0.2 {
            return bad(
                "swing duration (s)",
                self.swing_s(),
                "at least 0.2 (lower the cadence)",
            );
        }
        if !(self.lift_m.is_finite() && (0.0..=0.6).contains(&self.lift_m)) {
            return bad("lift (m)", self.lift_m, "0 to 0.6");
        }
        for (name, v) in [
            ("pitch down (deg)", self.pitch_down_deg),
            ("pitch up (deg)", self.pitch_up_deg),
            ("yaw wobble (deg)", self.yaw_wobble_deg),
            ("roll wobble (deg)", self.roll_wobble_deg),
        ] {
            if !(v.is_finite() && (0.0..=80.0).contains(&v)) {
                return bad(name, v, "0 to 80");
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gait_timings_match_the_table() {
        let walk = Gait::Walk.params();
        assert!((walk.stance_s() - 0.40).abs() < 0.005);
        let run = Gait::Run.params();
        assert!((0.1..=0.15).contains(&run.stance_s()), "{}", run.stance_s());
        for g in Gait::ALL {
            g.params().validate().unwrap();
            assert_eq!(g.name().parse::<Gait>().unwrap(), g);
        }
    }

    #[test]
    fn an_unknown_gait_names_the_choices() {
        let e = "jog".parse::<Gait>().unwrap_err().to_string();
        assert!(e.contains("walk, fast, run or shuffle"), "{e}");
    }

    #[test]
    fn a_cadence_too_fast_for_a_swing_is_refused() {
        let mut p = Gait::Walk.params();
        p.cadence_steps_per_min = 300.0;
        p.stance_fraction = 0.6;
        assert!(p.validate().is_err());
    }
}
