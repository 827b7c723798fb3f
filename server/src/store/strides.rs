//! Strides exactly as the agent sent them, with the server's receive time, the step time,
//! and the running sums (the session-frame position) each one leads to.
//!
//! The sums of a stride are written once, when every seq below it is stored: in the same
//! INSERT when the stride extends the contiguous prefix, or by [`fill_sums`] when it closes
//! a gap (rows stored above a gap wait with NULL sums). So every row at or below a
//! session's `acked_through` has its sums, every row above has none, and a track page is
//! one indexed range query that adds nothing it did not read.

use super::counter;
use super::sessions::seq_i64;
use sqlx::sqlite::SqliteRow;
use sqlx::{FromRow, QueryBuilder, Sqlite, SqliteConnection, SqliteExecutor};
use strider_protocol::{Gait, HeadingSource, Seq, StrideFlags, WireStride};

/// Running sums over a session's strides in seq order (m), before the anchor: north, east,
/// up, and the horizontal distance. Added one stride at a time, in seq order, the same way
/// wherever they are computed, so that the track's positions agree bit for bit.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sums {
    /// North (m).
    pub north_m: f64,
    /// East (m).
    pub east_m: f64,
    /// Up (m).
    pub up_m: f64,
    /// Horizontal distance (m).
    pub distance_m: f64,
}

impl Sums {
    /// The sums after `w`.
    pub fn after(self, w: &WireStride) -> Self {
        Self {
            north_m: self.north_m + w.dn_m,
            east_m: self.east_m + w.de_m,
            up_m: self.up_m + w.du_m,
            distance_m: self.distance_m + w.length_m(),
        }
    }

    /// North, east, up (m).
    pub fn position(&self) -> [f64; 3] {
        [self.north_m, self.east_m, self.up_m]
    }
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
    /// The running sums it leads to; `None` while a seq below it is missing.
    pub sums: Option<Sums>,
}

/// Columns of a stride, read by name by [`stride_from_row`].
pub const STRIDE_COLUMNS: &str = "seq, agent_time_ms, t_start_s, t_depart_s, t_end_s, dn_m, de_m, du_m, \
    heading_rad, heading_source, flags, received_ms, gait, step_ms, sum_north_m, sum_east_m, sum_up_m, \
    sum_distance_m";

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
    sum_north_m: Option<f64>,
    sum_east_m: Option<f64>,
    sum_up_m: Option<f64>,
    sum_distance_m: Option<f64>,
}

/// Reads a row selected with [`STRIDE_COLUMNS`].
pub fn stride_from_row(r: &SqliteRow) -> Result<StoredStride, sqlx::Error> {
    let s = StrideRecord::from_row(r)?;
    let sums = match (s.sum_north_m, s.sum_east_m, s.sum_up_m, s.sum_distance_m) {
        (Some(north_m), Some(east_m), Some(up_m), Some(distance_m)) => Some(Sums {
            north_m,
            east_m,
            up_m,
            distance_m,
        }),
        (None, None, None, None) => None,
        _ => {
            return Err(sqlx::Error::Decode(
                format!("stride {} has some of its sums but not all", s.seq).into(),
            ));
        }
    };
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
                .ok_or_else(|| super::bad_name("heading_source", &s.heading_source))?,
            flags: StrideFlags::from_bits_retain(counter(s.flags, "flags")?),
            gait: s
                .gait
                .map(|g| Gait::parse(&g).ok_or_else(|| super::bad_name("gait", &g)))
                .transpose()?,
        },
        received_ms: s.received_ms,
        step_ms: s.step_ms,
        sums,
    })
}

/// Inserts `strides` into `session_id` as one multi-row INSERT, inside the caller's
/// transaction: how the writer stores a batch (and what the ingest benchmark's batched
/// baseline measures).
pub async fn insert_strides(
    conn: &mut SqliteConnection,
    session_id: i64,
    strides: &[StoredStride],
) -> Result<(), sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(format!(
        "INSERT INTO strides (session_id, {STRIDE_COLUMNS}) "
    ));
    q.push_values(strides, |mut b, s| {
        let w = &s.stride;
        b.push_bind(session_id)
            .push_bind(w.seq.as_i64())
            .push_bind(w.agent_time_ms)
            .push_bind(w.t_start_s)
            .push_bind(w.t_depart_s)
            .push_bind(w.t_end_s)
            .push_bind(w.dn_m)
            .push_bind(w.de_m)
            .push_bind(w.du_m)
            .push_bind(w.heading_rad)
            .push_bind(w.heading_source.as_str())
            .push_bind(i64::from(w.flags.bits()))
            .push_bind(s.received_ms)
            .push_bind(w.gait.map(Gait::as_str))
            .push_bind(s.step_ms)
            .push_bind(s.sums.map(|m| m.north_m))
            .push_bind(s.sums.map(|m| m.east_m))
            .push_bind(s.sums.map(|m| m.up_m))
            .push_bind(s.sums.map(|m| m.distance_m));
    });
    q.build().execute(&mut *conn).await.map(|_| ())
}

/// The stored strides of session `session_id` among `seqs`.
pub async fn among<'e>(
    db: impl SqliteExecutor<'e>,
    session_id: i64,
    seqs: &[Seq],
) -> Result<Vec<StoredStride>, sqlx::Error> {
    let mut q = QueryBuilder::<Sqlite>::new(format!(
        "SELECT {STRIDE_COLUMNS} FROM strides WHERE session_id = "
    ));
    q.push_bind(session_id).push(" AND seq IN (");
    let mut list = q.separated(", ");
    for s in seqs {
        list.push_bind(s.as_i64());
    }
    q.push(")");
    let rows = q.build().fetch_all(db).await?;
    rows.iter().map(stride_from_row).collect()
}

/// The seqs of session `session_id` stored above `seq`, in order.
pub async fn seqs_above<'e>(
    db: impl SqliteExecutor<'e>,
    session_id: i64,
    seq: u64,
) -> Result<Vec<u64>, sqlx::Error> {
    sqlx::query_scalar::<_, i64>(
        "SELECT seq FROM strides WHERE session_id = ? AND seq > ? ORDER BY seq",
    )
    .bind(session_id)
    .bind(seq_i64(seq))
    .fetch_all(db)
    .await?
    .into_iter()
    .map(|s| counter(s, "seq"))
    .collect()
}

/// The strides of session `session_id` with seq in `(after, through]`, in seq order, at
/// most `limit`.
pub async fn range<'e>(
    db: impl SqliteExecutor<'e>,
    session_id: i64,
    after: u64,
    through: u64,
    limit: usize,
) -> Result<Vec<StoredStride>, sqlx::Error> {
    let sql = format!(
        "SELECT {STRIDE_COLUMNS} FROM strides WHERE session_id = ? AND seq > ? AND seq <= ? \
         ORDER BY seq LIMIT ?"
    );
    let rows = sqlx::query(&sql)
        .bind(session_id)
        .bind(seq_i64(after))
        .bind(seq_i64(through))
        .bind(i64::try_from(limit).unwrap_or(i64::MAX))
        .fetch_all(db)
        .await?;
    rows.iter().map(stride_from_row).collect()
}

/// A track page's rows: as [`range`], without the rows that have their sums and end
/// outside `[from_t, to_t]` (s). Rows without sums all come back, whatever their time: the
/// positions of those after them are added from them.
pub async fn page<'e>(
    db: impl SqliteExecutor<'e>,
    session_id: i64,
    after: u64,
    through: u64,
    (from_t, to_t): (Option<f64>, Option<f64>),
    limit: usize,
) -> Result<Vec<StoredStride>, sqlx::Error> {
    let sql = format!(
        "SELECT {STRIDE_COLUMNS} FROM strides WHERE session_id = ? AND seq > ? AND seq <= ? \
         AND (sum_north_m IS NULL OR ((? IS NULL OR t_end_s >= ?) AND (? IS NULL OR t_end_s <= ?))) \
         ORDER BY seq LIMIT ?"
    );
    let rows = sqlx::query(&sql)
        .bind(session_id)
        .bind(seq_i64(after))
        .bind(seq_i64(through))
        .bind(from_t)
        .bind(from_t)
        .bind(to_t)
        .bind(to_t)
        .bind(i64::try_from(limit).unwrap_or(i64::MAX))
        .fetch_all(db)
        .await?;
    rows.iter().map(stride_from_row).collect()
}

/// The sums after the highest stride of session `session_id` below `seq` that has them,
/// with its seq (`(0, zero)` when none has).
pub async fn sums_below<'e>(
    db: impl SqliteExecutor<'e>,
    session_id: i64,
    seq: u64,
) -> Result<(u64, Sums), sqlx::Error> {
    let row: Option<(i64, f64, f64, f64, f64)> = sqlx::query_as(
        "SELECT seq, sum_north_m, sum_east_m, sum_up_m, sum_distance_m FROM strides \
         WHERE session_id = ? AND seq < ? AND sum_north_m IS NOT NULL ORDER BY seq DESC LIMIT 1",
    )
    .bind(session_id)
    .bind(seq_i64(seq))
    .fetch_optional(db)
    .await?;
    Ok(match row {
        None => (0, Sums::default()),
        Some((seq, north_m, east_m, up_m, distance_m)) => (
            counter(seq, "seq")?,
            Sums {
                north_m,
                east_m,
                up_m,
                distance_m,
            },
        ),
    })
}

/// The first stored stride of session `session_id`, if any.
pub async fn first<'e>(
    db: impl SqliteExecutor<'e>,
    session_id: i64,
) -> Result<Option<StoredStride>, sqlx::Error> {
    let sql =
        format!("SELECT {STRIDE_COLUMNS} FROM strides WHERE session_id = ? ORDER BY seq LIMIT 1");
    let row = sqlx::query(&sql)
        .bind(session_id)
        .fetch_optional(db)
        .await?;
    row.as_ref().map(stride_from_row).transpose()
}

/// Writes the sums of session `session_id`'s strides in `(after, through]` (all of which
/// are stored), going on from `base`, the sums at `after`; returns the sums at `through`.
/// Inside the caller's transaction; read and written a page at a time.
pub async fn fill_sums(
    conn: &mut SqliteConnection,
    session_id: i64,
    mut after: u64,
    through: u64,
    mut base: Sums,
) -> Result<Sums, sqlx::Error> {
    const PAGE: usize = 10_000;
    while after < through {
        let rows = range(&mut *conn, session_id, after, through, PAGE).await?;
        let Some(last) = rows.last() else {
            return Err(sqlx::Error::Protocol(format!(
                "session {session_id}: strides {}..={through} are counted as stored but are not",
                after + 1
            )));
        };
        after = last.stride.seq.get();
        for s in &rows {
            base = base.after(&s.stride);
            sqlx::query(
                "UPDATE strides SET sum_north_m = ?, sum_east_m = ?, sum_up_m = ?, sum_distance_m = ? \
                 WHERE session_id = ? AND seq = ?",
            )
            .bind(base.north_m)
            .bind(base.east_m)
            .bind(base.up_m)
            .bind(base.distance_m)
            .bind(session_id)
            .bind(s.stride.seq.as_i64())
            .execute(&mut *conn)
            .await?;
        }
    }
    Ok(base)
}

/// Gives the strides stored before the sums existed (the migration that added them) their
/// sums, once: each session whose stride at `acked_through` has none is filled from its
/// first stride in one transaction. Costs one indexed lookup per session when there is
/// nothing to do.
pub async fn backfill_sums(conn: &mut SqliteConnection) -> Result<(), sqlx::Error> {
    let todo: Vec<(i64, i64)> = sqlx::query_as(
        // per session, one lookup by primary key (a join lets SQLite scan the strides)
        "SELECT id, acked_through FROM sessions s WHERE acked_through > 0 AND EXISTS \
         (SELECT 1 FROM strides WHERE session_id = s.id AND seq = s.acked_through \
          AND sum_north_m IS NULL)",
    )
    .fetch_all(&mut *conn)
    .await?;
    for (id, acked) in todo {
        let started = std::time::Instant::now();
        let acked: u64 = counter(acked, "acked_through")?;
        let mut tx = sqlx::Connection::begin(&mut *conn).await?;
        fill_sums(&mut tx, id, 0, acked, Sums::default()).await?;
        tx.commit().await?;
        tracing::info!(
            session_id = id,
            strides = acked,
            elapsed_ms = started.elapsed().as_millis() as u64,
            "stored the running sums of a session stored before they existed"
        );
    }
    Ok(())
}
