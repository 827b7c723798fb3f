//! The tracker's settings from the command line, shared by `track`, `eval`, `config` and
//! `run`: the defaults, a JSON merge patch (`--config`), `--filter`, `--calibration`, then
//! the flags; validated by `TrackerConfig::validate`.

use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use strider_tracker::{Calibration, Engine, StanceMetric, TrackerConfig};

/// Which engine tracks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum EngineArg {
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
pub(crate) enum MetricArg {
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
pub(crate) struct TrackerArgs {
    /// The tracking engine (default: the one that wins in docs/accuracy.md).
    #[arg(long, value_enum, env = "STRIDER_ENGINE")]
    pub(crate) engine: Option<EngineArg>,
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
    #[arg(long, value_name = "on|off", value_parser = super::parse::on_off, env = "STRIDER_ADAPTIVE_STANCE")]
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
    pub(crate) fn config(&self) -> Result<TrackerConfig> {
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
