//! Running the tracker over a whole input: the loop over `Tracker::push`, and the checks a
//! recording must pass to give a track.

use crate::input::InputError;
use strider_tracker::calibration::Magnitude;
use strider_tracker::{
    GRAVITY_RANGE_M_S2, Gait, NorthReference, StandingStart, Stride, Tracker, TrackerConfig,
};

/// A whole recording, tracked.
#[derive(Debug, Clone)]
pub struct Track {
    /// What the standing start measured.
    pub standing: StandingStart,
    /// Every stride, in order.
    pub strides: Vec<Stride>,
    /// Samples read.
    pub samples: u64,
    /// Time from the first sample to the last (s).
    pub duration_s: f64,
    /// The largest angular rate read (rad/s).
    pub peak_rate_rad_s: f64,
    /// What north means in this track, as the tracker decided at the standing start.
    pub north: NorthReference,
    /// The field's magnitude as read and as the calibration corrects it (no samples
    /// without a magnetometer): a calibration that fits keeps it nearly constant.
    pub field: FieldMagnitude,
}

/// The field's magnitude over a recording, as read and as corrected.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FieldMagnitude {
    /// As read.
    pub raw: Magnitude,
    /// As the calibration corrects it.
    pub corrected: Magnitude,
}

/// A corrected field whose magnitude varies by more than this (its coefficient of
/// variation) and by more than [`MISFIT_RATIO`] times the uncorrected one is a calibration
/// made for another sensor, or from a recording that could not determine it: indoors the
/// field read while walking varies by 5 to 20 %.
pub const MISFIT_VARIATION: f64 = 0.25;

/// See [`MISFIT_VARIATION`].
pub const MISFIT_RATIO: f64 = 2.0;

impl FieldMagnitude {
    /// Whether the calibration does not fit this recording's field (see
    /// [`MISFIT_VARIATION`]).
    pub fn misfit(&self) -> bool {
        let (raw, fixed) = (self.raw.variation(), self.corrected.variation());
        self.corrected.count() > 0 && fixed > MISFIT_VARIATION && fixed > MISFIT_RATIO * raw
    }
}

/// Intervals between the first samples kept, to tell a clock in the wrong unit.
const INTERVALS_KEPT: usize = 1000;

/// A foot turns at up to about 30 rad/s, running; a gyro that reads more is most likely
/// in degrees per second.
pub const IMPLAUSIBLE_RATE_RAD_S: f64 = 50.0;

/// What a track climbed and descended: its stair strides (the tracker's motion class), and
/// how far they went up and down.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Climb {
    /// Strides up.
    pub up_strides: usize,
    /// The height they climbed (m).
    pub up_m: f64,
    /// Strides down.
    pub down_strides: usize,
    /// The height they descended (m, positive).
    pub down_m: f64,
}

impl Track {
    /// The stair strides, up and down.
    pub fn climb(&self) -> Climb {
        let mut c = Climb::default();
        for s in self.strides.iter().filter(|s| s.gait == Gait::Stairs) {
            let dz = s.delta_m.z;
            if dz > 0.0 {
                c.up_strides += 1;
                c.up_m += dz;
            } else {
                c.down_strides += 1;
                c.down_m -= dz;
            }
        }
        c
    }

    /// How many strides of each motion class, in the order of [`Gait::ALL`], the classes
    /// with none left out.
    pub fn gait_counts(&self) -> Vec<(Gait, usize)> {
        Gait::ALL
            .into_iter()
            .map(|g| (g, self.strides.iter().filter(|s| s.gait == g).count()))
            .filter(|(_, n)| *n > 0)
            .collect()
    }

    /// Horizontal distance walked, stance to stance (m).
    pub fn distance_m(&self) -> f64 {
        self.strides.iter().map(Stride::length_m).sum()
    }

    /// Stance positions (north, east, up in m) and the times their stances began (s),
    /// the standing start first.
    pub fn stances(&self) -> impl Iterator<Item = (f64, [f64; 3])> + '_ {
        std::iter::once((self.standing.t_s, [0.0; 3])).chain(
            self.strides
                .iter()
                .map(|s| (s.t_end_s, [s.position_m.x, s.position_m.y, s.position_m.z])),
        )
    }
}

/// Why a recording gave no track.
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// The input is malformed.
    #[error(transparent)]
    Input(#[from] InputError),
    /// Too few samples to do anything with.
    #[error(
        "the recording is too short: {samples} samples over {duration_s:.3} s (a standing start of at least {min_s} s is needed)"
    )]
    TooShort {
        /// Samples read.
        samples: u64,
        /// Their time span (s).
        duration_s: f64,
        /// Standing start required (s).
        min_s: f64,
    },
    /// No standing start was found.
    #[error(
        "the recording never stands still: no stance of at least {min_s} s with the angular rate under {threshold_rad_s} rad/s, so gravity and the initial attitude cannot be measured"
    )]
    NeverStill {
        /// Standing start required (s).
        min_s: f64,
        /// Stance threshold (rad/s).
        threshold_rad_s: f64,
    },
    /// The samples are further apart than the gap limit: nothing can be integrated.
    #[error(
        "the samples are {median_dt_s:.3} s apart (the median), more than the {max_gap_s} s gap limit, so none can be integrated: is t_s in milliseconds?"
    )]
    Sparse {
        /// The median time between samples (s).
        median_dt_s: f64,
        /// The gap limit (s).
        max_gap_s: f64,
    },
    /// The foot stood still, but what the accelerometer read there is not gravity.
    #[error(
        "the standing start measured a specific force of {measured_m_s2:.3} m/s^2, not gravity's 9.8 (accepted: {} to {} m/s^2): is the accelerometer in g (--accel-unit g), or broken?",
        GRAVITY_RANGE_M_S2.start(),
        GRAVITY_RANGE_M_S2.end()
    )]
    NotGravity {
        /// What the standing start measured (m/s^2).
        measured_m_s2: f64,
    },
}

/// Runs the tracker over `samples`, calling `progress` now and then with the count so far.
pub fn track<I>(samples: I, config: TrackerConfig) -> Result<Track, TrackError>
where
    I: IntoIterator<Item = Result<strider_tracker::Sample, InputError>>,
{
    let mut tracker = Tracker::new(config);
    let mut strides = Vec::new();
    let mut count = 0u64;
    let mut first_t = None;
    let mut last_t = 0.0;
    let mut peak_rate_rad_s = 0.0f64;
    let mut field = FieldMagnitude::default();
    let calibration = config.calibration;
    // the first intervals, for a recording that gives no standing start
    let mut intervals = Vec::with_capacity(INTERVALS_KEPT);
    for sample in samples {
        let sample = sample?;
        if first_t.is_some() && intervals.len() < INTERVALS_KEPT {
            intervals.push(sample.t_s() - last_t);
        }
        first_t.get_or_insert(sample.t_s());
        last_t = sample.t_s();
        count += 1;
        peak_rate_rad_s = peak_rate_rad_s.max(sample.gyro().norm());
        if let Some(m) = sample.mag() {
            field.raw.add(m);
            field.corrected.add(&calibration.correct_mag(m));
        }
        strides.extend(tracker.push(&sample));
    }
    strides.extend(tracker.finish());
    let duration_s = first_t.map_or(0.0, |t0| last_t - t0);
    let Some(standing) = tracker.standing_start().copied() else {
        if let Some(measured_m_s2) = tracker.implausible_gravity() {
            return Err(TrackError::NotGravity { measured_m_s2 });
        }
        intervals.sort_by(f64::total_cmp);
        if let Some(&median_dt_s) = intervals.get(intervals.len() / 2)
            && median_dt_s > config.max_gap_s
        {
            return Err(TrackError::Sparse {
                median_dt_s,
                max_gap_s: config.max_gap_s,
            });
        }
        let min_s = config.min_standing_start_s;
        if duration_s < min_s || count < 3 {
            return Err(TrackError::TooShort {
                samples: count,
                duration_s,
                min_s,
            });
        }
        return Err(TrackError::NeverStill {
            min_s,
            threshold_rad_s: config.stance.threshold_rad_s,
        });
    };
    Ok(Track {
        standing,
        strides,
        samples: count,
        duration_s,
        peak_rate_rad_s,
        north: tracker.north(),
        field,
    })
}
