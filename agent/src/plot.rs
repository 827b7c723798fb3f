//! Plots of a track: the stances seen from above (east across, north up, equal axes, in
//! metres) beside the height over time, with the truth when there is one. SVG or PNG,
//! chosen by the file's extension.
//!
//! The truth is read with its `x` as north and `-y` as east (as the simulator writes it),
//! then turned about the start by the least-squares rotation onto the track's stances
//! nearest in time, as `eval` aligns it to score it.
//!
//! Both formats have the same text: the title (the recording and its scores), axes in
//! metres and seconds, and a legend (estimate, truth, start, end). PNG text is drawn by
//! ab_glyph from DejaVu Sans compiled into the binary: no font library, no system fonts,
//! so static builds draw it too.

use crate::eval::{Score, Truth};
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
const SIZE: (u32, u32) = (1200, 600);

/// The family every text of a plot is drawn in; registered once, from DejaVu Sans.
const FONT: &str = "sans-serif";

fn register_font() -> Result<(), String> {
    static REGISTERED: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
                .map_err(|_| "the embedded font does not load".to_owned())
        })
        .clone()
}

/// A plot's title: the recording's name and its scores (those it has).
pub fn title(name: &str, score: &Score) -> String {
    let mut parts = vec![format!(
        "{} strides, {:.1} m",
        score.strides, score.distance_m
    )];
    if let Some(e) = score.final_error_pct {
        parts.push(format!("final error {e:.2} % of the path"));
    }
    if let Some(r) = score.rms_m {
        parts.push(format!("RMS {r:.2} m"));
    }
    if let Some(c) = score.closure_pct {
        parts.push(format!("closure {c:.2} %"));
    }
    format!("{name}: {}", parts.join(", "))
}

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
    register_font().map_err(fail)?;
    match ext.as_deref() {
        Some("svg") => {
            let root = SVGBackend::new(path, SIZE).into_drawing_area();
            draw(&root, &est, truth.as_deref(), title).map_err(|e| fail(e.to_string()))?;
            root.present().map_err(|e| fail(e.to_string()))
        }
        Some("png") => {
            let root = BitMapBackend::new(path, SIZE).into_drawing_area();
            draw(&root, &est, truth.as_deref(), title).map_err(|e| fail(e.to_string()))?;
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
    title: &str,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let root = root.titled(title, (FONT, 20))?;
    let (plan, height) = root.split_horizontally(SIZE.1);
    let all = || est.iter().chain(truth.unwrap_or_default());
    let start_colour = RGBColor(0, 150, 0);

    // from above, equal axes: one span for both
    let (e0, e1) = range(all().map(|p| p.1[1]), 2.0);
    let (n0, n1) = range(all().map(|p| p.1[0]), 2.0);
    let half = (e1 - e0).max(n1 - n0) / 2.0;
    let (ec, nc) = ((e0 + e1) / 2.0, (n0 + n1) / 2.0);
    let mut chart = ChartBuilder::on(&plan)
        .margin(12)
        .caption("from above", (FONT, 16))
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(ec - half..ec + half, nc - half..nc + half)?;
    chart
        .configure_mesh()
        .x_desc("east (m)")
        .y_desc("north (m)")
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 14))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    if let Some(truth) = truth {
        chart
            .draw_series(LineSeries::new(
                truth.iter().map(|p| (p.1[1], p.1[0])),
                RED.stroke_width(2),
            ))?
            .label("truth")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], RED.stroke_width(2)));
    }
    chart.draw_series(
        est.iter()
            .map(|p| Circle::new((p.1[1], p.1[0]), 2, BLUE.filled())),
    )?;
    chart
        .draw_series(LineSeries::new(
            est.iter().map(|p| (p.1[1], p.1[0])),
            BLUE.stroke_width(2),
        ))?
        .label("estimate")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLUE.stroke_width(2)));
    if let (Some(first), Some(last)) = (est.first(), est.last()) {
        chart
            .draw_series([Circle::new(
                (first.1[1], first.1[0]),
                6,
                start_colour.filled(),
            )])?
            .label("start")
            .legend(move |(x, y)| Circle::new((x + 8, y), 5, start_colour.filled()));
        chart
            .draw_series([Cross::new((last.1[1], last.1[0]), 7, BLACK.stroke_width(3))])?
            .label("end")
            .legend(|(x, y)| Cross::new((x + 8, y), 5, BLACK.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;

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
    let mut chart = ChartBuilder::on(&height)
        .margin(12)
        .caption("height over time", (FONT, 16))
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(t0..t1, u0..u1)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("up (m)")
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 14))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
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
