//! Where samples come from when the agent runs live: a CSV file replayed at its own pace, a
//! line stream on standard input, a serial device sending CSV, or a walk from the
//! simulator, all CSV with the header `t_s,ax,ay,az,gx,gy,gz[,mx,my,mz]` read by
//! [`SampleReader`](crate::input::SampleReader); or a sensor in its own protocol (MIP over
//! serial, OSC over UDP or serial), read by [`DeviceSamples`](crate::device::DeviceSamples).

use std::io::Read;
use std::path::PathBuf;
use std::str::FromStr;
use std::time::{Duration, Instant};

/// A source of samples, as named on the command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    /// A CSV recording, replayed by its timestamps.
    File(PathBuf),
    /// Standard input, one CSV row per line, header first.
    Stdin,
    /// A serial device sending CSV rows (`serial:/dev/ttyUSB0`).
    Serial(String),
    /// A simulated walk along a built-in path or path file (`sim:square`), gait walk,
    /// errors mems, seed 1, 200 Hz: the same bytes as `strider-agent simulate --path NAME`.
    Sim(String),
    /// A MicroStrain sensor speaking MIP on a serial or USB device (`mip:/dev/ttyACM0`).
    Mip(String),
    /// An NGIMU sending OSC datagrams to this address (`osc-udp:0.0.0.0:8001`).
    OscUdp(std::net::SocketAddr),
    /// An NGIMU sending SLIP-framed OSC on a serial device (`osc-serial:/dev/ttyUSB0`).
    OscSerial(String),
}

/// Why a source cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// An empty name.
    #[error(
        "the source is empty: expected a file, `-`, `serial:DEVICE`, `sim:PATH`, `mip:DEVICE`, `osc-udp:ADDR:PORT` or `osc-serial:DEVICE`"
    )]
    Empty,
    /// An `osc-udp:` source whose address is not an address.
    #[error(
        "`osc-udp:{0}`: expected an address and port to listen on, such as osc-udp:0.0.0.0:8001"
    )]
    UdpAddress(String),
    /// A file that cannot be opened.
    #[error("cannot open {path}: {source}")]
    Open {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A serial device that cannot be opened.
    #[error("cannot open serial device {device} at {baud} baud: {message}")]
    Serial {
        /// The device.
        device: String,
        /// The baud rate.
        baud: u32,
        /// What the driver said.
        message: String,
    },
    /// A sensor protocol asked for as CSV (a bug of the caller).
    #[error("{0} is a sensor protocol, not CSV")]
    NotCsv(String),
    /// A walk that cannot be simulated.
    #[error("cannot simulate `{path}`: {source}")]
    Sim {
        /// The path's name.
        path: String,
        /// The cause.
        source: strider_sim::SimError,
    },
}

impl FromStr for Source {
    type Err = SourceError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.is_empty() {
            return Err(SourceError::Empty);
        }
        Ok(if s == "-" {
            Source::Stdin
        } else if let Some(device) = s.strip_prefix("serial:").filter(|d| !d.is_empty()) {
            Source::Serial(device.to_owned())
        } else if let Some(path) = s.strip_prefix("sim:").filter(|p| !p.is_empty()) {
            Source::Sim(path.to_owned())
        } else if let Some(device) = s.strip_prefix("mip:").filter(|d| !d.is_empty()) {
            Source::Mip(device.to_owned())
        } else if let Some(addr) = s.strip_prefix("osc-udp:") {
            Source::OscUdp(
                addr.parse()
                    .map_err(|_| SourceError::UdpAddress(addr.to_owned()))?,
            )
        } else if let Some(device) = s.strip_prefix("osc-serial:").filter(|d| !d.is_empty()) {
            Source::OscSerial(device.to_owned())
        } else {
            Source::File(PathBuf::from(s))
        })
    }
}

impl std::fmt::Display for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Source::File(p) => write!(f, "{}", p.display()),
            Source::Stdin => f.write_str("-"),
            Source::Serial(d) => write!(f, "serial:{d}"),
            Source::Sim(p) => write!(f, "sim:{p}"),
            Source::Mip(d) => write!(f, "mip:{d}"),
            Source::OscUdp(a) => write!(f, "osc-udp:{a}"),
            Source::OscSerial(d) => write!(f, "osc-serial:{d}"),
        }
    }
}

/// An opened source: the bytes and what is known about them.
pub struct Opened<'a> {
    /// CSV bytes.
    pub reader: Box<dyn Read + 'a>,
    /// Identity of the input for resuming (see [`outbox`](super::outbox)): equal
    /// identities mean equal bytes.
    pub identity: String,
    /// Whether the same input can be read again from the start (files and simulations).
    pub replayable: bool,
    /// Whether samples are paced by their timestamps (recordings); live streams arrive at
    /// their own pace.
    pub paced: bool,
}

impl Source {
    /// A sensor in its own protocol: the protocol and the link; `None` for CSV sources.
    pub fn device(&self, baud: u32) -> Option<(crate::device::Protocol, crate::device::Link)> {
        use crate::device::{Link, Protocol};
        let serial = |device: &String| Link::Serial {
            device: device.clone(),
            baud,
        };
        match self {
            Source::Mip(d) => Some((Protocol::Mip, serial(d))),
            Source::OscSerial(d) => Some((Protocol::Osc, serial(d))),
            Source::OscUdp(a) => Some((Protocol::Osc, Link::Udp(*a))),
            _ => None,
        }
    }

    /// Opens a CSV source. `baud` is used by serial devices only; `stopping` is asked
    /// while a serial device that went away is waited for. A sensor in its own protocol
    /// (see [`Source::device`]) is opened as a
    /// [`DeviceSamples`](crate::device::DeviceSamples) instead.
    pub fn open<'a>(
        &self,
        baud: u32,
        stopping: Box<dyn Fn() -> bool + 'a>,
    ) -> Result<Opened<'a>, SourceError> {
        match self {
            Source::File(path) => {
                let file = std::fs::File::open(path).map_err(|source| SourceError::Open {
                    path: path.clone(),
                    source,
                })?;
                let identity = file_identity(path, &file);
                Ok(Opened {
                    reader: Box::new(std::io::BufReader::with_capacity(1 << 16, file)),
                    identity,
                    replayable: true,
                    paced: true,
                })
            }
            Source::Stdin => Ok(Opened {
                reader: Box::new(std::io::stdin().lock()),
                identity: format!("stdin@{}", super::now_ms()),
                replayable: false,
                paced: false,
            }),
            Source::Serial(device) => {
                let port = open_serial(device, baud)?;
                Ok(Opened {
                    reader: Box::new(PatientReader {
                        device: device.clone(),
                        baud,
                        port: Some(port),
                        stopping,
                        header: (Vec::new(), false),
                        resync: Resync::None,
                        pending: std::collections::VecDeque::new(),
                        line: Vec::new(),
                    }),
                    identity: format!("serial:{device}@{}", super::now_ms()),
                    replayable: false,
                    paced: false,
                })
            }
            Source::Sim(name) => {
                let bytes = simulate(name)?;
                Ok(Opened {
                    identity: format!(
                        "sim:{name}:walk:mems:seed1:200Hz:{}:{}",
                        strider_sim::SIM_VERSION,
                        bytes.len()
                    ),
                    reader: Box::new(std::io::Cursor::new(bytes)),
                    replayable: true,
                    paced: true,
                })
            }
            Source::Mip(_) | Source::OscUdp(_) | Source::OscSerial(_) => {
                Err(SourceError::NotCsv(self.to_string()))
            }
        }
    }
}

fn file_identity(path: &std::path::Path, file: &std::fs::File) -> String {
    let canonical = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_owned());
    let (len, modified) = file.metadata().map_or((0, 0), |m| {
        let modified = m
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos());
        (m.len(), modified)
    });
    format!("file:{}:{len}:{modified}", canonical.display())
}

/// The IMU CSV of a simulated walk, exactly as `strider-agent simulate` writes it.
fn simulate(name: &str) -> Result<Vec<u8>, SourceError> {
    use strider_sim::{ErrorPreset, Gait, SimConfig, WalkPath};
    let err = |source| SourceError::Sim {
        path: name.to_owned(),
        source,
    };
    let path = WalkPath::resolve(name).map_err(err)?;
    let config = SimConfig::new(Gait::Walk.params(), ErrorPreset::Mems);
    let sim = strider_sim::simulate(&path, &config).map_err(err)?;
    let mut bytes = Vec::with_capacity(sim.samples.len() * 100);
    sim.write_imu_csv(&mut bytes).map_err(|source| {
        err(strider_sim::SimError::Io {
            file: "memory".into(),
            source,
        })
    })?;
    Ok(bytes)
}

fn open_serial(device: &str, baud: u32) -> Result<Box<dyn serialport::SerialPort>, SourceError> {
    crate::device::open_serial(device, baud).map_err(|e| SourceError::Serial {
        device: device.to_owned(),
        baud,
        message: e.to_string(),
    })
}

/// Where a reader that came back stands in the stream.
#[derive(Debug, PartialEq)]
enum Resync {
    /// Reading on.
    None,
    /// The first bytes after a reconnection: up to the first line end, the rest of a line
    /// that began before, dropped.
    SkipPartial,
    /// The first whole line after a reconnection: dropped if it is the header again.
    CheckHeader(Vec<u8>),
}

/// A serial port sending CSV rows: read timeouts are waited out (a device that pauses has
/// not ended); a device that goes away (a pulled cable) is waited for, and read again when
/// it comes back: the rest of a line cut there and a repeated header are dropped, so the
/// reader sees one stream. The rows' own times must go on increasing (a device that
/// restarted its clock is refused by the reader, with the line).
struct PatientReader<'a> {
    device: String,
    baud: u32,
    port: Option<Box<dyn serialport::SerialPort>>,
    stopping: Box<dyn Fn() -> bool + 'a>,
    /// The first line as it came, and whether its line end has.
    header: (Vec<u8>, bool),
    resync: Resync,
    /// Whole lines kept and not yet returned.
    pending: std::collections::VecDeque<u8>,
    /// The line being received, until its line end.
    line: Vec<u8>,
}

impl PatientReader<'_> {
    /// Waits for the device to come back; `false` when stopping.
    fn reconnect(&mut self, why: &str) -> bool {
        tracing::warn!(
            device = %self.device,
            "the serial device went away ({why}): the session goes on, and reading resumes when it comes back"
        );
        let gone = Instant::now();
        let Some(port) = crate::device::wait_for_serial(&self.device, self.baud, &*self.stopping)
        else {
            return false;
        };
        tracing::warn!(
            device = %self.device,
            away_s = format!("{:.1}", gone.elapsed().as_secs_f64()),
            "the serial device is back: reading resumes"
        );
        self.port = Some(port);
        // the line the cable cut: its start is dropped here, its rest by SkipPartial
        self.line.clear();
        self.resync = Resync::SkipPartial;
        true
    }

    /// Keeps what a reconnection has not made stale.
    fn filter(&mut self, bytes: &[u8]) {
        for &b in bytes {
            if !self.header.1 {
                self.header.0.push(b);
                self.header.1 = b == b'\n';
            }
            match &mut self.resync {
                // whole lines only: a line the cable cuts is never half delivered
                Resync::None => {
                    self.line.push(b);
                    if b == b'\n' {
                        self.pending.extend(self.line.drain(..));
                    }
                }
                Resync::SkipPartial => {
                    if b == b'\n' {
                        self.resync = Resync::CheckHeader(Vec::new());
                    }
                }
                Resync::CheckHeader(line) => {
                    line.push(b);
                    if b == b'\n' {
                        let line = std::mem::take(line);
                        self.resync = Resync::None;
                        if line != self.header.0 {
                            self.pending.extend(line);
                        }
                    }
                }
            }
        }
    }
}

impl Read for PatientReader<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        loop {
            if !self.pending.is_empty() {
                let n = buf.len().min(self.pending.len());
                for (slot, b) in buf.iter_mut().zip(self.pending.drain(..n)) {
                    *slot = b;
                }
                return Ok(n);
            }
            let Some(port) = self.port.as_mut() else {
                return Ok(0);
            };
            let why = match port.read(buf) {
                Ok(0) => "the device ended its stream".to_owned(),
                Ok(n) => {
                    self.filter(&buf[..n]);
                    continue;
                }
                // a device that pauses has not ended; a stop is not held up by it
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                    if (self.stopping)() {
                        return Ok(0);
                    }
                    continue;
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => e.to_string(),
            };
            self.port = None;
            if !self.reconnect(&why) {
                return Ok(0);
            }
        }
    }
}

/// Replay speed: a factor on the recording's own clock, or as fast as possible.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// Samples are released at `t_s / factor` after the first.
    Factor(f64),
    /// No waiting.
    Max,
}

impl FromStr for Speed {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.eq_ignore_ascii_case("max") {
            return Ok(Speed::Max);
        }
        match s.parse::<f64>() {
            Ok(f) if f.is_finite() && f > 0.0 => Ok(Speed::Factor(f)),
            _ => Err(format!(
                "`{s}` is not a speed: expected a positive factor (1 = real time) or `max`"
            )),
        }
    }
}

/// Releases samples at their recorded times, scaled by a [`Speed`]. It sleeps only when a
/// sample is due at least `quantum` ahead, and then until `quantum` past it, so that a
/// 200 Hz stream wakes the thread about 1/quantum times a second rather than 200.
#[derive(Debug)]
pub struct Pacer {
    speed: Speed,
    quantum: Duration,
    anchor: Option<(Instant, f64)>,
}

impl Pacer {
    /// A pacer; `quantum` is the longest a sample is held back beyond its time.
    pub fn new(speed: Speed, quantum: Duration) -> Self {
        Self {
            speed,
            quantum,
            anchor: None,
        }
    }

    /// Forgets the anchor: the next sample is released at once and the ones after it
    /// are timed from it (after fast-forwarding over strides already sent).
    pub fn reanchor(&mut self) {
        self.anchor = None;
    }

    /// When the sample at `t_s` (s, the recording's clock) is due, or `None` if now.
    pub fn due(&mut self, t_s: f64, now: Instant) -> Option<Instant> {
        let Speed::Factor(factor) = self.speed else {
            return None;
        };
        let (t0, s0) = *self.anchor.get_or_insert((now, t_s));
        let offset = Duration::try_from_secs_f64(((t_s - s0) / factor).max(0.0)).ok()?;
        let due = t0 + offset;
        (due > now + self.quantum / 4).then_some(due)
    }

    /// Waits until the sample at `t_s` is due.
    pub fn wait(&mut self, t_s: f64) {
        let now = Instant::now();
        if let Some(due) = self.due(t_s, now) {
            std::thread::sleep(due - now + self.quantum);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_on_the_command_line_become_sources() {
        assert_eq!("-".parse::<Source>().unwrap(), Source::Stdin);
        assert_eq!(
            "serial:/dev/ttyUSB0".parse::<Source>().unwrap(),
            Source::Serial("/dev/ttyUSB0".into())
        );
        assert_eq!(
            "sim:square".parse::<Source>().unwrap(),
            Source::Sim("square".into())
        );
        assert_eq!(
            "walk.csv".parse::<Source>().unwrap(),
            Source::File("walk.csv".into())
        );
        assert!("".parse::<Source>().is_err());
        assert_eq!(
            "mip:/dev/ttyACM0".parse::<Source>().unwrap(),
            Source::Mip("/dev/ttyACM0".into())
        );
        assert_eq!(
            "osc-udp:0.0.0.0:8001".parse::<Source>().unwrap(),
            Source::OscUdp("0.0.0.0:8001".parse().unwrap())
        );
        assert_eq!(
            "osc-serial:/dev/ttyUSB0".parse::<Source>().unwrap(),
            Source::OscSerial("/dev/ttyUSB0".into())
        );
        let bad = "osc-udp:8001".parse::<Source>().unwrap_err().to_string();
        assert!(bad.contains("osc-udp:0.0.0.0:8001"), "{bad}");
        for s in [
            "mip:/dev/ttyACM0",
            "osc-udp:0.0.0.0:8001",
            "osc-serial:/dev/ttyUSB0",
        ] {
            assert_eq!(s.parse::<Source>().unwrap().to_string(), s);
        }
    }

    #[test]
    fn speeds_are_positive_factors_or_max() {
        assert_eq!("max".parse::<Speed>().unwrap(), Speed::Max);
        assert_eq!("10".parse::<Speed>().unwrap(), Speed::Factor(10.0));
        assert!("0".parse::<Speed>().is_err());
        assert!("-1".parse::<Speed>().is_err());
        assert!("fast".parse::<Speed>().is_err());
    }

    #[test]
    fn a_tenfold_replay_releases_one_recorded_second_after_a_tenth() {
        let mut p = Pacer::new(Speed::Factor(10.0), Duration::from_millis(20));
        let t0 = Instant::now();
        assert_eq!(p.due(5.0, t0), None, "the first sample anchors the clock");
        assert_eq!(p.due(5.001, t0), None, "within the quantum: at once");
        assert_eq!(p.due(6.0, t0), Some(t0 + Duration::from_millis(100)));
        let mut max = Pacer::new(Speed::Max, Duration::from_millis(20));
        assert_eq!(max.due(1000.0, t0), None);
        p.reanchor();
        assert_eq!(p.due(60.0, t0 + Duration::from_secs(1)), None);
    }

    #[test]
    fn a_simulated_source_is_the_csv_simulate_writes() {
        let opened = Source::Sim("square".into())
            .open(0, Box::new(|| false))
            .unwrap();
        assert!(opened.replayable && opened.paced);
        let mut reader = crate::input::SampleReader::new(opened.reader, Default::default())
            .expect("a valid header");
        assert!(reader.has_magnetometer());
        assert!(reader.next_sample().unwrap().is_some());
        assert!(matches!(
            Source::Sim("no-such-path".into()).open(0, Box::new(|| false)),
            Err(SourceError::Sim { .. })
        ));
    }
}
