//! Strider's tracking core: the foot-mounted INS + PDR method of Huang, Liao and Zhao,
//! "Synergism of INS and PDR in Self-Contained Pedestrian Tracking With a Miniature Sensor
//! Module" (IEEE Sensors Journal, 2010), as a pure step function.
//!
//! Samples go in, strides come out: [`Tracker::push`] takes one [`Sample`] and returns a
//! [`Stride`] each time a stance is confirmed. There is no I/O, no clock, no logging and no
//! allocation after construction.
//!
//! # Units and frames
//!
//! SI everywhere: seconds, metres, m/s^2, rad/s, radians. The sensor (body) frame is the
//! device's own, whatever its mounting; gravity's magnitude and direction are measured at
//! the standing start.
//!
//! The paper's equations are written in North-East-Down, and so is everything inside this
//! crate. The one conversion to the North-East-Up frame of every output happens in one
//! place, the private `Output::in_output_frame` (in the module that builds each
//! [`Stride`] for both engines):
//! `up = -down`. With a magnetometer, north is true north (magnetic north corrected by the
//! configured declination); without one, north is the direction of the foot's first stride,
//! and every stride says which ([`NorthReference`]).
//!
//! # The method, module by module
//!
//! - [`mechanization`]: the DCM update of eq. (6), the projection of eq. (7), gravity
//!   removal and integration by eqs. (8)-(9).
//! - [`stance`]: stance detection on the pitch-axis (or total) angular rate (III-A), one
//!   file per detector (the adaptive threshold, the pitch axis, the landing's shock, SHOE).
//! - [`orientation`]: pitch and roll from gravity (14)-(15), the tilt-compensated compass
//!   (18)-(21), declination (22), and the linear-phase FIR low-pass (III-B).
//! - [`tracker`]: the front end both engines share: the input clock (gaps, time
//!   anomalies), the stance detector and the standing start; then each sample goes to the
//!   engine behind the `Engine` trait.
//! - `paper`: the paper's engine: zero-velocity and attitude updates in every stance
//!   (III-C), gating of a disturbed field, gaps and endless swings.
//! - `ekf`: the error-state Kalman filter engine, its filter maths apart in `ekf::filter`.
//! - `swing`: the swing-phase drift correction of accelerations and angular rates (III-D).
//! - [`calibration`]: gyro and accelerometer biases, hard- and soft-iron correction (III-E).

mod bias;
pub mod building;
pub mod calibration;
mod clock;
mod compass;
pub mod config;
mod ekf;
mod engine;
pub mod gait;
mod history;
pub mod mechanization;
pub mod orientation;
mod output;
mod paper;
pub mod sample;
mod saturation;
pub mod stance;
mod standing;
pub mod stride;
mod swing;
pub mod tracker;

pub use building::BuildingConfig;
pub use calibration::Calibration;
pub use config::{ConfigError, Engine, FilterConfig, HeadingConfig, Methods, Range, TrackerConfig};
pub use gait::Gait;
pub use sample::{Sample, SampleError};
pub use stance::{GaitPhase, StanceConfig, StanceMetric};
pub use standing::GRAVITY_RANGE_M_S2;
pub use stride::{HeadingSource, NorthReference, Stride, StrideFlags};
pub use tracker::{StandingStart, Tracker};
