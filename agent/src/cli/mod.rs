//! The command line: the top-level [`Cli`] and its [`Command`]s, one module per
//! subcommand, and what several of them share (input units, opening an input, the
//! tracker's settings in [`settings`], typed values in [`parse`]).

pub(crate) mod calibrate;
pub(crate) mod config;
pub(crate) mod demo;
pub(crate) mod eval;
pub(crate) mod parse;
pub(crate) mod run;
pub(crate) mod settings;
pub(crate) mod simulate;
pub(crate) mod track;

use anyhow::{Context, Result};
use clap::{Args, CommandFactory, FromArgMatches, Parser, Subcommand};
use std::io::{IsTerminal, Read};
use std::path::Path;
use strider_agent::input::{AccelUnit, GyroUnit, Units};

/// Strider's agent: foot-mounted IMU tracking for responders.
#[derive(Debug, Parser)]
#[command(name = "strider-agent", version, about)]
pub(crate) struct Cli {
    #[command(subcommand)]
    pub(crate) command: Command,
}

#[derive(Debug, Subcommand)]
pub(crate) enum Command {
    /// Track a recording: one row per stance, the standing start first.
    Track(track::TrackCmd),
    /// Fit a calibration (gyro and accelerometer biases, hard and soft iron) from a recording.
    Calibrate(calibrate::CalibrateCmd),
    /// Track every recording in a folder that has a sidecar JSON and print a markdown table of scores.
    Eval(eval::EvalCmd),
    /// Print the tracker's settings as JSON (or TOML): the defaults, with `--config` and any
    /// of the flags applied.
    Config(config::ConfigCmd),
    /// Simulate one of the paper's walks with MEMS errors, track it and compare with the truth.
    Demo(demo::DemoCmd),
    /// Simulate a walk: an IMU CSV with exact truth and a sidecar that `eval` scores.
    Simulate(simulate::SimulateCmd),
    /// Track live (a file replayed, stdin, a serial IMU or a simulated walk) and upload
    /// every stride to the server, through an outbox on disk.
    Run(Box<run::RunCmd>),
}

impl Command {
    fn tracker_mut(&mut self) -> Option<&mut settings::TrackerArgs> {
        match self {
            Self::Track(c) => Some(&mut c.tracker),
            Self::Eval(c) => Some(&mut c.tracker),
            Self::Config(c) => Some(&mut c.tracker),
            Self::Run(c) => Some(&mut c.tracker),
            Self::Calibrate(_) | Self::Demo(_) | Self::Simulate(_) => None,
        }
    }
}

/// Parses the command line (exiting with clap's message and status on an error), as
/// `Cli::parse` does, and notes which defaulted tracker flags were given.
pub(crate) fn parse() -> Cli {
    let matches = Cli::command().get_matches();
    let mut cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| {
        e.format(&mut Cli::command()).exit();
    });
    if let (Some((_, sub)), Some(tracker)) = (matches.subcommand(), cli.command.tracker_mut()) {
        tracker.note_given(sub);
    }
    cli
}

/// Input units.
#[derive(Debug, Args)]
pub(crate) struct UnitArgs {
    /// Unit of the accelerometer columns.
    #[arg(long, value_enum, default_value = "m/s2", env = "STRIDER_ACCEL_UNIT")]
    accel_unit: AccelUnit,
    /// Unit of the gyroscope columns.
    #[arg(long, value_enum, default_value = "rad/s", env = "STRIDER_GYRO_UNIT")]
    gyro_unit: GyroUnit,
}

impl UnitArgs {
    pub(crate) fn units(&self) -> Units {
        Units {
            accel: self.accel_unit,
            gyro: self.gyro_unit,
        }
    }
}

/// A recording to read: a file (with a progress bar on a terminal when `progress` and the
/// file is large), or `-` for standard input.
pub(crate) fn open_input(path: &Path, progress: bool) -> Result<Box<dyn Read>> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_line_definition_is_consistent() {
        Cli::command().debug_assert();
    }
}
