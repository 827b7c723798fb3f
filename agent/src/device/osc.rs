//! x-io NGIMU's OSC messages: the `/sensors` message (gyroscope x, y, z in °/s,
//! accelerometer x, y, z in g, magnetometer x, y, z in µT, barometer in hPa, as the NGIMU
//! user manual lists them), sent in bundles whose time tag is the sampling time when the
//! NGIMU's "send timestamps" setting is on (its default). Over UDP a datagram is one OSC
//! packet; over serial, packets are SLIP-framed (RFC 1055), as the NGIMU sends them.
//! The decoder is this module's, for OSC 1.0 (messages, nested bundles, every argument
//! type of the specification). With `rosc`, the maintained crate, which allocates the
//! address, the arguments and each bundle, `cargo bench -p strider-agent --bench decode`
//! gave 1.41 M samples/s (UDP) and 1.16 M (SLIP): too little margin over the 1 M the agent
//! must decode on one core. `rosc` remains the benchmark's and the unit tests' encoder.

/// The address of the NGIMU's sensor message.
pub const SENSORS: &str = "/sensors";

/// One `/sensors` message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensors {
    /// Gyroscope, °/s.
    pub gyro_dps: [f32; 3],
    /// Accelerometer, g.
    pub accel_g: [f32; 3],
    /// Magnetometer, µT.
    pub mag_ut: [f32; 3],
    /// The time tag of the innermost bundle holding it: NTP, 2^-32 s since 1900 (seconds
    /// in the high 32 bits); `None` for a message outside any bundle or with the
    /// "immediately" tag.
    pub time: Option<u64>,
}

/// What a packet held besides `/sensors` messages.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OscStats {
    /// `/sensors` messages read.
    pub sensors: u64,
    /// Other messages (quaternion, battery, ...), passed over.
    pub other: u64,
    /// Packets that are not OSC, or `/sensors` messages without nine numbers.
    pub malformed: u64,
}

/// OSC's "immediately" time tag: no time.
const IMMEDIATELY: u64 = 1;
/// Bundles inside bundles, at most (a hostile packet cannot exhaust the stack).
const MAX_DEPTH: usize = 8;

/// Not OSC.
struct Bad;

/// An OSC-string: its text and what follows its padding.
fn string(bytes: &[u8]) -> Result<(&[u8], &[u8]), Bad> {
    let end = bytes.iter().position(|&b| b == 0).ok_or(Bad)?;
    let padded = (end / 4 + 1) * 4;
    if padded > bytes.len() {
        return Err(Bad);
    }
    Ok((&bytes[..end], &bytes[padded..]))
}

fn take<const N: usize>(bytes: &mut &[u8]) -> Result<[u8; N], Bad> {
    let (head, rest) = bytes.split_first_chunk::<N>().ok_or(Bad)?;
    *bytes = rest;
    Ok(*head)
}

/// Skips a blob: its size, its bytes, their padding.
fn blob(bytes: &mut &[u8]) -> Result<(), Bad> {
    let n = usize::try_from(i32::from_be_bytes(take(bytes)?)).map_err(|_| Bad)?;
    let padded = n.div_ceil(4) * 4;
    if padded > bytes.len() {
        return Err(Bad);
    }
    *bytes = &bytes[padded..];
    Ok(())
}

fn message(
    bytes: &[u8],
    time: Option<u64>,
    out: &mut Vec<Sensors>,
    stats: &mut OscStats,
) -> Result<(), Bad> {
    let (address, rest) = string(bytes)?;
    let (tags, mut args) = match string(rest) {
        Ok((tags, args)) if tags.first() == Some(&b',') => (&tags[1..], args),
        // OSC 1.0 allows a message without a type tag string: no arguments
        _ if rest.is_empty() => (&[][..], rest),
        _ => return Err(Bad),
    };
    let mut v = [0f32; 9];
    let mut n = 0;
    for &tag in tags {
        let number = match tag {
            b'f' => Some(f32::from_be_bytes(take(&mut args)?)),
            b'i' => Some(i32::from_be_bytes(take(&mut args)?) as f32),
            b'd' => Some(f64::from_be_bytes(take(&mut args)?) as f32),
            b'h' | b't' => {
                take::<8>(&mut args)?;
                None
            }
            b'c' | b'r' | b'm' => {
                take::<4>(&mut args)?;
                None
            }
            b's' | b'S' => {
                args = string(args)?.1;
                None
            }
            b'b' => {
                blob(&mut args)?;
                None
            }
            b'T' | b'F' | b'N' | b'I' | b'[' | b']' => None,
            _ => return Err(Bad),
        };
        if n < 9 {
            match number {
                Some(x) => v[n] = x,
                // a /sensors message whose first nine arguments are not all numbers
                None if address == SENSORS.as_bytes() => return Err(Bad),
                None => {}
            }
            n += 1;
        }
    }
    if address.first() != Some(&b'/') {
        return Err(Bad);
    }
    if address != SENSORS.as_bytes() {
        stats.other += 1;
        return Ok(());
    }
    if n < 9 {
        return Err(Bad);
    }
    stats.sensors += 1;
    out.push(Sensors {
        gyro_dps: [v[0], v[1], v[2]],
        accel_g: [v[3], v[4], v[5]],
        mag_ut: [v[6], v[7], v[8]],
        time,
    });
    Ok(())
}

fn packet(
    bytes: &[u8],
    time: Option<u64>,
    depth: usize,
    out: &mut Vec<Sensors>,
    stats: &mut OscStats,
) -> Result<(), Bad> {
    let Some(mut rest) = bytes.strip_prefix(b"#bundle\0") else {
        return message(bytes, time, out, stats);
    };
    if depth >= MAX_DEPTH {
        return Err(Bad);
    }
    let tag = u64::from_be_bytes(take(&mut rest)?);
    let time = if tag == IMMEDIATELY { time } else { Some(tag) };
    while !rest.is_empty() {
        let n = usize::try_from(i32::from_be_bytes(take(&mut rest)?)).map_err(|_| Bad)?;
        if n > rest.len() || n % 4 != 0 {
            return Err(Bad);
        }
        let (element, after) = rest.split_at(n);
        packet(element, time, depth + 1, out, stats)?;
        rest = after;
    }
    Ok(())
}

/// Reads one OSC packet (a UDP datagram, or one SLIP frame), appending its `/sensors`
/// messages to `out`. A packet that is not OSC throughout is counted malformed, and none of
/// its messages is kept.
pub fn decode(bytes: &[u8], out: &mut Vec<Sensors>, stats: &mut OscStats) {
    let (before, mut seen) = (out.len(), OscStats::default());
    match packet(bytes, None, 0, out, &mut seen) {
        Ok(()) => {
            stats.sensors += seen.sensors;
            stats.other += seen.other;
        }
        Err(Bad) => {
            out.truncate(before);
            stats.malformed += 1;
        }
    }
}

const END: u8 = 0xC0;
/// The longest SLIP frame kept (an NGIMU packet is under 200 bytes).
const MAX_FRAME: usize = 65_536;
const ESC: u8 = 0xDB;
const ESC_END: u8 = 0xDC;
const ESC_ESC: u8 = 0xDD;

/// SLIP frames out of a byte stream fed in pieces of any size.
#[derive(Debug, Default)]
pub struct Slip {
    frame: Vec<u8>,
    escaped: bool,
    broken: bool,
    /// Frames dropped for a bad escape.
    pub bad_frames: u64,
}

impl Slip {
    /// Feeds `bytes`; calls `frame` with each whole frame (empty ones are skipped).
    pub fn push(&mut self, bytes: &[u8], mut frame: impl FnMut(&[u8])) {
        for &b in bytes {
            if b == END {
                if self.broken {
                    self.bad_frames += 1;
                } else if !self.frame.is_empty() {
                    frame(&self.frame);
                }
                self.frame.clear();
                self.escaped = false;
                self.broken = false;
                continue;
            }
            if self.broken {
                continue;
            }
            if self.frame.len() >= MAX_FRAME {
                // no END for this long: line noise, not a frame
                self.broken = true;
                continue;
            }
            if self.escaped {
                self.escaped = false;
                match b {
                    ESC_END => self.frame.push(END),
                    ESC_ESC => self.frame.push(ESC),
                    _ => self.broken = true,
                }
            } else if b == ESC {
                self.escaped = true;
            } else {
                self.frame.push(b);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rosc::{OscBundle, OscMessage, OscPacket, OscTime, OscType};

    fn sensors(k: f32) -> OscPacket {
        OscPacket::Message(OscMessage {
            addr: SENSORS.into(),
            args: (0..10).map(|i| OscType::Float(k + i as f32)).collect(),
        })
    }

    #[test]
    fn bundles_give_their_time_tag_and_other_messages_are_counted() {
        let bundle = OscPacket::Bundle(OscBundle {
            timetag: OscTime::from((3_900_000_000, 1 << 31)),
            content: vec![
                sensors(1.0),
                OscPacket::Message(OscMessage {
                    addr: "/battery".into(),
                    args: vec![OscType::Float(90.0)],
                }),
            ],
        });
        let bytes = rosc::encoder::encode(&bundle).unwrap();
        let (mut out, mut stats) = (Vec::new(), OscStats::default());
        decode(&bytes, &mut out, &mut stats);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].gyro_dps, [1.0, 2.0, 3.0]);
        assert_eq!(out[0].mag_ut, [7.0, 8.0, 9.0]);
        assert_eq!(out[0].time, Some((3_900_000_000 << 32) | (1 << 31)));
        assert_eq!(
            stats,
            OscStats {
                sensors: 1,
                other: 1,
                malformed: 0
            }
        );
        decode(b"not OSC", &mut out, &mut stats);
        let short = OscPacket::Message(OscMessage {
            addr: SENSORS.into(),
            args: vec![OscType::Float(1.0); 3],
        });
        decode(
            &rosc::encoder::encode(&short).unwrap(),
            &mut out,
            &mut stats,
        );
        assert_eq!(stats.malformed, 2);
        assert_eq!(out.len(), 1);
    }

    #[test]
    fn nested_bundles_every_argument_type_and_the_immediate_tag() {
        let other = OscPacket::Message(OscMessage {
            addr: "/battery".into(),
            args: vec![
                OscType::String("full".into()),
                OscType::Blob(vec![1, 2, 3, 4, 5]),
                OscType::Long(7),
                OscType::Bool(true),
                OscType::Nil,
                OscType::Double(1.5),
            ],
        });
        let inner = OscPacket::Bundle(OscBundle {
            timetag: OscTime::from((7, 0)),
            content: vec![sensors(2.0), other],
        });
        let outer = OscPacket::Bundle(OscBundle {
            timetag: OscTime::from((0, 1)),
            content: vec![inner, sensors(3.0)],
        });
        let bytes = rosc::encoder::encode(&outer).unwrap();
        let (mut out, mut stats) = (Vec::new(), OscStats::default());
        decode(&bytes, &mut out, &mut stats);
        assert_eq!(
            stats,
            OscStats {
                sensors: 2,
                other: 1,
                malformed: 0
            }
        );
        assert_eq!(out[0].time, Some(7 << 32));
        // "immediately", outside any timed bundle: no time
        assert_eq!(out[1].time, None);
        assert_eq!(out[1].accel_g, [6.0, 7.0, 8.0]);
    }

    #[test]
    fn a_packet_bad_anywhere_keeps_none_of_its_messages() {
        let bundle = OscPacket::Bundle(OscBundle {
            timetag: OscTime::from((9, 0)),
            content: vec![sensors(1.0), sensors(2.0)],
        });
        let mut bytes = rosc::encoder::encode(&bundle).unwrap();
        let n = bytes.len();
        bytes.truncate(n - 4);
        let (mut out, mut stats) = (Vec::new(), OscStats::default());
        decode(&bytes, &mut out, &mut stats);
        assert_eq!((out.len(), stats.malformed, stats.sensors), (0, 1, 0));
        // a size that runs past the end, a negative one, bundles nested past the limit
        let mut past = b"#bundle\0".to_vec();
        past.extend(5u64.to_be_bytes());
        past.extend(i32::MAX.to_be_bytes());
        let mut negative = past[..16].to_vec();
        negative.extend((-4i32).to_be_bytes());
        let mut deep = Vec::new();
        for _ in 0..20 {
            let mut b = b"#bundle\0".to_vec();
            b.extend(5u64.to_be_bytes());
            if !deep.is_empty() {
                b.extend((deep.len() as i32).to_be_bytes());
                b.extend(&deep);
            }
            deep = b;
        }
        for bad in [past, negative, deep, b"/sensors".to_vec(), vec![]] {
            decode(&bad, &mut out, &mut stats);
        }
        assert_eq!((out.len(), stats.malformed), (0, 6));
    }

    proptest::proptest! {
        /// Whatever arrives, decoding returns, and keeps a message for each one counted.
        #[test]
        fn any_bytes_are_decoded_or_refused(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..200)) {
            let (mut out, mut stats) = (Vec::new(), OscStats::default());
            decode(&bytes, &mut out, &mut stats);
            let mut with_header = b"#bundle\0".to_vec();
            with_header.extend(&bytes);
            decode(&with_header, &mut out, &mut stats);
            proptest::prop_assert_eq!(out.len() as u64, stats.sensors);
        }
    }

    #[test]
    fn slip_frames_survive_any_split_and_bad_escapes_drop_one_frame() {
        let mut stream = vec![END, 1, ESC, ESC_END, 2, ESC, ESC_ESC, END];
        stream.extend([3, ESC, 7, 4, END, 5, END]);
        for chunk in [1, 3, 100] {
            let mut slip = Slip::default();
            let mut frames = Vec::new();
            for piece in stream.chunks(chunk) {
                slip.push(piece, |f| frames.push(f.to_vec()));
            }
            assert_eq!(
                frames,
                vec![vec![1, END, 2, ESC], vec![5]],
                "chunks of {chunk}"
            );
            assert_eq!(slip.bad_frames, 1);
        }
    }
}
