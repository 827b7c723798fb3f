//! Sessions: one agent run of one responder, its anchor, its counters and what the live
//! state needs of it (latest stride, latest step, latest motion class), kept on the row
//! as strides are committed so that nothing has to read the strides to know them.

use super::{Conn, bad_name, counter, on};
use strider_protocol::{Anchor, CloseReason, CreateSession, Gait, NorthReference};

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
    /// When its latest stride arrived (ms, server clock).
    pub last_stride_ms: Option<i64>,
    /// Its latest step (ms, server clock).
    pub last_step_ms: Option<i64>,
    /// The motion class of its highest seq that has one, and that seq.
    pub gait: Option<(u64, Gait)>,
}

/// Columns of [`SessionRow`], in order.
pub const SESSION_COLUMNS: &str = "id, responder, client_session, north, created_ms, last_contact_ms, \
    acked_through, max_seq, anchor_north_m, anchor_east_m, anchor_up_m, anchor_rotation_deg, \
    anchor_floor, anchor_lat, anchor_lon, closed_ms, close_reason, last_stride_ms, last_step_ms, \
    gait, gait_seq";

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
    last_stride_ms: Option<i64>,
    last_step_ms: Option<i64>,
    gait: Option<String>,
    gait_seq: Option<i64>,
}

/// A row selected with [`SESSION_COLUMNS`], its names parsed and counters checked.
fn session_from(s: SessionRecord) -> Result<SessionRow, sqlx::Error> {
    let gait = match (s.gait, s.gait_seq) {
        (Some(g), Some(seq)) => Some((
            counter(seq, "gait_seq")?,
            Gait::parse(&g).ok_or_else(|| bad_name("gait", &g))?,
        )),
        _ => None,
    };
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
        last_stride_ms: s.last_stride_ms,
        last_step_ms: s.last_step_ms,
        gait,
    })
}

/// Runs a SELECT of [`SESSION_COLUMNS`] with `bind` applied, returning every row.
macro_rules! select_sessions {
    ($c:expr, $sql:expr $(, $arg:expr)*) => {{
        let sql: String = $sql;
        let rows: Vec<SessionRecord> = on!($c, |c| {
            sqlx::query_as(&sql)$(.bind($arg))*.fetch_all(&mut *c).await
        })?;
        rows.into_iter().map(session_from).collect::<Result<Vec<_>, sqlx::Error>>()
    }};
}

/// The session `id`.
pub async fn session(c: Conn<'_>, id: i64) -> Result<Option<SessionRow>, sqlx::Error> {
    let rows = select_sessions!(
        c,
        format!("SELECT {SESSION_COLUMNS} FROM sessions WHERE id = $1"),
        id
    )?;
    Ok(rows.into_iter().next())
}

/// Whether `responder` has a session with the agent's id `client_session` (one the agent
/// would resume, not open).
pub async fn has_client_session(
    c: Conn<'_>,
    responder: &str,
    client_session: &str,
) -> Result<bool, sqlx::Error> {
    let sql = "SELECT id FROM sessions WHERE responder = $1 AND client_session = $2";
    let row: Option<i64> = on!(c, |c| sqlx::query_scalar(sql)
        .bind(responder)
        .bind(client_session)
        .fetch_optional(&mut *c)
        .await)?;
    Ok(row.is_some())
}

/// Every session of `responder`, oldest first.
pub async fn sessions_of(c: Conn<'_>, responder: &str) -> Result<Vec<SessionRow>, sqlx::Error> {
    select_sessions!(
        c,
        format!("SELECT {SESSION_COLUMNS} FROM sessions WHERE responder = $1 ORDER BY id"),
        responder
    )
}

/// Every responder's latest session.
pub async fn latest_sessions(c: Conn<'_>) -> Result<Vec<SessionRow>, sqlx::Error> {
    select_sessions!(
        c,
        format!(
            "SELECT {SESSION_COLUMNS} FROM sessions \
             WHERE id IN (SELECT max(id) FROM sessions GROUP BY responder)"
        )
    )
}

/// Every session's id and responder.
pub async fn session_owners(c: Conn<'_>) -> Result<Vec<(i64, String)>, sqlx::Error> {
    on!(c, |c| sqlx::query_as("SELECT id, responder FROM sessions")
        .fetch_all(&mut *c)
        .await)
}

/// The latest step of `responder` in any of its sessions (ms, server clock).
pub async fn last_step_ms(c: Conn<'_>, responder: &str) -> Result<Option<i64>, sqlx::Error> {
    let sql = "SELECT max(last_step_ms) FROM sessions WHERE responder = $1";
    on!(c, |c| sqlx::query_scalar(sql)
        .bind(responder)
        .fetch_one(&mut *c)
        .await)
}

/// Where `responder`'s still time counts from when it has no later step: the start of the
/// first of its sessions up to `latest_id` after the last one its agent closed (its first
/// session's start, when none was closed). A session that ended without a word does not
/// restart the count.
pub async fn still_from_ms(
    c: Conn<'_>,
    responder: &str,
    latest_id: i64,
) -> Result<Option<i64>, sqlx::Error> {
    let sql = "SELECT min(created_ms) FROM sessions WHERE responder = $1 AND id <= $2 AND id > coalesce( \
         (SELECT max(id) FROM sessions WHERE responder = $1 AND id < $2 AND closed_ms IS NOT NULL), 0)";
    on!(c, |c| sqlx::query_scalar(sql)
        .bind(responder)
        .bind(latest_id)
        .fetch_one(&mut *c)
        .await)
}

// The writer's statements, run on its connection inside its transaction.

/// What the writer keeps of a session between transactions, as stored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WriterRow {
    /// Highest contiguous seq stored.
    pub acked_through: u64,
    /// The agent's clock on the server's (ms), once known.
    pub clock_offset_ms: Option<i64>,
    /// Closed by its agent.
    pub closed: bool,
    /// On PostgreSQL, the row's version: its `xmin`, the transaction that last wrote it,
    /// which every write of the session by any instance changes. `None` on SQLite.
    pub version: Option<i64>,
}

/// The row version PostgreSQL gives a session row (`xmin`, a transaction id, as a number);
/// SQLite has none.
fn version_column(c: &Conn<'_>) -> &'static str {
    if c.is_postgres() {
        "xmin::text::bigint"
    } else {
        "NULL"
    }
}

/// The columns of a [`WriterRow`], read by name.
#[derive(sqlx::FromRow)]
struct WriterRecord {
    id: i64,
    acked_through: i64,
    clock_offset_ms: Option<i64>,
    closed_ms: Option<i64>,
    version: Option<i64>,
}

impl WriterRecord {
    fn parse(self) -> Result<(i64, WriterRow), sqlx::Error> {
        Ok((
            self.id,
            WriterRow {
                acked_through: counter(self.acked_through, "acked_through")?,
                clock_offset_ms: self.clock_offset_ms,
                closed: self.closed_ms.is_some(),
                version: self.version,
            },
        ))
    }
}

/// The writer's view of session `id`; on PostgreSQL the row stays locked until the
/// transaction ends, so that instances writing the same session (an agent that moved
/// from one to another) take turns.
pub async fn writer_row(mut c: Conn<'_>, id: i64) -> Result<Option<WriterRow>, sqlx::Error> {
    let lock = if c.is_postgres() { " FOR UPDATE" } else { "" };
    let sql = format!(
        "SELECT id, acked_through, clock_offset_ms, closed_ms, {} AS version FROM sessions \
         WHERE id = $1{lock}",
        version_column(&c)
    );
    let row: Option<WriterRecord> = on!(c.reborrow(), |c| {
        sqlx::query_as(&sql).bind(id).fetch_optional(&mut *c).await
    })?;
    row.map(|r| r.parse().map(|(_, row)| row)).transpose()
}

/// The writer's view of sessions `ids` (sorted), each row locked until the transaction
/// ends, taken in id order: two instances' transactions that share sessions wait for each
/// other rather than deadlock. PostgreSQL only (SQLite's one writer needs no row locks):
/// empty on SQLite.
pub async fn writer_rows(
    c: Conn<'_>,
    ids: &[i64],
) -> Result<std::collections::HashMap<i64, WriterRow>, sqlx::Error> {
    let Conn::Postgres(c) = c else {
        return Ok(Default::default());
    };
    let rows: Vec<WriterRecord> = sqlx::query_as(
        "SELECT id, acked_through, clock_offset_ms, closed_ms, xmin::text::bigint AS version \
         FROM sessions WHERE id = ANY($1) ORDER BY id FOR UPDATE",
    )
    .bind(ids)
    .fetch_all(&mut *c)
    .await?;
    rows.into_iter().map(WriterRecord::parse).collect()
}

/// `responder`'s session with the agent's id `client_session`, if any.
pub async fn by_client_session(
    c: Conn<'_>,
    responder: &str,
    client_session: &str,
) -> Result<Option<SessionRow>, sqlx::Error> {
    let rows = select_sessions!(
        c,
        format!(
            "SELECT {SESSION_COLUMNS} FROM sessions WHERE responder = $1 AND client_session = $2"
        ),
        responder,
        client_session
    )?;
    Ok(rows.into_iter().next())
}

/// `column = the greater of column and $n` in both dialects (SQLite's two-argument `max`
/// is PostgreSQL's `GREATEST`).
fn at_least(column: &str, n: u8) -> String {
    format!("{column} = CASE WHEN {column} > ${n} THEN {column} ELSE ${n} END")
}

/// As [`at_least`] for a nullable column and parameter: a NULL parameter changes nothing,
/// a NULL column takes the parameter.
fn at_least_nullable(column: &str, n: u8) -> String {
    format!(
        "{column} = CASE WHEN ${n} IS NULL THEN {column} \
         WHEN {column} IS NULL OR ${n} > {column} THEN ${n} ELSE {column} END"
    )
}

/// Opens session `id` again (its agent is back on it) with contact at `now_ms`.
pub async fn reopen(c: Conn<'_>, id: i64, now_ms: i64) -> Result<(), sqlx::Error> {
    let sql = format!(
        "UPDATE sessions SET {}, closed_ms = NULL, close_reason = NULL WHERE id = $2",
        at_least("last_contact_ms", 1)
    );
    on!(c, |c| sqlx::query(&sql)
        .bind(now_ms)
        .bind(id)
        .execute(&mut *c)
        .await
        .map(|_| ()))
}

/// Creates the session `request` asks for (and its responder), starting at `start`, with
/// the agent's clock first bounded by `clock_offset_ms`.
pub async fn insert(
    mut c: Conn<'_>,
    request: &CreateSession,
    start: &Anchor,
    now_ms: i64,
    clock_offset_ms: i64,
) -> Result<SessionRow, sqlx::Error> {
    super::tokens::insert_responder(c.reborrow(), request.responder.as_str(), now_ms).await?;
    let sql = format!(
        "INSERT INTO sessions (responder, client_session, agent_started_ms, north, created_ms, last_contact_ms, \
         clock_offset_ms, entrance, anchor_north_m, anchor_east_m, anchor_up_m, anchor_rotation_deg, anchor_floor, \
         anchor_lat, anchor_lon) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15) \
         RETURNING {SESSION_COLUMNS}"
    );
    let row: SessionRecord = on!(c, |c| sqlx::query_as(&sql)
        .bind(request.responder.as_str())
        .bind(&request.client_session)
        .bind(request.agent_started_ms)
        .bind(request.north.as_str())
        .bind(now_ms)
        .bind(now_ms)
        .bind(clock_offset_ms)
        .bind(&request.entrance)
        .bind(start.north_m)
        .bind(start.east_m)
        .bind(start.up_m)
        .bind(start.rotation_deg)
        .bind(start.floor)
        .bind(start.lat)
        .bind(start.lon)
        .fetch_one(&mut *c)
        .await)?;
    session_from(row)
}

/// What an ingest changes on its session's row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ingested {
    /// Highest contiguous seq stored, now.
    pub acked_through: u64,
    /// Highest seq stored, now.
    pub max_seq: u64,
    /// When the batch arrived (ms, server clock): contact.
    pub now_ms: i64,
    /// Whether it stored any stride (its arrival is then the latest stride's).
    pub stored: bool,
    /// Its latest step (ms, server clock).
    pub last_step_ms: Option<i64>,
    /// Its highest seq with a motion class, and the class.
    pub gait: Option<(u64, Gait)>,
    /// The agent's clock on the server's, when this batch changed it.
    pub clock_offset_ms: Option<i64>,
}

/// Records an ingest on session `id`'s row, and returns the row's new version
/// ([`WriterRow::version`]). The latest stride, step and motion class only move forward.
pub async fn ingested(c: Conn<'_>, id: i64, i: &Ingested) -> Result<Option<i64>, sqlx::Error> {
    let stride_ms = i.stored.then_some(i.now_ms);
    let (gait_seq, gait) = i.gait.map_or((None, None), |(seq, g)| {
        (Some(seq_i64(seq)), Some(g.as_str()))
    });
    let sql = format!(
        "UPDATE sessions SET acked_through = $1, max_seq = $2, {}, {}, {}, \
         gait = CASE WHEN $6 > coalesce(gait_seq, 0) THEN $7 ELSE gait END, \
         gait_seq = CASE WHEN $6 > coalesce(gait_seq, 0) THEN $6 ELSE gait_seq END, \
         clock_offset_ms = coalesce($8, clock_offset_ms) \
         WHERE id = $9 RETURNING {}",
        at_least("last_contact_ms", 3),
        at_least_nullable("last_stride_ms", 4),
        at_least_nullable("last_step_ms", 5),
        version_column(&c),
    );
    on!(c, |c| sqlx::query_scalar::<_, Option<i64>>(&sql)
        .bind(seq_i64(i.acked_through))
        .bind(seq_i64(i.max_seq))
        .bind(i.now_ms)
        .bind(stride_ms)
        .bind(i.last_step_ms)
        .bind(gait_seq)
        .bind(gait)
        .bind(i.clock_offset_ms)
        .bind(id)
        .fetch_optional(&mut *c)
        .await
        .map(Option::flatten))
}

/// A seq or counter as the databases' integer (they are all below 2^63, by their types).
pub(crate) fn seq_i64(v: u64) -> i64 {
    i64::try_from(v).unwrap_or(i64::MAX)
}

/// Sets session `id`'s anchor; false when there is no such session.
pub async fn set_anchor(c: Conn<'_>, id: i64, a: &Anchor) -> Result<bool, sqlx::Error> {
    let sql = "UPDATE sessions SET anchor_north_m = $1, anchor_east_m = $2, anchor_up_m = $3, \
         anchor_rotation_deg = $4, anchor_floor = $5, anchor_lat = $6, anchor_lon = $7 WHERE id = $8";
    let done = on!(c, |c| sqlx::query(sql)
        .bind(a.north_m)
        .bind(a.east_m)
        .bind(a.up_m)
        .bind(a.rotation_deg)
        .bind(a.floor)
        .bind(a.lat)
        .bind(a.lon)
        .bind(id)
        .execute(&mut *c)
        .await
        .map(|d| d.rows_affected()))?;
    Ok(done > 0)
}

/// Session `id`'s responder, and when and why its agent closed it (if it did).
pub async fn closing(
    c: Conn<'_>,
    id: i64,
) -> Result<(String, Option<(i64, CloseReason)>), sqlx::Error> {
    let sql = "SELECT responder, closed_ms, close_reason FROM sessions WHERE id = $1";
    let (responder, closed_ms, reason): (String, Option<i64>, Option<String>) =
        on!(c, |c| sqlx::query_as(sql).bind(id).fetch_one(&mut *c).await)?;
    let closed = match (closed_ms, reason) {
        (Some(at), Some(r)) => Some((
            at,
            CloseReason::parse(&r).ok_or_else(|| bad_name("close_reason", &r))?,
        )),
        _ => None,
    };
    Ok((responder, closed))
}

/// Closes session `id` at `now_ms` for `reason`.
pub async fn close(
    c: Conn<'_>,
    id: i64,
    reason: CloseReason,
    now_ms: i64,
) -> Result<(), sqlx::Error> {
    let sql = format!(
        "UPDATE sessions SET closed_ms = $1, close_reason = $2, {} WHERE id = $3",
        at_least("last_contact_ms", 1)
    );
    on!(c, |c| sqlx::query(&sql)
        .bind(now_ms)
        .bind(reason.as_str())
        .bind(id)
        .execute(&mut *c)
        .await
        .map(|_| ()))
}
