//! Sensors read in their own protocols, as they come out of the box: LORD MicroStrain's
//! binary MIP over serial or USB ([`mip`]), and x-io NGIMU's OSC over UDP or SLIP-framed
//! over serial ([`osc`]). [`DeviceSamples`] turns what a device sends into [`Sample`]s in
//! the units of the rest of the agent (m/s², rad/s, Gauss), timed by the device's own clock
//! ([`Clock`]): a dropped packet becomes a gap the tracker sees, not a shorter stride.
//!
//! Nothing a device sends stops the reading: garbage, bad checksums, malformed packets,
//! samples out of order, dropped packets are counted ([`DeviceStats`]) and logged. A
//! serial device that goes away (an unplugged cable) is waited for and read again when it
//! comes back, in the same session.

pub mod mip;
pub mod osc;

use std::collections::VecDeque;
use std::io::Read;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};
use strider_tracker::Sample;

/// Standard gravity, m/s² per g (the devices' accelerometer unit).
pub const G: f64 = 9.80665;

/// The protocol a device speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// MIP packets.
    Mip,
    /// OSC packets: one per datagram (UDP), SLIP-framed (serial).
    Osc,
}

/// Where the bytes come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Link {
    /// A serial device at a baud rate.
    Serial {
        /// The device's path.
        device: String,
        /// Its baud rate.
        baud: u32,
    },
    /// A UDP socket bound to this address.
    Udp(SocketAddr),
}

impl std::fmt::Display for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Link::Serial { device, baud } => write!(f, "{device} at {baud} baud"),
            Link::Udp(addr) => write!(f, "UDP {addr}"),
        }
    }
}

/// A device time: a count of ticks (exact), or seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DeviceTime {
    /// `count` ticks of `1 / per_s` seconds.
    Ticks {
        /// The count (unwrapped).
        count: u64,
        /// Ticks per second.
        per_s: f64,
    },
    /// Seconds on the device's clock (GPS time).
    Seconds(f64),
}

/// One reading, in SI units, with the device's time when it has one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// The device's sampling time.
    pub time: Option<DeviceTime>,
    /// Specific force, m/s².
    pub accel: [f64; 3],
    /// Angular rate, rad/s.
    pub gyro: [f64; 3],
    /// Magnetic field, Gauss.
    pub mag: Option<[f64; 3]>,
}

/// Everything counted while reading a device.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DeviceStats {
    /// Samples passed on.
    pub samples: u64,
    /// Bytes outside any good packet.
    pub garbage_bytes: u64,
    /// Packets whose checksum did not match.
    pub bad_checksums: u64,
    /// Packets that decode to nothing usable (bad fields, bad SLIP escapes, OSC that does
    /// not parse, a sensor packet without accelerometer or gyroscope).
    pub malformed: u64,
    /// Packets of other kinds (command replies, other OSC messages), passed over.
    pub other: u64,
    /// Samples not after the one before (duplicates, reordered datagrams), dropped.
    pub out_of_order: u64,
    /// Gaps in the device's time longer than 1.5 periods.
    pub gaps: u64,
    /// Samples the gaps left out, estimated from the period.
    pub missing: u64,
    /// Times the serial device went away.
    pub disconnects: u64,
    /// Samples without a usable device time (none, or of another kind than the stream's),
    /// placed one period after the last sample (or, in a stream without time, by arrival).
    pub untimed: u64,
    /// Times the device's clock went back by more than a second while connected (a sensor
    /// reset): reading goes on after the last sample.
    pub clock_restarts: u64,
}

impl DeviceStats {
    fn faults(&self) -> u64 {
        self.garbage_bytes
            + self.bad_checksums
            + self.malformed
            + self.out_of_order
            + self.gaps
            + self.disconnects
            + self.clock_restarts
    }
}

impl std::fmt::Display for DeviceStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} samples; {} garbage bytes, {} bad checksums, {} malformed packets, {} out of order, {} gaps ({} samples missing), {} disconnects, {} clock restarts, {} other packets, {} without a device time",
            self.samples,
            self.garbage_bytes,
            self.bad_checksums,
            self.malformed,
            self.out_of_order,
            self.gaps,
            self.missing,
            self.disconnects,
            self.clock_restarts,
            self.other,
            self.untimed
        )
    }
}

/// Samples needed to find the device's period.
const PERIOD_SAMPLES: usize = 64;

/// Device times made into the tracker's `t_s`: seconds since the first sample, strictly
/// increasing, with the period found from the data and gaps counted.
#[derive(Debug, Default)]
pub struct Clock {
    /// The device time of `t_s = base_s` (ticks, or seconds).
    origin: Option<(DeviceTime, f64)>,
    last_t: Option<f64>,
    intervals: Vec<f64>,
    period_s: Option<f64>,
    arrival0: Option<Instant>,
    /// After a reconnection: the next sample starts here.
    rebase_to: Option<f64>,
}

/// What the clock made of a reading's time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Timed {
    /// On time: `t_s`.
    At(f64),
    /// After a gap of `missing` samples.
    AfterGap {
        /// Its `t_s`.
        t_s: f64,
        /// How many samples the gap left out.
        missing: u64,
    },
    /// Not after the sample before: dropped.
    OutOfOrder,
    /// The device's clock went back (it restarted): placed after the last sample.
    Restarted(f64),
    /// Without a usable device time: placed one period after the last, or by arrival.
    Untimed(f64),
}

impl Clock {
    /// The period found from the first intervals (their median), once there are enough.
    pub fn period_s(&self) -> Option<f64> {
        self.period_s
    }

    /// The next sample is the first after an outage of `outage`: its device time may have
    /// restarted, so it is placed `outage` after the last one.
    pub fn rebase(&mut self, outage: Duration) {
        if let Some(last) = self.last_t {
            self.rebase_to = Some(last + outage.as_secs_f64().max(self.period_s.unwrap_or(0.0)));
            self.origin = None;
        }
        // the device may come back at another rate
        self.period_s = None;
        self.intervals.clear();
    }

    fn since(origin: DeviceTime, time: DeviceTime) -> Option<f64> {
        match (origin, time) {
            (
                DeviceTime::Ticks { count: c0, per_s },
                DeviceTime::Ticks {
                    count,
                    per_s: per_s1,
                },
            ) if per_s == per_s1 => Some(if count >= c0 {
                (count - c0) as f64 / per_s
            } else {
                -((c0 - count) as f64 / per_s)
            }),
            (DeviceTime::Seconds(s0), DeviceTime::Seconds(s)) => Some(s - s0),
            _ => None,
        }
    }

    /// Times a reading: by its device time; without one (or with a time of another kind
    /// than the stream's), one period after the last sample in a timed stream, by its
    /// arrival in an untimed one. Untimed samples neither find the period nor make gaps.
    pub fn time(&mut self, time: Option<DeviceTime>) -> Timed {
        let timed = time.filter(|t| {
            let finite = match t {
                DeviceTime::Ticks { per_s, .. } => per_s.is_finite() && *per_s > 0.0,
                DeviceTime::Seconds(s) => s.is_finite(),
            };
            finite
                && self
                    .origin
                    .is_none_or(|(o, _)| Self::since(o, *t).is_some())
        });
        let Some(time) = timed else {
            return self.untimed();
        };
        let (origin, base) = *self
            .origin
            .get_or_insert((time, self.rebase_to.take().unwrap_or(0.0)));
        let Some(dt) = Self::since(origin, time) else {
            return self.untimed();
        };
        let t = base + dt;
        let Some(last) = self.last_t else {
            self.last_t = Some(t);
            return Timed::At(t);
        };
        if t <= last {
            if last - t > RESTART_S {
                // the device's clock went back by more than a second, still connected
                // (a sensor reset behind an adapter that stayed plugged in): go on from here
                self.origin = None;
                self.rebase_to = Some(last + self.period_s.unwrap_or(0.0).max(1e-6));
                return match self.time(Some(time)) {
                    Timed::At(t) | Timed::AfterGap { t_s: t, .. } => Timed::Restarted(t),
                    other => other,
                };
            }
            return Timed::OutOfOrder;
        }
        self.last_t = Some(t);
        let dt = t - last;
        match self.period_s {
            None => {
                self.intervals.push(dt);
                if self.intervals.len() >= PERIOD_SAMPLES {
                    let mut v = std::mem::take(&mut self.intervals);
                    v.sort_by(f64::total_cmp);
                    let period = v[v.len() / 2];
                    self.period_s = Some(period);
                    tracing::info!(
                        rate_hz = format!("{:.2}", 1.0 / period),
                        "the device's rate, from its own clock"
                    );
                }
                Timed::At(t)
            }
            Some(period) if dt > 1.5 * period => Timed::AfterGap {
                t_s: t,
                missing: ((dt / period).round() as u64).saturating_sub(1).max(1),
            },
            Some(_) => Timed::At(t),
        }
    }

    /// A sample without a usable device time.
    fn untimed(&mut self) -> Timed {
        let t = if self.origin.is_some() {
            self.last_t.unwrap_or(0.0) + self.period_s.unwrap_or(1e-3)
        } else {
            let now = Instant::now();
            let t0 = *self.arrival0.get_or_insert(now);
            let t = (now - t0).as_secs_f64();
            // readings that arrive together are spread by a microsecond, in order
            match self.last_t {
                Some(last) if t <= last => last + 1e-6,
                _ => t,
            }
        };
        self.last_t = Some(t);
        Timed::Untimed(t)
    }
}

/// A device clock that goes back by more than this (s) has restarted.
const RESTART_S: f64 = 1.0;

/// The bytes of a link, open.
enum Port {
    Serial(Box<dyn serialport::SerialPort>),
    Udp(UdpSocket),
}

/// The protocol's decoder state.
enum Decoder {
    Mip {
        framer: mip::Framer,
        /// The last internal timestamp and the wraps of its 32-bit counter.
        internal: Option<(u32, u64)>,
        seen: mip::FrameStats,
    },
    Osc {
        slip: osc::Slip,
        stats: osc::OscStats,
        frames: Vec<osc::Sensors>,
    },
}

/// Why a device cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// The serial device cannot be opened.
    #[error("cannot open serial device {device} at {baud} baud: {message}")]
    Serial {
        /// The device.
        device: String,
        /// The baud rate.
        baud: u32,
        /// What the driver said.
        message: String,
    },
    /// The UDP socket cannot be bound.
    #[error("cannot listen on UDP {addr}: {source}")]
    Udp {
        /// The address.
        addr: SocketAddr,
        /// The cause.
        source: std::io::Error,
    },
    /// Reading or writing failed in a way that is not a device going away.
    #[error("{link}: {source}")]
    Io {
        /// The link.
        link: String,
        /// The cause.
        source: std::io::Error,
    },
}

/// Opens a serial device as every serial source reads it (sensors and CSV rows): with a
/// read timeout short enough that a stop is noticed.
pub(crate) fn open_serial(
    device: &str,
    baud: u32,
) -> serialport::Result<Box<dyn serialport::SerialPort>> {
    serialport::new(device, baud)
        .timeout(Duration::from_millis(200))
        .open()
}

/// Waits for a serial device that went away to be back (tried every 250 ms, said every
/// 30 s); `None` once `stopping`.
pub(crate) fn wait_for_serial(
    device: &str,
    baud: u32,
    stopping: &dyn Fn() -> bool,
) -> Option<Box<dyn serialport::SerialPort>> {
    let mut said = Instant::now();
    loop {
        if stopping() {
            return None;
        }
        std::thread::sleep(Duration::from_millis(250));
        match open_serial(device, baud) {
            Ok(port) => return Some(port),
            Err(e) if said.elapsed() >= Duration::from_secs(30) => {
                tracing::warn!(device, "still waiting for the serial device: {e}");
                said = Instant::now();
            }
            Err(_) => {}
        }
    }
}

fn open_port(link: &Link) -> Result<Port, DeviceError> {
    match link {
        Link::Serial { device, baud } => {
            open_serial(device, *baud)
                .map(Port::Serial)
                .map_err(|e| DeviceError::Serial {
                    device: device.clone(),
                    baud: *baud,
                    message: e.to_string(),
                })
        }
        Link::Udp(addr) => {
            let socket = UdpSocket::bind(addr).map_err(|source| DeviceError::Udp {
                addr: *addr,
                source,
            })?;
            socket
                .set_read_timeout(Some(Duration::from_millis(200)))
                .map_err(|source| DeviceError::Udp {
                    addr: *addr,
                    source,
                })?;
            Ok(Port::Udp(socket))
        }
    }
}

/// A protocol's bytes made into samples: framing, decoding, units, the device clock,
/// the counts. No I/O: [`DeviceSamples`] feeds it from the link (and benchmarks from
/// memory).
pub struct Decoding {
    decoder: Decoder,
    datagrams: bool,
    clock: Clock,
    readings: Vec<Reading>,
    stats: DeviceStats,
}

impl Decoding {
    /// A decoder for `protocol`; `datagrams`: each [`Decoding::feed`] is one whole packet
    /// (OSC over UDP), else a piece of a byte stream.
    pub fn new(protocol: Protocol, datagrams: bool) -> Self {
        let decoder = match protocol {
            Protocol::Mip => Decoder::Mip {
                framer: mip::Framer::new(),
                internal: None,
                seen: mip::FrameStats::default(),
            },
            Protocol::Osc => Decoder::Osc {
                slip: osc::Slip::default(),
                stats: osc::OscStats::default(),
                frames: Vec::new(),
            },
        };
        Self {
            decoder,
            datagrams,
            clock: Clock::default(),
            readings: Vec::new(),
            stats: DeviceStats::default(),
        }
    }

    /// What was counted so far.
    pub fn stats(&self) -> DeviceStats {
        self.stats
    }

    /// The device's period, once found.
    pub fn period_s(&self) -> Option<f64> {
        self.clock.period_s()
    }

    /// The stream ended and a new one starts (the device came back after `outage`): what
    /// was half-read is dropped, the next sample is placed `outage` after the last.
    pub fn restart(&mut self, outage: Duration) {
        self.clock.rebase(outage);
        match &mut self.decoder {
            Decoder::Mip {
                framer,
                internal,
                seen,
            } => {
                *framer = mip::Framer::new();
                *seen = mip::FrameStats::default();
                *internal = None;
            }
            Decoder::Osc { slip, .. } => *slip = osc::Slip::default(),
        }
    }

    /// Decodes `bytes`, appending the samples to `out`.
    pub fn feed(&mut self, bytes: &[u8], out: &mut VecDeque<Sample>) {
        self.readings.clear();
        match &mut self.decoder {
            Decoder::Mip {
                framer,
                internal,
                seen,
            } => {
                framer.push(bytes);
                while let Some(packet) = framer.next_packet() {
                    if packet.set != mip::SENSOR_DATA {
                        self.stats.other += 1;
                        continue;
                    }
                    match mip::decode_imu(&packet) {
                        Ok(mip::ImuData {
                            accel: Some(a),
                            gyro: Some(g),
                            mag,
                            time,
                        }) => self.readings.push(Reading {
                            time: time.map(|t| mip_time(t, internal)),
                            accel: a.map(|x| f64::from(x) * G),
                            gyro: g.map(f64::from),
                            mag: mag.map(|m| m.map(f64::from)),
                        }),
                        Ok(_) | Err(_) => self.stats.malformed += 1,
                    }
                }
                let now = framer.stats();
                self.stats.garbage_bytes += now.skipped_bytes - seen.skipped_bytes;
                self.stats.bad_checksums += now.bad_checksums - seen.bad_checksums;
                *seen = now;
            }
            Decoder::Osc {
                slip,
                stats,
                frames,
            } => {
                frames.clear();
                let before = *stats;
                if self.datagrams {
                    osc::decode(bytes, frames, stats);
                } else {
                    let bad = slip.bad_frames;
                    slip.push(bytes, |f| osc::decode(f, frames, stats));
                    self.stats.malformed += slip.bad_frames - bad;
                }
                self.stats.malformed += stats.malformed - before.malformed;
                self.stats.other += stats.other - before.other;
                for s in frames.iter() {
                    self.readings.push(Reading {
                        time: s.time.map(|count| DeviceTime::Ticks {
                            count,
                            per_s: 4_294_967_296.0,
                        }),
                        accel: s.accel_g.map(|x| f64::from(x) * G),
                        gyro: s.gyro_dps.map(|x| f64::from(x).to_radians()),
                        mag: Some(s.mag_ut.map(|x| f64::from(x) * 0.01)),
                    });
                }
            }
        }
        for k in 0..self.readings.len() {
            let r = self.readings[k];
            self.push(r, out);
        }
    }

    fn push(&mut self, r: Reading, out: &mut VecDeque<Sample>) {
        let finite = |a: &[f64; 3]| a.iter().all(|x| x.is_finite());
        if !(finite(&r.accel) && finite(&r.gyro) && r.mag.as_ref().is_none_or(finite)) {
            self.stats.malformed += 1;
            return;
        }
        let t_s = match self.clock.time(r.time) {
            Timed::At(t) => t,
            Timed::AfterGap { t_s, missing } => {
                self.stats.gaps += 1;
                self.stats.missing += missing;
                t_s
            }
            Timed::OutOfOrder => {
                self.stats.out_of_order += 1;
                return;
            }
            Timed::Restarted(t) => {
                self.stats.clock_restarts += 1;
                t
            }
            Timed::Untimed(t) => {
                self.stats.untimed += 1;
                t
            }
        };
        let v = |a: [f64; 3]| nalgebra::Vector3::new(a[0], a[1], a[2]);
        match Sample::new(t_s, v(r.accel), v(r.gyro), r.mag.map(v)) {
            Ok(s) => {
                self.stats.samples += 1;
                out.push_back(s);
            }
            Err(_) => self.stats.malformed += 1,
        }
    }
}

/// Samples read from a device, live.
pub struct DeviceSamples<'a> {
    link: Link,
    port: Option<Port>,
    decoding: Decoding,
    queue: VecDeque<Sample>,
    buf: Vec<u8>,
    reported: DeviceStats,
    reported_at: Option<Instant>,
    stopping: Box<dyn Fn() -> bool + 'a>,
    /// Sent again when a serial device comes back (it may have restarted).
    init: Vec<Vec<u8>>,
    replies: Vec<mip::Reply>,
}

impl<'a> DeviceSamples<'a> {
    /// Opens `link` for `protocol`; `init` is written to a serial device first (MIP's
    /// configuration commands). `stopping` is asked while waiting, so that a stop is not
    /// held up by a silent device.
    pub fn open(
        protocol: Protocol,
        link: Link,
        init: &[Vec<u8>],
        stopping: Box<dyn Fn() -> bool + 'a>,
    ) -> Result<Self, DeviceError> {
        let mut port = open_port(&link)?;
        let (mut replies, mut rest) = (Vec::new(), Vec::new());
        if let Port::Serial(serial) = &mut port {
            (replies, rest) =
                send_commands(serial.as_mut(), init).map_err(|source| DeviceError::Io {
                    link: link.to_string(),
                    source,
                })?;
        }
        let datagrams = matches!(link, Link::Udp(_));
        let mut decoding = Decoding::new(protocol, datagrams);
        let mut queue = VecDeque::new();
        if !rest.is_empty() {
            decoding.feed(&rest, &mut queue);
        }
        Ok(Self {
            link,
            port: Some(port),
            decoding,
            queue,
            buf: vec![0; 65_536],
            reported: DeviceStats::default(),
            reported_at: None,
            stopping,
            init: init.to_vec(),
            replies,
        })
    }

    /// What the sensor answered to each configuration command, in order.
    pub fn replies(&self) -> &[mip::Reply] {
        &self.replies
    }

    /// What was counted so far.
    pub fn stats(&self) -> DeviceStats {
        self.decoding.stats
    }

    /// The address a UDP link listens on (port 0 picks one).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match &self.port {
            Some(Port::Udp(u)) => u.local_addr().ok(),
            _ => None,
        }
    }

    /// The device's period, once found.
    pub fn period_s(&self) -> Option<f64> {
        self.decoding.period_s()
    }

    /// Whether the device sends a magnetometer: reads until the first sample to know.
    /// `Ok(None)` when stopped before one came.
    pub fn has_magnetometer(&mut self) -> Result<Option<bool>, DeviceError> {
        while self.queue.is_empty() {
            if !self.fill()? {
                return Ok(None);
            }
        }
        Ok(self.queue.front().map(|s| s.mag().is_some()))
    }

    /// The next sample; `None` once stopping.
    pub fn next_sample(&mut self) -> Result<Option<Sample>, DeviceError> {
        loop {
            if let Some(s) = self.queue.pop_front() {
                return Ok(Some(s));
            }
            if !self.fill()? {
                return Ok(None);
            }
        }
    }

    /// Reads one chunk (waiting out silences and outages) and decodes it. `false` when
    /// stopping.
    fn fill(&mut self) -> Result<bool, DeviceError> {
        loop {
            if (self.stopping)() {
                return Ok(false);
            }
            let Some(port) = self.port.as_mut() else {
                self.reconnect()?;
                continue;
            };
            let read = match port {
                Port::Serial(s) => s.read(&mut self.buf),
                Port::Udp(u) => u.recv(&mut self.buf),
            };
            match read {
                Ok(0) if matches!(port, Port::Serial(_)) => {
                    self.went_away("the device ended its stream");
                }
                Ok(n) => {
                    self.decoding.feed(&self.buf[..n], &mut self.queue);
                    self.report();
                    if !self.queue.is_empty() {
                        return Ok(true);
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::Interrupted
                    ) => {}
                Err(e) if matches!(port, Port::Serial(_)) => {
                    self.went_away(&e.to_string());
                }
                Err(source) => {
                    return Err(DeviceError::Io {
                        link: self.link.to_string(),
                        source,
                    });
                }
            }
        }
    }

    fn went_away(&mut self, why: &str) {
        self.decoding.stats.disconnects += 1;
        tracing::warn!(
            link = %self.link,
            "the sensor went away ({why}): the session goes on, and reading resumes when it comes back"
        );
        self.port = None;
    }

    /// Waits for the serial device to come back, then reads on in the same session.
    fn reconnect(&mut self) -> Result<(), DeviceError> {
        // only a serial link goes away: a UDP socket stays bound
        let Link::Serial { device, baud } = self.link.clone() else {
            return Ok(());
        };
        let gone = Instant::now();
        let Some(mut serial) = wait_for_serial(&device, baud, &*self.stopping) else {
            return Ok(());
        };
        let rest = match send_commands(serial.as_mut(), &self.init) {
            Ok((_, rest)) => rest,
            Err(e) => {
                tracing::warn!(link = %self.link, "the sensor's configuration was not sent again: {e}");
                Vec::new()
            }
        };
        tracing::warn!(
            link = %self.link,
            away_s = format!("{:.1}", gone.elapsed().as_secs_f64()),
            "the sensor is back: reading resumes"
        );
        self.port = Some(Port::Serial(serial));
        self.decoding.restart(gone.elapsed());
        if !rest.is_empty() {
            self.decoding.feed(&rest, &mut self.queue);
        }
        Ok(())
    }

    /// Logs the faults counted since the last report, at most once a second.
    fn report(&mut self) {
        if self.decoding.stats.faults() == self.reported.faults()
            || self
                .reported_at
                .is_some_and(|t| t.elapsed() < Duration::from_secs(1))
        {
            return;
        }
        let (now, was) = (self.decoding.stats, self.reported);
        tracing::warn!(
            link = %self.link,
            garbage_bytes = now.garbage_bytes - was.garbage_bytes,
            bad_checksums = now.bad_checksums - was.bad_checksums,
            malformed = now.malformed - was.malformed,
            out_of_order = now.out_of_order - was.out_of_order,
            gaps = now.gaps - was.gaps,
            missing = now.missing - was.missing,
            disconnects = now.disconnects - was.disconnects,
            clock_restarts = now.clock_restarts - was.clock_restarts,
            untimed = now.untimed - was.untimed,
            "the sensor's stream had faults (passed over)"
        );
        self.reported = now;
        self.reported_at = Some(Instant::now());
    }

    /// Logs the totals (at the end of a run).
    pub fn summary(&mut self) {
        self.reported_at = None;
        self.report();
        tracing::info!(link = %self.link, "sensor totals: {}", self.decoding.stats);
    }
}

/// How long a MIP sensor has to answer a command.
const REPLY_WAIT: Duration = Duration::from_secs(1);

/// Writes each MIP command and waits for its ACK/NACK (the sensor streams meanwhile: the
/// packets before the last answer are passed over), logging a refusal or a silence. Returns
/// the answers, and the bytes read after the last one (the stream has begun: they are
/// samples).
fn send_commands(
    serial: &mut dyn serialport::SerialPort,
    commands: &[Vec<u8>],
) -> std::io::Result<(Vec<mip::Reply>, Vec<u8>)> {
    let mut replies = Vec::with_capacity(commands.len());
    let mut buf = [0u8; 1024];
    let mut framer = mip::Framer::new();
    for command in commands {
        serial.write_all(command)?;
        let (set, descriptor) = (command[2], command[5]);
        let until = Instant::now() + REPLY_WAIT;
        let mut reply = mip::Reply::Silent;
        'wait: while Instant::now() < until {
            while let Some(packet) = framer.next_packet() {
                if let Some(r) = mip::reply_to(&packet, set, descriptor) {
                    reply = r;
                    break 'wait;
                }
            }
            match serial.read(&mut buf) {
                Ok(n) => framer.push(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        match reply {
            mip::Reply::Ack => tracing::debug!(set, descriptor, "the sensor accepted a command"),
            mip::Reply::Nack(code) => tracing::warn!(
                set = format!("0x{set:02X}"),
                command = format!("0x{descriptor:02X}"),
                "the sensor refused a configuration command ({}): it streams as it was configured",
                mip::nack_reason(code)
            ),
            mip::Reply::Silent => tracing::warn!(
                set = format!("0x{set:02X}"),
                command = format!("0x{descriptor:02X}"),
                "the sensor did not answer a configuration command within {REPLY_WAIT:?}"
            ),
        }
        replies.push(reply);
    }
    Ok((replies, framer.take_rest()))
}

/// A MIP time as a [`DeviceTime`], unwrapping the internal timestamp's 32-bit counter.
fn mip_time(t: mip::DeviceTime, internal: &mut Option<(u32, u64)>) -> DeviceTime {
    match t {
        mip::DeviceTime::Reference(ns) => DeviceTime::Ticks {
            count: ns,
            per_s: 1e9,
        },
        mip::DeviceTime::Gps { week, tow_s } => {
            DeviceTime::Seconds(f64::from(week) * mip::WEEK_S + tow_s)
        }
        mip::DeviceTime::Internal(c) => {
            let wraps = match *internal {
                Some((last, wraps)) if c < last && last - c > u32::MAX / 2 => wraps + 1,
                Some((_, wraps)) => wraps,
                None => 0,
            };
            *internal = Some((c, wraps));
            DeviceTime::Ticks {
                count: (wraps << 32) | u64::from(c),
                per_s: 1.0 / mip::INTERNAL_TICK_S,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ticks(count: u64) -> Option<DeviceTime> {
        Some(DeviceTime::Ticks { count, per_s: 1e9 })
    }

    #[test]
    fn the_clock_finds_the_rate_and_counts_gaps_and_disorder() {
        let mut c = Clock::default();
        let mut t = 1_000_000_000u64;
        for _ in 0..=PERIOD_SAMPLES {
            assert!(matches!(c.time(ticks(t)), Timed::At(_)));
            t += 5_000_000;
        }
        assert!((c.period_s().expect("a period") - 0.005).abs() < 1e-12);
        // three samples lost
        t += 3 * 5_000_000;
        assert!(matches!(
            c.time(ticks(t)),
            Timed::AfterGap { missing: 3, .. }
        ));
        assert_eq!(c.time(ticks(t)), Timed::OutOfOrder);
        assert_eq!(c.time(ticks(t - 5_000_000)), Timed::OutOfOrder);
        let Timed::At(next) = c.time(ticks(t + 5_000_000)) else {
            panic!("on time");
        };
        assert!((next - (PERIOD_SAMPLES as f64 + 5.0) * 0.005).abs() < 1e-12);
    }

    #[test]
    fn after_an_outage_the_clock_goes_on_from_where_it_was() {
        let mut c = Clock::default();
        assert_eq!(c.time(ticks(50)), Timed::At(0.0));
        assert!(matches!(c.time(ticks(5_000_050)), Timed::At(_)));
        c.rebase(Duration::from_secs(2));
        // the device restarted its clock
        let Timed::At(t) = c.time(ticks(10)) else {
            panic!("on time");
        };
        assert!((t - 2.005).abs() < 1e-9, "{t}");
    }

    #[test]
    fn a_clock_that_restarts_or_changes_kind_does_not_lose_the_stream() {
        let mut c = Clock::default();
        let mut t = 10_000_000_000u64;
        for _ in 0..=PERIOD_SAMPLES {
            c.time(ticks(t));
            t += 5_000_000;
        }
        let last = (PERIOD_SAMPLES as f64) * 0.005;
        // reset to zero while connected: placed one period on, and read on from there
        let Timed::Restarted(r) = c.time(ticks(0)) else {
            panic!("a restart");
        };
        assert!((r - (last + 0.005)).abs() < 1e-9, "{r}");
        assert!(matches!(c.time(ticks(5_000_000)), Timed::At(x) if (x - (r + 0.005)).abs() < 1e-9));
        // a time of another kind, and none at all: one period on, no gap
        assert!(matches!(
            c.time(Some(DeviceTime::Seconds(3.0))),
            Timed::Untimed(_)
        ));
        assert!(matches!(
            c.time(Some(DeviceTime::Ticks {
                count: 1,
                per_s: 62_500.0
            })),
            Timed::Untimed(_)
        ));
        assert!(matches!(c.time(None), Timed::Untimed(_)));
        assert!(matches!(
            c.time(Some(DeviceTime::Seconds(f64::NAN))),
            Timed::Untimed(_)
        ));
        let Timed::At(back) = c.time(ticks(30_000_000)) else {
            panic!("on time");
        };
        assert!((back - (r + 0.030)).abs() < 1e-9, "{back}");
    }

    #[test]
    fn the_internal_counter_wraps_forward() {
        let mut state = None;
        let a = mip_time(mip::DeviceTime::Internal(u32::MAX - 1), &mut state);
        let b = mip_time(mip::DeviceTime::Internal(3), &mut state);
        let (DeviceTime::Ticks { count: a, .. }, DeviceTime::Ticks { count: b, .. }) = (a, b)
        else {
            panic!("ticks");
        };
        assert_eq!(b - a, 5);
    }
}
