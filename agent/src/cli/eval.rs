//! `strider-agent eval`: tracks every recording with a sidecar JSON in some folders (both
//! engines unless `--engine` picks one) and prints the scores against their truth, as
//! markdown tables (per run, then per class) or one JSON object per run.

use super::settings::TrackerArgs;
use anyhow::{Context, Result};
use clap::Args;
use std::io::Write;
use std::path::PathBuf;
use strider_agent::eval;
use strider_agent::evaluation::{self, Evaluated};
use strider_tracker::Engine;

#[derive(Debug, Args)]
pub(crate) struct EvalCmd {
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
    pub(crate) tracker: TrackerArgs,
}

/// How `eval` prints its scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum EvalFormat {
    /// A table per recording and run, then one per class.
    Markdown,
    /// One JSON object per line and run.
    Json,
}

/// Runs `eval`.
pub(crate) fn run(cmd: &EvalCmd) -> Result<()> {
    let config = cmd.tracker.config()?;
    let recordings = recordings(&cmd.dirs)?;
    if let Some(dir) = &cmd.plots {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let engines = engines(cmd.tracker.engine.map(Engine::from), config.engine);
    let results = evaluation::evaluate(
        &recordings,
        |rec| evaluation::runs_of(rec, &config, &engines),
        |rec, n, t| match &cmd.plots {
            Some(dir) if n == 0 => {
                let file = dir.join(format!("{}.{}", rec.name, cmd.plot_format));
                let title = strider_agent::plot::title(&rec.name, &eval::score(t, rec));
                Ok(strider_agent::plot::plot(
                    t,
                    rec.truth.as_ref(),
                    &title,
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
    let failed = no_track(&results);
    anyhow::ensure!(
        failed.is_empty(),
        "{} runs gave no track:\n  {}",
        failed.len(),
        failed.join("\n  ")
    );
    Ok(())
}

/// The recordings of every folder, each of which must hold some.
fn recordings(dirs: &[PathBuf]) -> Result<Vec<eval::Recording>> {
    let mut recordings = vec![];
    for dir in dirs {
        let found = eval::recordings(dir)?;
        anyhow::ensure!(
            !found.is_empty(),
            "no recordings with sidecar JSONs in {}",
            dir.display()
        );
        recordings.extend(found);
    }
    Ok(recordings)
}

/// The engine asked for, or both side by side, the settings' one first.
fn engines(chosen: Option<Engine>, configured: Engine) -> Vec<Engine> {
    match chosen {
        Some(e) => vec![e],
        None => {
            let other = match configured {
                Engine::Paper => Engine::Ekf,
                Engine::Ekf => Engine::Paper,
            };
            vec![configured, other]
        }
    }
}

/// `recording (engine): why` for every run that gave no track.
fn no_track(results: &[Evaluated<'_>]) -> Vec<String> {
    results
        .iter()
        .flat_map(|e| {
            e.runs.iter().filter_map(|r| {
                r.outcome
                    .as_ref()
                    .err()
                    .map(|why| format!("{} ({}): {why}", e.recording.name, r.engine.as_str()))
            })
        })
        .collect()
}

fn write_eval_tables(out: &mut impl Write, results: &[Evaluated<'_>]) -> Result<()> {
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
    for c in evaluation::summarise(results) {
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

fn eval_json(rec: &eval::Recording, r: &evaluation::Run) -> serde_json::Value {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_engines_run_with_the_configured_one_first_unless_one_is_asked_for() {
        assert_eq!(engines(None, Engine::Ekf), [Engine::Ekf, Engine::Paper]);
        assert_eq!(engines(None, Engine::Paper), [Engine::Paper, Engine::Ekf]);
        assert_eq!(engines(Some(Engine::Paper), Engine::Ekf), [Engine::Paper]);
    }
}
