//! The SQLite store: opening it (WAL, busy timeout, embedded migrations), the writer's
//! dedicated connection, the read pool, and the queries readers run.
//!
//! Every write goes through [`crate::writer`]; this module only reads, except for creating
//! tokens from the command line.

use crate::auth::{Principal, Role};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteRow, SqliteSynchronous,
};
use sqlx::{Connection, FromRow, SqliteConnection, SqlitePool};
use std::path::Path;
use std::time::Duration;
use strider_protocol::{
    Anchor, CloseReason, Gait, HeadingSource, NorthReference, Seq, StrideFlags, WireStride,
};

/// Makes every transaction committed so far durable (for the server: flush the WAL).
/// Called on a blocking thread, after one or more commits and before their callers hear.
pub type SyncFn = std::sync::Arc<dyn Fn() -> std::io::Result<()> + Send + Sync>;

/// The migrations in `migrations/`, embedded at build time.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations");

/// Why the store could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// SQLite refused.
    #[error("cannot open the database: {0}")]
    Sqlx(#[from] sqlx::Error),
    /// A migration failed.
    #[error("cannot migrate the database: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// The write-ahead log cannot be flushed to the disk.
    #[error("cannot flush the database's write-ahead log: {0}")]
    Durability(String),
}

fn options(path: &Path) -> SqliteConnectOptions {
    SqliteConnectOptions::new()
        .filename(path)
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        // FULL: a commit survives a power cut, not only a killed process (the server's
        // writer trades this for a group commit of its own, see `group_commit`)
        .synchronous(SqliteSynchronous::Full)
        .busy_timeout(Duration::from_secs(5))
        .foreign_keys(true)
}

/// Opens the writer's connection, creating the database and running the migrations.
pub async fn open_writer(path: &Path) -> Result<SqliteConnection, StoreError> {
    let mut conn = SqliteConnection::connect_with(&options(path)).await?;
    MIGRATOR.run(&mut conn).await?;
    // checkpoints run beside the writer (see `checkpoint_loop`), not inside its commits
    sqlx::query("PRAGMA wal_autocheckpoint = 0")
        .execute(&mut conn)
        .await?;
    Ok(conn)
}

/// Turns the server's write connection into the first half of a group commit (see
/// [`crate::writer`]): its commits stop waiting for the disk (`synchronous = NORMAL`), and
/// the returned flush (`fdatasync` of the WAL file, which SQLite names `<db>-wal`) makes
/// every commit so far durable. The WAL's directory entry is flushed once here.
pub async fn group_commit(conn: &mut SqliteConnection, path: &Path) -> Result<SyncFn, StoreError> {
    sqlx::query("PRAGMA synchronous = NORMAL")
        .execute(&mut *conn)
        .await?;
    // a write transaction that writes nothing still makes sure the WAL exists
    sqlx::query("BEGIN IMMEDIATE").execute(&mut *conn).await?;
    sqlx::query("COMMIT").execute(&mut *conn).await?;
    let mut wal = path.as_os_str().to_owned();
    wal.push("-wal");
    let wal = WalFile::open(std::path::PathBuf::from(wal))
        .map_err(|e| StoreError::Durability(e.to_string()))?;
    let flush = move || wal.sync();
    flush().map_err(|e| StoreError::Durability(e.to_string()))?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| StoreError::Durability(e.to_string()))?;
    Ok(std::sync::Arc::new(flush))
}

/// The WAL, held open from the start so that a write error the kernel reports once is
/// reported to this descriptor (a descriptor opened after the error would not see it).
/// SQLite keeps the file while the writer's connection is open; should it ever be a
/// different file at the path, it is opened again.
struct WalFile {
    path: std::path::PathBuf,
    file: std::sync::Mutex<std::fs::File>,
}

impl WalFile {
    fn open(path: std::path::PathBuf) -> std::io::Result<Self> {
        let file = std::fs::File::open(&path)?;
        Ok(Self {
            path,
            file: std::sync::Mutex::new(file),
        })
    }

    fn sync(&self) -> std::io::Result<()> {
        use std::os::unix::fs::MetadataExt;
        let mut file = self
            .file
            .lock()
            .map_err(|_| std::io::Error::other("the WAL's lock is poisoned"))?;
        if std::fs::metadata(&self.path)?.ino() != file.metadata()?.ino() {
            *file = std::fs::File::open(&self.path)?;
        }
        file.sync_data()
    }
}

/// Copies the WAL back into the database every `every` on a connection of its own, so that
/// no commit (and so no acknowledgement) waits for a checkpoint's fsyncs; stops when
/// `stop` turns true.
pub async fn checkpoint_loop(
    path: std::path::PathBuf,
    every: Duration,
    mut stop: tokio::sync::watch::Receiver<bool>,
) {
    let mut conn = match SqliteConnection::connect_with(&options(&path)).await {
        Ok(c) => c,
        Err(e) => {
            tracing::error!(error = %e, "cannot open the checkpoint connection");
            return;
        }
    };
    let mut tick = tokio::time::interval(every);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = stop.changed() => break,
        }
        if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(PASSIVE)")
            .execute(&mut conn)
            .await
        {
            tracing::warn!(error = %e, "checkpoint failed; will retry");
        }
    }
}

/// Opens the read pool (after [`open_writer`] migrated the database).
pub async fn open_readers(path: &Path, connections: u32) -> Result<SqlitePool, StoreError> {
    Ok(SqlitePoolOptions::new()
        .max_connections(connections.max(1))
        .connect_with(options(path).read_only(true))
        .await?)
}

/// Creates a token for `role` (agent tokens name their responder) and returns it; only
/// its SHA-256 is stored.
pub async fn create_token(
    conn: &mut SqliteConnection,
    role: Role,
    responder: Option<&str>,
    now_ms: i64,
) -> Result<String, sqlx::Error> {
    let token = crate::auth::new_token();
    let hash = crate::auth::hash_token(&token);
    let mut tx = conn.begin().await?;
    if let Some(name) = responder {
        sqlx::query(
            "INSERT INTO responders (name, created_ms) VALUES (?, ?) ON CONFLICT DO NOTHING",
        )
        .bind(name)
        .bind(now_ms)
        .execute(&mut *tx)
        .await?;
    }
    sqlx::query("INSERT INTO tokens (hash, role, responder, created_ms) VALUES (?, ?, ?, ?)")
        .bind(&hash[..])
        .bind(role.as_str())
        .bind(responder)
        .bind(now_ms)
        .execute(&mut *tx)
        .await?;
    tx.commit().await?;
    Ok(token)
}

/// The principal a token hash belongs to, if any.
pub async fn lookup_token(
    pool: &SqlitePool,
    hash: &[u8; 32],
) -> Result<Option<Principal>, sqlx::Error> {
    let row: Option<(String, Option<String>)> =
        sqlx::query_as("SELECT role, responder FROM tokens WHERE hash = ?")
            .bind(&hash[..])
            .fetch_optional(pool)
            .await?;
    Ok(
        row.and_then(|(role, responder)| match (role.as_str(), responder) {
            ("agent", Some(name)) => Some(Principal::Agent(name)),
            ("commander", _) => Some(Principal::Commander),
            _ => None,
        }),
    )
}

/// A session as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionRow {
    /// Its id.
    pub id: i64,
    /// The responder.
    pub responder: String,
    /// The agent's id for the run, if it gave one.
    pub client_session: Option<String>,
    /// What north means.
    pub north: NorthReference,
    /// When the server created it (ms).
    pub created_ms: i64,
    /// Last contact from its agent (ms, server clock).
    pub last_contact_ms: i64,
    /// Highest contiguous seq stored.
    pub acked_through: u64,
    /// Highest seq stored.
    pub max_seq: u64,
    /// The anchor.
    pub anchor: Anchor,
    /// When its agent closed it (ms, server clock); `None` while open.
    pub closed_ms: Option<i64>,
    /// Why.
    pub close_reason: Option<CloseReason>,
}

/// Columns of [`SessionRow`], in order.
pub const SESSION_COLUMNS: &str = "id, responder, client_session, north, created_ms, last_contact_ms, \
    acked_through, max_seq, anchor_north_m, anchor_east_m, anchor_up_m, anchor_rotation_deg, \
    anchor_floor, anchor_lat, anchor_lon, closed_ms, close_reason";

/// A stored name that no value of the column's type has: the database is not ours.
fn bad_name(column: &str, value: &str) -> sqlx::Error {
    sqlx::Error::Decode(format!("unknown {column} `{value}` in the database").into())
}

/// A stored integer `v` of `column` that must fit `T` (a sequence number or a counter): a
/// negative or too large stored value is a decode error that names the column, never a
/// silent zero.
pub(crate) fn counter<T: TryFrom<i64>>(v: i64, column: &str) -> Result<T, sqlx::Error> {
    T::try_from(v).map_err(|_| {
        sqlx::Error::Decode(format!("{column} {v} in the database is out of range").into())
    })
}

/// A session's columns, read by name ([`SESSION_COLUMNS`]), before their names are parsed
/// and their counters checked (the protocol's types know no SQL: the server converts).
#[derive(sqlx::FromRow)]
struct SessionRecord {
    id: i64,
    responder: String,
    client_session: Option<String>,
    north: String,
    created_ms: i64,
    last_contact_ms: i64,
    acked_through: i64,
    max_seq: i64,
    anchor_north_m: f64,
    anchor_east_m: f64,
    anchor_up_m: f64,
    anchor_rotation_deg: f64,
    anchor_floor: i32,
    anchor_lat: Option<f64>,
    anchor_lon: Option<f64>,
    closed_ms: Option<i64>,
    close_reason: Option<String>,
}

/// Reads a row selected with [`SESSION_COLUMNS`].
pub fn session_from_row(r: &SqliteRow) -> Result<SessionRow, sqlx::Error> {
    let s = SessionRecord::from_row(r)?;
    Ok(SessionRow {
        id: s.id,
        responder: s.responder,
        client_session: s.client_session,
        north: NorthReference::parse(&s.north).ok_or_else(|| bad_name("north", &s.north))?,
        created_ms: s.created_ms,
        last_contact_ms: s.last_contact_ms,
        acked_through: counter(s.acked_through, "acked_through")?,
        max_seq: counter(s.max_seq, "max_seq")?,
        anchor: Anchor {
            north_m: s.anchor_north_m,
            east_m: s.anchor_east_m,
            up_m: s.anchor_up_m,
            rotation_deg: s.anchor_rotation_deg,
            floor: s.anchor_floor,
            lat: s.anchor_lat,
            lon: s.anchor_lon,
        },
        closed_ms: s.closed_ms,
        close_reason: s
            .close_reason
            .map(|c| CloseReason::parse(&c).ok_or_else(|| bad_name("close_reason", &c)))
            .transpose()?,
    })
}

/// The session `id`.
pub async fn session(pool: &SqlitePool, id: i64) -> Result<Option<SessionRow>, sqlx::Error> {
    let sql = format!("SELECT {SESSION_COLUMNS} FROM sessions WHERE id = ?");
    let row = sqlx::query(&sql).bind(id).fetch_optional(pool).await?;
    row.as_ref().map(session_from_row).transpose()
}

/// Whether `responder` has a session with the agent's id `client_session` (one the agent
/// would resume, not open).
pub async fn has_client_session(
    pool: &SqlitePool,
    responder: &str,
    client_session: &str,
) -> Result<bool, sqlx::Error> {
    let row = sqlx::query("SELECT 1 FROM sessions WHERE responder = ? AND client_session = ?")
        .bind(responder)
        .bind(client_session)
        .fetch_optional(pool)
        .await?;
    Ok(row.is_some())
}

/// Every session of `responder`, oldest first.
pub async fn sessions_of(
    pool: &SqlitePool,
    responder: &str,
) -> Result<Vec<SessionRow>, sqlx::Error> {
    let sql = format!("SELECT {SESSION_COLUMNS} FROM sessions WHERE responder = ? ORDER BY id");
    let rows = sqlx::query(&sql).bind(responder).fetch_all(pool).await?;
    rows.iter().map(session_from_row).collect()
}

/// Every responder's latest session.
pub async fn latest_sessions(pool: &SqlitePool) -> Result<Vec<SessionRow>, sqlx::Error> {
    let sql = format!(
        "SELECT {SESSION_COLUMNS} FROM sessions WHERE id IN (SELECT MAX(id) FROM sessions GROUP BY responder)"
    );
    let rows = sqlx::query(&sql).fetch_all(pool).await?;
    rows.iter().map(session_from_row).collect()
}

/// Every session's id and responder.
pub async fn session_owners(pool: &SqlitePool) -> Result<Vec<(i64, String)>, sqlx::Error> {
    sqlx::query_as("SELECT id, responder FROM sessions")
        .fetch_all(pool)
        .await
}

/// A stride as stored: what the agent sent and when the server received it (ms).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StoredStride {
    /// The stride.
    pub stride: WireStride,
    /// When the server received it (ms, server clock).
    pub received_ms: i64,
    /// When it was a step (ms, server clock); `None`: no step
    /// ([`strider_protocol::WireStride::is_step`]).
    pub step_ms: Option<i64>,
}

/// Columns of a stride, read by name by [`stride_from_row`].
pub const STRIDE_COLUMNS: &str = "seq, agent_time_ms, t_start_s, t_depart_s, t_end_s, dn_m, de_m, du_m, \
    heading_rad, heading_source, flags, received_ms, gait, step_ms";

/// A stride's columns, read by name ([`STRIDE_COLUMNS`]), before their names are parsed.
#[derive(sqlx::FromRow)]
struct StrideRecord {
    seq: i64,
    agent_time_ms: i64,
    t_start_s: f64,
    t_depart_s: f64,
    t_end_s: f64,
    dn_m: f64,
    de_m: f64,
    du_m: f64,
    heading_rad: f64,
    heading_source: String,
    flags: i64,
    received_ms: i64,
    gait: Option<String>,
    step_ms: Option<i64>,
}

/// Reads a row selected with [`STRIDE_COLUMNS`].
pub fn stride_from_row(r: &SqliteRow) -> Result<StoredStride, sqlx::Error> {
    let s = StrideRecord::from_row(r)?;
    Ok(StoredStride {
        stride: WireStride {
            seq: counter::<Seq>(s.seq, "seq")?,
            agent_time_ms: s.agent_time_ms,
            t_start_s: s.t_start_s,
            t_depart_s: s.t_depart_s,
            t_end_s: s.t_end_s,
            dn_m: s.dn_m,
            de_m: s.de_m,
            du_m: s.du_m,
            heading_rad: s.heading_rad,
            heading_source: HeadingSource::parse(&s.heading_source)
                .ok_or_else(|| bad_name("heading_source", &s.heading_source))?,
            flags: StrideFlags::from_bits_retain(counter(s.flags, "flags")?),
            gait: s
                .gait
                .map(|g| Gait::parse(&g).ok_or_else(|| bad_name("gait", &g)))
                .transpose()?,
        },
        received_ms: s.received_ms,
        step_ms: s.step_ms,
    })
}

/// The strides of session `id` with seq at most `to_seq`, in seq order.
pub async fn strides(
    pool: &SqlitePool,
    id: i64,
    to_seq: Option<u64>,
) -> Result<Vec<StoredStride>, sqlx::Error> {
    let sql = format!(
        "SELECT {STRIDE_COLUMNS} FROM strides WHERE session_id = ? AND seq <= ? ORDER BY seq"
    );
    let to = to_seq.map_or(i64::MAX, |s| i64::try_from(s).unwrap_or(i64::MAX));
    let rows = sqlx::query(&sql).bind(id).bind(to).fetch_all(pool).await?;
    rows.iter().map(stride_from_row).collect()
}

/// Stored alarm events, oldest first, after event id `after_id`, optionally of one responder.
pub async fn events(
    pool: &SqlitePool,
    responder: Option<&str>,
    after_id: i64,
    limit: usize,
) -> Result<Vec<strider_protocol::live::Event>, sqlx::Error> {
    let limit = i64::try_from(limit).unwrap_or(i64::MAX);
    let rows = sqlx::query(
        "SELECT id, responder, session_id, kind, at_ms FROM events \
         WHERE id > ? AND (? IS NULL OR responder = ?) ORDER BY id LIMIT ?",
    )
    .bind(after_id)
    .bind(responder)
    .bind(responder)
    .bind(limit)
    .fetch_all(pool)
    .await?;
    rows.iter().map(event_from_row).collect()
}

/// Every event of `responder`, oldest first: what its PASS and contact alarms are now.
pub async fn responder_events(
    pool: &SqlitePool,
    responder: &str,
) -> Result<Vec<strider_protocol::live::Event>, sqlx::Error> {
    let rows = sqlx::query(
        "SELECT id, responder, session_id, kind, at_ms FROM events WHERE responder = ? ORDER BY id",
    )
    .bind(responder)
    .fetch_all(pool)
    .await?;
    rows.iter().map(event_from_row).collect()
}

/// The latest step of `responder` in any of its sessions (ms, server clock).
pub async fn last_step_ms(pool: &SqlitePool, responder: &str) -> Result<Option<i64>, sqlx::Error> {
    sqlx::query_scalar(
        "SELECT max(step_ms) FROM strides WHERE session_id IN \
         (SELECT id FROM sessions WHERE responder = ?)",
    )
    .bind(responder)
    .fetch_one(pool)
    .await
}

/// Where `responder`'s still time counts from when it has no later step: the start of the
/// first of its sessions up to `latest_id` after the last one its agent closed (its first
/// session's start, when none was closed). A session that ended without a word does not
/// restart the count.
pub async fn still_from_ms(
    pool: &SqlitePool,
    responder: &str,
    latest_id: i64,
) -> Result<Option<i64>, sqlx::Error> {
    sqlx::query_scalar(
        "SELECT min(created_ms) FROM sessions WHERE responder = ?1 AND id <= ?2 AND id > coalesce( \
         (SELECT max(id) FROM sessions WHERE responder = ?1 AND id < ?2 AND closed_ms IS NOT NULL), 0)",
    )
    .bind(responder)
    .bind(latest_id)
    .fetch_one(pool)
    .await
}

/// An event's columns, read by name.
#[derive(sqlx::FromRow)]
struct EventRecord {
    id: i64,
    responder: String,
    session_id: i64,
    kind: String,
    at_ms: i64,
}

fn event_from_row(r: &SqliteRow) -> Result<strider_protocol::live::Event, sqlx::Error> {
    let e = EventRecord::from_row(r)?;
    Ok(strider_protocol::live::Event {
        kind: strider_protocol::live::AlarmKind::parse(&e.kind)
            .ok_or_else(|| bad_name("kind", &e.kind))?,
        id: e.id,
        responder: e.responder,
        session_id: e.session_id,
        at_ms: e.at_ms,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh database (its file's folder kept alive by the first element) with one
    /// responder and one session, after `setup`; a writer's connection and a reader.
    async fn database(setup: &[&str]) -> (tempfile::TempDir, SqliteConnection, SqlitePool) {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let path = dir.path().join("strider.db");
        let mut conn = open_writer(&path).await.expect("the database opens");
        let session = [
            "INSERT INTO responders (name, created_ms) VALUES ('alice', 0)",
            "INSERT INTO sessions (responder, agent_started_ms, north, created_ms, last_contact_ms) \
             VALUES ('alice', 0, 'true', 0, 0)",
            // past the schema's own checks, as a hand edit can be
            "PRAGMA ignore_check_constraints = ON",
        ];
        for sql in session.iter().chain(setup) {
            sqlx::query(sql).execute(&mut conn).await.expect(sql);
        }
        let readers = open_readers(&path, 1).await.expect("a reader");
        (dir, conn, readers)
    }

    const STRIDE: &str = "INSERT INTO strides (session_id, seq, agent_time_ms, t_start_s, \
        t_depart_s, t_end_s, dn_m, de_m, du_m, heading_rad, heading_source, flags, received_ms) \
        VALUES (1, {seq}, 0, 0, 0.3, 1, 0.7, 0, 0, 0, 'gyroscope', {flags}, 0)";

    /// A hand-edited database with a counter out of its range is read as an error naming
    /// the column and the value, not as zero.
    #[tokio::test]
    async fn a_stored_counter_out_of_range_is_an_error_not_a_zero() {
        for (edit, expected) in [
            ("UPDATE sessions SET acked_through = -1", "acked_through -1"),
            ("UPDATE sessions SET max_seq = -3", "max_seq -3"),
        ] {
            let (_dir, _conn, readers) = database(&[edit]).await;
            let err = session(&readers, 1).await.expect_err(edit);
            assert!(err.to_string().contains(expected), "{err}");
        }
        for (seq, flags, expected) in [(-2, 0, "seq -2"), (1, 256, "flags 256")] {
            let edit = STRIDE
                .replace("{seq}", &seq.to_string())
                .replace("{flags}", &flags.to_string());
            let (_dir, _conn, readers) = database(&[&edit]).await;
            let err = strides(&readers, 1, None).await.expect_err(&edit);
            assert!(err.to_string().contains(expected), "{err}");
        }
        // and the same rows in range read back
        let edit = STRIDE.replace("{seq}", "1").replace("{flags}", "255");
        let (_dir, _conn, readers) = database(&[&edit]).await;
        let s = session(&readers, 1).await.unwrap().expect("the session");
        assert_eq!((s.acked_through, s.max_seq), (0, 0));
        let rows = strides(&readers, 1, None).await.unwrap();
        assert_eq!(
            (rows[0].stride.seq.get(), rows[0].stride.flags.bits()),
            (1, 255)
        );
    }

    /// An event of a kind the server does not know is an error, not a row left out.
    #[tokio::test]
    async fn an_unknown_event_kind_is_an_error_not_a_gap() {
        let (_dir, _conn, readers) = database(&[
            "INSERT INTO events (responder, session_id, kind, at_ms) VALUES ('alice', 1, 'tea-break', 5)",
        ])
        .await;
        let err = events(&readers, None, 0, 10)
            .await
            .expect_err("a decode error");
        assert!(err.to_string().contains("tea-break"), "{err}");
    }
}
