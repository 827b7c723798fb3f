//! The storage layer: every SQL statement and row type of the server. This module opens
//! the SQLite store (WAL, busy timeout, embedded migrations), the writer's dedicated
//! connection and the read pool; its submodules hold the statements, one per table:
//! [`sessions`], [`strides`], [`events`], [`tokens`] (the building's tables are in
//! [`crate::building`]).
//!
//! Every write goes through [`crate::writer`], which runs these statements on its own
//! connection inside its transactions; readers run the others on the pool. Tokens are also
//! written from the command line.

pub mod events;
pub mod sessions;
pub mod strides;
pub mod tokens;

pub use sessions::SessionRow;
pub use strides::{StoredStride, Sums};
pub use tokens::{create_token, lookup_token};

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Connection, SqliteConnection, SqlitePool};
use std::path::Path;
use std::time::Duration;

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

/// Opens the writer's connection, creating the database, running the migrations and
/// giving strides stored before the running sums existed their sums
/// ([`strides::backfill_sums`]).
pub async fn open_writer(path: &Path) -> Result<SqliteConnection, StoreError> {
    let mut conn = SqliteConnection::connect_with(&options(path)).await?;
    MIGRATOR.run(&mut conn).await?;
    strides::backfill_sums(&mut conn).await?;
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
            let err = sessions::session(&readers, 1).await.expect_err(edit);
            assert!(err.to_string().contains(expected), "{err}");
        }
        for (seq, flags, expected) in [(-2, 0, "seq -2"), (1, 256, "flags 256")] {
            let edit = STRIDE
                .replace("{seq}", &seq.to_string())
                .replace("{flags}", &flags.to_string());
            let (_dir, _conn, readers) = database(&[&edit]).await;
            let err = strides::first(&readers, 1).await.expect_err(&edit);
            assert!(err.to_string().contains(expected), "{err}");
        }
        // and the same rows in range read back
        let edit = STRIDE.replace("{seq}", "1").replace("{flags}", "255");
        let (_dir, _conn, readers) = database(&[&edit]).await;
        let s = sessions::session(&readers, 1)
            .await
            .unwrap()
            .expect("the session");
        assert_eq!((s.acked_through, s.max_seq), (0, 0));
        let rows = strides::range(&readers, 1, 0, u64::MAX, 100).await.unwrap();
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
        let err = events::events(&readers, None, 0, 10)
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
        let mut tx = conn.begin().await.expect("begin");
        for (i, kinds) in sequences.iter().enumerate() {
            let name = format!("r{i}");
            sqlx::query("INSERT INTO responders (name, created_ms) VALUES (?, 0)")
                .bind(&name)
                .execute(&mut *tx)
                .await
                .expect("a responder");
            for k in kinds {
                events::insert(&mut tx, &name, 1, *k, 0)
                    .await
                    .expect("an event");
            }
        }
        tx.commit().await.expect("commit");
        for (i, kinds) in sequences.iter().enumerate() {
            let deciding = events::deciding_events(&readers, &format!("r{i}"))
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
