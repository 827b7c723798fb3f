//! The live hub: each responder's current session, position and status in memory, and the
//! live feed (a broadcast channel plus a bounded ring of recent deltas for `?since=`).
//!
//! Every change arrives here after it was committed (from the writer) or, for
//! connectivity, from the status ticker; each is given the next feed seq and broadcast
//! while the lock is held, so a snapshot taken under the same lock together with a fresh
//! subscription sees every delta exactly once. The lock is never held across `.await`.

use crate::config::Timings;
use crate::positions::Projector;
use crate::store::{SessionRow, StoredStride};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use strider_protocol::live::{AlarmKind, Connectivity, Event, Motion};
use strider_protocol::{Anchor, Gait, LiveMessage, ResponderView};
use tokio::sync::broadcast;

/// A subscription to the live feed.
pub type Subscription = broadcast::Receiver<Arc<LiveMessage>>;

/// One responder's live state: its latest session, summed up.
#[derive(Debug, Clone)]
struct Live {
    session_id: i64,
    created_ms: i64,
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
    pass: PassState,
    /// A motion event is on its way to the database.
    pending: bool,
    /// A commander's acknowledgement is on its way to the database.
    ack_pending: bool,
}

impl Live {
    fn new(row: &SessionRow, pass: PassState) -> Self {
        Self {
            session_id: row.id,
            created_ms: row.created_ms,
            anchor: row.anchor,
            sum: [0.0; 3],
            strides: 0,
            distance_m: 0.0,
            last_seq: 0,
            last_contact_ms: row.last_contact_ms,
            last_stride_ms: None,
            gait: None,
            connectivity: Connectivity::Live,
            pass,
            pending: false,
            ack_pending: false,
        }
    }

    fn add(&mut self, s: &StoredStride) {
        let w = &s.stride;
        self.sum[0] += w.dn_m;
        self.sum[1] += w.de_m;
        self.sum[2] += w.du_m;
        self.strides += 1;
        self.distance_m += w.length_m();
        self.last_seq = self.last_seq.max(w.seq);
        if let Some(g) = w.gait
            && self.gait.is_none_or(|(seq, _)| w.seq >= seq)
        {
            self.gait = Some((w.seq, g));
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
    /// pre-alert or alarm to acknowledge.
    pub fn after(self, kind: AlarmKind) -> Self {
        let motion = match kind {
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
    storey_height_m: f64,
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
            storey_height_m,
            ring_capacity: ring_capacity.max(1),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn projector(&self, anchor: Anchor) -> Projector {
        Projector::new(anchor, self.storey_height_m)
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
            motion: l.pass.motion,
            alarm_acknowledged: l.pass.acknowledged,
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
    pub fn load(
        &self,
        owners: Vec<(i64, String)>,
        latest: Vec<(SessionRow, Vec<StoredStride>, PassState)>,
        now_ms: i64,
        t: &Timings,
    ) {
        let mut inner = self.lock();
        inner.seq = inner.seq.max(feed_base(now_ms));
        inner.owners.extend(owners);
        for (row, strides, pass) in latest {
            let mut live = Live::new(&row, pass);
            strides.iter().for_each(|s| live.add(s));
            live.connectivity = connectivity(now_ms - live.last_contact_ms, t);
            inner.responders.insert(row.responder.clone(), live);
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
    pub fn session_opened(&self, row: &SessionRow, strides: &[StoredStride]) {
        let mut inner = self.lock();
        inner.owners.insert(row.id, row.responder.clone());
        let current = inner.responders.get(&row.responder).map(|l| l.session_id);
        if current.is_some_and(|id| id >= row.id) {
            return;
        }
        let mut live = Live::new(row, PassState::default());
        strides.iter().for_each(|s| live.add(s));
        let view = self.view(&row.responder, &live);
        inner.responders.insert(row.responder.clone(), live);
        self.publish(&mut inner, |seq| LiveMessage::Session {
            seq,
            responder: view,
        });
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
                stride_seq: s.stride.seq,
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
        if kind == AlarmKind::Ack {
            live.ack_pending = false;
        } else {
            live.pending = false;
        }
        let Some(event) = event else {
            return;
        };
        live.pass = live.pass.after(event.kind);
        let (status, motion, ack) = (live.connectivity, live.pass.motion, live.pass.acknowledged);
        let name = responder.to_owned();
        self.publish(&mut inner, |seq| LiveMessage::Alarm { seq, event });
        self.publish(&mut inner, |seq| LiveMessage::Status {
            seq,
            responder: name,
            status,
            motion,
            alarm_acknowledged: ack,
        });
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
        if live.pass.motion == Motion::Moving || live.pass.acknowledged || live.ack_pending {
            return AckClaim::NothingToAcknowledge;
        }
        live.ack_pending = true;
        AckClaim::Claimed {
            session_id: live.session_id,
        }
    }

    /// Gives up a claimed acknowledgement that was never queued.
    pub fn release_ack(&self, responder: &str) {
        if let Some(live) = self.lock().responders.get_mut(responder) {
            live.ack_pending = false;
        }
    }

    /// Evaluates the timings at `now_ms`: publishes connectivity changes and returns the
    /// PASS transitions to store (each marked pending until the writer reports back).
    pub fn tick(&self, now_ms: i64, t: &Timings) -> Vec<MotionChange> {
        let mut inner = self.lock();
        let mut changed = Vec::new();
        let mut changes = Vec::new();
        for (name, live) in &mut inner.responders {
            let c = connectivity(now_ms - live.last_contact_ms, t);
            if c != live.connectivity {
                live.connectivity = c;
                changed.push((name.clone(), c, live.pass.motion, live.pass.acknowledged));
            }
            if c != Connectivity::Live || live.pending {
                continue;
            }
            let still_since = live.last_stride_ms.unwrap_or(live.created_ms);
            let target = motion(now_ms - still_since, t);
            if target != live.pass.motion {
                live.pending = true;
                let kind = match target {
                    Motion::Moving => AlarmKind::Clear,
                    Motion::PreAlert => AlarmKind::PreAlert,
                    Motion::Alarm => AlarmKind::Alarm,
                };
                changes.push(MotionChange {
                    responder: name.clone(),
                    session_id: live.session_id,
                    kind,
                    at_ms: now_ms,
                });
            }
        }
        for (responder, status, motion, alarm_acknowledged) in changed {
            self.publish(&mut inner, |seq| LiveMessage::Status {
                seq,
                responder,
                status,
                motion,
                alarm_acknowledged,
            });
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
            vec![(row(1, "ana"), Vec::new(), state(Motion::Alarm, true))],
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
            vec![(row(1, "ana"), Vec::new(), PassState::default())],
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
}
