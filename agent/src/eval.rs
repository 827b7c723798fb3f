//! Scoring tracks against truth, as `../shared/data/README.md` describes: frames (x =
//! north, y = -east, z up), matching of stances to truth, the one rotation about the start
//! that best fits the matched points, then final error, RMS error, closure and distance
//! error.

use crate::track::Track;
use anyhow::{Context, Result, bail};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// A footprint is matched to the estimated stance nearest in time, within this (s).
pub const MATCH_WINDOW_S: f64 = 0.6;

/// The truth that comes with a recording.
#[derive(Debug, Clone, PartialEq)]
pub enum Truth {
    /// One footprint per stance: time of the stance's last sample (s) and (x, y) (m).
    Footprints(Vec<(f64, [f64; 2])>),
    /// Motion-capture foot positions: time (s) and (x, y, z) (m).
    Vicon(Vec<(f64, [f64; 3])>),
}

/// A recording described by a sidecar JSON.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The recording's name (the sidecar's stem).
    pub name: String,
    /// Its IMU CSV.
    pub csv: PathBuf,
    /// Whether it has magnetometer columns.
    pub has_magnetometer: bool,
    /// Whether the walk returns to its start.
    pub closed_loop: bool,
    /// Its truth, if any.
    pub truth: Option<Truth>,
    /// What kind of walk it is, where.
    pub class: Class,
}

/// Where a recording was made: the setting its truth and its walks come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Place {
    /// Indoor hallways with footprint truth (`hall*`, `gd*`).
    Hallway,
    /// A motion-capture room (`vicon_*`, `pyshoe_vicon_*`).
    MotionCapture,
    /// Anything else (loops and lines without per-stride truth, simulations).
    Other,
}

/// The motion of a recording, from its sidecar's `gait` or else its name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Gait {
    /// Walking, at any pace.
    Walk,
    /// Running.
    Run,
    /// Walking and running.
    Mixed,
    /// Crawling on hands and knees.
    Crawl,
    /// Small slow steps.
    Slow,
    /// Slow mixed motion, or a class the sidecar names that is none of these.
    Other,
}

/// A recording's class: place and gait ("hallway walk", "motion capture run").
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Class {
    /// Where.
    pub place: Place,
    /// What motion.
    pub gait: Gait,
}

impl Class {
    /// The class of the recording called `name` whose sidecar says `gait` (if it does).
    pub fn of(name: &str, gait: Option<&str>) -> Self {
        let place = if name.starts_with("hall") || name.starts_with("gd") {
            Place::Hallway
        } else if name.contains("vicon") {
            Place::MotionCapture
        } else {
            Place::Other
        };
        let token = |t: &str| name.split(['_', '-', '.']).any(|w| w.starts_with(t));
        let gait = match gait {
            Some(g) => Gait::parse(g),
            None if token("run") => Gait::Run,
            None if token("mixed") => Gait::Mixed,
            None if token("crawl") => Gait::Crawl,
            None if token("slow") => Gait::Slow,
            None => Gait::Walk,
        };
        Self { place, gait }
    }
}

impl Gait {
    fn parse(s: &str) -> Self {
        match s {
            "walk" => Self::Walk,
            "run" => Self::Run,
            "mixed" => Self::Mixed,
            "crawl" => Self::Crawl,
            "slow" => Self::Slow,
            _ => Self::Other,
        }
    }

    /// The name used in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Walk => "walk",
            Self::Run => "run",
            Self::Mixed => "mixed",
            Self::Crawl => "crawl",
            Self::Slow => "slow",
            Self::Other => "other",
        }
    }
}

impl std::fmt::Display for Class {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let place = match self.place {
            Place::Hallway => "hallway",
            Place::MotionCapture => "motion capture",
            Place::Other => "other",
        };
        write!(f, "{place} {}", self.gait.as_str())
    }
}

#[derive(Deserialize)]
struct Sidecar {
    file: String,
    #[serde(default)]
    has_magnetometer: bool,
    #[serde(default)]
    truth_file: Option<String>,
    #[serde(default)]
    ground_truth: Option<GroundTruth>,
    #[serde(default)]
    gait: Option<String>,
}

#[derive(Deserialize)]
struct GroundTruth {
    #[serde(default)]
    closed_loop: bool,
}

/// Every recording in `dir` that has a sidecar JSON naming its CSV, sorted by name.
pub fn recordings(dir: &Path) -> Result<Vec<Recording>> {
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))?;
    let mut out = vec![];
    for entry in entries {
        let path = entry?.path();
        if path.extension().and_then(|e| e.to_str()) != Some("json") {
            continue;
        }
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        if !is_sidecar(&path, &text) {
            continue;
        }
        let sidecar = serde_json::from_str::<Sidecar>(&text).with_context(|| {
            format!(
                "{} is a recording's sidecar (beside its CSV, or with a sidecar's fields) but cannot be read",
                path.display()
            )
        })?;
        let name = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_owned();
        let truth = match &sidecar.truth_file {
            Some(f) => Some(read_truth(&dir.join(f))?),
            None => None,
        };
        out.push(Recording {
            csv: dir.join(&sidecar.file),
            has_magnetometer: sidecar.has_magnetometer,
            closed_loop: sidecar.ground_truth.is_some_and(|g| g.closed_loop),
            truth,
            class: Class::of(&name, sidecar.gait.as_deref()),
            name,
        });
    }
    out.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(out)
}

/// Whether the JSON file at `path` describes a recording: it stands beside a CSV of the
/// same name, or has a field only a sidecar has. Other JSON files (a calibration, say) are
/// left alone; a sidecar that does not parse is an error, not a recording quietly missing
/// from the table.
fn is_sidecar(path: &Path, text: &str) -> bool {
    const FIELDS: [&str; 5] = [
        "file",
        "truth_file",
        "has_magnetometer",
        "ground_truth",
        "columns",
    ];
    path.with_extension("csv").is_file()
        || serde_json::from_str::<serde_json::Value>(text).is_ok_and(|v| {
            v.as_object()
                .is_some_and(|o| FIELDS.iter().any(|f| o.contains_key(*f)))
        })
}

/// Reads a truth CSV: `t_s,x,y,z,stride` (footprints), `t_s,x,y,z` (motion capture), or
/// the simulator's `t_s,north_m,east_m,up_m,heading_deg,phase` (one row per sample; its
/// footprints are the last row of each stance, in the same x = north, y = -east frame).
pub fn read_truth(path: &Path) -> Result<Truth> {
    let mut reader =
        csv::Reader::from_path(path).with_context(|| format!("cannot open {}", path.display()))?;
    let header = reader.headers()?.clone();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .with_context(|| format!("{}: no `{name}` column", path.display()))
    };
    if header.iter().any(|h| h == "phase") {
        return read_simulated_truth(
            path,
            &mut reader,
            [col("t_s")?, col("north_m")?, col("east_m")?, col("phase")?],
        );
    }
    let footprints = header.iter().any(|h| h == "stride");
    let (it, ix, iy, iz) = (col("t_s")?, col("x")?, col("y")?, col("z")?);
    let mut rows = vec![];
    for (i, record) in reader.records().enumerate() {
        let record = record?;
        let num = |k: usize| number(path, i + 2, &record[k]);
        rows.push((num(it)?, [num(ix)?, num(iy)?, num(iz)?]));
    }
    if rows.is_empty() {
        bail!("{}: no truth rows", path.display());
    }
    Ok(if footprints {
        Truth::Footprints(rows.into_iter().map(|(t, p)| (t, [p[0], p[1]])).collect())
    } else {
        Truth::Vicon(rows)
    })
}

fn number(path: &Path, line: usize, text: &str) -> Result<f64> {
    text.trim()
        .parse::<f64>()
        .with_context(|| format!("{} line {line}: `{text}` is not a number", path.display()))
}

fn read_simulated_truth(
    path: &Path,
    reader: &mut csv::Reader<std::fs::File>,
    [it, in_, ie, ip]: [usize; 4],
) -> Result<Truth> {
    let mut footprints = vec![];
    let mut last_stance: Option<(f64, [f64; 2])> = None;
    for (i, record) in reader.records().enumerate() {
        let record = record?;
        let stance = &record[ip] == "stance";
        match (stance, last_stance) {
            (true, _) => {
                let (t, n, e) = (
                    number(path, i + 2, &record[it])?,
                    number(path, i + 2, &record[in_])?,
                    number(path, i + 2, &record[ie])?,
                );
                last_stance = Some((t, [n, -e]));
            }
            (false, Some(f)) => {
                footprints.push(f);
                last_stance = None;
            }
            (false, None) => {}
        }
    }
    footprints.extend(last_stance);
    if footprints.is_empty() {
        bail!("{}: no stance rows", path.display());
    }
    Ok(Truth::Footprints(footprints))
}

/// A track's scores. Percentages are of the truth path length (closure: of the estimated
/// path length).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Score {
    /// Strides emitted.
    pub strides: usize,
    /// Estimated horizontal distance, stance to stance (m).
    pub distance_m: f64,
    /// Final height above the start (m).
    pub final_up_m: f64,
    /// Start-to-end horizontal distance as % of the estimated path (closed loops without truth).
    pub closure_pct: Option<f64>,
    /// Final horizontal error after the best rotation about the start (% of truth path).
    pub final_error_pct: Option<f64>,
    /// RMS horizontal error over the matched points (m).
    pub rms_m: Option<f64>,
    /// Estimated against truth path length (%), footprint truth only.
    pub distance_error_pct: Option<f64>,
    /// Truth path length (m).
    pub truth_path_m: Option<f64>,
    /// Footprints that found their stance, and how many there are.
    pub truth_found: Option<(usize, usize)>,
}

/// One estimated stance: when it began and ended (s) and where it was, in the truth's
/// frame (x = north, y = -east).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Stance {
    start_s: f64,
    end_s: f64,
    xy: [f64; 2],
}

fn stances(track: &Track) -> Vec<Stance> {
    let mut out = vec![Stance {
        start_s: track.standing.t_s,
        end_s: track.standing.end_s,
        xy: [0.0, 0.0],
    }];
    for (i, s) in track.strides.iter().enumerate() {
        let end_s = track
            .strides
            .get(i + 1)
            .map_or(f64::INFINITY, |n| n.t_depart_s);
        out.push(Stance {
            start_s: s.t_end_s,
            end_s,
            xy: [s.position_m.x, -s.position_m.y],
        });
    }
    out
}

/// Time from `t` to the interval `[a, b]` (s): zero inside it.
fn distance_to_interval(t: f64, a: f64, b: f64) -> f64 {
    (a - t).max(t - b).max(0.0)
}

/// The angle (rad) of the rotation about the origin that best maps `est` onto `truth` in
/// the least-squares sense (2-D Procrustes without reflection).
pub fn best_rotation(pairs: &[([f64; 2], [f64; 2])]) -> f64 {
    let (mut dot, mut cross) = (0.0, 0.0);
    for (e, t) in pairs {
        dot += e[0] * t[0] + e[1] * t[1];
        cross += e[0] * t[1] - e[1] * t[0];
    }
    cross.atan2(dot)
}

fn rotate(p: [f64; 2], angle: f64) -> [f64; 2] {
    let (s, c) = angle.sin_cos();
    [c * p[0] - s * p[1], s * p[0] + c * p[1]]
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn path_length(points: impl IntoIterator<Item = [f64; 2]>) -> f64 {
    let mut it = points.into_iter();
    let Some(mut prev) = it.next() else {
        return 0.0;
    };
    it.map(|p| {
        let d = dist(prev, p);
        prev = p;
        d
    })
    .sum()
}

/// Scores `track` against the recording's truth (or closure, for loops without truth).
pub fn score(track: &Track, recording: &Recording) -> Score {
    score_against(track, recording.truth.as_ref(), recording.closed_loop)
}

/// Scores `track` against `truth`, or, for a closed loop without truth, its closure.
pub fn score_against(track: &Track, truth: Option<&Truth>, closed_loop: bool) -> Score {
    let est = stances(track);
    let last = est.last().map_or([0.0, 0.0], |s| s.xy);
    let mut score = Score {
        strides: track.strides.len(),
        distance_m: track.distance_m(),
        final_up_m: track.strides.last().map_or(0.0, |s| s.position_m.z),
        ..Score::default()
    };
    match truth {
        Some(Truth::Footprints(fp)) => score_footprints(&mut score, &est, fp),
        Some(Truth::Vicon(v)) => score_vicon(&mut score, &est, v),
        None if closed_loop && score.distance_m > 0.0 => {
            score.closure_pct = Some(dist(last, [0.0, 0.0]) / score.distance_m * 100.0);
        }
        None => {}
    }
    score
}

fn score_footprints(score: &mut Score, est: &[Stance], fp: &[(f64, [f64; 2])]) {
    let mut pairs = vec![];
    for (t, xy) in fp {
        let nearest = est
            .iter()
            .map(|s| (distance_to_interval(*t, s.start_s, s.end_s), s))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((d, s)) = nearest
            && d <= MATCH_WINDOW_S
        {
            pairs.push((s.xy, *xy));
        }
    }
    let truth_path = path_length(fp.iter().map(|(_, p)| *p));
    score.truth_path_m = Some(truth_path);
    score.truth_found = Some((pairs.len(), fp.len()));
    score.distance_error_pct = Some((score.distance_m - truth_path) / truth_path * 100.0);
    let angle = best_rotation(&pairs);
    score.rms_m = Some(rms(&pairs, angle));
    let final_est = est.last().map_or([0.0, 0.0], |s| s.xy);
    let final_truth = fp.last().map_or([0.0, 0.0], |(_, p)| *p);
    score.final_error_pct = Some(dist(rotate(final_est, angle), final_truth) / truth_path * 100.0);
}

fn rms(pairs: &[([f64; 2], [f64; 2])], angle: f64) -> f64 {
    if pairs.is_empty() {
        return f64::NAN;
    }
    let sum: f64 = pairs
        .iter()
        .map(|(e, t)| dist(rotate(*e, angle), *t).powi(2))
        .sum();
    (sum / pairs.len() as f64).sqrt()
}

/// Linear interpolation of the truth at `t` (clamped to its ends).
fn vicon_at(v: &[(f64, [f64; 3])], t: f64) -> [f64; 3] {
    let i = v.partition_point(|(ti, _)| *ti < t);
    if i == 0 {
        return v[0].1;
    }
    if i >= v.len() {
        return v[v.len() - 1].1;
    }
    let ((t0, a), (t1, b)) = (v[i - 1], v[i]);
    let w = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
    [
        a[0] + w * (b[0] - a[0]),
        a[1] + w * (b[1] - a[1]),
        a[2] + w * (b[2] - a[2]),
    ]
}

/// Path length of motion-capture truth through the local minima of the foot's speed, one
/// per step (m).
pub fn vicon_path_length(v: &[(f64, [f64; 3])]) -> f64 {
    if v.len() < 3 {
        return 0.0;
    }
    let speed: Vec<f64> = v
        .windows(2)
        .map(|w| dist([w[0].1[0], w[0].1[1]], [w[1].1[0], w[1].1[1]]) / (w[1].0 - w[0].0).max(1e-9))
        .collect();
    // a minimum: the slowest sample within +-0.3 s, and slow (under 0.3 m/s)
    let mut points = vec![[v[0].1[0], v[0].1[1]]];
    let dt = (v[v.len() - 1].0 - v[0].0) / (v.len() - 1) as f64;
    let half = ((0.3 / dt).round() as usize).max(1);
    for i in 0..speed.len() {
        let lo = i.saturating_sub(half);
        let hi = (i + half + 1).min(speed.len());
        let slowest = (lo..hi).min_by(|&a, &b| speed[a].total_cmp(&speed[b]));
        if slowest == Some(i) && speed[i] < 0.3 {
            points.push([v[i].1[0], v[i].1[1]]);
        }
    }
    points.push([v[v.len() - 1].1[0], v[v.len() - 1].1[1]]);
    path_length(points)
}

fn score_vicon(score: &mut Score, est: &[Stance], v: &[(f64, [f64; 3])]) {
    // the truth at each estimated stance, in the middle of the stance
    let at = |s: &Stance| {
        let t = if s.end_s.is_finite() {
            0.5 * (s.start_s + s.end_s)
        } else {
            s.start_s + 0.1
        };
        vicon_at(v, t)
    };
    let origin = at(&est[0]);
    let pairs: Vec<([f64; 2], [f64; 2])> = est
        .iter()
        .map(|s| {
            let p = at(s);
            (s.xy, [p[0] - origin[0], p[1] - origin[1]])
        })
        .collect();
    let truth_path = vicon_path_length(v);
    score.truth_path_m = Some(truth_path);
    let angle = best_rotation(&pairs);
    score.rms_m = Some(rms(&pairs, angle));
    if let Some((e, t)) = pairs.last() {
        score.final_error_pct = Some(dist(rotate(*e, angle), *t) / truth_path * 100.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_broken_sidecar_is_an_error_and_other_json_is_left_alone() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path();
        std::fs::write(p.join("walk.csv"), "t_s,ax,ay,az,gx,gy,gz\n").unwrap();
        std::fs::write(p.join("walk.json"), r#"{"file": "walk.csv"}"#).unwrap();
        std::fs::write(
            p.join("calibration.json"),
            r#"{"gyro_bias_rad_s": [0, 0, 0]}"#,
        )
        .unwrap();
        let found = recordings(p).unwrap();
        assert_eq!(found.len(), 1);
        assert_eq!(found[0].name, "walk");
        // a typo in a field a sidecar needs, beside its CSV
        std::fs::write(p.join("walk.json"), r#"{"flie": "walk.csv"}"#).unwrap();
        let err = format!("{:#}", recordings(p).unwrap_err());
        assert!(
            err.contains("walk.json") && err.contains("missing field `file`"),
            "{err}"
        );
        // a sidecar's field, but not JSON a sidecar can be
        std::fs::remove_file(p.join("walk.json")).unwrap();
        std::fs::write(p.join("other.json"), r#"{"file": 3}"#).unwrap();
        let err = format!("{:#}", recordings(p).unwrap_err());
        assert!(err.contains("other.json"), "{err}");
    }

    #[test]
    fn a_class_comes_from_the_sidecar_gait_or_else_the_name() {
        let c = Class::of("hall53_run77m", Some("run"));
        assert_eq!((c.place, c.gait), (Place::Hallway, Gait::Run));
        assert_eq!(c.to_string(), "hallway run");
        let c = Class::of("vicon_20180209_111653_crawl", Some("crawl"));
        assert_eq!(c.to_string(), "motion capture crawl");
        // no sidecar gait: the name's token, else a walk
        assert_eq!(
            Class::of("gd39_spiral98m_mag", None).to_string(),
            "hallway walk"
        );
        assert_eq!(
            Class::of("pyshoe_vicon_20171122_113845", None).to_string(),
            "motion capture walk"
        );
        assert_eq!(Class::of("sim_run_400m", None).gait, Gait::Run);
        assert_eq!(
            Class::of("ngimu_short_loop25m", None).to_string(),
            "other walk"
        );
        // a gait no class has
        assert_eq!(
            Class::of("vicon_x_other", Some("hopping")).gait,
            Gait::Other
        );
    }

    #[test]
    fn best_rotation_undoes_a_known_rotation() {
        let truth = [[1.0, 0.0], [2.0, 1.0], [0.0, 3.0]];
        let angle = 0.7;
        let pairs: Vec<_> = truth.iter().map(|t| (rotate(*t, -angle), *t)).collect();
        assert!((best_rotation(&pairs) - angle).abs() < 1e-12);
        assert!(rms(&pairs, angle) < 1e-12);
    }

    #[test]
    fn a_mirror_image_is_not_fitted_by_a_rotation() {
        // an L mirrored about x: the best rotation still leaves a large error
        let truth = [[1.0, 0.0], [1.0, 1.0]];
        let pairs: Vec<_> = truth.iter().map(|t| ([t[0], -t[1]], *t)).collect();
        let a = best_rotation(&pairs);
        assert!(rms(&pairs, a) > 0.3);
    }

    #[test]
    fn interval_distance_is_zero_inside() {
        assert_eq!(distance_to_interval(1.5, 1.0, 2.0), 0.0);
        assert!((distance_to_interval(0.5, 1.0, 2.0) - 0.5).abs() < 1e-12);
        assert!((distance_to_interval(2.25, 1.0, 2.0) - 0.25).abs() < 1e-12);
    }

    #[test]
    fn vicon_path_goes_through_each_step() {
        // steps of 0.5 m north, each a second long: still for 0.4 s, then moving
        let mut v = vec![];
        for i in 0..200 {
            let t = i as f64 * 0.05;
            let step = t.floor();
            let frac = t - t.floor();
            let x = 0.5 * step
                + if frac < 0.4 {
                    0.0
                } else {
                    0.5 * (frac - 0.4) / 0.6
                };
            v.push((t, [x, 0.0, 0.0]));
        }
        let len = vicon_path_length(&v);
        assert!((len - v[199].1[0]).abs() < 1e-9, "{len}");
    }
}
