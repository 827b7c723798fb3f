//! Sampling a planned walk into IMU readings and truth, and writing them: the IMU CSV the
//! tracker reads, the truth CSV and the sidecar JSON.
//!
//! - IMU CSV: `t_s,ax,ay,az,gx,gy,gz[,mx,my,mz]`, SI (m/s², rad/s, Gauss), `t_s` from 0 and
//!   carrying the preset's timestamp jitter.
//! - Truth CSV: `t_s,north_m,east_m,up_m,heading_deg,phase`, one row per IMU row (row *i* is
//!   sample *i*); `t_s` is the true sampling instant, the position is the sensor's in
//!   North-East-Up from the start (m), `heading_deg` the foot's heading clockwise from true
//!   north in `[0, 360)`, and `phase` is `stance` while the foot is exactly still, else
//!   `swing` (pivots and calibration turns included).
//! - Sidecar JSON: in the form of those in `../shared/data`, with `ground_truth.type =
//!   "simulated (exact)"` and the list of stances (footprints).

use crate::magnetic::field_at;
use crate::motion::{GaitPhase, Stance, Walk};
use crate::path::WalkPath;
use crate::sensor::Device;
use crate::{SIM_VERSION, SimConfig, SimError};
use nalgebra::Vector3;
use serde::Serialize;
use std::io::Write;

/// One IMU reading as the device reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Reported timestamp (s), jitter included.
    pub t_s: f64,
    /// Specific force, body frame (m/s²).
    pub accel: Vector3<f64>,
    /// Angular rate, body frame (rad/s).
    pub gyro: Vector3<f64>,
    /// Magnetic field, body frame (Gauss), when the device has a magnetometer.
    pub mag: Option<Vector3<f64>>,
}

/// The exact truth at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// True sampling instant (s).
    pub t_s: f64,
    /// Sensor position, North-East-Up from the start (m).
    pub position_neu: Vector3<f64>,
    /// Foot heading, clockwise from true north, `[0, 360)` (degrees).
    pub heading_deg: f64,
    /// Stance or swing.
    pub phase: GaitPhase,
}

/// A finished simulation.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// The path walked.
    pub path: WalkPath,
    /// The settings.
    pub config: SimConfig,
    /// The planned motion (exact kinematics at any time).
    pub walk: Walk,
    /// The device's drawn errors (biases, scale factors, iron), as at the walk's start.
    pub device: Device,
    /// The IMU readings.
    pub samples: Vec<ImuSample>,
    /// The truth, one per reading.
    pub truth: Vec<TruthSample>,
    stances: Vec<Stance>,
}

/// Simulates `path` with `config`: plans the walk, samples it at `config.rate_hz` and applies
/// the sensor model.
pub fn simulate(path: &WalkPath, config: &SimConfig) -> Result<Simulation, SimError> {
    path.validate()?;
    config.validate()?;
    let walk = Walk::plan(path, &config.gait, config.start_stand_s, config.end_stand_s);
    let rate = config.rate_hz;
    let n = (walk.duration_s() * rate + 1e-9).floor() + 1.0;
    if n > 50_000_000.0 {
        return Err(SimError::InvalidParameter {
            name: "number of samples",
            value: n,
            expected: "at most 50 million (lower the rate)",
        });
    }
    let n = n as usize;
    let initial = Device::draw(&config.error_model, config.seed);
    let mut device = initial.clone();
    let body_from_foot = config.mount.body_to_foot().inverse();
    let gravity = Vector3::new(0.0, 0.0, config.gravity_m_s2);
    let earth = config.field.ned();
    let disturbances: Vec<_> = path
        .disturbances
        .iter()
        .chain(&config.disturbances)
        .copied()
        .collect();
    let mut samples = Vec::with_capacity(n);
    let mut truth = Vec::with_capacity(n);
    for k in 0..n {
        let t = k as f64 / rate;
        let kin = walk.kinematics(t);
        let body_from_nav = body_from_foot * kin.attitude.inverse();
        let specific_force = body_from_nav * (kin.acceleration_ned - gravity);
        let rate_body = body_from_foot * kin.angular_rate_foot;
        let dt = if k == 0 { 0.0 } else { 1.0 / rate };
        let accel = device.accel(specific_force, dt, rate);
        let gyro = device.gyro(rate_body, dt, rate);
        let mag = config.magnetometer.then(|| {
            let field = body_from_nav * field_at(&earth, &disturbances, &kin.position_ned);
            device.mag(field, rate)
        });
        let jitter = if k == 0 { 0.0 } else { device.jitter(rate) };
        samples.push(ImuSample {
            t_s: t + jitter,
            accel,
            gyro,
            mag,
        });
        truth.push(TruthSample {
            t_s: t,
            position_neu: kin.position_neu(),
            heading_deg: kin.heading_deg(),
            phase: kin.phase,
        });
    }
    let stances = walk.stances();
    Ok(Simulation {
        path: path.clone(),
        config: config.clone(),
        walk,
        device: initial,
        samples,
        truth,
        stances,
    })
}

/// `v` with `decimals` decimals, never `-0.000`.
fn fixed(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.bytes().all(|b| b == b'0' || b == b'.') => rest.to_owned(),
        _ => s,
    }
}

impl Simulation {
    /// Every stance in order, the standing start first and the standing end last; a turn on
    /// the spot has a stance before and after it at the same footprint.
    pub fn stances(&self) -> &[Stance] {
        &self.stances
    }

    /// The footprints, one per stance, North-East-Up (m).
    pub fn footprints(&self) -> Vec<[f64; 3]> {
        self.stances.iter().map(|s| s.footprint_neu).collect()
    }

    /// Strides walked: the foot's moves from one footprint to the next (turns on the spot
    /// and calibration rotations do not count).
    pub fn stride_count(&self) -> usize {
        self.footprint_legs().filter(|d| *d > 1e-9).count()
    }

    fn footprint_legs(&self) -> impl Iterator<Item = f64> + '_ {
        self.stances.windows(2).map(|w| {
            let (a, b) = (
                Vector3::from(w[0].footprint_neu),
                Vector3::from(w[1].footprint_neu),
            );
            (b - a).norm()
        })
    }

    /// Length of the polyline through the footprints, in three dimensions (m).
    pub fn path_length_m(&self) -> f64 {
        self.footprint_legs().sum()
    }

    /// Length of the polyline through the footprints, in the plan (m).
    pub fn horizontal_path_length_m(&self) -> f64 {
        self.stances
            .windows(2)
            .map(|w| {
                let (a, b) = (w[0].footprint_neu, w[1].footprint_neu);
                (b[0] - a[0]).hypot(b[1] - a[1])
            })
            .sum()
    }

    /// Whether the last footprint is within 1 cm of the first.
    pub fn closed_loop(&self) -> bool {
        match (self.stances.first(), self.stances.last()) {
            (Some(a), Some(b)) => {
                (Vector3::from(a.footprint_neu) - Vector3::from(b.footprint_neu)).norm() < 0.01
            }
            _ => false,
        }
    }

    /// Duration of the recording (s).
    pub fn duration_s(&self) -> f64 {
        self.walk.duration_s()
    }

    /// Writes the IMU CSV: 6 decimals for accelerations (m/s²) and fields (G), 8 for rates
    /// (rad/s), 6 for times (s).
    pub fn write_imu_csv<W: Write>(&self, w: W) -> std::io::Result<()> {
        let has_mag = self.config.magnetometer;
        let mut out = csv::WriterBuilder::new().flexible(false).from_writer(w);
        let mut header = vec!["t_s", "ax", "ay", "az", "gx", "gy", "gz"];
        if has_mag {
            header.extend(["mx", "my", "mz"]);
        }
        out.write_record(&header)?;
        for s in &self.samples {
            let mut row = vec![
                fixed(s.t_s, 6),
                fixed(s.accel.x, 6),
                fixed(s.accel.y, 6),
                fixed(s.accel.z, 6),
                fixed(s.gyro.x, 8),
                fixed(s.gyro.y, 8),
                fixed(s.gyro.z, 8),
            ];
            if let Some(m) = s.mag {
                row.extend([fixed(m.x, 6), fixed(m.y, 6), fixed(m.z, 6)]);
            }
            out.write_record(&row)?;
        }
        out.flush()
    }

    /// Writes the truth CSV: positions to the micrometre, headings to 1e-4 degrees.
    pub fn write_truth_csv<W: Write>(&self, w: W) -> std::io::Result<()> {
        let mut out = csv::Writer::from_writer(w);
        out.write_record(["t_s", "north_m", "east_m", "up_m", "heading_deg", "phase"])?;
        for s in &self.truth {
            out.write_record([
                fixed(s.t_s, 6),
                fixed(s.position_neu.x, 6),
                fixed(s.position_neu.y, 6),
                fixed(s.position_neu.z, 6),
                fixed(s.heading_deg, 4),
                s.phase.name().to_owned(),
            ])?;
        }
        out.flush()
    }

    /// The sidecar describing this recording, naming its IMU and truth CSVs (file names
    /// relative to the sidecar's folder).
    pub fn sidecar(&self, imu_file: &str, truth_file: &str) -> Sidecar {
        let c = &self.config;
        let mut columns: Vec<&'static str> = vec!["t_s", "ax", "ay", "az", "gx", "gy", "gz"];
        if c.magnetometer {
            columns.extend(["mx", "my", "mz"]);
        }
        let description = if self.path.description.is_empty() {
            self.path.name.clone()
        } else {
            self.path.description.clone()
        };
        Sidecar {
            file: imu_file.to_owned(),
            columns,
            units_in_csv: UnitsInCsv {
                t_s: "s (reported timestamp, jitter included)",
                a: "m/s^2 (specific force, sensor frame)",
                g: "rad/s (sensor frame)",
                m: c.magnetometer
                    .then_some("Gauss (sensor frame, with the preset's hard and soft iron)"),
            },
            has_magnetometer: c.magnetometer,
            truth_file: truth_file.to_owned(),
            sample_rate_hz: c.rate_hz,
            device: format!("{SIM_VERSION}, errors preset `{}`", c.errors),
            walk: format!(
                "{description}; gait {}, {} strides, {:.2} m along the footprints, {:.1} s",
                c.gait.gait,
                self.stride_count(),
                self.path_length_m(),
                self.duration_s()
            ),
            axes: "body frame forward-left-up on a flat foot (x to the toes, z up: +|g| on z at rest), then turned by the mount",
            ground_truth: GroundTruth {
                kind: "simulated (exact)",
                truth_csv: "t_s,north_m,east_m,up_m,heading_deg,phase: one row per IMU row; t_s the true sampling instant; the sensor's position in North-East-Up from the start (m), north = true north; heading clockwise from true north (deg); phase stance|swing",
                closed_loop: self.closed_loop(),
                path_length_m: self.path_length_m(),
                horizontal_path_length_m: self.horizontal_path_length_m(),
                n_strides: self.stride_count(),
                n_stances: self.stances.len(),
                stances: self.stances.clone(),
            },
            sim_version: SIM_VERSION,
            seed: c.seed,
            gait: c.gait.gait.name(),
            errors: c.errors.name(),
            simulation: SimulationInfo {
                path: self.path.name.clone(),
                config: c.clone(),
                path_segments: self.path.clone(),
            },
            sanity: Sanity {
                n_samples: self.samples.len(),
                duration_s: self.duration_s(),
            },
        }
    }

    /// Writes the IMU CSV, the truth CSV and the sidecar JSON to these files.
    pub fn write_files(
        &self,
        imu: &std::path::Path,
        truth: &std::path::Path,
        sidecar: &std::path::Path,
    ) -> Result<(), SimError> {
        let io = |file: &std::path::Path| {
            let file = file.display().to_string();
            move |source| SimError::Io { file, source }
        };
        let create = |p: &std::path::Path| {
            std::fs::File::create(p)
                .map(std::io::BufWriter::new)
                .map_err(io(p))
        };
        self.write_imu_csv(create(imu)?).map_err(io(imu))?;
        self.write_truth_csv(create(truth)?).map_err(io(truth))?;
        let name = |p: &std::path::Path| {
            p.file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
        };
        let json =
            serde_json::to_string_pretty(&self.sidecar(&name(imu), &name(truth))).map_err(|e| {
                SimError::Io {
                    file: sidecar.display().to_string(),
                    source: std::io::Error::other(e),
                }
            })?;
        std::fs::write(sidecar, json + "\n").map_err(io(sidecar))
    }
}

/// The sidecar JSON, in the form of those in `../shared/data`.
#[derive(Debug, Clone, Serialize)]
pub struct Sidecar {
    /// The IMU CSV's file name.
    pub file: String,
    /// Its columns.
    pub columns: Vec<&'static str>,
    /// Units of its columns.
    pub units_in_csv: UnitsInCsv,
    /// Whether it has `mx,my,mz`.
    pub has_magnetometer: bool,
    /// The truth CSV's file name.
    pub truth_file: String,
    /// Nominal sample rate (Hz).
    pub sample_rate_hz: f64,
    /// What made it.
    pub device: String,
    /// The walk in words.
    pub walk: String,
    /// The body axes.
    pub axes: &'static str,
    /// The truth.
    pub ground_truth: GroundTruth,
    /// The simulator's version.
    pub sim_version: &'static str,
    /// The seed.
    pub seed: u64,
    /// The gait's name.
    pub gait: &'static str,
    /// The errors preset's name.
    pub errors: &'static str,
    /// Every setting, for reproduction.
    pub simulation: SimulationInfo,
    /// Counts.
    pub sanity: Sanity,
}

/// Units of the IMU CSV's columns.
#[derive(Debug, Clone, Serialize)]
pub struct UnitsInCsv {
    /// Time.
    pub t_s: &'static str,
    /// Accelerometer.
    pub a: &'static str,
    /// Gyroscope.
    pub g: &'static str,
    /// Magnetometer.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub m: Option<&'static str>,
}

/// The sidecar's `ground_truth`.
#[derive(Debug, Clone, Serialize)]
pub struct GroundTruth {
    /// Always `simulated (exact)`.
    #[serde(rename = "type")]
    pub kind: &'static str,
    /// The truth CSV's columns.
    pub truth_csv: &'static str,
    /// Whether the walk ends within 1 cm of its start.
    pub closed_loop: bool,
    /// Along the footprints, in 3-D (m).
    pub path_length_m: f64,
    /// Along the footprints, in the plan (m).
    pub horizontal_path_length_m: f64,
    /// Strides (footprint to a different footprint).
    pub n_strides: usize,
    /// Stances, the standing start and end included.
    pub n_stances: usize,
    /// Every stance: times (s), footprint North-East-Up (m), heading (deg).
    pub stances: Vec<Stance>,
}

/// The sidecar's `simulation`: every setting, to reproduce it.
#[derive(Debug, Clone, Serialize)]
pub struct SimulationInfo {
    /// The path's name.
    pub path: String,
    /// Every setting.
    pub config: SimConfig,
    /// The path's segments.
    pub path_segments: WalkPath,
}

/// The sidecar's `sanity`.
#[derive(Debug, Clone, Serialize)]
pub struct Sanity {
    /// Rows in the IMU CSV.
    pub n_samples: usize,
    /// Duration (s).
    pub duration_s: f64,
}
