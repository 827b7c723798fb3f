//! Fitting a whole recording's calibration (Section III-E): the gyro bias from its still
//! periods, the accelerometer bias from still periods in several orientations, and the
//! magnetometer's hard and soft iron from the field seen while turning. Each part is fitted
//! only when the recording can determine it; otherwise it is refused with the reason and
//! what to record instead (`docs/calibration.md` is the procedure).

use strider_tracker::Calibration;
use strider_tracker::Sample;
use strider_tracker::calibration::{
    CalibrationError, Magnitude, field_spread, fit_accel_bias, fit_gyro_bias, fit_magnetometer,
    still_periods,
};

/// Still time a gyro bias needs (s, all still periods together): the bias of a MEMS gyro
/// is a few mrad/s under noise of about as much per sample, so a few seconds at 100 Hz or
/// more average it to well under its own drift.
pub const MIN_STILL_S: f64 = 5.0;

/// Least spread of the field's directions (the smallest eigenvalue of
/// [`field_spread`]) for hard and soft iron: the sensor turned about every axis. A third is
/// every direction seen equally; turning about one axis gives 0.
pub const MIN_FIELD_SPREAD: f64 = 0.05;

/// The field strengths (Gauss, the CSV's unit) a fit may find: the earth's field is 0.25
/// to 0.65 G, and a building's steel bends it by tens of percent, not by ten times.
pub const FIELD_GAUSS: std::ops::RangeInclusive<f64> = 0.1..=2.0;

/// A part of the calibration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Part {
    /// The gyro bias, from still periods.
    Gyro,
    /// The accelerometer bias, from still periods in four or more orientations.
    Accel,
    /// The magnetometer's hard and soft iron, from turning about every axis.
    Iron,
}

impl Part {
    /// Every part.
    pub const ALL: [Self; 3] = [Self::Gyro, Self::Accel, Self::Iron];

    /// The part's name, as `--fit` takes it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Gyro => "gyro",
            Self::Accel => "accel",
            Self::Iron => "iron",
        }
    }
}

/// What a fit found: the calibration, one line per part fitted, and the parts refused with
/// the reason.
#[derive(Debug, Clone)]
pub struct Fitted {
    /// The corrections (a refused part is left at none).
    pub calibration: Calibration,
    /// One line per part fitted, saying what it found.
    pub report: Vec<String>,
    /// The parts asked for that the recording cannot determine, each with why and what to do.
    pub refused: Vec<(Part, String)>,
}

/// Fits the `parts` of `samples`; still periods have the angular rate under `still_rad_s`
/// for at least `still_min_s`.
pub fn fit(samples: &[Sample], still_rad_s: f64, still_min_s: f64, parts: &[Part]) -> Fitted {
    let periods = still_periods(samples, still_rad_s, still_min_s);
    let still_s: f64 = periods
        .iter()
        .map(|p| samples[p.end - 1].t_s() - samples[p.start].t_s())
        .sum();
    let duration_s = match (samples.first(), samples.last()) {
        (Some(a), Some(b)) => b.t_s() - a.t_s(),
        _ => 0.0,
    };
    let mut fitted = Fitted {
        calibration: Calibration::default(),
        report: vec![],
        refused: vec![],
    };
    let cal = &mut fitted.calibration;
    for &part in parts {
        let outcome = match part {
            Part::Gyro => gyro(samples, &periods, still_s, duration_s, cal),
            Part::Accel => accel(samples, &periods, cal),
            Part::Iron => iron(samples, cal),
        };
        match outcome {
            Ok(line) => fitted.report.push(line),
            Err(why) => fitted.refused.push((part, why)),
        }
    }
    fitted
}

fn gyro(
    samples: &[Sample],
    periods: &[strider_tracker::calibration::StillPeriod],
    still_s: f64,
    duration_s: f64,
    cal: &mut Calibration,
) -> Result<String, String> {
    if still_s < MIN_STILL_S {
        let what = if duration_s < MIN_STILL_S {
            format!("the recording is only {duration_s:.1} s long")
        } else {
            format!("the sensor was still for only {still_s:.1} s of {duration_s:.1} s")
        };
        return Err(format!(
            "{what}; the gyro bias needs at least {MIN_STILL_S} s still: set the sensor down \
             and leave it untouched for 10 s at the start"
        ));
    }
    let b = fit_gyro_bias(samples, periods).ok_or("no still period")?;
    cal.gyro_bias_rad_s = b;
    Ok(format!(
        "gyro bias from {} still periods ({still_s:.1} s): {:.5?} rad/s",
        periods.len(),
        b.as_slice()
    ))
}

fn accel(
    samples: &[Sample],
    periods: &[strider_tracker::calibration::StillPeriod],
    cal: &mut Calibration,
) -> Result<String, String> {
    let (b, g) = fit_accel_bias(samples, periods).ok_or_else(|| {
        let n = periods.len();
        format!(
            "{n} still period{}, and the bias needs four or more in different orientations: \
             hold the sensor still for 3 s on each of its six faces",
            if n == 1 { "" } else { "s" }
        )
    })?;
    cal.accel_bias_m_s2 = b;
    Ok(format!(
        "accelerometer bias {:.4?} m/s^2 (gravity {g:.4} m/s^2)",
        b.as_slice()
    ))
}

fn iron(samples: &[Sample], cal: &mut Calibration) -> Result<String, String> {
    let (hard, soft) = fit_magnetometer(samples).map_err(|e| match e {
        CalibrationError::NoMagnetometer => {
            "the recording has no magnetometer columns (mx,my,mz): there is no field to fit \
             hard and soft iron to"
                .to_owned()
        }
        e => format!("{e}: turn the sensor slowly a full turn about each of its three axes"),
    })?;
    let fit = Calibration {
        mag_hard_iron: hard,
        mag_soft_iron: soft,
        ..Calibration::default()
    };
    let mut strength = Magnitude::default();
    for m in samples.iter().filter_map(Sample::mag) {
        strength.add(&fit.correct_mag(m));
    }
    let field = strength.mean();
    if !FIELD_GAUSS.contains(&field) {
        let unit = if (10.0..=200.0).contains(&field) {
            " (it looks like micro-tesla: the CSV's field is in Gauss, 1 G = 100 uT)"
        } else {
            ""
        };
        return Err(format!(
            "the fitted field is {field:.4} G, and the earth's is 0.25 to 0.65 G{unit}: was \
             the sensor turned? Turn it slowly a full turn about each of its three axes"
        ));
    }
    let spread = field_spread(samples, &fit).ok_or("no field samples")?;
    if spread[0] < MIN_FIELD_SPREAD {
        let how = if spread[1] >= MIN_FIELD_SPREAD {
            "the sensor was turned about one axis only"
        } else {
            "the field's direction hardly changed: the sensor was not turned"
        };
        return Err(format!(
            "{how} (spread of the field's directions {:.3} / {:.3} / {:.3}; every axis needs \
             {MIN_FIELD_SPREAD} or more): turn it slowly a full turn about each of its three \
             axes",
            spread[0], spread[1], spread[2]
        ));
    }
    cal.mag_hard_iron = hard;
    cal.mag_soft_iron = soft;
    Ok(format!(
        "magnetometer hard iron {:.4?} G, soft iron fitted; field {field:.3} G, its directions \
         spread {:.2} / {:.2} / {:.2}",
        hard.as_slice(),
        spread[0],
        spread[1],
        spread[2]
    ))
}

/// The parts a recording cannot determine, each with its reason: `calibrate` refuses to
/// write a file with any of them (exit 2, bad input).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "{} cannot be calibrated from this recording: {} (docs/calibration.md is the procedure)",
    self.names(),
    self.reasons()
)]
pub struct Refused(pub Vec<(Part, String)>);

impl Refused {
    fn names(&self) -> String {
        let names: Vec<&str> = self.0.iter().map(|(p, _)| p.name()).collect();
        names.join(", ")
    }

    fn reasons(&self) -> String {
        let why: Vec<String> = self
            .0
            .iter()
            .map(|(p, w)| format!("{}: {w}", p.name()))
            .collect();
        why.join("; ")
    }
}
