//! What commanders read: responders with their position and status, and the live feed's
//! messages (`GET /api/v1/live`).

use crate::{Anchor, Gait};
use serde::{Deserialize, Serialize};

/// Whether the server hears from a responder's agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum Connectivity {
    /// Heard from within the stale timeout (default 5 s).
    Live,
    /// Silent for longer than the stale timeout.
    Stale,
    /// Silent for longer than the lost timeout (default 30 s) without signing off: lost
    /// contact, an alarm of its own.
    Lost,
    /// The agent closed its session (its walk ended, or it was stopped): silent on
    /// purpose, no alarm.
    SignedOff,
}

/// The PASS (NFPA 1982) motion state of a responder in contact.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum Motion {
    /// A stride came within the pre-alert time (default 20 s).
    Moving,
    /// No stride for the pre-alert time while in contact.
    PreAlert,
    /// No stride for the alarm time (default 30 s) while in contact.
    Alarm,
}

/// A position in the building frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Position {
    /// Northing (m).
    pub north_m: f64,
    /// Easting (m).
    pub east_m: f64,
    /// Height (m).
    pub up_m: f64,
    /// Floor: the anchor's floor plus the height over the anchor in storeys, rounded.
    pub floor: i32,
}

/// One responder as `GET /api/v1/responders` and the live feed's snapshot show it.
///
/// `status` is the connectivity as a plain string (`"live"`, `"stale"`, `"lost"`), so that
/// `element.status` is enough for a simple check; the PASS state is in `motion`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ResponderView {
    /// The responder's name.
    pub name: String,
    /// Connectivity: live, stale or lost.
    pub status: Connectivity,
    /// PASS motion state: moving, pre-alert or alarm.
    pub motion: Motion,
    /// Whether the current pre-alert or alarm was acknowledged by a commander.
    pub alarm_acknowledged: bool,
    /// The lost-contact alarm: the agent went silent past the lost time without signing
    /// off, and has not been heard from since.
    #[serde(default)]
    pub lost_contact: bool,
    /// Whether a commander acknowledged the lost-contact alarm.
    #[serde(default)]
    pub lost_contact_acknowledged: bool,
    /// Current position: after the last stored stride, or the anchor before any.
    pub position: Position,
    /// The current (latest) session.
    pub session_id: i64,
    /// Last request from the agent, heartbeats included (ms since the Unix epoch, server
    /// clock).
    pub last_contact_ms: i64,
    /// When the last stride was received (ms, server clock); `None` before any.
    pub last_stride_ms: Option<i64>,
    /// Horizontal distance walked in this session (m).
    pub distance_m: f64,
    /// Strides stored in this session.
    pub strides: u64,
    /// How the responder moves now: the motion class of the latest stride (walk, run,
    /// crawl, shuffle, stairs); `None` before any, or from an agent that does not say.
    pub gait: Option<Gait>,
    /// Highest seq stored in this session (0: none).
    pub last_seq: u64,
    /// The session's anchor.
    pub anchor: Anchor,
}

/// What an alarm event is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum AlarmKind {
    /// No step for the pre-alert time.
    PreAlert,
    /// No step for the alarm time.
    Alarm,
    /// A commander acknowledged the pre-alert or alarm.
    Ack,
    /// The responder stepped again.
    Clear,
    /// The agent went silent past the lost time without signing off.
    LostContact,
    /// A commander acknowledged the lost contact.
    ContactAck,
    /// The agent was heard from again after lost contact.
    ContactRestored,
    /// The agent closed its session.
    SignedOff,
}

impl AlarmKind {
    /// The name stored in the events table and sent on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::PreAlert => "pre-alert",
            Self::Alarm => "alarm",
            Self::Ack => "ack",
            Self::Clear => "clear",
            Self::LostContact => "lost-contact",
            Self::ContactAck => "contact-ack",
            Self::ContactRestored => "contact-restored",
            Self::SignedOff => "signed-off",
        }
    }

    /// Every kind.
    pub const ALL: [Self; 8] = [
        Self::PreAlert,
        Self::Alarm,
        Self::Ack,
        Self::Clear,
        Self::LostContact,
        Self::ContactAck,
        Self::ContactRestored,
        Self::SignedOff,
    ];

    /// The kind named `s`.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.as_str() == s)
    }

    /// Whether the event is about contact (lost, acknowledged, restored, signed off)
    /// rather than PASS motion.
    pub fn is_contact(self) -> bool {
        matches!(
            self,
            Self::LostContact | Self::ContactAck | Self::ContactRestored | Self::SignedOff
        )
    }
}

/// A stored alarm event (`GET /api/v1/events`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Event {
    /// The event's id, increasing.
    pub id: i64,
    /// The responder.
    pub responder: String,
    /// The session it happened in.
    pub session_id: i64,
    /// What happened.
    pub kind: AlarmKind,
    /// When (ms since the Unix epoch, server clock).
    pub at_ms: i64,
}

/// A message of the live feed. Every message carries the feed's `seq`, increasing by one
/// per delta; a snapshot carries the seq of the last delta it includes. A restarted server
/// counts on from above every seq it sent before, so a resumed `since` is never mistaken
/// for a seq of the new process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case")]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum LiveMessage {
    /// Every responder as it is now. Sent first, and again whenever a client lagged or
    /// asked to resume from a seq the server no longer holds.
    Snapshot {
        /// Seq of the last delta included.
        seq: u64,
        /// The responders.
        responders: Vec<ResponderView>,
    },
    /// A responder started a new session (or appeared for the first time).
    Session {
        /// Feed seq.
        seq: u64,
        /// The responder as it now is.
        responder: ResponderView,
    },
    /// A stride was stored: the responder's new position.
    Position {
        /// Feed seq.
        seq: u64,
        /// The responder.
        responder: String,
        /// The session.
        session_id: i64,
        /// The stride's seq in its session.
        stride_seq: u64,
        /// The stride's time (s, recording clock): the start of the arrival stance.
        t_s: f64,
        /// The position after the stride.
        position: Position,
        /// How the foot moved over the stride, when the agent says.
        gait: Option<Gait>,
        /// When the stride was received (ms, server clock).
        received_ms: i64,
    },
    /// A responder's connectivity, motion or contact alarm state changed.
    Status {
        /// Feed seq.
        seq: u64,
        /// The responder.
        responder: String,
        /// Connectivity.
        status: Connectivity,
        /// Motion state.
        motion: Motion,
        /// Whether the alarm is acknowledged.
        alarm_acknowledged: bool,
        /// Whether the lost-contact alarm is raised.
        lost_contact: bool,
        /// Whether it is acknowledged.
        lost_contact_acknowledged: bool,
    },
    /// A PASS event was stored.
    Alarm {
        /// Feed seq.
        seq: u64,
        /// The event.
        event: Event,
    },
    /// A session's anchor changed; its whole history moved.
    Anchor {
        /// Feed seq.
        seq: u64,
        /// The responder.
        responder: String,
        /// The session.
        session_id: i64,
        /// The new anchor.
        anchor: Anchor,
        /// The responder's position under the new anchor.
        position: Position,
    },
    /// The building changed (a plan, its placement, an entrance, the storey height or its
    /// place on the earth): fetch `GET /api/v1/building` again.
    Building {
        /// Feed seq.
        seq: u64,
    },
}

impl LiveMessage {
    /// The message's feed seq.
    pub fn seq(&self) -> u64 {
        match self {
            Self::Snapshot { seq, .. }
            | Self::Session { seq, .. }
            | Self::Position { seq, .. }
            | Self::Status { seq, .. }
            | Self::Alarm { seq, .. }
            | Self::Anchor { seq, .. }
            | Self::Building { seq } => *seq,
        }
    }
}
