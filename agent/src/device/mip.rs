//! LORD MicroStrain's MIP protocol (3DM-GX5, -CX5, -GX3-35/-45 and the rest of the family), as
//! its public documentation and open drivers describe it (the MIP SDK's field definitions,
//! ArduPilot's `AP_MicroStrain` parser): a packet is
//!
//! ```text
//! 0x75 0x65 | descriptor set | payload length | fields ... | Fletcher checksum (2 bytes)
//! field:      length (of the field, these two bytes included) | descriptor | data
//! ```
//!
//! with big-endian numbers and the 16-bit Fletcher checksum over everything before it. The
//! sensor data set (0x80) carries the scaled accelerometer (0x04, three `f32`, g), the
//! scaled gyroscope (0x05, rad/s), the scaled magnetometer (0x06, Gauss) and the time:
//! the shared reference timestamp (0xD5, `u64` nanoseconds, monotonic), the GPS timestamp
//! (0x12 or the shared 0xD3: `f64` time of week in seconds, `u16` week, `u16` flags) or the
//! 3DM-GX3's internal timestamp (0x0E, `u32` counts of 16 µs).
//!
//! The 3DM-GX3-35 and -45 speak MIP; the 3DM-GX3-25 speaks the older single-byte protocol,
//! which this module does not read.
//!
//! [`Framer`] finds packets in a byte stream and resynchronises after garbage or a bad
//! checksum; [`decode_imu`] reads one sensor-data packet. Both are allocation-free per
//! packet.

/// The two bytes every packet starts with.
pub const SYNC: [u8; 2] = [0x75, 0x65];
/// The sensor (IMU) data set.
pub const SENSOR_DATA: u8 = 0x80;
/// Fields of the sensor data set this agent reads.
pub mod field {
    /// Scaled accelerometer: three `f32`, g.
    pub const ACCEL: u8 = 0x04;
    /// Scaled gyroscope: three `f32`, rad/s.
    pub const GYRO: u8 = 0x05;
    /// Scaled magnetometer: three `f32`, Gauss.
    pub const MAG: u8 = 0x06;
    /// Internal timestamp (3DM-GX3): `u32` counts of [`super::INTERNAL_TICK_S`].
    pub const INTERNAL_TIME: u8 = 0x0E;
    /// GPS correlation timestamp: `f64` time of week (s), `u16` week, `u16` flags.
    pub const GPS_TIME: u8 = 0x12;
    /// Shared GPS timestamp, same layout as [`GPS_TIME`].
    pub const SHARED_GPS_TIME: u8 = 0xD3;
    /// Shared reference timestamp: `u64` nanoseconds of a monotonic clock.
    pub const REFERENCE_TIME: u8 = 0xD5;
}

/// The IMU base rate of the 3DM-GX5 and -CX5 (Hz): decimations count from it.
pub const GX5_BASE_RATE_HZ: u16 = 1000;
/// One count of the 3DM-GX3's internal timestamp (62.5 kHz), in seconds.
pub const INTERNAL_TICK_S: f64 = 16e-6;
/// Seconds in a GPS week.
pub const WEEK_S: f64 = 604_800.0;

/// The 16-bit Fletcher checksum of MIP: two running byte sums, the first sent first.
pub fn checksum(bytes: &[u8]) -> [u8; 2] {
    let (mut a, mut b) = (0u8, 0u8);
    for &x in bytes {
        a = a.wrapping_add(x);
        b = b.wrapping_add(a);
    }
    [a, b]
}

/// A packet found in the stream: its descriptor set and payload (the fields).
#[derive(Clone)]
pub struct Packet {
    /// The descriptor set (0x80: sensor data; 0x01, 0x0C: command replies).
    pub set: u8,
    len: u8,
    payload: [u8; 255],
}

impl Packet {
    /// The payload: the packet's fields, without header and checksum.
    pub fn payload(&self) -> &[u8] {
        &self.payload[..usize::from(self.len)]
    }

    /// The fields, as (descriptor, data); `Err` when their lengths do not add up to the
    /// payload's.
    pub fn fields(&self) -> Fields<'_> {
        Fields {
            rest: self.payload(),
        }
    }
}

/// The fields of a packet, in order.
pub struct Fields<'a> {
    rest: &'a [u8],
}

impl<'a> Iterator for Fields<'a> {
    type Item = Result<(u8, &'a [u8]), Malformed>;

    fn next(&mut self) -> Option<Self::Item> {
        let (&len, _) = self.rest.split_first()?;
        let len = usize::from(len);
        if len < 2 || len > self.rest.len() {
            self.rest = &[];
            return Some(Err(Malformed::FieldLength));
        }
        let (field, rest) = self.rest.split_at(len);
        self.rest = rest;
        Some(Ok((field[1], &field[2..])))
    }
}

/// What the framer has seen so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameStats {
    /// Packets with a good checksum.
    pub packets: u64,
    /// Candidate packets whose checksum did not match (the framer moved on by one byte).
    pub bad_checksums: u64,
    /// Bytes outside any good packet (garbage, and the bytes of bad ones).
    pub skipped_bytes: u64,
}

/// Finds MIP packets in a byte stream fed in pieces of any size.
pub struct Framer {
    buf: Vec<u8>,
    start: usize,
    stats: FrameStats,
}

impl Default for Framer {
    fn default() -> Self {
        Self::new()
    }
}

impl Framer {
    /// An empty framer.
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(4096),
            start: 0,
            stats: FrameStats::default(),
        }
    }

    /// Adds bytes read from the device.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 && self.start >= self.buf.len() / 2 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// The bytes pushed and not yet framed, leaving it empty.
    pub fn take_rest(&mut self) -> Vec<u8> {
        let rest = self.buf.split_off(self.start);
        self.buf.clear();
        self.start = 0;
        rest
    }

    /// What it has seen so far.
    pub fn stats(&self) -> FrameStats {
        self.stats
    }

    /// The next good packet in what was pushed, or `None` until more bytes come. A bad
    /// checksum costs one byte: the search goes on from the byte after its first sync
    /// byte, so a packet that started inside a corrupted one is still found.
    pub fn next_packet(&mut self) -> Option<Packet> {
        loop {
            let rest = &self.buf[self.start..];
            let Some(at) = rest.windows(2).position(|w| w == SYNC) else {
                // keep a last 0x75: it may be the start of a packet
                let keep = usize::from(rest.last() == Some(&SYNC[0]));
                let skip = rest.len() - keep;
                self.stats.skipped_bytes += skip as u64;
                self.start += skip;
                return None;
            };
            self.stats.skipped_bytes += at as u64;
            self.start += at;
            let rest = &self.buf[self.start..];
            if rest.len() < 4 {
                return None;
            }
            let len = usize::from(rest[3]);
            let total = 4 + len + 2;
            if rest.len() < total {
                return None;
            }
            if checksum(&rest[..4 + len]) == [rest[4 + len], rest[5 + len]] {
                let mut packet = Packet {
                    set: rest[2],
                    len: rest[3],
                    payload: [0; 255],
                };
                packet.payload[..len].copy_from_slice(&rest[4..4 + len]);
                self.start += total;
                self.stats.packets += 1;
                return Some(packet);
            }
            self.stats.bad_checksums += 1;
            self.stats.skipped_bytes += 1;
            self.start += 1;
        }
    }
}

/// Why a packet with a good checksum could not be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Malformed {
    /// A field's length byte is under 2 or runs past the payload.
    #[error("a field's length does not fit the packet")]
    FieldLength,
    /// A GPS time of week outside [0, 604800) s (or not a number).
    #[error("a GPS time of week outside a week")]
    TimeOfWeek,
    /// A field this agent reads has the wrong size.
    #[error("field 0x{0:02X} has {1} data bytes, not {2}")]
    FieldSize(u8, usize, usize),
}

/// A time read from the device.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DeviceTime {
    /// The reference timestamp, ns.
    Reference(u64),
    /// GPS week and time of week (s).
    Gps {
        /// Week number.
        week: u16,
        /// Time of week, s.
        tow_s: f64,
    },
    /// Internal timestamp counts (16 µs each; wraps at 2^32).
    Internal(u32),
}

/// What one sensor-data packet holds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuData {
    /// Scaled accelerometer, g.
    pub accel: Option<[f32; 3]>,
    /// Scaled gyroscope, rad/s.
    pub gyro: Option<[f32; 3]>,
    /// Scaled magnetometer, Gauss.
    pub mag: Option<[f32; 3]>,
    /// The sampling time, the best one the packet has (reference, then GPS, then internal).
    pub time: Option<DeviceTime>,
}

fn vec3(descriptor: u8, data: &[u8]) -> Result<[f32; 3], Malformed> {
    if data.len() != 12 {
        return Err(Malformed::FieldSize(descriptor, data.len(), 12));
    }
    let f = |k: usize| f32::from_be_bytes([data[k], data[k + 1], data[k + 2], data[k + 3]]);
    Ok([f(0), f(4), f(8)])
}

fn rank(time: &DeviceTime) -> u8 {
    match time {
        DeviceTime::Reference(_) => 3,
        DeviceTime::Gps { .. } => 2,
        DeviceTime::Internal(_) => 1,
    }
}

/// Reads a sensor-data packet (set 0x80); fields it does not use are passed over.
pub fn decode_imu(packet: &Packet) -> Result<ImuData, Malformed> {
    let mut out = ImuData::default();
    for f in packet.fields() {
        let (descriptor, data) = f?;
        let time = match descriptor {
            field::ACCEL => {
                out.accel = Some(vec3(descriptor, data)?);
                None
            }
            field::GYRO => {
                out.gyro = Some(vec3(descriptor, data)?);
                None
            }
            field::MAG => {
                out.mag = Some(vec3(descriptor, data)?);
                None
            }
            field::REFERENCE_TIME => {
                let bytes: [u8; 8] = data
                    .try_into()
                    .map_err(|_| Malformed::FieldSize(descriptor, data.len(), 8))?;
                Some(DeviceTime::Reference(u64::from_be_bytes(bytes)))
            }
            field::GPS_TIME | field::SHARED_GPS_TIME => {
                if data.len() != 12 {
                    return Err(Malformed::FieldSize(descriptor, data.len(), 12));
                }
                let mut tow = [0u8; 8];
                tow.copy_from_slice(&data[..8]);
                let tow_s = f64::from_be_bytes(tow);
                if !(0.0..WEEK_S).contains(&tow_s) {
                    return Err(Malformed::TimeOfWeek);
                }
                Some(DeviceTime::Gps {
                    tow_s,
                    week: u16::from_be_bytes([data[8], data[9]]),
                })
            }
            field::INTERNAL_TIME => {
                let bytes: [u8; 4] = data
                    .try_into()
                    .map_err(|_| Malformed::FieldSize(descriptor, data.len(), 4))?;
                Some(DeviceTime::Internal(u32::from_be_bytes(bytes)))
            }
            _ => None,
        };
        if let Some(t) = time
            && out.time.as_ref().is_none_or(|have| rank(&t) > rank(have))
        {
            out.time = Some(t);
        }
    }
    Ok(out)
}

/// A command packet: `set`, then one field (`command`, `data`), checksummed. Used to
/// configure the stream (see [`configure`]).
pub fn command(set: u8, command: u8, data: &[u8]) -> Vec<u8> {
    let field_len = 2 + data.len();
    let mut out = Vec::with_capacity(6 + field_len);
    out.extend_from_slice(&SYNC);
    out.push(set);
    out.push(field_len as u8);
    out.push(field_len as u8);
    out.push(command);
    out.extend_from_slice(data);
    let sum = checksum(&out);
    out.extend_from_slice(&sum);
    out
}

/// The commands that make a 3DM-GX5 or -CX5 stream its scaled accelerometer, gyroscope and
/// magnetometer with the reference timestamp at `rate_hz`, given the IMU base rate
/// `base_hz` (1000 on those models): set to idle (0x01, 0x02), the IMU message format
/// (0x0C, 0x08, "use new"), enable the IMU stream (0x0C, 0x11), resume (0x01, 0x06).
/// The 3DM-GX3 has no reference timestamp: give it `timestamp = field::INTERNAL_TIME`.
pub fn configure(base_hz: u16, rate_hz: u16, timestamp: u8) -> Vec<Vec<u8>> {
    let decimation = (base_hz / rate_hz.max(1)).max(1).to_be_bytes();
    let mut format = vec![0x01, 4];
    for f in [field::ACCEL, field::GYRO, field::MAG, timestamp] {
        format.push(f);
        format.extend_from_slice(&decimation);
    }
    vec![
        command(0x01, 0x02, &[]),
        command(0x0C, 0x08, &format),
        command(0x0C, 0x11, &[0x01, 0x01, 0x01]),
        command(0x01, 0x06, &[]),
    ]
}

/// The field of a command reply that acknowledges (or refuses) a command.
pub const ACK_NACK: u8 = 0xF1;

/// What a sensor answered to a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reply {
    /// Done.
    Ack,
    /// Refused, with the error code.
    Nack(u8),
    /// No answer in time.
    Silent,
}

/// The answer in `packet` to command `descriptor` of descriptor set `set`, if it is one:
/// an ACK/NACK field (0xF1) echoing the command, with the error code (0 = ACK).
pub fn reply_to(packet: &Packet, set: u8, descriptor: u8) -> Option<Reply> {
    if packet.set != set {
        return None;
    }
    packet.fields().find_map(|f| match f {
        Ok((ACK_NACK, [echo, code, ..])) if *echo == descriptor => Some(if *code == 0 {
            Reply::Ack
        } else {
            Reply::Nack(*code)
        }),
        _ => None,
    })
}

/// The MIP error codes of a NACK, in words.
pub fn nack_reason(code: u8) -> String {
    match code {
        0x01 => "unknown command".into(),
        0x02 => "invalid checksum".into(),
        0x03 => "invalid parameter (a field or rate this model does not have?)".into(),
        0x04 => "command failed".into(),
        0x05 => "command timed out".into(),
        other => format!("error 0x{other:02X}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The ping command as the MIP documentation prints it, checksum included.
    #[test]
    fn the_documented_ping_has_the_documented_checksum() {
        assert_eq!(
            command(0x01, 0x01, &[]),
            [0x75, 0x65, 0x01, 0x02, 0x02, 0x01, 0xE0, 0xC6]
        );
    }

    fn imu_packet(t_ns: u64, a: [f32; 3]) -> Vec<u8> {
        let mut payload = vec![14, field::ACCEL];
        for x in a {
            payload.extend_from_slice(&x.to_be_bytes());
        }
        payload.extend_from_slice(&[14, field::GYRO]);
        payload.extend_from_slice(&[0; 12]);
        payload.extend_from_slice(&[10, field::REFERENCE_TIME]);
        payload.extend_from_slice(&t_ns.to_be_bytes());
        let mut out = vec![0x75, 0x65, SENSOR_DATA, payload.len() as u8];
        out.extend_from_slice(&payload);
        let sum = checksum(&out);
        out.extend_from_slice(&sum);
        out
    }

    #[test]
    fn packets_split_anywhere_are_found_and_garbage_is_counted() {
        let mut stream = b"\x75garbage\x75".to_vec();
        stream.extend(imu_packet(5, [0.0, 0.0, -1.0]));
        stream.extend(imu_packet(10, [1.0, 2.0, 3.0]));
        for chunk in [1, 2, 7, 64] {
            let mut framer = Framer::new();
            let mut got = Vec::new();
            for piece in stream.chunks(chunk) {
                framer.push(piece);
                while let Some(p) = framer.next_packet() {
                    got.push(decode_imu(&p).unwrap());
                }
            }
            assert_eq!(got.len(), 2, "chunks of {chunk}");
            assert_eq!(got[1].accel, Some([1.0, 2.0, 3.0]));
            assert_eq!(got[0].time, Some(DeviceTime::Reference(5)));
            assert_eq!(framer.stats().skipped_bytes, 9, "chunks of {chunk}");
        }
    }

    #[test]
    fn a_bad_checksum_loses_that_packet_only() {
        let mut bad = imu_packet(5, [0.0, 0.0, -1.0]);
        bad[8] ^= 0x40;
        let mut stream = bad.clone();
        stream.extend(imu_packet(10, [1.0, 2.0, 3.0]));
        let mut framer = Framer::new();
        framer.push(&stream);
        let p = framer.next_packet().expect("the good packet");
        assert_eq!(
            decode_imu(&p).unwrap().time,
            Some(DeviceTime::Reference(10))
        );
        assert!(framer.next_packet().is_none());
        assert_eq!(framer.stats().bad_checksums, 1);
        assert_eq!(framer.stats().skipped_bytes, bad.len() as u64);
    }

    #[test]
    fn malformed_fields_are_refused_not_read() {
        let packet = Packet {
            set: SENSOR_DATA,
            len: 3,
            payload: {
                let mut p = [0; 255];
                p[..3].copy_from_slice(&[5, field::ACCEL, 0]);
                p
            },
        };
        assert_eq!(decode_imu(&packet), Err(Malformed::FieldLength));
        let mut short = Packet {
            set: SENSOR_DATA,
            len: 6,
            payload: [0; 255],
        };
        short.payload[..6].copy_from_slice(&[6, field::GYRO, 0, 0, 0, 0]);
        assert_eq!(
            decode_imu(&short),
            Err(Malformed::FieldSize(field::GYRO, 4, 12))
        );
    }

    #[test]
    fn the_best_time_field_wins() {
        let mut payload = vec![6, field::INTERNAL_TIME, 0, 0, 1, 0];
        payload.extend_from_slice(&[14, field::GPS_TIME]);
        payload.extend_from_slice(&100.5f64.to_be_bytes());
        payload.extend_from_slice(&[0x08, 0x00, 0, 0x1F]);
        let mut packet = Packet {
            set: SENSOR_DATA,
            len: payload.len() as u8,
            payload: [0; 255],
        };
        packet.payload[..payload.len()].copy_from_slice(&payload);
        assert_eq!(
            decode_imu(&packet).unwrap().time,
            Some(DeviceTime::Gps {
                week: 2048,
                tow_s: 100.5
            })
        );
    }

    #[test]
    fn replies_are_matched_to_their_command() {
        let reply = |set: u8, echo: u8, code: u8| {
            let mut f = Framer::new();
            let mut p = vec![0x75, 0x65, set, 4, 4, ACK_NACK, echo, code];
            let sum = checksum(&p);
            p.extend(sum);
            f.push(&p);
            f.next_packet().expect("a packet")
        };
        assert_eq!(
            reply_to(&reply(0x0C, 0x08, 0), 0x0C, 0x08),
            Some(Reply::Ack)
        );
        assert_eq!(
            reply_to(&reply(0x0C, 0x08, 3), 0x0C, 0x08),
            Some(Reply::Nack(3))
        );
        // another command's answer, another set's
        assert_eq!(reply_to(&reply(0x0C, 0x11, 0), 0x0C, 0x08), None);
        assert_eq!(reply_to(&reply(0x01, 0x08, 0), 0x0C, 0x08), None);
        assert!(nack_reason(3).contains("invalid parameter"));
    }

    #[test]
    fn configuration_commands_are_well_formed() {
        let cmds = configure(1000, 200, field::REFERENCE_TIME);
        assert_eq!(cmds.len(), 4);
        for c in &cmds {
            let mut f = Framer::new();
            f.push(c);
            let p = f.next_packet().expect("a valid packet");
            assert_eq!(p.fields().count(), 1);
        }
        // decimation 5 for every field of the format
        assert_eq!(
            &cmds[1][5..],
            &[
                0x08,
                0x01,
                4,
                0x04,
                0,
                5,
                0x05,
                0,
                5,
                0x06,
                0,
                5,
                0xD5,
                0,
                5,
                cmds[1][cmds[1].len() - 2],
                cmds[1][cmds[1].len() - 1]
            ]
        );
    }
}
