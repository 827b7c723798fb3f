//! `strider-agent simulate`: a simulated walk with exact truth, written as the IMU CSV that
//! `track` reads, a truth CSV and a sidecar JSON that `eval` scores like a real recording.

use anyhow::{Context, Result, bail};
use clap::Args;
use std::path::PathBuf;
use strider_sim::{Disturbance, ErrorPreset, Gait, SimConfig, WalkPath, simulate};

/// Simulate a foot-mounted IMU walking a path, with exact truth.
#[derive(Debug, Args)]
pub(crate) struct SimulateCmd {
    /// A built-in path (square, rectangle, j, track, stairs, figure8, calibration-turns) or a
    /// TOML/JSON path file.
    #[arg(long, default_value = "square", env = "STRIDER_SIM_PATH")]
    path: String,
    /// Gait: walk, fast, run or shuffle.
    #[arg(long, default_value = "walk", env = "STRIDER_SIM_GAIT")]
    gait: Gait,
    /// Sensor errors: none, tactical, mems or consumer.
    #[arg(long, default_value = "mems", env = "STRIDER_SIM_ERRORS")]
    errors: ErrorPreset,
    /// Seed of every random draw (same seed, same bytes).
    #[arg(long, default_value_t = 1, env = "STRIDER_SIM_SEED")]
    seed: u64,
    /// Sample rate (Hz).
    #[arg(long, default_value_t = 200.0, env = "STRIDER_SIM_RATE")]
    rate: f64,
    /// The IMU CSV to write.
    #[arg(short = 'o', long = "output", env = "STRIDER_SIM_OUTPUT")]
    output: PathBuf,
    /// The truth CSV to write (default: WALK_truth.csv next to the IMU CSV).
    #[arg(long, env = "STRIDER_SIM_TRUTH")]
    truth: Option<PathBuf>,
    /// The sidecar JSON to write (default: WALK.json next to the IMU CSV).
    #[arg(long, env = "STRIDER_SIM_SIDECAR")]
    sidecar: Option<PathBuf>,
    /// Simulate a device without a magnetometer (no mx,my,mz columns).
    #[arg(long, env = "STRIDER_SIM_NO_MAGNETOMETER")]
    no_magnetometer: bool,
    /// Nominal stride length, one footprint of the instrumented foot to the next (m).
    #[arg(long, env = "STRIDER_SIM_STRIDE_LENGTH")]
    stride_length: Option<f64>,
    /// Cadence, steps of both feet per minute.
    #[arg(long, env = "STRIDER_SIM_CADENCE")]
    cadence: Option<f64>,
    /// Nose-up tilt of the sensor on the foot (degrees).
    #[arg(
        long,
        default_value_t = 0.0,
        allow_negative_numbers = true,
        env = "STRIDER_SIM_MOUNT_TILT"
    )]
    mount_tilt: f64,
    /// Yaw of the sensor's x axis from the foot's forward direction, clockwise (degrees).
    #[arg(
        long,
        default_value_t = 0.0,
        allow_negative_numbers = true,
        env = "STRIDER_SIM_MOUNT_YAW"
    )]
    mount_yaw: f64,
    /// Magnitude of gravity (m/s^2).
    #[arg(long, default_value_t = 9.80665, env = "STRIDER_SIM_GRAVITY")]
    gravity: f64,
    /// Strength of the Earth's field (Gauss).
    #[arg(long, default_value_t = 0.5, env = "STRIDER_SIM_FIELD")]
    field: f64,
    /// Inclination (dip) of the Earth's field, positive down (degrees).
    #[arg(
        long,
        default_value_t = 60.0,
        allow_negative_numbers = true,
        env = "STRIDER_SIM_INCLINATION"
    )]
    inclination: f64,
    /// Declination, magnetic north east of true north (degrees).
    #[arg(
        long,
        default_value_t = 0.0,
        allow_negative_numbers = true,
        env = "STRIDER_SIM_DECLINATION"
    )]
    declination: f64,
    /// A disturbed region: NORTH,EAST,RADIUS,ANGLE,STRENGTH (m, m, m, degrees clockwise,
    /// factor on the field); repeat for more.
    #[arg(long, value_name = "N,E,R,DEG,FACTOR", allow_negative_numbers = true)]
    disturbance: Vec<String>,
}

fn parse_disturbance(text: &str) -> Result<Disturbance> {
    let v: Vec<f64> = text
        .split(',')
        .map(|f| f.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| {
            format!("--disturbance `{text}`: expected five numbers N,E,R,DEG,FACTOR")
        })?;
    let [north_m, east_m, radius_m, angle_deg, strength] = v[..] else {
        bail!(
            "--disturbance `{text}`: expected five numbers N,E,R,DEG,FACTOR, got {}",
            v.len()
        );
    };
    Ok(Disturbance {
        north_m,
        east_m,
        radius_m,
        edge_m: 1.0,
        angle_deg,
        strength,
    })
}

/// `dir/stem{suffix}` next to `file`.
fn beside(file: &std::path::Path, suffix: &str) -> PathBuf {
    let stem = file
        .file_stem()
        .map_or_else(|| "walk".into(), |s| s.to_string_lossy().into_owned());
    file.with_file_name(format!("{stem}{suffix}"))
}

/// Runs `simulate`: builds the walk, writes the three files, prints a one-line summary.
pub(crate) fn run(cmd: &SimulateCmd) -> Result<()> {
    let path = WalkPath::resolve(&cmd.path)?;
    let mut gait = cmd.gait.params();
    if let Some(l) = cmd.stride_length {
        gait.stride_length_m = l;
    }
    if let Some(c) = cmd.cadence {
        gait.cadence_steps_per_min = c;
    }
    let mut config = SimConfig::new(gait, cmd.errors);
    config.seed = cmd.seed;
    config.rate_hz = cmd.rate;
    config.magnetometer = !cmd.no_magnetometer;
    config.mount.tilt_deg = cmd.mount_tilt;
    config.mount.yaw_deg = cmd.mount_yaw;
    config.gravity_m_s2 = cmd.gravity;
    config.field.strength_gauss = cmd.field;
    config.field.inclination_deg = cmd.inclination;
    config.field.declination_deg = cmd.declination;
    config.disturbances = cmd
        .disturbance
        .iter()
        .map(|d| parse_disturbance(d))
        .collect::<Result<_>>()?;
    let sim = simulate(&path, &config)
        .with_context(|| format!("cannot simulate path `{}`", path.name))?;
    let truth = cmd
        .truth
        .clone()
        .unwrap_or_else(|| beside(&cmd.output, "_truth.csv"));
    let sidecar = cmd
        .sidecar
        .clone()
        .unwrap_or_else(|| beside(&cmd.output, ".json"));
    sim.write_files(&cmd.output, &truth, &sidecar)?;
    eprintln!(
        "simulated {} ({}, errors {}, seed {}): {} samples at {} Hz, {:.1} s, {} strides, {:.2} m; wrote {}, {}, {}",
        path.name,
        cmd.gait,
        cmd.errors,
        cmd.seed,
        sim.samples.len(),
        cmd.rate,
        sim.duration_s(),
        sim.stride_count(),
        sim.path_length_m(),
        cmd.output.display(),
        truth.display(),
        sidecar.display()
    );
    Ok(())
}
