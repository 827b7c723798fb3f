//! The tracker under input it was not made for: a walk broken by spikes of any finite
//! size (subnormal to 1e308), gaps, repeated and backward times, rates from 1 Hz to 1 MHz
//! and a magnetometer that comes and goes; and streams of arbitrary finite numbers. Both
//! engines, every case: no panic, and every stride emitted is one the protocol accepts:
//! finite times in order, finite displacements within the 10 m a stride may move, a
//! finite heading within [-pi, pi]. (Memory under an endless swing: `tests/memory.rs`.)

use nalgebra::Vector3;
use proptest::prelude::*;
use std::f64::consts::PI;
use strider_tracker::{Engine, Sample, Stride, StrideFlags, Tracker, TrackerConfig};

const G: f64 = 9.79;
const HZ: f64 = 100.0;

/// A plausible walk: 2 s standing, then strides of a 0.4 s stance and a 0.6 s swing (the
/// foot pitching at up to 4.4 rad/s, pushed forward and lifted), with a field.
fn walk(strides: usize) -> Vec<Sample> {
    let n = ((2.0 + strides as f64) * HZ) as usize;
    (0..n)
        .map(|k| {
            let t = k as f64 / HZ;
            let phase = (t - 2.0).rem_euclid(1.0);
            let (accel, gyro) = if t < 2.0 || phase < 0.4 {
                (Vector3::new(0.0, 0.0, -G), Vector3::zeros())
            } else {
                let s = ((phase - 0.4) / 0.6 * 2.0 * PI).sin();
                (
                    Vector3::new(6.0 * s, 0.3 * s, -G - 3.0 * s),
                    Vector3::new(0.1 * s, 4.4 * s, 0.05 * s),
                )
            };
            let mag = Vector3::new(0.2, 0.0, 0.4);
            Sample::new(t, accel, gyro, Some(mag)).expect("a finite sample")
        })
        .collect()
}

/// What is done to the walk at one sample.
#[derive(Debug, Clone)]
enum Fault {
    /// One of the nine readings (accel, gyro, field) replaced.
    Spike(usize, f64),
    /// Time jumps on by this (s).
    Gap(f64),
    /// The time of the sample before.
    Repeat,
    /// Time goes back by this (s).
    Back(f64),
    /// The sampling interval becomes this (s) from here.
    Rate(f64),
    /// No field from here, or a field again.
    Field(bool),
}

/// Any finite double: subnormal, zero, or normal of any size and sign.
fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![
        prop::num::f64::NORMAL,
        prop::num::f64::SUBNORMAL,
        prop::num::f64::ZERO,
        Just(f64::MAX),
        Just(-f64::MAX),
        -100.0..100.0f64,
    ]
}

fn fault() -> impl Strategy<Value = Fault> {
    prop_oneof![
        4 => (0..9usize, finite()).prop_map(|(i, v)| Fault::Spike(i, v)),
        1 => (0.0..60.0f64).prop_map(Fault::Gap),
        1 => Just(Fault::Repeat),
        1 => (0.0..5.0f64).prop_map(Fault::Back),
        1 => prop_oneof![Just(1e-6), Just(1.0), 1e-4..0.2f64].prop_map(Fault::Rate),
        1 => any::<bool>().prop_map(Fault::Field),
    ]
}

/// `base` with `faults` applied at their samples; times stay finite.
fn broken(base: &[Sample], faults: &[(usize, Fault)]) -> Vec<Sample> {
    let mut at: Vec<Vec<&Fault>> = vec![Vec::new(); base.len()];
    for (k, f) in faults {
        at[k % base.len()].push(f);
    }
    let (mut t, mut dt, mut field, mut last_t) = (0.0f64, 1.0 / HZ, true, 0.0);
    let mut out = Vec::with_capacity(base.len());
    for (k, s) in base.iter().enumerate() {
        let mut v = [0.0; 9];
        v[..3].copy_from_slice(s.accel().as_slice());
        v[3..6].copy_from_slice(s.gyro().as_slice());
        v[6..].copy_from_slice(s.mag().expect("a field").as_slice());
        let mut this_t = if k == 0 { 0.0 } else { t + dt };
        for f in &at[k] {
            match f {
                Fault::Spike(i, value) => v[*i] = *value,
                Fault::Gap(s) => this_t += s,
                Fault::Repeat => this_t = last_t,
                Fault::Back(s) => this_t = last_t - s,
                Fault::Rate(s) => dt = *s,
                Fault::Field(on) => field = *on,
            }
        }
        t = this_t.max(t);
        last_t = this_t;
        let mag = field.then(|| Vector3::new(v[6], v[7], v[8]));
        let sample = Sample::new(
            this_t,
            Vector3::new(v[0], v[1], v[2]),
            Vector3::new(v[3], v[4], v[5]),
            mag,
        )
        .expect("finite readings and time");
        out.push(sample);
    }
    out
}

/// Runs `samples` through a tracker on `engine`; checks every stride.
fn check(engine: Engine, samples: &[Sample]) -> Result<usize, TestCaseError> {
    let mut tracker = Tracker::new(TrackerConfig {
        engine,
        ..TrackerConfig::default()
    });
    let mut strides = 0;
    for s in samples {
        if let Some(stride) = tracker.push(s) {
            valid(&stride)?;
            strides += 1;
        }
    }
    if let Some(stride) = tracker.finish() {
        valid(&stride)?;
        strides += 1;
    }
    Ok(strides)
}

fn valid(s: &Stride) -> Result<(), TestCaseError> {
    let times = [s.t_start_s, s.t_depart_s, s.t_end_s];
    prop_assert!(times.iter().all(|t| t.is_finite()), "{s:?}");
    prop_assert!(
        s.t_start_s <= s.t_depart_s && s.t_depart_s <= s.t_end_s,
        "{s:?}"
    );
    prop_assert!(
        s.delta_m.iter().all(|d| d.is_finite() && d.abs() <= 10.0),
        "{s:?}"
    );
    prop_assert!(s.position_m.iter().all(|p| p.is_finite()), "{s:?}");
    prop_assert!(
        s.heading_rad.is_finite() && s.heading_rad.abs() <= PI,
        "{s:?}"
    );
    prop_assert!(s.heading_innovation_rad.is_none_or(f64::is_finite), "{s:?}");
    Ok(())
}

#[test]
fn the_unbroken_walk_makes_strides() {
    // else the faults below would be tried on a walk that never reaches a stride
    let base = walk(20);
    for engine in [Engine::Paper, Engine::Ekf] {
        let n = check(engine, &base).expect("valid strides");
        assert!(n >= 15, "{engine:?}: {n} strides of 20");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn a_broken_walk_never_panics_and_every_stride_is_valid(
        faults in prop::collection::vec((0..2200usize, fault()), 0..40),
    ) {
        let samples = broken(&walk(20), &faults);
        for engine in [Engine::Paper, Engine::Ekf] {
            check(engine, &samples)?;
        }
    }

    #[test]
    fn arbitrary_finite_streams_never_panic(
        rows in prop::collection::vec((finite(), prop::array::uniform9(finite()), any::<bool>()), 0..400),
    ) {
        let samples: Vec<Sample> = rows
            .iter()
            .filter_map(|(t, v, field)| {
                let mag = field.then(|| Vector3::new(v[6], v[7], v[8]));
                Sample::new(*t, Vector3::new(v[0], v[1], v[2]), Vector3::new(v[3], v[4], v[5]), mag).ok()
            })
            .collect();
        prop_assert_eq!(samples.len(), rows.len(), "finite readings are samples");
        for engine in [Engine::Paper, Engine::Ekf] {
            check(engine, &samples)?;
        }
    }
}

#[test]
fn a_sample_that_is_not_finite_is_refused_not_built() {
    let ok = Vector3::new(0.0, 0.0, -G);
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(Sample::new(bad, ok, ok, None).is_err());
        assert!(Sample::new(0.0, Vector3::new(bad, 0.0, 0.0), ok, None).is_err());
        assert!(Sample::new(0.0, ok, Vector3::new(0.0, bad, 0.0), None).is_err());
        assert!(Sample::new(0.0, ok, ok, Some(Vector3::new(0.0, 0.0, bad))).is_err());
    }
}

#[test]
fn readings_beyond_any_sensor_are_skipped_and_flagged_not_integrated() {
    // found by the property above: a gyro reading of -f64::MAX and then an accelerometer
    // one of f64::MAX made the attitude infinite, and its renormalisation never returned
    let faults = [
        (903, Fault::Spike(4, -f64::MAX)),
        (995, Fault::Spike(1, f64::MAX)),
        (1190, Fault::Back(4.96)),
        (1311, Fault::Gap(15.5)),
    ];
    let samples = broken(&walk(20), &faults);
    for engine in [Engine::Paper, Engine::Ekf] {
        let mut tracker = Tracker::new(TrackerConfig {
            engine,
            ..TrackerConfig::default()
        });
        let mut flagged = 0;
        for s in &samples {
            if let Some(stride) = tracker.push(s) {
                valid(&stride).expect("a valid stride");
                flagged += usize::from(stride.flags.contains(StrideFlags::UNTRACKED));
            }
        }
        assert!(
            flagged >= 1,
            "{engine:?}: the strides with the skipped samples are flagged"
        );
    }
}
