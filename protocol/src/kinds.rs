//! The small vocabularies a stride and a session carry on the wire and in the database:
//! quality flags, heading source, north reference, motion class. They are the wire's own
//! types (the agent maps the tracker's onto them, `agent/src/wire.rs`), so that the server
//! links no tracker. Each has one name per value, the same in JSON, CSV and SQL.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

bitflags::bitflags! {
    /// A stride's quality flags: bits on the wire and in the database, names (joined with
    /// `|`) in text. Unknown bits are kept, so nothing is lost in transit.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
    pub struct StrideFlags: u8 {
        /// Nothing was integrated across a gap in the samples.
        const GAP = 1;
        /// The swing was closed by the timeout (or the end of the input), uncorrected.
        const SWING_TIMEOUT = 1 << 1;
        /// Part of the motion was not integrated; the position was held.
        const UNTRACKED = 1 << 2;
        /// The magnetometer's field was disturbed; the heading is the gyroscope's.
        const MAG_REJECTED = 1 << 3;
        /// Timestamps did not increase.
        const TIME_ANOMALY = 1 << 4;
        /// The swing's gyro drift correction was refused.
        const GYRO_CORRECTION_SKIPPED = 1 << 5;
        /// The track began in motion, not from a standing start.
        const MOVING_START = 1 << 6;
        /// The swing lasted far longer than the recent ones (maybe two strides).
        const LONG_SWING = 1 << 7;
        // every bit of the byte is the wire's: unknown ones are carried, not dropped
        const _ = !0;
    }
}

impl StrideFlags {
    /// No flag.
    pub const NONE: Self = Self::empty();

    const NAMES: [(Self, &'static str); 8] = [
        (Self::GAP, "gap"),
        (Self::SWING_TIMEOUT, "swing-timeout"),
        (Self::UNTRACKED, "untracked"),
        (Self::MAG_REJECTED, "mag-rejected"),
        (Self::TIME_ANOMALY, "time-anomaly"),
        (Self::GYRO_CORRECTION_SKIPPED, "gyro-correction-skipped"),
        (Self::MOVING_START, "moving-start"),
        (Self::LONG_SWING, "long-swing"),
    ];

    /// The names of the set flags, for text outputs.
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        Self::NAMES
            .into_iter()
            .filter(move |(f, _)| self.contains(*f))
            .map(|(_, n)| n)
    }
}

impl std::fmt::Display for StrideFlags {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (k, name) in self.names().enumerate() {
            if k > 0 {
                f.write_str("|")?;
            }
            f.write_str(name)?;
        }
        Ok(())
    }
}

// a number on the wire (bitflags' own serde form is text)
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

/// Defines a unit enum whose values each have one kebab-case name: serde, `as_str`,
/// `parse`, `ALL`, `Display` and the OpenAPI schema from the one list.
macro_rules! named {
    ($(#[$doc:meta])* $name:ident { $($(#[$vdoc:meta])* $variant:ident = $text:literal,)+ }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
        pub enum $name {
            $($(#[$vdoc])* #[serde(rename = $text)] $variant,)+
        }

        // from its name only (serde's derive also takes `{"name": null}`)
        impl<'de> Deserialize<'de> for $name {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                d.deserialize_str(crate::de::NamedVisitor {
                    values: &[$((Self::$variant, $text),)+],
                    names: &[$($text,)+],
                })
            }
        }

        impl $name {
            /// Every value, in order.
            pub const ALL: &'static [Self] = &[$(Self::$variant,)+];

            /// The value's name on the wire, in text and in the database.
            pub fn as_str(self) -> &'static str {
                match self {
                    $(Self::$variant => $text,)+
                }
            }

            /// The value named `s`.
            pub fn parse(s: &str) -> Option<Self> {
                Self::ALL.iter().copied().find(|v| v.as_str() == s)
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }

        // by hand from the one list: utoipa's derive does not read a `rename` that a
        // macro passes in
        #[cfg(feature = "openapi")]
        impl utoipa::PartialSchema for $name {
            fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
                crate::schema::names(&[$($text,)+])
            }
        }

        #[cfg(feature = "openapi")]
        impl utoipa::ToSchema for $name {}
    };
}

named! {
    /// Where a stride's heading came from.
    HeadingSource {
        /// The tilt-compensated magnetometer, at the stance.
        Magnetometer = "magnetometer",
        /// The gyroscope alone.
        Gyroscope = "gyroscope",
    }
}

named! {
    /// What "north" means in a session's strides.
    NorthReference {
        /// True north.
        True = "true",
        /// The direction of the first stride.
        InitialHeading = "initial-heading",
    }
}

named! {
    /// How the foot moved over a stride.
    Gait {
        /// Walking.
        Walk = "walk",
        /// Running.
        Run = "run",
        /// Crawling.
        Crawl = "crawl",
        /// Small slow steps.
        Shuffle = "shuffle",
        /// A step up or down a stair.
        Stairs = "stairs",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_are_a_number_on_the_wire_and_keep_unknown_bits() {
        let f = StrideFlags::GAP | StrideFlags::LONG_SWING;
        assert_eq!(serde_json::to_string(&f).unwrap(), "129");
        let back: StrideFlags = serde_json::from_str("129").unwrap();
        assert_eq!(back, f);
        assert_eq!(f.to_string(), "gap|long-swing");
        assert_eq!(StrideFlags::from_bits_retain(255).bits(), 255);
        assert!(serde_json::from_str::<StrideFlags>("256").is_err());
    }

    #[test]
    fn every_value_has_one_name_both_ways() {
        for g in Gait::ALL {
            assert_eq!(Gait::parse(g.as_str()), Some(*g));
            assert_eq!(serde_json::to_string(g).unwrap(), format!("\"{g}\""));
        }
        assert_eq!(
            NorthReference::parse("initial-heading"),
            Some(NorthReference::InitialHeading)
        );
        assert_eq!(HeadingSource::parse("compass"), None);
    }
}
