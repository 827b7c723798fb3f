//! Compares stance detectors (fixed threshold, the gait-following threshold, SHOE) by running the
//! tracker with each over every recording of one or more folders and scoring the tracks
//! with `strider_agent::eval`, as `strider-agent eval` does.
//!
//! `cargo run --release -p strider-agent --example stance_compare -- DIR... [--only NAME]`
//!
//! Besides eval's scores it counts stances against truth stance times: footprint times
//! (gd*, simulated walks) or, for motion-capture truth, the local minima of the foot's
//! speed (one per step). A truth stance is found when an estimated stance is within
//! `eval::MATCH_WINDOW_S` of it; an estimated stance with no truth stance that near is
//! false.

use std::path::PathBuf;
use strider_agent::eval::{self, MATCH_WINDOW_S, Recording, Truth};
use strider_agent::input::{SampleReader, Units};
use strider_agent::track::{Track, track};
use strider_tracker::stance::{AdaptiveThreshold, ShoeConfig};
use strider_tracker::{StanceMetric, TrackerConfig};

fn variants() -> Vec<(String, TrackerConfig)> {
    let mut fixed = TrackerConfig::default();
    fixed.stance.adaptive = None;
    fixed.stance.min_stance_s = 0.06;
    let mut out = vec![
        ("fixed 0.9".to_owned(), fixed),
        (
            "gait-following (default)".to_owned(),
            TrackerConfig::default(),
        ),
    ];
    for ratio in [1.6, 2.5] {
        let mut c = TrackerConfig::default();
        c.stance.adaptive = Some(AdaptiveThreshold {
            floor_ratio: ratio,
            ..AdaptiveThreshold::default()
        });
        out.push((format!("gait-following, floor ratio {ratio}"), c));
    }
    for gamma in [1e5, 3e5, 1e6, 3e6] {
        let mut c = TrackerConfig::default();
        c.stance.metric = StanceMetric::Shoe;
        c.stance.adaptive = None;
        c.stance.shoe = ShoeConfig {
            gamma,
            ..ShoeConfig::default()
        };
        out.push((format!("shoe gamma {gamma:.0e}"), c));
    }
    out
}

/// Truth stance times (s): footprints, or the foot's speed minima in motion capture.
fn truth_times(rec: &Recording) -> Option<Vec<f64>> {
    match rec.truth.as_ref()? {
        Truth::Footprints(fp) => Some(fp.iter().map(|(t, _)| *t).collect()),
        Truth::Vicon(v) => Some(speed_minima(v)),
    }
}

/// Local minima of the horizontal speed, slowest within +-0.3 s and under 0.3 m/s (the rule
/// of `eval::vicon_path_length`).
fn speed_minima(v: &[(f64, [f64; 3])]) -> Vec<f64> {
    let speed: Vec<f64> = v
        .windows(2)
        .map(|w| {
            let d = ((w[1].1[0] - w[0].1[0]).powi(2) + (w[1].1[1] - w[0].1[1]).powi(2)).sqrt();
            d / (w[1].0 - w[0].0).max(1e-9)
        })
        .collect();
    let dt = (v[v.len() - 1].0 - v[0].0) / (v.len() - 1) as f64;
    let half = ((0.3 / dt).round() as usize).max(1);
    (0..speed.len())
        .filter(|&i| {
            let (lo, hi) = (i.saturating_sub(half), (i + half + 1).min(speed.len()));
            (lo..hi).min_by(|&a, &b| speed[a].total_cmp(&speed[b])) == Some(i) && speed[i] < 0.3
        })
        .map(|i| v[i].0)
        .collect()
}

/// Estimated stance intervals (s), the standing start first.
fn stance_intervals(t: &Track) -> Vec<(f64, f64)> {
    let mut out = vec![(t.standing.t_s, t.standing.end_s)];
    for (i, s) in t.strides.iter().enumerate() {
        let end = t
            .strides
            .get(i + 1)
            .map_or(t.duration_s + t.standing.t_s, |n| n.t_depart_s);
        out.push((s.t_end_s, end));
    }
    out
}

fn near(t: f64, (a, b): (f64, f64)) -> bool {
    (a - t).max(t - b) <= MATCH_WINDOW_S
}

/// (truth stances found, truth stances, false estimated stances).
fn stance_counts(track: &Track, truth: &[f64]) -> (usize, usize, usize) {
    let est = stance_intervals(track);
    let found = truth
        .iter()
        .filter(|&&t| est.iter().any(|&s| near(t, s)))
        .count();
    let false_ = est
        .iter()
        .filter(|&&s| !truth.iter().any(|&t| near(t, s)))
        .count();
    (found, truth.len(), false_)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let only = args
        .iter()
        .position(|a| a == "--only")
        .and_then(|i| args.get(i + 1).cloned());
    let dirs: Vec<PathBuf> = args
        .iter()
        .enumerate()
        .filter(|(i, a)| !a.starts_with("--") && (*i == 0 || args[i - 1] != "--only"))
        .map(|(_, a)| PathBuf::from(a))
        .collect();
    println!(
        "| recording | detector | strides | stances found | false stances | final error % | RMS m | distance error % | closure % |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for dir in dirs {
        for rec in eval::recordings(&dir)? {
            if only
                .as_ref()
                .is_some_and(|o| !rec.name.contains(o.as_str()))
            {
                continue;
            }
            for (name, config) in variants() {
                let file = std::fs::File::open(&rec.csv)?;
                let reader = SampleReader::new(std::io::BufReader::new(file), Units::default())?;
                let row = match track(reader, config, Units::default()) {
                    Ok(t) => row(&rec, &t),
                    Err(e) => format!("no track: {e}"),
                };
                println!("| {} | {name} | {row}", rec.name);
            }
        }
    }
    Ok(())
}

fn row(rec: &Recording, t: &Track) -> String {
    let s = eval::score(t, rec);
    let opt = |v: Option<f64>, d: usize| v.map_or(String::new(), |x| format!("{x:.d$}"));
    let (found, fls) = match truth_times(rec) {
        Some(times) => {
            let (f, n, x) = stance_counts(t, &times);
            (format!("{f}/{n}"), x.to_string())
        }
        None => (String::new(), String::new()),
    };
    format!(
        "{} | {found} | {fls} | {} | {} | {} | {} |",
        s.strides,
        opt(s.final_error_pct, 3),
        opt(s.rms_m, 3),
        opt(s.distance_error_pct, 2),
        opt(s.closure_pct, 3)
    )
}
