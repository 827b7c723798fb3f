//! x-io NGIMU's OSC messages: the `/sensors` message (gyroscope x, y, z in °/s,
//! accelerometer x, y, z in g, magnetometer x, y, z in µT, barometer in hPa, as the NGIMU
//! user manual lists them), sent in bundles whose time tag is the sampling time when the
//! NGIMU's "send timestamps" setting is on (its default). Over UDP a datagram is one OSC
//! packet; over serial, packets are SLIP-framed (RFC 1055), as the NGIMU sends them.
//! Decoding is `rosc`'s; this module walks the bundles and frames SLIP.

use rosc::{OscPacket, OscTime, OscType};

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
    /// Packets `rosc` could not decode, or `/sensors` messages without nine numbers.
    pub malformed: u64,
}

fn number(arg: &OscType) -> Option<f32> {
    match *arg {
        OscType::Float(x) => Some(x),
        OscType::Double(x) => Some(x as f32),
        OscType::Int(x) => Some(x as f32),
        _ => None,
    }
}

fn ntp(t: OscTime) -> Option<u64> {
    // (0, 1) is OSC's "immediately": no time
    (t != OscTime::from((0, 1))).then(|| (u64::from(t.seconds) << 32) | u64::from(t.fractional))
}

fn walk(packet: &OscPacket, time: Option<u64>, out: &mut Vec<Sensors>, stats: &mut OscStats) {
    match packet {
        OscPacket::Message(m) if m.addr == SENSORS => {
            let mut v = [0f32; 9];
            if m.args.len() < 9 {
                stats.malformed += 1;
                return;
            }
            for (slot, arg) in v.iter_mut().zip(&m.args) {
                let Some(x) = number(arg) else {
                    stats.malformed += 1;
                    return;
                };
                *slot = x;
            }
            stats.sensors += 1;
            out.push(Sensors {
                gyro_dps: [v[0], v[1], v[2]],
                accel_g: [v[3], v[4], v[5]],
                mag_ut: [v[6], v[7], v[8]],
                time,
            });
        }
        OscPacket::Message(_) => stats.other += 1,
        OscPacket::Bundle(b) => {
            let time = ntp(b.timetag).or(time);
            for p in &b.content {
                walk(p, time, out, stats);
            }
        }
    }
}

/// Reads one OSC packet (a UDP datagram, or one SLIP frame), appending its `/sensors`
/// messages to `out`.
pub fn decode(bytes: &[u8], out: &mut Vec<Sensors>, stats: &mut OscStats) {
    match rosc::decoder::decode_udp(bytes) {
        Ok((_, packet)) => walk(&packet, None, out, stats),
        Err(_) => stats.malformed += 1,
    }
}

const END: u8 = 0xC0;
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
    use rosc::{OscBundle, OscMessage};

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
