//! Accuracy on the real recordings of `../shared/data` (other people's walks, other
//! devices), scored as that folder's README describes, for both engines. Bounds are set
//! tight from measured values (see `docs/accuracy.md`): the measured value plus a tenth (or
//! 0.02 percentage points where a tenth is less). The corpus's classes are in `corpus.rs`.
//!
//! The recordings are not in this repository: without the folder these tests fail, saying
//! where it should be.

use crate::common;

use strider_agent::eval::{self, Recording, Score};
use strider_agent::input::{SampleReader, Units};
use strider_agent::track::{Track, track};
use strider_tracker::{Engine, TrackerConfig};

fn recording(name: &str) -> Option<Recording> {
    let dir = common::data_dir()?;
    let all = eval::recordings(&dir).expect("the sidecars parse");
    Some(
        all.into_iter()
            .find(|r| r.name == name)
            .unwrap_or_else(|| panic!("{name} is in {}", dir.display())),
    )
}

fn run(rec: &Recording, engine: Engine, magnetometer: bool) -> Track {
    let mut config = TrackerConfig {
        engine,
        ..TrackerConfig::default()
    };
    config.heading.use_magnetometer = magnetometer;
    let file = std::fs::File::open(&rec.csv).expect("the recording opens");
    let reader =
        SampleReader::new(std::io::BufReader::new(file), Units::default()).expect("a header");
    track(reader, config, Units::default()).expect("a track")
}

fn scored(name: &str, engine: Engine, magnetometer: bool) -> Option<(Score, Track)> {
    let rec = recording(name)?;
    let t = run(&rec, engine, magnetometer);
    Some((eval::score(&t, &rec), t))
}

/// What one engine measured on the truth recordings, as bounds: final error (% of the
/// truth path) and RMS error (m) per run, gd39's distance error (%), closures (%), the
/// straight walk's largest lateral deviation (m), the stairs walk's highest stance (m).
struct Bounds {
    gd32_mag: (f64, f64),
    gd32_gyro: (f64, f64),
    gd36_mag: (f64, f64),
    gd36_gyro: (f64, f64),
    gd39_mag: (f64, f64),
    gd39_gyro: (f64, f64),
    /// Largest distance error of the gd* walks (%).
    gd_distance_pct: f64,
    vicon_normal: (f64, f64),
    vicon_fast: (f64, f64),
    ngimu_closure: f64,
    openshoe_closure: f64,
    straight_lateral_m: f64,
    stairs_top_m: (f64, f64),
}

// The filter engine (the default), measured: gd32 0.492 % / 0.421 m (both runs: the
// compass is refused there), gd36 0.892 / 0.281 (both), gd39 0.314 / 0.266 with the
// compass and 0.601 / 0.486 without, distance errors 0.16 / -0.11 / -1.29 %, vicon 0.068 /
// 0.064 and 0.094 / 0.103, ngimu 0.032, openshoe 0.823, straight 0.31 m, stairs 2.87 m.
const EKF: Bounds = Bounds {
    gd32_mag: (0.55, 0.47),
    gd32_gyro: (0.55, 0.47),
    gd36_mag: (0.98, 0.31),
    gd36_gyro: (0.98, 0.31),
    gd39_mag: (0.35, 0.30),
    gd39_gyro: (0.67, 0.54),
    gd_distance_pct: 1.42,
    vicon_normal: (0.088, 0.071),
    vicon_fast: (0.114, 0.114),
    ngimu_closure: 0.052,
    openshoe_closure: 0.91,
    straight_lateral_m: 0.34,
    stairs_top_m: (2.8, 3.0),
};

// The paper's engine, measured: gd32 0.501 / 0.318, gd36 0.527 / 0.321, gd39 1.098 /
// 0.673 and 1.090 / 0.668, distance errors -1.04 / -0.91 / -2.11 %, vicon 0.101 / 0.066 and
// 0.404 / 0.133, ngimu 0.213, openshoe 1.040, stairs 2.82 m.
const PAPER: Bounds = Bounds {
    gd32_mag: (0.56, 0.35),
    gd32_gyro: (0.56, 0.35),
    gd36_mag: (0.58, 0.36),
    gd36_gyro: (0.58, 0.36),
    gd39_mag: (1.21, 0.74),
    gd39_gyro: (1.20, 0.74),
    gd_distance_pct: 2.33,
    vicon_normal: (0.12, 0.073),
    vicon_fast: (0.45, 0.147),
    ngimu_closure: 0.235,
    openshoe_closure: 1.15,
    straight_lateral_m: 0.34,
    stairs_top_m: (2.6, 2.95),
};

/// Checks a truth recording: final error (% of path), RMS error (m), distance error (%,
/// footprint truth only) and footprints matched.
fn check_truth(
    name: &str,
    engine: Engine,
    magnetometer: bool,
    (max_final_pct, max_rms_m): (f64, f64),
    max_distance_pct: Option<f64>,
) {
    let Some((s, _)) = scored(name, engine, magnetometer) else {
        return;
    };
    let fin = s.final_error_pct.expect("a final error");
    let rms = s.rms_m.expect("an RMS error");
    eprintln!(
        "{name} ({}, magnetometer {magnetometer}): final {fin:.3} %, RMS {rms:.3} m, distance {:?} %",
        engine.as_str(),
        s.distance_error_pct
    );
    assert!(
        fin <= max_final_pct,
        "{name}: final error {fin:.3} % > {max_final_pct} %"
    );
    assert!(
        rms <= max_rms_m,
        "{name}: RMS error {rms:.3} m > {max_rms_m} m"
    );
    if let Some(max_d) = max_distance_pct {
        let d = s.distance_error_pct.expect("a distance error");
        assert!(
            d.abs() <= max_d,
            "{name}: distance error {d:.2} % beyond {max_d} %"
        );
    }
    if let Some((found, of)) = s.truth_found {
        assert_eq!(
            found, of,
            "{name}: only {found} of {of} footprints found their stance"
        );
    }
}

fn check_closure(name: &str, engine: Engine, max_pct: f64) {
    let Some((s, _)) = scored(name, engine, false) else {
        return;
    };
    let c = s.closure_pct.expect("a closure");
    eprintln!("{name} ({}): closure {c:.3} %", engine.as_str());
    assert!(c <= max_pct, "{name}: closure {c:.3} % > {max_pct} %");
}

fn check_straight(engine: Engine, max_lateral_m: f64) {
    let Some((_, t)) = scored("xio_straight_line_mag", engine, false) else {
        return;
    };
    let pts: Vec<[f64; 2]> = t.stances().map(|(_, p)| [p[0], p[1]]).collect();
    let end = pts[pts.len() - 1];
    let len = (end[0] * end[0] + end[1] * end[1]).sqrt();
    let lateral = pts
        .iter()
        .map(|p| (p[0] * end[1] - p[1] * end[0]).abs() / len)
        .fold(0.0, f64::max);
    eprintln!(
        "straight walk ({}): {len:.2} m, largest lateral deviation {lateral:.3} m",
        engine.as_str()
    );
    assert!(len > 17.0 && len < 20.0, "{len}");
    assert!(
        lateral < 0.02 * len,
        "lateral deviation {lateral:.3} m over {len:.2} m"
    );
    assert!(lateral < max_lateral_m, "lateral deviation {lateral:.3} m");
}

fn check_stairs(engine: Engine, (lo, hi): (f64, f64)) {
    let Some((_, t)) = scored("xio_stairs_corridor_mag", engine, false) else {
        return;
    };
    let top = t
        .stances()
        .map(|(_, p)| p[2])
        .fold(f64::NEG_INFINITY, f64::max);
    eprintln!(
        "stairs ({}): highest stance {top:.2} m above the start",
        engine.as_str()
    );
    assert!((lo..=hi).contains(&top), "{top}");
}

/// One engine's tests over every recording.
macro_rules! engine_tests {
    ($module:ident, $engine:expr, $bounds:expr) => {
        mod $module {
            use super::*;

            #[test]
            fn gd32_loop_with_the_compass() {
                let b = &$bounds;
                check_truth(
                    "gd32_loop80m_mag",
                    $engine,
                    true,
                    b.gd32_mag,
                    Some(b.gd_distance_pct),
                );
            }

            #[test]
            fn gd32_loop_on_the_gyro_alone() {
                let b = &$bounds;
                check_truth(
                    "gd32_loop80m_mag",
                    $engine,
                    false,
                    b.gd32_gyro,
                    Some(b.gd_distance_pct),
                );
            }

            #[test]
            fn gd36_out_and_back_with_the_compass() {
                let b = &$bounds;
                check_truth(
                    "gd36_outback76m_mag",
                    $engine,
                    true,
                    b.gd36_mag,
                    Some(b.gd_distance_pct),
                );
            }

            #[test]
            fn gd36_out_and_back_on_the_gyro_alone() {
                let b = &$bounds;
                check_truth(
                    "gd36_outback76m_mag",
                    $engine,
                    false,
                    b.gd36_gyro,
                    Some(b.gd_distance_pct),
                );
            }

            #[test]
            fn gd39_spiral_with_the_compass() {
                let b = &$bounds;
                check_truth(
                    "gd39_spiral98m_mag",
                    $engine,
                    true,
                    b.gd39_mag,
                    Some(b.gd_distance_pct),
                );
            }

            #[test]
            fn gd39_spiral_on_the_gyro_alone() {
                let b = &$bounds;
                check_truth(
                    "gd39_spiral98m_mag",
                    $engine,
                    false,
                    b.gd39_gyro,
                    Some(b.gd_distance_pct),
                );
            }

            #[test]
            fn vicon_normal_walk_follows_the_motion_capture() {
                check_truth(
                    "pyshoe_vicon_20171122_113845",
                    $engine,
                    false,
                    $bounds.vicon_normal,
                    None,
                );
            }

            #[test]
            fn vicon_fast_gait_keeps_its_short_stances() {
                check_truth(
                    "pyshoe_vicon_20171127_112407",
                    $engine,
                    false,
                    $bounds.vicon_fast,
                    None,
                );
            }

            #[test]
            fn ngimu_short_loop_closes() {
                check_closure("ngimu_short_loop25m", $engine, $bounds.ngimu_closure);
            }

            #[test]
            fn openshoe_figure_of_eight_closes() {
                check_closure("openshoe_fig8_820hz", $engine, $bounds.openshoe_closure);
            }

            #[test]
            fn the_straight_walk_is_straight() {
                check_straight($engine, $bounds.straight_lateral_m);
            }

            #[test]
            fn the_stairs_walk_climbs_about_one_storey() {
                check_stairs($engine, $bounds.stairs_top_m);
            }
        }
    };
}

engine_tests!(ekf, Engine::Ekf, EKF);
engine_tests!(paper, Engine::Paper, PAPER);

/// The targets of the filter engine (issue 8), over the default runs (the compass where
/// the recording has one): the median holds; gd36's 0.89 % is over issue 8's 0.35 %
/// since building heading (issue 14), which holds its out and back legs parallel where the
/// truth's are 0.9 degrees apart (`docs/accuracy.md`).
#[test]
fn the_filter_engine_meets_its_targets_over_the_truth_recordings() {
    let mut finals = vec![];
    for name in [
        "gd32_loop80m_mag",
        "gd36_outback76m_mag",
        "gd39_spiral98m_mag",
        "pyshoe_vicon_20171122_113845",
        "pyshoe_vicon_20171127_112407",
    ] {
        let Some((s, _)) = scored(name, Engine::Ekf, name.starts_with("gd")) else {
            return;
        };
        finals.push(s.final_error_pct.expect("a final error"));
    }
    finals.sort_by(f64::total_cmp);
    let median = finals[finals.len() / 2];
    eprintln!("final errors {finals:?}: median {median:.3} %");
    assert!(median <= 0.4, "median final error {median:.3} % > 0.4 %");
    assert!(finals.iter().all(|&f| f <= 1.5), "{finals:?}");
}

/// The plain baseline of `../shared/data/README.md` (a ZUPT integration with a linear
/// de-drift of each swing, no magnetometer): final error (%) and RMS error (m) per truth
/// recording, closure (%) per closed loop.
const BASELINE_TRUTH: [(&str, f64, f64); 5] = [
    ("gd32_loop80m_mag", 1.15, 0.43),
    ("gd36_outback76m_mag", 3.59, 1.14),
    ("gd39_spiral98m_mag", 1.29, 0.72),
    ("pyshoe_vicon_20171122_113845", 0.15, 0.07),
    ("pyshoe_vicon_20171127_112407", 9.67, 0.89),
];
const BASELINE_CLOSURE: [(&str, f64); 2] =
    [("ngimu_short_loop25m", 0.12), ("openshoe_fig8_820hz", 0.94)];

/// The tracking core's first target (issue 2): the default tracker beats the plain
/// baseline on every truth recording, on final and RMS error, with the compass and
/// without it, and closes both loops tighter.
#[test]
fn the_default_tracker_beats_the_plain_baseline_everywhere() {
    for (name, base_final, base_rms) in BASELINE_TRUTH {
        for magnetometer in [true, false] {
            if magnetometer && !name.starts_with("gd") {
                continue;
            }
            let Some((s, _)) = scored(name, Engine::default(), magnetometer) else {
                return;
            };
            let (fin, rms) = (s.final_error_pct.unwrap(), s.rms_m.unwrap());
            assert!(
                fin < base_final && rms < base_rms,
                "{name} (magnetometer {magnetometer}): {fin:.3} % / {rms:.3} m against the \
                 baseline's {base_final} % / {base_rms} m"
            );
        }
    }
    for (name, base) in BASELINE_CLOSURE {
        let Some((s, _)) = scored(name, Engine::default(), false) else {
            return;
        };
        let c = s.closure_pct.unwrap();
        assert!(
            c < base,
            "{name}: closure {c:.3} % against the baseline's {base} %"
        );
    }
}

#[test]
fn the_compass_helps_on_the_spiral() {
    let (Some((with, _)), Some((without, _))) = (
        scored("gd39_spiral98m_mag", Engine::Ekf, true),
        scored("gd39_spiral98m_mag", Engine::Ekf, false),
    ) else {
        return;
    };
    let (a, b) = (
        with.final_error_pct.unwrap(),
        without.final_error_pct.unwrap(),
    );
    // measured 0.314 % against 0.601 % (building heading already holds much of the
    // gyro-only drift on the spiral's long legs: without it 0.30 against 1.04 %)
    assert!(a < 0.6 * b, "with the compass {a:.3} %, without {b:.3} %");
}

#[test]
fn flat_walks_end_at_their_starting_height() {
    for name in [
        "gd32_loop80m_mag",
        "gd36_outback76m_mag",
        "gd39_spiral98m_mag",
        "ngimu_short_loop25m",
        "openshoe_fig8_820hz",
        "pyshoe_vicon_20171122_113845",
        "pyshoe_vicon_20171127_112407",
        "xio_straight_line_mag",
    ] {
        let Some((s, _)) = scored(name, Engine::Ekf, false) else {
            return;
        };
        eprintln!("{name}: ends {:.3} m above its start", s.final_up_m);
        // measured: 0.00 m on six of them, 0.10 m on openshoe and -0.11 m on the fast gait
        // (the target: 0.2 m)
        assert!(s.final_up_m.abs() <= 0.13, "{name}: {:.3} m", s.final_up_m);
    }
}

#[test]
fn the_stairs_walk_ends_one_storey_up() {
    let Some((s, _)) = scored("xio_stairs_corridor_mag", Engine::Ekf, false) else {
        return;
    };
    // one storey of 3 m, within 0.3 m; measured 2.87 m
    assert!((s.final_up_m - 3.0).abs() <= 0.3, "{:.3} m", s.final_up_m);
}

/// An accuracy test cannot pass by not running: without the recordings it fails, saying
/// where they should be, and only `STRIDER_SKIP_REAL_DATA=1` skips it, saying so on the
/// terminal (not in the captured output). Runs this test binary again, on one test.
#[test]
fn without_the_recordings_an_accuracy_test_fails_unless_told_to_skip() {
    let missing = std::env::temp_dir().join(format!("strider-no-data-{}", std::process::id()));
    let run = |skip: bool| {
        let mut c = std::process::Command::new(std::env::current_exe().expect("this binary"));
        c.args(["--exact", "accuracy::ekf::the_straight_walk_is_straight"])
            .env("STRIDER_DATA", &missing)
            .env_remove("STRIDER_SKIP_REAL_DATA");
        if skip {
            c.env("STRIDER_SKIP_REAL_DATA", "1");
        }
        c.output().expect("the test binary runs")
    };
    let o = run(false);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(!o.status.success(), "passed without its recordings: {out}");
    assert!(
        out.contains("the recordings of ../shared/data are needed here")
            && out.contains(&missing.display().to_string()),
        "{out}"
    );
    let o = run(true);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("1 passed"),
        "the test ran"
    );
    assert!(
        err.contains("SKIPPED: a test over ../shared/data")
            && err.contains("STRIDER_SKIP_REAL_DATA=1"),
        "the skip is said on the terminal: {err}"
    );
}
