//! Golden runs on walks whose answer can be worked out by hand: a foot that pitches and
//! moves along straight legs, with exact specific force and angular rate.

use nalgebra::{Rotation3, Vector3};
use std::f64::consts::PI;
use strider_tracker::{
    Engine, HeadingSource, NorthReference, Sample, Stride, StrideFlags, Tracker, TrackerConfig,
};

const G: f64 = 9.79;

/// A synthetic foot: stands still for `stand_s`, then takes strides of `length` metres on
/// the heading `headings[i]` (rad, clockwise from north), each a 0.4 s stance and a 0.6 s
/// swing in which the foot moves with a smooth (zero end velocity and acceleration)
/// profile and pitches up and back by 50 degrees (peak rate 4.4 rad/s, and a
/// zero crossing mid-swing shorter than the minimum stance). The sensor is mounted with `mount`
/// (body to foot) and samples at `hz`.
struct Walk {
    hz: f64,
    stand_s: f64,
    length: f64,
    headings: Vec<f64>,
    mount: Rotation3<f64>,
}

const STANCE: f64 = 0.4;
const SWING: f64 = 0.6;

impl Walk {
    fn straight(n: usize) -> Self {
        Self {
            hz: 200.0,
            stand_s: 2.0,
            length: 1.4,
            headings: vec![0.0; n],
            mount: Rotation3::identity(),
        }
    }

    fn duration(&self) -> f64 {
        self.stand_s + self.headings.len() as f64 * (STANCE + SWING) + 2.0
    }

    /// Position (NED), velocity, acceleration and foot attitude (foot to NED) and its rate
    /// (foot frame) at time t.
    fn state(&self, t: f64) -> (Vector3<f64>, Vector3<f64>, Rotation3<f64>, Vector3<f64>) {
        let mut p = Vector3::zeros();
        let mut t = t - self.stand_s;
        for (i, &psi) in self.headings.iter().enumerate() {
            let dir = Vector3::new(psi.cos(), psi.sin(), 0.0);
            let prev_yaw = Rotation3::from_axis_angle(
                &Vector3::z_axis(),
                if i == 0 { psi } else { self.headings[i - 1] },
            );
            if t < STANCE {
                return (p, Vector3::zeros(), prev_yaw, Vector3::zeros());
            }
            let tau = (t - STANCE) / SWING;
            if tau < 1.0 {
                // s(tau) = L (tau - sin(2 pi tau) / (2 pi)); pitch = A sin^2(pi tau)
                let w = 2.0 * PI;
                let a_lin = self.length * w * (w * tau).sin() / (SWING * SWING);
                let amp = 50f64.to_radians();
                let pitch = amp * (PI * tau).sin().powi(2);
                let pitch_rate = amp * PI * (2.0 * PI * tau).sin() / SWING;
                // the foot turns to the new heading during the swing (smoothstep in yaw)
                let prev = if i == 0 { psi } else { self.headings[i - 1] };
                let turn = psi - prev;
                let yaw_now = prev + turn * (3.0 * tau * tau - 2.0 * tau.powi(3));
                let yaw_rate = turn * 6.0 * tau * (1.0 - tau) / SWING;
                let pitch_rot = Rotation3::from_axis_angle(&Vector3::y_axis(), pitch);
                let att = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_now) * pitch_rot;
                let rate = pitch_rot.inverse() * Vector3::new(0.0, 0.0, yaw_rate)
                    + Vector3::new(0.0, pitch_rate, 0.0);
                let pos = p + dir * self.length * (tau - (w * tau).sin() / w);
                return (pos, dir * a_lin, att, rate);
            }
            p += dir * self.length;
            t -= STANCE + SWING;
        }
        let last = self.headings.last().copied().unwrap_or(0.0);
        (
            p,
            Vector3::zeros(),
            Rotation3::from_axis_angle(&Vector3::z_axis(), last),
            Vector3::zeros(),
        )
    }

    /// The sensor's reading at time t: specific force and rate in the body frame.
    fn sample(&self, t: f64) -> Sample {
        let (_, acc, att, rate) = self.state(t);
        let body_to_ned = att * self.mount;
        let f = body_to_ned.inverse() * (acc - Vector3::new(0.0, 0.0, G));
        let w = self.mount.inverse() * rate;
        Sample::new(t, f, w, None).unwrap()
    }

    fn samples(&self) -> impl Iterator<Item = Sample> + '_ {
        let n = (self.duration() * self.hz) as usize;
        (0..n).map(move |i| self.sample(i as f64 / self.hz))
    }
}

fn track(samples: impl Iterator<Item = Sample>, config: TrackerConfig) -> Vec<Stride> {
    let mut tracker = Tracker::new(config);
    let mut out: Vec<Stride> = samples.filter_map(|s| tracker.push(&s)).collect();
    out.extend(tracker.finish());
    out
}

/// Every stride's times, as the protocol requires them: start, departure, end in order.
fn assert_times_in_order(strides: &[Stride]) {
    for s in strides {
        assert!(
            s.t_start_s <= s.t_depart_s && s.t_depart_s <= s.t_end_s,
            "times out of order: {s:?}"
        );
    }
}

/// The walks, tracked by one engine.
macro_rules! engine_walks {
    ($module:ident, $engine:expr) => {
        mod $module {
            use super::*;

            fn config() -> TrackerConfig {
                TrackerConfig {
                    engine: $engine,
                    ..TrackerConfig::default()
                }
            }

            #[test]
            fn ten_straight_strides_come_out_at_fourteen_metres() {
                let walk = Walk::straight(10);
                let strides = track(walk.samples(), config());
                assert_eq!(strides.len(), 10);
                for s in &strides {
                    assert!(
                        (s.length_m() - 1.4).abs() < 0.001,
                        "stride {} is {} m",
                        s.index,
                        s.length_m()
                    );
                    assert!(s.flags.is_empty(), "{:?}", s.flags);
                    assert!(s.delta_m.z.abs() < 0.005);
                }
                let end = strides.last().unwrap().position_m;
                assert!((end.x - 14.0).abs() < 0.02, "{end:?}");
                assert!(end.y.abs() < 0.02, "{end:?}");
            }

            #[test]
            fn a_tilted_and_turned_mount_gives_the_same_track() {
                let mut walk = Walk::straight(6);
                walk.mount = Rotation3::from_euler_angles(0.4, -0.7, 2.0);
                let strides = track(walk.samples(), config());
                assert_eq!(strides.len(), 6);
                let end = strides.last().unwrap().position_m;
                // without a compass, north is the first stride's direction
                assert!((end.x - 8.4).abs() < 0.02 && end.y.abs() < 0.02, "{end:?}");
            }

            #[test]
            fn a_right_angle_turn_is_kept_by_the_gyro() {
                let mut walk = Walk::straight(0);
                walk.headings = vec![0.0, 0.0, 0.0, PI / 2.0, PI / 2.0, PI / 2.0];
                let strides = track(walk.samples(), config());
                assert_eq!(strides.len(), 6);
                let end = strides.last().unwrap().position_m;
                assert!(
                    (end.x - 4.2).abs() < 0.03 && (end.y - 4.2).abs() < 0.03,
                    "{end:?}"
                );
                assert!((strides[5].heading_rad - PI / 2.0).abs() < 0.01);
            }

            #[test]
            fn a_walk_that_begins_in_motion_starts_from_its_first_stance() {
                // the recording begins mid-swing of the first stride: no standing start
                let walk = Walk::straight(10);
                let from = walk.stand_s + STANCE + 0.3;
                let samples = walk
                    .samples()
                    .filter(|s| s.t_s() >= from)
                    .map(|s| Sample::new(s.t_s() - from, *s.accel(), *s.gyro(), None).unwrap());
                // (a standing start must last longer than this walk's 0.4 s stances)
                let mut c = config();
                c.min_standing_start_s = 0.5;
                let strides = track(samples, c);
                // the first stance seen ends the first stride: nine strides from there
                assert_eq!(strides.len(), 9, "{strides:#?}");
                assert!(strides[0].flags.contains(StrideFlags::MOVING_START));
                assert!(
                    strides[1..].iter().all(|s| s.flags.is_empty()),
                    "{strides:#?}"
                );
                for s in &strides {
                    assert!((s.length_m() - 1.4).abs() < 0.01, "{s:?}");
                }
            }

            #[test]
            fn the_standing_start_measures_this_devices_gravity() {
                let walk = Walk::straight(1);
                let mut tracker = Tracker::new(config());
                for s in walk.samples() {
                    tracker.push(&s);
                }
                let start = tracker.standing_start().expect("a standing start");
                assert!((start.gravity_m_s2 - G).abs() < 1e-9);
                assert_eq!(start.t_s, 0.0);
            }

            #[test]
            fn a_gap_longer_than_half_a_second_is_flagged_and_not_integrated() {
                let walk = Walk::straight(6);
                // drop 0.8 s in the middle of the third swing
                let t_gap = walk.stand_s + 2.0 * (STANCE + SWING) + STANCE + 0.1;
                let samples = walk
                    .samples()
                    .filter(|s| s.t_s() < t_gap || s.t_s() > t_gap + 0.8);
                let strides = track(samples, config());
                let flagged: Vec<&Stride> = strides
                    .iter()
                    .filter(|s| s.flags.contains(StrideFlags::GAP))
                    .collect();
                assert_eq!(flagged.len(), 1, "{strides:#?}");
                assert_times_in_order(&strides);
                // the next stance closes an untracked stride of no length: nothing is invented
                let after: Vec<&Stride> = strides.iter().filter(|s| s.t_start_s > t_gap).collect();
                assert!(
                    after[0].flags.contains(StrideFlags::UNTRACKED) && after[0].length_m() == 0.0,
                    "{:?}",
                    after[0]
                );
                // and the strides after that are measured again
                assert!(after.len() >= 2);
                for s in &after[1..] {
                    assert!(
                        s.flags.is_empty() && (s.length_m() - 1.4).abs() < 0.005,
                        "{s:?}"
                    );
                }
            }

            #[test]
            fn a_swing_that_never_ends_is_closed_and_flagged() {
                // standing, then spinning slowly for 10 s (a ride in a lift, crawling): no stance
                let mut samples = vec![];
                for i in 0..2400 {
                    let t = i as f64 / 200.0;
                    let w = if t < 2.0 {
                        Vector3::zeros()
                    } else {
                        Vector3::new(0.0, 2.0, 0.0)
                    };
                    samples.push(Sample::new(t, Vector3::new(0.0, 0.0, G), w, None).unwrap());
                }
                let strides = track(samples.into_iter(), config());
                assert!(!strides.is_empty());
                assert_times_in_order(&strides);
                assert!(
                    strides
                        .iter()
                        .all(|s| s.flags.contains(StrideFlags::SWING_TIMEOUT)),
                    "{strides:#?}"
                );
            }

            #[test]
            fn a_swing_timed_out_as_the_foot_lands_keeps_its_times_in_order() {
                // standing, a spin of about the swing limit, standing: the timeout falls
                // around the moment the next stance begins, on either side of it
                let mut c = config();
                c.max_swing_s = 1.0;
                for k in 0..80 {
                    let spin_s = 0.8 + 0.4 * f64::from(k) / 80.0;
                    let samples = (0..1200).map(|i| {
                        let t = f64::from(i) / 200.0;
                        let turning = (2.0..2.0 + spin_s).contains(&t);
                        let w = Vector3::new(0.0, 0.0, if turning { 2.0 } else { 0.0 });
                        Sample::new(t, Vector3::new(0.0, 0.0, G), w, None).unwrap()
                    });
                    assert_times_in_order(&track(samples, c));
                }
            }

            #[test]
            fn samples_out_of_time_order_are_flagged_not_integrated() {
                let walk = Walk::straight(3);
                let mut samples: Vec<Sample> = walk.samples().collect();
                let i = (walk.stand_s + STANCE + 0.2) as usize * 200;
                samples.insert(i, samples[i - 10]);
                let strides = track(samples.into_iter(), config());
                assert_eq!(strides.len(), 3);
                assert!(strides[0].flags.contains(StrideFlags::TIME_ANOMALY));
                assert!((strides[2].position_m.x - 4.2).abs() < 0.02);
            }

            #[test]
            fn a_recording_that_never_stands_still_gives_no_standing_start() {
                // the foot turns at 1.5 rad/s at its stillest: no stance to start from
                let samples = (0..2000).map(|i| {
                    let t = i as f64 / 200.0;
                    Sample::new(
                        t,
                        Vector3::new(0.0, 0.0, G),
                        Vector3::new(3.0 * (t * 5.0).sin() + 4.5, 0.0, 0.0),
                        None,
                    )
                    .unwrap()
                });
                let mut tracker = Tracker::new(config());
                for s in samples {
                    assert!(tracker.push(&s).is_none());
                }
                assert!(tracker.standing_start().is_none());
            }

            #[test]
            fn samples_in_g_are_refused_as_gravity_and_say_what_they_measured() {
                let walk = Walk::straight(3);
                let mut tracker = Tracker::new(config());
                for s in walk.samples() {
                    let in_g = Sample::new(s.t_s(), s.accel() / 9.80665, *s.gyro(), None).unwrap();
                    assert!(tracker.push(&in_g).is_none());
                }
                assert!(tracker.standing_start().is_none());
                let g = tracker
                    .implausible_gravity()
                    .expect("a refused standing start");
                // (the last stance long enough to be one: it may hold some of the foot's motion)
                assert!((g - G / 9.80665).abs() < 1e-3, "{g}");
                // the same walk in m/s^2 is not refused
                let mut tracker = Tracker::new(config());
                for s in walk.samples() {
                    tracker.push(&s);
                }
                assert!(
                    tracker.standing_start().is_some() && tracker.implausible_gravity().is_none()
                );
            }

            #[test]
            fn a_magnetometer_that_reads_zero_is_no_compass() {
                let walk = Walk::straight(3);
                let mut tracker = Tracker::new(config());
                let mut strides = vec![];
                for s in walk.samples() {
                    let dead = Sample::new(s.t_s(), *s.accel(), *s.gyro(), Some(Vector3::zeros()))
                        .unwrap();
                    strides.extend(tracker.push(&dead));
                }
                assert_eq!(tracker.north(), NorthReference::InitialHeading);
                assert!(tracker.standing_start().unwrap().field.is_none());
                assert_eq!(strides.len(), 3);
                for s in &strides {
                    assert_eq!(s.north, NorthReference::InitialHeading);
                    assert_eq!(s.heading_source, HeadingSource::Gyroscope, "{s:?}");
                    assert!((s.length_m() - 1.4).abs() < 0.005, "{s:?}");
                }
            }

            #[test]
            fn the_deltas_sum_to_the_positions_even_when_the_first_strides_are_short() {
                // two short shuffles (under the 0.2 m that fixes north without a compass), then a walk;
                // the sensor sits turned by 90 degrees on the foot, so the frame turns by 90 degrees once
                // the first long stride fixes north, after two strides were already out
                let mount = Rotation3::from_axis_angle(&Vector3::z_axis(), PI / 2.0);
                let mut walk = Walk::straight(5);
                walk.length = 0.15;
                walk.mount = mount;
                let short: Vec<Sample> = walk
                    .samples()
                    .filter(|s| s.t_s() < walk.stand_s + 2.0 * (STANCE + SWING))
                    .collect();
                let mut long = Walk::straight(4);
                long.stand_s = 0.0;
                long.mount = mount;
                let offset = walk.stand_s + 2.0 * (STANCE + SWING);
                // the second walk starts standing where the first left off
                let rest = long
                    .samples()
                    .skip(1)
                    .map(|s| Sample::new(s.t_s() + offset, *s.accel(), *s.gyro(), None).unwrap());
                let strides = track(short.into_iter().chain(rest), config());
                assert!(strides.len() >= 5, "{}", strides.len());
                let mut sum = Vector3::zeros();
                for s in &strides {
                    sum += s.delta_m;
                    assert!(
                        (sum - s.position_m).norm() < 1e-9,
                        "stride {}: {sum:?} vs {:?}",
                        s.index,
                        s.position_m
                    );
                }
            }
        }
    };
}

engine_walks!(ekf, Engine::Ekf);
engine_walks!(paper, Engine::Paper);

#[test]
fn switching_off_the_velocity_dedrift_lets_an_accelerometer_drift_through() {
    // after the standing start the accelerometer reads 0.05 m/s^2 too much along the
    // vertical (the paper's constant global-acceleration "bias"): the de-drift removes it
    // from every swing; without it the foot climbs
    let walk = Walk::straight(4);
    let drifted = |s: Sample| {
        let (_, _, att, _) = walk.state(s.t_s());
        let b = if s.t_s() > walk.stand_s { 0.05 } else { 0.0 };
        let extra = (att * walk.mount).inverse() * Vector3::new(0.0, 0.0, -b);
        Sample::new(s.t_s(), s.accel() + extra, *s.gyro(), None).unwrap()
    };
    // the paper's engine, without the level hold (which would hide the climb)
    let paper = TrackerConfig {
        engine: Engine::Paper,
        level_band_m: 0.0,
        ..TrackerConfig::default()
    };
    let with = track(walk.samples().map(drifted), paper);
    let mut config = paper;
    config.methods.swing_accel_correction = false;
    let without = track(walk.samples().map(drifted), config);
    let up = |v: &[Stride]| v.last().unwrap().position_m.z;
    // each 0.6 s swing would climb b T^2 / 2 = 9 mm
    assert!(up(&with).abs() < 0.001, "{}", up(&with));
    assert!(up(&without) > 0.03, "{}", up(&without));
}

#[test]
fn the_filter_takes_an_instant_over_the_threshold_within_a_stance_as_one_stance() {
    // in the middle of the third stance the foot jolts at 1.5 rad/s for 20 ms (a forefoot
    // landing on a stair): the rate is over the threshold for an instant, the stance goes
    // on, and no stride of a few millimetres appears
    let walk = Walk::straight(6);
    let jolt_at = walk.stand_s + 2.0 * (STANCE + SWING) + 0.2;
    let jolted = |s: Sample| {
        if (jolt_at..jolt_at + 0.02).contains(&s.t_s()) {
            Sample::new(
                s.t_s(),
                *s.accel(),
                s.gyro() + Vector3::new(0.0, 1.5, 0.0),
                None,
            )
            .unwrap()
        } else {
            s
        }
    };
    let config = TrackerConfig {
        engine: Engine::Ekf,
        ..TrackerConfig::default()
    };
    let plain = track(walk.samples(), config);
    let strides = track(walk.samples().map(jolted), config);
    // the jolt does end the stance for the detector: without the merge it is a stride
    let mut unmerged = config;
    unmerged.filter.min_swing_s = 0.0;
    let split = track(walk.samples().map(jolted), unmerged);
    assert_eq!(split.len(), plain.len() + 1, "{split:#?}");
    assert_eq!(strides.len(), plain.len(), "{strides:#?}");
    assert!(
        strides
            .iter()
            .all(|s| s.length_m() > 1.0 || s.index == strides.len() as u64),
        "{strides:#?}"
    );
}
