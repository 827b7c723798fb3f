//! Golden checks of the simulator against hand-checkable physics and its own truth.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use strider_sim::{
    BUILTIN_PATHS, Disturbance, ErrorPreset, Gait, GaitPhase, SimConfig, Simulation, WalkPath,
    simulate,
};

const G: f64 = 9.80665;

fn run(path: &str, gait: Gait, errors: ErrorPreset, rate_hz: f64, seed: u64) -> Simulation {
    let mut config = SimConfig::new(gait.params(), errors);
    config.rate_hz = rate_hz;
    config.seed = seed;
    simulate(&WalkPath::builtin(path).unwrap(), &config).unwrap()
}

fn csv_bytes(sim: &Simulation) -> (Vec<u8>, Vec<u8>) {
    let (mut imu, mut truth) = (vec![], vec![]);
    sim.write_imu_csv(&mut imu).unwrap();
    sim.write_truth_csv(&mut truth).unwrap();
    (imu, truth)
}

#[test]
fn the_same_seed_gives_the_same_bytes_and_another_seed_does_not() {
    let a = csv_bytes(&run("square", Gait::Walk, ErrorPreset::Mems, 100.0, 42));
    let b = csv_bytes(&run("square", Gait::Walk, ErrorPreset::Mems, 100.0, 42));
    let c = csv_bytes(&run("square", Gait::Walk, ErrorPreset::Mems, 100.0, 43));
    assert!(a == b, "same seed, different bytes");
    assert!(a.0 != c.0, "another seed, same IMU bytes");
    assert!(a.1 == c.1, "the truth does not depend on the seed");
}

#[test]
fn built_in_paths_have_their_designed_lengths() {
    let expect = [
        ("square", 60.0, 1e-9),
        ("rectangle", 63.0, 1e-9),
        // 40 + 36 + a 90-degree arc of radius 4 (as chords) + 10 + 4 + 12.
        ("j", 102.0 + 2.0 * std::f64::consts::PI, 0.05),
        // A 400 m lane walked as chords of about 1.4 m on the bends.
        ("track", 400.0, 0.02),
        ("figure8", 20.0 * std::f64::consts::PI, 0.3),
    ];
    for (name, length, tol) in expect {
        let sim = run(name, Gait::Walk, ErrorPreset::None, 100.0, 1);
        let got = sim.path_length_m();
        assert!(
            (got - length).abs() <= tol,
            "{name}: {got} m, expected {length}"
        );
        assert!(sim.closed_loop() == (name != "j"), "{name}");
    }
    let stairs = run("stairs", Gait::Walk, ErrorPreset::None, 100.0, 1);
    let top = stairs.footprints().last().copied().unwrap();
    assert!((top[2] - 9.0).abs() < 1e-9, "three floors of 3 m: {top:?}");
}

#[test]
fn the_stance_count_is_the_designed_number() {
    // Square: 11 strides a side; the standing start is a stance too.
    let sim = run("square", Gait::Walk, ErrorPreset::None, 100.0, 1);
    assert_eq!(sim.stride_count(), 44);
    assert_eq!(sim.stances().len(), 45);
    // J: a turn on the spot adds a stance at the same footprint.
    let j = run("j", Gait::Walk, ErrorPreset::None, 100.0, 1);
    assert_eq!(j.stances().len(), j.stride_count() + 2);
    // Every stance is one unbroken run of `stance` rows in the truth.
    for gait in Gait::ALL {
        let sim = run("square", gait, ErrorPreset::None, 200.0, 1);
        let runs = sim
            .truth
            .windows(2)
            .filter(|w| w[0].phase == GaitPhase::Swing && w[1].phase == GaitPhase::Stance)
            .count()
            + 1;
        assert_eq!(runs, sim.stances().len(), "{gait}");
    }
}

#[test]
fn standing_starts_and_ends_last_at_least_two_seconds() {
    for name in BUILTIN_PATHS {
        let sim = run(name, Gait::Run, ErrorPreset::None, 100.0, 1);
        let st = sim.stances();
        let (first, last) = (st[0], st[st.len() - 1]);
        assert!(
            first.start_s == 0.0 && first.end_s >= 2.0,
            "{name}: {first:?}"
        );
        assert!(last.end_s - last.start_s >= 2.0, "{name}: {last:?}");
    }
}

#[test]
fn at_rest_the_accelerometer_reads_gravity_and_the_gyro_nothing() {
    let sim = run("square", Gait::Walk, ErrorPreset::None, 200.0, 1);
    let mut stance_rows = 0;
    for (s, t) in sim.samples.iter().zip(&sim.truth) {
        if t.phase == GaitPhase::Stance {
            stance_rows += 1;
            assert!((s.accel.norm() - G).abs() < 1e-12, "{}", s.accel);
            assert!((s.accel.z - G).abs() < 1e-12, "flat mount: +g on z");
            assert!(s.gyro.norm() == 0.0, "stance must be exactly still");
        }
    }
    assert!(stance_rows > 2000);
}

#[test]
fn a_walk_reaches_the_rates_and_forces_of_the_papers_figures() {
    let sim = run("figure8", Gait::Walk, ErrorPreset::None, 200.0, 1);
    let peak_rate = sim
        .samples
        .iter()
        .map(|s| s.gyro.y.abs())
        .fold(0.0, f64::max);
    let peak_f = sim
        .samples
        .iter()
        .map(|s| s.accel.norm())
        .fold(0.0, f64::max);
    // Figs. 3-4: a few hundred degrees per second about the pitch axis, several g.
    assert!(
        (250f64.to_radians()..600f64.to_radians()).contains(&peak_rate),
        "{peak_rate}"
    );
    assert!((2.0 * G..6.0 * G).contains(&peak_f), "{peak_f}");
    // Shuffling still swings well above a 0.6 rad/s stance threshold.
    let shuffle = run("square", Gait::Shuffle, ErrorPreset::None, 200.0, 1);
    let peak = shuffle
        .samples
        .iter()
        .map(|s| s.gyro.norm())
        .fold(0.0, f64::max);
    assert!(peak > 1.2, "{peak}");
}

/// Integrates the simulator's own readings with RK4 from the true initial state, using
/// sample pairs: with readings at `rate_hz`, the step is two samples and the middle sample
/// is RK4's midpoint. Returns the largest position error against the truth (m).
fn dead_reckon(sim: &Simulation) -> f64 {
    let k0 = sim.walk.kinematics(0.0);
    let body_to_nav = k0.attitude * sim.config.mount.body_to_foot();
    let mut q = UnitQuaternion::from_rotation_matrix(&body_to_nav).into_inner();
    let mut v = Vector3::zeros();
    let mut p = k0.position_ned;
    let g = Vector3::new(0.0, 0.0, sim.config.gravity_m_s2);
    let h = 2.0 / sim.config.rate_hz;
    type State = (Quaternion<f64>, Vector3<f64>, Vector3<f64>);
    let deriv = |(q, v, _): &State, f: &Vector3<f64>, w: &Vector3<f64>| -> State {
        let dq = q * Quaternion::from_parts(0.0, *w) * 0.5;
        let r = UnitQuaternion::new_normalize(*q);
        (dq, r * f + g, *v)
    };
    let mut worst: f64 = 0.0;
    let s = &sim.samples;
    for i in (0..s.len() - 2).step_by(2) {
        let (a, m, b) = (&s[i], &s[i + 1], &s[i + 2]);
        let y: State = (q, v, p);
        let k1 = deriv(&y, &a.accel, &a.gyro);
        let add = |y: &State, k: &State, c: f64| (y.0 + k.0 * c, y.1 + k.1 * c, y.2 + k.2 * c);
        let k2 = deriv(&add(&y, &k1, h / 2.0), &m.accel, &m.gyro);
        let k3 = deriv(&add(&y, &k2, h / 2.0), &m.accel, &m.gyro);
        let k4 = deriv(&add(&y, &k3, h), &b.accel, &b.gyro);
        q = (q + (k1.0 + k2.0 * 2.0 + k3.0 * 2.0 + k4.0) * (h / 6.0)).normalize();
        v += (k1.1 + k2.1 * 2.0 + k3.1 * 2.0 + k4.1) * (h / 6.0);
        p += (k1.2 + k2.2 * 2.0 + k3.2 * 2.0 + k4.2) * (h / 6.0);
        let truth = sim.truth[i + 2].position_neu;
        worst = worst.max((Vector3::new(p.x, p.y, -p.z) - truth).norm());
    }
    worst
}

#[test]
fn integrating_its_own_readings_reproduces_the_truth_to_well_under_a_millimetre() {
    // Square at 1 kHz (RK4 steps of 2 ms), the sensor tilted and turned on the foot.
    let mut config = SimConfig::new(Gait::Walk.params(), ErrorPreset::None);
    config.rate_hz = 1000.0;
    config.mount.tilt_deg = 20.0;
    config.mount.roll_deg = -5.0;
    config.mount.yaw_deg = 10.0;
    let sim = simulate(&WalkPath::builtin("square").unwrap(), &config).unwrap();
    let err = dead_reckon(&sim);
    eprintln!("square: {err:e} m");
    assert!(err < 5e-5, "square: {err} m");
    // Stairs with turns on landings, and a run with a turn on the spot, at 500 Hz.
    for (path, gait) in [("stairs", Gait::Walk), ("j", Gait::Run)] {
        let sim = run(path, gait, ErrorPreset::None, 500.0, 1);
        let err = dead_reckon(&sim);
        eprintln!("{path}: {err:e} m");
        assert!(err < 1e-3, "{path}: {err} m");
    }
}

#[test]
fn calibration_turns_hold_six_orientations_and_cover_the_sphere() {
    let sim = run("calibration-turns", Gait::Walk, ErrorPreset::None, 100.0, 1);
    assert!(sim.path_length_m() < 1e-12);
    let mut ups: Vec<Vector3<f64>> = vec![];
    for (s, t) in sim.samples.iter().zip(&sim.truth) {
        if t.phase == GaitPhase::Stance {
            let up = s.accel.normalize();
            if ups.iter().all(|u| u.dot(&up) < 0.9) {
                ups.push(up);
            }
        }
    }
    assert!(ups.len() >= 6, "{} still orientations", ups.len());
    // Gravity seen in all eight octants of the body frame.
    let mut octants = [false; 8];
    for s in &sim.samples {
        let a = s.accel;
        octants[usize::from(a.x > 0.0) + 2 * usize::from(a.y > 0.0) + 4 * usize::from(a.z > 0.0)] =
            true;
    }
    assert!(octants.iter().all(|o| *o), "{octants:?}");
}

#[test]
fn the_magnetometer_points_to_true_north_and_bends_in_a_disturbance() {
    let path = WalkPath::builtin("square").unwrap();
    let mut config = SimConfig::new(Gait::Walk.params(), ErrorPreset::None);
    let sim = simulate(&path, &config).unwrap();
    let m0 = sim.samples[0].mag.unwrap();
    // Facing north on a flat foot: field forward and down (body z is up).
    assert!(m0.x > 0.2 && m0.y.abs() < 1e-12 && m0.z < -0.4, "{m0}");
    config.disturbances.push(Disturbance {
        north_m: 0.0,
        east_m: 0.0,
        radius_m: 1.0,
        edge_m: 1.0,
        angle_deg: 45.0,
        strength: 1.5,
    });
    let bent = simulate(&path, &config).unwrap().samples[0].mag.unwrap();
    assert!(
        (bent.norm() - 0.75).abs() < 1e-9 && bent.y.abs() > 0.1,
        "{bent}"
    );
}

#[test]
fn without_a_magnetometer_there_are_no_mag_columns() {
    let mut config = SimConfig::new(Gait::Walk.params(), ErrorPreset::Mems);
    config.magnetometer = false;
    let sim = simulate(&WalkPath::builtin("square").unwrap(), &config).unwrap();
    let (imu, truth) = csv_bytes(&sim);
    let imu = String::from_utf8(imu).unwrap();
    assert!(imu.starts_with("t_s,ax,ay,az,gx,gy,gz\n"));
    let truth = String::from_utf8(truth).unwrap();
    assert!(truth.starts_with("t_s,north_m,east_m,up_m,heading_deg,phase\n0.000000,0.000000,"));
    let json = serde_json::to_value(sim.sidecar("w.csv", "t.csv")).unwrap();
    assert_eq!(json["has_magnetometer"], false);
    assert_eq!(json["truth_file"], "t.csv");
    assert_eq!(json["ground_truth"]["type"], "simulated (exact)");
    assert_eq!(json["ground_truth"]["closed_loop"], true);
    assert_eq!(json["errors"], "mems");
    assert_eq!(json["seed"], 1);
    assert_eq!(json["gait"], "walk");
    assert!(
        json["sim_version"]
            .as_str()
            .unwrap()
            .starts_with("strider-sim ")
    );
    assert!(json["ground_truth"]["path_length_m"].as_f64().unwrap() > 59.9);
}

#[test]
fn mems_errors_stay_within_their_figures() {
    let sim = run("square", Gait::Walk, ErrorPreset::Mems, 200.0, 3);
    let d = &sim.device;
    assert!(d.gyro.bias.amax() <= 0.005 && d.accel.bias.amax() <= 0.05);
    assert!(d.gyro.bias.amax() > 0.0);
    // Stance readings scatter about the true ones by the white noise (0.0049 rad/s at 200 Hz).
    let still: Vec<_> = sim
        .samples
        .iter()
        .zip(&sim.truth)
        .filter(|(_, t)| t.phase == GaitPhase::Stance)
        .map(|(s, _)| s.gyro.x - d.gyro.bias.x)
        .collect();
    let sd = (still.iter().map(|x| x * x).sum::<f64>() / still.len() as f64).sqrt();
    assert!((0.004..0.007).contains(&sd), "{sd}");
    // Timestamps jitter but never go backwards.
    assert!(sim.samples.windows(2).all(|w| w[1].t_s > w[0].t_s));
}

#[test]
fn the_example_corridor_file_simulates() {
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/corridor.toml");
    let path = WalkPath::from_file(&file).unwrap();
    let sim = simulate(
        &path,
        &SimConfig::new(Gait::Fast.params(), ErrorPreset::None),
    )
    .unwrap();
    assert!(sim.path_length_m() > 20.0);
    assert!(!path.disturbances.is_empty());
}
