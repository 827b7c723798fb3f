//! The tracker's settings from the command line, shared by `track`, `eval`, `config` and
//! `run`: the defaults, then `--config` (a TOML or JSON file, or an inline JSON merge
//! patch), then `--filter` and `--calibration`, then the flags, each only when given.
//! `TrackerConfig::validate` checks the result once; a setting out of range that a flag
//! set is reported under the flag's name and in its unit.

use anyhow::{Context, Result};
use clap::Args;
use serde_json::Value;
use std::path::PathBuf;
use strider_tracker::{Calibration, ConfigError, Engine, Range, StanceMetric, TrackerConfig};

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

impl From<MetricArg> for StanceMetric {
    fn from(m: MetricArg) -> Self {
        match m {
            MetricArg::Norm => StanceMetric::GyroNorm,
            MetricArg::Pitch => StanceMetric::PitchAxisAuto,
            MetricArg::X => StanceMetric::PitchAxis(nalgebra::Vector3::x()),
            MetricArg::Y => StanceMetric::PitchAxis(nalgebra::Vector3::y()),
            MetricArg::Z => StanceMetric::PitchAxis(nalgebra::Vector3::z()),
            MetricArg::Shoe => StanceMetric::Shoe,
        }
    }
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
    /// The tracker's settings: a TOML file (JSON if it ends in .json) with any of the
    /// settings `strider-agent config` prints, or inline a JSON merge patch (RFC 7386) such
    /// as `{"stance":{"min_stance_s":0.05}}`. The flags given apply on top.
    #[arg(long, value_name = "FILE|JSON", env = "STRIDER_CONFIG")]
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
    /// Whether `declination` was given (on the command line or in the environment) rather
    /// than left at its default, which must not override `--config`.
    #[arg(skip)]
    declination_given: bool,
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

/// The unit a number flag is given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Unit {
    /// The setting's own (SI) unit.
    Setting,
    /// Degrees, for a setting in radians.
    Degrees,
}

/// A number flag: the override of one setting.
struct NumberFlag {
    /// The flag, as typed.
    flag: &'static str,
    /// The setting, as [`ConfigError::field`] names it.
    field: &'static str,
    unit: Unit,
    place: fn(&mut TrackerConfig) -> &mut f64,
}

/// A switch: whether it was given, the value it sets, and the setting it sets.
type Switch = (bool, bool, fn(&mut TrackerConfig) -> &mut bool);

impl TrackerArgs {
    /// Notes which defaulted flags were given, which the derived parser cannot tell.
    pub(crate) fn note_given(&mut self, matches: &clap::ArgMatches) {
        use clap::parser::ValueSource;
        self.declination_given = matches!(
            matches.value_source("declination"),
            Some(ValueSource::CommandLine | ValueSource::EnvVariable)
        );
    }

    /// The `--calibration` file, when given.
    pub(crate) fn calibration_file(&self) -> Option<&std::path::Path> {
        self.calibration.as_deref()
    }

    /// The settings: defaults, `--config`, `--filter`, `--calibration`, then the flags;
    /// validated.
    pub(crate) fn config(&self) -> Result<TrackerConfig> {
        let mut c = TrackerConfig::default();
        let mut patches: Vec<(String, Value)> = vec![];
        if let Some(config) = &self.config {
            let (what, patch) = read_config(config)?;
            c = patched(&c, &patch).with_context(|| what.clone())?;
            patches.push((what, patch));
        }
        if let Some(json) = &self.filter {
            let filter: Value =
                serde_json::from_str(json).context("--filter is not the filter's JSON")?;
            let patch = serde_json::json!({ "filter": filter });
            c = patched(&c, &patch).context("--filter")?;
            patches.push(("--filter".into(), patch));
        }
        if let Some(path) = &self.calibration {
            c.calibration = read_calibration(path)?;
        }
        self.apply_flags(&mut c);
        c.validate()
            .map_err(|e| self.name_the_source(e, &patches))?;
        Ok(c)
    }

    fn number_flags(&self) -> [(Option<f64>, NumberFlag); 9] {
        let flag = |flag, field, unit, place| NumberFlag {
            flag,
            field,
            unit,
            place,
        };
        let declination = Some(self.declination).filter(|_| self.declination_given);
        [
            (
                self.level_band,
                flag("--level-band", "level_band_m", Unit::Setting, |c| {
                    &mut c.level_band_m
                }),
            ),
            (
                declination,
                flag(
                    "--declination",
                    "heading.declination_rad",
                    Unit::Degrees,
                    |c| &mut c.heading.declination_rad,
                ),
            ),
            (
                self.stance_threshold,
                flag(
                    "--stance-threshold",
                    "stance.threshold_rad_s",
                    Unit::Setting,
                    |c| &mut c.stance.threshold_rad_s,
                ),
            ),
            (
                self.min_stance,
                flag("--min-stance", "stance.min_stance_s", Unit::Setting, |c| {
                    &mut c.stance.min_stance_s
                }),
            ),
            (
                self.heading_gain,
                flag("--heading-gain", "heading.gain", Unit::Setting, |c| {
                    &mut c.heading.gain
                }),
            ),
            (
                self.mag_gate,
                flag(
                    "--mag-gate",
                    "heading.max_innovation_rad",
                    Unit::Degrees,
                    |c| &mut c.heading.max_innovation_rad,
                ),
            ),
            (
                self.mag_strength_tolerance,
                flag(
                    "--mag-strength-tolerance",
                    "heading.max_strength_deviation",
                    Unit::Setting,
                    |c| &mut c.heading.max_strength_deviation,
                ),
            ),
            (
                self.mag_dip_tolerance,
                flag(
                    "--mag-dip-tolerance",
                    "heading.max_dip_deviation_rad",
                    Unit::Degrees,
                    |c| &mut c.heading.max_dip_deviation_rad,
                ),
            ),
            (
                self.still_margin,
                flag("--still-margin", "still_margin_rad_s", Unit::Setting, |c| {
                    &mut c.still_margin_rad_s
                }),
            ),
        ]
    }

    fn switches(&self) -> [Switch; 7] {
        [
            (self.no_magnetometer, false, |c| {
                &mut c.heading.use_magnetometer
            }),
            (self.no_zupt, false, |c| &mut c.methods.zero_velocity_update),
            (self.no_attitude_update, false, |c| {
                &mut c.methods.attitude_update
            }),
            (self.no_swing_accel, false, |c| {
                &mut c.methods.swing_accel_correction
            }),
            (self.swing_gyro, true, |c| {
                &mut c.methods.swing_gyro_correction
            }),
            (self.no_standing_bias, false, |c| {
                &mut c.methods.standing_gyro_bias
            }),
            (self.no_bias_tracking, false, |c| {
                &mut c.methods.gyro_bias_tracking
            }),
        ]
    }

    /// The flags that were given, over the settings so far (checked later, with the rest).
    fn apply_flags(&self, c: &mut TrackerConfig) {
        if let Some(e) = self.engine {
            c.engine = e.into();
        }
        if let Some(m) = self.stance_metric {
            c.stance.metric = m.into();
        }
        match self.adaptive_stance {
            Some(true) => c.stance.adaptive = Some(c.stance.adaptive.unwrap_or_default()),
            Some(false) => c.stance.adaptive = None,
            None => {}
        }
        for (value, f) in self.number_flags() {
            if let Some(v) = value {
                *(f.place)(c) = match f.unit {
                    Unit::Setting => v,
                    Unit::Degrees => v.to_radians(),
                };
            }
        }
        for (given, value, place) in self.switches() {
            if given {
                *place(c) = value;
            }
        }
    }

    /// A setting out of range, said as the flag, calibration file or patch that set it.
    fn name_the_source(&self, e: ConfigError, patches: &[(String, Value)]) -> anyhow::Error {
        let flag = self
            .number_flags()
            .into_iter()
            .find(|(v, f)| v.is_some() && f.field == e.field);
        if let Some((_, f)) = flag {
            let said = match f.unit {
                Unit::Setting => f.flag.to_owned(),
                Unit::Degrees => format!("{} must be {}", f.flag, in_degrees(e.expected)),
            };
            return anyhow::Error::new(e).context(said);
        }
        if let Some(path) = &self.calibration
            && e.field.starts_with("calibration.")
        {
            return anyhow::Error::new(e).context(path.display().to_string());
        }
        match patches.iter().rev().find(|(_, p)| has_path(p, e.field)) {
            Some((what, _)) => anyhow::Error::new(e).context(what.clone()),
            None => e.into(),
        }
    }
}

/// A range of angles in radians, said in degrees.
fn in_degrees(range: Range) -> String {
    match range {
        Range::Angle => "between -180 and 180 degrees".into(),
        Range::NonNegative => "0 or more degrees".into(),
        Range::UpTo(max, _) => format!("over 0 and at most {} degrees", max.to_degrees()),
        Range::ZeroTo(max, _) => format!("between 0 and {} degrees", max.to_degrees()),
        Range::Positive | Range::Coefficient => range.to_string(),
    }
}

/// `--config`'s value as a patch over the defaults, and how to name it in errors: inline
/// JSON, a `.json` file, or else a TOML file.
fn read_config(config: &str) -> Result<(String, Value)> {
    if config.trim_start().starts_with('{') {
        let patch = serde_json::from_str(config).context("--config is not JSON")?;
        return Ok(("--config".into(), patch));
    }
    let what = format!("--config {config}");
    let text = std::fs::read_to_string(config)
        .with_context(|| format!("cannot read the settings file {config}"))?;
    let patch = if config.ends_with(".json") {
        serde_json::from_str(&text).with_context(|| format!("{what} is not JSON"))?
    } else {
        toml_patch(&text).with_context(|| format!("{what} is not TOML"))?
    };
    Ok((what, patch))
}

/// A TOML document as a JSON value, to merge like a patch.
fn toml_patch(text: &str) -> Result<Value> {
    let table: toml::Table = toml::from_str(text)?;
    Ok(serde_json::to_value(table)?)
}

/// The settings a TOML file (as `--config` reads it) gives, without the flags.
pub(crate) fn from_toml(text: &str) -> Result<TrackerConfig> {
    patched(&TrackerConfig::default(), &toml_patch(text)?)
}

fn read_calibration(path: &std::path::Path) -> Result<Calibration> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the calibration file {}", path.display()))?;
    serde_json::from_str::<Calibration>(&text)
        .with_context(|| format!("{} is not a calibration file", path.display()))
}

/// `base` with a JSON merge patch applied (RFC 7386: objects merge, `null` removes,
/// anything else replaces). Every setting the patch names must be one of the tracker's.
fn patched(base: &TrackerConfig, patch: &Value) -> Result<TrackerConfig> {
    fn merge(base: &mut Value, patch: &Value) {
        match (base, patch) {
            (Value::Object(b), Value::Object(p)) => {
                for (k, v) in p {
                    if v.is_null() {
                        b.remove(k);
                    } else {
                        merge(b.entry(k.clone()).or_insert(Value::Null), v);
                    }
                }
            }
            (b, p) => *b = p.clone(),
        }
    }
    let mut merged = serde_json::to_value(base)?;
    merge(&mut merged, patch);
    let config: TrackerConfig = serde_path_to_error::deserialize(merged).map_err(|e| {
        let path = e.path().to_string();
        anyhow::anyhow!("`{path}`: {}", e.into_inner())
    })?;
    // serde ignores what it does not know: a misspelt setting would be a silent default
    let known = serde_json::to_value(config)?;
    if let Some(unknown) = unknown_path(patch, &known, "") {
        anyhow::bail!(
            "`{unknown}` is not one of the tracker's settings (`strider-agent config` prints them)"
        );
    }
    Ok(config)
}

/// The first key of `patch` (dotted, after `prefix`) that `known` lacks; `null`s remove
/// and need no counterpart.
fn unknown_path(patch: &Value, known: &Value, prefix: &str) -> Option<String> {
    let Value::Object(p) = patch else {
        return None;
    };
    p.iter().filter(|(_, v)| !v.is_null()).find_map(|(k, v)| {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match known.get(k) {
            Some(known) => unknown_path(v, known, &path),
            None => Some(path),
        }
    })
}

/// Whether `patch` sets the dotted setting `field`.
fn has_path(patch: &Value, field: &str) -> bool {
    field
        .split('.')
        .try_fold(patch, |v, k| v.get(k))
        .is_some_and(|v| !v.is_null())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Flags {
        #[command(flatten)]
        tracker: TrackerArgs,
    }

    fn args(argv: &[&str]) -> TrackerArgs {
        let mut argv = argv.to_vec();
        argv.insert(0, "test");
        let matches = <Flags as clap::CommandFactory>::command().get_matches_from(&argv);
        let mut flags = <Flags as clap::FromArgMatches>::from_arg_matches(&matches).unwrap();
        flags.tracker.note_given(&matches);
        flags.tracker
    }

    fn error(argv: &[&str]) -> String {
        format!("{:#}", args(argv).config().unwrap_err())
    }

    #[test]
    fn no_flags_give_the_defaults() {
        assert_eq!(args(&[]).config().unwrap(), TrackerConfig::default());
    }

    #[test]
    fn a_patch_sets_what_it_names_and_leaves_the_rest() {
        let c = args(&[
            "--config",
            r#"{"stance":{"min_stance_s":0.05},"heading":{"declination_rad":0.1}}"#,
        ])
        .config()
        .unwrap();
        assert_eq!(c.stance.min_stance_s, 0.05);
        assert_eq!(
            c.stance.threshold_rad_s,
            TrackerConfig::default().stance.threshold_rad_s
        );
        // a flag left at its default does not undo the patch
        assert_eq!(c.heading.declination_rad, 0.1);
    }

    #[test]
    fn a_flag_given_overrides_the_patch() {
        let c = args(&[
            "--config",
            r#"{"heading":{"declination_rad":0.1},"methods":{"zero_velocity_update":false}}"#,
            "--declination",
            "0",
        ])
        .config()
        .unwrap();
        assert_eq!(c.heading.declination_rad, 0.0);
        // a switch not given leaves the patch's choice
        assert!(!c.methods.zero_velocity_update);
    }

    #[test]
    fn filter_merges_into_the_patched_filter_settings() {
        let c = args(&[
            "--config",
            r#"{"filter":{"accel_noise":0.3}}"#,
            "--filter",
            r#"{"gyro_noise":0.005}"#,
        ])
        .config()
        .unwrap();
        assert_eq!((c.filter.accel_noise, c.filter.gyro_noise), (0.3, 0.005));
    }

    #[test]
    fn a_misspelt_setting_is_refused_with_its_path() {
        let e = error(&["--config", r#"{"stance":{"min_stanse_s":0.05}}"#]);
        assert!(
            e.contains("`stance.min_stanse_s` is not one of the tracker's settings"),
            "{e}"
        );
        let e = error(&["--filter", r#"{"gyro_nosie":0.005}"#]);
        assert!(
            e.contains("--filter: `filter.gyro_nosie` is not one"),
            "{e}"
        );
    }

    #[test]
    fn a_setting_of_the_wrong_type_is_named() {
        let e = error(&["--config", r#"{"stance":{"min_stance_s":"short"}}"#]);
        assert!(
            e.starts_with("--config: `stance.min_stance_s`: invalid type"),
            "{e}"
        );
    }

    #[test]
    fn a_flag_out_of_range_is_named_with_the_setting_it_sets() {
        let e = error(&["--min-stance=-1"]);
        assert_eq!(
            e,
            "--min-stance: the setting `stance.min_stance_s` = -1 is out of range: it must be over 0 and at most 5 s"
        );
        let e = error(&["--declination", "200"]);
        assert!(
            e.starts_with("--declination must be between -180 and 180 degrees: the setting `heading.declination_rad`"),
            "{e}"
        );
        let e = error(&["--mag-dip-tolerance=-1"]);
        assert!(
            e.starts_with("--mag-dip-tolerance must be 0 or more degrees: "),
            "{e}"
        );
    }

    #[test]
    fn a_patch_out_of_range_is_named_as_the_patch() {
        let e = error(&["--config", r#"{"heading":{"gain":2}}"#]);
        assert_eq!(
            e,
            "--config: the setting `heading.gain` = 2 is out of range: it must be between 0 and 1"
        );
    }

    #[test]
    fn every_flag_sets_the_setting_its_error_names() {
        let given: Vec<String> = args(&[])
            .number_flags()
            .iter()
            .flat_map(|(_, f)| [f.flag.to_owned(), "NaN".to_owned()])
            .collect();
        let argv: Vec<&str> = given.iter().map(String::as_str).collect();
        let t = args(&argv);
        for (value, f) in t.number_flags() {
            assert!(value.is_some_and(f64::is_nan), "{} is not parsed", f.flag);
            let mut c = TrackerConfig::default();
            *(f.place)(&mut c) = f64::NAN;
            let e = c.validate().unwrap_err();
            assert_eq!(e.field, f.field, "{}", f.flag);
        }
    }
}
