//! The tracker on simulated walks with exact truth (issue 3's checks): exact sensors give
//! the truth back, each of the paper's methods earns its place on MEMS-grade sensors, the
//! compass holds the heading on the 400 m track and its gate survives a disturbed field,
//! calibration recovers the field, and every stance is found when running and shuffling.

use strider_agent::calibrate;
use strider_agent::eval::{self, Recording, Truth};
use strider_agent::track::{Track, track};
use strider_sim::{Disturbance, ErrorPreset, Gait, SimConfig, Simulation, WalkPath, simulate};
use strider_tracker::{Calibration, Engine, Sample, TrackerConfig};

fn sim(path: &str, gait: Gait, errors: ErrorPreset, seed: u64) -> Simulation {
    let mut config = SimConfig::new(gait.params(), errors);
    config.seed = seed;
    simulate(&WalkPath::builtin(path).expect("a built-in path"), &config).expect("a simulation")
}

fn samples(s: &Simulation) -> Vec<Sample> {
    s.samples
        .iter()
        .map(|x| Sample::new(x.t_s, x.accel, x.gyro, x.mag).expect("finite"))
        .collect()
}

fn run(s: &Simulation, config: TrackerConfig) -> Track {
    track(
        samples(s).into_iter().map(Ok),
        config,
        strider_agent::input::Units::default(),
    )
    .expect("a track")
}

/// The simulation's footprints as eval's truth (x = north, y = -east, at each stance's end).
fn truth(s: &Simulation) -> Recording {
    let fp = s
        .stances()
        .iter()
        .map(|st| (st.end_s, [st.footprint_neu[0], -st.footprint_neu[1]]))
        .collect();
    Recording {
        name: s.path.name.clone(),
        csv: Default::default(),
        has_magnetometer: s.config.magnetometer,
        closed_loop: s.closed_loop(),
        truth: Some(Truth::Footprints(fp)),
        class: eval::Class::of(&s.path.name, None),
    }
}

/// Final horizontal error in the truth's own frame, no rotation fitted (% of the path).
fn absolute_final_error_pct(s: &Simulation, t: &Track) -> f64 {
    let end = t.strides.last().expect("strides").position_m;
    let fp = s.footprints();
    let last = fp[fp.len() - 1];
    ((end.x - last[0]).powi(2) + (end.y - last[1]).powi(2)).sqrt() / s.horizontal_path_length_m()
        * 100.0
}

/// Final error after eval's best rotation about the start (% of the path).
fn aligned_final_error_pct(s: &Simulation, t: &Track) -> f64 {
    eval::score(t, &truth(s))
        .final_error_pct
        .expect("a final error")
}

fn calibration_for(errors: ErrorPreset, seed: u64) -> Calibration {
    let turns = sim("calibration-turns", Gait::Walk, errors, seed);
    let fitted = calibrate::fit(&samples(&turns), 0.1, 1.0, &calibrate::Part::ALL);
    assert_eq!(fitted.refused, vec![], "the turns calibrate every part");
    fitted.calibration
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn exact_sensors_give_every_built_in_path_back_within_a_tenth_of_a_percent() {
    // the filter holds the velocity at zero from the stillest sample of each stance, where a
    // decelerating foot still moves by millimetres a second: 9.000 m of stairs are climbed
    // as 8.984 m (the paper's engine, integrating stillest sample to stillest, 9.000 m)
    // (building heading off: it assumes corridors at right angles, and the athletics
    // track's long curves are not; `building_heading_leaves_a_curved_walk_alone` checks it)
    for (engine, climb_tolerance_m) in [(Engine::Ekf, 0.03), (Engine::Paper, 0.01)] {
        let mut default = TrackerConfig {
            engine,
            ..TrackerConfig::default()
        };
        default.building.enabled = false;
        for path in ["square", "rectangle", "j", "track", "stairs", "figure8"] {
            let s = sim(path, Gait::Walk, ErrorPreset::None, 1);
            let with_compass = run(&s, default);
            let mut config = default;
            config.heading.use_magnetometer = false;
            let gyro_only = run(&s, config);
            let a = absolute_final_error_pct(&s, &with_compass);
            let g = aligned_final_error_pct(&s, &gyro_only);
            let e = engine.as_str();
            eprintln!(
                "{e} {path}: {a:.4} % with the compass (true north), {g:.4} % on the gyro alone"
            );
            assert_eq!(
                with_compass.strides.len(),
                s.stances().len() - 1,
                "{e} {path}"
            );
            assert!(a < 0.1, "{e} {path}: {a} %");
            assert!(g < 0.1, "{e} {path}: {g} %");
            let climb = with_compass.strides.last().unwrap().position_m.z;
            let true_climb = s.footprints().last().unwrap()[2];
            assert!(
                (climb - true_climb).abs() < climb_tolerance_m,
                "{e} {path}: climbed {climb} m of {true_climb} m"
            );
        }
    }
}

/// Median final error (% of the path, best rotation about the start) over MEMS-grade walks.
fn mems_median(config: impl Fn(u64) -> TrackerConfig) -> f64 {
    let mut errors = vec![];
    for path in ["square", "j", "figure8"] {
        for seed in [1, 2, 3] {
            let s = sim(path, Gait::Walk, ErrorPreset::Mems, seed);
            errors.push(aligned_final_error_pct(&s, &run(&s, config(seed))));
        }
    }
    median(errors)
}

/// [`mems_median`] of `engine`, each device calibrated from its own turning session, with
/// `change` made to the settings.
fn calibrated_median(engine: Engine, change: fn(&mut TrackerConfig)) -> f64 {
    mems_median(|seed| {
        let mut c = TrackerConfig {
            engine,
            calibration: calibration_for(ErrorPreset::Mems, seed),
            ..TrackerConfig::default()
        };
        change(&mut c);
        c
    })
}

#[test]
fn each_of_the_papers_methods_reduces_the_error_on_mems_sensors() {
    let without = |f: fn(&mut TrackerConfig)| calibrated_median(Engine::Paper, f);
    let all = without(|_| {});
    let no_zupt = without(|c| c.methods.zero_velocity_update = false);
    let no_attitude = without(|c| c.methods.attitude_update = false);
    let no_swing = without(|c| {
        c.methods.swing_accel_correction = false;
        c.methods.gyro_bias_tracking = false;
    });
    let no_calibration = mems_median(|_| {
        let mut c = TrackerConfig {
            engine: Engine::Paper,
            ..TrackerConfig::default()
        };
        c.methods.standing_gyro_bias = false;
        c
    });
    eprintln!(
        "paper engine, median final error: all methods {all:.3} %, without ZUPT {no_zupt:.3} %, without the stance attitude and heading update {no_attitude:.3} %, without the swing drift correction {no_swing:.3} %, without calibration {no_calibration:.3} %"
    );
    assert!(all < no_zupt && all < no_attitude && all < no_swing && all < no_calibration);
    assert!(all < 0.3, "{all}");
}

#[test]
fn the_400_m_track_with_the_compass_holds_its_heading_and_position() {
    // the paper's engine (the filter's: `the_filter_holds_the_400_m_track_at_every_gait`)
    let s = sim("track", Gait::Walk, ErrorPreset::Mems, 1);
    let config = TrackerConfig {
        engine: Engine::Paper,
        calibration: calibration_for(ErrorPreset::Mems, 1),
        ..TrackerConfig::default()
    };
    let t = run(&s, config);
    let heading_err = final_heading_error_deg(&s, &t);
    let pos = absolute_final_error_pct(&s, &t);
    eprintln!(
        "400 m track: final heading error {heading_err:.2} deg, final position error {pos:.3} %"
    );
    assert!(heading_err <= 2.0, "{heading_err}");
    assert!(pos <= 1.0, "{pos}");
}

/// Issue 8: the 400 m track with MEMS sensors and a calibrated compass, every gait and
/// three devices, by the filter engine: final heading within 1 degree, position within
/// 0.5 % of the distance.
#[test]
fn the_filter_holds_the_400_m_track_at_every_gait() {
    let mut worst: (f64, f64) = (0.0, 0.0);
    for seed in [1, 2, 3] {
        let config = TrackerConfig {
            engine: Engine::Ekf,
            calibration: calibration_for(ErrorPreset::Mems, seed),
            ..TrackerConfig::default()
        };
        for gait in [Gait::Walk, Gait::Fast, Gait::Run, Gait::Shuffle] {
            let s = sim("track", gait, ErrorPreset::Mems, seed);
            let t = run(&s, config);
            let heading_err = final_heading_error_deg(&s, &t);
            let pos = absolute_final_error_pct(&s, &t);
            eprintln!(
                "ekf 400 m track, {gait:?}, seed {seed}: heading {heading_err:.2} deg, position {pos:.3} %"
            );
            worst = (worst.0.max(heading_err), worst.1.max(pos));
        }
    }
    eprintln!("worst: {:.2} deg, {:.3} %", worst.0, worst.1);
    assert!(worst.0 <= BOUND_TRACK_HEADING_DEG, "{worst:?}");
    assert!(worst.1 <= BOUND_TRACK_POSITION_PCT, "{worst:?}");
}

/// Measured worst over the twelve walks above, 0.22 deg and 0.218 % (see
/// `docs/accuracy.md`), plus a tenth or so; the targets are 1 deg and 0.5 %.
const BOUND_TRACK_HEADING_DEG: f64 = 0.25;
const BOUND_TRACK_POSITION_PCT: f64 = 0.24;

/// Building heading assumes corridors: round an athletics track's long curves (MEMS
/// sensors, no compass) it must cost next to nothing. Measured: 0.145, 0.456 and 0.188 %
/// with it, 0.398, 2.848 and 1.122 % without (its straights are corridors too).
#[test]
fn building_heading_leaves_a_curved_walk_alone() {
    for seed in [1, 2, 3] {
        let mut config = TrackerConfig {
            engine: Engine::Ekf,
            calibration: calibration_for(ErrorPreset::Mems, seed),
            ..TrackerConfig::default()
        };
        config.heading.use_magnetometer = false;
        let s = sim("track", Gait::Walk, ErrorPreset::Mems, seed);
        let with = aligned_final_error_pct(&s, &run(&s, config));
        config.building.enabled = false;
        let without = aligned_final_error_pct(&s, &run(&s, config));
        eprintln!(
            "400 m track, seed {seed}: {with:.3} % with building heading, {without:.3} % without"
        );
        assert!(
            with <= without + 0.05,
            "seed {seed}: {with} against {without}"
        );
    }
}

#[test]
fn the_filter_engines_ablation_on_mems_sensors() {
    let without = |f: fn(&mut TrackerConfig)| calibrated_median(Engine::Ekf, f);
    let all = without(|_| {});
    let no_zupt = without(|c| c.methods.zero_velocity_update = false);
    let no_tilt = without(|c| c.filter.tilt_update = false);
    let no_smoothing = without(|c| c.filter.smoothing = false);
    let no_compass = without(|c| c.heading.use_magnetometer = false);
    let no_calibration = mems_median(|_| TrackerConfig {
        engine: Engine::Ekf,
        ..TrackerConfig::default()
    });
    eprintln!(
        "ekf engine, median final error: all {all:.3} %, without ZUPT {no_zupt:.3} %, without the tilt update {no_tilt:.3} %, without smoothing {no_smoothing:.3} %, without the compass {no_compass:.3} %, without calibration {no_calibration:.3} %"
    );
    // measured: 0.053 % with all, 8.469 without ZUPT, 0.261 without the compass, 0.298
    // without calibration; the tilt update and the smoothing change nothing measurable on
    // these walks (0.053 %), whose stances are still enough for the ZUPTs alone
    assert!(all < no_zupt && all < no_compass && all < no_calibration);
    assert!(all <= 0.06, "{all}");
    // the two that change nothing here still must not make things worse when switched on
    assert!(all <= no_tilt * 1.05 && all <= no_smoothing * 1.05);
}

#[test]
fn a_disturbed_field_on_the_track_is_gated_out() {
    let clean = sim("track", Gait::Walk, ErrorPreset::Mems, 1);
    let cal = calibration_for(ErrorPreset::Mems, 1);
    let base = absolute_final_error_pct(
        &clean,
        &run(
            &clean,
            TrackerConfig {
                calibration: cal,
                ..TrackerConfig::default()
            },
        ),
    );
    // a steel-framed room on the first straight: the field turned 40 degrees and doubled
    let mut config = SimConfig::new(Gait::Walk.params(), ErrorPreset::Mems);
    config.disturbances.push(Disturbance {
        north_m: 40.0,
        east_m: 0.0,
        radius_m: 12.0,
        edge_m: 2.0,
        angle_deg: 40.0,
        strength: 1.6,
    });
    let disturbed = simulate(&WalkPath::builtin("track").unwrap(), &config).unwrap();
    let t = run(
        &disturbed,
        TrackerConfig {
            calibration: cal,
            ..TrackerConfig::default()
        },
    );
    let err = absolute_final_error_pct(&disturbed, &t);
    let rejected = t
        .strides
        .iter()
        .filter(|s| s.flags.contains(strider_tracker::StrideFlags::MAG_REJECTED))
        .count();
    let heading_err = final_heading_error_deg(&disturbed, &t);
    eprintln!(
        "400 m track: {base:.3} % clean, {err:.3} % and {heading_err:.2} deg through a disturbed room ({rejected} strides refused the compass)"
    );
    assert!(rejected > 0);
    // within 1.5 times the clean bounds (1 %, 2 degrees), and near the clean run itself
    assert!(
        err <= 1.5 && heading_err <= 3.0,
        "{err} %, {heading_err} deg"
    );
    assert!(err <= 2.0 * base, "{err} vs {base}");
}

/// Heading error at the end (deg): direction of the last five strides against the truth's.
fn final_heading_error_deg(s: &Simulation, t: &Track) -> f64 {
    let fp = s.footprints();
    let n = fp.len();
    let truth = (fp[n - 1][1] - fp[n - 6][1]).atan2(fp[n - 1][0] - fp[n - 6][0]);
    let k = t.strides.len();
    let (a, b) = (t.strides[k - 6].position_m, t.strides[k - 1].position_m);
    let est = (b.y - a.y).atan2(b.x - a.x);
    strider_tracker::orientation::wrap_angle(est - truth)
        .abs()
        .to_degrees()
}

#[test]
fn turning_calibration_recovers_the_field_and_the_calibrated_walk_is_better() {
    let distorted = sim("calibration-turns", Gait::Walk, ErrorPreset::Mems, 4);
    let exact = sim("calibration-turns", Gait::Walk, ErrorPreset::None, 4);
    let cal = calibrate::fit(&samples(&distorted), 0.1, 1.0, &calibrate::Part::ALL).calibration;
    let (mut raw, mut fixed, mut n) = (0.0, 0.0, 0.0);
    for (d, e) in distorted.samples.iter().zip(&exact.samples) {
        let (m, truth) = (d.mag.unwrap(), e.mag.unwrap());
        raw += (m - truth).norm() / truth.norm();
        fixed += (cal.correct_mag(&m) - truth).norm() / truth.norm();
        n += 1.0;
    }
    let (raw, fixed) = (raw / n * 100.0, fixed / n * 100.0);
    eprintln!("field error: {raw:.2} % uncalibrated, {fixed:.2} % calibrated");
    assert!(fixed < 2.0, "{fixed}");
    assert!(fixed < raw / 3.0);
    // the walk: median over several devices of the error in the truth's own frame
    let (mut with, mut without) = (vec![], vec![]);
    for seed in 1..=4 {
        let walk = sim("square", Gait::Walk, ErrorPreset::Mems, seed);
        let c = TrackerConfig {
            calibration: calibration_for(ErrorPreset::Mems, seed),
            ..TrackerConfig::default()
        };
        with.push(absolute_final_error_pct(&walk, &run(&walk, c)));
        without.push(absolute_final_error_pct(
            &walk,
            &run(&walk, TrackerConfig::default()),
        ));
    }
    let (with, without) = (median(with), median(without));
    eprintln!("square: median {with:.3} % calibrated, {without:.3} % uncalibrated");
    assert!(with < without);
}

#[test]
fn every_stance_is_found_when_running_and_shuffling() {
    for gait in [Gait::Run, Gait::Shuffle, Gait::Fast, Gait::Walk] {
        for path in ["square", "j"] {
            let s = sim(path, gait, ErrorPreset::Mems, 2);
            let t = run(&s, TrackerConfig::default());
            // one stride per stance after the standing start (a turn on the spot is a stance too)
            assert_eq!(t.strides.len(), s.stances().len() - 1, "{path} {gait}");
        }
    }
}
