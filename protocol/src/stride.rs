//! One stride on the wire: the tracker's stride without the derived fields, plus the
//! agent's sequence number and clock.

use crate::{Gait, HeadingSource, Seq, StrideFlags};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Largest displacement accepted in any one axis of one stride (m): a foot does not move
/// ten metres between two stances (the tracker holds the same limit; the agent's tests
/// check that they agree).
pub const MAX_STRIDE_COMPONENT_M: f64 = 10.0;

/// The shortest displacement (m, in three dimensions) of a stride that counts as a step
/// for PASS: a foot that shifts its weight, or a stance split by a tremor, moves less.
pub const MIN_STEP_M: f64 = 0.05;

/// Largest magnitude of a stride time (s): the Unix time of 2100-01-01, so that both a
/// recording's own clock (from 0 at its start) and a sensor that stamps Unix time fit.
pub const MAX_STRIDE_TIME_S: f64 = 4_102_444_800.0;

/// Longest span of recording time within one session (s): seven days. Every stride of a
/// session lies within this of the session's first stride; a responder's sensor does not
/// run for a week on one battery.
pub const MAX_SESSION_SPAN_S: f64 = 604_800.0;

/// Flags that make a stride no evidence of movement: a swing closed by the timeout or by
/// the end of the input (the agent's flush), one not integrated whole, one across a gap or
/// a clock fault.
pub const NOT_A_STEP: StrideFlags = StrideFlags::SWING_TIMEOUT
    .union(StrideFlags::UNTRACKED)
    .union(StrideFlags::GAP)
    .union(StrideFlags::TIME_ANOMALY);

/// One stride as the agent uploads it. A stride that breaks [`WireStride::validate`]'s
/// rules does not deserialise: whoever receives one holds a valid one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, remote = "Self")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct WireStride {
    /// Sequence number within the session, from 1, never repeated.
    pub seq: Seq,
    /// When the agent emitted the stride (ms since the Unix epoch, agent clock).
    pub agent_time_ms: i64,
    /// When the stance the foot left began (s, the recording's clock).
    #[cfg_attr(feature = "openapi", schema(minimum = -4_102_444_800.0, maximum = 4_102_444_800.0))]
    pub t_start_s: f64,
    /// When the foot left that stance (s).
    #[cfg_attr(feature = "openapi", schema(minimum = -4_102_444_800.0, maximum = 4_102_444_800.0))]
    pub t_depart_s: f64,
    /// When the stance the foot arrived at began (s): the time of the stride's position.
    #[cfg_attr(feature = "openapi", schema(minimum = -4_102_444_800.0, maximum = 4_102_444_800.0))]
    pub t_end_s: f64,
    /// Displacement north (m).
    #[cfg_attr(feature = "openapi", schema(minimum = -10.0, maximum = 10.0))]
    pub dn_m: f64,
    /// Displacement east (m).
    #[cfg_attr(feature = "openapi", schema(minimum = -10.0, maximum = 10.0))]
    pub de_m: f64,
    /// Displacement up (m).
    #[cfg_attr(feature = "openapi", schema(minimum = -10.0, maximum = 10.0))]
    pub du_m: f64,
    /// Direction of travel, clockwise from north (rad, in [-pi, pi]).
    #[cfg_attr(feature = "openapi", schema(schema_with = crate::schema::heading))]
    pub heading_rad: f64,
    /// Where the heading came from.
    pub heading_source: HeadingSource,
    /// The tracker's quality flags (bits of [`StrideFlags`]).
    pub flags: StrideFlags,
    /// How the foot moved: walk, run, crawl, shuffle or stairs. Absent from the strides of
    /// an agent older than the motion class.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gait: Option<Gait>,
}

// the derive (with `remote = "Self"`) writes the field-by-field forms; these take an object
// only and add the checks
impl Serialize for WireStride {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        WireStride::serialize(self, s)
    }
}

impl<'de> crate::de::Derived<'de> for WireStride {
    fn derived<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        WireStride::deserialize(d)
    }
}

impl<'de> Deserialize<'de> for WireStride {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        // a JSON object only (see `crate::de`), then the checks
        let stride = d.deserialize_map(crate::de::ObjectOnly::<WireStride>::default())?;
        stride.validate().map_err(serde::de::Error::custom)?;
        Ok(stride)
    }
}

/// Why a [`WireStride`] is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StrideError {
    /// A number is NaN or infinite.
    #[error("stride {seq}: `{field}` is not a finite number")]
    NotFinite {
        /// The stride's seq.
        seq: u64,
        /// The field.
        field: &'static str,
    },
    /// A displacement is longer than [`MAX_STRIDE_COMPONENT_M`].
    #[error(
        "stride {seq}: `{field}` = {value} m is beyond the {MAX_STRIDE_COMPONENT_M} m a stride can move"
    )]
    TooFar {
        /// The stride's seq.
        seq: u64,
        /// The field.
        field: &'static str,
        /// Its value (m).
        value: f64,
    },
    /// The heading is outside [-pi, pi].
    #[error("stride {seq}: heading_rad = {value} is outside [-pi, pi]")]
    Heading {
        /// The stride's seq.
        seq: u64,
        /// Its value (rad).
        value: f64,
    },
    /// A time is beyond [`MAX_STRIDE_TIME_S`].
    #[error("stride {seq}: {field} = {value} s is outside +-{MAX_STRIDE_TIME_S} s")]
    TimeRange {
        /// The stride's seq.
        seq: u64,
        /// The field.
        field: &'static str,
        /// Its value (s).
        value: f64,
    },
    /// The stride's times go backwards.
    #[error("stride {seq}: times must not decrease (t_start_s <= t_depart_s <= t_end_s)")]
    Times {
        /// The stride's seq.
        seq: u64,
    },
}

impl WireStride {
    /// Horizontal length of the stride (m), computed as the tracker computes it
    /// (`sqrt(dn^2 + de^2)`), so that text outputs agree digit for digit.
    pub fn length_m(&self) -> f64 {
        (self.dn_m * self.dn_m + self.de_m * self.de_m).sqrt()
    }

    /// Whether the stride is a real step, the only thing that shows a responder moving (and
    /// so the only thing that clears a PASS alarm): none of [`NOT_A_STEP`]'s flags, and a
    /// displacement of at least [`MIN_STEP_M`].
    pub fn is_step(&self) -> bool {
        let moved = (self.dn_m * self.dn_m + self.de_m * self.de_m + self.du_m * self.du_m).sqrt();
        self.flags.bits() & NOT_A_STEP.bits() == 0 && moved >= MIN_STEP_M
    }

    /// Every double of the stride with its field's name, in the order of the wire and of
    /// the store's columns.
    pub fn doubles(&self) -> [(&'static str, f64); 7] {
        [
            ("t_start_s", self.t_start_s),
            ("t_depart_s", self.t_depart_s),
            ("t_end_s", self.t_end_s),
            ("dn_m", self.dn_m),
            ("de_m", self.de_m),
            ("du_m", self.du_m),
            ("heading_rad", self.heading_rad),
        ]
    }

    /// Checks the stride's invariants (its seq is one by its type): finite numbers,
    /// displacements within [`MAX_STRIDE_COMPONENT_M`], heading in [-pi, pi], times that do
    /// not decrease, each within [`MAX_STRIDE_TIME_S`]. Deserialising checks them; a stride built in code is checked here.
    pub fn validate(&self) -> Result<(), StrideError> {
        let seq = self.seq.get();
        if let Some((field, _)) = self.doubles().into_iter().find(|(_, v)| !v.is_finite()) {
            return Err(StrideError::NotFinite { seq, field });
        }
        for (field, value) in [
            ("dn_m", self.dn_m),
            ("de_m", self.de_m),
            ("du_m", self.du_m),
        ] {
            if value.abs() > MAX_STRIDE_COMPONENT_M {
                return Err(StrideError::TooFar { seq, field, value });
            }
        }
        if self.heading_rad.abs() > std::f64::consts::PI {
            return Err(StrideError::Heading {
                seq,
                value: self.heading_rad,
            });
        }
        if let Some((field, value)) = self.doubles()[..3]
            .iter()
            .copied()
            .find(|(_, v)| v.abs() > MAX_STRIDE_TIME_S)
        {
            return Err(StrideError::TimeRange { seq, field, value });
        }
        if !(self.t_start_s <= self.t_depart_s && self.t_depart_s <= self.t_end_s) {
            return Err(StrideError::Times { seq });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stride() -> WireStride {
        WireStride {
            seq: Seq::FIRST,
            agent_time_ms: 1_700_000_000_000,
            t_start_s: 1.0,
            t_depart_s: 1.4,
            t_end_s: 2.1,
            dn_m: 1.2,
            de_m: 0.1,
            du_m: 0.0,
            heading_rad: 0.08,
            heading_source: HeadingSource::Gyroscope,
            flags: StrideFlags::NONE,
            gait: Some(Gait::Walk),
        }
    }

    #[test]
    fn a_plausible_stride_passes() {
        assert_eq!(stride().validate(), Ok(()));
    }

    #[test]
    fn a_stride_that_breaks_a_rule_does_not_deserialise() {
        let good = serde_json::to_value(stride()).unwrap();
        let back: WireStride = serde_json::from_value(good.clone()).unwrap();
        assert_eq!(back, stride());
        for (field, value, says) in [
            ("seq", serde_json::json!(0), "seq must be between 1"),
            ("dn_m", serde_json::json!(11.0), "beyond the 10 m"),
            ("heading_rad", serde_json::json!(4.0), "outside [-pi, pi]"),
            ("t_end_s", serde_json::json!(0.5), "times must not decrease"),
        ] {
            let mut bad = good.clone();
            bad[field] = value;
            let e = serde_json::from_value::<WireStride>(bad).unwrap_err();
            assert!(e.to_string().contains(says), "{field}: {e}");
        }
    }

    #[test]
    fn refuses_seq_zero_nan_long_strides_wild_headings_and_backward_times() {
        assert!(matches!(
            WireStride {
                du_m: f64::NAN,
                ..stride()
            }
            .validate(),
            Err(StrideError::NotFinite { field: "du_m", .. })
        ));
        assert!(matches!(
            WireStride {
                dn_m: 11.0,
                ..stride()
            }
            .validate(),
            Err(StrideError::TooFar { .. })
        ));
        assert!(matches!(
            WireStride {
                heading_rad: 4.0,
                ..stride()
            }
            .validate(),
            Err(StrideError::Heading { .. })
        ));
        assert!(matches!(
            WireStride {
                t_end_s: 0.5,
                ..stride()
            }
            .validate(),
            Err(StrideError::Times { .. })
        ));
        for (t_start_s, t_end_s, field) in [(-4.2e9, 1.0, "t_start_s"), (1.0, 1e308, "t_end_s")] {
            let e = WireStride {
                t_start_s,
                t_depart_s: 1.0,
                t_end_s,
                ..stride()
            }
            .validate();
            assert!(
                matches!(e, Err(StrideError::TimeRange { field: f, .. }) if f == field),
                "{e:?}"
            );
        }
        let edge = WireStride {
            t_start_s: -MAX_STRIDE_TIME_S,
            t_depart_s: 0.0,
            t_end_s: MAX_STRIDE_TIME_S,
            ..stride()
        };
        assert_eq!(edge.validate(), Ok(()));
    }

    #[test]
    fn serialises_with_the_documented_field_names() {
        let v = serde_json::to_value(stride()).unwrap();
        assert_eq!(v["heading_source"], "gyroscope");
        assert_eq!(v["flags"], 0);
        assert_eq!(v["dn_m"], 1.2);
        assert_eq!(v["gait"], "walk");
        let back: WireStride = serde_json::from_value(v).unwrap();
        assert_eq!(back, stride());
    }

    #[test]
    fn a_stride_without_a_gait_is_read_as_one_of_unknown_motion() {
        // an outbox written, or a batch sent, by an agent older than the motion class
        let mut v = serde_json::to_value(stride()).unwrap();
        v.as_object_mut().unwrap().remove("gait");
        let back: WireStride = serde_json::from_value(v).unwrap();
        assert_eq!(back.gait, None);
        assert!(serde_json::to_value(back).unwrap().get("gait").is_none());
        // a gait this side does not know is refused, not guessed
        let mut v = serde_json::to_value(stride()).unwrap();
        v["gait"] = "hop".into();
        assert!(serde_json::from_value::<WireStride>(v).is_err());
    }
}
