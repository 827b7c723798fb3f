//! `strider-agent track`: one recording in, its track out (CSV, JSON or GeoJSON), with a
//! plot on request and a one-line summary on stderr.

use super::UnitArgs;
use super::settings::TrackerArgs;
use anyhow::{Context, Result};
use clap::Args;
use std::io::Write;
use std::path::PathBuf;
use strider_agent::input::SampleReader;
use strider_agent::{eval, output, track};

#[derive(Debug, Args)]
pub(crate) struct TrackCmd {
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
    pub(crate) tracker: TrackerArgs,
}

/// Runs `track`.
pub(crate) fn run(cmd: &TrackCmd) -> Result<()> {
    let config = cmd.tracker.config()?;
    let reader = SampleReader::new(super::open_input(&cmd.input, true)?, cmd.units.units())
        .with_context(|| format!("{}", cmd.input.display()))?;
    if let Some(warning) = reader.ignored_columns_warning() {
        eprintln!("strider-agent: warning: {}: {warning}", cmd.input.display());
    }
    let track = track::track(reader, config, cmd.units.units())
        .with_context(|| format!("{}", cmd.input.display()))?;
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
        let name = cmd.input.file_name().map_or_else(
            || "standard input".to_owned(),
            |n| n.to_string_lossy().into_owned(),
        );
        let score = eval::score_against(&track, truth.as_ref(), false);
        let title = strider_agent::plot::title(&name, &score);
        strider_agent::plot::plot(&track, truth.as_ref(), &title, plot)?;
        eprintln!("plot: {}", plot.display());
    }
    if track.peak_rate_rad_s > track::IMPLAUSIBLE_RATE_RAD_S {
        // a knock (under 0.2 s over the limit): the unit would have been refused
        eprintln!(
            "strider-agent: warning: the gyro read up to {:.0} rad/s for a moment, and a foot turns at up to about 30: a knock, or a faulty sensor?",
            track.peak_rate_rad_s
        );
    }
    if let Some(file) = cmd.tracker.calibration_file()
        && track.field.misfit()
    {
        eprintln!(
            "strider-agent: warning: the calibration {} does not fit this recording's \
             magnetometer: the field it corrects varies by {:.0} % (as read, {:.0} %), where \
             a fitting one is nearly constant. Was it made for this sensor, from a recording \
             turned about every axis (docs/calibration.md)? Headings from it are suspect",
            file.display(),
            track.field.corrected.variation() * 100.0,
            track.field.raw.variation() * 100.0
        );
    }
    eprintln!("{}", summary(&track));
    Ok(())
}

/// `N strides (gaits), distance, duration (samples); stairs; north`.
fn summary(track: &track::Track) -> String {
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
    format!(
        "{} strides{gaits}, {:.2} m, {:.1} s ({} samples){stairs}; north: {}",
        track.strides.len(),
        track.distance_m(),
        track.duration_s,
        track.samples,
        output::north_name(track.north)
    )
}
