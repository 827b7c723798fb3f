//! `strider-agent`: the responder's agent. Offline commands: `track` turns a recording into
//! strides, `calibrate` fits sensor corrections, `eval` scores recordings against truth.
//! Live: `run` tracks a file, stdin, a serial IMU or a simulated walk and uploads the
//! strides to the server through an outbox on disk.

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use std::io::{IsTerminal, Read, Write};
use std::path::{Path, PathBuf};
use strider_agent::input::{AccelUnit, GyroUnit, InputError, SampleReader, Units};
use strider_agent::track::TrackError;
use strider_agent::{eval, input, output, track};
use strider_tracker::{Calibration, Engine, StanceMetric, TrackerConfig};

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
    /// Print the tracker's settings as JSON: the defaults, with any of the flags applied.
    Config(ConfigCmd),
    /// Simulate one of the paper's walks with MEMS errors, track it and compare with the truth.
    Demo(strider_agent::demo::DemoCmd),
    /// Simulate a walk: an IMU CSV with exact truth and a sidecar that `eval` scores.
    Simulate(strider_agent::simulate::SimulateCmd),
    /// Track live (a file replayed, stdin, a serial IMU or a simulated walk) and upload
    /// every stride to the server, through an outbox on disk.
    Run(Box<RunCmd>),
}

/// Exit status of `run` when the server refuses the token.
const EXIT_REFUSED: i32 = 3;
/// Exit status of `run` when the server stayed unreachable for `--give-up-after`.
const EXIT_UNREACHABLE: i32 = 4;

#[derive(Debug, Args)]
struct RunCmd {
    /// The server's base URL, such as http://127.0.0.1:8080.
    #[arg(long, env = "STRIDER_SERVER")]
    server: String,
    /// The agent's bearer token (`strider-server token create --role agent --responder NAME`).
    #[arg(long, env = "STRIDER_TOKEN", hide_env_values = true)]
    token: String,
    /// The responder this agent tracks (the token's).
    #[arg(long, env = "STRIDER_RESPONDER")]
    responder: strider_protocol::ResponderName,
    /// The building entrance (by name, as the commander set it) the responder goes in at:
    /// the session starts there. Without it a session starts where the last one ended.
    #[arg(long, env = "STRIDER_ENTRANCE")]
    entrance: Option<String>,
    /// Samples: a CSV file, `-` for stdin, `serial:DEVICE` (for example
    /// serial:/dev/ttyUSB0) or `sim:PATH` (a simulated walk: square, rectangle, j, figure8, ...).
    #[arg(long, env = "STRIDER_SOURCE")]
    source: strider_agent::run::source::Source,
    /// Replay speed of files and simulations: 1 = real time, 10 = ten times faster, max.
    #[arg(long, default_value = "1", env = "STRIDER_SPEED")]
    speed: strider_agent::run::source::Speed,
    /// Baud rate of a serial source.
    #[arg(long, default_value_t = 115_200, env = "STRIDER_BAUD")]
    baud: u32,
    /// The outbox folder (default: $XDG_STATE_HOME/strider-agent/outbox/RESPONDER-SERVERHASH).
    #[arg(long, env = "STRIDER_OUTBOX")]
    outbox: Option<PathBuf>,
    /// Most unacknowledged strides in the outbox; when reached, reading the source pauses
    /// (loudly) until the server acknowledges. Nothing is dropped.
    #[arg(long, default_value_t = 100_000, env = "STRIDER_OUTBOX_MAX_STRIDES")]
    outbox_max_strides: usize,
    /// Strides per outbox segment file.
    #[arg(long, default_value_t = strider_agent::run::outbox::DEFAULT_SEGMENT_STRIDES, env = "STRIDER_OUTBOX_SEGMENT_STRIDES", hide = true)]
    outbox_segment_strides: usize,
    /// Give up (exit 4) when no request succeeded for this long (s; default: never).
    #[arg(long, env = "STRIDER_GIVE_UP_AFTER")]
    give_up_after: Option<f64>,
    /// Most strides in one batch.
    #[arg(long, default_value_t = 20, env = "STRIDER_BATCH_MAX")]
    batch_max: usize,
    /// Longest a stride waits for its batch (ms).
    #[arg(long, default_value_t = 500, env = "STRIDER_BATCH_INTERVAL_MS")]
    batch_interval_ms: u64,
    /// Heartbeat (an empty batch) after this much silence (ms).
    #[arg(long, default_value_t = 1000, env = "STRIDER_HEARTBEAT_MS")]
    heartbeat_ms: u64,
    /// Timeout of one request (s).
    #[arg(long, default_value_t = 5.0, env = "STRIDER_REQUEST_TIMEOUT")]
    request_timeout: f64,
    /// Longest wait between retries (ms); waits double from 100 ms up to it, with jitter.
    #[arg(long, default_value_t = 2000, env = "STRIDER_MAX_BACKOFF_MS")]
    max_backoff_ms: u64,
    /// No live status line, even on a terminal (logs instead).
    #[arg(long, env = "STRIDER_NO_STATUS")]
    no_status: bool,
    #[command(flatten)]
    units: UnitArgs,
    #[command(flatten)]
    tracker: TrackerArgs,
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

/// Which engine tracks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum EngineArg {
    /// The paper's method: swing integration with its drift corrections.
    Paper,
    /// The error-state Kalman filter with a smoothing pass per stride.
    Ekf,
}

impl From<EngineArg> for Engine {
    fn from(e: EngineArg) -> Self {
        match e {
            EngineArg::Paper => Engine::Paper,
            EngineArg::Ekf => Engine::Ekf,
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
    /// SHOE: the likelihood-ratio test on acceleration and rate (Skog et al. 2010).
    Shoe,
}

/// The tracker's settings (defaults work on every recording in ../shared/data).
#[derive(Debug, Args)]
struct TrackerArgs {
    /// The tracking engine (default: the one that wins in docs/accuracy.md).
    #[arg(long, value_enum, env = "STRIDER_ENGINE")]
    engine: Option<EngineArg>,
    /// The filter engine's settings, as JSON (any subset of its fields; for studies).
    #[arg(long, hide = true, env = "STRIDER_FILTER")]
    filter: Option<String>,
    /// Any of the tracker's settings, as a JSON merge patch (RFC 7386) over the defaults,
    /// applied before the other flags (for studies: `{"stance":{"min_stance_s":0.05}}`).
    #[arg(long, hide = true, env = "STRIDER_CONFIG")]
    config: Option<String>,
    /// Height change (m) under which a stride is held level (0: no hold).
    #[arg(long, hide = true, env = "STRIDER_LEVEL_BAND")]
    level_band: Option<f64>,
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
    /// Let the stance threshold follow the gait (on) or hold it fixed (off).
    #[arg(long, value_name = "on|off", value_parser = parse_on_off, env = "STRIDER_ADAPTIVE_STANCE")]
    adaptive_stance: Option<bool>,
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
        let mut c = match &self.config {
            Some(patch) => patched(patch)?,
            None => TrackerConfig::default(),
        };
        if let Some(e) = self.engine {
            c.engine = e.into();
        }
        if let Some(json) = &self.filter {
            c.filter = serde_json::from_str(json).context("--filter is not the filter's JSON")?;
        }
        if let Some(b) = self.level_band {
            anyhow::ensure!(b >= 0.0, "--level-band must not be negative (m)");
            c.level_band_m = b;
        }
        if let Some(path) = &self.calibration {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read the calibration file {}", path.display()))?;
            c.calibration = serde_json::from_str::<Calibration>(&text)
                .with_context(|| format!("{} is not a calibration file", path.display()))?;
        }
        anyhow::ensure!(
            self.declination.abs() <= 180.0,
            "--declination must be between -180 and 180 degrees"
        );
        c.heading.declination_rad = self.declination.to_radians();
        c.heading.use_magnetometer = !self.no_magnetometer;
        if let Some(m) = self.stance_metric {
            c.stance.metric = match m {
                MetricArg::Norm => StanceMetric::GyroNorm,
                MetricArg::Pitch => StanceMetric::PitchAxisAuto,
                MetricArg::X => StanceMetric::PitchAxis(nalgebra::Vector3::x()),
                MetricArg::Y => StanceMetric::PitchAxis(nalgebra::Vector3::y()),
                MetricArg::Z => StanceMetric::PitchAxis(nalgebra::Vector3::z()),
                MetricArg::Shoe => StanceMetric::Shoe,
            };
        }
        match self.adaptive_stance {
            Some(true) => {
                c.stance.adaptive = Some(c.stance.adaptive.unwrap_or_default());
            }
            Some(false) => c.stance.adaptive = None,
            None => {}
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
            anyhow::ensure!(
                (0.0..=180.0).contains(&g),
                "--mag-gate must be between 0 and 180 degrees"
            );
            c.heading.max_innovation_rad = g.to_radians();
        }
        if let Some(t) = self.mag_strength_tolerance {
            anyhow::ensure!(
                t >= 0.0 && t.is_finite(),
                "--mag-strength-tolerance must be a fraction, 0 or more"
            );
            c.heading.max_strength_deviation = t;
        }
        if let Some(t) = self.mag_dip_tolerance {
            anyhow::ensure!(
                (0.0..=90.0).contains(&t),
                "--mag-dip-tolerance must be between 0 and 90 degrees"
            );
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
        // and whatever came from --filter, the calibration file or the flags above
        c.validate()?;
        Ok(c)
    }
}

/// The default settings with a JSON merge patch applied (RFC 7386: objects merge, `null`
/// removes, anything else replaces).
fn patched(patch: &str) -> Result<TrackerConfig> {
    fn merge(base: &mut serde_json::Value, patch: &serde_json::Value) {
        match (base, patch) {
            (serde_json::Value::Object(b), serde_json::Value::Object(p)) => {
                for (k, v) in p {
                    if v.is_null() {
                        b.remove(k);
                    } else {
                        merge(b.entry(k.clone()).or_insert(serde_json::Value::Null), v);
                    }
                }
            }
            (b, p) => *b = p.clone(),
        }
    }
    let patch: serde_json::Value = serde_json::from_str(patch).context("--config is not JSON")?;
    let mut base = serde_json::to_value(TrackerConfig::default())?;
    merge(&mut base, &patch);
    serde_json::from_value(base).context("--config does not fit the tracker's settings")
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
    /// Also draw the track (from above, and its height over time) to this .svg or .png.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// A truth CSV drawn with the plot: footprints (`t_s,x,y,z,stride`), motion capture
    /// (`t_s,x,y,z`) or the simulator's truth.
    #[arg(long, requires = "plot")]
    truth: Option<PathBuf>,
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
    /// Folders of recordings with sidecar JSONs (for example ../shared/data ../shared/corpus).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Draw each recording's track (with its truth) into this folder, as NAME.svg.
    #[arg(long)]
    plots: Option<PathBuf>,
    /// The plots' format.
    #[arg(long, value_parser = ["svg", "png"], default_value = "svg", requires = "plots")]
    plot_format: String,
    /// Output: markdown tables (per recording, then per class), or one JSON object per
    /// run (for scripts).
    #[arg(long, value_enum, default_value = "markdown")]
    format: EvalFormat,
    #[command(flatten)]
    tracker: TrackerArgs,
}

#[derive(Debug, Args)]
struct ConfigCmd {
    #[command(flatten)]
    tracker: TrackerArgs,
}

/// How `eval` prints its scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum EvalFormat {
    /// A table per recording and run, then one per class.
    Markdown,
    /// One JSON object per line and run.
    Json,
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Track(cmd) => run_track(&cmd),
        Command::Calibrate(cmd) => run_calibrate(&cmd),
        Command::Eval(cmd) => run_eval(&cmd),
        Command::Config(cmd) => {
            let config = cmd.tracker.config();
            config.and_then(|c| {
                println!("{}", serde_json::to_string_pretty(&c)?);
                Ok(())
            })
        }
        Command::Simulate(cmd) => strider_agent::simulate::run(&cmd),
        Command::Demo(cmd) => strider_agent::demo::run(&cmd),
        Command::Run(cmd) => run_live(&cmd),
    };
    if let Err(e) = result {
        eprintln!("strider-agent: error: {e:#}");
        std::process::exit(exit_code(&e));
    }
}

fn exit_code(e: &anyhow::Error) -> i32 {
    use strider_agent::run::{RunError, UploadError};
    for cause in e.chain() {
        if cause.is::<InputError>()
            || cause.is::<TrackError>()
            || cause.is::<strider_agent::run::source::SourceError>()
        {
            return 2;
        }
        let upload = match cause.downcast_ref::<RunError>() {
            Some(RunError::Upload(u)) => Some(u),
            Some(RunError::Input(_) | RunError::Source(_) | RunError::Track(_)) => return 2,
            _ => cause.downcast_ref::<UploadError>(),
        };
        match upload {
            Some(UploadError::Refused { .. }) => return EXIT_REFUSED,
            Some(UploadError::Unreachable { .. }) => return EXIT_UNREACHABLE,
            _ => {}
        }
    }
    1
}

/// FNV-1a, 64 bits: a stable short name for a server URL.
fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

fn default_outbox(responder: &str, server: &str) -> PathBuf {
    let base = std::env::var_os("XDG_STATE_HOME")
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".local").join("state")))
        .unwrap_or_else(|| PathBuf::from("."));
    let server = server.trim_end_matches('/');
    base.join("strider-agent")
        .join("outbox")
        .join(format!("{responder}-{:08x}", fnv1a(server) as u32))
}

fn init_logging(terminal_status: bool) {
    use tracing_subscriber::EnvFilter;
    let default = if terminal_status {
        "warn"
    } else {
        "info,hyper=warn,hyper_util=warn,reqwest=warn"
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default)),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
}

fn run_live(cmd: &RunCmd) -> Result<()> {
    use std::time::Duration;
    use strider_agent::run::{Backoff, RunConfig, UploadConfig};
    let status_line = !cmd.no_status && std::io::stderr().is_terminal();
    init_logging(status_line);
    anyhow::ensure!(
        cmd.server.starts_with("http://") || cmd.server.starts_with("https://"),
        "--server {:?}: expected a URL such as http://127.0.0.1:8080",
        cmd.server
    );
    anyhow::ensure!(cmd.batch_max >= 1, "--batch-max must be at least 1");
    anyhow::ensure!(
        cmd.outbox_max_strides >= 1,
        "--outbox-max-strides must be at least 1"
    );
    let seconds = |name: &str, s: f64| {
        Duration::try_from_secs_f64(s)
            .with_context(|| format!("--{name} must be a non-negative number of seconds, got {s}"))
    };
    let give_up_after = cmd
        .give_up_after
        .map(|s| seconds("give-up-after", s))
        .transpose()?;
    let outbox_dir = cmd
        .outbox
        .clone()
        .unwrap_or_else(|| default_outbox(cmd.responder.as_str(), &cmd.server));
    let config = RunConfig {
        source: cmd.source.clone(),
        baud: cmd.baud,
        speed: cmd.speed,
        units: cmd.units.units(),
        tracker: cmd.tracker.config()?,
        outbox_dir: outbox_dir.clone(),
        outbox_max_strides: cmd.outbox_max_strides,
        segment_strides: cmd.outbox_segment_strides.max(1),
        upload: UploadConfig {
            server: cmd.server.clone(),
            token: cmd.token.clone(),
            responder: cmd.responder.clone(),
            entrance: cmd.entrance.clone(),
            batch_max: cmd.batch_max,
            batch_interval: Duration::from_millis(cmd.batch_interval_ms),
            heartbeat: Duration::from_millis(cmd.heartbeat_ms.max(1)),
            give_up_after,
            request_timeout: seconds("request-timeout", cmd.request_timeout).and_then(|d| {
                anyhow::ensure!(
                    !d.is_zero(),
                    "--request-timeout must be more than 0 s: every request would time out"
                );
                Ok(d)
            })?,
            backoff: Backoff {
                initial: Duration::from_millis(100),
                max: Duration::from_millis(cmd.max_backoff_ms.max(100)),
            },
        },
        status_line,
    };
    let summary = strider_agent::run::run(&config)
        .with_context(|| format!("{} (outbox {})", cmd.source, outbox_dir.display()))?;
    if status_line {
        eprintln!();
    }
    eprintln!(
        "{}{} samples, {} strides, {:.2} m; every stride acknowledged (through seq {}); signed off",
        if summary.stopped { "stopped: " } else { "" },
        summary.samples,
        summary.strides,
        summary.distance_m,
        summary.acked_through
    );
    Ok(())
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
    if let Some(warning) = reader.ignored_columns_warning() {
        eprintln!("strider-agent: warning: {}: {warning}", cmd.input.display());
    }
    let track = track::track(reader, config).with_context(|| format!("{}", cmd.input.display()))?;
    let mut out: Box<dyn Write> = match &cmd.output {
        Some(p) => Box::new(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?,
        )),
        None => Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
    };
    output::write(&track, cmd.format, &mut out).context("cannot write the track")?;
    out.flush().context("cannot write the track")?;
    if let Some(plot) = &cmd.plot {
        let truth = cmd.truth.as_deref().map(eval::read_truth).transpose()?;
        let title = cmd
            .input
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        strider_agent::plot::plot(&track, truth.as_ref(), &title, plot)?;
        eprintln!("plot: {}", plot.display());
    }
    if track.peak_rate_rad_s > track::IMPLAUSIBLE_RATE_RAD_S {
        eprintln!(
            "strider-agent: warning: the gyro read up to {:.0} rad/s, and a foot turns at up to about 30: is it in degrees per second (--gyro-unit deg/s)?",
            track.peak_rate_rad_s
        );
    }
    let climb = track.climb();
    let stairs = if climb.up_strides + climb.down_strides > 0 {
        format!(
            "; stairs: {} strides up {:.2} m, {} down {:.2} m",
            climb.up_strides, climb.up_m, climb.down_strides, climb.down_m
        )
    } else {
        String::new()
    };
    let gaits: Vec<String> = track
        .gait_counts()
        .into_iter()
        .map(|(g, n)| format!("{n} {g}"))
        .collect();
    let gaits = if gaits.is_empty() {
        String::new()
    } else {
        format!(" ({})", gaits.join(", "))
    };
    eprintln!(
        "{} strides{gaits}, {:.2} m, {:.1} s ({} samples){stairs}; north: {}",
        track.strides.len(),
        track.distance_m(),
        track.duration_s,
        track.samples,
        output::north_name(track.north)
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
    use strider_agent::evaluation;
    let config = cmd.tracker.config()?;
    let mut recordings = vec![];
    for dir in &cmd.dirs {
        let found = eval::recordings(dir)?;
        anyhow::ensure!(
            !found.is_empty(),
            "no recordings with sidecar JSONs in {}",
            dir.display()
        );
        recordings.extend(found);
    }
    if let Some(dir) = &cmd.plots {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    // both engines side by side, the chosen (or default) one first
    let engines = match cmd.tracker.engine {
        Some(e) => vec![Engine::from(e)],
        None => {
            let other = match config.engine {
                Engine::Paper => Engine::Ekf,
                Engine::Ekf => Engine::Paper,
            };
            vec![config.engine, other]
        }
    };
    let results = evaluation::evaluate(
        &recordings,
        |rec| evaluation::runs_of(rec, &config, &engines),
        |rec, n, t| match &cmd.plots {
            Some(dir) if n == 0 => {
                let file = dir.join(format!("{}.{}", rec.name, cmd.plot_format));
                Ok(strider_agent::plot::plot(
                    t,
                    rec.truth.as_ref(),
                    &rec.name,
                    &file,
                )?)
            }
            _ => Ok(()),
        },
    )?;
    let mut out = std::io::stdout().lock();
    match cmd.format {
        EvalFormat::Markdown => write_eval_tables(&mut out, &results)?,
        EvalFormat::Json => {
            for e in &results {
                for r in &e.runs {
                    writeln!(out, "{}", eval_json(e.recording, r))?;
                }
            }
        }
    }
    let failed: Vec<String> = results
        .iter()
        .flat_map(|e| {
            e.runs.iter().filter_map(|r| {
                r.outcome
                    .as_ref()
                    .err()
                    .map(|why| format!("{} ({}): {why}", e.recording.name, r.engine.as_str()))
            })
        })
        .collect();
    anyhow::ensure!(
        failed.is_empty(),
        "{} runs gave no track:\n  {}",
        failed.len(),
        failed.join("\n  ")
    );
    Ok(())
}

fn write_eval_tables(
    out: &mut impl Write,
    results: &[strider_agent::evaluation::Evaluated<'_>],
) -> Result<()> {
    writeln!(
        out,
        "| recording | class | engine | heading | strides | distance m | closure % | final error % | RMS error m | distance error % | truth stances found | final up m |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|")?;
    for e in results {
        for r in &e.runs {
            let heading = if r.magnetometer {
                "magnetometer"
            } else {
                "gyroscope"
            };
            let head = format!(
                "| {} | {} | {} | {heading} |",
                e.recording.name,
                e.recording.class,
                r.engine.as_str()
            );
            match &r.outcome {
                Ok(s) => writeln!(out, "{head} {}", eval_cells(s))?,
                Err(why) => writeln!(out, "{head} no track: {why} |||||||")?,
            }
        }
    }
    writeln!(out)?;
    writeln!(
        out,
        "| class | recordings | median final % | largest final % | median RMS m | largest RMS m | median abs. distance error % | largest | least footprints matched % | median closure % | largest | no track |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|")?;
    let pair = |v: Option<(f64, f64)>, digits: usize| {
        v.map_or_else(
            || " | ".to_owned(),
            |(a, b)| format!("{a:.digits$} | {b:.digits$}"),
        )
    };
    for c in strider_agent::evaluation::summarise(results) {
        writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            c.class,
            c.recordings,
            pair(c.final_pct, 3),
            pair(c.rms_m, 3),
            pair(c.abs_distance_pct, 2),
            c.least_matched_pct
                .map_or(String::new(), |m| format!("{m:.1}")),
            pair(c.closure_pct, 3),
            c.failed
        )?;
    }
    Ok(())
}

fn eval_json(rec: &eval::Recording, r: &strider_agent::evaluation::Run) -> serde_json::Value {
    let mut v = serde_json::json!({
        "recording": rec.name,
        "class": rec.class.to_string(),
        "engine": r.engine.as_str(),
        "magnetometer": r.magnetometer,
    });
    match &r.outcome {
        Ok(s) => {
            v["strides"] = s.strides.into();
            v["distance_m"] = s.distance_m.into();
            v["final_up_m"] = s.final_up_m.into();
            v["closure_pct"] = s.closure_pct.into();
            v["final_error_pct"] = s.final_error_pct.into();
            v["rms_m"] = s.rms_m.into();
            v["distance_error_pct"] = s.distance_error_pct.into();
            v["truth_path_m"] = s.truth_path_m.into();
            v["truth_found"] = s.truth_found.map(|(a, _)| a).into();
            v["truth_stances"] = s.truth_found.map(|(_, b)| b).into();
        }
        Err(why) => v["error"] = why.as_str().into(),
    }
    v
}

fn eval_cells(s: &eval::Score) -> String {
    let opt = |v: Option<f64>, digits: usize| v.map_or(String::new(), |x| format!("{x:.digits$}"));
    let found = s
        .truth_found
        .map_or(String::new(), |(a, b)| format!("{a}/{b}"));
    format!(
        "{} | {:.2} | {} | {} | {} | {} | {found} | {:.2} |",
        s.strides,
        s.distance_m,
        opt(s.closure_pct, 3),
        opt(s.final_error_pct, 3),
        opt(s.rms_m, 3),
        opt(s.distance_error_pct, 2),
        s.final_up_m
    )
}

fn parse_on_off(s: &str) -> std::result::Result<bool, String> {
    match s {
        "on" => Ok(true),
        "off" => Ok(false),
        _ => Err(format!("`{s}`: say on or off")),
    }
}
