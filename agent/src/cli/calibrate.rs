//! `strider-agent calibrate`: fits gyro and accelerometer biases and hard and soft iron
//! from a recording, and writes them as the JSON that `--calibration` reads.

use super::UnitArgs;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use strider_agent::input;

#[derive(Debug, Args)]
pub(crate) struct CalibrateCmd {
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

/// Runs `calibrate`.
pub(crate) fn run(cmd: &CalibrateCmd) -> Result<()> {
    let samples = input::read_all(super::open_input(&cmd.input, false)?, cmd.units.units())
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
