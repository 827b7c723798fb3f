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
use crate::store::{self, Db};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tokio::sync::watch;

/// The notification channel.
pub const CHANNEL: &str = "strider";

/// Most seqs in one ingest note: a payload stays well under PostgreSQL's 8000 bytes.
pub const SEQS_PER_NOTE: usize = 500;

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

/// A note and the instance that sent it.
#[derive(Debug, Serialize, Deserialize)]
struct Envelope {
    /// The sending instance.
    i: u64,
    #[serde(flatten)]
    note: Note,
}

/// The payload of `note` from `instance`.
pub fn payload(instance: u64, note: &Note) -> String {
    // a struct of numbers and enum tags always serialises
    serde_json::to_string(&Envelope {
        i: instance,
        note: note.clone(),
    })
    .unwrap_or_default()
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
                    if let Err(e) = apply(&read, &hub, instance, n.payload()).await {
                        tracing::error!(error = %e, payload = n.payload(), "cannot apply another instance's change");
                    }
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

/// Applies one notification's payload to `hub`, unless `instance` sent it.
async fn apply(read: &Db, hub: &Hub, instance: u64, payload: &str) -> Result<(), String> {
    use store::{events, sessions, strides};
    let env: Envelope = serde_json::from_str(payload).map_err(|e| e.to_string())?;
    if env.i == instance {
        return Ok(());
    }
    let mut db = read.acquire().await.map_err(|e| e.to_string())?;
    let e = |e: sqlx::Error| e.to_string();
    match env.note {
        Note::Ingest { s, t, seqs } => {
            let owner = match hub.owner(s) {
                Some(o) => o,
                None => {
                    let row = sessions::session(db.conn(), s)
                        .await
                        .map_err(e)?
                        .ok_or_else(|| format!("session {s} is not stored"))?;
                    hub.session_opened(&row, &[]);
                    row.responder
                }
            };
            hub.touch(&owner, t);
            if !seqs.is_empty() {
                let seqs: Vec<_> = seqs
                    .iter()
                    .filter_map(|&q| strider_protocol::Seq::new(q).ok())
                    .collect();
                let mut rows = strides::among(db.conn(), s, &seqs).await.map_err(e)?;
                rows.sort_by_key(|r| r.stride.seq);
                hub.strides_stored(s, &rows);
            }
        }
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
