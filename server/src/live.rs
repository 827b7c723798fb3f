//! The two WebSockets: the live feed for commanders (`GET /api/v1/live`: a snapshot, then
//! deltas; a lagging client gets a fresh snapshot; `?since=` resumes) and the ingest
//! socket for agents that keep a connection open (`GET /api/v1/sessions/{id}/ingest`: the
//! same batches and acks as the HTTP route).

use crate::AppState;
use crate::auth::WsPrincipal;
use crate::error::{ApiError, ApiPath, ApiQuery, ApiWebSocket};
use crate::ingest::{authorize_ingest, ingest_batch};
use axum::extract::State;
use axum::extract::ws::{CloseFrame, Message, WebSocket, close_code};
use axum::response::Response;
use futures_util::{SinkExt, StreamExt};
use serde::Deserialize;
use std::sync::Arc;
use strider_protocol::{
    ErrorBody, IngestClientMessage, IngestServerMessage, LiveMessage, SessionId,
};
use tokio::sync::broadcast::error::RecvError;

/// Query of the live feed.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct LiveQuery {
    /// Resume after this feed seq: the deltas held since then, else a fresh snapshot.
    pub since: Option<u64>,
}

/// `GET /api/v1/live?token=…&since=…`.
#[utoipa::path(
    get,
    path = "/api/v1/live",
    tag = "commander",
    summary = "The live feed (a WebSocket)",
    description = "First { type: snapshot, seq, responders } (or, with since, the deltas held since then), then deltas { type: session|position|status|alarm|anchor|building, seq, ... }: LiveMessage. A client that lags gets a fresh snapshot. The server pings; a message from the client over 4 KiB closes the feed with 1009.",
    security(("bearer" = [])),
    params(LiveQuery, SocketToken),
    responses(
        (status = 101, description = "Switching protocols: the feed follows"),
        (status = 400, description = "websocket-required (a plain request), invalid-query", body = ErrorBody),
    ),
)]
pub async fn live_feed(
    WsPrincipal(principal): WsPrincipal,
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<LiveQuery>,
    ApiWebSocket(ws): ApiWebSocket,
) -> Result<Response, ApiError> {
    principal.require_commander()?;
    // commanders only read: what they send is dropped, so a message is not assembled past
    // a few KiB (the frame limit stays tungstenite's, so a refused frame is read whole and
    // the close frame reaches the client before the connection ends)
    Ok(ws
        .max_message_size(FEED_MAX_INCOMING)
        .on_upgrade(move |socket| feed(socket, state, query.since)))
}

/// Largest message a live-feed client may send (bytes); a larger one closes its feed with
/// 1009 (message too big).
const FEED_MAX_INCOMING: usize = 4096;

fn text(msg: &LiveMessage) -> Message {
    Message::Text(serde_json::to_string(msg).unwrap_or_default().into())
}

async fn feed(socket: WebSocket, state: AppState, since: Option<u64>) {
    let (mut sink, mut stream) = socket.split();
    let mut rx = match since.and_then(|s| state.hub.resume(s)) {
        Some((replay, rx)) => {
            for m in replay {
                if sink.send(text(&m)).await.is_err() {
                    return;
                }
            }
            rx
        }
        None => {
            let (snapshot, rx) = state.hub.subscribe();
            if sink.send(text(&snapshot)).await.is_err() {
                return;
            }
            rx
        }
    };
    let mut ping = tokio::time::interval(state.config.timings.ping);
    ping.tick().await;
    let mut shutdown = state.shutdown.clone();
    loop {
        tokio::select! {
            m = rx.recv() => match m {
                Ok(m) => {
                    if sink.send(text(&m)).await.is_err() {
                        break;
                    }
                }
                Err(RecvError::Lagged(missed)) => {
                    tracing::debug!(missed, "live client lagged: sending a fresh snapshot");
                    let (snapshot, fresh) = state.hub.subscribe();
                    rx = fresh;
                    if sink.send(text(&snapshot)).await.is_err() {
                        break;
                    }
                }
                Err(RecvError::Closed) => break,
            },
            _ = ping.tick() => {
                if sink.send(Message::Ping(Vec::new().into())).await.is_err() {
                    break;
                }
            }
            incoming = stream.next() => match incoming {
                Some(Err(e)) if too_big(&e) => {
                    tracing::debug!(limit = FEED_MAX_INCOMING, "live client sent a message over the limit: closing with 1009");
                    let close = CloseFrame {
                        code: close_code::SIZE,
                        reason: format!("the live feed takes messages of at most {FEED_MAX_INCOMING} bytes").into(),
                    };
                    let _ = sink.send(Message::Close(Some(close))).await;
                    break;
                }
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                Some(Ok(_)) => {}
            },
            _ = crate::stopped(&mut shutdown) => {
                let _ = sink.send(Message::Close(None)).await;
                break;
            }
        }
    }
}

/// The token of a WebSocket, in the query: for a browser, which cannot give a WebSocket a
/// header.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct SocketToken {
    /// The token (or `Authorization: Bearer`).
    pub token: Option<String>,
}

/// `GET /api/v1/sessions/{id}/ingest?token=…`.
#[utoipa::path(
    get,
    path = "/api/v1/sessions/{id}/ingest",
    tag = "agent",
    summary = "Ingest over a WebSocket",
    description = "Send IngestClientMessage { type: strides, strides: [...] }; receive IngestServerMessage { type: ack, ... } or { type: error, status, error, message }, with the status the same batch would have had over HTTP. A message over the body limit gets an error with status 413, then a close with code 1009 (message too big).",
    security(("bearer" = [])),
    params(("id" = SessionId, Path, description = "The session's id"), SocketToken),
    responses(
        (status = 101, description = "Switching protocols: the socket follows"),
        (status = 400, description = "websocket-required (a plain request), invalid-path", body = ErrorBody),
        (status = 404, description = "not-found: no such session", body = ErrorBody),
    ),
)]
pub async fn ingest_socket(
    WsPrincipal(principal): WsPrincipal,
    State(state): State<AppState>,
    ApiPath(session): ApiPath<SessionId>,
    ApiWebSocket(ws): ApiWebSocket,
) -> Result<Response, ApiError> {
    let id = session.get();
    authorize_ingest(&state, &principal, id).await?;
    let responder = state.hub.owner(id).unwrap_or_default();
    // the transport takes up to twice the limit, so that the loop sees a message over the
    // limit whole and can refuse it like an HTTP body, on the socket (see `refuse_oversized`)
    let transport = state.config.max_body_bytes.saturating_mul(2);
    Ok(ws
        .max_message_size(transport)
        .on_upgrade(move |socket| ingest_loop(socket, state, id, Arc::from(responder))))
}

/// Whether a receive error is the transport's size limit (a message over twice the body
/// limit): tungstenite's capacity errors read "Space limit exceeded: …", and axum does not
/// export the type to match on (`an_oversized_ingest_message_is_a_413_and_a_1009_close`
/// checks the wording still holds).
fn too_big(e: &axum::Error) -> bool {
    e.to_string().contains("Space limit exceeded")
}

/// Answers a message larger than `limit` bytes as HTTP answers such a body (413, nothing
/// stored) and closes the socket with 1009 (message too big): the agent hears why instead
/// of seeing the connection drop.
async fn refuse_oversized(
    socket: &mut WebSocket,
    session_id: i64,
    size: Option<usize>,
    limit: usize,
) {
    tracing::warn!(
        session_id,
        size,
        limit,
        "ingest message over the size limit: refused, closing the socket with 1009"
    );
    let _ = socket
        .send(answer(&refusal(&ApiError::PayloadTooLarge)))
        .await;
    let close = CloseFrame {
        code: close_code::SIZE,
        reason: format!("messages are limited to {limit} bytes").into(),
    };
    let _ = socket.send(Message::Close(Some(close))).await;
}

/// The size of a data message's payload (bytes; 0 for control frames).
fn payload_len(m: &Message) -> usize {
    match m {
        Message::Text(t) => t.len(),
        Message::Binary(b) => b.len(),
        _ => 0,
    }
}

fn answer(m: &IngestServerMessage) -> Message {
    Message::Text(serde_json::to_string(m).unwrap_or_default().into())
}

fn refusal(e: &ApiError) -> IngestServerMessage {
    IngestServerMessage::Error {
        status: e.status().as_u16(),
        body: e.body(),
    }
}

async fn ingest_loop(mut socket: WebSocket, state: AppState, session_id: i64, responder: Arc<str>) {
    let mut shutdown = state.shutdown.clone();
    let limit = state.config.max_body_bytes;
    loop {
        let incoming = tokio::select! {
            m = socket.recv() => m,
            _ = crate::stopped(&mut shutdown) => {
                let _ = socket.send(Message::Close(None)).await;
                break;
            }
        };
        let body = match incoming {
            Some(Err(e)) if too_big(&e) => {
                refuse_oversized(&mut socket, session_id, None, limit).await;
                break;
            }
            Some(Err(e)) => {
                tracing::debug!(session_id, error = %e, "ingest socket failed");
                break;
            }
            None | Some(Ok(Message::Close(_))) => break,
            Some(Ok(m)) if payload_len(&m) > limit => {
                refuse_oversized(&mut socket, session_id, Some(payload_len(&m)), limit).await;
                break;
            }
            Some(Ok(Message::Text(t))) => t,
            Some(Ok(Message::Binary(_))) => {
                let e =
                    ApiError::bad_request("binary-message", "send batches as JSON text messages");
                if socket.send(answer(&refusal(&e))).await.is_err() {
                    break;
                }
                continue;
            }
            Some(Ok(_)) => continue,
        };
        state.hub.touch(&responder, state.clock.now_ms());
        let reply = match serde_json::from_str::<IngestClientMessage>(body.as_str()) {
            Err(e) if e.is_data() => {
                refusal(&ApiError::unprocessable("invalid-json", e.to_string()))
            }
            Err(e) => refusal(&ApiError::bad_request("malformed-json", e.to_string())),
            Ok(IngestClientMessage::Strides { strides }) => {
                match ingest_batch(&state, session_id, strides).await {
                    Ok(ack) => IngestServerMessage::Ack(ack),
                    Err(e) => refusal(&e),
                }
            }
        };
        if socket.send(answer(&reply)).await.is_err() {
            break;
        }
    }
}
