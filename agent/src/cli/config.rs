//! `strider-agent config`: prints the tracker's settings as JSON, the defaults with
//! `--config` and the flags applied and validated, so that a study can start from them.

use super::settings::TrackerArgs;
use anyhow::Result;
use clap::Args;

#[derive(Debug, Args)]
pub(crate) struct ConfigCmd {
    #[command(flatten)]
    pub(crate) tracker: TrackerArgs,
}

/// Runs `config`.
pub(crate) fn run(cmd: &ConfigCmd) -> Result<()> {
    let config = cmd.tracker.config()?;
    println!("{}", serde_json::to_string_pretty(&config)?);
    Ok(())
}
