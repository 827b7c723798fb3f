//! The single writer: one task owns the database's write connection and turns queued
//! commands into `BEGIN IMMEDIATE` transactions, as many commands per transaction as are
//! waiting (up to a limit).
//!
//! Commit and durability are two steps (a group commit). The connection commits with
//! `synchronous = NORMAL`: after `COMMIT` the transaction is in the WAL, visible to every
//! reader and safe from a killed process, and the writer tells the live hub at once. A
//! syncer task then flushes the WAL to the disk ([`store::SyncFn`], one flush for every commit
//! that piled up behind the one before) and only then answers the callers, so an
//! acknowledgement still means the data survives a power cut. A stall of the disk's flush
//! (ext4's journal can hold one for a tenth of a second) delays acknowledgements, not the
//! live feed, and never the next transaction. If power fails between the two steps, the
//! commander has seen strides the agent was never told were stored; the agent sends them
//! again, with the same seqs and payloads, so nothing is invented.
//!
//! A command refused for a reason of its own (a conflicting duplicate, an unknown session)
//! writes nothing before it is refused, so the others in its transaction still commit; a
//! database failure rolls the whole transaction back and fails every command in it.

use crate::building;
use crate::clock::Clock;
use crate::error::{ApiError, WriteError};
use crate::fanout::Note;
use crate::hub::{Hub, MotionChange};
use crate::store::{self, SessionRow, StoredStride, Sums, SyncFn, sessions, strides};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::Arc;
use std::time::Duration;
use strider_protocol::live::{AlarmKind, Event};
use strider_protocol::{
    Anchor, CloseReason, CreateSession, IngestAck, MAX_GAPS_LISTED, MAX_SESSION_SPAN_S, Seq,
    SessionClosed, SessionCreated, WireStride,
};
use tokio::sync::{mpsc, oneshot, watch};

type Reply<T> = oneshot::Sender<Result<T, WriteError>>;

/// What the writer can be asked to do.
#[derive(Debug)]
enum Command {
    OpenSession {
        request: CreateSession,
        start: Anchor,
        now_ms: i64,
        reply: Reply<SessionCreated>,
    },
    Ingest {
        session_id: i64,
        strides: Vec<WireStride>,
        now_ms: i64,
        reply: Reply<IngestAck>,
    },
    SetAnchor {
        session_id: i64,
        anchor: Anchor,
        reply: Reply<()>,
    },
    Event {
        change: MotionChange,
        reply: Option<Reply<Event>>,
    },
    Close {
        session_id: i64,
        reason: CloseReason,
        now_ms: i64,
        reply: Reply<SessionClosed>,
    },
    Building {
        change: building::Change,
        now_ms: i64,
        reply: Reply<building::Changed>,
    },
}

/// A cheap handle to the writer task.
#[derive(Debug, Clone)]
pub struct WriterHandle {
    tx: mpsc::Sender<Command>,
    failed: Arc<std::sync::atomic::AtomicBool>,
}

impl WriterHandle {
    /// Whether a flush to the disk has failed: the writer then refuses every write until
    /// the server is restarted.
    pub fn failed(&self) -> bool {
        self.failed.load(std::sync::atomic::Ordering::SeqCst)
    }

    async fn call<T>(&self, make: impl FnOnce(Reply<T>) -> Command) -> Result<T, ApiError> {
        let (reply, answer) = oneshot::channel();
        self.tx.try_send(make(reply)).map_err(|e| match e {
            mpsc::error::TrySendError::Full(_) => ApiError::Overloaded,
            mpsc::error::TrySendError::Closed(_) => ApiError::ShuttingDown,
        })?;
        Ok(answer.await.map_err(|_| ApiError::ShuttingDown)??)
    }

    /// Opens (or, with a known `client_session`, resumes) a session; a new one starts at
    /// `start`.
    pub async fn open_session(
        &self,
        request: CreateSession,
        start: Anchor,
        now_ms: i64,
    ) -> Result<SessionCreated, ApiError> {
        self.call(|reply| Command::OpenSession {
            request,
            start,
            now_ms,
            reply,
        })
        .await
    }

    /// Stores a batch of validated strides (empty: a heartbeat) received at `now_ms`.
    pub async fn ingest(
        &self,
        session_id: i64,
        strides: Vec<WireStride>,
        now_ms: i64,
    ) -> Result<IngestAck, ApiError> {
        self.call(|reply| Command::Ingest {
            session_id,
            strides,
            now_ms,
            reply,
        })
        .await
    }

    /// Sets a session's anchor.
    pub async fn set_anchor(&self, session_id: i64, anchor: Anchor) -> Result<(), ApiError> {
        self.call(|reply| Command::SetAnchor {
            session_id,
            anchor,
            reply,
        })
        .await
    }

    /// Closes a session: its agent signed off.
    pub async fn close(
        &self,
        session_id: i64,
        reason: CloseReason,
        now_ms: i64,
    ) -> Result<SessionClosed, ApiError> {
        self.call(|reply| Command::Close {
            session_id,
            reason,
            now_ms,
            reply,
        })
        .await
    }

    /// Changes the building (plans, entrances, storey height, place on the earth).
    pub async fn building(
        &self,
        change: building::Change,
        now_ms: i64,
    ) -> Result<building::Changed, ApiError> {
        self.call(|reply| Command::Building {
            change,
            now_ms,
            reply,
        })
        .await
    }

    /// Stores a PASS event and waits for it.
    pub async fn event(&self, change: MotionChange) -> Result<Event, ApiError> {
        self.call(|reply| Command::Event {
            change,
            reply: Some(reply),
        })
        .await
    }

    /// Queues a PASS event without waiting; the hub hears of the outcome either way.
    /// Returns false when the queue was full or closed.
    pub fn event_nowait(&self, change: MotionChange) -> bool {
        self.tx
            .try_send(Command::Event {
                change,
                reply: None,
            })
            .is_ok()
    }
}

/// A stride's times, as [`Writer::check_times`] compares them.
#[derive(Debug, Clone, Copy)]
struct Times {
    start: f64,
    end: f64,
    /// In the batch being written (not stored yet).
    fresh: bool,
}

/// What the writer knows about a session between transactions.
#[derive(Debug, Clone, Default)]
struct SessionState {
    acked_through: u64,
    /// Stored seqs above `acked_through`.
    above: BTreeSet<u64>,
    /// The agent's clock on the server's (ms), once known: see [`step_time`].
    offset_ms: Option<i64>,
    /// Closed by its agent.
    closed: bool,
    /// The running sums at `acked_through`.
    sums: Sums,
    /// On PostgreSQL, the version of the session's row (its `xmin`) this state matches:
    /// another instance's write to the session changes it, and the state is read afresh.
    /// `None` on SQLite (this writer is the only one) and after writes that do not say.
    version: Option<i64>,
    /// `t_end_s` of the stride at `acked_through`, when known (see [`Writer::check_times`]).
    edge_t_s: Option<f64>,
    /// The seq and `t_start_s` of the session's lowest stored stride, when known.
    first: Option<(u64, f64)>,
}

impl SessionState {
    fn contains(&self, seq: u64) -> bool {
        seq <= self.acked_through || self.above.contains(&seq)
    }

    fn insert(&mut self, seq: u64) {
        if seq > self.acked_through {
            self.above.insert(seq);
        }
        while self.above.remove(&(self.acked_through + 1)) {
            self.acked_through += 1;
        }
    }

    fn max_seq(&self) -> u64 {
        self.above.last().copied().unwrap_or(self.acked_through)
    }

    /// The lowest [`MAX_GAPS_LISTED`] missing ranges above `acked_through`, and whether
    /// there are more (the walk stops at the first one past the limit, so an answer stays
    /// small and cheap however many holes a session has).
    fn gaps(&self) -> (Vec<[u64; 2]>, bool) {
        let mut prev = self.acked_through;
        let mut gaps = Vec::new();
        for &s in &self.above {
            if s > prev + 1 {
                if gaps.len() == MAX_GAPS_LISTED {
                    return (gaps, true);
                }
                gaps.push([prev + 1, s - 1]);
            }
            prev = s;
        }
        (gaps, false)
    }
}

enum Outcome {
    Session(
        Reply<SessionCreated>,
        Result<(SessionCreated, SessionRow), WriteError>,
    ),
    Ingest(
        Reply<IngestAck>,
        i64,
        Result<(IngestAck, Vec<StoredStride>), WriteError>,
    ),
    Anchor(Reply<()>, i64, Anchor, Result<(), WriteError>),
    Event(
        Option<Reply<Event>>,
        String,
        AlarmKind,
        Result<Event, WriteError>,
    ),
    Close(
        Reply<SessionClosed>,
        i64,
        Result<(SessionClosed, Option<Event>), WriteError>,
    ),
    Building(
        Reply<building::Changed>,
        Result<building::Changed, WriteError>,
    ),
}

impl Outcome {
    /// The database's error, when the command failed on one.
    fn database_error(&self) -> Option<&str> {
        fn db(e: &WriteError) -> Option<&str> {
            match e {
                WriteError::Database(m) => Some(m),
                _ => None,
            }
        }
        match self {
            Self::Session(_, r) => r.as_ref().err().and_then(db),
            Self::Ingest(_, _, r) => r.as_ref().err().and_then(db),
            Self::Anchor(_, _, _, r) => r.as_ref().err().and_then(db),
            Self::Event(_, _, _, r) => r.as_ref().err().and_then(db),
            Self::Close(_, _, r) => r.as_ref().err().and_then(db),
            Self::Building(_, r) => r.as_ref().err().and_then(db),
        }
    }

    fn fail(self, e: &WriteError) -> Self {
        match self {
            Self::Session(reply, _) => Self::Session(reply, Err(e.clone())),
            Self::Ingest(reply, id, _) => Self::Ingest(reply, id, Err(e.clone())),
            Self::Anchor(reply, id, a, _) => Self::Anchor(reply, id, a, Err(e.clone())),
            Self::Event(reply, name, kind, _) => Self::Event(reply, name, kind, Err(e.clone())),
            Self::Close(reply, id, _) => Self::Close(reply, id, Err(e.clone())),
            Self::Building(reply, _) => Self::Building(reply, Err(e.clone())),
        }
    }

    /// Tells the hub what was committed (or, for a PASS event, what became of it).
    fn publish(&self, hub: &Hub) {
        match self {
            Self::Session(_, r) => {
                if let Ok((_, row)) = r {
                    hub.session_opened(row, &[]);
                }
            }
            Self::Ingest(_, id, r) => {
                if let Ok((_, strides)) = r {
                    hub.strides_stored(*id, strides);
                }
            }
            Self::Anchor(_, id, anchor, r) => {
                if r.is_ok() {
                    hub.anchor_set(*id, *anchor);
                }
            }
            Self::Event(_, name, kind, r) => {
                hub.motion_event(name, *kind, r.as_ref().ok().cloned())
            }
            Self::Close(_, id, r) => {
                if let Ok((_, event)) = r {
                    hub.session_closed(*id, event.clone());
                }
            }
            Self::Building(_, r) => {
                if let Ok(changed) = r {
                    if let building::Changed::Settings(s) = changed {
                        hub.set_storey_height(s.storey_height_m);
                    }
                    hub.building_changed();
                }
            }
        }
    }

    /// Answers the caller (once the commit is durable, or after a rollback).
    fn answer(self, server_time_ms: i64) {
        match self {
            Self::Session(reply, r) => {
                let _ = reply.send(r.map(|(created, _)| created));
            }
            Self::Ingest(reply, _, r) => {
                let _ = reply.send(r.map(|(ack, _)| IngestAck {
                    server_time_ms,
                    ..ack
                }));
            }
            Self::Anchor(reply, _, _, r) => {
                let _ = reply.send(r);
            }
            Self::Event(reply, _, _, r) => {
                if let Some(reply) = reply {
                    let _ = reply.send(r);
                }
            }
            Self::Close(reply, _, r) => {
                let _ = reply.send(r.map(|(closed, _)| closed));
            }
            Self::Building(reply, r) => {
                let _ = reply.send(r);
            }
        }
    }

    /// Tells the hub and answers the caller at once (a failed or not-run command).
    fn finish(self, hub: &Hub, server_time_ms: i64) {
        self.publish(hub);
        self.answer(server_time_ms);
    }
}

/// Why every write fails once a flush has failed.
const FLUSH_FAILED: &str =
    "the disk failed to flush a commit; this server takes no more writes until it is restarted";

/// Answers the callers of committed transactions after [`store::SyncFn`] made them durable: one
/// flush for all the transactions waiting.
///
/// A failed flush is final. The kernel may have dropped the pages it could not write and
/// marked them clean, so a later flush would succeed without them while SQLite still sees
/// the rows: a retry would then be acknowledged as a duplicate of data that is not on the
/// disk. So the callers waiting are failed, `failed` is set (the writer then refuses every
/// command and `/healthz` answers 503), and only a restart, which recovers from what the
/// disk really holds, writes again.
async fn syncer(
    mut committed: mpsc::Receiver<Vec<Outcome>>,
    sync: SyncFn,
    clock: Arc<dyn Clock>,
    failed: Arc<std::sync::atomic::AtomicBool>,
) {
    use std::sync::atomic::Ordering;
    let mut waiting = Vec::new();
    while committed.recv_many(&mut waiting, usize::MAX).await > 0 {
        let result = if failed.load(Ordering::SeqCst) {
            Err(String::new())
        } else {
            let flush = Arc::clone(&sync);
            match tokio::task::spawn_blocking(move || flush()).await {
                Ok(r) => r.map_err(|e| e.to_string()),
                Err(e) => Err(e.to_string()),
            }
        };
        let now = clock.now_ms();
        match result {
            Ok(()) => {
                for o in waiting.drain(..).flatten() {
                    o.answer(now);
                }
            }
            Err(e) => {
                if !failed.swap(true, Ordering::SeqCst) {
                    tracing::error!(error = %e, "cannot flush committed transactions to the disk; no more writes until restarted");
                }
                let e = WriteError::Database(FLUSH_FAILED.into());
                for o in waiting.drain(..).flatten() {
                    o.fail(&e).answer(now);
                }
            }
        }
    }
}

/// The writer task's state.
struct Writer {
    conn: store::Connection,
    hub: Arc<Hub>,
    clock: Arc<dyn Clock>,
    /// What the writer knows of sessions between transactions. On SQLite this writer is
    /// the database's only one, and the cache is the truth. On PostgreSQL other instances
    /// write too: each transaction locks the session's row and uses the cache only while
    /// the row's version is the one the cache was written at (see [`Writer::state`]).
    sessions: HashMap<i64, SessionState>,
    /// Committed transactions' outcomes, for the syncer to answer. Bounded: while a flush
    /// is slow the writer waits here, its own queue fills, and callers hear 503.
    committed: mpsc::Sender<Vec<Outcome>>,
    /// Set for good when a flush fails.
    failed: Arc<std::sync::atomic::AtomicBool>,
    /// This instance's id, when other instances share the database (PostgreSQL): its
    /// transactions then notify them of what they commit.
    instance: Option<u64>,
    /// The current transaction's notes for the other instances.
    notes: Vec<crate::fanout::Note>,
    /// The rows of the sessions the current transaction writes, read and locked as it
    /// began (PostgreSQL), until [`Writer::state`] takes them.
    locked: HashMap<i64, sessions::WriterRow>,
}

/// Committed transactions that may wait for one flush.
const SYNC_QUEUE: usize = 64;

/// How the writer runs: its queue's capacity, the most commands in one transaction, and
/// this instance's id when other instances share the database (its commits are then
/// notified to them).
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Commands queued at most.
    pub capacity: usize,
    /// Commands per transaction at most.
    pub batch: usize,
    /// How long the writer waits, once a command has come, for more to share its
    /// transaction (zero: it takes what is queued). On PostgreSQL a transaction of one
    /// live stride costs begin, lock, notify and commit beside the stride's own insert
    /// and update; with 1000 agents on two instances the queue never held more than one
    /// command, and gathering 3 ms' worth (with the notes in one payload) took the
    /// database from about 85 % of a core to 58 %, and the p99 from 131 ms to 45 ms
    /// (`cargo bench -p strider-server --bench instances`).
    pub gather: Duration,
    /// The instance id to notify under, if any.
    pub instance: Option<u64>,
}

/// [`Limits::gather`] where several instances share a PostgreSQL database.
pub const SHARED_GATHER: Duration = Duration::from_millis(3);

/// Starts the writer on `conn` with `limits`, answering callers after `sync`. When
/// `close` turns true, the queue stops taking commands, what is queued is still committed
/// and answered, and the task ends.
pub fn spawn(
    conn: store::Connection,
    sync: SyncFn,
    hub: Arc<Hub>,
    clock: Arc<dyn Clock>,
    limits: Limits,
    mut close: watch::Receiver<bool>,
) -> (WriterHandle, tokio::task::JoinHandle<()>) {
    let Limits {
        capacity,
        batch,
        gather,
        instance,
    } = limits;
    let (tx, mut rx) = mpsc::channel(capacity.max(1));
    let (committed, to_answer) = mpsc::channel(SYNC_QUEUE);
    let failed = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let syncer = tokio::spawn(syncer(
        to_answer,
        sync,
        Arc::clone(&clock),
        Arc::clone(&failed),
    ));
    let mut writer = Writer {
        conn,
        hub,
        clock,
        sessions: HashMap::new(),
        committed,
        failed: Arc::clone(&failed),
        instance,
        notes: Vec::new(),
        locked: HashMap::new(),
    };
    let task = tokio::spawn(async move {
        let mut commands = Vec::with_capacity(batch);
        let mut closing = false;
        loop {
            tokio::select! {
                n = rx.recv_many(&mut commands, batch.max(1)) => {
                    if n == 0 {
                        break;
                    }
                    let until = tokio::time::Instant::now() + gather;
                    while !gather.is_zero() && commands.len() < batch {
                        let more = batch - commands.len();
                        match tokio::time::timeout_at(until, rx.recv_many(&mut commands, more)).await {
                            Ok(n) if n > 0 => {}
                            _ => break,
                        }
                    }
                    writer.transaction(std::mem::take(&mut commands)).await;
                }
                _ = crate::stopped(&mut close), if !closing => {
                    closing = true;
                    rx.close();
                }
            }
        }
        let Writer {
            conn, committed, ..
        } = writer;
        drop(committed);
        if syncer.await.is_err() {
            tracing::error!("the syncer failed");
        }
        if let Err(e) = conn.close().await {
            tracing::warn!(error = %e, "closing the write connection");
        }
        tracing::debug!("writer stopped");
    });
    (WriterHandle { tx, failed }, task)
}

impl Writer {
    async fn transaction(&mut self, commands: Vec<Command>) {
        let started = std::time::Instant::now();
        let count = commands.len();
        if self.failed.load(std::sync::atomic::Ordering::SeqCst) {
            return self.refuse(commands, &WriteError::Database(FLUSH_FAILED.into()));
        }
        if let Err(e) = self.conn.conn().begin().await {
            tracing::error!(error = %e, "cannot begin a write transaction");
            return self.refuse(commands, &WriteError::from(e));
        }
        let mut overlay: HashMap<i64, SessionState> = HashMap::new();
        let mut outcomes = Vec::with_capacity(count);
        let mut failed = None;
        if self.instance.is_some()
            && commands
                .iter()
                .any(|c| !matches!(c, Command::OpenSession { .. } | Command::Building { .. }))
        {
            // the sessions this transaction writes, read and locked at once, in id order
            let mut ids: Vec<i64> = commands
                .iter()
                .filter_map(|c| match c {
                    Command::Ingest { session_id, .. }
                    | Command::SetAnchor { session_id, .. }
                    | Command::Close { session_id, .. } => Some(*session_id),
                    Command::Event { change, .. } => Some(change.session_id),
                    Command::OpenSession { .. } | Command::Building { .. } => None,
                })
                .collect();
            ids.sort_unstable();
            ids.dedup();
            match sessions::writer_rows(self.conn.conn(), &ids).await {
                Ok(rows) => self.locked = rows,
                Err(e) => failed = Some(WriteError::from(e)),
            }
        }
        for command in commands {
            let outcome = if failed.is_some() {
                self.outcome_without_running(command)
            } else {
                self.apply(command, &mut overlay).await
            };
            if failed.is_none()
                && let Some(cause) = outcome.database_error()
            {
                failed = Some(WriteError::Database(format!(
                    "the transaction was rolled back: {cause}"
                )));
            }
            outcomes.push(outcome);
        }
        self.locked.clear();
        if failed.is_none()
            && let Err(e) = self.send_notes().await
        {
            tracing::error!(error = %e, "cannot notify the other instances");
            failed = Some(e.into());
        }
        self.notes.clear();
        if failed.is_none()
            && let Err(e) = self.conn.conn().commit().await
        {
            tracing::error!(error = %e, "commit failed");
            failed = Some(e.into());
        }
        let now = self.clock.now_ms();
        match failed {
            None => {
                self.sessions.extend(overlay);
                for o in &outcomes {
                    o.publish(&self.hub);
                }
                if let Err(mpsc::error::SendError(outcomes)) = self.committed.send(outcomes).await {
                    // the syncer is gone (it cannot be, while this task holds the sender)
                    let e = WriteError::Database("the syncer stopped".into());
                    for o in outcomes {
                        o.fail(&e).answer(now);
                    }
                }
            }
            Some(e) => {
                if let Err(e) = self.conn.conn().rollback().await {
                    tracing::error!(error = %e, "rollback failed");
                }
                tracing::error!(error = %e, commands = count, "write transaction failed");
                for o in outcomes {
                    o.fail(&e).finish(&self.hub, now);
                }
            }
        }
        tracing::trace!(
            commands = count,
            elapsed_us = started.elapsed().as_micros() as u64,
            "committed"
        );
    }

    /// Answers every command with `e` without running it.
    fn refuse(&self, commands: Vec<Command>, e: &WriteError) {
        let now = self.clock.now_ms();
        for c in commands {
            self.outcome_without_running(c)
                .fail(e)
                .finish(&self.hub, now);
        }
    }

    fn outcome_without_running(&self, command: Command) -> Outcome {
        let e = Err(WriteError::Database("not run".into()));
        match command {
            Command::OpenSession { reply, .. } => {
                Outcome::Session(reply, Err(WriteError::Database("not run".into())))
            }
            Command::Ingest {
                session_id, reply, ..
            } => Outcome::Ingest(
                reply,
                session_id,
                Err(WriteError::Database("not run".into())),
            ),
            Command::SetAnchor {
                session_id,
                anchor,
                reply,
            } => Outcome::Anchor(reply, session_id, anchor, e),
            Command::Event { change, reply } => Outcome::Event(
                reply,
                change.responder,
                change.kind,
                Err(WriteError::Database("not run".into())),
            ),
            Command::Close {
                session_id, reply, ..
            } => Outcome::Close(
                reply,
                session_id,
                Err(WriteError::Database("not run".into())),
            ),
            Command::Building { reply, .. } => {
                Outcome::Building(reply, Err(WriteError::Database("not run".into())))
            }
        }
    }

    /// Notes a change for the other instances (on PostgreSQL): sent with the transaction.
    fn note(&mut self, note: Note) {
        if self.instance.is_some() {
            self.notes.push(note);
        }
    }

    /// Adds this transaction's notes to it ([`crate::fanout`]): delivered at commit, and
    /// only if it commits.
    async fn send_notes(&mut self) -> Result<(), sqlx::Error> {
        let Some(instance) = self.instance else {
            return Ok(());
        };
        let payloads = crate::fanout::payloads(instance, &std::mem::take(&mut self.notes));
        store::notify(self.conn.conn(), crate::fanout::CHANNEL, &payloads).await
    }

    async fn apply(
        &mut self,
        command: Command,
        overlay: &mut HashMap<i64, SessionState>,
    ) -> Outcome {
        match command {
            Command::OpenSession {
                request,
                start,
                now_ms,
                reply,
            } => {
                let r = self.open_session(&request, &start, now_ms, overlay).await;
                if let Ok((_, row)) = &r {
                    self.note(Note::Session { s: row.id });
                }
                Outcome::Session(reply, r)
            }
            Command::Ingest {
                session_id,
                strides,
                now_ms,
                reply,
            } => {
                let r = self.ingest(session_id, strides, now_ms, overlay).await;
                if let Ok((_, stored)) = &r {
                    let seqs: Vec<u64> = stored.iter().map(|s| s.stride.seq.get()).collect();
                    if seqs.is_empty() {
                        self.note(Note::Ingest {
                            s: session_id,
                            t: now_ms,
                            seqs: Vec::new(),
                        });
                    }
                    for chunk in seqs.chunks(crate::fanout::SEQS_PER_NOTE) {
                        self.note(Note::Ingest {
                            s: session_id,
                            t: now_ms,
                            seqs: chunk.to_vec(),
                        });
                    }
                }
                Outcome::Ingest(reply, session_id, r)
            }
            Command::SetAnchor {
                session_id,
                anchor,
                reply,
            } => {
                let r = self.set_anchor(session_id, &anchor).await;
                if r.is_ok() {
                    self.note(Note::Anchor { s: session_id });
                }
                Outcome::Anchor(reply, session_id, anchor, r)
            }
            Command::Event { change, reply } => {
                let r = self.event(&change).await;
                if let Ok(e) = &r {
                    self.note(Note::Event { e: e.id });
                }
                Outcome::Event(reply, change.responder, change.kind, r)
            }
            Command::Close {
                session_id,
                reason,
                now_ms,
                reply,
            } => {
                let r = self.close(session_id, reason, now_ms, overlay).await;
                if let Ok((_, Some(e))) = &r {
                    self.note(Note::Closed {
                        s: session_id,
                        e: e.id,
                    });
                }
                Outcome::Close(reply, session_id, r)
            }
            Command::Building {
                change,
                now_ms,
                reply,
            } => {
                let r = building::apply(self.conn.conn(), change, now_ms).await;
                if r.is_ok() {
                    self.note(Note::Building);
                }
                Outcome::Building(reply, r)
            }
        }
    }

    /// The session's state: from this transaction, from the cache, or from the database.
    async fn state(
        &mut self,
        id: i64,
        overlay: &HashMap<i64, SessionState>,
    ) -> Result<Option<SessionState>, sqlx::Error> {
        if let Some(s) = overlay.get(&id) {
            return Ok(Some(s.clone()));
        }
        let cached = self.sessions.get(&id);
        let shared = matches!(self.conn, store::Connection::Postgres(_));
        if !shared && let Some(s) = cached {
            return Ok(Some(s.clone()));
        }
        // on PostgreSQL the row is locked until the transaction ends (most often already,
        // with the transaction's other sessions)
        let row = match self.locked.remove(&id) {
            Some(row) => row,
            None => match sessions::writer_row(self.conn.conn(), id).await? {
                Some(row) => row,
                None => return Ok(None),
            },
        };
        if let Some(s) = cached
            && s.version.is_some()
            && s.version == row.version
        {
            return Ok(Some(s.clone()));
        }
        let stored = row.acked_through;
        let above = strides::seqs_above(self.conn.conn(), id, stored)
            .await?
            .into_iter()
            .collect();
        let (at, sums) =
            strides::sums_below(self.conn.conn(), id, stored.saturating_add(1)).await?;
        if at != stored {
            return Err(sqlx::Error::Decode(
                format!("session {id}: stride {stored} is counted as stored but has no sums")
                    .into(),
            ));
        }
        let mut state = SessionState {
            acked_through: stored,
            above,
            offset_ms: row.clock_offset_ms,
            closed: row.closed,
            sums,
            version: row.version,
            edge_t_s: None,
            first: None,
        };
        // repair: a contiguous run just above acked_through belongs to it
        state.insert(0);
        if state.acked_through > stored {
            state.sums =
                strides::fill_sums(self.conn.conn(), id, stored, state.acked_through, sums).await?;
        }
        Ok(Some(state))
    }

    async fn open_session(
        &mut self,
        request: &CreateSession,
        start: &Anchor,
        now_ms: i64,
        overlay: &mut HashMap<i64, SessionState>,
    ) -> Result<(SessionCreated, SessionRow), WriteError> {
        if let Some(client) = &request.client_session
            && let Some(mut row) =
                sessions::by_client_session(self.conn.conn(), request.responder.as_str(), client)
                    .await?
        {
            // an agent back on a session it closed: open again
            sessions::reopen(self.conn.conn(), row.id, now_ms).await?;
            row.closed_ms = None;
            row.close_reason = None;
            let mut state = self
                .state(row.id, overlay)
                .await?
                .ok_or(WriteError::NoSession(row.id))?;
            state.closed = false;
            overlay.insert(row.id, state.clone());
            let (gaps, gaps_truncated) = state.gaps();
            let created = SessionCreated {
                session_id: row.id,
                resumed: true,
                acked_through: state.acked_through,
                gaps,
                gaps_truncated,
            };
            return Ok((created, row));
        }
        // the agent opens its session as it starts: its start time is a first bound on its
        // clock (one its strides improve on)
        let offset_ms = now_ms.saturating_sub(request.agent_started_ms);
        let row = sessions::insert(self.conn.conn(), request, start, now_ms, offset_ms).await?;
        overlay.insert(
            row.id,
            SessionState {
                offset_ms: Some(offset_ms),
                ..SessionState::default()
            },
        );
        let created = SessionCreated {
            session_id: row.id,
            resumed: false,
            acked_through: 0,
            gaps: Vec::new(),
            gaps_truncated: false,
        };
        Ok((created, row))
    }

    async fn ingest(
        &mut self,
        session_id: i64,
        strides: Vec<WireStride>,
        now_ms: i64,
        overlay: &mut HashMap<i64, SessionState>,
    ) -> Result<(IngestAck, Vec<StoredStride>), WriteError> {
        let mut state = self
            .state(session_id, overlay)
            .await?
            .ok_or(WriteError::NoSession(session_id))?;
        if state.closed {
            return Err(WriteError::Closed(session_id));
        }
        let window = state
            .acked_through
            .saturating_add(strider_protocol::MAX_SEQ_AHEAD);
        if let Some(seq) = strides.iter().map(|s| s.seq.get()).find(|&q| q > window) {
            return Err(WriteError::SeqAhead {
                seq,
                acked_through: state.acked_through,
            });
        }
        // within the batch: the same seq twice must be the same stride
        let mut batch: HashMap<Seq, WireStride> = HashMap::with_capacity(strides.len());
        let mut duplicates = 0u64;
        for s in strides {
            match batch.get(&s.seq) {
                Some(prev) if *prev == s => duplicates += 1,
                Some(_) => return Err(WriteError::Conflict(s.seq.get())),
                None => {
                    batch.insert(s.seq, s);
                }
            }
        }
        let (mut known, mut fresh): (Vec<WireStride>, Vec<WireStride>) = batch
            .into_values()
            .partition(|s| state.contains(s.seq.get()));
        if !known.is_empty() {
            known.sort_by_key(|s| s.seq);
            self.check_duplicates(session_id, &known).await?;
            duplicates += known.len() as u64;
        }
        fresh.sort_by_key(|s| s.seq);
        let acked_before = state.acked_through;
        let times = self.check_times(session_id, &mut state, &fresh).await?;
        // the newest fresh stride left the agent least long ago: the best bound on its clock
        let offset_before = state.offset_ms;
        if let Some(newest) = fresh.iter().map(|s| s.agent_time_ms).max() {
            let candidate = now_ms.saturating_sub(newest);
            state.offset_ms = Some(state.offset_ms.map_or(candidate, |o| o.min(candidate)));
        }
        // the strides that extend the stored prefix have their sums at once; one that
        // reaches a stride stored above a gap leaves the rest to `fill_sums`
        let mut next = (state.acked_through + 1, state.sums);
        let stored: Vec<StoredStride> = fresh
            .into_iter()
            .map(|stride| {
                let sums = (stride.seq.get() == next.0).then(|| next.1.after(&stride));
                if let Some(sums) = sums {
                    next = (next.0 + 1, sums);
                }
                StoredStride {
                    step_ms: step_time(&stride, state.offset_ms, now_ms),
                    stride,
                    received_ms: now_ms,
                    sums,
                }
            })
            .collect();
        strides::insert_strides(self.conn.conn(), session_id, &stored).await?;
        for s in &stored {
            state.insert(s.stride.seq.get());
        }
        state.edge_t_s = times.get(&state.acked_through).map(|t| t.end).or(state
            .edge_t_s
            .filter(|_| state.acked_through == acked_before));
        let (summed_through, sums) = (next.0 - 1, next.1);
        state.sums = if state.acked_through > summed_through {
            strides::fill_sums(
                self.conn.conn(),
                session_id,
                summed_through,
                state.acked_through,
                sums,
            )
            .await?
        } else {
            sums
        };
        let row = sessions::Ingested {
            acked_through: state.acked_through,
            max_seq: state.max_seq(),
            now_ms,
            stored: !stored.is_empty(),
            last_step_ms: stored.iter().filter_map(|s| s.step_ms).max(),
            gait: stored
                .iter()
                .rev()
                .find_map(|s| s.stride.gait.map(|g| (s.stride.seq.get(), g))),
            clock_offset_ms: state.offset_ms.filter(|_| state.offset_ms != offset_before),
        };
        state.version = sessions::ingested(self.conn.conn(), session_id, &row).await?;
        let (gaps, gaps_truncated) = state.gaps();
        let ack = IngestAck {
            acked_through: state.acked_through,
            gaps,
            gaps_truncated,
            duplicates,
            stored: stored.len() as u64,
            server_time_ms: 0,
        };
        overlay.insert(session_id, state);
        Ok((ack, stored))
    }

    /// The time rules, for `fresh` (sorted by seq, none of them stored): a stride starts no
    /// earlier than the one before it (by seq, stored or in the batch) ended, and lies
    /// within [`MAX_SESSION_SPAN_S`] of the session's first stored stride. Returns the
    /// times it read: the fresh strides' and their stored neighbours'.
    async fn check_times(
        &mut self,
        session_id: i64,
        state: &mut SessionState,
        fresh: &[WireStride],
    ) -> Result<BTreeMap<u64, Times>, WriteError> {
        let Some(lowest) = fresh.first() else {
            return Ok(BTreeMap::new());
        };
        let mut times: BTreeMap<u64, Times> = fresh
            .iter()
            .map(|s| {
                let t = Times {
                    start: s.t_start_s,
                    end: s.t_end_s,
                    fresh: true,
                };
                (s.seq.get(), t)
            })
            .collect();
        // each fresh stride's stored neighbours: the one below (at worst the prefix's end)
        // and the one above (only above a gap)
        let mut wanted = BTreeSet::new();
        for s in fresh {
            let q = s.seq.get();
            let below = state.above.range(..q).next_back().copied();
            wanted.extend(below.or(Some(state.acked_through)).filter(|&b| b > 0));
            wanted.extend(state.above.range(q..).next().copied());
        }
        if let Some(end) = state.edge_t_s
            && wanted.remove(&state.acked_through)
        {
            let edge = Times {
                start: f64::NEG_INFINITY,
                end,
                fresh: false,
            };
            times.insert(state.acked_through, edge);
        }
        let wanted: Vec<Seq> = wanted
            .into_iter()
            .filter_map(|q| Seq::new(q).ok())
            .collect();
        for chunk in wanted.chunks(256) {
            for s in strides::among(self.conn.conn(), session_id, chunk).await? {
                let t = Times {
                    start: s.stride.t_start_s,
                    end: s.stride.t_end_s,
                    fresh: false,
                };
                times.insert(s.stride.seq.get(), t);
            }
        }
        let nothing_stored = state.acked_through == 0 && state.above.is_empty();
        if state.first.is_none() && !nothing_stored {
            state.first = strides::first(self.conn.conn(), session_id)
                .await?
                .map(|s| (s.stride.seq.get(), s.stride.t_start_s));
        }
        let t0 = state.first.map_or(lowest.t_start_s, |f| f.1);
        for s in fresh {
            for (field, value) in [("t_start_s", s.t_start_s), ("t_end_s", s.t_end_s)] {
                if (value - t0).abs() > MAX_SESSION_SPAN_S {
                    return Err(WriteError::TimeSpan {
                        seq: s.seq.get(),
                        field,
                        value,
                        first_s: t0,
                    });
                }
            }
        }
        let mut pairs = times.iter().peekable();
        while let Some((&prev_seq, prev)) = pairs.next() {
            if let Some(&(&seq, next)) = pairs.peek()
                && (prev.fresh || next.fresh)
                && next.start < prev.end
            {
                return Err(WriteError::TimesBackwards {
                    seq,
                    t_start_s: next.start,
                    prev_seq,
                    prev_t_end_s: prev.end,
                });
            }
        }
        if state.first.is_none_or(|f| lowest.seq.get() < f.0) {
            state.first = Some((lowest.seq.get(), lowest.t_start_s));
        }
        Ok(times)
    }

    /// Every stride of `known` must equal the stored one with its seq.
    async fn check_duplicates(
        &mut self,
        session_id: i64,
        known: &[WireStride],
    ) -> Result<(), WriteError> {
        for chunk in known.chunks(256) {
            let seqs: Vec<Seq> = chunk.iter().map(|s| s.seq).collect();
            let stored: HashMap<Seq, WireStride> =
                strides::among(self.conn.conn(), session_id, &seqs)
                    .await?
                    .into_iter()
                    .map(|s| (s.stride.seq, s.stride))
                    .collect();
            for s in chunk {
                if stored.get(&s.seq) != Some(s) {
                    return Err(WriteError::Conflict(s.seq.get()));
                }
            }
        }
        Ok(())
    }

    async fn set_anchor(&mut self, session_id: i64, a: &Anchor) -> Result<(), WriteError> {
        if !sessions::set_anchor(self.conn.conn(), session_id, a).await? {
            return Err(WriteError::NoSession(session_id));
        }
        Ok(())
    }

    async fn close(
        &mut self,
        session_id: i64,
        reason: CloseReason,
        now_ms: i64,
        overlay: &mut HashMap<i64, SessionState>,
    ) -> Result<(SessionClosed, Option<Event>), WriteError> {
        let mut state = self
            .state(session_id, overlay)
            .await?
            .ok_or(WriteError::NoSession(session_id))?;
        let (responder, closed) = sessions::closing(self.conn.conn(), session_id).await?;
        if let Some((closed_ms, reason)) = closed {
            // closed already: the same answer, nothing new stored
            return Ok((
                SessionClosed {
                    session_id,
                    closed_ms,
                    reason,
                },
                None,
            ));
        }
        sessions::close(self.conn.conn(), session_id, reason, now_ms).await?;
        let event = self
            .event(&MotionChange {
                responder,
                session_id,
                kind: AlarmKind::SignedOff,
                at_ms: now_ms,
            })
            .await?;
        state.closed = true;
        overlay.insert(session_id, state);
        Ok((
            SessionClosed {
                session_id,
                closed_ms: now_ms,
                reason,
            },
            Some(event),
        ))
    }

    async fn event(&mut self, change: &MotionChange) -> Result<Event, WriteError> {
        Ok(store::events::insert(
            self.conn.conn(),
            &change.responder,
            change.session_id,
            change.kind,
            change.at_ms,
        )
        .await?)
    }
}

/// When `stride` was a step, on the server's clock (ms): `None` when it is no step
/// ([`WireStride::is_step`]). The agent stamps each stride with its own clock as it makes
/// it; `offset_ms` is the least (receive time - agent time) seen in the session, an upper
/// bound on the agents' clock difference plus the quickest delivery, so the step's time is
/// at or just after when it happened. Never after it arrived (`now_ms`): a stride resent
/// or held up in an outbox moves nobody now.
pub fn step_time(stride: &WireStride, offset_ms: Option<i64>, now_ms: i64) -> Option<i64> {
    if !stride.is_step() {
        return None;
    }
    let on_server = offset_ms.map_or(now_ms, |o| stride.agent_time_ms.saturating_add(o));
    Some(on_server.min(now_ms))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ManualClock;
    use std::sync::atomic::{AtomicBool, Ordering};
    use strider_protocol::{HeadingSource, NorthReference, StrideFlags};

    fn stride(seq: u64) -> WireStride {
        WireStride {
            seq: Seq::new(seq).expect("a seq"),
            agent_time_ms: 1_000 * seq as i64,
            t_start_s: seq as f64,
            t_depart_s: seq as f64 + 0.3,
            t_end_s: seq as f64 + 1.0,
            dn_m: 0.7,
            de_m: 0.1,
            du_m: 0.0,
            heading_rad: 0.1,
            heading_source: HeadingSource::Gyroscope,
            flags: StrideFlags::NONE,
            gait: Some(strider_protocol::Gait::Walk),
        }
    }

    /// A writer over a fresh database whose flush is `sync`, with one open session.
    async fn writer_with(
        sync: SyncFn,
    ) -> (
        tempfile::TempDir,
        WriterHandle,
        Arc<Hub>,
        watch::Sender<bool>,
    ) {
        let dir = tempfile::tempdir().expect("tempdir");
        let conn = store::open_writer(&dir.path().join("w.db"))
            .await
            .expect("open");
        let hub = Arc::new(Hub::new(3.0, 64, 64));
        let (close, close_rx) = watch::channel(false);
        let (writer, _task) = spawn(
            conn,
            sync,
            Arc::clone(&hub),
            Arc::new(ManualClock::new(1_000)),
            Limits {
                capacity: 64,
                batch: 16,
                gather: Duration::ZERO,
                instance: None,
            },
            close_rx,
        );
        (dir, writer, hub, close)
    }

    async fn open(writer: &WriterHandle) -> i64 {
        let request = CreateSession {
            responder: "ann".parse().expect("a name"),
            agent_started_ms: 0,
            north: NorthReference::InitialHeading,
            client_session: None,
            entrance: None,
        };
        writer
            .open_session(request, Anchor::default(), 1_000)
            .await
            .expect("session")
            .session_id
    }

    /// A session row edited by hand to a negative `acked_through` is refused with an error
    /// that names it: no panic, no stride taken as a duplicate of nothing.
    #[tokio::test]
    async fn a_negative_stored_acked_through_is_an_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut conn = store::open_writer(&dir.path().join("w.db"))
            .await
            .expect("open");
        for sql in [
            "INSERT INTO responders (name, created_ms) VALUES ('ann', 0)",
            "INSERT INTO sessions (responder, agent_started_ms, north, created_ms, last_contact_ms, acked_through) \
             VALUES ('ann', 0, 'initial-heading', 0, 0, -1)",
        ] {
            conn.conn().execute(sql).await.expect("setup");
        }
        let (_close, close_rx) = watch::channel(false);
        let (writer, _task) = spawn(
            conn,
            Arc::new(|| Ok(())),
            Arc::new(Hub::new(3.0, 64, 64)),
            Arc::new(ManualClock::new(1_000)),
            Limits {
                capacity: 64,
                batch: 16,
                gather: Duration::ZERO,
                instance: None,
            },
            close_rx,
        );
        let e = writer
            .ingest(1, vec![stride(1)], 2_000)
            .await
            .expect_err("a stored value out of range");
        assert!(
            matches!(&e, ApiError::Internal(m) if m.contains("acked_through -1")),
            "{e:?}"
        );
        // the writer itself is fine: other sessions are written
        let id = open(&writer).await;
        let ack = writer
            .ingest(id, vec![stride(1)], 2_000)
            .await
            .expect("written");
        assert_eq!(ack.acked_through, 1);
    }

    #[tokio::test]
    async fn the_live_hub_hears_at_commit_and_the_caller_only_after_the_flush() {
        let open_gate = Arc::new(AtomicBool::new(true));
        let gate = Arc::clone(&open_gate);
        let flushes = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let counted = Arc::clone(&flushes);
        let sync: SyncFn = Arc::new(move || {
            counted.fetch_add(1, Ordering::SeqCst);
            while !gate.load(Ordering::SeqCst) {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            Ok(())
        });
        let (_dir, writer, hub, _close) = writer_with(sync).await;
        let id = open(&writer).await;
        let before = hub.seq();
        open_gate.store(false, Ordering::SeqCst);
        let w = writer.clone();
        let ack = tokio::spawn(async move { w.ingest(id, vec![stride(1)], 2_000).await });
        // the position reaches the hub while the flush is still held
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while hub.seq() == before {
            assert!(std::time::Instant::now() < deadline, "the hub never heard");
            tokio::time::sleep(std::time::Duration::from_millis(2)).await;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        assert!(!ack.is_finished(), "answered before the flush");
        open_gate.store(true, Ordering::SeqCst);
        let ack = ack.await.expect("task").expect("ack");
        assert_eq!((ack.acked_through, ack.stored), (1, 1));
        assert!(
            flushes.load(Ordering::SeqCst) >= 2,
            "one flush per answered commit"
        );
    }

    #[tokio::test]
    async fn a_failed_flush_fails_the_caller_and_every_write_after_it() {
        let failing = Arc::new(AtomicBool::new(false));
        let fail = Arc::clone(&failing);
        let sync: SyncFn = Arc::new(move || {
            if fail.load(Ordering::SeqCst) {
                Err(std::io::Error::other("disk gone"))
            } else {
                Ok(())
            }
        });
        let (_dir, writer, _hub, _close) = writer_with(sync).await;
        let id = open(&writer).await;
        assert!(!writer.failed());
        failing.store(true, Ordering::SeqCst);
        let e = writer
            .ingest(id, vec![stride(1)], 2_000)
            .await
            .expect_err("a failed flush is no acknowledgement");
        assert!(
            matches!(&e, ApiError::Internal(m) if m.contains("restarted")),
            "{e:?}"
        );
        assert!(writer.failed());
        // the disk answers again, but what it lost cannot be told: the retry is refused,
        // not acknowledged as a duplicate of a stride that may not be on the disk
        failing.store(false, Ordering::SeqCst);
        let e = writer
            .ingest(id, vec![stride(1)], 3_000)
            .await
            .expect_err("no write after a failed flush");
        assert!(matches!(&e, ApiError::Internal(_)), "{e:?}");
        let e = writer
            .ingest(id, vec![stride(2)], 3_000)
            .await
            .expect_err("no write after a failed flush");
        assert!(matches!(&e, ApiError::Internal(_)), "{e:?}");
    }

    #[tokio::test]
    async fn closing_answers_what_was_queued_after_its_flush() {
        let flushes = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let counted = Arc::clone(&flushes);
        let sync: SyncFn = Arc::new(move || {
            std::thread::sleep(std::time::Duration::from_millis(20));
            counted.fetch_add(1, Ordering::SeqCst);
            Ok(())
        });
        let (_dir, writer, hub, close) = writer_with(sync).await;
        let id = open(&writer).await;
        let pending: Vec<_> = (1..=5)
            .map(|seq| {
                let w = writer.clone();
                tokio::spawn(async move { w.ingest(id, vec![stride(seq)], 2_000).await })
            })
            .collect();
        // close once all five are committed (their answers wait for flushes)
        let committed = hub.seq() + 5;
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while hub.seq() < committed {
            assert!(std::time::Instant::now() < deadline, "never committed");
            tokio::time::sleep(std::time::Duration::from_millis(1)).await;
        }
        let _ = close.send(true);
        for p in pending {
            p.await
                .expect("task")
                .expect("queued before closing, so answered");
        }
        assert!(flushes.load(Ordering::SeqCst) >= 2);
    }

    #[test]
    fn an_answer_lists_the_lowest_hundred_gaps_and_says_there_are_more() {
        let mut s = SessionState::default();
        // 5000 holes: every even seq from 2 to 10 000 is stored
        for seq in (2..=10_000).step_by(2) {
            s.insert(seq);
        }
        let (gaps, more) = s.gaps();
        assert!(more);
        assert_eq!(gaps.len(), MAX_GAPS_LISTED);
        assert_eq!((gaps[0], gaps[99]), ([1, 1], [199, 199]));
        // filling the lowest brings the next ones into the list, down to the last
        for seq in (1..10_000).step_by(2).take(4_900) {
            s.insert(seq);
        }
        assert_eq!(s.acked_through, 9_800);
        let (gaps, more) = s.gaps();
        assert!(!more, "exactly 100 left");
        assert_eq!((gaps[0], gaps[99]), ([9_801, 9_801], [9_999, 9_999]));
    }

    #[test]
    fn acked_through_is_the_contiguous_prefix_and_gaps_the_holes_above() {
        let mut s = SessionState::default();
        for seq in [1, 2, 5, 6, 9] {
            s.insert(seq);
        }
        assert_eq!(s.acked_through, 2);
        assert_eq!(s.gaps(), (vec![[3, 4], [7, 8]], false));
        assert_eq!(s.max_seq(), 9);
        s.insert(3);
        s.insert(4);
        assert_eq!(s.acked_through, 6);
        assert_eq!(s.gaps(), (vec![[7, 8]], false));
        assert!(s.contains(5) && s.contains(9) && !s.contains(7));
    }
}
