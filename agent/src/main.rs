//! `strider-agent`: the responder's agent. Offline commands: `track` turns a recording into
//! strides, `calibrate` fits sensor corrections, `eval` scores recordings against truth.

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use std::io::{IsTerminal, Read, Write};
use std::path::{Path, PathBuf};
use strider_agent::input::{AccelUnit, GyroUnit, InputError, SampleReader, Units};
use strider_agent::track::TrackError;
use strider_agent::{eval, input, output, track};
use strider_tracker::{Calibration, StanceMetric, TrackerConfig};

/// Strider's agent: foot-mounted IMU tracking for responders.
#[derive(Debug, Parser)]
#[command(name = "strider-agent", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Track a recording: one row per stance, the standing start first.
    Track(TrackCmd),
    /// Fit a calibration (gyro and accelerometer biases, hard and soft iron) from a recording.
    Calibrate(CalibrateCmd),
    /// Track every recording in a folder that has a sidecar JSON and print a markdown table of scores.
    Eval(EvalCmd),
    /// Simulate one of the paper's walks with MEMS errors, track it and compare with the truth.
    Demo(strider_agent::demo::DemoCmd),
    /// Simulate a walk: an IMU CSV with exact truth and a sidecar that `eval` scores.
    Simulate(strider_agent::simulate::SimulateCmd),
}

/// Input units.
#[derive(Debug, Args)]
struct UnitArgs {
    /// Unit of the accelerometer columns.
    #[arg(long, value_enum, default_value = "m/s2", env = "STRIDER_ACCEL_UNIT")]
    accel_unit: AccelUnit,
    /// Unit of the gyroscope columns.
    #[arg(long, value_enum, default_value = "rad/s", env = "STRIDER_GYRO_UNIT")]
    gyro_unit: GyroUnit,
}

impl UnitArgs {
    fn units(&self) -> Units {
        Units {
            accel: self.accel_unit,
            gyro: self.gyro_unit,
        }
    }
}

/// How stances are detected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum MetricArg {
    /// The norm of the angular rate.
    Norm,
    /// The rate about the foot's pitch axis, found from the data (the paper's method).
    Pitch,
    /// The rate about the body x axis.
    X,
    /// The rate about the body y axis (the paper's mount).
    Y,
    /// The rate about the body z axis.
    Z,
}

/// The tracker's settings (defaults work on every recording in ../shared/data).
#[derive(Debug, Args)]
struct TrackerArgs {
    /// Calibration file written by `strider-agent calibrate`.
    #[arg(long, env = "STRIDER_CALIBRATION")]
    calibration: Option<PathBuf>,
    /// Magnetic declination (degrees, east positive).
    #[arg(
        long,
        default_value_t = 0.0,
        allow_negative_numbers = true,
        env = "STRIDER_DECLINATION"
    )]
    declination: f64,
    /// Ignore the magnetometer: heading from the gyroscope alone.
    #[arg(long, env = "STRIDER_NO_MAGNETOMETER")]
    no_magnetometer: bool,
    /// Stance detector.
    #[arg(long, value_enum, env = "STRIDER_STANCE_METRIC")]
    stance_metric: Option<MetricArg>,
    /// Stance threshold on the angular rate (rad/s).
    #[arg(long, env = "STRIDER_STANCE_THRESHOLD")]
    stance_threshold: Option<f64>,
    /// Minimum stance duration (s).
    #[arg(long, env = "STRIDER_MIN_STANCE")]
    min_stance: Option<f64>,
    /// Fraction of a stance's compass heading error corrected there (1 = the paper's reset).
    #[arg(long, env = "STRIDER_HEADING_GAIN")]
    heading_gain: Option<f64>,
    /// Compass gate: largest disagreement with the gyro's heading that is accepted (degrees).
    #[arg(long, env = "STRIDER_MAG_GATE")]
    mag_gate: Option<f64>,
    /// Compass gate: largest deviation of the field's strength from the reference (fraction).
    #[arg(long)]
    mag_strength_tolerance: Option<f64>,
    /// Compass gate: largest deviation of the field's dip from the reference (degrees).
    #[arg(long)]
    mag_dip_tolerance: Option<f64>,
    /// In stance, rates within this margin of the stance's least count as still (rad/s).
    #[arg(long, hide = true)]
    still_margin: Option<f64>,
    /// Switch off the zero-velocity update (ablation).
    #[arg(long)]
    no_zupt: bool,
    /// Switch off the attitude reset in stance (ablation).
    #[arg(long)]
    no_attitude_update: bool,
    /// Switch off the swing's acceleration de-drift (ablation).
    #[arg(long)]
    no_swing_accel: bool,
    /// Switch on the swing's gyro-bias correction (the paper's III-D; off by default).
    #[arg(long)]
    swing_gyro: bool,
    /// Do not estimate the gyro bias at the standing start (ablation).
    #[arg(long)]
    no_standing_bias: bool,
    /// Do not track the gyro bias across strides (ablation).
    #[arg(long)]
    no_bias_tracking: bool,
}

impl TrackerArgs {
    fn config(&self) -> Result<TrackerConfig> {
        let mut c = TrackerConfig::default();
        if let Some(path) = &self.calibration {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read the calibration file {}", path.display()))?;
            c.calibration = serde_json::from_str::<Calibration>(&text)
                .with_context(|| format!("{} is not a calibration file", path.display()))?;
        }
        c.heading.declination_rad = self.declination.to_radians();
        c.heading.use_magnetometer = !self.no_magnetometer;
        if let Some(m) = self.stance_metric {
            c.stance.metric = match m {
                MetricArg::Norm => StanceMetric::GyroNorm,
                MetricArg::Pitch => StanceMetric::PitchAxisAuto,
                MetricArg::X => StanceMetric::PitchAxis(nalgebra::Vector3::x()),
                MetricArg::Y => StanceMetric::PitchAxis(nalgebra::Vector3::y()),
                MetricArg::Z => StanceMetric::PitchAxis(nalgebra::Vector3::z()),
            };
        }
        if let Some(t) = self.stance_threshold {
            anyhow::ensure!(t > 0.0, "--stance-threshold must be positive (rad/s)");
            c.stance.threshold_rad_s = t;
        }
        if let Some(t) = self.min_stance {
            anyhow::ensure!(t > 0.0, "--min-stance must be positive (s)");
            c.stance.min_stance_s = t;
        }
        if let Some(g) = self.heading_gain {
            anyhow::ensure!(
                (0.0..=1.0).contains(&g),
                "--heading-gain must be between 0 and 1"
            );
            c.heading.gain = g;
        }
        if let Some(g) = self.mag_gate {
            c.heading.max_innovation_rad = g.to_radians();
        }
        if let Some(t) = self.mag_strength_tolerance {
            c.heading.max_strength_deviation = t;
        }
        if let Some(t) = self.mag_dip_tolerance {
            c.heading.max_dip_deviation_rad = t.to_radians();
        }
        if let Some(m) = self.still_margin {
            c.still_margin_rad_s = m;
        }
        c.methods.zero_velocity_update = !self.no_zupt;
        c.methods.attitude_update = !self.no_attitude_update;
        c.methods.swing_accel_correction = !self.no_swing_accel;
        c.methods.swing_gyro_correction = self.swing_gyro;
        c.methods.standing_gyro_bias = !self.no_standing_bias;
        c.methods.gyro_bias_tracking = !self.no_bias_tracking;
        Ok(c)
    }
}

#[derive(Debug, Args)]
struct TrackCmd {
    /// IMU CSV (`t_s,ax,ay,az,gx,gy,gz[,mx,my,mz]`), or `-` for standard input.
    input: PathBuf,
    /// Where to write the track (default: standard output).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value = "csv")]
    format: output::Format,
    #[command(flatten)]
    units: UnitArgs,
    #[command(flatten)]
    tracker: TrackerArgs,
}

#[derive(Debug, Args)]
struct CalibrateCmd {
    /// IMU CSV of the sensor held still and turned (or any recording with still periods).
    input: PathBuf,
    /// Where to write the calibration JSON.
    #[arg(short, long)]
    output: PathBuf,
    /// Still periods: angular rate under this (rad/s).
    #[arg(long, default_value_t = 0.1)]
    still_threshold: f64,
    /// Still periods: at least this long (s).
    #[arg(long, default_value_t = 1.0)]
    still_min: f64,
    #[command(flatten)]
    units: UnitArgs,
}

#[derive(Debug, Args)]
struct EvalCmd {
    /// Folder of recordings with sidecar JSONs (for example ../shared/data).
    dir: PathBuf,
    #[command(flatten)]
    tracker: TrackerArgs,
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Track(cmd) => run_track(&cmd),
        Command::Calibrate(cmd) => run_calibrate(&cmd),
        Command::Eval(cmd) => run_eval(&cmd),
        Command::Simulate(cmd) => strider_agent::simulate::run(&cmd),
        Command::Demo(cmd) => strider_agent::demo::run(&cmd),
    };
    if let Err(e) = result {
        eprintln!("strider-agent: error: {e:#}");
        let bad_input = e
            .chain()
            .any(|c| c.is::<InputError>() || c.is::<TrackError>());
        std::process::exit(if bad_input { 2 } else { 1 });
    }
}

fn open_input(path: &Path, progress: bool) -> Result<Box<dyn Read>> {
    if path == Path::new("-") {
        return Ok(Box::new(std::io::stdin().lock()));
    }
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let len = file.metadata().map(|m| m.len()).unwrap_or(0);
    // a bar only where someone watches, and only for inputs that take a moment
    if progress && std::io::stderr().is_terminal() && len > 8 << 20 {
        let bar = indicatif::ProgressBar::new(len).with_style(
            indicatif::ProgressStyle::with_template("{bar:40} {bytes}/{total_bytes} {eta} left")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        return Ok(Box::new(bar.wrap_read(file)));
    }
    Ok(Box::new(std::io::BufReader::with_capacity(1 << 16, file)))
}

fn run_track(cmd: &TrackCmd) -> Result<()> {
    let config = cmd.tracker.config()?;
    let reader = SampleReader::new(open_input(&cmd.input, true)?, cmd.units.units())
        .with_context(|| format!("{}", cmd.input.display()))?;
    let track = track::track(reader, config).with_context(|| format!("{}", cmd.input.display()))?;
    let north = if config.heading.use_magnetometer && track.standing.field.is_some() {
        strider_tracker::NorthReference::True
    } else {
        strider_tracker::NorthReference::InitialHeading
    };
    let mut out: Box<dyn Write> = match &cmd.output {
        Some(p) => Box::new(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?,
        )),
        None => Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
    };
    output::write(&track, north, cmd.format, &mut out).context("cannot write the track")?;
    out.flush().context("cannot write the track")?;
    eprintln!(
        "{} strides, {:.2} m, {:.1} s ({} samples)",
        track.strides.len(),
        track.distance_m(),
        track.duration_s,
        track.samples
    );
    Ok(())
}

fn run_calibrate(cmd: &CalibrateCmd) -> Result<()> {
    let samples = input::read_all(open_input(&cmd.input, false)?, cmd.units.units())
        .with_context(|| format!("{}", cmd.input.display()))?;
    let fitted = strider_agent::calibrate::fit(&samples, cmd.still_threshold, cmd.still_min);
    anyhow::ensure!(
        fitted.anything,
        "nothing to calibrate in {}: no still period of {} s and no turning magnetometer",
        cmd.input.display(),
        cmd.still_min
    );
    let cal = fitted.calibration;
    let json = serde_json::to_string_pretty(&cal)?;
    std::fs::write(&cmd.output, json + "\n")
        .with_context(|| format!("cannot write {}", cmd.output.display()))?;
    for line in fitted.report {
        eprintln!("{line}");
    }
    Ok(())
}

fn run_eval(cmd: &EvalCmd) -> Result<()> {
    let config = cmd.tracker.config()?;
    let recordings = eval::recordings(&cmd.dir)?;
    anyhow::ensure!(
        !recordings.is_empty(),
        "no recordings with sidecar JSONs in {}",
        cmd.dir.display()
    );
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "| recording | heading | strides | distance m | closure % | final error % | RMS error m | distance error % | truth stances found | final up m |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|---|---|")?;
    for rec in &recordings {
        let mut runs = vec![(
            config,
            if rec.has_magnetometer && config.heading.use_magnetometer {
                "magnetometer"
            } else {
                "gyroscope"
            },
        )];
        if rec.has_magnetometer && config.heading.use_magnetometer {
            let mut no_mag = config;
            no_mag.heading.use_magnetometer = false;
            runs.push((no_mag, "gyroscope"));
        }
        for (c, heading) in runs {
            let file = std::fs::File::open(&rec.csv)
                .with_context(|| format!("cannot open {}", rec.csv.display()))?;
            let reader = SampleReader::new(std::io::BufReader::new(file), Units::default())
                .with_context(|| format!("{}", rec.csv.display()))?;
            let t = track::track(reader, c).with_context(|| format!("{}", rec.csv.display()))?;
            let s = eval::score(&t, rec);
            writeln!(out, "{}", eval_row(&rec.name, heading, &s))?;
        }
    }
    Ok(())
}

fn eval_row(name: &str, heading: &str, s: &eval::Score) -> String {
    let opt = |v: Option<f64>, digits: usize| v.map_or(String::new(), |x| format!("{x:.digits$}"));
    let found = s
        .truth_found
        .map_or(String::new(), |(a, b)| format!("{a}/{b}"));
    format!(
        "| {name} | {heading} | {} | {:.2} | {} | {} | {} | {} | {found} | {:.2} |",
        s.strides,
        s.distance_m,
        opt(s.closure_pct, 3),
        opt(s.final_error_pct, 3),
        opt(s.rms_m, 3),
        opt(s.distance_error_pct, 2),
        s.final_up_m
    )
}
