//! Strides exactly as the agent sent them, with the server's receive time, the step time,
//! and the running sums (the session-frame position) each one leads to.
//!
//! The sums of a stride are written once, when every seq below it is stored: in the same
//! INSERT when the stride extends the contiguous prefix, or by [`fill_sums`] when it closes
//! a gap (rows stored above a gap wait with NULL sums). So every row at or below a
//! session's `acked_through` has its sums, every row above has none, and a track page is
//! one indexed range query that adds nothing it did not read.

use super::sessions::seq_i64;
use super::{Conn, counter, on};
use sqlx::QueryBuilder;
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

/// Columns of a stride, read by name into a [`StoredStride`].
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

/// A row selected with [`STRIDE_COLUMNS`], its names parsed and counters checked.
fn stride_from(s: StrideRecord) -> Result<StoredStride, sqlx::Error> {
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

/// Runs a SELECT of [`STRIDE_COLUMNS`] with the arguments bound, returning every row.
macro_rules! select_strides {
    ($c:expr, $sql:expr $(, $arg:expr)*) => {{
        let sql: String = $sql;
        let rows: Vec<StrideRecord> = on!($c, |c| {
            sqlx::query_as(&sql)$(.bind($arg))*.fetch_all(&mut *c).await
        })?;
        rows.into_iter().map(stride_from).collect::<Result<Vec<_>, sqlx::Error>>()
    }};
}

/// Rows per INSERT: a multi-row VALUES list of 64 binds 1,216 parameters, well inside
/// SQLite's limit, and larger lists were no faster.
const ROWS: usize = 64;

/// Inserts `strides` into `session_id` inside the caller's transaction: how the writer
/// stores a batch (and what the ingest benchmark's batched baseline measures): multi-row
/// INSERTs of [`ROWS`], except a longer batch on PostgreSQL, which goes in as one binary
/// `COPY` (twice as fast for 500 strides; a `COPY` costs two round trips to an INSERT's
/// one, so short batches, a live agent's, stay INSERTs; figures in `server/README.md`).
pub async fn insert_strides(
    c: Conn<'_>,
    session_id: i64,
    strides: &[StoredStride],
) -> Result<(), sqlx::Error> {
    match c {
        Conn::Postgres(c) if strides.len() > ROWS => copy_strides(c, session_id, strides).await,
        mut c => {
            for chunk in strides.chunks(ROWS) {
                on!(c.reborrow(), |c, Db| {
                    let mut q = QueryBuilder::<Db>::new(format!(
                        "INSERT INTO strides (session_id, {STRIDE_COLUMNS}) "
                    ));
                    q.push_values(chunk, |mut b, s| {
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
                    q.build().execute(&mut *c).await.map(|_| ())
                })?;
            }
            Ok(())
        }
    }
}

/// A batch on PostgreSQL as one binary `COPY`.
async fn copy_strides(
    c: &mut sqlx::PgConnection,
    session_id: i64,
    strides: &[StoredStride],
) -> Result<(), sqlx::Error> {
    let data = copy_rows(session_id, strides);
    let mut copy = c
        .copy_in_raw(&format!(
            "COPY strides (session_id, {STRIDE_COLUMNS}) FROM STDIN WITH (FORMAT binary)"
        ))
        .await?;
    match copy.send(data).await {
        Ok(_) => copy.finish().await.map(|_| ()),
        Err(e) => {
            // the connection stays usable for the caller's rollback
            let _ = copy.abort(e.to_string()).await;
            Err(e)
        }
    }
}

/// `strides` of `session_id` in PostgreSQL's binary COPY format, columns in the order of
/// [`STRIDE_COLUMNS`] after `session_id`: every number as the bits the server stores (no
/// decimal round trip), NULL as length -1.
fn copy_rows(session_id: i64, strides: &[StoredStride]) -> Vec<u8> {
    fn int(out: &mut Vec<u8>, v: Option<i64>) {
        match v {
            Some(v) => {
                out.extend_from_slice(&8i32.to_be_bytes());
                out.extend_from_slice(&v.to_be_bytes());
            }
            None => out.extend_from_slice(&(-1i32).to_be_bytes()),
        }
    }
    fn float(out: &mut Vec<u8>, v: Option<f64>) {
        match v {
            Some(v) => {
                out.extend_from_slice(&8i32.to_be_bytes());
                out.extend_from_slice(&v.to_bits().to_be_bytes());
            }
            None => out.extend_from_slice(&(-1i32).to_be_bytes()),
        }
    }
    fn text(out: &mut Vec<u8>, v: Option<&str>) {
        match v {
            Some(v) => {
                // the names are a few ASCII letters
                out.extend_from_slice(&(v.len() as i32).to_be_bytes());
                out.extend_from_slice(v.as_bytes());
            }
            None => out.extend_from_slice(&(-1i32).to_be_bytes()),
        }
    }
    const FIELDS: i16 = 19;
    let mut out = Vec::with_capacity(19 + strides.len() * (2 + 19 * 12 + 16));
    out.extend_from_slice(b"PGCOPY\n\xff\r\n\0");
    out.extend_from_slice(&0i32.to_be_bytes()); // flags: no OIDs
    out.extend_from_slice(&0i32.to_be_bytes()); // no header extension
    for s in strides {
        let w = &s.stride;
        out.extend_from_slice(&FIELDS.to_be_bytes());
        int(&mut out, Some(session_id));
        int(&mut out, Some(w.seq.as_i64()));
        int(&mut out, Some(w.agent_time_ms));
        for (_, v) in w.doubles() {
            float(&mut out, Some(v));
        }
        text(&mut out, Some(w.heading_source.as_str()));
        int(&mut out, Some(i64::from(w.flags.bits())));
        int(&mut out, Some(s.received_ms));
        text(&mut out, w.gait.map(Gait::as_str));
        int(&mut out, s.step_ms);
        let sums = s.sums.as_ref();
        float(&mut out, sums.map(|m| m.north_m));
        float(&mut out, sums.map(|m| m.east_m));
        float(&mut out, sums.map(|m| m.up_m));
        float(&mut out, sums.map(|m| m.distance_m));
    }
    out.extend_from_slice(&(-1i16).to_be_bytes());
    out
}

/// The stored strides of session `session_id` among `seqs`.
pub async fn among(
    c: Conn<'_>,
    session_id: i64,
    seqs: &[Seq],
) -> Result<Vec<StoredStride>, sqlx::Error> {
    let rows: Vec<StrideRecord> = on!(c, |c, Db| {
        let mut q = QueryBuilder::<Db>::new(format!(
            "SELECT {STRIDE_COLUMNS} FROM strides WHERE session_id = "
        ));
        q.push_bind(session_id).push(" AND seq IN (");
        let mut list = q.separated(", ");
        for s in seqs {
            list.push_bind(s.as_i64());
        }
        q.push(")");
        q.build_query_as().fetch_all(&mut *c).await
    })?;
    rows.into_iter().map(stride_from).collect()
}

/// A stride's columns with its session's id.
#[derive(sqlx::FromRow)]
struct KeyedRecord {
    session_id: i64,
    #[sqlx(flatten)]
    stride: StrideRecord,
}

/// The stored strides named by `keys` (session id, seq), with their sessions' ids, in no
/// particular order: what the notes of other instances name, read together. One query on
/// PostgreSQL (a join with the keys as arrays); one per session on SQLite.
pub async fn among_sessions(
    c: Conn<'_>,
    keys: &[(i64, Seq)],
) -> Result<Vec<(i64, StoredStride)>, sqlx::Error> {
    match c {
        Conn::Postgres(c) => {
            let (ids, seqs): (Vec<i64>, Vec<i64>) =
                keys.iter().map(|(s, q)| (*s, q.as_i64())).unzip();
            // one primary-key lookup per key, whatever the planner thinks of the arrays'
            // length or the table's: a plain join, planned while the table was small,
            // stayed a sequential scan as it grew (31 s behind, `--bench instances`)
            let sql = format!(
                "SELECT k.sid AS session_id, s.* FROM UNNEST($1::BIGINT[], $2::BIGINT[]) AS k(sid, q) \
                 CROSS JOIN LATERAL (SELECT {STRIDE_COLUMNS} FROM strides \
                 WHERE session_id = k.sid AND seq = k.q LIMIT 1) AS s"
            );
            let rows: Vec<KeyedRecord> = sqlx::query_as(&sql)
                .bind(ids)
                .bind(seqs)
                .fetch_all(&mut *c)
                .await?;
            rows.into_iter()
                .map(|r| Ok((r.session_id, stride_from(r.stride)?)))
                .collect()
        }
        mut c => {
            let mut by_session: std::collections::BTreeMap<i64, Vec<Seq>> = Default::default();
            for (s, q) in keys {
                by_session.entry(*s).or_default().push(*q);
            }
            let mut out = Vec::with_capacity(keys.len());
            for (s, seqs) in by_session {
                for chunk in seqs.chunks(256) {
                    out.extend(
                        among(c.reborrow(), s, chunk)
                            .await?
                            .into_iter()
                            .map(|r| (s, r)),
                    );
                }
            }
            Ok(out)
        }
    }
}

/// The seqs of session `session_id` stored above `seq`, in order.
pub async fn seqs_above(c: Conn<'_>, session_id: i64, seq: u64) -> Result<Vec<u64>, sqlx::Error> {
    let sql = "SELECT seq FROM strides WHERE session_id = $1 AND seq > $2 ORDER BY seq";
    let seqs: Vec<i64> = on!(c, |c| sqlx::query_scalar(sql)
        .bind(session_id)
        .bind(seq_i64(seq))
        .fetch_all(&mut *c)
        .await)?;
    seqs.into_iter().map(|s| counter(s, "seq")).collect()
}

/// The strides of session `session_id` with seq in `(after, through]`, in seq order, at
/// most `limit`.
pub async fn range(
    c: Conn<'_>,
    session_id: i64,
    after: u64,
    through: u64,
    limit: usize,
) -> Result<Vec<StoredStride>, sqlx::Error> {
    select_strides!(
        c,
        format!(
            "SELECT {STRIDE_COLUMNS} FROM strides WHERE session_id = $1 AND seq > $2 AND seq <= $3 \
             ORDER BY seq LIMIT $4"
        ),
        session_id,
        seq_i64(after),
        seq_i64(through),
        i64::try_from(limit).unwrap_or(i64::MAX)
    )
}

/// A track page's rows: as [`range`], without the rows that have their sums and end
/// outside `[from_t, to_t]` (s). Rows without sums all come back, whatever their time: the
/// positions of those after them are added from them.
pub async fn page(
    c: Conn<'_>,
    session_id: i64,
    after: u64,
    through: u64,
    (from_t, to_t): (Option<f64>, Option<f64>),
    limit: usize,
) -> Result<Vec<StoredStride>, sqlx::Error> {
    select_strides!(
        c,
        format!(
            "SELECT {STRIDE_COLUMNS} FROM strides WHERE session_id = $1 AND seq > $2 AND seq <= $3 \
             AND (sum_north_m IS NULL OR (($4 IS NULL OR t_end_s >= $4) AND ($5 IS NULL OR t_end_s <= $5))) \
             ORDER BY seq LIMIT $6"
        ),
        session_id,
        seq_i64(after),
        seq_i64(through),
        from_t,
        to_t,
        i64::try_from(limit).unwrap_or(i64::MAX)
    )
}

/// The sums after the highest stride of session `session_id` below `seq` that has them,
/// with its seq (`(0, zero)` when none has).
pub async fn sums_below(
    c: Conn<'_>,
    session_id: i64,
    seq: u64,
) -> Result<(u64, Sums), sqlx::Error> {
    let sql = "SELECT seq, sum_north_m, sum_east_m, sum_up_m, sum_distance_m FROM strides \
         WHERE session_id = $1 AND seq < $2 AND sum_north_m IS NOT NULL ORDER BY seq DESC LIMIT 1";
    let row: Option<(i64, f64, f64, f64, f64)> = on!(c, |c| sqlx::query_as(sql)
        .bind(session_id)
        .bind(seq_i64(seq))
        .fetch_optional(&mut *c)
        .await)?;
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
pub async fn first(c: Conn<'_>, session_id: i64) -> Result<Option<StoredStride>, sqlx::Error> {
    let rows = select_strides!(
        c,
        format!("SELECT {STRIDE_COLUMNS} FROM strides WHERE session_id = $1 ORDER BY seq LIMIT 1"),
        session_id
    )?;
    Ok(rows.into_iter().next())
}

/// Writes the sums of session `session_id`'s strides in `(after, through]` (all of which
/// are stored), going on from `base`, the sums at `after`; returns the sums at `through`.
/// Inside the caller's transaction; read and written a page at a time.
pub async fn fill_sums(
    mut c: Conn<'_>,
    session_id: i64,
    mut after: u64,
    through: u64,
    mut base: Sums,
) -> Result<Sums, sqlx::Error> {
    const PAGE: usize = 10_000;
    let sql = "UPDATE strides SET sum_north_m = $1, sum_east_m = $2, sum_up_m = $3, \
         sum_distance_m = $4 WHERE session_id = $5 AND seq = $6";
    while after < through {
        let rows = range(c.reborrow(), session_id, after, through, PAGE).await?;
        let Some(last) = rows.last() else {
            return Err(sqlx::Error::Protocol(format!(
                "session {session_id}: strides {}..={through} are counted as stored but are not",
                after + 1
            )));
        };
        after = last.stride.seq.get();
        for s in &rows {
            base = base.after(&s.stride);
            on!(c.reborrow(), |c| sqlx::query(sql)
                .bind(base.north_m)
                .bind(base.east_m)
                .bind(base.up_m)
                .bind(base.distance_m)
                .bind(session_id)
                .bind(s.stride.seq.as_i64())
                .execute(&mut *c)
                .await
                .map(|_| ()))?;
        }
    }
    Ok(base)
}

/// Gives the strides stored before the sums existed (the migration that added them) their
/// sums, once: each session whose stride at `acked_through` has none is filled from its
/// first stride in one transaction. Costs one indexed lookup per session when there is
/// nothing to do.
pub async fn backfill_sums(mut c: Conn<'_>) -> Result<(), sqlx::Error> {
    // per session, one lookup by primary key (a join lets SQLite scan the strides)
    let sql = "SELECT id, acked_through FROM sessions s WHERE acked_through > 0 AND EXISTS \
         (SELECT 1 FROM strides WHERE session_id = s.id AND seq = s.acked_through \
          AND sum_north_m IS NULL)";
    let todo: Vec<(i64, i64)> = on!(c.reborrow(), |c| sqlx::query_as(sql)
        .fetch_all(&mut *c)
        .await)?;
    for (id, acked) in todo {
        let started = std::time::Instant::now();
        let acked: u64 = counter(acked, "acked_through")?;
        c.begin().await?;
        fill_sums(c.reborrow(), id, 0, acked, Sums::default()).await?;
        c.commit().await?;
        tracing::info!(
            session_id = id,
            strides = acked,
            elapsed_ms = started.elapsed().as_millis() as u64,
            "stored the running sums of a session stored before they existed"
        );
    }
    Ok(())
}
