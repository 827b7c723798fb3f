//! The storage layer: every SQL statement and row type of the server, on SQLite (the
//! embedded default: one file, one process) or PostgreSQL (several server instances on one
//! database), chosen by `--db` ([`Backend`]).
//!
//! Each statement is written once, with `$1`-style parameters both accept, and run through
//! [`on!`], which type-checks the same code once per backend's own sqlx driver; where the
//! two dialects differ the SQL says it in a form both read (`CASE` for SQLite's scalar
//! `max`). The submodules hold the statements, one per table: [`sessions`], [`strides`],
//! [`events`], [`tokens`] (the building's tables are in [`crate::building`]). The schema is
//! `migrations/sqlite` and `migrations/postgres`.
//!
//! Every write goes through [`crate::writer`], which runs these statements on its own
//! [`Connection`] inside its transactions; readers run the others on the [`Db`] pool.
//! Tokens are also written from the command line.

pub mod events;
pub mod sessions;
pub mod strides;
pub mod tokens;

pub use sessions::SessionRow;
pub use strides::{StoredStride, Sums};
pub use tokens::{create_token, lookup_token};

use sqlx::pool::PoolConnection;
use sqlx::postgres::{PgConnectOptions, PgPoolOptions};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Connection as _, PgConnection, PgPool, Postgres, Sqlite, SqliteConnection, SqlitePool};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Runs `$body` with `$c` bound to the backend's own connection (`&mut SqliteConnection`
/// or `&mut PgConnection`) and, optionally, `$db` to its sqlx database type: one
/// statement's code, type-checked once per backend.
macro_rules! on {
    ($conn:expr, |$c:ident| $body:expr) => {
        $crate::store::on!($conn, |$c, _Db| $body)
    };
    ($conn:expr, |$c:ident, $db:ident| $body:expr) => {
        match $conn {
            $crate::store::Conn::Sqlite($c) => {
                #[allow(dead_code)]
                type $db = ::sqlx::Sqlite;
                $body
            }
            $crate::store::Conn::Postgres($c) => {
                #[allow(dead_code)]
                type $db = ::sqlx::Postgres;
                $body
            }
        }
    };
}
pub(crate) use on;

/// Where the store is: a SQLite file (the default: `strider.db`, `sqlite:PATH`) or a
/// PostgreSQL database (`postgres://...` or `postgresql://...`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Backend {
    /// A SQLite file, created if missing.
    Sqlite(PathBuf),
    /// A PostgreSQL connection URL.
    Postgres(String),
}

impl std::str::FromStr for Backend {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.starts_with("postgres://") || s.starts_with("postgresql://") {
            PgConnectOptions::from_str(s).map_err(|e| format!("not a PostgreSQL URL: {e}"))?;
            return Ok(Self::Postgres(s.to_owned()));
        }
        let path = s
            .strip_prefix("sqlite://")
            .or_else(|| s.strip_prefix("sqlite:"))
            .unwrap_or(s);
        if path.is_empty() {
            return Err("the database is a file path or a postgres:// URL, got nothing".into());
        }
        Ok(Self::Sqlite(PathBuf::from(path)))
    }
}

impl std::fmt::Display for Backend {
    /// The file, or the URL without its password (for logs).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Sqlite(p) => write!(f, "{}", p.display()),
            Self::Postgres(url) => match url::Url::parse(url) {
                Ok(mut u) => {
                    if u.password().is_some() {
                        let _ = u.set_password(Some("***"));
                    }
                    write!(f, "{u}")
                }
                Err(_) => f.write_str("postgres://(unreadable URL)"),
            },
        }
    }
}

impl From<PathBuf> for Backend {
    fn from(p: PathBuf) -> Self {
        Self::Sqlite(p)
    }
}

impl From<&Path> for Backend {
    fn from(p: &Path) -> Self {
        Self::Sqlite(p.to_owned())
    }
}

impl From<&Backend> for Backend {
    fn from(b: &Backend) -> Self {
        b.clone()
    }
}

impl From<&PathBuf> for Backend {
    fn from(p: &PathBuf) -> Self {
        Self::Sqlite(p.clone())
    }
}

/// The readers' pool.
#[derive(Debug, Clone)]
pub enum Db {
    /// Read-only SQLite connections.
    Sqlite(SqlitePool),
    /// PostgreSQL connections.
    Postgres(PgPool),
}

/// A connection taken from a [`Db`].
#[derive(Debug)]
pub enum Pooled {
    /// SQLite.
    Sqlite(PoolConnection<Sqlite>),
    /// PostgreSQL.
    Postgres(PoolConnection<Postgres>),
}

impl Db {
    /// A connection from the pool.
    pub async fn acquire(&self) -> Result<Pooled, sqlx::Error> {
        Ok(match self {
            Self::Sqlite(p) => Pooled::Sqlite(p.acquire().await?),
            Self::Postgres(p) => Pooled::Postgres(p.acquire().await?),
        })
    }

    /// Closes the pool.
    pub async fn close(&self) {
        match self {
            Self::Sqlite(p) => p.close().await,
            Self::Postgres(p) => p.close().await,
        }
    }
}

impl Pooled {
    /// The connection, for a statement.
    pub fn conn(&mut self) -> Conn<'_> {
        match self {
            Self::Sqlite(c) => Conn::Sqlite(c),
            Self::Postgres(c) => Conn::Postgres(c),
        }
    }
}

/// A connection of its own (the writer's, the command line's).
#[derive(Debug)]
pub enum Connection {
    /// SQLite.
    Sqlite(SqliteConnection),
    /// PostgreSQL.
    Postgres(PgConnection),
}

impl Connection {
    /// The connection, for a statement.
    pub fn conn(&mut self) -> Conn<'_> {
        match self {
            Self::Sqlite(c) => Conn::Sqlite(c),
            Self::Postgres(c) => Conn::Postgres(c),
        }
    }

    /// Closes it.
    pub async fn close(self) -> Result<(), sqlx::Error> {
        match self {
            Self::Sqlite(c) => c.close().await,
            Self::Postgres(c) => c.close().await,
        }
    }
}

/// A borrowed connection of either backend: what every statement runs on.
#[derive(Debug)]
pub enum Conn<'c> {
    /// SQLite.
    Sqlite(&'c mut SqliteConnection),
    /// PostgreSQL.
    Postgres(&'c mut PgConnection),
}

impl Conn<'_> {
    /// The same connection for one more statement.
    pub fn reborrow(&mut self) -> Conn<'_> {
        match self {
            Self::Sqlite(c) => Conn::Sqlite(c),
            Self::Postgres(c) => Conn::Postgres(c),
        }
    }

    /// Whether it is PostgreSQL's.
    pub fn is_postgres(&self) -> bool {
        matches!(self, Self::Postgres(_))
    }

    /// Runs `sql` (no parameters, no rows). Boxed: the compiler cannot prove a caller's
    /// future `Send` through sqlx's generic executor otherwise (rust-lang/rust#102211).
    pub fn execute<'a>(
        &'a mut self,
        sql: &'static str,
    ) -> std::pin::Pin<Box<dyn std::future::Future<Output = Result<(), sqlx::Error>> + Send + 'a>>
    {
        Box::pin(async move {
            on!(self.reborrow(), |c| sqlx::Executor::execute(&mut *c, sql)
                .await
                .map(|_| ()))
        })
    }

    /// Begins a transaction: `BEGIN IMMEDIATE` on SQLite (the write lock at once, so that
    /// a transaction never fails half-way for want of it), `BEGIN` on PostgreSQL (rows are
    /// locked as they are written or selected `FOR UPDATE`).
    pub async fn begin(&mut self) -> Result<(), sqlx::Error> {
        let sql = if self.is_postgres() {
            "BEGIN"
        } else {
            "BEGIN IMMEDIATE"
        };
        self.execute(sql).await
    }

    /// Commits the transaction.
    pub async fn commit(&mut self) -> Result<(), sqlx::Error> {
        self.execute("COMMIT").await
    }

    /// Rolls the transaction back.
    pub async fn rollback(&mut self) -> Result<(), sqlx::Error> {
        self.execute("ROLLBACK").await
    }
}

/// Sends `payloads`, in order, on PostgreSQL's notification channel `channel`, delivered
/// to every listener when (and only if) the caller's transaction commits; nothing on
/// SQLite, where no other instance listens.
pub async fn notify(c: Conn<'_>, channel: &str, payloads: &[String]) -> Result<(), sqlx::Error> {
    match c {
        Conn::Sqlite(_) => Ok(()),
        Conn::Postgres(_) if payloads.is_empty() => Ok(()),
        // one statement for the transaction's notes, sent in their order
        Conn::Postgres(c) => sqlx::query(
            "SELECT pg_notify($1, p) FROM UNNEST($2::TEXT[]) WITH ORDINALITY AS n(p, i) ORDER BY i",
        )
        .bind(channel)
        .bind(payloads)
        .execute(&mut *c)
        .await
        .map(|_| ()),
    }
}

/// Makes every transaction committed so far durable (for the server: flush the WAL).
/// Called on a blocking thread, after one or more commits and before their callers hear.
pub type SyncFn = std::sync::Arc<dyn Fn() -> std::io::Result<()> + Send + Sync>;

/// The SQLite migrations in `migrations/sqlite`, embedded at build time.
pub static SQLITE_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations/sqlite");

/// The PostgreSQL migrations in `migrations/postgres`, embedded at build time.
pub static POSTGRES_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations/postgres");

/// Why the store could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The database refused.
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

fn pg_options(url: &str) -> Result<PgConnectOptions, sqlx::Error> {
    use std::str::FromStr;
    // every statement here is a lookup or a range by primary key, for which the generic
    // plan is the plan: planning each execution afresh was a sixth of PostgreSQL's time
    // under 1000 live agents (`cargo bench -p strider-server --bench instances`, perf)
    Ok(PgConnectOptions::from_str(url)?
        .application_name("strider-server")
        .options([("plan_cache_mode", "force_generic_plan")]))
}

/// Opens a connection of its own (the writer's), creating a SQLite database or migrating
/// either, and giving strides stored before the running sums existed their sums
/// ([`strides::backfill_sums`]). PostgreSQL's migrations take a lock of their own, so
/// instances starting together on one database migrate it once.
pub async fn open_writer(backend: impl Into<Backend>) -> Result<Connection, StoreError> {
    let mut conn = match &backend.into() {
        Backend::Sqlite(path) => {
            let mut conn = SqliteConnection::connect_with(&options(path)).await?;
            SQLITE_MIGRATOR.run(&mut conn).await?;
            // checkpoints run beside the writer (see `checkpoint_loop`), not inside its
            // commits
            sqlx::query("PRAGMA wal_autocheckpoint = 0")
                .execute(&mut conn)
                .await?;
            Connection::Sqlite(conn)
        }
        Backend::Postgres(url) => {
            let mut conn = PgConnection::connect_with(&pg_options(url)?).await?;
            POSTGRES_MIGRATOR.run(&mut conn).await?;
            Connection::Postgres(conn)
        }
    };
    strides::backfill_sums(conn.conn()).await?;
    Ok(conn)
}

/// What makes the writer's commits durable before their callers hear: on SQLite the
/// second half of its group commit ([`group_commit`]); on PostgreSQL nothing more, as
/// every `COMMIT` returns once it is on the disk (`synchronous_commit`, on by default).
pub async fn durability(conn: &mut Connection, backend: &Backend) -> Result<SyncFn, StoreError> {
    match (conn, backend) {
        (Connection::Sqlite(c), Backend::Sqlite(path)) => group_commit(c, path).await,
        _ => Ok(std::sync::Arc::new(|| Ok(()))),
    }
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
pub async fn open_readers(backend: &Backend, connections: u32) -> Result<Db, StoreError> {
    Ok(match backend {
        Backend::Sqlite(path) => Db::Sqlite(
            SqlitePoolOptions::new()
                .max_connections(connections.max(1))
                .connect_with(options(path).read_only(true))
                .await?,
        ),
        Backend::Postgres(url) => Db::Postgres(
            PgPoolOptions::new()
                .max_connections(connections.max(1))
                .connect_with(pg_options(url)?)
                .await?,
        ),
    })
}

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

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh database (its file's folder kept alive by the first element) with one
    /// responder and one session, after `setup`; a writer's connection and a reader.
    async fn database(setup: &[&str]) -> (tempfile::TempDir, Connection, Db) {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let path = dir.path().join("strider.db");
        let mut conn = open_writer(&path).await.expect("the database opens");
        let Connection::Sqlite(sqlite) = &mut conn else {
            panic!("a path opens SQLite");
        };
        let session = [
            "INSERT INTO responders (name, created_ms) VALUES ('alice', 0)",
            "INSERT INTO sessions (responder, agent_started_ms, north, created_ms, last_contact_ms) \
             VALUES ('alice', 0, 'true', 0, 0)",
            // past the schema's own checks, as a hand edit can be
            "PRAGMA ignore_check_constraints = ON",
        ];
        for sql in session.iter().chain(setup) {
            sqlx::query(sql).execute(&mut *sqlite).await.expect(sql);
        }
        let readers = open_readers(&Backend::from(&path), 1)
            .await
            .expect("a reader");
        (dir, conn, readers)
    }

    const STRIDE: &str = "INSERT INTO strides (session_id, seq, agent_time_ms, t_start_s, \
        t_depart_s, t_end_s, dn_m, de_m, du_m, heading_rad, heading_source, flags, received_ms) \
        VALUES (1, {seq}, 0, 0.0, 0.3, 1.0, 0.7, 0.0, 0.0, 0.0, 'gyroscope', {flags}, 0)";

    /// A hand-edited database with a counter out of its range is read as an error naming
    /// the column and the value, not as zero.
    #[tokio::test]
    async fn a_stored_counter_out_of_range_is_an_error_not_a_zero() {
        for (edit, expected) in [
            ("UPDATE sessions SET acked_through = -1", "acked_through -1"),
            ("UPDATE sessions SET max_seq = -3", "max_seq -3"),
        ] {
            let (_dir, _conn, readers) = database(&[edit]).await;
            let err = sessions::session(readers.acquire().await.expect("a connection").conn(), 1)
                .await
                .expect_err(edit);
            assert!(err.to_string().contains(expected), "{err}");
        }
        for (seq, flags, expected) in [(-2, 0, "seq -2"), (1, 256, "flags 256")] {
            let edit = STRIDE
                .replace("{seq}", &seq.to_string())
                .replace("{flags}", &flags.to_string());
            let (_dir, _conn, readers) = database(&[&edit]).await;
            let err = strides::first(readers.acquire().await.expect("a connection").conn(), 1)
                .await
                .expect_err(&edit);
            assert!(err.to_string().contains(expected), "{err}");
        }
        // and the same rows in range read back
        let edit = STRIDE.replace("{seq}", "1").replace("{flags}", "255");
        let (_dir, _conn, readers) = database(&[&edit]).await;
        let s = sessions::session(readers.acquire().await.expect("a connection").conn(), 1)
            .await
            .unwrap()
            .expect("the session");
        assert_eq!((s.acked_through, s.max_seq), (0, 0));
        let rows = strides::range(
            readers.acquire().await.expect("a connection").conn(),
            1,
            0,
            u64::MAX,
            100,
        )
        .await
        .unwrap();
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
        let err = events::events(
            readers.acquire().await.expect("a connection").conn(),
            None,
            0,
            10,
        )
        .await
        .expect_err("a decode error");
        assert!(err.to_string().contains("tea-break"), "{err}");
    }

    /// Replaying a responder's events from its last clear or restored contact (whichever is
    /// earlier) leaves the alarms that replaying all of them leaves: checked for every
    /// sequence of up to four events of the eight kinds.
    #[tokio::test]
    async fn the_deciding_events_leave_the_alarms_that_every_event_leaves() {
        use crate::hub::Alarms;
        use strider_protocol::live::AlarmKind::*;
        let kinds = [
            PreAlert,
            Alarm,
            Ack,
            Clear,
            LostContact,
            ContactAck,
            ContactRestored,
            SignedOff,
        ];
        let mut sequences = vec![Vec::new()];
        let mut last = vec![Vec::new()];
        for _ in 0..4 {
            last = last
                .iter()
                .flat_map(|seq: &Vec<_>| {
                    kinds.iter().map(move |k| {
                        let mut next = seq.clone();
                        next.push(*k);
                        next
                    })
                })
                .collect();
            sequences.extend(last.iter().cloned());
        }
        let (_dir, mut conn, readers) = database(&[]).await;
        let mut tx = conn.conn();
        tx.begin().await.expect("begin");
        for (i, kinds) in sequences.iter().enumerate() {
            let name = format!("r{i}");
            tokens::insert_responder(tx.reborrow(), &name, 0)
                .await
                .expect("a responder");
            for k in kinds {
                events::insert(tx.reborrow(), &name, 1, *k, 0)
                    .await
                    .expect("an event");
            }
        }
        tx.commit().await.expect("commit");
        for (i, kinds) in sequences.iter().enumerate() {
            let deciding = events::deciding_events(
                readers.acquire().await.expect("a connection").conn(),
                &format!("r{i}"),
            )
            .await
            .expect("read");
            assert_eq!(
                Alarms::replay(deciding.iter().map(|e| e.kind)),
                Alarms::replay(kinds.iter().copied()),
                "{kinds:?}"
            );
        }
        assert_eq!(sequences.len(), 1 + 8 + 64 + 512 + 4096);
    }
}
