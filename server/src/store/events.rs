//! PASS and contact alarm events: pre-alert, alarm, acknowledgement, clear, lost contact,
//! its acknowledgement, restored contact, sign-off.

use super::{Conn, bad_name, on};
use strider_protocol::live::{AlarmKind, Event};

/// An event's columns, read by name.
#[derive(sqlx::FromRow)]
struct EventRecord {
    id: i64,
    responder: String,
    session_id: i64,
    kind: String,
    at_ms: i64,
}

fn event_from(e: EventRecord) -> Result<Event, sqlx::Error> {
    Ok(Event {
        kind: AlarmKind::parse(&e.kind).ok_or_else(|| bad_name("kind", &e.kind))?,
        id: e.id,
        responder: e.responder,
        session_id: e.session_id,
        at_ms: e.at_ms,
    })
}

/// Stored alarm events, oldest first, after event id `after_id`, optionally of one responder.
pub async fn events(
    c: Conn<'_>,
    responder: Option<&str>,
    after_id: i64,
    limit: usize,
) -> Result<Vec<Event>, sqlx::Error> {
    let limit = i64::try_from(limit).unwrap_or(i64::MAX);
    let sql = "SELECT id, responder, session_id, kind, at_ms FROM events \
         WHERE id > $1 AND ($2 IS NULL OR responder = $2) ORDER BY id LIMIT $3";
    let rows: Vec<EventRecord> = on!(c, |c| sqlx::query_as(sql)
        .bind(after_id)
        .bind(responder)
        .bind(limit)
        .fetch_all(&mut *c)
        .await)?;
    rows.into_iter().map(event_from).collect()
}

/// The events of `responder` that decide its alarms now, oldest first: those after the
/// earlier of its last clear and its last restored contact. A clear leaves PASS as a fresh
/// responder's, a restored contact leaves the contact alarm so, whatever came before
/// each, so replaying from there gives what replaying every event would, however long the
/// responder's history. (`id > least(a, b)` is written `id > a OR id > b`, which both
/// dialects read.)
pub async fn deciding_events(c: Conn<'_>, responder: &str) -> Result<Vec<Event>, sqlx::Error> {
    let sql = "SELECT id, responder, session_id, kind, at_ms FROM events WHERE responder = $1 AND ( \
         id > coalesce((SELECT max(id) FROM events WHERE responder = $1 AND kind = 'clear'), 0) OR \
         id > coalesce((SELECT max(id) FROM events WHERE responder = $1 AND kind = 'contact-restored'), 0)) \
         ORDER BY id";
    let rows: Vec<EventRecord> = on!(c, |c| sqlx::query_as(sql)
        .bind(responder)
        .fetch_all(&mut *c)
        .await)?;
    rows.into_iter().map(event_from).collect()
}

/// The event `id`.
pub async fn by_id(c: Conn<'_>, id: i64) -> Result<Option<Event>, sqlx::Error> {
    let sql = "SELECT id, responder, session_id, kind, at_ms FROM events WHERE id = $1";
    let row: Option<EventRecord> = on!(c, |c| sqlx::query_as(sql)
        .bind(id)
        .fetch_optional(&mut *c)
        .await)?;
    row.map(event_from).transpose()
}

/// Stores an event of `kind` for `responder`'s session `session_id` at `at_ms`.
pub async fn insert(
    c: Conn<'_>,
    responder: &str,
    session_id: i64,
    kind: AlarmKind,
    at_ms: i64,
) -> Result<Event, sqlx::Error> {
    let sql = "INSERT INTO events (responder, session_id, kind, at_ms) VALUES ($1, $2, $3, $4) \
         RETURNING id";
    let id: i64 = on!(c, |c| sqlx::query_scalar(sql)
        .bind(responder)
        .bind(session_id)
        .bind(kind.as_str())
        .bind(at_ms)
        .fetch_one(&mut *c)
        .await)?;
    Ok(Event {
        id,
        responder: responder.to_owned(),
        session_id,
        kind,
        at_ms,
    })
}
