//! Tracking a set of recordings on every core and summarising the scores per class: the
//! engine behind `strider-agent eval`, and the accuracy tests over whole folders.
//!
//! Each recording is read once and tracked by every configuration asked for (the engines,
//! with and without the magnetometer); recordings run in parallel, results come back in
//! the recordings' order. A recording that cannot be tracked is a result too (its error),
//! never a row quietly missing from the table.

use crate::eval::{self, Class, Recording, Score};
use crate::input::{self, Units};
use crate::track;
use anyhow::{Context, Result};
use rayon::prelude::*;
use strider_tracker::{Engine, TrackerConfig};

/// One tracking of one recording.
#[derive(Debug, Clone)]
pub struct Run {
    /// The engine that tracked.
    pub engine: Engine,
    /// Whether the magnetometer was used.
    pub magnetometer: bool,
    /// The scores, or why there is no track.
    pub outcome: Result<Score, String>,
}

/// Every run of one recording, the default configuration's first.
#[derive(Debug, Clone)]
pub struct Evaluated<'a> {
    /// The recording.
    pub recording: &'a Recording,
    /// Its runs.
    pub runs: Vec<Run>,
}

/// The runs `eval` makes of a recording: each engine in `engines`, with the magnetometer
/// where the recording has one (and `config` allows it), then without.
pub fn runs_of(rec: &Recording, config: &TrackerConfig, engines: &[Engine]) -> Vec<TrackerConfig> {
    let mut out = vec![];
    for &engine in engines {
        let with = TrackerConfig { engine, ..*config };
        out.push(with);
        if rec.has_magnetometer && config.heading.use_magnetometer {
            let mut no_mag = with;
            no_mag.heading.use_magnetometer = false;
            out.push(no_mag);
        }
    }
    out
}

/// Tracks every recording with each of `configs(recording)`, in parallel over recordings.
/// `each` is called with every track (for plots), on the thread that made it. Fails only
/// when a recording cannot be read at all.
pub fn evaluate<'a>(
    recordings: &'a [Recording],
    configs: impl Fn(&Recording) -> Vec<TrackerConfig> + Sync,
    each: impl Fn(&Recording, usize, &track::Track) -> Result<()> + Sync,
) -> Result<Vec<Evaluated<'a>>> {
    recordings
        .par_iter()
        .map(|rec| {
            let file = std::fs::File::open(&rec.csv)
                .with_context(|| format!("cannot open {}", rec.csv.display()))?;
            let samples = input::read_all(std::io::BufReader::new(file), Units::default())
                .with_context(|| format!("{}", rec.csv.display()))?;
            let mut runs = vec![];
            for (n, c) in configs(rec).into_iter().enumerate() {
                let outcome =
                    match track::track(samples.iter().copied().map(Ok), c, Units::default()) {
                        Ok(t) => {
                            each(rec, n, &t)?;
                            Ok(eval::score(&t, rec))
                        }
                        Err(e) => Err(e.to_string()),
                    };
                let magnetometer = rec.has_magnetometer && c.heading.use_magnetometer;
                runs.push(Run {
                    engine: c.engine,
                    magnetometer,
                    outcome,
                });
            }
            Ok(Evaluated {
                recording: rec,
                runs,
            })
        })
        .collect()
}

/// The scores of one class's recordings (their first run each): medians and extremes.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassSummary {
    /// The class.
    pub class: Class,
    /// Recordings in it.
    pub recordings: usize,
    /// Recordings with truth to score against.
    pub scored: usize,
    /// Median and largest final error (% of the truth path).
    pub final_pct: Option<(f64, f64)>,
    /// Median and largest RMS error (m).
    pub rms_m: Option<(f64, f64)>,
    /// Median and largest |distance error| (%), footprint truth only.
    pub abs_distance_pct: Option<(f64, f64)>,
    /// The least share of footprints that found their stance (%), footprint truth only.
    pub least_matched_pct: Option<f64>,
    /// Median and largest loop closure (% of the distance walked), loops without truth.
    pub closure_pct: Option<(f64, f64)>,
    /// Recordings that could not be tracked.
    pub failed: usize,
}

/// The median of `v` (the mean of the middle two for an even count); `None` when empty.
pub fn median(v: &[f64]) -> Option<f64> {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2]),
        _ => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
    }
}

fn median_max(v: &[f64]) -> Option<(f64, f64)> {
    Some((
        median(v)?,
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    ))
}

/// One summary per class, in class order, over each recording's first run.
pub fn summarise(results: &[Evaluated<'_>]) -> Vec<ClassSummary> {
    let mut classes: Vec<Class> = results.iter().map(|e| e.recording.class).collect();
    classes.sort();
    classes.dedup();
    classes
        .into_iter()
        .map(|class| {
            let members: Vec<&Evaluated<'_>> = results
                .iter()
                .filter(|e| e.recording.class == class)
                .collect();
            let scores: Vec<&Score> = members
                .iter()
                .filter_map(|e| e.runs.first().and_then(|r| r.outcome.as_ref().ok()))
                .collect();
            let collect = |f: &dyn Fn(&Score) -> Option<f64>| -> Vec<f64> {
                scores.iter().filter_map(|s| f(s)).collect()
            };
            let finals = collect(&|s| s.final_error_pct);
            let matched = collect(&|s| {
                s.truth_found
                    .map(|(a, b)| 100.0 * a as f64 / (b.max(1)) as f64)
            });
            ClassSummary {
                class,
                recordings: members.len(),
                scored: finals.len(),
                final_pct: median_max(&finals),
                rms_m: median_max(&collect(&|s| s.rms_m)),
                abs_distance_pct: median_max(&collect(&|s| s.distance_error_pct.map(f64::abs))),
                least_matched_pct: matched.iter().copied().reduce(f64::min),
                closure_pct: median_max(&collect(&|s| s.closure_pct)),
                failed: members.len() - scores.len(),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::{Gait, Place};

    fn rec(name: &str) -> Recording {
        Recording {
            name: name.to_owned(),
            csv: Default::default(),
            has_magnetometer: false,
            closed_loop: false,
            truth: None,
            class: Class::of(name, None),
        }
    }

    fn scored(final_pct: f64, rms: f64, distance: f64, found: (usize, usize)) -> Run {
        Run {
            engine: Engine::Ekf,
            magnetometer: false,
            outcome: Ok(Score {
                final_error_pct: Some(final_pct),
                rms_m: Some(rms),
                distance_error_pct: Some(distance),
                truth_found: Some(found),
                ..Score::default()
            }),
        }
    }

    fn closed(closure: f64) -> Run {
        Run {
            engine: Engine::Ekf,
            magnetometer: false,
            outcome: Ok(Score {
                closure_pct: Some(closure),
                ..Score::default()
            }),
        }
    }

    #[test]
    fn medians_of_odd_and_even_counts() {
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
    }

    #[test]
    fn a_class_summary_takes_each_recordings_first_run_and_counts_failures() {
        let recs = [
            rec("hall01_walk10m"),
            rec("hall02_walk10m"),
            rec("hall03_walk10m"),
            rec("hall04_run10m"),
            rec("ngimu_loop20m"),
            rec("openshoe_loop70m"),
        ];
        let results = vec![
            Evaluated {
                recording: &recs[0],
                // the second run (another engine) must not count
                runs: vec![
                    scored(1.0, 0.5, -2.0, (10, 10)),
                    scored(9.0, 9.0, 9.0, (1, 10)),
                ],
            },
            Evaluated {
                recording: &recs[1],
                runs: vec![scored(3.0, 0.1, 1.0, (9, 10))],
            },
            Evaluated {
                recording: &recs[2],
                runs: vec![Run {
                    engine: Engine::Ekf,
                    magnetometer: false,
                    outcome: Err("never stands still".into()),
                }],
            },
            Evaluated {
                recording: &recs[3],
                runs: vec![scored(0.5, 0.2, 0.5, (5, 5))],
            },
            Evaluated {
                recording: &recs[4],
                runs: vec![closed(0.1)],
            },
            Evaluated {
                recording: &recs[5],
                runs: vec![closed(0.9)],
            },
        ];
        let s = summarise(&results);
        assert_eq!(s.len(), 3);
        let walk = &s[0];
        assert_eq!(
            walk.class,
            Class {
                place: Place::Hallway,
                gait: Gait::Walk
            }
        );
        assert_eq!((walk.recordings, walk.scored, walk.failed), (3, 2, 1));
        assert_eq!(walk.final_pct, Some((2.0, 3.0)));
        assert_eq!(walk.rms_m, Some((0.3, 0.5)));
        assert_eq!(walk.abs_distance_pct, Some((1.5, 2.0)));
        assert_eq!(walk.least_matched_pct, Some(90.0));
        assert_eq!(walk.closure_pct, None);
        assert_eq!(s[1].class.gait, Gait::Run);
        let other = &s[2];
        assert_eq!((other.recordings, other.scored, other.failed), (2, 0, 0));
        assert_eq!(other.final_pct, None);
        assert_eq!(other.closure_pct, Some((0.5, 0.9)));
    }
}
