//! The HTTP routes: sessions and ingest (agents), responders, tracks, anchors, alarms and
//! events (commanders), health and the OpenAPI document (anyone).

use crate::AppState;
use crate::auth::Principal;
use crate::error::{ApiError, ApiJson, ApiPath, ApiQuery};
use crate::hub::{AckClaim, MotionChange};
use crate::ingest::{authorize_ingest, ingest_batch};
use crate::track::{self, TrackQuery};
use axum::error_handling::HandleErrorLayer;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::{HeaderName, Request, StatusCode};
use axum::response::Response;
use axum::routing::{get, post, put};
use axum::{Json, Router};
use serde::Deserialize;
use strider_protocol::live::{AlarmKind, Event};
use strider_protocol::{
    Anchor, CloseSession, CreateSession, IngestAck, ResponderName, ResponderView, SessionClosed,
    SessionCreated, SessionId, StrideBatch,
};
use tower::ServiceBuilder;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::trace::TraceLayer;

/// Every route, with the body limit, request timeout, request ids and tracing.
pub fn router(state: AppState) -> Router {
    let x_request_id = HeaderName::from_static("x-request-id");
    let timeout = state.config.request_timeout;
    let body_limit = state.config.max_body_bytes;
    Router::new()
        .route("/healthz", get(healthz))
        .route("/api/v1/openapi.json", get(crate::openapi::document))
        .route("/api/v1/sessions", post(create_session))
        .route("/api/v1/sessions/{id}/strides", post(ingest))
        .route("/api/v1/sessions/{id}/ingest", get(crate::live::ingest_socket))
        .route("/api/v1/sessions/{id}/close", post(close_session))
        .route("/api/v1/sessions/{id}/anchor", put(set_anchor).get(get_anchor))
        .route("/api/v1/responders", get(responders))
        .route("/api/v1/responders/{name}", get(responder))
        .route("/api/v1/responders/{name}/track", get(track))
        .route("/api/v1/responders/{name}/sessions", get(sessions))
        .route("/api/v1/responders/{name}/alarm/ack", post(acknowledge))
        .route(
            "/api/v1/responders/{name}/contact/ack",
            post(acknowledge_contact),
        )
        .route("/api/v1/events", get(events))
        .route("/api/v1/live", get(crate::live::live_feed))
        .merge(crate::building_api::routes())
        .fallback(|| async { ApiError::NotFound("no such route".into()) })
        .method_not_allowed_fallback(|| async { ApiError::MethodNotAllowed })
        .layer(DefaultBodyLimit::max(body_limit))
        .layer(
            ServiceBuilder::new()
                .layer(SetRequestIdLayer::new(x_request_id.clone(), MakeRequestUuid))
                .layer(TraceLayer::new_for_http().make_span_with(|req: &Request<_>| {
                    let id = req.headers().get("x-request-id").and_then(|v| v.to_str().ok()).unwrap_or("-");
                    tracing::info_span!("request", method = %req.method(), uri = %req.uri().path(), request_id = %id)
                }))
                .layer(PropagateRequestIdLayer::new(x_request_id))
                .layer(HandleErrorLayer::new(|_: tower::BoxError| async { ApiError::Timeout }))
                .timeout(timeout),
        )
        .with_state(state)
}

async fn healthz(State(state): State<AppState>) -> (StatusCode, Json<serde_json::Value>) {
    if state.writer.failed() {
        // a flush to the disk failed: only a restart writes again (see `writer::syncer`)
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            Json(
                serde_json::json!({ "status": "failed", "error": "the disk failed to flush a commit; restart the server" }),
            ),
        );
    }
    (StatusCode::OK, Json(serde_json::json!({ "status": "ok" })))
}

async fn create_session(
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

async fn ingest(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(session): ApiPath<SessionId>,
    ApiJson(batch): ApiJson<StrideBatch>,
) -> Result<Json<IngestAck>, ApiError> {
    let id = session.get();
    authorize_ingest(&state, &principal, id).await?;
    Ok(Json(ingest_batch(&state, id, batch.strides).await?))
}

async fn close_session(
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
#[derive(Debug, Deserialize)]
#[serde(untagged)]
pub enum AnchorRequest {
    /// `{"entrance": NAME}`: the entrance's point, floor and frame.
    Entrance {
        /// The entrance's name.
        entrance: String,
    },
    /// The anchor itself.
    Anchor(Anchor),
}

async fn set_anchor(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(session): ApiPath<SessionId>,
    ApiJson(request): ApiJson<AnchorRequest>,
) -> Result<Json<Anchor>, ApiError> {
    let id = session.get();
    principal.require_commander()?;
    let anchor = match request {
        AnchorRequest::Anchor(a) => a,
        AnchorRequest::Entrance { entrance } => {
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

async fn get_anchor(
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

async fn responders(
    principal: Principal,
    State(state): State<AppState>,
) -> Result<Json<Vec<ResponderView>>, ApiError> {
    principal.require_commander()?;
    Ok(Json(state.hub.views()))
}

fn unknown_responder(name: &str) -> ApiError {
    ApiError::NotFound(format!("no responder `{name}` has a session"))
}

async fn responder(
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

async fn track(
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
#[derive(Debug, serde::Serialize)]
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

async fn sessions(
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

async fn acknowledge(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(name): ApiPath<ResponderName>,
) -> Result<Json<Event>, ApiError> {
    let name = name.as_str();
    principal.require_commander()?;
    let session_id = match state.hub.claim_ack(name) {
        AckClaim::Claimed { session_id } => session_id,
        AckClaim::NoResponder => return Err(unknown_responder(name)),
        AckClaim::NothingToAcknowledge => {
            return Err(ApiError::Conflict {
                code: "nothing-to-acknowledge",
                message: format!("`{name}` has no unacknowledged pre-alert or alarm"),
            });
        }
    };
    let change = MotionChange {
        responder: name.to_owned(),
        session_id,
        kind: AlarmKind::Ack,
        at_ms: state.clock.now_ms(),
    };
    let stored = state.writer.event(change).await;
    if let Err(ApiError::Overloaded | ApiError::ShuttingDown) = &stored {
        // never reached the writer, so no outcome ends the claim
        state.hub.release_ack(name);
    }
    Ok(Json(stored?))
}

async fn acknowledge_contact(
    principal: Principal,
    State(state): State<AppState>,
    ApiPath(name): ApiPath<ResponderName>,
) -> Result<Json<Event>, ApiError> {
    let name = name.as_str();
    principal.require_commander()?;
    let session_id = match state.hub.claim_contact_ack(name) {
        AckClaim::Claimed { session_id } => session_id,
        AckClaim::NoResponder => return Err(unknown_responder(name)),
        AckClaim::NothingToAcknowledge => {
            return Err(ApiError::Conflict {
                code: "nothing-to-acknowledge",
                message: format!("`{name}` has no unacknowledged lost contact"),
            });
        }
    };
    let change = MotionChange {
        responder: name.to_owned(),
        session_id,
        kind: AlarmKind::ContactAck,
        at_ms: state.clock.now_ms(),
    };
    let stored = state.writer.event(change).await;
    if let Err(ApiError::Overloaded | ApiError::ShuttingDown) = &stored {
        state.hub.release_contact_ack(name);
    }
    Ok(Json(stored?))
}

/// Query of `GET /api/v1/events`.
#[derive(Debug, Deserialize)]
pub struct EventsQuery {
    /// Only this responder's events.
    pub responder: Option<String>,
    /// Only events with an id above this.
    #[serde(default)]
    pub after: i64,
    /// At most this many (default 1000; 1 to 10000).
    pub limit: Option<usize>,
}

async fn events(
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
