//! Plots of a track: the stances seen from above (east across, north up, equal axes, in
//! metres) beside the height over time, with the truth when there is one. SVG or PNG,
//! chosen by the file's extension.
//!
//! The truth is read with its `x` as north and `-y` as east (as the simulator writes it),
//! then turned about the start by the least-squares rotation onto the track's stances
//! nearest in time, as `eval` aligns it to score it. PNG has no text: the build links no font library (the
//! binaries are static), so titles and axis labels appear in SVG only.

use crate::eval::Truth;
use crate::track::Track;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// Why a plot was not written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The extension names no supported format.
    #[error("{0}: plots are .svg or .png")]
    Format(String),
    /// Drawing or writing failed.
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The file.
        path: String,
        /// What the backend said.
        message: String,
    },
}

/// The plot's size in pixels.
const SIZE: (u32, u32) = (1200, 560);

/// A series: time (s), north, east, up (m).
type Points = Vec<(f64, [f64; 3])>;

/// Draws `track` (and `truth`) to `path` (`.svg` or `.png`).
pub fn plot(
    track: &Track,
    truth: Option<&Truth>,
    title: &str,
    path: &Path,
) -> Result<(), PlotError> {
    let name = path.display().to_string();
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let est: Points = track.stances().collect();
    let truth: Option<Points> = truth.map(|t| {
        let points: Points = match t {
            Truth::Footprints(f) => f
                .iter()
                .map(|&(t, [x, y])| (t, [x, -y, f64::NAN]))
                .collect(),
            Truth::Vicon(v) => v.iter().map(|&(t, [x, y, z])| (t, [x, -y, z])).collect(),
        };
        align(points, &est)
    });
    let fail = |message: String| PlotError::Draw {
        path: name.clone(),
        message,
    };
    match ext.as_deref() {
        Some("svg") => {
            let root = SVGBackend::new(path, SIZE).into_drawing_area();
            draw(&root, &est, truth.as_deref(), Some(title)).map_err(|e| fail(e.to_string()))?;
            root.present().map_err(|e| fail(e.to_string()))
        }
        Some("png") => {
            let root = BitMapBackend::new(path, SIZE).into_drawing_area();
            draw(&root, &est, truth.as_deref(), None).map_err(|e| fail(e.to_string()))?;
            root.present().map_err(|e| fail(e.to_string()))
        }
        _ => Err(PlotError::Format(name)),
    }
}

/// Truth points within this time of a stance are paired with it for the alignment (s).
const PAIR_WINDOW_S: f64 = 1.0;

/// `truth` turned about the origin onto `est`: the rotation that best maps the truth
/// points onto the stances nearest in time (least squares); unchanged without pairs.
fn align(truth: Points, est: &[(f64, [f64; 3])]) -> Points {
    let pairs: Vec<([f64; 2], [f64; 2])> = truth
        .iter()
        .filter_map(|(t, p)| {
            let (dt, e) = est
                .iter()
                .map(|(te, e)| ((te - t).abs(), e))
                .min_by(|a, b| a.0.total_cmp(&b.0))?;
            (dt <= PAIR_WINDOW_S).then_some(([p[0], p[1]], [e[0], e[1]]))
        })
        .collect();
    if pairs.is_empty() {
        return truth;
    }
    let angle = crate::eval::best_rotation(&pairs);
    let (s, c) = angle.sin_cos();
    truth
        .into_iter()
        .map(|(t, [n, e, u])| (t, [c * n - s * e, s * n + c * e, u]))
        .collect()
}

/// The range of `values` (finite ones), padded by 5 % and at least `min_span` wide.
fn range(values: impl Iterator<Item = f64>, min_span: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-min_span / 2.0, min_span / 2.0);
    }
    let mid = (lo + hi) / 2.0;
    let half = ((hi - lo) * 1.05).max(min_span) / 2.0;
    (mid - half, mid + half)
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    est: &[(f64, [f64; 3])],
    truth: Option<&[(f64, [f64; 3])]>,
    title: Option<&str>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let root = match title {
        Some(t) => root.titled(t, ("sans-serif", 22))?,
        None => root.clone(),
    };
    let (plan, height) = root.split_horizontally(SIZE.1);
    let text = title.is_some();
    let all = || est.iter().chain(truth.unwrap_or_default());

    // from above, equal axes: one span for both
    let (e0, e1) = range(all().map(|p| p.1[1]), 2.0);
    let (n0, n1) = range(all().map(|p| p.1[0]), 2.0);
    let half = (e1 - e0).max(n1 - n0) / 2.0;
    let (ec, nc) = ((e0 + e1) / 2.0, (n0 + n1) / 2.0);
    let mut builder = ChartBuilder::on(&plan);
    builder.margin(12);
    if text {
        builder
            .caption("from above (m)", ("sans-serif", 16))
            .x_label_area_size(36)
            .y_label_area_size(48);
    }
    let mut chart = builder.build_cartesian_2d(ec - half..ec + half, nc - half..nc + half)?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("east (m)").y_desc("north (m)");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.light_line_style(WHITE.mix(0.0)).draw()?;
    if let Some(truth) = truth {
        let s = chart.draw_series(LineSeries::new(
            truth.iter().map(|p| (p.1[1], p.1[0])),
            RED.stroke_width(2),
        ))?;
        if text {
            s.label("truth")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], RED));
        }
    }
    chart.draw_series(
        est.iter()
            .map(|p| Circle::new((p.1[1], p.1[0]), 2, BLUE.filled())),
    )?;
    let s = chart.draw_series(LineSeries::new(
        est.iter().map(|p| (p.1[1], p.1[0])),
        BLUE.stroke_width(2),
    ))?;
    if text {
        s.label("track")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLUE));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }

    // height over time
    let with_height: Vec<(f64, f64)> = truth
        .unwrap_or_default()
        .iter()
        .filter(|p| p.1[2].is_finite())
        .map(|p| (p.0, p.1[2]))
        .collect();
    let (t0, t1) = range(all().map(|p| p.0), 1.0);
    let (u0, u1) = range(
        est.iter()
            .map(|p| p.1[2])
            .chain(with_height.iter().map(|p| p.1)),
        1.0,
    );
    let mut builder = ChartBuilder::on(&height);
    builder.margin(12);
    if text {
        builder
            .caption("height over time", ("sans-serif", 16))
            .x_label_area_size(36)
            .y_label_area_size(48);
    }
    let mut chart = builder.build_cartesian_2d(t0..t1, u0..u1)?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("time (s)").y_desc("up (m)");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.light_line_style(WHITE.mix(0.0)).draw()?;
    if !with_height.is_empty() {
        chart.draw_series(LineSeries::new(with_height, RED.stroke_width(2)))?;
    }
    chart.draw_series(LineSeries::new(
        est.iter().map(|p| (p.0, p.1[2])),
        BLUE.stroke_width(2),
    ))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{align, range};

    #[test]
    fn the_truth_is_turned_onto_the_track() {
        // the truth walks north, the track east: a quarter turn apart
        let truth = vec![
            (0.0, [0.0, 0.0, 0.0]),
            (1.0, [1.0, 0.0, 0.0]),
            (2.0, [2.0, 0.0, 0.0]),
        ];
        let est = [
            (0.0, [0.0, 0.0, 0.0]),
            (1.0, [0.0, 1.0, 0.0]),
            (2.0, [0.0, 2.0, 0.0]),
        ];
        let turned = align(truth, &est);
        assert!(
            (turned[2].1[0]).abs() < 1e-9 && (turned[2].1[1] - 2.0).abs() < 1e-9,
            "{turned:?}"
        );
    }

    #[test]
    fn ranges_are_padded_and_never_empty() {
        let (lo, hi) = range([1.0, 3.0].into_iter(), 0.5);
        assert!(lo < 1.0 && hi > 3.0);
        assert_eq!(range(std::iter::empty(), 2.0), (-1.0, 1.0));
        assert_eq!(range([f64::NAN, 5.0].into_iter(), 2.0), (4.0, 6.0));
    }
}
