//! Paths: what the walker does, as a list of segments in a local level frame.
//!
//! A path starts at the origin facing `start_heading_deg` (clockwise from true north) and is
//! a list of [`Segment`]s, each continuing from where the last one ended. Headings and turn
//! angles are clockwise from above (a positive turn is to the right). The built-in paths are
//! the paper's experiments (Section IV, Figs. 18-21) plus a few more; see [`WalkPath::builtin`].
//!
//! # File schema (TOML; JSON takes the same keys)
//!
//! ```toml
//! name = "corridor"              # required
//! description = "..."            # optional
//! start_heading_deg = 0.0        # optional, clockwise from true north (default 0)
//!
//! [[segment]]
//! type = "straight"              # walk straight ahead
//! length_m = 20.0
//!
//! [[segment]]
//! type = "turn"                  # change heading; also spelt "arc"
//! angle_deg = 90.0               # positive = right (clockwise)
//! radius_m = 2.0                 # 0 (the default) = a corner turned between two strides
//!
//! [[segment]]
//! type = "pivot"                 # turn on the spot, the foot flat on the floor
//! angle_deg = 180.0
//!
//! [[segment]]
//! type = "pause"                 # stand still
//! seconds = 5.0
//!
//! [[segment]]
//! type = "stairs"                # one flight straight ahead; one stride = two steps
//! steps = 12
//! rise_m = 0.17                  # negative = down
//! run_m = 0.28
//!
//! [[segment]]
//! type = "floors"                # switchback stairs, two flights per floor with landings
//! count = 2
//! height_m = 3.0                 # floor to floor
//! rise_m = 0.17                  # optional (default 0.17): nominal, adjusted to whole steps
//! run_m = 0.28                   # optional (default 0.28)
//! landing_m = 1.2                # optional (default 1.2): width of each U-turn landing
//! turn = "right"                 # optional (default right): side of the U-turns
//! down = false                   # optional (default false)
//!
//! [[segment]]
//! type = "rotate"                # turn the sensor about a fixed axis, standing in place
//! axis = [1.0, 0.0, 0.0]         # north, east, up (normalised)
//! angle_deg = 90.0
//! seconds = 2.0
//!
//! [[disturbance]]                # optional: a region where the indoor field is bent
//! north_m = 10.0
//! east_m = 0.0
//! radius_m = 2.0
//! edge_m = 1.0                   # optional (default 1): width of the smooth fringe
//! angle_deg = 30.0               # rotation of the horizontal field, clockwise
//! strength = 1.3                 # factor on the field's magnitude
//! ```
//!
//! JSON uses `"segments"` and `"disturbances"` (the singular names work too).

use crate::SimError;
use crate::magnetic::Disturbance;
use nalgebra::{Unit, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Which way a switchback turns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// Clockwise seen from above.
    #[default]
    Right,
    /// Counter-clockwise seen from above.
    Left,
}

fn default_rise() -> f64 {
    0.17
}
fn default_run() -> f64 {
    0.28
}
fn default_landing() -> f64 {
    1.2
}

/// One piece of a path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Segment {
    /// Walk straight ahead on the level.
    Straight {
        /// Length (m).
        length_m: f64,
    },
    /// Change heading along an arc of `radius_m`, or between two strides when the radius is 0.
    #[serde(alias = "arc")]
    Turn {
        /// Heading change, positive to the right (degrees).
        angle_deg: f64,
        /// Radius of the walked arc (m); 0 = a corner.
        #[serde(default)]
        radius_m: f64,
    },
    /// Turn on the spot, the foot flat on the floor rotating about its vertical.
    Pivot {
        /// Heading change, positive to the right (degrees).
        angle_deg: f64,
    },
    /// Stand still.
    Pause {
        /// Duration (s).
        seconds: f64,
    },
    /// One straight flight of stairs; the instrumented foot lands on every second step.
    Stairs {
        /// Number of steps.
        steps: u32,
        /// Rise of one step (m), negative going down.
        rise_m: f64,
        /// Run (tread depth) of one step (m).
        run_m: f64,
    },
    /// Switchback stairs: per floor, a flight, a U-turn landing, a flight; between floors
    /// another U-turn landing.
    Floors {
        /// Number of floors climbed (or descended).
        count: u32,
        /// Floor-to-floor height (m).
        height_m: f64,
        /// Nominal step rise (m), adjusted so that a floor is a whole number of steps.
        #[serde(default = "default_rise")]
        rise_m: f64,
        /// Step run (m).
        #[serde(default = "default_run")]
        run_m: f64,
        /// Width of each U-turn landing (m): the U-turn is a semicircle of half this radius.
        #[serde(default = "default_landing")]
        landing_m: f64,
        /// Side the U-turns go to.
        #[serde(default)]
        turn: Side,
        /// Go down instead of up.
        #[serde(default)]
        down: bool,
    },
    /// Rotate the sensor about a fixed axis of the local frame, standing in place (for
    /// calibration recordings).
    Rotate {
        /// Axis (north, east, up), any non-zero length.
        axis: [f64; 3],
        /// Rotation angle, right-handed about the axis (degrees).
        angle_deg: f64,
        /// Duration (s).
        seconds: f64,
    },
}

/// A walk's plan: segments from the origin, plus magnetic disturbances along the way.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WalkPath {
    /// Name (a built-in's name, or the file's `name`).
    pub name: String,
    /// What the walk is.
    #[serde(default)]
    pub description: String,
    /// Initial heading, clockwise from true north (degrees).
    #[serde(default)]
    pub start_heading_deg: f64,
    /// The segments, in order.
    #[serde(rename = "segment", alias = "segments")]
    pub segments: Vec<Segment>,
    /// Regions where the magnetic field is bent.
    #[serde(default, rename = "disturbance", alias = "disturbances")]
    pub disturbances: Vec<Disturbance>,
}

/// What the foot does next, in the North-East-Down frame (m, rad, s).
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Event {
    /// A stride to this footprint.
    Step(Vector3<f64>),
    /// Stand still this long (s).
    Pause(f64),
    /// Turn on the spot by this angle (rad, clockwise).
    Pivot(f64),
    /// Rotate about this NED axis by this angle (rad) in this time (s).
    Rotate(Unit<Vector3<f64>>, f64, f64),
}

/// The names of the built-in paths.
pub const BUILTIN_PATHS: [&str; 7] = [
    "square",
    "rectangle",
    "j",
    "track",
    "stairs",
    "figure8",
    "calibration-turns",
];

fn straight(length_m: f64) -> Segment {
    Segment::Straight { length_m }
}
fn corner(angle_deg: f64) -> Segment {
    Segment::Turn {
        angle_deg,
        radius_m: 0.0,
    }
}
fn arc(angle_deg: f64, radius_m: f64) -> Segment {
    Segment::Turn {
        angle_deg,
        radius_m,
    }
}
fn pause(seconds: f64) -> Segment {
    Segment::Pause { seconds }
}
fn rotate(axis: [f64; 3], angle_deg: f64, seconds: f64) -> Segment {
    Segment::Rotate {
        axis,
        angle_deg,
        seconds,
    }
}

impl WalkPath {
    fn new(name: &str, description: &str, segments: Vec<Segment>) -> Self {
        WalkPath {
            name: name.to_owned(),
            description: description.to_owned(),
            start_heading_deg: 0.0,
            segments,
            disturbances: vec![],
        }
    }

    /// A built-in path by name (one of [`BUILTIN_PATHS`]):
    ///
    /// - `square`: 15 m sides clockwise (north, east, south, west), 60 m (Fig. 18).
    /// - `rectangle`: 17.5 m north, 14 m east, 17.5 m south, 14 m west, 63 m (Fig. 19).
    /// - `j`: 40 m north, a turn on the spot, 36 m south, a 90-degree arc of radius 4 m to
    ///   the west, 10 m west, 4 m north, 12 m east (Fig. 20).
    /// - `track`: a 400 m athletics track walked on its measuring line: two 84.39 m straights
    ///   and two semicircles of radius 36.80 m (the 36.50 m kerb plus the 0.30 m measuring
    ///   line offset), anticlockwise as races are run (Fig. 21).
    /// - `stairs`: 10 m of corridor, three floors of 3 m up switchback stairs (18 steps of
    ///   1/6 m per floor, two flights and two landings each), 10 m of corridor.
    /// - `figure8`: a right-hand circle then a left-hand circle, both of radius 5 m.
    /// - `calibration-turns`: no walking; the sensor held still in the six axis-up
    ///   orientations, then slowly turned a full turn about six different axes.
    pub fn builtin(name: &str) -> Option<WalkPath> {
        let path = match name {
            "square" => WalkPath::new(
                "square",
                "15 m square walked clockwise: north, east, south, west (paper Fig. 18)",
                vec![
                    straight(15.0),
                    corner(90.0),
                    straight(15.0),
                    corner(90.0),
                    straight(15.0),
                    corner(90.0),
                    straight(15.0),
                ],
            ),
            "rectangle" => WalkPath::new(
                "rectangle",
                "17.5 m by 14 m rectangle walked clockwise from north (paper Fig. 19)",
                vec![
                    straight(17.5),
                    corner(90.0),
                    straight(14.0),
                    corner(90.0),
                    straight(17.5),
                    corner(90.0),
                    straight(14.0),
                ],
            ),
            "j" => WalkPath::new(
                "j",
                "J path: 40 m north, turn on the spot, 36 m south, an arc, west, a little north, back east (paper Fig. 20)",
                vec![
                    straight(40.0),
                    Segment::Pivot { angle_deg: 180.0 },
                    straight(36.0),
                    arc(90.0, 4.0),
                    straight(10.0),
                    corner(90.0),
                    straight(4.0),
                    corner(90.0),
                    straight(12.0),
                ],
            ),
            "track" => WalkPath::new(
                "track",
                "400 m athletics track on its measuring line, anticlockwise (paper Fig. 21)",
                vec![
                    straight(84.39),
                    arc(-180.0, 36.8),
                    straight(84.39),
                    arc(-180.0, 36.8),
                ],
            ),
            "stairs" => WalkPath::new(
                "stairs",
                "10 m corridor, three floors of 3 m up switchback stairs with landings, 10 m corridor",
                vec![
                    straight(10.0),
                    Segment::Floors {
                        count: 3,
                        height_m: 3.0,
                        rise_m: 1.0 / 6.0,
                        run_m: 0.28,
                        landing_m: 1.2,
                        turn: Side::Right,
                        down: false,
                    },
                    straight(10.0),
                ],
            ),
            "figure8" => WalkPath::new(
                "figure8",
                "figure of eight: a right-hand then a left-hand circle of radius 5 m",
                vec![arc(360.0, 5.0), arc(-360.0, 5.0)],
            ),
            "calibration-turns" => calibration_turns(),
            _ => return None,
        };
        Some(path)
    }

    /// Parses a path file's text: TOML, or JSON when it starts with `{`.
    pub fn from_text(text: &str, origin: &str) -> Result<WalkPath, SimError> {
        let path: WalkPath = if text.trim_start().starts_with('{') {
            serde_json::from_str(text).map_err(|e| SimError::PathFile {
                file: origin.to_owned(),
                message: e.to_string(),
            })?
        } else {
            toml::from_str(text).map_err(|e| SimError::PathFile {
                file: origin.to_owned(),
                message: e.to_string(),
            })?
        };
        path.validate().map_err(|e| SimError::PathFile {
            file: origin.to_owned(),
            message: e.to_string(),
        })?;
        Ok(path)
    }

    /// Reads and parses a path file (TOML or JSON).
    pub fn from_file(file: &std::path::Path) -> Result<WalkPath, SimError> {
        let text = std::fs::read_to_string(file).map_err(|source| SimError::Io {
            file: file.display().to_string(),
            source,
        })?;
        WalkPath::from_text(&text, &file.display().to_string())
    }

    /// A built-in path when `name_or_file` names one, else the path file it names.
    pub fn resolve(name_or_file: &str) -> Result<WalkPath, SimError> {
        if let Some(p) = WalkPath::builtin(name_or_file) {
            return Ok(p);
        }
        let file = std::path::Path::new(name_or_file);
        if file.exists() {
            return WalkPath::from_file(file);
        }
        Err(SimError::UnknownName {
            what: "path",
            name: name_or_file.to_owned(),
            expected: "square, rectangle, j, track, stairs, figure8, calibration-turns or a TOML/JSON path file",
        })
    }

    /// Checks every number: finite, lengths and durations positive, radii not negative.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |name: &'static str, value: f64, expected: &'static str| {
            Err(SimError::InvalidParameter {
                name,
                value,
                expected,
            })
        };
        if self.segments.is_empty() {
            return Err(SimError::EmptyPath);
        }
        if !self.start_heading_deg.is_finite() {
            return bad("start heading (deg)", self.start_heading_deg, "a number");
        }
        for s in &self.segments {
            match *s {
                Segment::Straight { length_m } if !(length_m.is_finite() && length_m > 0.0) => {
                    return bad("straight length (m)", length_m, "greater than 0");
                }
                Segment::Turn {
                    angle_deg,
                    radius_m,
                } => {
                    if !angle_deg.is_finite() || angle_deg.abs() > 3600.0 {
                        return bad("turn angle (deg)", angle_deg, "-3600 to 3600");
                    }
                    if !(radius_m.is_finite() && radius_m >= 0.0) {
                        return bad("turn radius (m)", radius_m, "0 or more");
                    }
                }
                Segment::Pivot { angle_deg }
                    if !angle_deg.is_finite() || angle_deg.abs() > 720.0 =>
                {
                    return bad("pivot angle (deg)", angle_deg, "-720 to 720");
                }
                Segment::Pause { seconds }
                    if !(seconds.is_finite() && (0.0..=3600.0).contains(&seconds)) =>
                {
                    return bad("pause (s)", seconds, "0 to 3600");
                }
                Segment::Stairs { rise_m, run_m, .. } => {
                    if !(rise_m.is_finite() && rise_m.abs() <= 0.4) {
                        return bad("stair rise (m)", rise_m, "-0.4 to 0.4");
                    }
                    if !(run_m.is_finite() && (0.1..=1.0).contains(&run_m)) {
                        return bad("stair run (m)", run_m, "0.1 to 1");
                    }
                }
                Segment::Floors {
                    height_m,
                    rise_m,
                    run_m,
                    landing_m,
                    ..
                } => {
                    if !(height_m.is_finite() && (0.5..=10.0).contains(&height_m)) {
                        return bad("floor height (m)", height_m, "0.5 to 10");
                    }
                    if !(rise_m.is_finite() && (0.05..=0.4).contains(&rise_m)) {
                        return bad("stair rise (m)", rise_m, "0.05 to 0.4");
                    }
                    if !(run_m.is_finite() && (0.1..=1.0).contains(&run_m)) {
                        return bad("stair run (m)", run_m, "0.1 to 1");
                    }
                    if !(landing_m.is_finite() && (0.4..=10.0).contains(&landing_m)) {
                        return bad("landing width (m)", landing_m, "0.4 to 10");
                    }
                }
                Segment::Rotate {
                    axis,
                    angle_deg,
                    seconds,
                } => {
                    let n = Vector3::from(axis).norm();
                    if !(n.is_finite() && n > 1e-9) {
                        return bad("rotation axis length", n, "a non-zero vector");
                    }
                    if !angle_deg.is_finite() || angle_deg.abs() > 720.0 {
                        return bad("rotation angle (deg)", angle_deg, "-720 to 720");
                    }
                    if !(seconds.is_finite() && (0.2..=600.0).contains(&seconds)) {
                        return bad("rotation duration (s)", seconds, "0.2 to 600");
                    }
                }
                _ => {}
            }
        }
        for d in &self.disturbances {
            d.validate()?;
        }
        Ok(())
    }

    /// The segments with every `floors` expanded into flights and landings.
    fn flat_segments(&self) -> Vec<Segment> {
        let mut out = vec![];
        for s in &self.segments {
            let Segment::Floors {
                count,
                height_m,
                rise_m,
                run_m,
                landing_m,
                turn,
                down,
            } = *s
            else {
                out.push(s.clone());
                continue;
            };
            let steps = (height_m / rise_m).round().max(2.0) as u32;
            let rise = if down { -1.0 } else { 1.0 } * height_m / f64::from(steps);
            let u_turn = match turn {
                Side::Right => 180.0,
                Side::Left => -180.0,
            };
            for floor in 0..count {
                if floor > 0 {
                    out.push(arc(u_turn, landing_m / 2.0));
                }
                out.push(Segment::Stairs {
                    steps: steps - steps / 2,
                    rise_m: rise,
                    run_m,
                });
                out.push(arc(u_turn, landing_m / 2.0));
                out.push(Segment::Stairs {
                    steps: steps / 2,
                    rise_m: rise,
                    run_m,
                });
            }
        }
        out
    }

    /// The foot's events for a nominal stride length (m): every leg is split into whole
    /// strides as close to it as possible. Positions are North-East-Down.
    pub(crate) fn events(&self, stride_length_m: f64) -> Vec<Event> {
        let mut events = vec![];
        let mut p = Vector3::zeros();
        let mut heading = self.start_heading_deg.to_radians();
        let dir = |h: f64| Vector3::new(h.cos(), h.sin(), 0.0);
        for s in self.flat_segments() {
            match s {
                Segment::Straight { length_m } => {
                    let n = strides_in(length_m, stride_length_m);
                    let start = p;
                    for i in 1..=n {
                        p = start + dir(heading) * (length_m * f64::from(i) / f64::from(n));
                        events.push(Event::Step(p));
                    }
                }
                Segment::Turn {
                    angle_deg,
                    radius_m,
                } => {
                    let angle = angle_deg.to_radians();
                    let len = radius_m * angle.abs();
                    if len > 1e-9 {
                        let side = angle.signum();
                        let centre = p + dir(heading + side * PI / 2.0) * radius_m;
                        let n = strides_in(len, stride_length_m);
                        for i in 1..=n {
                            let h = heading + angle * f64::from(i) / f64::from(n);
                            let q = centre - dir(h + side * PI / 2.0) * radius_m;
                            events.push(Event::Step(Vector3::new(q.x, q.y, p.z)));
                        }
                        p = match events.last() {
                            Some(Event::Step(q)) => *q,
                            _ => p,
                        };
                    }
                    heading += angle;
                }
                Segment::Pivot { angle_deg } => {
                    heading += angle_deg.to_radians();
                    events.push(Event::Pivot(angle_deg.to_radians()));
                }
                Segment::Pause { seconds } => events.push(Event::Pause(seconds)),
                Segment::Stairs {
                    steps,
                    rise_m,
                    run_m,
                } => {
                    let mut left = steps;
                    while left > 0 {
                        let k = left.min(2);
                        left -= k;
                        let k = f64::from(k);
                        p += dir(heading) * (run_m * k) - Vector3::z() * (rise_m * k);
                        events.push(Event::Step(p));
                    }
                }
                Segment::Rotate {
                    axis,
                    angle_deg,
                    seconds,
                } => {
                    let ned = Vector3::new(axis[0], axis[1], -axis[2]);
                    events.push(Event::Rotate(
                        Unit::new_normalize(ned),
                        angle_deg.to_radians(),
                        seconds,
                    ));
                }
                Segment::Floors { .. } => {} // expanded by flat_segments
            }
        }
        events
    }
}

/// Whole strides for a leg: the count whose length is nearest the nominal, at least one.
fn strides_in(length_m: f64, stride_m: f64) -> u32 {
    (length_m / stride_m).round().max(1.0) as u32
}

/// The calibration recording: six still orientations (each body axis up and down in turn),
/// then a slow full turn about six axes spread over the sphere, still between each.
fn calibration_turns() -> WalkPath {
    let mut s = vec![pause(1.0)];
    // Roll a quarter turn at a time about north: z up, y up, z down, y down, z up.
    for _ in 0..4 {
        s.push(rotate([1.0, 0.0, 0.0], 90.0, 2.0));
        s.push(pause(2.5));
    }
    // Pitch about east: x down, then through z down to x up, back to z up.
    s.push(rotate([0.0, 1.0, 0.0], 90.0, 2.0));
    s.push(pause(2.5));
    s.push(rotate([0.0, 1.0, 0.0], 180.0, 3.0));
    s.push(pause(2.5));
    s.push(rotate([0.0, 1.0, 0.0], 90.0, 2.0));
    s.push(pause(2.5));
    // Slow full turns about axes spread over the sphere.
    for axis in [
        [0.0, 0.0, 1.0],
        [1.0, 1.0, 0.0],
        [1.0, -1.0, 1.0],
        [0.0, 1.0, 1.0],
        [1.0, 0.0, -1.0],
        [-1.0, 1.0, 1.0],
    ] {
        s.push(rotate(axis, 360.0, 8.0));
        s.push(pause(1.5));
    }
    WalkPath::new(
        "calibration-turns",
        "sensor held in place: still in the six axis-up orientations, then slow full turns about six axes",
        s,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_lands_a_footprint_on_every_corner() {
        let ev = WalkPath::builtin("square").unwrap().events(1.4);
        let steps: Vec<_> = ev
            .iter()
            .filter_map(|e| match e {
                Event::Step(p) => Some(*p),
                _ => None,
            })
            .collect();
        assert_eq!(steps.len(), 44);
        assert!((steps[10] - Vector3::new(15.0, 0.0, 0.0)).norm() < 1e-12);
        assert!((steps[21] - Vector3::new(15.0, 15.0, 0.0)).norm() < 1e-12);
        assert!(steps[43].norm() < 1e-9);
    }

    #[test]
    fn a_toml_path_with_a_typo_is_refused_with_the_file_name() {
        let e = WalkPath::from_text(
            "name = \"x\"\n[[segment]]\ntype = \"straight\"\nlenght_m = 3\n",
            "x.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("x.toml") && e.contains("lenght_m"), "{e}");
    }

    #[test]
    fn a_json_path_reads_like_its_toml() {
        let j = r#"{"name": "x", "segments": [{"type": "straight", "length_m": 3},
                   {"type": "arc", "angle_deg": 90, "radius_m": 1}]}"#;
        let t = "name = \"x\"\n[[segment]]\ntype = \"straight\"\nlength_m = 3\n\
                 [[segment]]\ntype = \"turn\"\nangle_deg = 90\nradius_m = 1\n";
        assert_eq!(
            WalkPath::from_text(j, "j").unwrap(),
            WalkPath::from_text(t, "t").unwrap()
        );
    }

    #[test]
    fn a_negative_length_is_refused() {
        let e = WalkPath::from_text(
            "name = \"x\"\n[[segment]]\ntype = \"straight\"\nlength_m = -3\n",
            "x.toml",
        );
        assert!(e.is_err());
    }

    #[test]
    fn every_builtin_is_valid() {
        for name in BUILTIN_PATHS {
            WalkPath::builtin(name).unwrap().validate().unwrap();
        }
        assert!(WalkPath::builtin("pentagon").is_none());
    }
}
