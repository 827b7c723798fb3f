//! `strider-agent demo`: a walk from the paper's experiments, simulated with realistic MEMS
//! errors, tracked and compared with its exact truth. Needs no hardware and no data.
//!
//! As a responder would, the demo first calibrates the sensor (Section III-E) from a
//! simulated session of turning it in the hand (the same simulated device: same seed), then
//! tracks the walk with that calibration.

use anyhow::{Context, Result};
use clap::Args;
use std::io::Write;
use strider_agent::input::Units;
use strider_agent::track::{Track, track};
use strider_sim::{ErrorPreset, Gait, SimConfig, WalkPath, simulate};
use strider_tracker::{Sample, TrackerConfig};

/// Simulate one of the paper's walks, track it and show how close the track comes.
#[derive(Debug, Args)]
pub(crate) struct DemoCmd {
    /// A built-in path (square, rectangle, j, track, stairs, figure8) or a path file.
    #[arg(long, default_value = "square")]
    path: String,
    /// Gait: walk, fast, run or shuffle.
    #[arg(long, default_value = "walk")]
    gait: Gait,
    /// Sensor errors: none, tactical, mems or consumer.
    #[arg(long, default_value = "mems")]
    errors: ErrorPreset,
    /// Seed of the simulated sensor's errors.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// Runs the demo, printing a short report on standard output.
pub(crate) fn run(cmd: &DemoCmd) -> Result<()> {
    let path = WalkPath::resolve(&cmd.path).with_context(|| format!("no path `{}`", cmd.path))?;
    let mut config = SimConfig::new(cmd.gait.params(), cmd.errors);
    config.seed = cmd.seed;
    let turns = WalkPath::builtin("calibration-turns").context("the calibration path")?;
    let turning = simulate(&turns, &config).context("the calibration simulation failed")?;
    let fitted = strider_agent::calibrate::fit(
        &samples_of(&turning.samples)?,
        0.1,
        1.0,
        &strider_agent::calibrate::Part::ALL,
    );
    anyhow::ensure!(
        fitted.refused.is_empty(),
        "the simulated calibration was refused: {:?}",
        fitted.refused
    );
    let sim = simulate(&path, &config).context("the simulation failed")?;
    let tracker_config = TrackerConfig {
        calibration: fitted.calibration,
        ..TrackerConfig::default()
    };
    let samples = samples_of(&sim.samples)?.into_iter().map(Ok);
    let t = track(samples, tracker_config, Units::default())
        .context("the tracker found no standing start")?;
    let footprints = sim.footprints();
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "Strider demo: the `{}` walk ({} gait), {} errors, seed {}: {} samples at {} Hz over {:.1} s",
        path.name,
        cmd.gait,
        cmd.errors,
        cmd.seed,
        sim.samples.len(),
        config.rate_hz,
        sim.duration_s()
    )?;
    writeln!(
        out,
        "\ncalibration from {:.0} s of turning the sensor:",
        turning.duration_s()
    )?;
    for line in &fitted.report {
        writeln!(out, "  {line}")?;
    }
    report(&mut out, &t, &footprints, sim.horizontal_path_length_m())?;
    Ok(())
}

fn samples_of(imu: &[strider_sim::ImuSample]) -> Result<Vec<Sample>> {
    imu.iter()
        .map(|s| {
            Sample::new(s.t_s, s.accel, s.gyro, s.mag).context("a simulated sample is not finite")
        })
        .collect()
}

fn report(out: &mut impl Write, t: &Track, truth: &[[f64; 3]], length_m: f64) -> Result<()> {
    let est: Vec<[f64; 3]> = t.stances().map(|(_, p)| p).collect();
    writeln!(
        out,
        "\n stance |   tracked north, east, up (m)   |     truth north, east, up (m)   | error (m)"
    )?;
    let n = est.len().min(truth.len());
    let step = (n / 12).max(1);
    for i in (0..n).step_by(step).chain(std::iter::once(n - 1)) {
        let (e, r) = (est[i], truth[i]);
        let err = ((e[0] - r[0]).powi(2) + (e[1] - r[1]).powi(2)).sqrt();
        writeln!(
            out,
            " {i:>6} | {:>9.3} {:>9.3} {:>9.3}   | {:>9.3} {:>9.3} {:>9.3}   | {err:.3}",
            e[0], e[1], e[2], r[0], r[1], r[2]
        )?;
    }
    let (e, r) = (est[n - 1], truth[n - 1]);
    let final_err = ((e[0] - r[0]).powi(2) + (e[1] - r[1]).powi(2)).sqrt();
    writeln!(
        out,
        "\n{} strides tracked of {} walked, {:.2} m of {:.2} m; the track ends {:.3} m from the truth: {:.2} % of the distance (the paper: about 2 %)",
        t.strides.len(),
        truth.len().saturating_sub(1),
        t.distance_m(),
        length_m,
        final_err,
        final_err / length_m * 100.0
    )?;
    Ok(())
}
