//! The foot's motion: a path's events turned into timed phases, each an analytic function
//! of time giving position, velocity, acceleration, attitude and angular rate exactly.
//!
//! Frames: the navigation frame here is North-East-Down (m), the same as the paper's
//! equations; outputs convert to North-East-Up once, in `output`. The *foot* frame is
//! forward-right-down with its origin at the sensor: a foot flat on level ground has the
//! identity attitude rotated by its heading. Attitudes are `Rotation3` from foot to
//! navigation frame, in yaw-pitch-roll order `Rz(ψ) Ry(θ) Rx(φ)`. The navigation frame is
//! treated as inertial (no Earth rate).
//!
//! Phases:
//! - **still**: position and attitude fixed; velocity, acceleration and rate exactly zero.
//! - **swing**: from footprint to footprint. Position `a + (b − a) s(τ) + up · lift · bump₄,₄(τ)`
//!   with the nonic transition `s`; pitch `−down · bump₄,₆(τ) + up · bump₇,₄(τ)` (toe-off
//!   nose down near τ = 0.4, heel strike nose up near τ = 0.64); yaw from heading to heading
//!   through `s(τ)` plus a wobble; a small roll `bump₄,₄`. Position is C⁴ and the angular rate
//!   C³ across phase boundaries (see `profile`).
//! - **pivot**: a turn on the spot, the foot flat, yaw through `s(τ)`.
//! - **rotate**: a rotation about a fixed navigation axis through `s(τ)` (calibration).

use crate::gait::GaitParams;
use crate::path::{Event, WalkPath};
use crate::profile::{Jet, bump, transition, wobble};
use nalgebra::{Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Whether the foot is flat and still.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GaitPhase {
    /// Exactly still: zero velocity and zero angular rate.
    Stance,
    /// Moving (a swing, a pivot on the spot, or a calibration rotation).
    Swing,
}

impl GaitPhase {
    /// `stance` or `swing`.
    pub fn name(self) -> &'static str {
        match self {
            GaitPhase::Stance => "stance",
            GaitPhase::Swing => "swing",
        }
    }
}

/// The foot's exact state at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// Position of the sensor, North-East-Down from the start (m).
    pub position_ned: Vector3<f64>,
    /// Velocity, North-East-Down (m/s).
    pub velocity_ned: Vector3<f64>,
    /// Acceleration, North-East-Down (m/s²).
    pub acceleration_ned: Vector3<f64>,
    /// Attitude of the foot frame (forward-right-down) in North-East-Down.
    pub attitude: Rotation3<f64>,
    /// Angular rate of the foot relative to the navigation frame, in the foot frame (rad/s).
    pub angular_rate_foot: Vector3<f64>,
    /// Stance or swing.
    pub phase: GaitPhase,
}

impl Kinematics {
    /// Position in North-East-Up (m).
    pub fn position_neu(&self) -> Vector3<f64> {
        Vector3::new(
            self.position_ned.x,
            self.position_ned.y,
            -self.position_ned.z + 0.0, // never -0
        )
    }

    /// The foot's heading, clockwise from true north, in `[0, 360)` (degrees).
    pub fn heading_deg(&self) -> f64 {
        let m = self.attitude.matrix();
        m[(1, 0)].atan2(m[(0, 0)]).to_degrees().rem_euclid(360.0)
    }
}

/// A swing's shape, fixed per gait (radians, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
struct SwingShape {
    lift_m: f64,
    pitch_down: f64,
    pitch_up: f64,
    yaw_wobble: f64,
    roll: f64,
}

#[derive(Debug, Clone, PartialEq)]
enum Motion {
    Still {
        p: Vector3<f64>,
        attitude: Rotation3<f64>,
    },
    Swing {
        from: Vector3<f64>,
        to: Vector3<f64>,
        yaw_from: f64,
        yaw_change: f64,
        shape: SwingShape,
    },
    Pivot {
        p: Vector3<f64>,
        yaw_from: f64,
        yaw_change: f64,
    },
    Rotate {
        p: Vector3<f64>,
        start: Rotation3<f64>,
        axis: Unit<Vector3<f64>>,
        angle: f64,
    },
}

#[derive(Debug, Clone, PartialEq)]
struct Phase {
    start_s: f64,
    duration_s: f64,
    motion: Motion,
}

/// A stance: the foot flat and still over an interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stance {
    /// Start (s).
    pub start_s: f64,
    /// End (s).
    pub end_s: f64,
    /// The footprint: the sensor's position, North-East-Up (m).
    pub footprint_neu: [f64; 3],
    /// The foot's heading, clockwise from true north, `[0, 360)` (degrees).
    pub heading_deg: f64,
}

/// The whole planned motion: timed phases from the standing start to the standing end.
#[derive(Debug, Clone, PartialEq)]
pub struct Walk {
    phases: Vec<Phase>,
}

fn yaw_pitch_roll(yaw: f64, pitch: f64, roll: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), pitch)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), roll)
}

/// Body angular rate from Euler angles and rates (yaw-pitch-roll order), rad/s.
fn euler_rates_to_body(pitch: f64, roll: f64, rates: Vector3<f64>) -> Vector3<f64> {
    let (yaw_d, pitch_d, roll_d) = (rates.x, rates.y, rates.z);
    let (sp, cp) = pitch.sin_cos();
    let (sr, cr) = roll.sin_cos();
    Vector3::new(
        roll_d - yaw_d * sp,
        pitch_d * cr + yaw_d * sr * cp,
        -pitch_d * sr + yaw_d * cr * cp,
    )
}

/// The shortest signed angle from `a` to `b` (rad).
fn angle_between(a: f64, b: f64) -> f64 {
    (b - a + PI).rem_euclid(2.0 * PI) - PI
}

/// The heading of a horizontal displacement, or `None` when it has none.
fn chord_heading(a: &Vector3<f64>, b: &Vector3<f64>) -> Option<f64> {
    let d = b - a;
    (d.x.hypot(d.y) > 1e-9).then(|| d.y.atan2(d.x))
}

/// The landing heading of every step: along the path on straights, the bisector of the two
/// chords at a corner and on arcs, along the last chord before a pivot or the end.
fn landing_headings(events: &[Event], start_heading: f64) -> Vec<Option<f64>> {
    let mut out = vec![None; events.len()];
    let mut prev = Vector3::zeros();
    let mut last_heading = start_heading;
    for (i, e) in events.iter().enumerate() {
        let Event::Step(p) = e else { continue };
        let incoming = chord_heading(&prev, p).unwrap_or(last_heading);
        // The next step in the same run (pauses do not break a run).
        let next = events[i + 1..]
            .iter()
            .find(|e| !matches!(e, Event::Pause(_)))
            .and_then(|e| match e {
                Event::Step(q) => chord_heading(p, q),
                _ => None,
            });
        let h = match next {
            Some(out_h) => incoming + angle_between(incoming, out_h) / 2.0,
            None => incoming,
        };
        out[i] = Some(h);
        last_heading = incoming;
        prev = *p;
    }
    out
}

impl Walk {
    /// Plans the walk: a standing start of `start_stand_s`, the path's events with the gait's
    /// stances between strides, a standing end of at least `end_stand_s` (s).
    pub fn plan(path: &WalkPath, gait: &GaitParams, start_stand_s: f64, end_stand_s: f64) -> Walk {
        let events = path.events(gait.stride_length_m);
        let headings = landing_headings(&events, path.start_heading_deg.to_radians());
        let shape = SwingShape {
            lift_m: gait.lift_m,
            pitch_down: gait.pitch_down_deg.to_radians(),
            pitch_up: gait.pitch_up_deg.to_radians(),
            yaw_wobble: gait.yaw_wobble_deg.to_radians(),
            roll: gait.roll_wobble_deg.to_radians(),
        };
        let mut b = Builder {
            phases: vec![],
            t: 0.0,
            p: Vector3::zeros(),
            attitude: yaw_pitch_roll(path.start_heading_deg.to_radians(), 0.0, 0.0),
            yaw: path.start_heading_deg.to_radians(),
        };
        b.still(start_stand_s);
        for (e, h) in events.iter().zip(headings) {
            match *e {
                Event::Step(to) => {
                    let target = h.unwrap_or(b.yaw);
                    let yaw_change = angle_between(b.yaw, target);
                    b.push(
                        gait.swing_s(),
                        Motion::Swing {
                            from: b.p,
                            to,
                            yaw_from: b.yaw,
                            yaw_change,
                            shape,
                        },
                    );
                    b.p = to;
                    b.yaw += yaw_change;
                    b.attitude = yaw_pitch_roll(b.yaw, 0.0, 0.0);
                    b.still(gait.stance_s());
                }
                Event::Pause(s) => b.still(s),
                Event::Pivot(angle) => {
                    let duration = 0.6 + 0.5 * angle.abs() / (PI / 2.0);
                    b.push(
                        duration,
                        Motion::Pivot {
                            p: b.p,
                            yaw_from: b.yaw,
                            yaw_change: angle,
                        },
                    );
                    b.yaw += angle;
                    b.attitude = yaw_pitch_roll(b.yaw, 0.0, 0.0);
                    b.still(gait.stance_s().max(0.3));
                }
                Event::Rotate(axis, angle, seconds) => {
                    b.push(
                        seconds,
                        Motion::Rotate {
                            p: b.p,
                            start: b.attitude,
                            axis,
                            angle,
                        },
                    );
                    b.attitude = Rotation3::from_axis_angle(&axis, angle) * b.attitude;
                    let m = b.attitude.matrix();
                    b.yaw = m[(1, 0)].atan2(m[(0, 0)]);
                }
            }
        }
        let tail = match b.phases.last() {
            Some(Phase {
                motion: Motion::Still { .. },
                duration_s,
                ..
            }) => (end_stand_s - duration_s).max(0.0),
            _ => end_stand_s,
        };
        b.still(tail);
        Walk { phases: b.phases }
    }

    /// Duration from the first sample to the last (s).
    pub fn duration_s(&self) -> f64 {
        self.phases.last().map_or(0.0, |p| p.start_s + p.duration_s)
    }

    /// The exact state at time `t_s` (s), clamped to the walk.
    pub fn kinematics(&self, t_s: f64) -> Kinematics {
        let i = self
            .phases
            .partition_point(|p| p.start_s <= t_s)
            .saturating_sub(1);
        let phase = &self.phases[i];
        let tau = ((t_s - phase.start_s) / phase.duration_s).clamp(0.0, 1.0);
        evaluate(&phase.motion, tau, phase.duration_s)
    }

    /// Every stance, in order: the standing start first, the standing end last.
    pub fn stances(&self) -> Vec<Stance> {
        self.phases
            .iter()
            .filter_map(|ph| match &ph.motion {
                Motion::Still { p, attitude } => {
                    let m = attitude.matrix();
                    Some(Stance {
                        start_s: ph.start_s,
                        end_s: ph.start_s + ph.duration_s,
                        footprint_neu: [p.x, p.y, -p.z + 0.0],
                        heading_deg: m[(1, 0)].atan2(m[(0, 0)]).to_degrees().rem_euclid(360.0),
                    })
                }
                _ => None,
            })
            .collect()
    }
}

struct Builder {
    phases: Vec<Phase>,
    t: f64,
    p: Vector3<f64>,
    attitude: Rotation3<f64>,
    yaw: f64,
}

impl Builder {
    fn push(&mut self, duration_s: f64, motion: Motion) {
        self.phases.push(Phase {
            start_s: self.t,
            duration_s,
            motion,
        });
        self.t += duration_s;
    }

    /// Stands still, merging with a still phase just before.
    fn still(&mut self, duration_s: f64) {
        if duration_s <= 0.0 {
            return;
        }
        if let Some(Phase {
            motion: Motion::Still { .. },
            duration_s: d,
            ..
        }) = self.phases.last_mut()
        {
            *d += duration_s;
            self.t += duration_s;
            return;
        }
        self.push(
            duration_s,
            Motion::Still {
                p: self.p,
                attitude: self.attitude,
            },
        );
    }
}

fn evaluate(motion: &Motion, tau: f64, duration_s: f64) -> Kinematics {
    let still = |p: Vector3<f64>, attitude: Rotation3<f64>, phase| Kinematics {
        position_ned: p,
        velocity_ned: Vector3::zeros(),
        acceleration_ned: Vector3::zeros(),
        attitude,
        angular_rate_foot: Vector3::zeros(),
        phase,
    };
    match motion {
        Motion::Still { p, attitude } => still(*p, *attitude, GaitPhase::Stance),
        Motion::Swing {
            from,
            to,
            yaw_from,
            yaw_change,
            shape,
        } => swing(from, to, *yaw_from, *yaw_change, shape, tau, duration_s),
        Motion::Pivot {
            p,
            yaw_from,
            yaw_change,
        } => {
            let s = transition(tau).per_second(duration_s);
            let mut k = still(
                *p,
                yaw_pitch_roll(yaw_from + yaw_change * s.v, 0.0, 0.0),
                GaitPhase::Swing,
            );
            k.angular_rate_foot = Vector3::new(0.0, 0.0, yaw_change * s.d1);
            k
        }
        Motion::Rotate {
            p,
            start,
            axis,
            angle,
        } => {
            let s = transition(tau).per_second(duration_s);
            let attitude = Rotation3::from_axis_angle(axis, angle * s.v) * start;
            let mut k = still(*p, attitude, GaitPhase::Swing);
            // About a fixed axis the body rate is the start attitude's view of that axis.
            k.angular_rate_foot = start.inverse() * axis.into_inner() * (angle * s.d1);
            k
        }
    }
}

fn swing(
    from: &Vector3<f64>,
    to: &Vector3<f64>,
    yaw_from: f64,
    yaw_change: f64,
    shape: &SwingShape,
    tau: f64,
    duration_s: f64,
) -> Kinematics {
    let s = transition(tau).per_second(duration_s);
    let lift = bump(tau, 4, 4).per_second(duration_s).scale(shape.lift_m);
    let d = to - from;
    let up = -Vector3::z();
    let position_ned = from + d * s.v + up * lift.v;
    let velocity_ned = d * s.d1 + up * lift.d1;
    let acceleration_ned = d * s.d2 + up * lift.d2;
    let w = wobble(tau);
    let yaw: Jet = transition(tau)
        .scale(yaw_change)
        .add(w.scale(shape.yaw_wobble))
        .add(Jet::constant(yaw_from))
        .per_second(duration_s);
    let pitch = bump(tau, 4, 6)
        .scale(-shape.pitch_down)
        .add(bump(tau, 7, 4).scale(shape.pitch_up))
        .per_second(duration_s);
    let roll = bump(tau, 4, 4).scale(shape.roll).per_second(duration_s);
    Kinematics {
        position_ned,
        velocity_ned,
        acceleration_ned,
        attitude: yaw_pitch_roll(yaw.v, pitch.v, roll.v),
        angular_rate_foot: euler_rates_to_body(
            pitch.v,
            roll.v,
            Vector3::new(yaw.d1, pitch.d1, roll.d1),
        ),
        phase: GaitPhase::Swing,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gait::Gait;

    #[test]
    fn the_angular_rate_is_the_derivative_of_the_attitude() {
        let walk = Walk::plan(
            &WalkPath::builtin("figure8").unwrap(),
            &Gait::Walk.params(),
            2.0,
            2.0,
        );
        let h = 1e-6;
        let mut t = 0.0;
        while t < walk.duration_s() - 1.0 {
            let (a, b) = (walk.kinematics(t - h), walk.kinematics(t + h));
            let k = walk.kinematics(t);
            // Rᵀ dR/dt = [ω×]: the body rate from the skew part of a central difference.
            let dr = (b.attitude.matrix() - a.attitude.matrix()) / (2.0 * h);
            let w = k.attitude.matrix().transpose() * dr;
            let omega = Vector3::new(
                w[(2, 1)] - w[(1, 2)],
                w[(0, 2)] - w[(2, 0)],
                w[(1, 0)] - w[(0, 1)],
            ) / 2.0;
            assert!(
                (omega - k.angular_rate_foot).norm() < 1e-6,
                "at {t}: {omega} vs {}",
                k.angular_rate_foot
            );
            let v = (b.position_ned - a.position_ned) / (2.0 * h);
            assert!((v - k.velocity_ned).norm() < 1e-5, "at {t}");
            let acc = (b.velocity_ned - a.velocity_ned) / (2.0 * h);
            assert!((acc - k.acceleration_ned).norm() < 1e-3, "at {t}");
            t += 0.0123;
        }
    }

    #[test]
    fn headings_bisect_a_corner() {
        let walk = Walk::plan(
            &WalkPath::builtin("square").unwrap(),
            &Gait::Walk.params(),
            2.0,
            2.0,
        );
        let st = walk.stances();
        assert!((st[11].heading_deg - 45.0).abs() < 1e-9, "{:?}", st[11]);
        assert!((st[12].heading_deg - 90.0).abs() < 1e-9);
    }
}
