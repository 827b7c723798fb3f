//! Running the tracker over a whole input: the loop over `Tracker::push`, and the checks a
//! recording must pass to give a track.

use crate::input::{AccelUnit, GyroUnit, InputError, Units};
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

/// The shortest recording that can give a track (s): a standing start, a stride and the
/// stance it ends in.
pub const MIN_TRACK_S: f64 = 3.0;

/// Time over [`IMPLAUSIBLE_RATE_RAD_S`] that makes a gyro's unit degrees per second rather
/// than a knock (s): a walk read in the wrong unit spends most of every swing there.
const IMPLAUSIBLE_TIME_S: f64 = 0.2;

/// Why a recording gave no track. Each names the cause it can tell from the data, and the
/// flag to fix it when the cause is a unit (never a flag already given).
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// The input is malformed.
    #[error(transparent)]
    Input(#[from] InputError),
    /// Too short to hold a standing start and a stride.
    #[error(
        "the recording is too short to track: {samples} samples over {duration_s:.1} s; a track needs a standing start, a stride and a stance, {MIN_TRACK_S} s or more"
    )]
    TooShort {
        /// Samples read.
        samples: u64,
        /// Their time span (s).
        duration_s: f64,
    },
    /// The sensor never moved.
    #[error(
        "the recording stands still for all of its {duration_s:.1} s (the angular rate never reached {threshold_rad_s} rad/s): nothing moved, so there is no stride to track"
    )]
    StillThroughout {
        /// Its time span (s).
        duration_s: f64,
        /// Stance threshold (rad/s).
        threshold_rad_s: f64,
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
    #[error("{}", not_gravity(*measured_m_s2, *unit))]
    NotGravity {
        /// What the standing start measured (m/s^2, as read in `unit`).
        measured_m_s2: f64,
        /// The unit the accelerometer was read in.
        unit: AccelUnit,
    },
    /// The gyro's readings are far beyond what a foot does, many times: another unit.
    #[error("{}", gyro_unit(*peak_rad_s, *fast_samples, *unit))]
    GyroUnit {
        /// The largest rate read (rad/s, as read in `unit`).
        peak_rad_s: f64,
        /// Samples over [`IMPLAUSIBLE_RATE_RAD_S`].
        fast_samples: u64,
        /// The unit the gyro was read in.
        unit: GyroUnit,
    },
    /// The accelerometer moved like a foot, but the gyro, read in deg/s, hardly turned.
    #[error(
        "the accelerometer moved (up to {accel_dev_m_s2:.1} m/s^2 from gravity), but the gyro, read in degrees per second (--gyro-unit deg/s), never turned faster than {peak_rad_s:.2} rad/s, and a walking foot turns at 5 to 15: it is in radians per second already; drop --gyro-unit deg/s"
    )]
    GyroTooSlow {
        /// The largest rate read (rad/s).
        peak_rad_s: f64,
        /// The largest departure of the specific force from gravity (m/s^2).
        accel_dev_m_s2: f64,
    },
}

fn not_gravity(measured: f64, unit: AccelUnit) -> String {
    let said = format!(
        "the standing start measured a specific force of {measured:.3} m/s^2, not gravity's 9.8 (accepted: {} to {} m/s^2)",
        GRAVITY_RANGE_M_S2.start(),
        GRAVITY_RANGE_M_S2.end()
    );
    let g = 9.80665;
    match unit {
        AccelUnit::MetresPerSecondSquared if (0.8..=1.2).contains(&measured) => {
            format!("{said}: it reads about 1 at rest, so it is in g; add --accel-unit g")
        }
        AccelUnit::StandardGravity if (0.8 * g * g..=1.2 * g * g).contains(&measured) => format!(
            "{said}: read with --accel-unit g it reads about {:.1} at rest, so it is in m/s^2 already; drop --accel-unit g",
            measured / g
        ),
        _ => format!("{said}: is the accelerometer broken, or in another unit?"),
    }
}

fn gyro_unit(peak: f64, fast: u64, unit: GyroUnit) -> String {
    let said = format!(
        "the gyro read up to {peak:.0} rad/s, {fast} samples over {IMPLAUSIBLE_RATE_RAD_S}, and a foot turns at up to about 30"
    );
    match unit {
        GyroUnit::RadiansPerSecond if peak / (180.0 / std::f64::consts::PI) <= 40.0 => {
            format!("{said}: it is in degrees per second; add --gyro-unit deg/s")
        }
        _ => format!("{said}: is the gyro broken, or in another unit?"),
    }
}

/// Runs the tracker over `samples`, read in `units` (for the errors that name a unit).
pub fn track<I>(samples: I, config: TrackerConfig, units: Units) -> Result<Track, TrackError>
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
    let (mut fast_samples, mut moving_samples) = (0u64, 0u64);
    let mut fast_s = 0.0f64;
    let mut accel_dev_m_s2 = 0.0f64;
    let threshold_rad_s = config.stance.threshold_rad_s;
    let calibration = config.calibration;
    // the first intervals, for a recording that gives no standing start
    let mut intervals = Vec::with_capacity(INTERVALS_KEPT);
    for sample in samples {
        let sample = sample?;
        let dt = first_t.map_or(0.0, |_| sample.t_s() - last_t);
        if first_t.is_some() && intervals.len() < INTERVALS_KEPT {
            intervals.push(dt);
        }
        first_t.get_or_insert(sample.t_s());
        last_t = sample.t_s();
        count += 1;
        let rate = sample.gyro().norm();
        peak_rate_rad_s = peak_rate_rad_s.max(rate);
        if rate > IMPLAUSIBLE_RATE_RAD_S {
            fast_samples += 1;
            // the interval before it, at most the gap limit (a gap is no evidence)
            fast_s += dt.clamp(0.0, config.max_gap_s);
        }
        moving_samples += u64::from(rate >= threshold_rad_s);
        accel_dev_m_s2 = accel_dev_m_s2.max((sample.accel().norm() - 9.80665).abs());
        if let Some(m) = sample.mag() {
            field.raw.add(m);
            field.corrected.add(&calibration.correct_mag(m));
        }
        strides.extend(tracker.push(&sample));
    }
    strides.extend(tracker.finish());
    let duration_s = first_t.map_or(0.0, |t0| last_t - t0);
    let gyro_unit = || TrackError::GyroUnit {
        peak_rad_s: peak_rate_rad_s,
        fast_samples,
        unit: units.gyro,
    };
    if fast_s >= IMPLAUSIBLE_TIME_S {
        return Err(gyro_unit());
    }
    let Some(standing) = tracker.standing_start().copied() else {
        if let Some(measured_m_s2) = tracker.implausible_gravity() {
            return Err(TrackError::NotGravity {
                measured_m_s2,
                unit: units.accel,
            });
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
        if duration_s < MIN_TRACK_S || count < 3 {
            return Err(TrackError::TooShort {
                samples: count,
                duration_s,
            });
        }
        if moving_samples == 0 {
            return Err(TrackError::StillThroughout {
                duration_s,
                threshold_rad_s,
            });
        }
        return Err(TrackError::NeverStill {
            min_s: config.min_standing_start_s,
            threshold_rad_s,
        });
    };
    // a foot that accelerates like a step turns at several rad/s
    if units.gyro == GyroUnit::DegreesPerSecond && peak_rate_rad_s < 1.0 && accel_dev_m_s2 > 5.0 {
        return Err(TrackError::GyroTooSlow {
            peak_rad_s: peak_rate_rad_s,
            accel_dev_m_s2,
        });
    }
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
