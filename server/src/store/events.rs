//! PASS and contact alarm events: pre-alert, alarm, acknowledgement, clear, lost contact,
//! its acknowledgement, restored contact, sign-off.

use super::bad_name;
use sqlx::sqlite::SqliteRow;
use sqlx::{FromRow, SqliteConnection, SqlitePool};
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

fn event_from_row(r: &SqliteRow) -> Result<Event, sqlx::Error> {
    let e = EventRecord::from_row(r)?;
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
    pool: &SqlitePool,
    responder: Option<&str>,
    after_id: i64,
    limit: usize,
) -> Result<Vec<Event>, sqlx::Error> {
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

/// The events of `responder` that decide its alarms now, oldest first: those after the
/// earlier of its last clear and its last restored contact. A clear leaves PASS as a fresh
/// responder's, a restored contact leaves the contact alarm so, whatever came before
/// each, so replaying from there gives what replaying every event would, however long the
/// responder's history.
pub async fn deciding_events(
    pool: &SqlitePool,
    responder: &str,
) -> Result<Vec<Event>, sqlx::Error> {
    let rows = sqlx::query(
        "SELECT id, responder, session_id, kind, at_ms FROM events WHERE responder = ?1 AND id > min( \
         coalesce((SELECT max(id) FROM events WHERE responder = ?1 AND kind = 'clear'), 0), \
         coalesce((SELECT max(id) FROM events WHERE responder = ?1 AND kind = 'contact-restored'), 0)) \
         ORDER BY id",
    )
    .bind(responder)
    .fetch_all(pool)
    .await?;
    rows.iter().map(event_from_row).collect()
}

/// Stores an event of `kind` for `responder`'s session `session_id` at `at_ms`.
pub async fn insert(
    conn: &mut SqliteConnection,
    responder: &str,
    session_id: i64,
    kind: AlarmKind,
    at_ms: i64,
) -> Result<Event, sqlx::Error> {
    let id: i64 = sqlx::query_scalar(
        "INSERT INTO events (responder, session_id, kind, at_ms) VALUES (?, ?, ?, ?) RETURNING id",
    )
    .bind(responder)
    .bind(session_id)
    .bind(kind.as_str())
    .bind(at_ms)
    .fetch_one(&mut *conn)
    .await?;
    Ok(Event {
        id,
        responder: responder.to_owned(),
        session_id,
        kind,
        at_ms,
    })
}
