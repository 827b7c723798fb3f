//! Stride ingest, shared by the REST route (`POST /api/v1/sessions/{id}/strides`) and the
//! ingest WebSocket: who may post to a session, and a batch's checks before the writer
//! commits it.

use crate::AppState;
use crate::auth::Principal;
use crate::error::ApiError;
use strider_protocol::{IngestAck, WireStride};

/// Checks that `principal` is the agent owning session `id`, and notes the contact. A
/// session this instance has not heard of yet (another instance on the same PostgreSQL
/// database opened it a moment ago) is read from the store.
pub async fn authorize_ingest(
    state: &AppState,
    principal: &Principal,
    id: i64,
) -> Result<String, ApiError> {
    let responder = match state.hub.owner(id) {
        Some(r) => r,
        None => {
            let row = crate::store::sessions::session(state.read.acquire().await?.conn(), id)
                .await?
                .ok_or_else(|| ApiError::NotFound(format!("session {id} does not exist")))?;
            state.hub.session_opened(&row, &[]);
            row.responder
        }
    };
    principal.require_agent_of(&responder)?;
    state.hub.touch(&responder, state.clock.now_ms());
    Ok(responder)
}

/// Hands a batch (each stride checked as it was deserialised) to the writer, if it is not
/// too long; the answer comes after commit.
pub async fn ingest_batch(
    state: &AppState,
    session_id: i64,
    strides: Vec<WireStride>,
) -> Result<IngestAck, ApiError> {
    let max = state.config.max_batch;
    if strides.len() > max {
        return Err(ApiError::unprocessable(
            "batch-too-long",
            format!(
                "a batch holds at most {max} strides, this one {}",
                strides.len()
            ),
        ));
    }
    let count = strides.len();
    let ack = state
        .writer
        .ingest(session_id, strides, state.clock.now_ms())
        .await?;
    tracing::debug!(
        session_id,
        count,
        acked_through = ack.acked_through,
        "ingested"
    );
    Ok(ack)
}
