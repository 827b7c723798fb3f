//! Decoding the sensors' own protocols, one core: MIP packets in 4 KiB pieces of a byte
//! stream (as a serial port delivers them), OSC bundles one per datagram (UDP) and SLIP-
//! framed in 4 KiB pieces (serial), each into [`Sample`]s through the device clock,
//! against parsing the same samples as CSV (the agent's other input) in the same run.
//! Input: the 200 Hz recordings of `../shared/data` with a magnetometer, repeated to ten
//! minutes (120,000 samples), encoded in memory before the measurement. Target: 1 M
//! samples/s or more for each protocol.
//!
//! `cargo bench -p strider-agent --bench decode`

mod common;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::collections::VecDeque;
use std::hint::black_box;
use std::path::PathBuf;
use strider_agent::device::{Decoding, G, Protocol, mip};
use strider_agent::input::{Units, read_all};
use strider_tracker::Sample;

fn data_dir() -> PathBuf {
    std::env::var_os("STRIDER_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"))
}

/// Ten minutes of 200 Hz samples with a magnetometer.
fn samples() -> Vec<Sample> {
    let mut out = Vec::new();
    let mut offset = 0.0;
    while offset < 600.0 {
        for name in [
            "gd32_loop80m_mag",
            "gd36_outback76m_mag",
            "gd39_spiral98m_mag",
        ] {
            let path = data_dir().join(format!("{name}.csv"));
            let file = std::fs::File::open(&path)
                .unwrap_or_else(|e| panic!("{} is needed for this benchmark: {e}", path.display()));
            let samples = read_all(std::io::BufReader::new(file), Units::default()).expect("CSV");
            let mut last = offset;
            for s in samples {
                last = offset + s.t_s();
                out.push(
                    Sample::new(last, *s.accel(), *s.gyro(), s.mag().copied()).expect("sample"),
                );
            }
            offset = last + 0.005;
        }
    }
    out
}

fn csv(samples: &[Sample]) -> Vec<u8> {
    let mut out = String::from("t_s,ax,ay,az,gx,gy,gz,mx,my,mz\n");
    for s in samples {
        let (a, g, m) = (s.accel(), s.gyro(), s.mag().expect("a field"));
        out.push_str(&format!(
            "{:.6},{:.5},{:.5},{:.5},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}\n",
            s.t_s(),
            a[0],
            a[1],
            a[2],
            g[0],
            g[1],
            g[2],
            m[0],
            m[1],
            m[2]
        ));
    }
    out.into_bytes()
}

fn mip_stream(samples: &[Sample]) -> Vec<u8> {
    let mut out = Vec::new();
    for s in samples {
        let mut p = vec![0x75, 0x65, mip::SENSOR_DATA, 0];
        for (d, v, scale) in [
            (mip::field::ACCEL, s.accel(), G),
            (mip::field::GYRO, s.gyro(), 1.0),
            (mip::field::MAG, s.mag().expect("a field"), 1.0),
        ] {
            p.extend([14, d]);
            for x in v.iter() {
                p.extend(((x / scale) as f32).to_be_bytes());
            }
        }
        p.extend([10, mip::field::REFERENCE_TIME]);
        p.extend(((s.t_s() * 1e9) as u64).to_be_bytes());
        p[3] = (p.len() - 4) as u8;
        let sum = mip::checksum(&p);
        p.extend(sum);
        out.extend(p);
    }
    out
}

fn osc_datagrams(samples: &[Sample]) -> Vec<Vec<u8>> {
    use rosc::{OscBundle, OscMessage, OscPacket, OscTime, OscType};
    samples
        .iter()
        .map(|s| {
            let f = |x: f64| OscType::Float(x as f32);
            let mut args: Vec<OscType> = s.gyro().iter().map(|x| f(x.to_degrees())).collect();
            args.extend(s.accel().iter().map(|x| f(x / G)));
            args.extend(s.mag().expect("a field").iter().map(|x| f(x * 100.0)));
            args.push(f(1013.25));
            let ntp = (3_900_000_000u64 << 32) + (s.t_s() * 4_294_967_296.0) as u64;
            let bundle = OscPacket::Bundle(OscBundle {
                timetag: OscTime::from(((ntp >> 32) as u32, ntp as u32)),
                content: vec![OscPacket::Message(OscMessage {
                    addr: "/sensors".into(),
                    args,
                })],
            });
            rosc::encoder::encode(&bundle).expect("OSC")
        })
        .collect()
}

fn slip(datagrams: &[Vec<u8>]) -> Vec<u8> {
    let mut out = Vec::new();
    for d in datagrams {
        out.push(0xC0);
        for &b in d {
            match b {
                0xC0 => out.extend([0xDB, 0xDC]),
                0xDB => out.extend([0xDB, 0xDD]),
                _ => out.push(b),
            }
        }
        out.push(0xC0);
    }
    out
}

fn decode_stream(protocol: Protocol, bytes: &[u8], n: u64) {
    let mut decoding = Decoding::new(protocol, false);
    let mut out = VecDeque::with_capacity(1024);
    let mut count = 0u64;
    for piece in bytes.chunks(4096) {
        decoding.feed(piece, &mut out);
        for s in out.drain(..) {
            black_box(s);
            count += 1;
        }
    }
    assert_eq!(count, n);
}

fn bench(c: &mut Criterion) {
    let samples = samples();
    let n = samples.len() as u64;
    let csv = csv(&samples);
    let mip = mip_stream(&samples);
    let datagrams = osc_datagrams(&samples);
    let slipped = slip(&datagrams);
    let mut group = c.benchmark_group("decode");
    group.throughput(Throughput::Elements(n));
    group.sample_size(20);
    group.bench_function("csv_parse_baseline", |b| {
        b.iter(|| assert_eq!(common::parse_csv(&csv), n))
    });
    group.bench_function("mip_stream", |b| {
        b.iter(|| decode_stream(Protocol::Mip, &mip, n))
    });
    group.bench_function("osc_slip_stream", |b| {
        b.iter(|| decode_stream(Protocol::Osc, &slipped, n))
    });
    group.bench_function("osc_udp_datagrams", |b| {
        b.iter(|| {
            let mut decoding = Decoding::new(Protocol::Osc, true);
            let mut out = VecDeque::with_capacity(4);
            let mut count = 0u64;
            for d in &datagrams {
                decoding.feed(d, &mut out);
                for s in out.drain(..) {
                    black_box(s);
                    count += 1;
                }
            }
            assert_eq!(count, n);
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
