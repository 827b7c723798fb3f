//! `strider-agent calibrate`: fits gyro and accelerometer biases and hard and soft iron
//! from a recording, and writes them as the JSON that `--calibration` reads.

use super::UnitArgs;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use strider_agent::calibrate::{Part, Refused};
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
    /// What to fit (default: gyro and accel, and iron when the recording has a
    /// magnetometer). A part the recording cannot determine is refused with the reason.
    #[arg(long, value_enum, value_delimiter = ',')]
    fit: Vec<Part>,
    #[command(flatten)]
    units: UnitArgs,
}

/// Runs `calibrate`.
pub(crate) fn run(cmd: &CalibrateCmd) -> Result<()> {
    let samples = input::read_all(super::open_input(&cmd.input, false)?, cmd.units.units())
        .with_context(|| format!("{}", cmd.input.display()))?;
    let has_mag = samples.iter().any(|s| s.mag().is_some());
    let parts: Vec<Part> = if cmd.fit.is_empty() {
        Part::ALL
            .into_iter()
            .filter(|&p| p != Part::Iron || has_mag)
            .collect()
    } else {
        cmd.fit.clone()
    };
    let fitted =
        strider_agent::calibrate::fit(&samples, cmd.still_threshold, cmd.still_min, &parts);
    if !fitted.refused.is_empty() {
        return Err(anyhow::Error::new(Refused(fitted.refused)))
            .with_context(|| format!("{}", cmd.input.display()));
    }
    let json = serde_json::to_string_pretty(&fitted.calibration)?;
    std::fs::write(&cmd.output, json + "\n")
        .with_context(|| format!("cannot write {}", cmd.output.display()))?;
    for line in fitted.report {
        eprintln!("{line}");
    }
    Ok(())
}
