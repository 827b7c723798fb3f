//! The motion class of each stride, as the tracker sees it: walking, running, crawling,
//! shuffling (small slow steps) or stairs. A commander wants to know that a responder
//! runs, or crawls in smoke.
//!
//! The class comes from what the stride itself measured, nothing learned:
//! - stairs: the foot ended a step's height above or below where it started (more than the
//!   level band) after a short stride;
//! - crawl: the foot never turned faster than a crawling knee-walker's shoe does
//!   (under 1.8 rad/s at the swing's peak: a walking foot turns at 5 to 9);
//! - run: the foot spent under a fifth of the stride on the ground (a walking foot a third
//!   or more, as this tracker's stances go; a running foot a tenth);
//! - shuffle: a short stride (under 0.6 m) with a gentle swing (under 5 rad/s);
//! - walk: anything else.
//!
//! On the corpus the class agrees with the recording's own class for most strides of every
//! motion-capture trial (56 to 100 %, `most_strides_carry_their_recordings_motion` in
//! `agent/tests/it/corpus.rs`); the thresholds sit between the classes' quartiles.

use serde::{Deserialize, Serialize};

/// How the foot moved over one stride.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Gait {
    /// Walking, at any pace.
    Walk,
    /// Running: a short stance in a long stride.
    Run,
    /// Crawling: the foot drags and barely turns.
    Crawl,
    /// Small slow steps.
    Shuffle,
    /// A step up or down a stair.
    Stairs,
}

impl Gait {
    /// Every class, in a fixed order (for counts).
    pub const ALL: [Self; 5] = [
        Self::Walk,
        Self::Run,
        Self::Crawl,
        Self::Shuffle,
        Self::Stairs,
    ];

    /// The name used in text outputs, on the wire and in the database.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Walk => "walk",
            Self::Run => "run",
            Self::Crawl => "crawl",
            Self::Shuffle => "shuffle",
            Self::Stairs => "stairs",
        }
    }

    /// The class named `s` (as [`Self::as_str`] writes it).
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|g| g.as_str() == s)
    }
}

impl std::fmt::Display for Gait {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A swing that never turned faster than this (rad/s) is a crawl's.
const CRAWL_PEAK_RAD_S: f64 = 1.8;
/// A stride whose stance took less than this share of it is a run's.
const RUN_DUTY: f64 = 0.2;
/// A stride shorter than this (m) ...
const SHUFFLE_LENGTH_M: f64 = 0.6;
/// ... with a swing gentler than this (rad/s) is a shuffle's.
const SHUFFLE_PEAK_RAD_S: f64 = 5.0;
/// A stair stride is short: at most this long (m).
const STAIR_LENGTH_M: f64 = 1.2;

/// What a stride measured, for its class.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StrideMotion {
    /// From the start of the departure stance to the arrival stance (s).
    pub(crate) duration_s: f64,
    /// Of which on the ground, before the foot left (s).
    pub(crate) stance_s: f64,
    /// Horizontal length (m).
    pub(crate) length_m: f64,
    /// Height change (m, up positive).
    pub(crate) climb_m: f64,
    /// The swing's largest angular rate (rad/s).
    pub(crate) peak_rate_rad_s: f64,
}

impl StrideMotion {
    /// The stride's class; `level_band_m` is the height change a level stride stays within.
    pub(crate) fn gait(&self, level_band_m: f64) -> Gait {
        let duty = if self.duration_s > 0.0 {
            self.stance_s / self.duration_s
        } else {
            1.0
        };
        if level_band_m > 0.0
            && self.climb_m.abs() > level_band_m
            && self.length_m <= STAIR_LENGTH_M
            && self.peak_rate_rad_s >= CRAWL_PEAK_RAD_S
        {
            Gait::Stairs
        } else if self.peak_rate_rad_s < CRAWL_PEAK_RAD_S {
            Gait::Crawl
        } else if duty < RUN_DUTY {
            Gait::Run
        } else if self.length_m < SHUFFLE_LENGTH_M && self.peak_rate_rad_s < SHUFFLE_PEAK_RAD_S {
            Gait::Shuffle
        } else {
            Gait::Walk
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motion(duration_s: f64, stance_s: f64, length_m: f64, climb_m: f64, peak: f64) -> Gait {
        StrideMotion {
            duration_s,
            stance_s,
            length_m,
            climb_m,
            peak_rate_rad_s: peak,
        }
        .gait(0.1)
    }

    #[test]
    fn each_gait_by_its_measurements() {
        assert_eq!(motion(1.15, 0.38, 1.3, 0.0, 7.8), Gait::Walk);
        assert_eq!(motion(0.78, 0.09, 2.2, 0.0, 10.5), Gait::Run);
        assert_eq!(motion(2.5, 1.0, 0.3, 0.02, 1.0), Gait::Crawl);
        assert_eq!(motion(1.3, 0.5, 0.4, 0.0, 3.2), Gait::Shuffle);
        assert_eq!(motion(1.2, 0.5, 0.55, 0.34, 9.0), Gait::Stairs);
        assert_eq!(motion(1.2, 0.5, 0.55, -0.31, 9.0), Gait::Stairs);
        // a long stride that seems to climb is an integration error, not a stair
        assert_eq!(motion(0.8, 0.1, 2.5, 0.5, 11.0), Gait::Run);
    }

    #[test]
    fn names_round_trip() {
        for g in Gait::ALL {
            assert_eq!(Gait::parse(g.as_str()), Some(g));
            assert_eq!(serde_json::to_value(g).unwrap(), g.as_str());
        }
        assert_eq!(Gait::parse("hop"), None);
    }
}
