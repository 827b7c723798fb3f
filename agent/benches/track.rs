//! Throughput of `track` end to end (CSV parsing included), with each engine, against CSV
//! parsing alone as the baseline measured in the same run; and of the tracker alone on
//! samples already parsed (the filter engine with its defaults, and with the paper's fixed
//! stance threshold and no building heading, the configuration of before issue 14, as the
//! baseline). Input: the 200 Hz recordings of `../shared/data` concatenated in memory to
//! ten minutes (120,000 samples).
//!
//! `cargo bench -p strider-agent --bench track`

mod common;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use std::path::PathBuf;
use strider_agent::input::{SampleReader, Units};
use strider_agent::track::track;
use strider_tracker::{Engine, TrackerConfig};

fn data_dir() -> PathBuf {
    std::env::var_os("STRIDER_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"))
}

/// Ten minutes of 200 Hz walking as CSV bytes, and its sample count.
fn ten_minutes() -> (Vec<u8>, u64) {
    let dir = data_dir();
    let names = [
        "gd32_loop80m_mag",
        "gd36_outback76m_mag",
        "gd39_spiral98m_mag",
    ];
    let mut out = String::from("t_s,ax,ay,az,gx,gy,gz\n");
    let (mut offset, mut n) = (0.0, 0u64);
    while offset < 600.0 {
        for name in names {
            let path = dir.join(format!("{name}.csv"));
            let text = std::fs::read_to_string(&path)
                .unwrap_or_else(|e| panic!("{} is needed for this benchmark: {e}", path.display()));
            let mut last = 0.0;
            for line in text.lines().skip(1) {
                let mut fields = line.split(',');
                let t: f64 = fields.next().and_then(|f| f.parse().ok()).expect("a time");
                last = t + offset;
                let rest: Vec<&str> = fields.take(6).collect();
                out.push_str(&format!("{last:.6},{}\n", rest.join(",")));
                n += 1;
            }
            offset = last + 0.005;
        }
    }
    (out.into_bytes(), n)
}

fn bench(c: &mut Criterion) {
    let (csv, n) = ten_minutes();
    let mut group = c.benchmark_group("track");
    group.throughput(Throughput::Elements(n));
    group.sample_size(20);
    group.bench_function("parse_only_baseline", |b| {
        b.iter(|| assert_eq!(common::parse_csv(&csv), n))
    });
    for engine in [Engine::Paper, Engine::Ekf] {
        let config = TrackerConfig {
            engine,
            ..TrackerConfig::default()
        };
        group.bench_function(format!("parse_and_track_{}", engine.as_str()), |b| {
            b.iter(|| {
                let reader = SampleReader::new(csv.as_slice(), Units::default()).expect("header");
                let t = track(reader, config, Units::default()).expect("a track");
                black_box(t.strides.len())
            })
        });
    }
    let samples: Vec<strider_tracker::Sample> = SampleReader::new(csv.as_slice(), Units::default())
        .expect("header")
        .map(|s| s.expect("sample"))
        .collect();
    let mut before = TrackerConfig::default();
    before.stance.adaptive = None;
    before.stance.min_stance_s = 0.06;
    before.building.enabled = false;
    for (name, config) in [
        ("tracker_only_ekf", TrackerConfig::default()),
        ("tracker_only_ekf_fixed_threshold_baseline", before),
    ] {
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut tracker = strider_tracker::Tracker::new(config);
                let mut strides = 0usize;
                for s in &samples {
                    strides += usize::from(tracker.push(s).is_some());
                }
                black_box(strides)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
