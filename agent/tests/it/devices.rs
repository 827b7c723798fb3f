//! The sensors' own protocols without hardware: recordings of `../shared/data` and
//! `../shared/corpus` encoded here as a MicroStrain sensor and an NGIMU would send them (by
//! an encoder written for this test from the protocols' documents, not the agent's), fed
//! through a pseudo-terminal (MIP; OSC in SLIP) and a UDP socket (OSC) to the agent's
//! [`DeviceSamples`], with garbage, a corrupted checksum, dropped, duplicated and
//! reordered packets injected. The strides must equal those of the CSV path with the
//! devices' rounding (f32 numbers in g, rad/s or °/s, Gauss or µT, times in ns or 2^-32
//! s), exactly; every fault must be counted; none may stop the reading.

use crate::common;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use strider_agent::device::{DeviceSamples, DeviceStats, Link, Protocol};
use strider_agent::input::{Units, read_all};
use strider_tracker::{Sample, Stride, Tracker, TrackerConfig};

const G: f64 = 9.80665;

fn recording(path: &Path) -> Vec<Sample> {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    read_all(std::io::BufReader::new(file), Units::default())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn track(samples: &[Sample]) -> Vec<Stride> {
    let mut tracker = Tracker::new(TrackerConfig::default());
    let mut out: Vec<Stride> = samples.iter().filter_map(|s| tracker.push(s)).collect();
    out.extend(tracker.finish());
    out
}

fn v3(a: [f64; 3]) -> nalgebra::Vector3<f64> {
    nalgebra::Vector3::new(a[0], a[1], a[2])
}

// ---- MIP, as the 3DM-GX5 documentation lays it out ----

/// The MIP checksum: Fletcher-16 as the documentation writes it, over header and payload.
fn fletcher(bytes: &[u8]) -> [u8; 2] {
    let mut sum1: u32 = 0;
    let mut sum2: u32 = 0;
    for b in bytes {
        sum1 = (sum1 + u32::from(*b)) % 256;
        sum2 = (sum2 + sum1) % 256;
    }
    [sum1 as u8, sum2 as u8]
}

fn mip_field(out: &mut Vec<u8>, descriptor: u8, data: &[u8]) {
    out.push(2 + data.len() as u8);
    out.push(descriptor);
    out.extend_from_slice(data);
}

fn f32s(v: [f64; 3]) -> Vec<u8> {
    v.iter().flat_map(|x| (*x as f32).to_be_bytes()).collect()
}

/// The reference time of a sample, ns: the recording's time on a clock that started 1000 s
/// before it.
fn ns(s: &Sample) -> u64 {
    1_000_000_000_000 + (s.t_s() * 1e9).round() as u64
}

/// One IMU data packet (set 0x80): scaled accelerometer (g), gyroscope (rad/s),
/// magnetometer (Gauss) when the sample has one, reference timestamp (ns).
fn mip_packet(s: &Sample) -> Vec<u8> {
    let mut payload = Vec::with_capacity(60);
    mip_field(&mut payload, 0x04, &f32s((s.accel() / G).into()));
    mip_field(&mut payload, 0x05, &f32s((*s.gyro()).into()));
    if let Some(m) = s.mag() {
        mip_field(&mut payload, 0x06, &f32s((*m).into()));
    }
    mip_field(&mut payload, 0xD5, &ns(s).to_be_bytes());
    let mut packet = vec![0x75, 0x65, 0x80, payload.len() as u8];
    packet.extend(payload);
    let sum = fletcher(&packet);
    packet.extend(sum);
    packet
}

fn round32(v: &nalgebra::Vector3<f64>, scale: f64) -> [f64; 3] {
    [0, 1, 2].map(|k| f64::from((v[k] / scale) as f32) * scale)
}

/// What the agent should make of `samples` sent as MIP: f32 values, times in ns from the
/// first.
fn as_mip(samples: &[Sample]) -> Vec<Sample> {
    let ns0 = ns(&samples[0]);
    samples
        .iter()
        .map(|s| {
            Sample::new(
                (ns(s) - ns0) as f64 / 1e9,
                v3(round32(s.accel(), G)),
                v3(round32(s.gyro(), 1.0)),
                s.mag().map(|m| v3(round32(m, 1.0))),
            )
            .expect("a sample")
        })
        .collect()
}

// ---- OSC 1.0, as the NGIMU sends it ----

fn osc_string(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(s.as_bytes());
    out.extend(std::iter::repeat_n(0, 4 - s.len() % 4));
}

/// NTP time of a sample: 2^-32 s, from a clock at 3 900 000 000 s.
fn ntp(s: &Sample) -> u64 {
    (3_900_000_000u64 << 32) + (s.t_s() * 4_294_967_296.0).round() as u64
}

/// A bundle timed at the sample, holding its `/sensors` message (gyroscope °/s,
/// accelerometer g, magnetometer µT, barometer hPa).
fn osc_bundle(s: &Sample) -> Vec<u8> {
    let mut message = Vec::with_capacity(64);
    osc_string(&mut message, "/sensors");
    osc_string(&mut message, ",ffffffffff");
    let g = s.gyro().map(f64::to_degrees);
    let m = s.mag().expect("NGIMU recordings have a magnetometer") * 100.0;
    for x in [g[0], g[1], g[2]] {
        message.extend((x as f32).to_be_bytes());
    }
    for x in (s.accel() / G).iter() {
        message.extend((*x as f32).to_be_bytes());
    }
    for x in m.iter() {
        message.extend((*x as f32).to_be_bytes());
    }
    message.extend(1013.25f32.to_be_bytes());
    let mut bundle = Vec::with_capacity(96);
    osc_string(&mut bundle, "#bundle");
    bundle.extend(ntp(s).to_be_bytes());
    bundle.extend((message.len() as i32).to_be_bytes());
    bundle.extend(message);
    bundle
}

/// What the agent should make of `samples` sent as OSC.
fn as_osc(samples: &[Sample]) -> Vec<Sample> {
    let t0 = ntp(&samples[0]);
    samples
        .iter()
        .map(|s| {
            let g = [0, 1, 2].map(|k| f64::from(s.gyro()[k].to_degrees() as f32).to_radians());
            let m = s.mag().expect("a magnetometer");
            Sample::new(
                (ntp(s) - t0) as f64 / 4_294_967_296.0,
                v3(round32(s.accel(), G)),
                v3(g),
                Some(v3(
                    [0, 1, 2].map(|k| f64::from((m[k] * 100.0) as f32) * 0.01)
                )),
            )
            .expect("a sample")
        })
        .collect()
}

/// SLIP framing (RFC 1055): END, then the frame with END and ESC escaped, then END.
fn slip(frame: &[u8]) -> Vec<u8> {
    let mut out = vec![0xC0];
    for &b in frame {
        match b {
            0xC0 => out.extend([0xDB, 0xDC]),
            0xDB => out.extend([0xDB, 0xDD]),
            _ => out.push(b),
        }
    }
    out.push(0xC0);
    out
}

// ---- transports ----

/// Reads `n` samples from `device` (or fewer, if 60 s pass: the test then fails on the
/// count), counting them in `received` for the sender's flow control.
fn read_n(device: &mut DeviceSamples<'_>, n: usize, received: &AtomicU64) -> Vec<Sample> {
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        match device.next_sample().expect("the device reads") {
            Some(s) => {
                out.push(s);
                received.fetch_add(1, Ordering::Relaxed);
            }
            None => break,
        }
    }
    out
}

fn deadline(limit: Duration) -> Box<dyn Fn() -> bool> {
    let end = Instant::now() + limit;
    Box::new(move || Instant::now() > end)
}

/// Sends `chunks` through a new pseudo-terminal at `link` (a symbolic link to it, so that
/// a test can unplug and plug again), from a thread; returns the thread.
struct Pty {
    master: serialport::TTYPort,
    // held open so that the terminal lives until the agent has opened it
    _slave: serialport::TTYPort,
}

fn plug(link: &Path) -> Pty {
    let (master, slave) = serialport::TTYPort::pair().expect("a pseudo-terminal");
    let name = serialport::SerialPort::name(&slave).expect("its name");
    let _ = std::fs::remove_file(link);
    std::os::unix::fs::symlink(&name, link).expect("the link to the terminal");
    Pty {
        master,
        _slave: slave,
    }
}

fn write_all(pty: &mut Pty, bytes: &[u8]) {
    // in pieces of varied size, as a USB serial adapter delivers them
    let mut k = 0usize;
    let mut rest = bytes;
    while !rest.is_empty() {
        let n = rest.len().min([1, 7, 64, 300, 4096][k % 5]);
        std::io::Write::write_all(&mut pty.master, &rest[..n]).expect("write to the terminal");
        rest = &rest[n..];
        k += 1;
    }
}

fn mip_stream(samples: &[Sample]) -> Vec<u8> {
    samples.iter().flat_map(mip_packet).collect()
}

fn assert_same_strides(got: &[Sample], expected: &[Sample], what: &str) -> usize {
    assert_eq!(got.len(), expected.len(), "{what}: samples");
    for (k, (a, b)) in got.iter().zip(expected).enumerate() {
        assert_eq!(a, b, "{what}: sample {k}");
    }
    let (s1, s2) = (track(got), track(expected));
    assert_eq!(s1, s2, "{what}: strides");
    s1.len()
}

fn recordings(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out: Vec<_> = std::fs::read_dir(dir)
        .expect("the folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|e| e == "csv")
                && p.with_extension("json").exists()
                && !p.to_string_lossy().ends_with("_truth.csv")
                && !p.to_string_lossy().ends_with("_stances.csv")
        })
        .collect();
    out.sort();
    out
}

/// Every recording of both folders, as MIP through a pseudo-terminal: the same samples and
/// strides as the CSV path with MIP's rounding, nothing lost, nothing counted as a fault.
/// The devices' rounding itself moves the final position by little (the largest move is
/// asserted below).
#[test]
fn every_recording_through_mip_on_a_pty_tracks_as_its_csv() {
    let (Some(data), Some(corpus)) = (common::data_dir(), common::corpus_dir()) else {
        return;
    };
    let dir = tempfile::tempdir().expect("a temporary folder");
    let link = dir.path().join("imu");
    let (mut files, mut strides, mut worst_m) = (0, 0, 0.0f64);
    for path in recordings(&data).into_iter().chain(recordings(&corpus)) {
        let samples = recording(&path);
        let expected = as_mip(&samples);
        let mut pty = plug(&link);
        let mut device = DeviceSamples::open(
            Protocol::Mip,
            Link::Serial {
                device: link.to_string_lossy().into_owned(),
                baud: 921_600,
            },
            &[],
            deadline(Duration::from_secs(120)),
        )
        .expect("the pseudo-terminal opens");
        let bytes = mip_stream(&samples);
        let writer = std::thread::spawn(move || {
            write_all(&mut pty, &bytes);
            pty
        });
        let got = read_n(&mut device, expected.len(), &AtomicU64::new(0));
        let _pty = writer.join().expect("the writer");
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        strides += assert_same_strides(&got, &expected, &name);
        let stats = device.stats();
        assert_eq!(
            stats,
            DeviceStats {
                samples: samples.len() as u64,
                gaps: stats.gaps,
                missing: stats.missing,
                ..DeviceStats::default()
            },
            "{name}: no fault"
        );
        // the recording's own gaps, seen through the device clock as in the CSV
        let csv_gaps = gaps_in(&expected, device.period_s().expect("a period"));
        assert_eq!((stats.gaps, stats.missing), csv_gaps, "{name}: gaps");
        // how much the device formats move the end of the track
        let end = |s: &[Stride]| {
            s.last()
                .map_or(nalgebra::Vector3::zeros(), |s| s.position_m)
        };
        let (a, b) = (end(&track(&samples)), end(&track(&expected)));
        worst_m = worst_m.max((a - b).xy().norm());
        files += 1;
    }
    eprintln!(
        "{files} recordings, {strides} strides through MIP; the device's rounding moves a track's end by at most {worst_m:.2e} m"
    );
    assert!(files >= 58, "{files} recordings");
    assert!(
        worst_m < 0.05,
        "the rounding of f32 moves a track's end by {worst_m} m"
    );
}

/// The gaps a device clock would count in a recording's own times.
fn gaps_in(samples: &[Sample], period: f64) -> (u64, u64) {
    samples
        .windows(2)
        .skip(64)
        .map(|w| w[1].t_s() - w[0].t_s())
        .filter(|dt| *dt > 1.5 * period)
        .fold((0, 0), |(g, m), dt| {
            (
                g + 1,
                m + ((dt / period).round() as u64).saturating_sub(1).max(1),
            )
        })
}

fn open_pty(link: &Path, protocol: Protocol) -> DeviceSamples<'static> {
    DeviceSamples::open(
        protocol,
        Link::Serial {
            device: link.to_string_lossy().into_owned(),
            baud: 115_200,
        },
        &[],
        deadline(Duration::from_secs(60)),
    )
    .expect("the pseudo-terminal opens")
}

/// A packet whose bytes hold no sync pair after its own: corrupting it costs exactly one
/// bad checksum (another pair inside would be a second candidate).
fn clean_packet_at(packets: &[Vec<u8>], from: usize) -> usize {
    (from..packets.len())
        .find(|&k| !packets[k][1..].windows(2).any(|w| w == [0x75, 0x65]))
        .expect("a packet without a sync pair inside")
}

/// Garbage between packets, one packet with a corrupted checksum, five packets dropped:
/// each counted as what it is, the rest read exactly, the strides those of the CSV without
/// the lost samples.
#[test]
fn mip_faults_are_counted_and_survived() {
    let Some(data) = common::data_dir() else {
        return;
    };
    let samples = recording(&data.join("gd32_loop80m_mag.csv"));
    let packets: Vec<Vec<u8>> = samples.iter().map(mip_packet).collect();
    let corrupt = clean_packet_at(&packets, 2000);
    let dropped = 3000..3005;
    // no sync byte in it: it is garbage through and through
    let garbage: Vec<u8> = (0u8..37)
        .map(|k| k.wrapping_mul(7) | 0x80)
        .filter(|b| *b != 0x75)
        .collect();
    let mut bytes = Vec::new();
    let mut kept = Vec::new();
    for (k, p) in packets.iter().enumerate() {
        if k == 1000 {
            bytes.extend(&garbage);
        }
        if dropped.contains(&k) {
            continue;
        }
        if k == corrupt {
            let mut bad = p.clone();
            let n = bad.len();
            bad[n - 1] ^= 0x5A;
            bytes.extend(bad);
            continue;
        }
        bytes.extend(p);
        kept.push(samples[k]);
    }
    let expected = as_mip(&kept);
    let dir = tempfile::tempdir().expect("a temporary folder");
    let link = dir.path().join("imu");
    let mut pty = plug(&link);
    let mut device = open_pty(&link, Protocol::Mip);
    let writer = std::thread::spawn(move || {
        write_all(&mut pty, &bytes);
        pty
    });
    let got = read_n(&mut device, expected.len(), &AtomicU64::new(0));
    let _pty = writer.join().expect("the writer");
    assert_same_strides(&got, &expected, "gd32 with faults");
    let stats = device.stats();
    let (gaps, missing) = gaps_in(&as_mip(&samples), device.period_s().expect("a period"));
    assert_eq!(stats.bad_checksums, 1, "{stats}");
    assert_eq!(
        stats.garbage_bytes,
        (garbage.len() + packets[corrupt].len()) as u64,
        "{stats}"
    );
    assert_eq!(stats.samples, kept.len() as u64, "{stats}");
    assert_eq!((stats.malformed, stats.out_of_order), (0, 0), "{stats}");
    // the two losses are gaps of 1 and 5 samples, beyond those the recording has itself
    assert_eq!(
        (stats.gaps, stats.missing),
        (gaps + 2, missing + 6),
        "{stats}"
    );
}

/// The NGIMU recordings as OSC bundles over UDP: exactly the CSV path with OSC's rounding
/// when nothing is injected; then with datagrams dropped, one duplicated, two swapped and
/// one that is not OSC, each counted.
#[test]
fn ngimu_recordings_over_udp_track_as_their_csv_and_faults_are_counted() {
    let Some(data) = common::data_dir() else {
        return;
    };
    let mut files = 0;
    for path in recordings(&data) {
        let samples = recording(&path);
        if samples[0].mag().is_none() || !path.to_string_lossy().contains("xio_") {
            continue;
        }
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let datagrams: Vec<Vec<u8>> = samples.iter().map(osc_bundle).collect();
        // clean
        let got = udp_run(&datagrams, samples.len());
        let (received, stats) = (got.0, got.1);
        assert_eq!(
            (stats.gaps, stats.missing),
            gaps_in(&as_osc(&samples), got.2),
            "{name}: {stats}"
        );
        assert_same_strides(&received, &as_osc(&samples), &name);
        assert_eq!(
            (stats.malformed, stats.out_of_order, stats.untimed),
            (0, 0, 0),
            "{name}: {stats}"
        );
        // faults: 300..303 dropped, 500 sent twice, 700 and 701 swapped, garbage at 900
        let mut faulty = Vec::new();
        let mut kept = Vec::new();
        for k in 0..datagrams.len() {
            match k {
                300..=302 => continue,
                500 => {
                    faulty.push(datagrams[k].clone());
                    faulty.push(datagrams[k].clone());
                }
                700 => faulty.push(datagrams[701].clone()),
                701 => faulty.push(datagrams[700].clone()),
                900 => {
                    faulty.push(b"not OSC at all!!".to_vec());
                    faulty.push(datagrams[k].clone());
                }
                _ => faulty.push(datagrams[k].clone()),
            }
            // 700 arrives after 701: it is out of order, dropped
            if !(300..=302).contains(&k) && k != 700 {
                kept.push(samples[k]);
            }
        }
        let (received, stats, period) = udp_run(&faulty, kept.len());
        let expected: Vec<Sample> = as_osc(&samples)
            .into_iter()
            .zip(&samples)
            .enumerate()
            .filter(|(k, _)| !(300..=302).contains(k) && *k != 700)
            .map(|(_, (e, _))| e)
            .collect();
        assert_same_strides(&received, &expected, &format!("{name} with faults"));
        assert_eq!(stats.malformed, 1, "{name}: {stats}");
        // the duplicate, and 700 after 701
        assert_eq!(stats.out_of_order, 2, "{name}: {stats}");
        // 300..303 lost, and 700 (dropped as late) leaves a gap of one before 701
        let (gaps, missing) = gaps_in(&as_osc(&samples), period);
        assert_eq!(
            (stats.gaps, stats.missing),
            (gaps + 2, missing + 4),
            "{name}: {stats}"
        );
        files += 1;
    }
    assert!(files >= 2, "{files} NGIMU recordings with a magnetometer");
}

/// Sends `datagrams` to a device on 127.0.0.1:0, never more than 100 ahead of what it has
/// read (UDP has no flow control of its own), and reads `n` samples.
fn udp_run(datagrams: &[Vec<u8>], n: usize) -> (Vec<Sample>, DeviceStats, f64) {
    let mut device = DeviceSamples::open(
        Protocol::Osc,
        Link::Udp("127.0.0.1:0".parse().unwrap()),
        &[],
        deadline(Duration::from_secs(60)),
    )
    .expect("the socket");
    let to = device.local_addr().expect("its address");
    let received = std::sync::Arc::new(AtomicU64::new(0));
    let datagrams = datagrams.to_vec();
    let seen = received.clone();
    let sender = std::thread::spawn(move || {
        let socket = std::net::UdpSocket::bind("127.0.0.1:0").expect("a socket");
        for (k, d) in datagrams.iter().enumerate() {
            while k as u64 > seen.load(Ordering::Relaxed) + 100 {
                std::thread::sleep(Duration::from_micros(200));
            }
            socket.send_to(d, to).expect("send");
        }
    });
    let got = read_n(&mut device, n, &received);
    sender.join().expect("the sender");
    let period = device.period_s().expect("a period");
    (got, device.stats(), period)
}

/// OSC in SLIP over a pseudo-terminal (`osc-serial:`): a frame with a bad escape is lost
/// and counted, the rest is read exactly.
#[test]
fn ngimu_slip_over_a_pty_survives_a_bad_frame() {
    let Some(data) = common::data_dir() else {
        return;
    };
    let samples = recording(&data.join("xio_straight_line_mag.csv"));
    let mut bytes = Vec::new();
    for (k, s) in samples.iter().enumerate() {
        if k == 400 {
            bytes.extend([0xC0, 0x01, 0xDB, 0x07, 0xC0]);
        }
        bytes.extend(slip(&osc_bundle(s)));
    }
    let expected = as_osc(&samples);
    let dir = tempfile::tempdir().expect("a temporary folder");
    let link = dir.path().join("ngimu");
    let mut pty = plug(&link);
    let mut device = open_pty(&link, Protocol::Osc);
    let writer = std::thread::spawn(move || {
        write_all(&mut pty, &bytes);
        pty
    });
    let got = read_n(&mut device, expected.len(), &AtomicU64::new(0));
    let _pty = writer.join().expect("the writer");
    assert_same_strides(&got, &expected, "xio_straight_line over SLIP");
    let stats = device.stats();
    assert_eq!((stats.malformed, stats.out_of_order), (1, 0), "{stats}");
}

/// The cable is pulled halfway through a walk and plugged in again 0.5 s later; the
/// sensor restarts its clock. Reading goes on in the same reader, the time goes on from
/// where it was plus the outage, and nothing sent while it was plugged in is lost.
#[test]
fn a_serial_device_that_goes_away_and_comes_back_is_read_again() {
    let Some(data) = common::data_dir() else {
        return;
    };
    let samples = recording(&data.join("gd36_outback76m_mag.csv"));
    let half = samples.len() / 2;
    let dir = tempfile::tempdir().expect("a temporary folder");
    let link = dir.path().join("imu");
    let mut pty = plug(&link);
    let mut device = open_pty(&link, Protocol::Mip);
    let first = mip_stream(&samples[..half]);
    let writer = std::thread::spawn(move || {
        write_all(&mut pty, &first);
        pty
    });
    let mut got = read_n(&mut device, half, &AtomicU64::new(0));
    let pty = writer.join().expect("the writer");
    // unplugged: the terminal closes
    let unplugged = Instant::now();
    drop(pty);
    std::fs::remove_file(&link).expect("the link goes");
    // plugged in again, after half a second, by another terminal; the sensor's clock
    // starts again from zero
    let link2 = link.clone();
    let second: Vec<Sample> = samples[half..]
        .iter()
        .map(|s| {
            Sample::new(
                s.t_s() - samples[half].t_s(),
                *s.accel(),
                *s.gyro(),
                s.mag().copied(),
            )
            .expect("a sample")
        })
        .collect();
    let rest = mip_stream(&second);
    let writer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(500));
        let mut pty = plug(&link2);
        // the agent polls for the device; give it time to open before the data flows
        std::thread::sleep(Duration::from_millis(600));
        write_all(&mut pty, &rest);
        pty
    });
    got.extend(read_n(
        &mut device,
        samples.len() - half,
        &AtomicU64::new(0),
    ));
    let _pty = writer.join().expect("the writer");
    let stats = device.stats();
    assert_eq!(stats.disconnects, 1, "{stats}");
    assert_eq!(got.len(), samples.len(), "{stats}");
    // the first half exactly as sent; the second continues after the outage
    assert_eq!(got[..half], as_mip(&samples[..half])[..]);
    let outage = got[half].t_s() - got[half - 1].t_s();
    assert!(
        outage > 0.2 && outage <= unplugged.elapsed().as_secs_f64() + 1.0,
        "the outage is {outage} s"
    );
    assert!(
        got.windows(2).all(|w| w[1].t_s() > w[0].t_s()),
        "time increases"
    );
    let strides = track(&got);
    assert!(strides.len() > 20, "{} strides", strides.len());
}

/// CSV rows over a serial device (`serial:`), the cable pulled between two rows' bytes and
/// plugged in again: the cut line's rest and the header the device sends again are
/// dropped, every whole row after is read, in one stream.
#[test]
fn a_csv_serial_device_that_goes_away_is_read_again_as_one_stream() {
    let Some(data) = common::data_dir() else {
        return;
    };
    let text = std::fs::read_to_string(data.join("gd36_outback76m_mag.csv")).expect("CSV");
    let lines: Vec<&str> = text.lines().collect();
    let (header, rows) = (lines[0], &lines[1..]);
    let half = rows.len() / 2;
    let dir = tempfile::tempdir().expect("a temporary folder");
    let link = dir.path().join("csv-imu");
    let mut pty = plug(&link);
    let source = strider_agent::run::source::Source::Serial(link.to_string_lossy().into_owned());
    let opened = source
        .open(115_200, deadline(Duration::from_secs(60)))
        .expect("the pseudo-terminal opens");
    // the header, the first half, and the start of a row the cable cuts
    let mut first = format!("{header}\n");
    for r in &rows[..half] {
        first.push_str(r);
        first.push('\n');
    }
    first.push_str(&rows[half][..10]);
    let writer = std::thread::spawn(move || {
        write_all(&mut pty, first.as_bytes());
        pty
    });
    let mut reader =
        strider_agent::input::SampleReader::new(opened.reader, Units::default()).expect("header");
    let mut got = Vec::new();
    while got.len() < half {
        got.push(reader.next_sample().expect("a row").expect("not the end"));
    }
    let pty = writer.join().expect("the writer");
    drop(pty);
    std::fs::remove_file(&link).expect("unplugged");
    // plugged in again: the rest of the cut row, the header again, the second half
    let mut second = format!("{}\n{header}\n", &rows[half][10..]);
    for r in &rows[half + 1..] {
        second.push_str(r);
        second.push('\n');
    }
    let writer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(400));
        let mut pty = plug(&link);
        std::thread::sleep(Duration::from_millis(600));
        write_all(&mut pty, second.as_bytes());
        pty
    });
    while got.len() < rows.len() - 1 {
        match reader.next_sample().expect("a row") {
            Some(s) => got.push(s),
            None => break,
        }
    }
    let _pty = writer.join().expect("the writer");
    // every row but the one cut by the cable, in order
    let all = recording(&data.join("gd36_outback76m_mag.csv"));
    let expected: Vec<Sample> = all
        .iter()
        .enumerate()
        .filter(|(k, _)| *k != half)
        .map(|(_, s)| *s)
        .collect();
    assert_eq!(got.len(), expected.len());
    assert!(got == expected, "the rows read are the rows sent");
}

/// `--mip-rate`'s commands to a fake 3DM-GX5 on a pseudo-terminal, which parses them with
/// this test's own framing, answers each (refusing the message format, as a model without
/// a magnetometer would) and then streams: the agent records each answer, and reads on.
#[test]
fn mip_configuration_is_sent_and_its_answers_are_read() {
    let Some(data) = common::data_dir() else {
        return;
    };
    let samples = recording(&data.join("gd39_spiral98m_mag.csv"));
    let dir = tempfile::tempdir().expect("a temporary folder");
    let link = dir.path().join("gx5");
    let mut pty = plug(&link);
    let stream = mip_stream(&samples[..500]);
    let sensor = std::thread::spawn(move || {
        // read the four commands: sync, set, length, payload, checksum
        let mut got: Vec<Vec<u8>> = Vec::new();
        let mut buf = Vec::new();
        let mut chunk = [0u8; 256];
        while got.len() < 4 {
            match std::io::Read::read(&mut pty.master, &mut chunk) {
                Ok(n) => buf.extend_from_slice(&chunk[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
                Err(e) => panic!("the fake sensor reads: {e}"),
            }
            while buf.len() >= 4 && buf.len() >= 6 + usize::from(buf[3]) {
                assert_eq!(
                    &buf[..2],
                    &[0x75, 0x65],
                    "a command starts with the sync bytes"
                );
                let n = 6 + usize::from(buf[3]);
                let packet: Vec<u8> = buf.drain(..n).collect();
                assert_eq!(fletcher(&packet[..n - 2]), [packet[n - 2], packet[n - 1]]);
                let (set, command) = (packet[2], packet[5]);
                let code = u8::from(set == 0x0C && command == 0x08) * 3;
                let mut reply = vec![0x75, 0x65, set, 4, 4, 0xF1, command, code];
                let sum = fletcher(&reply);
                reply.extend(sum);
                std::io::Write::write_all(&mut pty.master, &reply).expect("reply");
                got.push(packet);
            }
        }
        write_all(&mut pty, &stream);
        (pty, got)
    });
    let init = strider_agent::device::mip::configure(1000, 200, 0xD5);
    let mut device = DeviceSamples::open(
        Protocol::Mip,
        Link::Serial {
            device: link.to_string_lossy().into_owned(),
            baud: 115_200,
        },
        &init,
        deadline(Duration::from_secs(60)),
    )
    .expect("configured");
    use strider_agent::device::mip::Reply;
    assert_eq!(
        device.replies(),
        &[Reply::Ack, Reply::Nack(3), Reply::Ack, Reply::Ack]
    );
    let got = read_n(&mut device, 500, &AtomicU64::new(0));
    let (_pty, commands) = sensor.join().expect("the fake sensor");
    // idle, the message format (four fields at decimation 5), enable the stream, resume
    let kinds: Vec<(u8, u8)> = commands.iter().map(|c| (c[2], c[5])).collect();
    assert_eq!(
        kinds,
        [(0x01, 0x02), (0x0C, 0x08), (0x0C, 0x11), (0x01, 0x06)]
    );
    assert_eq!(&commands[1][6..8], &[0x01, 4], "use new, four descriptors");
    assert_eq!(got.len(), 500);
    assert_eq!(got, as_mip(&samples[..500]));
}
