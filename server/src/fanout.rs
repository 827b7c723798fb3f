//! Several server instances on one PostgreSQL database: what one commits, every other's
//! live hub hears, through PostgreSQL's own LISTEN/NOTIFY, and one of them owns the
//! alarms' timer.
//!
//! - **Fan-out.** The writer adds a [`Note`] per committed change to its transaction
//!   (`pg_notify`, delivered at commit and only then, in commit order). Every instance
//!   listens on [`CHANNEL`], skips its own notes (its hub heard at commit) and applies the
//!   others' by reading what they name from the database: the strides of an ingest, the
//!   row of a session or anchor, the event. A commander on any instance sees every
//!   responder live. A notification is lost only when the listening connection is; the
//!   listener then reloads every responder's live state from the database, as at start.
//! - **One timer.** Status (live, stale, lost) is evaluated by every instance from the
//!   contact it hears of. The alarms' transitions (PASS pre-alert, alarm, clear, lost and
//!   restored contact) are decided by one instance only, the one holding a PostgreSQL
//!   advisory lock ([`lead`]), and stored by it; the others hear them as events like any
//!   other change. One decider, not each instance evaluating the shared rows, because a
//!   transition is an event stored once: two deciders would store it twice, or need the
//!   database to arbitrate every tick. The lock is the database's own, so when the owner
//!   dies (its session ends) another instance takes it within a second, and its hub already
//!   holds every responder's state to go on from. Acknowledgements are stored by whichever
//!   instance the commander uses and heard by all.

use crate::hub::Hub;
use crate::store::{self, Db, StoredStride};
use serde::{Deserialize, Serialize};
use sqlx::postgres::PgNotification;
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tokio::sync::watch;

/// The notification channel.
pub const CHANNEL: &str = "strider";

/// Most seqs in one ingest note: 300 of the longest (19 digits) and the rest stay under
/// [`PAYLOAD_BYTES`].
pub const SEQS_PER_NOTE: usize = 300;

/// The advisory lock of the alarms' timer (an arbitrary key: "STRIDR" in ASCII).
const TIMER_LOCK: i64 = 0x5354_5249_4452;

/// A committed change, as another instance needs to hear of it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "k", rename_all = "kebab-case")]
pub enum Note {
    /// An ingest on session `s` at `t` (ms, server clock: contact), storing `seqs`.
    Ingest {
        /// The session.
        s: i64,
        /// When.
        t: i64,
        /// The seqs stored (none: a heartbeat).
        seqs: Vec<u64>,
    },
    /// Session `s` was opened or resumed.
    Session {
        /// The session.
        s: i64,
    },
    /// Session `s`'s anchor was set.
    Anchor {
        /// The session.
        s: i64,
    },
    /// Event `e` was stored.
    Event {
        /// The event.
        e: i64,
    },
    /// Session `s` was closed by its agent, with its sign-off event `e`.
    Closed {
        /// The session.
        s: i64,
        /// The event.
        e: i64,
    },
    /// The building changed.
    Building,
}

/// Notes and the instance that sent them.
#[derive(Debug, Serialize, Deserialize)]
struct Envelope {
    /// The sending instance.
    i: u64,
    /// The notes, in the order they were committed.
    n: Vec<Note>,
}

/// The most bytes of notes one payload carries (PostgreSQL refuses 8000 or more).
const PAYLOAD_BYTES: usize = 7000;

/// The payloads that carry `notes` from `instance`: as few as fit (one per transaction,
/// usually, rather than one per note), each under PostgreSQL's limit, in order.
pub fn payloads(instance: u64, notes: &[Note]) -> Vec<String> {
    // each note serialised once (numbers and enum tags always serialise), and the
    // envelope's JSON (`{"i":…,"n":[…]}`) written around the notes of each payload
    let head = format!(r#"{{"i":{instance},"n":["#);
    let mut out = Vec::new();
    let mut payload = head.clone();
    for note in notes {
        let json = serde_json::to_string(note).unwrap_or_default();
        if payload.len() > head.len() && payload.len() + json.len() + 1 > PAYLOAD_BYTES {
            payload.push_str("]}");
            out.push(std::mem::replace(&mut payload, head.clone()));
        }
        if payload.len() > head.len() {
            payload.push(',');
        }
        payload.push_str(&json);
    }
    if payload.len() > head.len() {
        payload.push_str("]}");
        out.push(payload);
    }
    out
}

/// Listens on [`CHANNEL`] at `url` until `stop`, applying other instances' notes to `hub`
/// (reading what they name through `read`). Reconnects after a lost connection, reloading
/// the live state then.
pub async fn listen(
    url: String,
    read: Db,
    hub: Arc<Hub>,
    instance: u64,
    timings: crate::Timings,
    clock: Arc<dyn crate::clock::Clock>,
    mut stop: watch::Receiver<bool>,
) {
    let mut listener = loop {
        match connect(&url).await {
            Ok(l) => break l,
            Err(e) => {
                tracing::warn!(error = %e, "cannot listen for other instances' changes; retrying");
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                    _ = crate::stopped(&mut stop) => return,
                }
            }
        }
    };
    loop {
        tokio::select! {
            n = listener.try_recv() => match n {
                Ok(Some(n)) => {
                    // with every note already here: their strides are read in one query
                    let mut batch = vec![n];
                    while batch.len() < MAX_BATCH
                        && let Some(n) = listener.next_buffered()
                    {
                        batch.push(n);
                    }
                    apply_all(&read, &hub, instance, &batch).await;
                }
                Ok(None) => {
                    // the connection was lost and made again: notes may have been missed
                    tracing::warn!("the notification connection was lost: reloading the live state");
                    if let Err(e) = crate::load_live(&read, &hub, clock.now_ms(), &timings).await {
                        tracing::error!(error = %e, "cannot reload the live state");
                    }
                }
                Err(e) => {
                    tracing::warn!(error = %e, "listening for other instances' changes failed; retrying");
                    tokio::time::sleep(Duration::from_millis(500)).await;
                }
            },
            _ = crate::stopped(&mut stop) => break,
        }
    }
}

async fn connect(url: &str) -> Result<sqlx::postgres::PgListener, sqlx::Error> {
    let mut l = sqlx::postgres::PgListener::connect(url).await?;
    l.listen(CHANNEL).await?;
    Ok(l)
}

/// At most this many notes are applied together.
const MAX_BATCH: usize = 512;

/// Applies the notes of `batch` that other instances sent to `hub`, in order; the strides
/// that runs of consecutive ingest notes name are read in one query.
async fn apply_all(read: &Db, hub: &Hub, instance: u64, batch: &[PgNotification]) {
    let mut ingests = Vec::new();
    for n in batch {
        let env: Envelope = match serde_json::from_str(n.payload()) {
            Ok(env) => env,
            Err(e) => {
                tracing::error!(error = %e, payload = n.payload(), "cannot read another instance's note");
                continue;
            }
        };
        if env.i == instance {
            continue;
        }
        for note in env.n {
            match note {
                Note::Ingest { s, t, seqs } => ingests.push((s, t, seqs)),
                note => {
                    if let Err(e) = apply_ingests(read, hub, std::mem::take(&mut ingests)).await {
                        tracing::error!(error = %e, "cannot apply other instances' strides");
                    }
                    if let Err(e) = apply(read, hub, &note).await {
                        tracing::error!(error = %e, ?note, "cannot apply another instance's change");
                    }
                }
            }
        }
    }
    if let Err(e) = apply_ingests(read, hub, ingests).await {
        tracing::error!(error = %e, "cannot apply other instances' strides");
    }
}

/// Applies ingest notes (session, time, seqs), in order.
async fn apply_ingests(
    read: &Db,
    hub: &Hub,
    notes: Vec<(i64, i64, Vec<u64>)>,
) -> Result<(), String> {
    use store::{sessions, strides};
    if notes.is_empty() {
        return Ok(());
    }
    let mut db = read.acquire().await.map_err(|e| e.to_string())?;
    let e = |e: sqlx::Error| e.to_string();
    let mut keys = Vec::new();
    for (s, t, seqs) in &notes {
        let owner = match hub.owner(*s) {
            Some(o) => o,
            None => {
                let row = sessions::session(db.conn(), *s)
                    .await
                    .map_err(e)?
                    .ok_or_else(|| format!("session {s} is not stored"))?;
                hub.session_opened(&row, &[]);
                row.responder
            }
        };
        hub.touch(&owner, *t);
        keys.extend(
            seqs.iter()
                .filter_map(|&q| strider_protocol::Seq::new(q).ok())
                .map(|q| (*s, q)),
        );
    }
    if keys.is_empty() {
        return Ok(());
    }
    let mut stored: HashMap<(i64, u64), StoredStride> = strides::among_sessions(db.conn(), &keys)
        .await
        .map_err(e)?
        .into_iter()
        .map(|(s, r)| ((s, r.stride.seq.get()), r))
        .collect();
    for (s, _, seqs) in notes {
        let mut rows: Vec<StoredStride> = seqs
            .iter()
            .filter_map(|&q| stored.remove(&(s, q)))
            .collect();
        if !rows.is_empty() {
            rows.sort_by_key(|r| r.stride.seq);
            hub.strides_stored(s, &rows);
        }
    }
    Ok(())
}

/// Applies one note of another instance to `hub`, other than an ingest's.
async fn apply(read: &Db, hub: &Hub, note: &Note) -> Result<(), String> {
    use store::{events, sessions};
    let mut db = read.acquire().await.map_err(|e| e.to_string())?;
    let e = |e: sqlx::Error| e.to_string();
    match *note {
        // read together with the others already received, by `apply_ingests`
        Note::Ingest { .. } => {}
        Note::Session { s } => {
            if let Some(row) = sessions::session(db.conn(), s).await.map_err(e)? {
                hub.session_opened(&row, &[]);
            }
        }
        Note::Anchor { s } => {
            if let Some(row) = sessions::session(db.conn(), s).await.map_err(e)? {
                hub.anchor_set(s, row.anchor);
            }
        }
        Note::Event { e: id } => {
            if let Some(ev) = events::by_id(db.conn(), id).await.map_err(e)? {
                hub.motion_event(&ev.responder.clone(), ev.kind, Some(ev));
            }
        }
        Note::Closed { s, e: id } => {
            if let Some(ev) = events::by_id(db.conn(), id).await.map_err(e)? {
                hub.session_closed(s, Some(ev));
            }
        }
        Note::Building => {
            if let Some(b) = crate::building::settings(db.conn()).await.map_err(e)? {
                hub.set_storey_height(b.storey_height_m);
            }
            hub.building_changed();
        }
    }
    Ok(())
}

/// Whether this instance owns the alarms' timer: always on SQLite (one instance); on
/// PostgreSQL while [`lead`] holds the advisory lock.
#[derive(Debug, Clone)]
pub struct Leadership(Arc<AtomicBool>);

impl Leadership {
    /// Owns the timer from the start (SQLite).
    pub fn always() -> Self {
        Self(Arc::new(AtomicBool::new(true)))
    }

    /// Does not own it until [`lead`] takes the lock.
    pub fn contested() -> Self {
        Self(Arc::new(AtomicBool::new(false)))
    }

    /// Whether it owns it now.
    pub fn held(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// Tries once to take the alarms' timer (at start, so that a lone instance decides from
/// its first tick); returns the connection that holds (or will keep trying for) it.
pub async fn take_timer(url: &str, leadership: &Leadership) -> Option<sqlx::PgConnection> {
    use sqlx::Connection;
    let mut conn = match sqlx::PgConnection::connect(url).await {
        Ok(c) => c,
        Err(e) => {
            tracing::warn!(error = %e, "cannot reach the database for the alarms' timer");
            return None;
        }
    };
    try_lock(&mut conn, leadership).await.ok().map(|()| conn)
}

/// One attempt (or, when held, one check that the holding connection lives).
async fn try_lock(c: &mut sqlx::PgConnection, leadership: &Leadership) -> Result<(), sqlx::Error> {
    let held = leadership.held();
    let answer: Result<bool, sqlx::Error> = if held {
        // still ours while the connection lives
        sqlx::query_scalar("SELECT true").fetch_one(&mut *c).await
    } else {
        sqlx::query_scalar("SELECT pg_try_advisory_lock($1)")
            .bind(TIMER_LOCK)
            .fetch_one(&mut *c)
            .await
    };
    match answer {
        Ok(true) if !held => {
            tracing::info!("this instance now decides the alarms' transitions");
            leadership.0.store(true, Ordering::SeqCst);
            Ok(())
        }
        Ok(_) => Ok(()),
        Err(e) => {
            if held {
                tracing::warn!(error = %e, "lost the alarms' timer with the database connection");
            }
            leadership.0.store(false, Ordering::SeqCst);
            Err(e)
        }
    }
}

/// Takes the alarms' timer when no other instance holds it (a session-level advisory lock
/// on a connection of its own, `conn` to begin with, tried every second) and keeps it
/// while the connection lives; gives it up on a lost connection, trying again.
pub async fn lead(
    url: String,
    leadership: Leadership,
    mut conn: Option<sqlx::PgConnection>,
    mut stop: watch::Receiver<bool>,
) {
    use sqlx::Connection;
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = crate::stopped(&mut stop) => break,
        }
        if conn.is_none() {
            match sqlx::PgConnection::connect(&url).await {
                Ok(c) => conn = Some(c),
                Err(e) => {
                    tracing::warn!(error = %e, "cannot reach the database for the alarms' timer");
                    continue;
                }
            }
        }
        if let Some(c) = conn.as_mut()
            && try_lock(c, &leadership).await.is_err()
        {
            conn = None;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payloads_carry_every_note_in_order_and_each_fits_postgresql() {
        let mut notes = Vec::new();
        for k in 0..400u64 {
            notes.push(Note::Ingest {
                s: k as i64,
                t: i64::MAX,
                seqs: if k % 50 == 0 {
                    // the longest seqs, as many as one note takes
                    (0..SEQS_PER_NOTE as u64)
                        .map(|q| u64::MAX / 2 - q)
                        .collect()
                } else {
                    vec![k + 1]
                },
            });
            if k % 7 == 0 {
                notes.push(Note::Event { e: k as i64 });
            }
        }
        notes.push(Note::Building);
        let sent = payloads(42, &notes);
        assert!(sent.len() > 1, "more than one payload's worth");
        let mut back = Vec::new();
        for p in &sent {
            assert!(p.len() < 8000, "{} bytes", p.len());
            let env: Envelope = serde_json::from_str(p).expect("a payload reads back");
            assert_eq!(env.i, 42);
            assert!(!env.n.is_empty());
            back.extend(env.n);
        }
        assert_eq!(back, notes);
        assert!(payloads(1, &[]).is_empty());
        // a transaction's few notes: one payload
        assert_eq!(payloads(1, &notes[..5]).len(), 1);
    }
}
