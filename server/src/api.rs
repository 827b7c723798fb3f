//! The HTTP handlers of sessions and ingest (agents), responders, tracks, anchors, alarms
//! and events (commanders), and health (anyone); [`crate::router`] routes them.

use crate::AppState;
use crate::auth::Principal;
use crate::error::{ApiError, ApiJson, ApiPath, ApiQuery};
use crate::hub::{AckClaim, MotionChange};
use crate::ingest::{authorize_ingest, ingest_batch};
use crate::track::{self, TrackQuery};
use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::Response;
use serde::Deserialize;
use strider_protocol::live::{AlarmKind, Event};
use strider_protocol::{
    Anchor, CloseSession, CreateSession, ErrorBody, IngestAck, ResponderName, ResponderView,
    SessionClosed, SessionCreated, SessionId, StrideBatch,
};

/// The answer of `GET /healthz`.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct Health {
    /// `ok`, or `failed` when the disk failed to flush a commit.
    pub status: &'static str,
    /// What failed, and what to do.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<&'static str>,
}

#[utoipa::path(
    get,
    path = "/healthz",
    tag = "anyone",
    summary = "Liveness",
    responses(
        (status = 200, description = "Serving", body = Health),
        (status = 503, description = "The disk failed to flush a commit: only a restart writes again", body = Health),
    ),
)]
pub(crate) async fn healthz(State(state): State<AppState>) -> (StatusCode, Json<Health>) {
    if state.writer.failed() {
        // a flush to the disk failed: only a restart writes again (see `writer::syncer`)
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            Json(Health {
                status: "failed",
                error: Some("the disk failed to flush a commit; restart the server"),
            }),
        );
    }
    (
        StatusCode::OK,
        Json(Health {
            status: "ok",
            error: None,
        }),
    )
}

#[utoipa::path(
    post,
    path = "/api/v1/sessions",
    tag = "agent",
    summary = "Open a session, or resume one by client_session",
    description = "A new session starts at the entrance named (422 unknown-entrance if the building has none of that name), else where the responder's last session ended, else at the building's origin. A session resumed by its client_session keeps its anchor.",
    security(("bearer" = [])),
    request_body = CreateSession,
    responses(
        (status = 201, description = "Opened", body = SessionCreated),
        (status = 200, description = "Resumed (the same client_session)", body = SessionCreated),
        (status = 422, description = "invalid-json (not of the schema), invalid-agent-started-ms, invalid-client-session (1 to 128 bytes), invalid-building (an entrance name that cannot be one), unknown-entrance, invalid-anchor (where the session would start is out of the anchor's ranges)", body = ErrorBody),
    ),
)]
pub(crate) async fn create_session(
    principal: Principal,
    State(state): State<AppState>,
    ApiJson(request): ApiJson<CreateSession>,
) -> Result<(StatusCode, Json<SessionCreated>), ApiError> {
    if let Err((field, message)) = request.validate() {
        let code = match field {
            "client_session" => "invalid-client-session",
            _ => "invalid-agent-started-ms",
        };
        return Err(ApiError::unprocessable(code, message));
    }
    principal.require_agent_of(request.responder.as_str())?;
    if let Some(e) = &request.entrance {
        crate::building::check_name(e)?;
    }
    // where a new session starts; an agent resuming its session keeps that session's
    // anchor, even if the entrance it names has gone since
    let start = match crate::building_api::start_anchor(&state, &request).await {
        Ok(start) => start,
        Err(e) => match &request.client_session {
            Some(c)
                if crate::store::sessions::has_client_session(
                    state.read.acquire().await?.conn(),
                    request.responder.as_str(),
                    c,
                )
                .await? =>
            {
                Anchor::default()
            }
            _ => return Err(e),
        },
    };
    // an entrance within the building's bounds, or a last position walked far, can lie
    // beyond an anchor's: refused as a PUT of that anchor would be
    start.validate().map_err(|e| {
        ApiError::unprocessable(
            "invalid-anchor",
            format!("the session would start out of range: {e}"),
        )
    })?;
    let now = state.clock.now_ms();
    state.hub.touch(request.responder.as_str(), now);
    let created = state.writer.open_session(request, start, now).await?;
    let status = if created.resumed {
        StatusCode::OK
    } else {
        StatusCode::CREATED
    };
    Ok((status, Json(created)))
}

#[utoipa::path(
    post,
    path = "/api/v1/sessions/{id}/strides",
    tag = "agent",
    summary = "Ingest a batch of strides (empty: a heartbeat)",
    description = "Answered once committed. Nothing of a refused batch is stored. A stride already stored with the same payload counts as a duplicate.",
    security(("bearer" = [])),
    params(("id" = SessionId, Path, description = "The session's id")),
    request_body = StrideBatch,
    responses(
        (status = 200, description = "Committed", body = IngestAck),
        (status = 404, description = "not-found: no such session", body = ErrorBody),
        (status = 409, description = "conflicting-duplicate (a seq stored with another payload), session-closed (closed by its agent)", body = ErrorBody),
        (status = 413, description = "payload-too-large: the body is larger than the server's limit", body = ErrorBody),
        (status = 422, description = "invalid-json (not of the schema, or a stride that breaks its rules: t_start_s <= t_depart_s <= t_end_s, finite numbers), batch-too-long (more strides than the server's --max-batch), seq-out-of-window (a seq more than 100000 above acked_through), stride-times-backwards (a stride starting before the one below it by seq ended), stride-time-out-of-range (a time more than 604800 s, 7 days, from the session's first stored stride)", body = ErrorBody),
    ),
)]
pub(crate) async fn ingest(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(session): ApiPath<SessionId>,
    ApiJson(batch): ApiJson<StrideBatch>,
) -> Result<Json<IngestAck>, ApiError> {
    let id = session.get();
    authorize_ingest(&state, &principal, id).await?;
    Ok(Json(ingest_batch(&state, id, batch.strides).await?))
}

#[utoipa::path(
    post,
    path = "/api/v1/sessions/{id}/close",
    tag = "agent",
    summary = "Sign off: the agent's walk ended, or it was stopped",
    description = "The responder shows signed-off (no lost-contact alarm) and a signed-off event is stored. Closing again answers the first close. Strides for a closed session are refused (409 session-closed) until the same client_session reopens it.",
    security(("bearer" = [])),
    params(("id" = SessionId, Path, description = "The session's id")),
    request_body = CloseSession,
    responses(
        (status = 200, description = "Closed", body = SessionClosed),
        (status = 404, description = "not-found: no such session", body = ErrorBody),
    ),
)]
pub(crate) async fn close_session(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(session): ApiPath<SessionId>,
    ApiJson(body): ApiJson<CloseSession>,
) -> Result<Json<SessionClosed>, ApiError> {
    let id = session.get();
    authorize_ingest(&state, &principal, id).await?;
    let closed = state
        .writer
        .close(id, body.reason, state.clock.now_ms())
        .await?;
    tracing::info!(session_id = id, reason = body.reason.as_str(), "signed off");
    Ok(Json(closed))
}

/// `PUT /api/v1/sessions/{id}/anchor`: an anchor, or the entrance to start at.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum AnchorRequest {
    /// `{"entrance": NAME}`: the entrance's point, floor and frame.
    Entrance(EntranceName),
    /// The anchor itself.
    Anchor(Anchor),
}

/// `{"entrance": NAME}`: start at the entrance of that name.
#[derive(Debug, serde::Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, remote = "Self")]
pub struct EntranceName {
    /// The entrance's name.
    #[schema(min_length = 1, max_length = 64)]
    pub entrance: String,
}

strider_protocol::object_only!(EntranceName);

#[utoipa::path(
    put,
    path = "/api/v1/sessions/{id}/anchor",
    tag = "commander",
    summary = "Set where a session starts, and re-project its history",
    security(("bearer" = [])),
    params(("id" = SessionId, Path, description = "The session's id")),
    request_body = AnchorRequest,
    responses(
        (status = 200, description = "The anchor set", body = Anchor),
        (status = 404, description = "not-found: no such session", body = ErrorBody),
        (status = 422, description = "invalid-json (not of the schema), invalid-anchor (naming the field), unknown-entrance, invalid-building (an entrance name that cannot be one)", body = ErrorBody),
    ),
)]
pub(crate) async fn set_anchor(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(session): ApiPath<SessionId>,
    ApiJson(request): ApiJson<AnchorRequest>,
) -> Result<Json<Anchor>, ApiError> {
    let id = session.get();
    principal.require_commander()?;
    let anchor = match request {
        AnchorRequest::Anchor(a) => a,
        AnchorRequest::Entrance(EntranceName { entrance }) => {
            let session = crate::store::sessions::session(state.read.acquire().await?.conn(), id)
                .await?
                .ok_or_else(|| ApiError::NotFound(format!("session {id} does not exist")))?;
            crate::building_api::entrance_anchor(&state, &entrance, session.north).await?
        }
    };
    anchor
        .validate()
        .map_err(|e| ApiError::unprocessable("invalid-anchor", e.to_string()))?;
    state.writer.set_anchor(id, anchor).await?;
    Ok(Json(anchor))
}

#[utoipa::path(
    get,
    path = "/api/v1/sessions/{id}/anchor",
    tag = "commander",
    summary = "A session's anchor",
    security(("bearer" = [])),
    params(("id" = SessionId, Path, description = "The session's id")),
    responses(
        (status = 200, description = "The anchor", body = Anchor),
        (status = 404, description = "not-found: no such session", body = ErrorBody),
    ),
)]
pub(crate) async fn get_anchor(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(session): ApiPath<SessionId>,
) -> Result<Json<Anchor>, ApiError> {
    let id = session.get();
    principal.require_commander()?;
    let session = crate::store::sessions::session(state.read.acquire().await?.conn(), id).await?;
    Ok(Json(
        session
            .ok_or_else(|| ApiError::NotFound(format!("session {id} does not exist")))?
            .anchor,
    ))
}

#[utoipa::path(
    get,
    path = "/api/v1/responders",
    tag = "commander",
    summary = "Every responder with a session",
    security(("bearer" = [])),
    responses((status = 200, description = "The responders", body = Vec<ResponderView>)),
)]
pub(crate) async fn responders(
    principal: Principal,
    State(state): State<AppState>,
) -> Result<Json<Vec<ResponderView>>, ApiError> {
    principal.require_commander()?;
    Ok(Json(state.hub.views()))
}

fn unknown_responder(name: &str) -> ApiError {
    ApiError::NotFound(format!("no responder `{name}` has a session"))
}

#[utoipa::path(
    get,
    path = "/api/v1/responders/{name}",
    tag = "commander",
    summary = "One responder",
    security(("bearer" = [])),
    params(("name" = ResponderName, Path, description = "The responder's name")),
    responses(
        (status = 200, description = "The responder", body = ResponderView),
        (status = 404, description = "not-found: no responder of that name has a session", body = ErrorBody),
    ),
)]
pub(crate) async fn responder(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(name): ApiPath<ResponderName>,
) -> Result<Json<ResponderView>, ApiError> {
    let name = name.as_str();
    principal.require_commander()?;
    Ok(Json(
        state
            .hub
            .responder(name)
            .ok_or_else(|| unknown_responder(name))?,
    ))
}

#[utoipa::path(
    get,
    path = "/api/v1/responders/{name}/track",
    tag = "commander",
    summary = "A responder's track",
    description = "JSON pages (next_cursor continues), or the whole track streamed as CSV (the rows of strider-agent track, shifted by the anchor), GeoJSON or GPX (which needs a geographic anchor).",
    security(("bearer" = [])),
    params(("name" = ResponderName, Path, description = "The responder's name"), TrackQuery),
    responses(
        (status = 200, description = "The track", content(
            (crate::track::TrackPage = "application/json"),
            (String = "text/csv"),
            (Object = "application/geo+json"),
            (String = "application/gpx+xml"),
        )),
        (status = 400, description = "invalid-path, invalid-query (not of its type, non-finite times, from_t after to_t, from_seq after to_seq, limit outside 1 to 10000), invalid-cursor, token-in-query", body = ErrorBody),
        (status = 404, description = "not-found: no such responder, or it has no such session", body = ErrorBody),
        (status = 409, description = "no-geographic-anchor: GPX of a track whose building is not placed on the earth", body = ErrorBody),
    ),
)]
pub(crate) async fn track(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(name): ApiPath<ResponderName>,
    ApiQuery(query): ApiQuery<TrackQuery>,
) -> Result<Response, ApiError> {
    let name = name.as_str();
    principal.require_commander()?;
    query.validate()?;
    let session_id = match query.session {
        Some(id) => id,
        None => {
            state
                .hub
                .responder(name)
                .ok_or_else(|| unknown_responder(name))?
                .session_id
        }
    };
    let session = crate::store::sessions::session(state.read.acquire().await?.conn(), session_id)
        .await?
        .filter(|s| s.responder == name)
        .ok_or_else(|| {
            ApiError::NotFound(format!("responder `{name}` has no session {session_id}"))
        })?;
    let geo = crate::building::settings(state.read.acquire().await?.conn())
        .await?
        .and_then(|s| s.geo);
    track::render(
        state.read.clone(),
        session,
        query,
        state.hub.storey_height_m(),
        geo,
    )
    .await
}

/// One of a responder's sessions, as `GET /api/v1/responders/{name}/sessions` lists them.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct SessionSummary {
    /// Its id.
    pub session_id: i64,
    /// When it was opened (ms, server clock).
    pub created_ms: i64,
    /// Last contact (ms, server clock).
    pub last_contact_ms: i64,
    /// Highest contiguous seq stored.
    pub acked_through: u64,
    /// Where it started.
    pub anchor: Anchor,
    /// When its agent closed it (ms), if it did.
    pub closed_ms: Option<i64>,
    /// Why (`done`, `stopped`), if it did.
    pub close_reason: Option<&'static str>,
}

#[utoipa::path(
    get,
    path = "/api/v1/responders/{name}/sessions",
    tag = "commander",
    summary = "Every session of a responder, oldest first",
    security(("bearer" = [])),
    params(("name" = ResponderName, Path, description = "The responder's name")),
    responses(
        (status = 200, description = "The sessions", body = Vec<SessionSummary>),
        (status = 404, description = "not-found: no responder of that name has a session", body = ErrorBody),
    ),
)]
pub(crate) async fn sessions(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(name): ApiPath<ResponderName>,
) -> Result<Json<Vec<SessionSummary>>, ApiError> {
    let name = name.as_str();
    principal.require_commander()?;
    let rows =
        crate::store::sessions::sessions_of(state.read.acquire().await?.conn(), name).await?;
    if rows.is_empty() {
        return Err(unknown_responder(name));
    }
    Ok(Json(
        rows.into_iter()
            .map(|r| SessionSummary {
                session_id: r.id,
                created_ms: r.created_ms,
                last_contact_ms: r.last_contact_ms,
                acked_through: r.acked_through,
                anchor: r.anchor,
                closed_ms: r.closed_ms,
                close_reason: r.close_reason.map(|c| c.as_str()),
            })
            .collect(),
    ))
}

#[utoipa::path(
    post,
    path = "/api/v1/responders/{name}/alarm/ack",
    tag = "commander",
    summary = "Acknowledge the responder's current pre-alert or alarm",
    security(("bearer" = [])),
    params(("name" = ResponderName, Path, description = "The responder's name")),
    responses(
        (status = 200, description = "The stored event", body = Event),
        (status = 404, description = "not-found: no responder of that name has a session", body = ErrorBody),
        (status = 409, description = "nothing-to-acknowledge", body = ErrorBody),
    ),
)]
pub(crate) async fn acknowledge(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(name): ApiPath<ResponderName>,
) -> Result<Json<Event>, ApiError> {
    principal.require_commander()?;
    store_ack(&state, name.as_str(), AlarmKind::Ack).await
}

#[utoipa::path(
    post,
    path = "/api/v1/responders/{name}/contact/ack",
    tag = "commander",
    summary = "Acknowledge the responder's current lost-contact alarm",
    security(("bearer" = [])),
    params(("name" = ResponderName, Path, description = "The responder's name")),
    responses(
        (status = 200, description = "The stored event", body = Event),
        (status = 404, description = "not-found: no responder of that name has a session", body = ErrorBody),
        (status = 409, description = "nothing-to-acknowledge", body = ErrorBody),
    ),
)]
pub(crate) async fn acknowledge_contact(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(name): ApiPath<ResponderName>,
) -> Result<Json<Event>, ApiError> {
    principal.require_commander()?;
    store_ack(&state, name.as_str(), AlarmKind::ContactAck).await
}

/// Claims the acknowledgement `kind` (an alarm's `Ack` or a lost contact's `ContactAck`) of
/// `name`'s current alarm and stores it: exactly one per alarm, however many commanders
/// click at once.
async fn store_ack(state: &AppState, name: &str, kind: AlarmKind) -> Result<Json<Event>, ApiError> {
    let contact = kind == AlarmKind::ContactAck;
    let claim = if contact {
        state.hub.claim_contact_ack(name)
    } else {
        state.hub.claim_ack(name)
    };
    let session_id = match claim {
        AckClaim::Claimed { session_id } => session_id,
        AckClaim::NoResponder => return Err(unknown_responder(name)),
        AckClaim::NothingToAcknowledge => {
            let what = if contact {
                "lost contact"
            } else {
                "pre-alert or alarm"
            };
            return Err(ApiError::Conflict {
                code: "nothing-to-acknowledge",
                message: format!("`{name}` has no unacknowledged {what}"),
            });
        }
    };
    let change = MotionChange {
        responder: name.to_owned(),
        session_id,
        kind,
        at_ms: state.clock.now_ms(),
    };
    let stored = state.writer.event(change).await;
    if let Err(ApiError::Overloaded | ApiError::ShuttingDown) = &stored {
        // never reached the writer, so no outcome ends the claim
        if contact {
            state.hub.release_contact_ack(name);
        } else {
            state.hub.release_ack(name);
        }
    }
    Ok(Json(stored?))
}

/// Query of `GET /api/v1/events`.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct EventsQuery {
    /// Only this responder's events.
    #[param(value_type = Option<ResponderName>)]
    pub responder: Option<String>,
    /// Only events with an id above this.
    #[serde(default)]
    #[param(required = false)]
    pub after: i64,
    /// At most this many (default 1000).
    #[param(minimum = 1, maximum = 10_000)]
    pub limit: Option<usize>,
}

#[utoipa::path(
    get,
    path = "/api/v1/events",
    tag = "commander",
    summary = "PASS and contact events, oldest first",
    security(("bearer" = [])),
    params(EventsQuery),
    responses(
        (status = 200, description = "The events", body = Vec<Event>),
        (status = 400, description = "invalid-query (not of its type, limit outside 1 to 10000), token-in-query", body = ErrorBody),
        (status = 404, description = "not-found: no responder of that name has a session", body = ErrorBody),
    ),
)]
pub(crate) async fn events(
    principal: Principal,
    State(state): State<AppState>,
    ApiQuery(q): ApiQuery<EventsQuery>,
) -> Result<Json<Vec<Event>>, ApiError> {
    principal.require_commander()?;
    track::check_limit(q.limit)?;
    if let Some(name) = &q.responder
        && state.hub.responder(name).is_none()
    {
        return Err(unknown_responder(name));
    }
    let limit = q.limit.unwrap_or(1000);
    Ok(Json(
        crate::store::events::events(
            state.read.acquire().await?.conn(),
            q.responder.as_deref(),
            q.after,
            limit,
        )
        .await?,
    ))
}
