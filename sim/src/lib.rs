//! Strider's walk simulator: a foot moving along a path, turned into IMU samples with exact
//! truth.
//!
//! A [`WalkPath`] (built in, or read from a TOML/JSON file) is split into strides of one
//! instrumented foot by a [`GaitParams`]; [`Walk::plan`] turns those into timed phases whose
//! position and attitude are analytic functions of time ([`motion`]); [`simulate`] samples
//! them, computes specific force `f_b = R_bn (a_n − g_n)` and angular rate analytically (no
//! finite differences), adds the magnetic field ([`magnetic`]) and the sensor errors of an
//! [`ErrorPreset`] ([`sensor`]), and returns a [`Simulation`] that writes the IMU CSV the
//! tracker reads, a truth CSV and a sidecar JSON ([`output`]).
//!
//! # Units and frames
//!
//! SI throughout: seconds, metres, m/s², rad/s, radians; the magnetic field in Gauss;
//! degrees only in headings, file fields and the sidecar. Inside, the navigation frame is
//! North-East-Down (as in the paper's equations); every output (truth CSV, stances,
//! footprints) is North-East-Up, converted in one place ([`Kinematics::position_neu`] and
//! [`motion::Stance`]). North is true north: with the default declination of 0 the simulated
//! magnetometer's north is true north too. The origin is the sensor's position at the
//! standing start.
//!
//! Every walk starts and ends with the foot flat and exactly still (3 s each by default,
//! never less than 2 s). Randomness comes from `ChaCha8Rng` seeded with the seed, so the same
//! seed gives the same bytes.
//!
//! ```
//! use strider_sim::{ErrorPreset, Gait, SimConfig, WalkPath, simulate};
//! let path = WalkPath::builtin("square").unwrap();
//! let config = SimConfig::new(Gait::Walk.params(), ErrorPreset::None);
//! let sim = simulate(&path, &config).unwrap();
//! assert!((sim.path_length_m() - 60.0).abs() < 1e-9);
//! assert_eq!(sim.stances().len(), 45); // the standing start and 44 strides
//! ```

pub mod gait;
pub mod magnetic;
pub mod motion;
pub mod output;
pub mod path;
mod profile;
pub mod sensor;

pub use gait::{Gait, GaitParams};
pub use magnetic::{Disturbance, EarthField};
pub use motion::{GaitPhase, Kinematics, Stance, Walk};
pub use output::{ImuSample, Sidecar, Simulation, TruthSample, simulate};
pub use path::{BUILTIN_PATHS, Segment, Side, WalkPath};
pub use sensor::{Device, ErrorModel, ErrorPreset, MagErrors, Mount, TriadErrors};

use serde::Serialize;

/// The simulator's version, written into every sidecar.
pub const SIM_VERSION: &str = concat!("strider-sim ", env!("CARGO_PKG_VERSION"));

/// What can go wrong building a simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A name (path, gait, preset) that is not one of the choices.
    #[error("unknown {what} `{name}`: expected {expected}")]
    UnknownName {
        /// What was being named.
        what: &'static str,
        /// The name given.
        name: String,
        /// The choices.
        expected: &'static str,
    },
    /// A number out of range.
    #[error("{name} is {value}: expected {expected}")]
    InvalidParameter {
        /// The parameter, with its unit.
        name: &'static str,
        /// The value given.
        value: f64,
        /// The accepted range.
        expected: &'static str,
    },
    /// A path with no segments.
    #[error("the path has no segments")]
    EmptyPath,
    /// A path file that does not parse or check.
    #[error("path file {file}: {message}")]
    PathFile {
        /// The file.
        file: String,
        /// What is wrong, with the line where the parser knows it.
        message: String,
    },
    /// A file that cannot be read or written.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The cause.
        source: std::io::Error,
    },
}

/// Everything about a simulation other than the path.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimConfig {
    /// The gait.
    pub gait: GaitParams,
    /// Sample rate (Hz), 10 to 10 000.
    pub rate_hz: f64,
    /// Seed of every random draw.
    pub seed: u64,
    /// The error preset named in the sidecar.
    pub errors: ErrorPreset,
    /// The error figures actually used (the preset's unless changed).
    pub error_model: ErrorModel,
    /// How the sensor sits on the foot.
    pub mount: Mount,
    /// Magnitude of gravity (m/s²).
    pub gravity_m_s2: f64,
    /// The Earth's field.
    pub field: EarthField,
    /// Disturbances besides the path's own.
    pub disturbances: Vec<Disturbance>,
    /// Whether the device has a magnetometer (mag columns in the IMU CSV).
    pub magnetometer: bool,
    /// Standing still at the start (s), at least 2.
    pub start_stand_s: f64,
    /// Standing still at the end (s), at least 2.
    pub end_stand_s: f64,
}

impl SimConfig {
    /// A configuration with the given gait and errors and every other default: 200 Hz,
    /// seed 1, a flat mount, g = 9.80665 m/s², the default field, a magnetometer, 3 s of
    /// standing at each end.
    pub fn new(gait: GaitParams, errors: ErrorPreset) -> Self {
        SimConfig {
            gait,
            rate_hz: 200.0,
            seed: 1,
            errors,
            error_model: errors.model(),
            mount: Mount::default(),
            gravity_m_s2: 9.80665,
            field: EarthField::default(),
            disturbances: vec![],
            magnetometer: true,
            start_stand_s: 3.0,
            end_stand_s: 3.0,
        }
    }

    /// Checks every figure.
    pub fn validate(&self) -> Result<(), SimError> {
        self.gait.validate()?;
        self.mount.validate()?;
        self.field.validate()?;
        for d in &self.disturbances {
            d.validate()?;
        }
        let bad = |name: &'static str, value: f64, expected: &'static str| {
            Err(SimError::InvalidParameter {
                name,
                value,
                expected,
            })
        };
        if !(self.rate_hz.is_finite() && (10.0..=10_000.0).contains(&self.rate_hz)) {
            return bad("sample rate (Hz)", self.rate_hz, "10 to 10000");
        }
        if !(self.gravity_m_s2.is_finite() && (1.0..=30.0).contains(&self.gravity_m_s2)) {
            return bad("gravity (m/s^2)", self.gravity_m_s2, "1 to 30");
        }
        for (name, v) in [
            ("standing start (s)", self.start_stand_s),
            ("standing end (s)", self.end_stand_s),
        ] {
            if !(v.is_finite() && (2.0..=600.0).contains(&v)) {
                return bad(name, v, "2 to 600");
            }
        }
        let m = &self.error_model;
        let figures = [
            m.accel.noise_density,
            m.accel.bias,
            m.accel.bias_random_walk,
            m.accel.scale,
            m.accel.misalignment_rad,
            m.gyro.noise_density,
            m.gyro.bias,
            m.gyro.bias_random_walk,
            m.gyro.scale,
            m.gyro.misalignment_rad,
            m.mag.noise_density,
            m.mag.hard_iron,
            m.mag.soft_iron,
            m.jitter_s,
        ];
        if let Some(v) = figures.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            return bad("error figure", *v, "finite and not negative");
        }
        Ok(())
    }
}
