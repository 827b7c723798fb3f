//! Accuracy over the 49 recordings of `../shared/corpus` (hallway walks and runs with
//! footprint truth, motion-capture walks, runs, mixed gaits, crawls and slow steps), per
//! class, with the defaults: the figures of `docs/accuracy.md`, held with bounds a little
//! above what was measured, so that a change that loses a class fails.
//!
//! The recordings are not in this repository: without the folder these tests fail, saying
//! where it should be.

use crate::common;

use std::sync::OnceLock;
use strider_agent::eval::{self, Gait as Motion, Place, Recording, Truth};
use strider_agent::evaluation::{self, ClassSummary, Evaluated};
use strider_agent::input::{self, Units};
use strider_agent::track::track;
use strider_tracker::{Engine, Gait, Sample, StrideFlags, TrackerConfig};

/// The corpus (`None`: missing, and skipped by `STRIDER_SKIP_REAL_DATA=1`).
fn recordings() -> Option<&'static [Recording]> {
    static R: OnceLock<Vec<Recording>> = OnceLock::new();
    let dir = common::corpus_dir()?;
    Some(R.get_or_init(|| eval::recordings(&dir).expect("the sidecars parse")))
}

/// Every recording tracked by the default engine, then by the paper's.
fn results() -> Option<&'static [Evaluated<'static>]> {
    static E: OnceLock<Vec<Evaluated<'static>>> = OnceLock::new();
    let recordings = recordings()?;
    Some(E.get_or_init(|| {
        let config = TrackerConfig::default();
        evaluation::evaluate(
            recordings,
            |rec| evaluation::runs_of(rec, &config, &[Engine::Ekf, Engine::Paper]),
            |_, _, _| Ok(()),
        )
        .expect("the recordings read")
    }))
}

fn summary() -> Option<Vec<ClassSummary>> {
    Some(evaluation::summarise(results()?))
}

fn class<'a>(s: &'a [ClassSummary], name: &str) -> &'a ClassSummary {
    s.iter()
        .find(|c| c.class.to_string() == name)
        .unwrap_or_else(|| panic!("the corpus has {name} recordings"))
}

#[test]
fn every_recording_tracks_with_both_engines() {
    let Some(results) = results() else { return };
    let failed: Vec<String> = results
        .iter()
        .flat_map(|e| {
            e.runs.iter().filter_map(move |r| {
                r.outcome
                    .as_ref()
                    .err()
                    .map(|why| format!("{} ({}): {why}", e.recording.name, r.engine.as_str()))
            })
        })
        .collect();
    assert!(failed.is_empty(), "{failed:#?}");
    assert_eq!(results.len(), 49);
}

/// Measured per class (the defaults, filter engine; `docs/accuracy.md`): median final error
/// % (RMS m for crawls and slow steps) and the largest, each bound the measured value plus
/// a tenth.
const CLASS_BOUNDS: [(&str, bool, f64, f64); 7] = [
    // (class, judged by RMS, median bound, largest bound)
    ("hallway walk", false, 0.66, 17.6),
    ("hallway run", false, 11.5, 18.9),
    ("motion capture walk", false, 0.40, 2.54),
    ("motion capture run", false, 0.52, 1.65),
    ("motion capture mixed", false, 0.37, 2.79),
    ("motion capture crawl", true, 0.37, 0.61),
    ("motion capture slow", true, 0.128, 0.315),
];

#[test]
fn each_class_keeps_its_median_and_its_worst() {
    let Some(s) = summary() else { return };
    let mut failures = vec![];
    for (name, by_rms, median_bound, largest_bound) in CLASS_BOUNDS {
        let c = class(&s, name);
        let (median, largest) = if by_rms { c.rms_m } else { c.final_pct }.expect("scored");
        let unit = if by_rms { "m" } else { "%" };
        eprintln!("{name}: median {median:.3} {unit}, largest {largest:.3} {unit}");
        if median > median_bound || largest > largest_bound {
            failures.push(format!(
                "{name}: median {median:.3} {unit} (bound {median_bound}), largest {largest:.3} \
                 (bound {largest_bound})"
            ));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn hallway_walks_find_their_footprints_and_their_distance() {
    let Some(s) = summary() else { return };
    let walk = class(&s, "hallway walk");
    let (median_d, _) = walk.abs_distance_pct.expect("footprint truth");
    let matched = walk.least_matched_pct.expect("footprint truth");
    eprintln!(
        "hallway walks: median |distance error| {median_d:.2} %, least footprints matched {matched:.1} %"
    );
    // measured 0.75 % and 95.7 % (hall65's sprint at its end)
    assert!(median_d <= 0.83, "{median_d}");
    assert!(matched >= 95.0, "{matched}");
    let run = class(&s, "hallway run");
    let matched = run.least_matched_pct.expect("footprint truth");
    eprintln!("hallway runs: least footprints matched {matched:.1} %");
    // measured 90.5 %: sprint stances of 40 ms between 10 g shocks are still missed
    assert!(matched >= 89.0, "{matched}");
}

/// The figure a recording is judged by: final error %, or RMS m for a crawl.
fn judged(rec: &Recording, e: &Evaluated<'_>) -> Option<(f64, usize)> {
    let s = e.runs[0].outcome.as_ref().ok()?;
    if rec.class.gait == Motion::Crawl {
        s.rms_m.map(|v| (v, 1))
    } else {
        s.final_error_pct.map(|v| (v, 0))
    }
}

#[test]
fn few_recordings_are_worse_than_the_plain_baseline() {
    let (Some(results), Some(dir)) = (results(), common::corpus_dir()) else {
        return;
    };
    let base = common::baselines(&dir);
    let mut worse = vec![];
    for e in results {
        let rec = e.recording;
        let (Some((v, k)), Some(b)) = (judged(rec, e), base.get(&rec.name)) else {
            continue;
        };
        let b = if k == 0 { b.0 } else { b.1 }.expect("a baseline figure");
        if v >= b {
            worse.push(format!("{}: {v:.3} against {b}", rec.name));
        }
    }
    eprintln!("worse than the plain baseline: {worse:#?}");
    // measured 14 of 49: eight motion-capture walks, whose baselines are at the marker's
    // own noise (0.03 to 0.34 %, and the marker sits 3 cm from the sensor), three hallway
    // walks, two of the slow steps, a crawl and a run
    assert!(worse.len() <= 14, "{worse:#?}");
}

/// The class a stride of each recording class should mostly have.
fn expected_gait(rec: &Recording) -> Option<Gait> {
    match (rec.class.place, rec.class.gait) {
        (_, Motion::Run) if rec.class.place == Place::MotionCapture => Some(Gait::Run),
        (Place::MotionCapture, Motion::Walk) => Some(Gait::Walk),
        (_, Motion::Crawl) => Some(Gait::Crawl),
        (_, Motion::Slow) => Some(Gait::Shuffle),
        _ => None,
    }
}

#[test]
fn most_strides_carry_their_recordings_motion() {
    let Some(recordings) = recordings() else {
        return;
    };
    let mut worst = (1.0, String::new());
    for rec in recordings {
        let Some(want) = expected_gait(rec) else {
            continue;
        };
        let samples = read(rec);
        let t = track(
            samples.into_iter().map(Ok),
            TrackerConfig::default(),
            Units::default(),
        )
        .expect("a track");
        let share = t.strides.iter().filter(|s| s.gait == want).count() as f64
            / t.strides.len().max(1) as f64;
        eprintln!("{}: {:.0} % {want}", rec.name, 100.0 * share);
        if share < worst.0 {
            worst = (share, rec.name.clone());
        }
    }
    // measured: at least 55 % everywhere (a slow-steps trial whose steps are sometimes
    // brisk), most recordings over 90 %
    assert!(worst.0 >= 0.5, "{worst:?}");
}

fn read(rec: &Recording) -> Vec<Sample> {
    let file = std::fs::File::open(&rec.csv).expect("the recording opens");
    input::read_all(std::io::BufReader::new(file), Units::default()).expect("it reads")
}

#[test]
fn a_recording_that_begins_mid_walk_tracks_from_its_first_stance() {
    let Some(recordings) = recordings() else {
        return;
    };
    // every hallway recording, cut in the first swing (0.3 s after the standing start's
    // last sample), as a responder's device switched on while walking
    let mut moving_starts = 0;
    for rec in recordings
        .iter()
        .filter(|r| r.class.place == Place::Hallway)
    {
        let Some(Truth::Footprints(fp)) = &rec.truth else {
            panic!("{} has footprints", rec.name);
        };
        let cut = fp[0].0 + 0.3;
        let samples = read(rec);
        let full = track(
            samples.iter().copied().map(Ok),
            TrackerConfig::default(),
            Units::default(),
        )
        .expect("a track")
        .strides
        .len();
        let moving: Vec<Sample> = samples
            .into_iter()
            .filter(|s| s.t_s() >= cut)
            .map(|s| Sample::new(s.t_s() - cut, *s.accel(), *s.gyro(), None).expect("finite"))
            .collect();
        let t = track(
            moving.into_iter().map(Ok),
            TrackerConfig::default(),
            Units::default(),
        )
        .unwrap_or_else(|e| panic!("{}: {e}", rec.name));
        moving_starts += usize::from(t.strides[0].flags.contains(StrideFlags::MOVING_START));
        assert!(
            t.strides[1..]
                .iter()
                .all(|s| !s.flags.contains(StrideFlags::MOVING_START)),
            "{}: only the first stride says it",
            rec.name
        );
        // the walk is there: all but the strides before the first stance it found (a run
        // may take a few, its stances seldom still enough to measure gravity from)
        eprintln!(
            "{}: {} strides of {full} from a moving start",
            rec.name,
            t.strides.len()
        );
        let lost = if rec.class.gait == Motion::Run { 6 } else { 2 };
        assert!(
            t.strides.len() + lost >= full,
            "{}: {} of {full}",
            rec.name,
            t.strides.len()
        );
    }
    // (a stop of a second or more in the walk would be a standing start after all)
    assert_eq!(moving_starts, 22);
}
