//! The messages between the Strider agent and the server, and from the server to live-feed
//! clients: plain serde types, so the agent links neither axum nor sqlx.
//!
//! Units are SI: metres, seconds, radians. Times on the wire are either the recording's own
//! clock (`*_s`, seconds, copied from the tracker's strides) or wall clocks in
//! milliseconds since the Unix epoch (`*_ms`): the agent's when it emitted a stride, the
//! server's when it received it.
//!
//! Positions are local North-East-Up metres in the building frame: the session's
//! [`Anchor`] plus the anchor's rotation applied to the running sum of the strides'
//! displacements. Nothing but the displacements is stored; positions are derived.

pub mod de;
mod ids;
mod kinds;
pub mod live;
#[cfg(feature = "openapi")]
pub mod schema;
mod stride;
pub mod track;

pub use ids::{IdError, MAX_RESPONDER_NAME, ResponderName, Seq, SessionId};
pub use kinds::{Gait, HeadingSource, NorthReference, StrideFlags};
pub use live::{LiveMessage, ResponderView};
pub use stride::{
    MAX_SESSION_SPAN_S, MAX_STRIDE_COMPONENT_M, MAX_STRIDE_TIME_S, MIN_STEP_M, NOT_A_STEP,
    StrideError, WireStride,
};

use serde::{Deserialize, Serialize};

/// Longest `client_session` accepted (bytes).
pub const MAX_CLIENT_SESSION: usize = 128;

/// How far above a session's acknowledged seq (`acked_through`) a stride's seq may be:
/// about 14 hours of walking. An agent resends from its outbox what was not acknowledged,
/// so its seqs are never further ahead; a seq beyond would leave a gap that nothing fills.
pub const MAX_SEQ_AHEAD: u64 = 100_000;

/// The latest `agent_started_ms` accepted: 2100-01-01T00:00:00Z. The earliest is 0 (the
/// Unix epoch), where a device without a clock of its own starts counting; the server
/// places strides by its own clock (see `clock_offset_ms`), so any start in between works.
pub const MAX_AGENT_STARTED_MS: i64 = 4_102_444_800_000;

/// `POST /api/v1/sessions`: an agent starts (or resumes) a run of one responder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, remote = "Self")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CreateSession {
    /// The responder this agent tracks; an agent token may only name its own.
    pub responder: ResponderName,
    /// When the agent started (ms since the Unix epoch, agent clock).
    #[cfg_attr(
        feature = "openapi",
        schema(minimum = 0, maximum = 4_102_444_800_000_i64)
    )]
    pub agent_started_ms: i64,
    /// What "north" means in this run's strides.
    pub north: NorthReference,
    /// An id the agent chose for this run, so that a restarted agent resumes the same
    /// session instead of opening a new one, 1 to 128 bytes. Optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(min_length = 1, max_length = 128))]
    pub client_session: Option<String>,
    /// The building entrance (by name) the responder goes in at: the session starts
    /// there. Without one a new session starts where the responder's last one ended (at
    /// the building's origin for a first session). 1 to 64 bytes. Optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(min_length = 1, max_length = 64))]
    pub entrance: Option<String>,
}

impl CreateSession {
    /// Checks what the types do not: `agent_started_ms` in [0, [`MAX_AGENT_STARTED_MS`]]
    /// and `client_session` of 1 to [`MAX_CLIENT_SESSION`] bytes. The error names the field.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(0..=MAX_AGENT_STARTED_MS).contains(&self.agent_started_ms) {
            return Err((
                "agent_started_ms",
                format!(
                    "agent_started_ms must be ms since the Unix epoch from 0 to {MAX_AGENT_STARTED_MS} \
                     (2100-01-01), got {}",
                    self.agent_started_ms
                ),
            ));
        }
        if self
            .client_session
            .as_ref()
            .is_some_and(|c| c.is_empty() || c.len() > MAX_CLIENT_SESSION)
        {
            return Err((
                "client_session",
                format!("client_session must be 1 to {MAX_CLIENT_SESSION} bytes"),
            ));
        }
        Ok(())
    }
}

/// Why an agent closes its session (`POST /api/v1/sessions/{id}/close`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum CloseReason {
    /// The input ended (a walk replayed to its end, a device that said goodbye) and every
    /// stride was acknowledged.
    Done,
    /// The agent was stopped (SIGINT or SIGTERM).
    Stopped,
}

impl CloseReason {
    /// The name stored and sent.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Done => "done",
            Self::Stopped => "stopped",
        }
    }

    /// The reason named `s`.
    pub fn parse(s: &str) -> Option<Self> {
        [Self::Done, Self::Stopped]
            .into_iter()
            .find(|r| r.as_str() == s)
    }
}

// from its name only (serde's derive also takes `{"done": null}`)
impl<'de> Deserialize<'de> for CloseReason {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_str(de::NamedVisitor {
            values: &[(Self::Done, "done"), (Self::Stopped, "stopped")],
            names: &["done", "stopped"],
        })
    }
}

object_only!(
    CreateSession,
    CloseSession,
    StrideBatch,
    Anchor,
    IngestClientMessage
);

/// Body of `POST /api/v1/sessions/{id}/close`: the agent signs off. Its responder is then
/// "signed-off", never "lost".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, remote = "Self")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CloseSession {
    /// Why.
    pub reason: CloseReason,
}

/// The answer to [`CloseSession`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SessionClosed {
    /// The session.
    pub session_id: i64,
    /// When it was closed (ms, server clock); the first close's time when closed again.
    pub closed_ms: i64,
    /// Why (the first close's reason when closed again).
    pub reason: CloseReason,
}

/// Most gap ranges an answer lists: the lowest ones, which an agent resends first; when
/// there are more, `gaps_truncated` is true and the next answers list the next ones as
/// these are filled.
pub const MAX_GAPS_LISTED: usize = 100;

/// The answer to [`CreateSession`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SessionCreated {
    /// The server's id of the session.
    pub session_id: i64,
    /// Whether this was an existing session resumed through `client_session`.
    pub resumed: bool,
    /// Highest seq such that every seq from 1 to it is stored (0: none).
    pub acked_through: u64,
    /// Seq ranges above `acked_through` that are missing, inclusive `[from, to]`, lowest
    /// first, at most [`MAX_GAPS_LISTED`].
    pub gaps: Vec<[u64; 2]>,
    /// Whether there are more gaps above the last one listed.
    pub gaps_truncated: bool,
}

/// `POST /api/v1/sessions/{id}/strides`: a batch of strides; empty is a heartbeat.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, remote = "Self")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[cfg_attr(feature = "openapi", schema(example = json!({"strides": [{
    "seq": 21, "agent_time_ms": 1_766_563_200_000_i64,
    "t_start_s": 23.1, "t_depart_s": 23.5, "t_end_s": 24.2,
    "dn_m": 1.2, "de_m": 0.1, "du_m": -0.0, "heading_rad": 0.08,
    "heading_source": "magnetometer", "flags": 0, "gait": "walk"
}]})))]
pub struct StrideBatch {
    /// The strides, in any order.
    pub strides: Vec<WireStride>,
}

/// The answer to a [`StrideBatch`], sent only once the batch is committed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct IngestAck {
    /// Highest seq such that every seq from 1 to it is stored (0: none).
    pub acked_through: u64,
    /// Seq ranges above `acked_through` that are missing, inclusive `[from, to]`, lowest
    /// first, at most [`MAX_GAPS_LISTED`].
    pub gaps: Vec<[u64; 2]>,
    /// Whether there are more gaps above the last one listed.
    pub gaps_truncated: bool,
    /// Strides of this batch that were already stored with the same payload.
    pub duplicates: u64,
    /// Strides of this batch newly stored.
    pub stored: u64,
    /// The server's clock when it committed (ms since the Unix epoch).
    pub server_time_ms: i64,
}

/// Where a session starts in the building frame and how its frame is turned.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, remote = "Self")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Anchor {
    /// Northing of the standing start (m).
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(minimum = -100_000.0, maximum = 100_000.0))]
    pub north_m: f64,
    /// Easting of the standing start (m).
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(minimum = -100_000.0, maximum = 100_000.0))]
    pub east_m: f64,
    /// Height of the standing start (m).
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(minimum = -1_000.0, maximum = 1_000.0))]
    pub up_m: f64,
    /// Rotation of the track about the up axis, clockwise seen from above (degrees): 90
    /// turns a stride to the track's north into one to the building's east.
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(minimum = -360.0, maximum = 360.0))]
    pub rotation_deg: f64,
    /// Floor of the standing start.
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(minimum = -20, maximum = 200))]
    pub floor: i32,
    /// Latitude of the standing start (degrees, WGS84), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(minimum = -89.9, maximum = 89.9))]
    pub lat: Option<f64>,
    /// Longitude of the standing start (degrees, WGS84), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(minimum = -180.0, maximum = 180.0))]
    pub lon: Option<f64>,
}

impl Default for Anchor {
    fn default() -> Self {
        Self {
            north_m: 0.0,
            east_m: 0.0,
            up_m: 0.0,
            rotation_deg: 0.0,
            floor: 0,
            lat: None,
            lon: None,
        }
    }
}

/// Why an [`Anchor`] is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnchorError {
    /// A field is not a finite number or is out of range.
    #[error("anchor field `{field}` must be {expected}")]
    Field {
        /// The field's name.
        field: &'static str,
        /// What it must be.
        expected: &'static str,
    },
}

/// Anchor floors accepted: two hundred storeys up and twenty down.
pub const ANCHOR_FLOORS: std::ops::RangeInclusive<i32> = -20..=200;

/// Largest |`up_m`| of an anchor (m): the tallest buildings are under 1 km.
pub const MAX_ANCHOR_UP_M: f64 = 1_000.0;

/// Largest |latitude| of a geographic anchor (degrees): positions are placed on a tangent
/// plane at the anchor whose east-west scale is the cosine of its latitude, which vanishes
/// at a pole (a metre east of 90 N is no longitude at all).
pub const MAX_ANCHOR_LAT_DEG: f64 = 89.9;

impl Anchor {
    /// Checks that every number is finite and in range (|north|, |east| <= 100 km, |up| <=
    /// 1 km ([`MAX_ANCHOR_UP_M`]), floor in [`ANCHOR_FLOORS`], |rotation| <= 360 degrees,
    /// latitude in [-89.9, 89.9] (see [`MAX_ANCHOR_LAT_DEG`]), longitude in [-180, 180],
    /// both or neither).
    pub fn validate(&self) -> Result<(), AnchorError> {
        let field = |field, expected| Err(AnchorError::Field { field, expected });
        for (name, v) in [("north_m", self.north_m), ("east_m", self.east_m)] {
            if !v.is_finite() || v.abs() > 100_000.0 {
                return field(name, "a finite number of metres within 100 km");
            }
        }
        if !self.up_m.is_finite() || self.up_m.abs() > MAX_ANCHOR_UP_M {
            return field("up_m", "a finite number of metres within 1 km");
        }
        if !ANCHOR_FLOORS.contains(&self.floor) {
            return field("floor", "a storey from -20 to 200");
        }
        if !self.rotation_deg.is_finite() || self.rotation_deg.abs() > 360.0 {
            return field("rotation_deg", "a finite number of degrees in [-360, 360]");
        }
        match (self.lat, self.lon) {
            (None, None) => Ok(()),
            (Some(lat), Some(lon)) => {
                if !lat.is_finite() || lat.abs() > MAX_ANCHOR_LAT_DEG {
                    field("lat", "degrees in [-89.9, 89.9] (no anchor at a pole)")
                } else if !lon.is_finite() || lon.abs() > 180.0 {
                    field("lon", "degrees in [-180, 180]")
                } else {
                    Ok(())
                }
            }
            _ => field("lat", "given together with lon"),
        }
    }

    /// The anchor's rotation (rad, clockwise seen from above).
    pub fn rotation_rad(&self) -> f64 {
        self.rotation_deg.to_radians()
    }
}

/// The JSON body of every error answer.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ErrorBody {
    /// A stable machine-readable code, such as `conflicting-duplicate`.
    pub error: String,
    /// What went wrong, for a person.
    pub message: String,
}

/// Messages an agent sends on the ingest WebSocket (`/api/v1/sessions/{id}/ingest`).
/// Unknown fields are refused, as in the HTTP route's [`StrideBatch`] (serde applies the
/// enum's `deny_unknown_fields` to each variant's fields, after the `type` tag is taken).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(
    tag = "type",
    rename_all = "kebab-case",
    deny_unknown_fields,
    remote = "Self"
)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum IngestClientMessage {
    /// A batch of strides (empty: a heartbeat), answered by an `ack` or an `error`.
    Strides {
        /// The strides.
        strides: Vec<WireStride>,
    },
}

/// Messages the server sends on the ingest WebSocket.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum IngestServerMessage {
    /// The batch was committed.
    Ack(IngestAck),
    /// The batch was refused; nothing of it was stored.
    Error {
        /// The HTTP status the same batch would have had.
        status: u16,
        /// The error.
        #[serde(flatten)]
        body: ErrorBody,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_start_must_be_between_the_epoch_and_2100_and_anchors_in_a_building() {
        let mut c = CreateSession {
            responder: "ana".parse().expect("a name"),
            agent_started_ms: 0,
            north: NorthReference::True,
            client_session: None,
            entrance: None,
        };
        assert!(c.validate().is_ok());
        c.agent_started_ms = MAX_AGENT_STARTED_MS;
        assert!(c.validate().is_ok());
        for bad in [-1, i64::MIN, MAX_AGENT_STARTED_MS + 1, i64::MAX] {
            c.agent_started_ms = bad;
            assert_eq!(c.validate().map_err(|e| e.0), Err("agent_started_ms"));
        }
        c.agent_started_ms = 1;
        c.client_session = Some(String::new());
        assert_eq!(c.validate().map_err(|e| e.0), Err("client_session"));
        let field = |a: Anchor| match a.validate() {
            Err(AnchorError::Field { field, .. }) => Some(field),
            Ok(()) => None,
        };
        let a = Anchor::default();
        assert_eq!(
            field(Anchor {
                floor: 200,
                up_m: -1_000.0,
                ..a
            }),
            None
        );
        assert_eq!(field(Anchor { floor: 201, ..a }), Some("floor"));
        assert_eq!(
            field(Anchor {
                floor: i32::MIN,
                ..a
            }),
            Some("floor")
        );
        assert_eq!(field(Anchor { up_m: 1_000.5, ..a }), Some("up_m"));
    }

    #[test]
    fn north_reference_uses_the_documented_names() {
        let s: CreateSession = serde_json::from_str(
            r#"{"responder":"ana","agent_started_ms":1,"north":"initial-heading"}"#,
        )
        .unwrap();
        assert_eq!(s.north, NorthReference::InitialHeading);
        assert_eq!(s.client_session, None);
        let s: CreateSession =
            serde_json::from_str(r#"{"responder":"ana","agent_started_ms":1,"north":"true"}"#)
                .unwrap();
        assert_eq!(s.north, NorthReference::True);
    }

    #[test]
    fn anchors_need_both_coordinates_and_finite_offsets() {
        let ok = Anchor {
            lat: Some(48.0),
            lon: Some(11.0),
            ..Anchor::default()
        };
        assert!(ok.validate().is_ok());
        assert!(
            Anchor {
                lat: Some(48.0),
                ..Anchor::default()
            }
            .validate()
            .is_err()
        );
        assert!(
            Anchor {
                north_m: f64::INFINITY,
                ..Anchor::default()
            }
            .validate()
            .is_err()
        );
        assert!(
            Anchor {
                rotation_deg: 720.0,
                ..Anchor::default()
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn anchors_stay_off_the_poles() {
        let at = |lat, lon| Anchor {
            lat: Some(lat),
            lon: Some(lon),
            ..Anchor::default()
        };
        for (lat, lon) in [(89.9, 180.0), (-89.9, -180.0), (0.0, 0.0)] {
            assert!(at(lat, lon).validate().is_ok(), "{lat} {lon}");
        }
        for (lat, lon) in [
            (90.0, 0.0),
            (-90.0, 0.0),
            (89.95, 0.0),
            (0.0, 180.5),
            (f64::NAN, 0.0),
        ] {
            assert!(at(lat, lon).validate().is_err(), "{lat} {lon}");
        }
    }

    #[test]
    fn ingest_socket_messages_refuse_unknown_fields_like_the_http_batch() {
        let ok: IngestClientMessage =
            serde_json::from_str(r#"{"type":"strides","strides":[]}"#).expect("a heartbeat");
        assert_eq!(ok, IngestClientMessage::Strides { strides: vec![] });
        let typo = r#"{"type":"strides","strides":[],"stride":[]}"#;
        let e = serde_json::from_str::<IngestClientMessage>(typo).expect_err("`stride` is unknown");
        assert!(e.is_data() && e.to_string().contains("stride"), "{e}");
        assert!(serde_json::from_str::<StrideBatch>(r#"{"strides":[],"stride":[]}"#).is_err());
        assert!(serde_json::from_str::<IngestClientMessage>(r#"{"type":"nope"}"#).is_err());
    }

    #[test]
    fn ingest_socket_errors_flatten_their_body() {
        let m = IngestServerMessage::Error {
            status: 409,
            body: ErrorBody {
                error: "conflicting-duplicate".into(),
                message: "m".into(),
            },
        };
        let v = serde_json::to_value(&m).unwrap();
        assert_eq!(v["type"], "error");
        assert_eq!(v["status"], 409);
        assert_eq!(v["error"], "conflicting-duplicate");
    }
}
