//! `strider-agent config`: prints the tracker's settings, the defaults with `--config` and
//! the flags applied and validated: JSON, or TOML to start a `--config` file from.

use super::settings::TrackerArgs;
use anyhow::{Context, Result};
use clap::Args;
use strider_tracker::TrackerConfig;

#[derive(Debug, Args)]
pub(crate) struct ConfigCmd {
    /// Output: JSON, or TOML (a file that `--config` reads back).
    #[arg(long, value_enum, default_value = "json")]
    format: ConfigFormat,
    #[command(flatten)]
    pub(crate) tracker: TrackerArgs,
}

/// How `config` prints the settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ConfigFormat {
    /// Pretty-printed JSON.
    Json,
    /// TOML, one table per group of settings.
    Toml,
}

/// Runs `config`.
pub(crate) fn run(cmd: &ConfigCmd) -> Result<()> {
    let config = cmd.tracker.config()?;
    match cmd.format {
        ConfigFormat::Json => println!("{}", serde_json::to_string_pretty(&config)?),
        ConfigFormat::Toml => print!("{}", as_toml(&config)?),
    }
    Ok(())
}

/// The settings as TOML that reads back as the same settings, or an error: TOML has no
/// null, so a setting switched off by its absence (`--adaptive-stance off`) cannot be said.
fn as_toml(config: &TrackerConfig) -> Result<String> {
    let text = toml::to_string(config).context("the settings do not fit TOML")?;
    let back =
        super::settings::from_toml(&text).context("the settings' TOML does not read back")?;
    anyhow::ensure!(
        back == *config,
        "TOML cannot hold these settings: it has no null, so a setting switched off by leaving \
         it out (such as --adaptive-stance off) would be read back on; print them as JSON, or \
         give that flag with the TOML file"
    );
    Ok(text)
}
