//! The OpenAPI 3.1 document at `GET /api/v1/openapi.json`, written by hand: the routes are
//! few, and the wire types are documented in `strider-protocol`.

use axum::Json;
use serde_json::{Value, json};

fn op(summary: &str, role: Option<&str>, responses: &[(&str, &str)]) -> Value {
    let mut o = json!({
        "summary": summary,
        "responses": responses.iter().map(|(code, what)| ((*code).to_owned(), json!({ "description": what }))).collect::<serde_json::Map<_, _>>(),
    });
    if let Some(role) = role {
        o["security"] = json!([{ "bearer": [] }]);
        o["x-strider-role"] = json!(role);
    }
    o
}

const ERR: &str = "an error: { error: code, message }";

/// The document.
pub fn spec() -> Value {
    json!({
        "openapi": "3.1.0",
        "info": {
            "title": "Strider tracking server",
            "version": env!("CARGO_PKG_VERSION"),
            "description": "Ingest of stride vectors from foot-mounted IMU agents; tracks, status, PASS alarms and a live feed for commanders. Lengths in metres, recording times in seconds, wall clocks in ms since the Unix epoch. Every error answers a JSON body { error, message }: among them 404 not-found (no such route), 405 method-not-allowed (with Allow), 400 invalid-path (a malformed id).",
        },
        "components": { "securitySchemes": { "bearer": { "type": "http", "scheme": "bearer" } } },
        "paths": {
            "/healthz": { "get": op("Liveness", None, &[("200", "{ status: ok }")]) },
            "/api/v1/openapi.json": { "get": op("This document", None, &[("200", "OpenAPI 3.1")]) },
            "/api/v1/sessions": { "post": op(
                "Open a session (or resume one by client_session): { responder, agent_started_ms (ms since the Unix epoch, 0 to 4102444800000 = 2100-01-01; 422 invalid-agent-started-ms), north: true|initial-heading, client_session? (1 to 128 bytes), entrance? }; a new one starts at the entrance (422 unknown-entrance) or where the responder's last session ended",
                Some("agent"),
                &[("201", "{ session_id, resumed, acked_through, gaps (the lowest 100 missing ranges), gaps_truncated }"), ("200", "resumed"), ("401", ERR), ("403", ERR), ("422", ERR), ("503", "writer queue full, or the request timed out (it may have been applied; safe to retry); Retry-After")],
            )},
            "/api/v1/sessions/{id}/strides": { "post": op(
                "Ingest a batch { strides: [WireStride] } (empty: heartbeat); answered after commit. Nothing of a refused batch is stored. 422 seq-out-of-window for a seq more than 100000 above acked_through; 422 stride-times-backwards for a stride whose t_start_s is before the t_end_s of the stride below it (by seq, stored or in the batch); 422 stride-time-out-of-range for a time more than 604800 s (7 days) from the session's first stored stride; a time beyond ±4102444800 s is refused as the body is read",
                Some("agent"),
                &[("200", "{ acked_through, gaps (the lowest 100 missing ranges), gaps_truncated (more than listed), duplicates, stored, server_time_ms }"), ("400", ERR), ("401", ERR), ("403", ERR), ("404", ERR), ("409", "conflicting duplicate; nothing stored"), ("413", ERR), ("422", ERR), ("503", "writer queue full, or the request timed out (it may have been applied; safe to retry); Retry-After")],
            )},
            "/api/v1/sessions/{id}/ingest": { "get": op(
                "WebSocket (token in ?token=): send { type: strides, strides: [...] }, receive { type: ack, ... } or { type: error, status, error, message }; a message over the body limit gets an error with status 413, then a close with code 1009 (message too big)",
                Some("agent"),
                &[("101", "switching protocols"), ("400", "websocket-required (a plain request) or invalid-path"), ("401", ERR), ("403", ERR), ("404", ERR)],
            )},
            "/api/v1/sessions/{id}/close": { "post": op(
                "Sign off { reason: done|stopped }: the agent's walk ended or it was stopped; the responder shows signed-off (no lost-contact alarm), a signed-off event is stored; closing again answers the first close; strides for a closed session are refused (409 session-closed) until the same client_session reopens it",
                Some("agent"),
                &[("200", "{ session_id, closed_ms, reason }"), ("400", ERR), ("401", ERR), ("403", ERR), ("404", ERR), ("422", ERR)],
            )},
            "/api/v1/sessions/{id}/anchor": {
                "put": op("Set the anchor { north_m, east_m (within ±100 km), up_m (within ±1 km), rotation_deg (within ±360), floor (-20 to 200), lat? (within ±89.9), lon? (within ±180) } (422 invalid-anchor naming the field), or { entrance: NAME } (422 unknown-entrance); re-projects the history", Some("commander"), &[("200", "the anchor"), ("404", ERR), ("422", ERR)]),
                "get": op("The anchor", Some("commander"), &[("200", "the anchor"), ("404", ERR)]),
            },
            "/api/v1/responders": { "get": op(
                "Every responder with a session: [{ name, status: live|stale|lost|signed-off, motion: moving|pre-alert|alarm, alarm_acknowledged, lost_contact, lost_contact_acknowledged, position: { north_m, east_m, up_m, floor }, session_id, last_contact_ms, last_stride_ms, distance_m, strides, gait: walk|run|crawl|shuffle|stairs|null, last_seq, anchor }]",
                Some("commander"),
                &[("200", "array"), ("401", ERR), ("403", ERR)],
            )},
            "/api/v1/responders/{name}": { "get": op("One responder", Some("commander"), &[("200", "responder"), ("404", ERR)]) },
            "/api/v1/responders/{name}/track": { "get": op(
                "Track: ?format=json|csv|geojson|gpx &session &from_seq &to_seq &from_t &to_t &limit &cursor (JSON pages carry next_cursor). CSV: the rows of strider-agent track, shifted by the anchor. GPX needs a geographic anchor (409 otherwise). 400 invalid-query for non-finite times, from after to, or limit outside 1..=10000.",
                Some("commander"),
                &[("200", "the track"), ("400", ERR), ("404", ERR), ("409", ERR)],
            )},
            "/api/v1/responders/{name}/alarm/ack": { "post": op("Acknowledge the current pre-alert or alarm", Some("commander"), &[("200", "the stored event"), ("404", ERR), ("409", "nothing to acknowledge")]) },
            "/api/v1/responders/{name}/contact/ack": { "post": op("Acknowledge the current lost-contact alarm", Some("commander"), &[("200", "the stored event"), ("404", ERR), ("409", "nothing to acknowledge")]) },
            "/api/v1/responders/{name}/sessions": { "get": op("Every session of the responder, oldest first: [{ session_id, created_ms, last_contact_ms, acked_through, anchor, closed_ms, close_reason }]", Some("commander"), &[("200", "array"), ("404", ERR)]) },
            "/api/v1/building": {
                "get": op("The building: { storey_height_m, geo: { lat, lon, rotation_deg } | null, plans: [{ floor, name, media_type, width_px, height_px, bytes, placement: { scale_m_per_px, rotation_deg, origin_east_m, origin_north_m }, updated_ms }], entrances: [{ id, name, floor, north_m, east_m, up_m, heading_deg }] }", Some("commander"), &[("200", "the building")]),
                "put": op("Set { storey_height_m (1 to 20), geo?: { lat, lon, rotation_deg } }", Some("commander"), &[("200", "the settings"), ("422", ERR)]),
            },
            "/api/v1/building/plans/{floor}": {
                "put": op("Upload the plan of a storey: the raw image as the body (Content-Type image/png, image/jpeg or image/svg+xml), ?name=", Some("commander"), &[("200", "the plan"), ("413", ERR), ("415", ERR), ("422", "invalid-plan or invalid-building")]),
                "delete": op("Remove the plan of a storey", Some("commander"), &[("204", "removed"), ("404", ERR)]),
            },
            "/api/v1/building/plans/{floor}/placement": { "put": op("Place a plan: { scale_m_per_px, rotation_deg, origin_east_m, origin_north_m } or { points: [{ x_px, y_px, east_m, north_m }, { ... }] }", Some("commander"), &[("200", "the plan"), ("404", ERR), ("422", ERR)]) },
            "/api/v1/building/plans/{floor}/image": { "get": op("The plan's image (ETag, 304 on If-None-Match)", Some("commander"), &[("200", "the image"), ("304", "not modified"), ("404", ERR)]) },
            "/api/v1/building/entrances": { "post": op("Add an entrance { name, floor, north_m, east_m, up_m?, heading_deg? }", Some("commander"), &[("201", "the entrance"), ("409", "name-taken"), ("422", ERR)]) },
            "/api/v1/building/entrances/{id}": { "delete": op("Remove an entrance", Some("commander"), &[("204", "removed"), ("404", ERR)]) },
            "/api/v1/events": { "get": op("PASS and contact events ?responder &after (id) &limit", Some("commander"), &[("200", "[{ id, responder, session_id, kind: pre-alert|alarm|ack|clear|lost-contact|contact-ack|contact-restored|signed-off, at_ms }]"), ("400", "invalid-query: limit outside 1..=10000"), ("404", "no such responder")]) },
            "/api/v1/live": { "get": op(
                "WebSocket (token in ?token=, resume with ?since=SEQ): { type: snapshot, seq, responders } first (or the held deltas after since), then deltas { type: session|position|status|alarm|anchor, seq, ... }; a lagging client gets a fresh snapshot; the server pings",
                Some("commander"),
                &[("101", "switching protocols"), ("400", "websocket-required (a plain request) or invalid-query"), ("401", ERR), ("403", ERR)],
            )},
        }
    })
}

/// `GET /api/v1/openapi.json`.
pub async fn document() -> Json<Value> {
    Json(spec())
}
