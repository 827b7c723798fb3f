//! Memory stays bounded whatever the input: a million samples of a swing that never
//! ends, of standing that never ends and of noise, through both engines, and the
//! process's resident memory grows by less than 4 MB (measured: 340 kB at most, the
//! first time through; the samples themselves would take 80 MB if they were kept). Its own test binary, so that no other test's memory
//! is counted.

use nalgebra::Vector3;
use strider_tracker::{Engine, Sample, Tracker, TrackerConfig};

const N: usize = 1_000_000;
const HZ: f64 = 200.0;

/// Resident memory (bytes), from /proc/self/statm.
fn rss() -> u64 {
    let statm = std::fs::read_to_string("/proc/self/statm").expect("/proc/self/statm");
    let pages: u64 = statm
        .split_whitespace()
        .nth(1)
        .and_then(|p| p.parse().ok())
        .expect("resident pages");
    pages * 4096
}

fn feed(engine: Engine, sample: impl Fn(usize) -> Sample) -> u64 {
    let mut tracker = Tracker::new(TrackerConfig {
        engine,
        ..TrackerConfig::default()
    });
    let before = rss();
    let mut strides = 0u64;
    for k in 0..N {
        strides += u64::from(tracker.push(&sample(k)).is_some());
    }
    let _ = tracker.finish();
    let grown = rss().saturating_sub(before);
    eprintln!(
        "{engine:?}: {strides} strides, resident memory grew by {} kB",
        grown >> 10
    );
    assert!(
        grown < 4 << 20,
        "{engine:?}: resident memory grew by {} MB over {N} samples",
        grown >> 20
    );
    strides
}

fn at(k: usize, accel: Vector3<f64>, gyro: Vector3<f64>) -> Sample {
    let mag = Some(Vector3::new(0.2, 0.0, 0.4));
    Sample::new(k as f64 / HZ, accel, gyro, mag).expect("a sample")
}

#[test]
fn an_endless_swing_endless_standing_and_noise_keep_memory_bounded() {
    let g = Vector3::new(0.0, 0.0, -9.8);
    for engine in [Engine::Paper, Engine::Ekf] {
        // 3 s standing, then a foot that swings and never lands again
        feed(engine, |k| {
            if k < 600 {
                at(k, g, Vector3::zeros())
            } else {
                let s = (k as f64 * 0.05).sin();
                at(
                    k,
                    g + Vector3::new(3.0 * s, 0.0, 0.0),
                    Vector3::new(0.2, 3.0 + s, 0.1),
                )
            }
        });
        // a sensor that never moves
        feed(engine, |k| at(k, g, Vector3::zeros()));
        // noise: a deterministic scramble of every reading
        feed(engine, |k| {
            let h = (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            let u = |shift: u32| ((h >> shift) & 0xFFFF) as f64 / 65535.0 - 0.5;
            at(
                k,
                Vector3::new(40.0 * u(0), 40.0 * u(8), 40.0 * u(16)),
                Vector3::new(20.0 * u(24), 20.0 * u(32), 20.0 * u(40)),
            )
        });
    }
}
