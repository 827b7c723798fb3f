//! The live hub: each responder's current session, position and status in memory, and the
//! live feed (a broadcast channel plus a bounded ring of recent deltas for `?since=`).
//!
//! Every change arrives here after it was committed (from the writer) or, for
//! connectivity, from the status ticker; each is given the next feed seq and broadcast
//! while the lock is held, so a snapshot taken under the same lock together with a fresh
//! subscription sees every delta exactly once. The lock is never held across `.await`.

use crate::config::Timings;
use crate::positions::Projector;
use crate::store::{SessionRow, StoredStride, Sums};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use strider_protocol::live::{AlarmKind, Connectivity, Event, Motion};
use strider_protocol::{Anchor, Gait, LiveMessage, ResponderView};
use tokio::sync::broadcast;

/// A subscription to the live feed.
pub type Subscription = broadcast::Receiver<Arc<LiveMessage>>;

/// One responder's live state: its latest session, summed up, and the alarms that belong
/// to the responder across its sessions.
#[derive(Debug, Clone)]
struct Live {
    session_id: i64,
    anchor: Anchor,
    /// Running sum of the stored displacements, north, east, up (m), before the anchor.
    sum: [f64; 3],
    strides: u64,
    distance_m: f64,
    last_seq: u64,
    last_contact_ms: i64,
    last_stride_ms: Option<i64>,
    /// The latest stride's motion class, and its seq.
    gait: Option<(u64, Gait)>,
    connectivity: Connectivity,
    /// The agent closed the session.
    closed: bool,
    alarms: Alarms,
    /// The responder's latest step, in any session (ms, server clock).
    last_step_ms: Option<i64>,
    /// Still time counts from here when there is no later step: the responder's first
    /// session's start, or the start of the first session after one its agent closed.
    /// A session that ended without a word (an agent killed and restarted) changes nothing:
    /// a restart is no step.
    still_from_ms: i64,
    /// A motion event is on its way to the database.
    pending: bool,
    /// A commander's acknowledgement is on its way to the database.
    ack_pending: bool,
    /// A lost-contact or contact-restored event is on its way to the database.
    contact_pending: bool,
    /// A commander's acknowledgement of lost contact is on its way to the database.
    contact_ack_pending: bool,
}

impl Live {
    fn new(row: &SessionRow, alarms: Alarms) -> Self {
        Self {
            session_id: row.id,
            anchor: row.anchor,
            sum: [0.0; 3],
            strides: 0,
            distance_m: 0.0,
            last_seq: 0,
            last_contact_ms: row.last_contact_ms,
            last_stride_ms: None,
            gait: None,
            connectivity: if row.closed_ms.is_some() {
                Connectivity::SignedOff
            } else {
                Connectivity::Live
            },
            closed: row.closed_ms.is_some(),
            alarms,
            last_step_ms: None,
            still_from_ms: row.created_ms,
            pending: false,
            ack_pending: false,
            contact_pending: false,
            contact_ack_pending: false,
        }
    }

    /// Since when the responder has not stepped, for PASS.
    fn still_since_ms(&self) -> i64 {
        self.last_step_ms
            .map_or(self.still_from_ms, |t| t.max(self.still_from_ms))
    }

    fn add(&mut self, s: &StoredStride) {
        if let Some(t) = s.step_ms {
            self.last_step_ms = Some(self.last_step_ms.map_or(t, |l| l.max(t)));
        }
        let w = &s.stride;
        self.sum[0] += w.dn_m;
        self.sum[1] += w.de_m;
        self.sum[2] += w.du_m;
        self.strides += 1;
        self.distance_m += w.length_m();
        self.last_seq = self.last_seq.max(w.seq.get());
        if let Some(g) = w.gait
            && self.gait.is_none_or(|(seq, _)| w.seq.get() >= seq)
        {
            self.gait = Some((w.seq.get(), g));
        }
        self.last_stride_ms = Some(
            self.last_stride_ms
                .map_or(s.received_ms, |t| t.max(s.received_ms)),
        );
    }
}

/// A responder's PASS state: its motion and whether a commander acknowledged it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PassState {
    /// The motion state.
    pub motion: Motion,
    /// Whether the current pre-alert or alarm was acknowledged.
    pub acknowledged: bool,
}

impl Default for PassState {
    fn default() -> Self {
        Self {
            motion: Motion::Moving,
            acknowledged: false,
        }
    }
}

impl PassState {
    /// The state after a stored event of `kind`: a pre-alert, alarm or clear sets the
    /// motion and needs a new acknowledgement; an ack counts only while there is a
    /// pre-alert or alarm to acknowledge; contact events change nothing here.
    pub fn after(self, kind: AlarmKind) -> Self {
        let motion = match kind {
            AlarmKind::LostContact
            | AlarmKind::ContactAck
            | AlarmKind::ContactRestored
            | AlarmKind::SignedOff => return self,
            AlarmKind::Ack => {
                return Self {
                    acknowledged: self.acknowledged || self.motion != Motion::Moving,
                    ..self
                };
            }
            AlarmKind::PreAlert => Motion::PreAlert,
            AlarmKind::Alarm => Motion::Alarm,
            AlarmKind::Clear => Motion::Moving,
        };
        Self {
            motion,
            acknowledged: false,
        }
    }

    /// The state stored events leave a session in, replayed oldest first from `Moving`.
    pub fn replay(kinds: impl IntoIterator<Item = AlarmKind>) -> Self {
        kinds.into_iter().fold(Self::default(), Self::after)
    }
}

/// A responder's lost-contact alarm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ContactState {
    /// Raised: the agent went silent past the lost time without signing off.
    pub lost: bool,
    /// A commander acknowledged it.
    pub acknowledged: bool,
}

/// Both alarms of a responder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Alarms {
    /// PASS.
    pub pass: PassState,
    /// Lost contact.
    pub contact: ContactState,
}

impl Alarms {
    /// The alarms after a stored event of `kind`.
    pub fn after(self, kind: AlarmKind) -> Self {
        let contact = match kind {
            AlarmKind::LostContact => ContactState {
                lost: true,
                acknowledged: false,
            },
            AlarmKind::ContactAck => ContactState {
                acknowledged: self.contact.acknowledged || self.contact.lost,
                ..self.contact
            },
            AlarmKind::ContactRestored => ContactState::default(),
            _ => self.contact,
        };
        Self {
            pass: self.pass.after(kind),
            contact,
        }
    }

    /// The alarms a responder's stored events leave, replayed oldest first.
    pub fn replay(kinds: impl IntoIterator<Item = AlarmKind>) -> Self {
        kinds.into_iter().fold(Self::default(), Self::after)
    }
}

/// What [`Hub::load`] takes for one responder: its latest session with the running sums
/// at its `acked_through` and the strides stored above it, the alarms its events left, its
/// latest step in any session, and where its still time counts from. Nothing in it grows
/// with the session's length.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The latest session.
    pub row: SessionRow,
    /// The running sums of its strides through `acked_through`.
    pub sums: Sums,
    /// Its strides above `acked_through` (above a gap), in seq order.
    pub above: Vec<StoredStride>,
    /// The alarms.
    pub alarms: Alarms,
    /// The latest step, in any session (ms, server clock).
    pub last_step_ms: Option<i64>,
    /// Still time counts from here when there is no later step (see `Live`).
    pub still_from_ms: i64,
}

/// The answer to [`Hub::claim_ack`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AckClaim {
    /// No responder of that name has a session.
    NoResponder,
    /// Moving, already acknowledged, or an acknowledgement is being stored.
    NothingToAcknowledge,
    /// This caller stores the acknowledgement, in the responder's current session.
    Claimed {
        /// The current session.
        session_id: i64,
    },
}

/// A PASS transition the ticker decided and the writer must store.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MotionChange {
    /// The responder.
    pub responder: String,
    /// Its current session.
    pub session_id: i64,
    /// The event.
    pub kind: AlarmKind,
    /// When (ms, server clock).
    pub at_ms: i64,
}

#[derive(Debug, Default)]
struct Inner {
    seq: u64,
    ring: VecDeque<Arc<LiveMessage>>,
    responders: BTreeMap<String, Live>,
    owners: HashMap<i64, String>,
}

impl Inner {
    /// The responder owning session `id` and its live state, if `id` is its latest
    /// session (only the latest session is published live).
    fn latest_session(&mut self, id: i64) -> Option<(String, &mut Live)> {
        let name = self.owners.get(&id)?.clone();
        let live = self.responders.get_mut(&name)?;
        (live.session_id == id).then_some((name, live))
    }
}

/// The live hub; share it behind an `Arc`.
#[derive(Debug)]
pub struct Hub {
    inner: Mutex<Inner>,
    tx: broadcast::Sender<Arc<LiveMessage>>,
    /// The storey height in force (f64 bits): the commander may change it.
    storey_height_m: std::sync::atomic::AtomicU64,
    ring_capacity: usize,
}

/// Connectivity after `silent_ms` without contact.
pub fn connectivity(silent_ms: i64, t: &Timings) -> Connectivity {
    if silent_ms >= millis(t.lost) {
        Connectivity::Lost
    } else if silent_ms >= millis(t.stale) {
        Connectivity::Stale
    } else {
        Connectivity::Live
    }
}

/// PASS motion state after `still_ms` in contact without a stride.
pub fn motion(still_ms: i64, t: &Timings) -> Motion {
    if still_ms >= millis(t.alarm) {
        Motion::Alarm
    } else if still_ms >= millis(t.pre_alert) {
        Motion::PreAlert
    } else {
        Motion::Moving
    }
}

/// Feed seqs a process may use per millisecond of its start time: see [`feed_base`].
pub const FEED_SEQS_PER_MS: u64 = 1000;

/// The feed seq a process started at `start_ms` (ms since the Unix epoch) counts from:
/// `start_ms * 1000`. Every seq of a later process then exceeds every seq of an earlier
/// one (as long as the earlier one published fewer than 1000 deltas per millisecond of its
/// life and the clock did not go back), so a client resuming with a `since` from an earlier
/// process holds a seq below everything the new one has and gets a snapshot, never a replay
/// of unrelated deltas. The seqs stay below 2^53, exact in JavaScript, until the year 2255.
pub fn feed_base(start_ms: i64) -> u64 {
    u64::try_from(start_ms)
        .unwrap_or(0)
        .saturating_mul(FEED_SEQS_PER_MS)
}

fn millis(d: std::time::Duration) -> i64 {
    i64::try_from(d.as_millis()).unwrap_or(i64::MAX)
}

impl Hub {
    /// An empty hub: floors every `storey_height_m`, a broadcast channel of `buffer`
    /// messages and a replay ring of `ring_capacity` deltas.
    pub fn new(storey_height_m: f64, buffer: usize, ring_capacity: usize) -> Self {
        let (tx, _) = broadcast::channel(buffer.max(1));
        Self {
            inner: Mutex::default(),
            tx,
            storey_height_m: std::sync::atomic::AtomicU64::new(storey_height_m.to_bits()),
            ring_capacity: ring_capacity.max(1),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn projector(&self, anchor: Anchor) -> Projector {
        Projector::new(anchor, self.storey_height_m())
    }

    /// The storey height in force (m).
    pub fn storey_height_m(&self) -> f64 {
        f64::from_bits(
            self.storey_height_m
                .load(std::sync::atomic::Ordering::Relaxed),
        )
    }

    /// A commander set the storey height: every latest session's floors are counted anew,
    /// and published as an anchor change (the whole history may change floors).
    pub fn set_storey_height(&self, storey_height_m: f64) {
        let before = self.storey_height_m.swap(
            storey_height_m.to_bits(),
            std::sync::atomic::Ordering::Relaxed,
        );
        if f64::from_bits(before) == storey_height_m {
            return;
        }
        let mut inner = self.lock();
        let latest: Vec<(String, i64, Anchor, [f64; 3])> = inner
            .responders
            .iter()
            .map(|(name, l)| (name.clone(), l.session_id, l.anchor, l.sum))
            .collect();
        for (responder, session_id, anchor, sum) in latest {
            let position = self.projector(anchor).position(sum);
            self.publish(&mut inner, |seq| LiveMessage::Anchor {
                seq,
                responder,
                session_id,
                anchor,
                position,
            });
        }
    }

    /// The building (plans, entrances, place on the earth) changed: dashboards fetch it.
    pub fn building_changed(&self) {
        let mut inner = self.lock();
        self.publish(&mut inner, |seq| LiveMessage::Building { seq });
    }

    fn publish(&self, inner: &mut Inner, make: impl FnOnce(u64) -> LiveMessage) {
        inner.seq += 1;
        let msg = Arc::new(make(inner.seq));
        if inner.ring.len() == self.ring_capacity {
            inner.ring.pop_front();
        }
        inner.ring.push_back(Arc::clone(&msg));
        // no subscriber is not an error
        let _ = self.tx.send(msg);
    }

    fn view(&self, name: &str, l: &Live) -> ResponderView {
        ResponderView {
            name: name.to_owned(),
            status: l.connectivity,
            motion: l.alarms.pass.motion,
            alarm_acknowledged: l.alarms.pass.acknowledged,
            lost_contact: l.alarms.contact.lost,
            lost_contact_acknowledged: l.alarms.contact.acknowledged,
            position: self.projector(l.anchor).position(l.sum),
            session_id: l.session_id,
            last_contact_ms: l.last_contact_ms,
            last_stride_ms: l.last_stride_ms,
            distance_m: l.distance_m,
            strides: l.strides,
            gait: l.gait.map(|(_, g)| g),
            last_seq: l.last_seq,
            anchor: l.anchor,
        }
    }

    /// Fills the hub at startup: every session's owner, and each responder's latest
    /// session with its strides and the PASS state its stored events left it in (an alarm
    /// raised before a restart is still an alarm after it, acknowledged or not).
    /// Connectivity starts from the stored last contact, and the feed's seq from
    /// [`feed_base`]`(now_ms)`, above every seq an earlier process sent.
    pub fn load(&self, owners: Vec<(i64, String)>, latest: Vec<Loaded>, now_ms: i64, t: &Timings) {
        let mut inner = self.lock();
        inner.seq = inner.seq.max(feed_base(now_ms));
        inner.owners.extend(owners);
        for l in latest {
            let mut live = Live::new(&l.row, l.alarms);
            live.sum = l.sums.position();
            live.distance_m = l.sums.distance_m;
            live.strides = l.row.acked_through;
            live.last_seq = l.row.acked_through;
            live.last_stride_ms = l.row.last_stride_ms;
            live.gait = l.row.gait;
            l.above.iter().for_each(|s| live.add(s));
            live.last_step_ms = live.last_step_ms.max(l.last_step_ms);
            live.still_from_ms = l.still_from_ms;
            if !live.closed {
                live.connectivity = connectivity(now_ms - live.last_contact_ms, t);
            }
            inner.responders.insert(l.row.responder.clone(), live);
        }
    }

    /// The responder owning session `id`.
    pub fn owner(&self, session_id: i64) -> Option<String> {
        self.lock().owners.get(&session_id).cloned()
    }

    /// Notes contact from `responder`'s agent at `now_ms`.
    pub fn touch(&self, responder: &str, now_ms: i64) {
        if let Some(l) = self.lock().responders.get_mut(responder) {
            l.last_contact_ms = l.last_contact_ms.max(now_ms);
        }
    }

    /// A session was committed (new, or resumed through its client id).
    ///
    /// The responder's alarms and latest step carry over from its previous session: a new
    /// session (an agent restarted) neither clears a PASS alarm nor restarts its count.
    /// Only a session after one its agent closed counts still time from its own start.
    pub fn session_opened(&self, row: &SessionRow, strides: &[StoredStride]) {
        let mut inner = self.lock();
        inner.owners.insert(row.id, row.responder.clone());
        let previous = inner.responders.get(&row.responder).cloned();
        if let Some(prev) = &previous
            && prev.session_id >= row.id
        {
            if prev.session_id == row.id && prev.closed && row.closed_ms.is_none() {
                // its agent is back on the session it closed
                self.reopened(&mut inner, &row.responder);
            }
            return;
        }
        let mut live = Live::new(row, Alarms::default());
        if let Some(prev) = previous {
            live.alarms = prev.alarms;
            live.last_step_ms = prev.last_step_ms;
            live.still_from_ms = if prev.closed {
                row.created_ms
            } else {
                prev.still_from_ms
            };
            live.pending = prev.pending;
            live.ack_pending = prev.ack_pending;
            live.contact_pending = prev.contact_pending;
            live.contact_ack_pending = prev.contact_ack_pending;
        }
        strides.iter().for_each(|s| live.add(s));
        let view = self.view(&row.responder, &live);
        inner.responders.insert(row.responder.clone(), live);
        self.publish(&mut inner, |seq| LiveMessage::Session {
            seq,
            responder: view,
        });
    }

    fn reopened(&self, inner: &mut Inner, name: &str) {
        let Some(live) = inner.responders.get_mut(name) else {
            return;
        };
        live.closed = false;
        live.connectivity = Connectivity::Live;
        let status = Self::status(name, live);
        self.publish(inner, status);
    }

    /// The status message of `live` (its feed seq given later).
    fn status(name: &str, live: &Live) -> impl FnOnce(u64) -> LiveMessage + use<> {
        let (status, a) = (live.connectivity, live.alarms);
        let responder = name.to_owned();
        move |seq| LiveMessage::Status {
            seq,
            responder,
            status,
            motion: a.pass.motion,
            alarm_acknowledged: a.pass.acknowledged,
            lost_contact: a.contact.lost,
            lost_contact_acknowledged: a.contact.acknowledged,
        }
    }

    /// Session `id` was closed by its agent (`event`: the signed-off event stored, `None`
    /// when it was closed already).
    pub fn session_closed(&self, session_id: i64, event: Option<Event>) {
        let mut inner = self.lock();
        let Some(event) = event else {
            return;
        };
        let Some((name, live)) = inner.latest_session(session_id) else {
            return;
        };
        live.closed = true;
        live.connectivity = Connectivity::SignedOff;
        let status = Self::status(&name, live);
        self.publish(&mut inner, |seq| LiveMessage::Alarm { seq, event });
        self.publish(&mut inner, status);
    }

    /// Strides of session `id` were committed: publish the new positions, in seq order.
    pub fn strides_stored(&self, session_id: i64, strides: &[StoredStride]) {
        let mut inner = self.lock();
        let Some((name, live)) = inner.latest_session(session_id) else {
            return;
        };
        let projector = self.projector(live.anchor);
        let mut points = Vec::with_capacity(strides.len());
        for s in strides {
            live.add(s);
            points.push((s, projector.position(live.sum)));
        }
        for (s, position) in points {
            self.publish(&mut inner, |seq| LiveMessage::Position {
                seq,
                responder: name.clone(),
                session_id,
                stride_seq: s.stride.seq.get(),
                t_s: s.stride.t_end_s,
                position,
                gait: s.stride.gait,
                received_ms: s.received_ms,
            });
        }
    }

    /// Session `id`'s anchor was committed.
    pub fn anchor_set(&self, session_id: i64, anchor: Anchor) {
        let mut inner = self.lock();
        let Some((name, live)) = inner.latest_session(session_id) else {
            return;
        };
        live.anchor = anchor;
        let position = self.projector(anchor).position(live.sum);
        self.publish(&mut inner, |seq| LiveMessage::Anchor {
            seq,
            responder: name,
            session_id,
            anchor,
            position,
        });
    }

    /// A PASS event of `kind` was committed (`Some`), or failed to be (`None`: the ticker
    /// tries again next tick; a commander may acknowledge again).
    pub fn motion_event(&self, responder: &str, kind: AlarmKind, event: Option<Event>) {
        let mut inner = self.lock();
        let Some(live) = inner.responders.get_mut(responder) else {
            return;
        };
        match kind {
            AlarmKind::Ack => live.ack_pending = false,
            AlarmKind::ContactAck => live.contact_ack_pending = false,
            AlarmKind::LostContact | AlarmKind::ContactRestored => live.contact_pending = false,
            AlarmKind::PreAlert | AlarmKind::Alarm | AlarmKind::Clear => live.pending = false,
            AlarmKind::SignedOff => {}
        }
        let Some(event) = event else {
            return;
        };
        live.alarms = live.alarms.after(event.kind);
        let status = Self::status(responder, live);
        self.publish(&mut inner, |seq| LiveMessage::Alarm { seq, event });
        self.publish(&mut inner, status);
    }

    /// Claims the acknowledgement of `responder`'s current pre-alert or alarm: checked and
    /// marked pending under the hub's lock, so that of concurrent acknowledgements exactly
    /// one is stored and the others hear that there is nothing (left) to acknowledge. The
    /// claim ends with [`Hub::motion_event`] for the ack, or [`Hub::release_ack`] when it
    /// never reached the writer.
    pub fn claim_ack(&self, responder: &str) -> AckClaim {
        let mut inner = self.lock();
        let Some(live) = inner.responders.get_mut(responder) else {
            return AckClaim::NoResponder;
        };
        let pass = live.alarms.pass;
        if pass.motion == Motion::Moving || pass.acknowledged || live.ack_pending {
            return AckClaim::NothingToAcknowledge;
        }
        live.ack_pending = true;
        AckClaim::Claimed {
            session_id: live.session_id,
        }
    }

    /// As [`Hub::claim_ack`], for the lost-contact alarm; ends with [`Hub::motion_event`]
    /// for the contact-ack or [`Hub::release_contact_ack`].
    pub fn claim_contact_ack(&self, responder: &str) -> AckClaim {
        let mut inner = self.lock();
        let Some(live) = inner.responders.get_mut(responder) else {
            return AckClaim::NoResponder;
        };
        let c = live.alarms.contact;
        if !c.lost || c.acknowledged || live.contact_ack_pending {
            return AckClaim::NothingToAcknowledge;
        }
        live.contact_ack_pending = true;
        AckClaim::Claimed {
            session_id: live.session_id,
        }
    }

    /// Gives up a claimed contact acknowledgement that was never queued.
    pub fn release_contact_ack(&self, responder: &str) {
        if let Some(live) = self.lock().responders.get_mut(responder) {
            live.contact_ack_pending = false;
        }
    }

    /// Gives up a claimed acknowledgement that was never queued.
    pub fn release_ack(&self, responder: &str) {
        if let Some(live) = self.lock().responders.get_mut(responder) {
            live.ack_pending = false;
        }
    }

    /// Evaluates the timings at `now_ms`: publishes connectivity changes and returns the
    /// alarm transitions to store (each marked pending until the writer reports back).
    ///
    /// Lost contact is raised when an open session's agent has been silent for the lost
    /// time, and restored when it is heard again (or signs off). PASS is evaluated only
    /// while in contact and open: pre-alert and alarm after the pre-alert and alarm times
    /// without a step, and a clear only when a step came within the pre-alert time. An
    /// alarm never falls back to a pre-alert: a step clears it, or it stays.
    pub fn tick(&self, now_ms: i64, t: &Timings) -> Vec<MotionChange> {
        self.evaluate(now_ms, t, true)
    }

    /// As [`Hub::tick`], with `raise` false: connectivity only. An instance that does not
    /// own the alarms' timer (several instances on one PostgreSQL database) decides no
    /// transition; it hears the owner's as they are stored.
    pub fn evaluate(&self, now_ms: i64, t: &Timings, raise: bool) -> Vec<MotionChange> {
        let mut inner = self.lock();
        let mut changed = Vec::new();
        let mut changes = Vec::new();
        for (name, live) in &mut inner.responders {
            let c = if live.closed {
                Connectivity::SignedOff
            } else {
                connectivity(now_ms - live.last_contact_ms, t)
            };
            if c != live.connectivity {
                live.connectivity = c;
                changed.push(Self::status(name, live));
            }
            let change = |kind| MotionChange {
                responder: name.clone(),
                session_id: live.session_id,
                kind,
                at_ms: now_ms,
            };
            if !raise {
                continue;
            }
            if !live.contact_pending {
                let lost = live.alarms.contact.lost;
                let kind = match c {
                    Connectivity::Lost if !lost => Some(AlarmKind::LostContact),
                    Connectivity::Lost => None,
                    _ if lost => Some(AlarmKind::ContactRestored),
                    _ => None,
                };
                if let Some(kind) = kind {
                    live.contact_pending = true;
                    changes.push(change(kind));
                }
            }
            if c != Connectivity::Live || live.pending {
                continue;
            }
            let target = motion(now_ms - live.still_since_ms(), t);
            // a clear needs a step, not a fresh session's start
            let stepped = live
                .last_step_ms
                .is_some_and(|s| motion(now_ms - s, t) == Motion::Moving);
            let kind = match (live.alarms.pass.motion, target) {
                (Motion::Moving, Motion::PreAlert) => Some(AlarmKind::PreAlert),
                (Motion::Moving | Motion::PreAlert, Motion::Alarm) => Some(AlarmKind::Alarm),
                (Motion::PreAlert | Motion::Alarm, Motion::Moving) if stepped => {
                    Some(AlarmKind::Clear)
                }
                _ => None,
            };
            if let Some(kind) = kind {
                live.pending = true;
                changes.push(change(kind));
            }
        }
        for status in changed {
            self.publish(&mut inner, status);
        }
        changes
    }

    /// Every responder, by name.
    pub fn views(&self) -> Vec<ResponderView> {
        let inner = self.lock();
        inner
            .responders
            .iter()
            .map(|(n, l)| self.view(n, l))
            .collect()
    }

    /// One responder.
    pub fn responder(&self, name: &str) -> Option<ResponderView> {
        let inner = self.lock();
        inner.responders.get(name).map(|l| self.view(name, l))
    }

    /// A snapshot of every responder and a subscription to the deltas after it.
    pub fn subscribe(&self) -> (LiveMessage, Subscription) {
        let inner = self.lock();
        let responders = inner
            .responders
            .iter()
            .map(|(n, l)| self.view(n, l))
            .collect();
        (
            LiveMessage::Snapshot {
                seq: inner.seq,
                responders,
            },
            self.tx.subscribe(),
        )
    }

    /// The deltas after feed seq `since` and a subscription to those that follow, when the
    /// ring still holds all of them; `None` when a snapshot is needed instead: `since` is
    /// older than the ring, newer than the feed, or from an earlier process (below this
    /// process's first seq, see [`feed_base`]).
    pub fn resume(&self, since: u64) -> Option<(Vec<Arc<LiveMessage>>, Subscription)> {
        let inner = self.lock();
        if since > inner.seq {
            return None;
        }
        let oldest = inner.ring.front().map_or(inner.seq + 1, |m| m.seq());
        if since + 1 < oldest {
            return None;
        }
        let replay = inner
            .ring
            .iter()
            .filter(|m| m.seq() > since)
            .cloned()
            .collect();
        Some((replay, self.tx.subscribe()))
    }

    /// The feed's current seq.
    pub fn seq(&self) -> u64 {
        self.lock().seq
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn timings() -> Timings {
        Timings {
            stale: Duration::from_secs(5),
            lost: Duration::from_secs(30),
            pre_alert: Duration::from_secs(20),
            alarm: Duration::from_secs(30),
            ..Timings::default()
        }
    }

    fn row(id: i64, name: &str) -> SessionRow {
        SessionRow {
            id,
            responder: name.into(),
            client_session: None,
            north: strider_protocol::NorthReference::True,
            created_ms: 1_000,
            last_contact_ms: 1_000,
            acked_through: 0,
            max_seq: 0,
            anchor: Anchor::default(),
            closed_ms: None,
            close_reason: None,
            last_stride_ms: None,
            last_step_ms: None,
            gait: None,
        }
    }

    fn loaded(row: SessionRow, alarms: Alarms) -> Loaded {
        Loaded {
            still_from_ms: row.created_ms,
            row,
            sums: Sums::default(),
            above: Vec::new(),
            alarms,
            last_step_ms: None,
        }
    }

    #[test]
    fn nfpa_timings_go_live_stale_lost_and_moving_pre_alert_alarm() {
        let t = timings();
        assert_eq!(connectivity(4_999, &t), Connectivity::Live);
        assert_eq!(connectivity(5_000, &t), Connectivity::Stale);
        assert_eq!(connectivity(30_000, &t), Connectivity::Lost);
        assert_eq!(motion(19_999, &t), Motion::Moving);
        assert_eq!(motion(20_000, &t), Motion::PreAlert);
        assert_eq!(motion(30_000, &t), Motion::Alarm);
    }

    #[test]
    fn a_still_responder_in_contact_raises_one_pre_alert_until_it_is_stored() {
        let hub = Hub::new(3.0, 16, 16);
        hub.session_opened(&row(1, "ana"), &[]);
        hub.touch("ana", 21_500);
        let changes = hub.tick(21_500, &timings());
        assert_eq!(changes.len(), 1);
        assert_eq!(changes[0].kind, AlarmKind::PreAlert);
        assert!(
            hub.tick(21_600, &timings()).is_empty(),
            "pending: not raised twice"
        );
        let event = Event {
            id: 1,
            responder: "ana".into(),
            session_id: 1,
            kind: AlarmKind::PreAlert,
            at_ms: 21_500,
        };
        hub.motion_event("ana", AlarmKind::PreAlert, Some(event));
        assert_eq!(
            hub.responder("ana").map(|r| r.motion),
            Some(Motion::PreAlert)
        );
    }

    #[test]
    fn the_pass_state_is_rebuilt_from_the_stored_events() {
        use AlarmKind::{Ack, Alarm, Clear, PreAlert};
        let state = |motion, acknowledged| PassState {
            motion,
            acknowledged,
        };
        assert_eq!(PassState::replay([]), state(Motion::Moving, false));
        assert_eq!(
            PassState::replay([PreAlert, Alarm, Ack]),
            state(Motion::Alarm, true)
        );
        assert_eq!(
            PassState::replay([PreAlert, Ack, Alarm]),
            state(Motion::Alarm, false),
            "an alarm after an acknowledged pre-alert needs its own acknowledgement"
        );
        assert_eq!(
            PassState::replay([Alarm, Clear, Ack]),
            state(Motion::Moving, false),
            "nothing to acknowledge once moving"
        );
        let hub = Hub::new(3.0, 16, 16);
        hub.load(
            vec![(1, "ana".into())],
            vec![loaded(
                row(1, "ana"),
                Alarms {
                    pass: state(Motion::Alarm, true),
                    ..Alarms::default()
                },
            )],
            1_000,
            &timings(),
        );
        let view = hub.responder("ana").expect("loaded");
        assert_eq!(
            (view.motion, view.alarm_acknowledged),
            (Motion::Alarm, true)
        );
    }

    #[test]
    fn one_acknowledgement_is_claimed_at_a_time_and_a_failed_one_can_be_retried() {
        let hub = Hub::new(3.0, 16, 16);
        assert_eq!(hub.claim_ack("ana"), AckClaim::NoResponder);
        hub.session_opened(&row(1, "ana"), &[]);
        assert_eq!(
            hub.claim_ack("ana"),
            AckClaim::NothingToAcknowledge,
            "moving"
        );
        let event = |id, kind| Event {
            id,
            responder: "ana".into(),
            session_id: 1,
            kind,
            at_ms: 21_500,
        };
        hub.motion_event(
            "ana",
            AlarmKind::PreAlert,
            Some(event(1, AlarmKind::PreAlert)),
        );
        assert_eq!(hub.claim_ack("ana"), AckClaim::Claimed { session_id: 1 });
        assert_eq!(
            hub.claim_ack("ana"),
            AckClaim::NothingToAcknowledge,
            "pending"
        );
        hub.motion_event("ana", AlarmKind::Ack, None);
        assert_eq!(
            hub.claim_ack("ana"),
            AckClaim::Claimed { session_id: 1 },
            "the failed one is no claim"
        );
        hub.motion_event("ana", AlarmKind::Ack, Some(event(2, AlarmKind::Ack)));
        assert_eq!(
            hub.claim_ack("ana"),
            AckClaim::NothingToAcknowledge,
            "acknowledged"
        );
        let view = hub.responder("ana").expect("ana");
        assert_eq!(
            (view.motion, view.alarm_acknowledged),
            (Motion::PreAlert, true)
        );
    }

    #[test]
    fn resume_replays_held_deltas_and_refuses_forgotten_ones() {
        let hub = Hub::new(3.0, 16, 2);
        for id in 1..=4 {
            hub.session_opened(&row(id, &format!("r{id}")), &[]);
        }
        assert_eq!(hub.seq(), 4);
        let (replay, _rx) = hub.resume(2).expect("seqs 3 and 4 are held");
        assert_eq!(
            replay.iter().map(|m| m.seq()).collect::<Vec<_>>(),
            vec![3, 4]
        );
        assert!(hub.resume(1).is_none(), "seq 2 is gone");
        assert!(hub.resume(4).is_some_and(|(r, _)| r.is_empty()));
        assert!(hub.resume(9).is_none(), "a seq from the future");
    }

    #[test]
    fn a_restarted_feed_counts_above_the_last_process_and_sends_old_clients_a_snapshot() {
        // the last process started at 1 000 ms and sent 9 deltas
        let old = feed_base(1_000) + 9;
        let hub = Hub::new(3.0, 64, 64);
        hub.load(
            vec![(1, "ana".into())],
            vec![loaded(row(1, "ana"), Alarms::default())],
            5_000,
            &timings(),
        );
        assert!(hub.seq() > old);
        assert!(hub.resume(0).is_none(), "a fresh client: a snapshot");
        assert!(
            hub.resume(old).is_none(),
            "the last process's seq: a snapshot"
        );
        assert!(hub.resume(hub.seq()).is_some_and(|(r, _)| r.is_empty()));
        for id in 2..=20 {
            hub.session_opened(&row(id, &format!("r{id}")), &[]);
        }
        assert!(
            hub.resume(old).is_none(),
            "still a snapshot once the new feed sent more than the old one"
        );
    }

    /// A stored stride of session 1: a step at `step_ms`, or no step.
    fn stored(seq: u64, step_ms: Option<i64>, received_ms: i64) -> StoredStride {
        StoredStride {
            stride: strider_protocol::WireStride {
                seq: strider_protocol::Seq::new(seq).expect("a seq"),
                agent_time_ms: received_ms,
                t_start_s: seq as f64,
                t_depart_s: seq as f64 + 0.3,
                t_end_s: seq as f64 + 1.0,
                dn_m: 0.7,
                de_m: 0.0,
                du_m: 0.0,
                heading_rad: 0.0,
                heading_source: strider_protocol::HeadingSource::Gyroscope,
                flags: strider_protocol::StrideFlags::NONE,
                gait: None,
            },
            received_ms,
            step_ms,
            sums: None,
        }
    }

    /// Runs the ticker at `now_ms` and stores whatever it raises at once, as the writer
    /// would; returns the kinds stored.
    fn tick_and_store(hub: &Hub, now_ms: i64) -> Vec<AlarmKind> {
        let mut kinds = Vec::new();
        for (k, c) in hub.tick(now_ms, &timings()).into_iter().enumerate() {
            let event = Event {
                id: now_ms * 10 + k as i64,
                responder: c.responder.clone(),
                session_id: c.session_id,
                kind: c.kind,
                at_ms: c.at_ms,
            };
            hub.motion_event(&c.responder, c.kind, Some(event));
            kinds.push(c.kind);
        }
        kinds
    }

    fn pass(hub: &Hub) -> (Motion, bool) {
        let v = hub.responder("ana").expect("ana");
        (v.motion, v.alarm_acknowledged)
    }

    /// ana stands in contact (a heartbeat every 500 ms) from 1 s to `until_ms`.
    fn stand(hub: &Hub, from_ms: i64, until_ms: i64) -> Vec<AlarmKind> {
        let mut kinds = Vec::new();
        let mut t = from_ms;
        while t <= until_ms {
            hub.touch("ana", t);
            kinds.extend(tick_and_store(hub, t));
            t += 500;
        }
        kinds
    }

    #[test]
    fn only_a_step_clears_a_pass_alarm() {
        let hub = Hub::new(3.0, 64, 64);
        hub.session_opened(&row(1, "ana"), &[]);
        let raised = stand(&hub, 1_000, 32_000);
        assert_eq!(raised, [AlarmKind::PreAlert, AlarmKind::Alarm]);
        // a flushed swing, a shuffle of millimetres: stored, but no step
        hub.strides_stored(1, &[stored(1, None, 32_100), stored(2, None, 32_200)]);
        assert!(stand(&hub, 32_500, 40_000).is_empty());
        assert_eq!(pass(&hub), (Motion::Alarm, false));
        // a stride resent from before the alarm, as an outbox replays it: a step, but old
        hub.strides_stored(1, &[stored(3, Some(2_000), 40_100)]);
        assert!(stand(&hub, 40_500, 45_000).is_empty());
        // a real step now clears it
        hub.strides_stored(1, &[stored(4, Some(45_100), 45_100)]);
        assert_eq!(stand(&hub, 45_500, 45_500), [AlarmKind::Clear]);
        assert_eq!(pass(&hub), (Motion::Moving, false));
    }

    #[test]
    fn an_alarm_never_falls_back_to_a_pre_alert() {
        let hub = Hub::new(3.0, 64, 64);
        hub.session_opened(&row(1, "ana"), &[]);
        assert_eq!(
            stand(&hub, 1_000, 31_000),
            [AlarmKind::PreAlert, AlarmKind::Alarm]
        );
        // a step that arrives late, from 25 s ago: still time 25 s, pre-alert territory
        hub.strides_stored(1, &[stored(1, Some(8_000), 33_000)]);
        assert!(stand(&hub, 33_000, 34_000).is_empty());
        assert_eq!(pass(&hub).0, Motion::Alarm);
    }

    #[test]
    fn an_agent_restarted_in_a_new_session_neither_clears_nor_restarts_the_count() {
        let hub = Hub::new(3.0, 64, 64);
        hub.session_opened(&row(1, "ana"), &[]);
        hub.strides_stored(1, &[stored(1, Some(2_000), 2_000)]);
        stand(&hub, 2_000, 33_000);
        hub.claim_ack("ana");
        let ack = Event {
            id: 99,
            responder: "ana".into(),
            session_id: 1,
            kind: AlarmKind::Ack,
            at_ms: 33_000,
        };
        hub.motion_event("ana", AlarmKind::Ack, Some(ack));
        assert_eq!(pass(&hub), (Motion::Alarm, true));
        // the agent is killed and restarted: a new session, no word from the old one
        let mut second = row(2, "ana");
        second.created_ms = 40_000;
        hub.session_opened(&second, &[]);
        assert_eq!(
            pass(&hub),
            (Motion::Alarm, true),
            "still the alarm, still acknowledged"
        );
        assert!(stand(&hub, 40_000, 50_000).is_empty());
        // and a responder still before the restart is still after it: a fresh pre-alert
        // does not restart from the new session's start
        let hub = Hub::new(3.0, 64, 64);
        hub.session_opened(&row(1, "ana"), &[]);
        stand(&hub, 1_000, 15_000);
        let mut second = row(2, "ana");
        second.created_ms = 15_500;
        hub.session_opened(&second, &[]);
        assert_eq!(stand(&hub, 15_500, 21_500), [AlarmKind::PreAlert]);
    }

    #[test]
    fn a_session_after_a_sign_off_counts_from_its_start_but_keeps_the_alarm() {
        let hub = Hub::new(3.0, 64, 64);
        hub.session_opened(&row(1, "ana"), &[]);
        stand(&hub, 1_000, 31_000);
        assert_eq!(pass(&hub).0, Motion::Alarm);
        let off = Event {
            id: 50,
            responder: "ana".into(),
            session_id: 1,
            kind: AlarmKind::SignedOff,
            at_ms: 31_000,
        };
        hub.session_closed(1, Some(off));
        let v = hub.responder("ana").expect("ana");
        assert_eq!(
            (v.status, v.motion),
            (Connectivity::SignedOff, Motion::Alarm)
        );
        // signed off: silent for minutes, no lost contact, no PASS change
        assert!(tick_and_store(&hub, 200_000).is_empty());
        let mut second = row(2, "ana");
        second.created_ms = 300_000;
        hub.session_opened(&second, &[]);
        hub.touch("ana", 300_000);
        assert!(
            tick_and_store(&hub, 300_000).is_empty(),
            "no instant re-alarm"
        );
        assert_eq!(pass(&hub).0, Motion::Alarm, "nor a clear without a step");
        hub.strides_stored(2, &[stored(1, Some(301_000), 301_000)]);
        assert_eq!(tick_and_store(&hub, 301_000), [AlarmKind::Clear]);
    }

    #[test]
    fn silence_without_a_sign_off_raises_lost_contact_until_heard_again() {
        let hub = Hub::new(3.0, 64, 64);
        hub.session_opened(&row(1, "ana"), &[]);
        hub.strides_stored(1, &[stored(1, Some(1_500), 1_500)]);
        hub.touch("ana", 1_500);
        assert!(tick_and_store(&hub, 31_400).is_empty());
        assert_eq!(tick_and_store(&hub, 31_500), [AlarmKind::LostContact]);
        let v = hub.responder("ana").expect("ana");
        assert_eq!(
            (v.status, v.lost_contact, v.lost_contact_acknowledged),
            (Connectivity::Lost, true, false)
        );
        assert!(tick_and_store(&hub, 40_000).is_empty(), "raised once");
        assert_eq!(
            hub.claim_contact_ack("ana"),
            AckClaim::Claimed { session_id: 1 }
        );
        let ack = Event {
            id: 7,
            responder: "ana".into(),
            session_id: 1,
            kind: AlarmKind::ContactAck,
            at_ms: 41_000,
        };
        hub.motion_event("ana", AlarmKind::ContactAck, Some(ack));
        assert!(hub.responder("ana").expect("ana").lost_contact_acknowledged);
        assert_eq!(hub.claim_contact_ack("ana"), AckClaim::NothingToAcknowledge);
        // heard again: restored (and PASS, which waited while out of contact, catches up)
        hub.touch("ana", 42_000);
        let kinds = tick_and_store(&hub, 42_000);
        assert_eq!(kinds, [AlarmKind::ContactRestored, AlarmKind::Alarm]);
        let v = hub.responder("ana").expect("ana");
        assert_eq!((v.status, v.lost_contact), (Connectivity::Live, false));
    }

    #[test]
    fn the_alarms_are_rebuilt_from_every_event_of_the_responder() {
        use AlarmKind::*;
        let a = Alarms::replay([PreAlert, Alarm, Ack, LostContact]);
        assert_eq!(a.pass.motion, Motion::Alarm);
        assert!(a.pass.acknowledged);
        assert_eq!(
            a.contact,
            ContactState {
                lost: true,
                acknowledged: false
            }
        );
        let a = Alarms::replay([LostContact, ContactAck, ContactRestored, SignedOff]);
        assert_eq!(a, Alarms::default());
        let a = Alarms::replay([ContactAck]);
        assert!(!a.contact.acknowledged, "nothing to acknowledge");
    }
}
