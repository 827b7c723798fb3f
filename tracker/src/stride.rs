//! The tracker's output: one stride per stance, the foot's motion from one stance to the
//! next, in local North-East-Up metres.

use nalgebra::Vector3;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Largest displacement in any one axis of one stride (m): a foot does not move ten
/// metres between two stances. A stride whose integration goes further (a swing closed
/// without correction, after a timeout or a gap) is not followed: the position is held and
/// the stride flagged [`StrideFlags::UNTRACKED`].
pub const MAX_STRIDE_COMPONENT_M: f64 = 10.0;

bitflags::bitflags! {
    /// Quality flags of a stride: a small set of bits, serialised as a number. Their names
    /// (in text outputs, on the wire) are the protocol's (`strider_protocol::StrideFlags`),
    /// to which the agent maps these bit for bit. Unknown bits are kept, so nothing is lost
    /// in transit.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
    pub struct StrideFlags: u8 {
        /// The data had a gap longer than the configured limit; nothing was integrated across
        /// it and the velocity was re-initialised at the next stance.
        const GAP = 1;
        /// The swing lasted longer than the configured limit (crawling, a lift): it was closed
        /// there without drift correction.
        const SWING_TIMEOUT = 1 << 1;
        /// Part of this stride's motion was not integrated (after a gap or a timeout, or a
        /// sample with a reading no foot-mounted sensor makes, skipped), or its
        /// integration ran further than a foot moves between two stances
        /// ([`MAX_STRIDE_COMPONENT_M`]): the position was held.
        const UNTRACKED = 1 << 2;
        /// A magnetometer was present but its field was disturbed (strength or dip far from
        /// what earlier stances agreed on): the heading came from the gyroscope.
        const MAG_REJECTED = 1 << 3;
        /// Timestamps did not increase; the offending samples were not integrated.
        const TIME_ANOMALY = 1 << 4;
        /// The swing-phase drift correction was refused (an implausible gyro "bias"); the
        /// velocity de-drift alone was applied.
        const GYRO_CORRECTION_SKIPPED = 1 << 5;
        /// The track began in motion, from a stance within the walk rather than a standing
        /// start: the gyro bias was not measured and the first attitude is that stance's.
        const MOVING_START = 1 << 6;
        /// The swing lasted far longer than the recent ones: a footfall in it may have been
        /// missed, and the stride be two.
        const LONG_SWING = 1 << 7;
        // every bit of the byte is kept: unknown ones are carried, not dropped
        const _ = !0;
    }
}

impl StrideFlags {
    /// No flag: a stride measured and corrected as the method intends.
    pub const NONE: Self = Self::empty();
}

// a number in JSON (bitflags' own serde form is text)
impl Serialize for StrideFlags {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u8(self.bits())
    }
}

impl<'de> Deserialize<'de> for StrideFlags {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        u8::deserialize(d).map(Self::from_bits_retain)
    }
}

/// Where a stride's heading came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HeadingSource {
    /// The stance's heading was updated from the tilt-compensated magnetometer.
    Magnetometer,
    /// The heading was carried by the gyroscope alone (no magnetometer, or a disturbed
    /// field).
    Gyroscope,
}

impl HeadingSource {
    /// The name used in text outputs, on the wire and in the database.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Magnetometer => "magnetometer",
            Self::Gyroscope => "gyroscope",
        }
    }

    /// The source named `s` (as [`HeadingSource::as_str`] writes it).
    pub fn parse(s: &str) -> Option<Self> {
        [Self::Magnetometer, Self::Gyroscope]
            .into_iter()
            .find(|h| h.as_str() == s)
    }
}

/// What "north" means in a track.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NorthReference {
    /// True north: magnetic north corrected by the configured declination.
    True,
    /// No magnetometer: north is the direction of the foot's first stride.
    InitialHeading,
}

impl NorthReference {
    /// The name used on the wire and in the database.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::True => "true",
            Self::InitialHeading => "initial-heading",
        }
    }

    /// The reference named `s` (as [`NorthReference::as_str`] writes it).
    pub fn parse(s: &str) -> Option<Self> {
        [Self::True, Self::InitialHeading]
            .into_iter()
            .find(|n| n.as_str() == s)
    }
}

/// The foot's motion from one stance to the next.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stride {
    /// Stride number, from 1.
    pub index: u64,
    /// When the stance the foot left began (s, the input's clock).
    pub t_start_s: f64,
    /// When the foot left that stance: the first sample of the swing (s).
    pub t_depart_s: f64,
    /// When the stance the foot arrived at began (s): the time of `position_m`.
    pub t_end_s: f64,
    /// Displacement over the stride: north, east, up (m). Always the difference between
    /// this stride's `position_m` and the previous one's, so the deltas sum to the track.
    pub delta_m: Vector3<f64>,
    /// Position at the start of the arrival stance, from the standing start: north, east,
    /// up (m).
    pub position_m: Vector3<f64>,
    /// Direction of travel, clockwise from north (rad, in (-pi, pi]).
    pub heading_rad: f64,
    /// Where the heading at the arrival stance came from.
    pub heading_source: HeadingSource,
    /// How far the compass disagreed with the gyro's heading in this stride's last
    /// measured stance (rad, positive when the compass says the foot points further
    /// clockwise), whether or not it was trusted; `None` without a field.
    pub heading_innovation_rad: Option<f64>,
    /// What north means for this track.
    pub north: NorthReference,
    /// How the foot moved: walking, running, crawling, shuffling or on stairs.
    pub gait: crate::gait::Gait,
    /// Quality flags.
    pub flags: StrideFlags,
}

impl Stride {
    /// Horizontal length of the stride (m).
    pub fn length_m(&self) -> f64 {
        self.delta_m.xy().norm()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_combine_and_keep_their_bits() {
        let mut f = StrideFlags::NONE;
        assert!(f.is_empty());
        f.insert(StrideFlags::GAP);
        f.insert(StrideFlags::UNTRACKED);
        assert!(f.contains(StrideFlags::GAP | StrideFlags::UNTRACKED));
        assert!(!f.contains(StrideFlags::SWING_TIMEOUT));
        assert_eq!(f.bits(), 0b101);
        assert_eq!(StrideFlags::from_bits_retain(f.bits()), f);
        assert_eq!(serde_json::to_value(f).unwrap(), 0b101);
        let unknown: StrideFlags = serde_json::from_str("255").unwrap();
        assert_eq!(unknown.bits(), 255, "unknown bits are carried");
    }

    #[test]
    fn names_round_trip_and_match_serde() {
        for h in [HeadingSource::Magnetometer, HeadingSource::Gyroscope] {
            assert_eq!(HeadingSource::parse(h.as_str()), Some(h));
            assert_eq!(serde_json::to_value(h).unwrap(), h.as_str());
        }
        for n in [NorthReference::True, NorthReference::InitialHeading] {
            assert_eq!(NorthReference::parse(n.as_str()), Some(n));
            assert_eq!(serde_json::to_value(n).unwrap(), n.as_str());
        }
        assert_eq!(HeadingSource::parse("compass"), None);
    }
}
