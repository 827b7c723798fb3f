//! The one error type of the HTTP API: every failure becomes a status and a JSON
//! [`ErrorBody`]; internal causes are logged, never sent.

use axum::extract::FromRequestParts;
use axum::extract::rejection::{JsonRejection, PathRejection, QueryRejection};
use axum::extract::ws::WebSocketUpgrade;
use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::http::request::Parts;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use strider_protocol::ErrorBody;

/// Why a request failed.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// No token, or one the server does not know.
    #[error("a valid bearer token is required")]
    Unauthorized,
    /// The token is valid but not allowed to do this.
    #[error("{0}")]
    Forbidden(String),
    /// The named thing does not exist.
    #[error("{0}")]
    NotFound(String),
    /// The request is malformed (bad JSON syntax, bad query).
    #[error("{message}")]
    BadRequest {
        /// Machine-readable code.
        code: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The request is well-formed but its values are refused.
    #[error("{message}")]
    Unprocessable {
        /// Machine-readable code.
        code: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The request contradicts what is stored.
    #[error("{message}")]
    Conflict {
        /// Machine-readable code.
        code: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The route exists, but not for this method.
    #[error("this route does not take this method")]
    MethodNotAllowed,
    /// The body is larger than the limit.
    #[error("the request body is larger than the limit")]
    PayloadTooLarge,
    /// Some other client-side status from a body or query extractor.
    #[error("{message}")]
    Rejected {
        /// The status.
        status: StatusCode,
        /// What is wrong.
        message: String,
    },
    /// The writer's queue is full: try again shortly.
    #[error("the server is busy; retry shortly")]
    Overloaded,
    /// The server is shutting down.
    #[error("the server is shutting down")]
    ShuttingDown,
    /// The request took longer than the timeout. It may have been applied all the same (a
    /// batch stays queued for the writer), so the answer is a 503 to retry, not a 408.
    #[error(
        "the request took longer than the server's timeout; it may have been applied, and it is safe to retry (a stride already stored is acknowledged as a duplicate)"
    )]
    Timeout,
    /// A database failure; logged, not sent.
    #[error("database error")]
    Database(#[from] sqlx::Error),
    /// Some other internal failure; logged, not sent.
    #[error("internal error")]
    Internal(String),
}

impl ApiError {
    /// A 422 with `code`.
    pub fn unprocessable(code: &'static str, message: impl Into<String>) -> Self {
        Self::Unprocessable {
            code,
            message: message.into(),
        }
    }

    /// A 400 with `code`.
    pub fn bad_request(code: &'static str, message: impl Into<String>) -> Self {
        Self::BadRequest {
            code,
            message: message.into(),
        }
    }

    /// The status this error answers with.
    pub fn status(&self) -> StatusCode {
        match self {
            Self::Unauthorized => StatusCode::UNAUTHORIZED,
            Self::Forbidden(_) => StatusCode::FORBIDDEN,
            Self::NotFound(_) => StatusCode::NOT_FOUND,
            Self::BadRequest { .. } => StatusCode::BAD_REQUEST,
            Self::Unprocessable { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            Self::Conflict { .. } => StatusCode::CONFLICT,
            Self::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            Self::PayloadTooLarge => StatusCode::PAYLOAD_TOO_LARGE,
            Self::Rejected { status, .. } => *status,
            Self::Overloaded | Self::ShuttingDown | Self::Timeout => {
                StatusCode::SERVICE_UNAVAILABLE
            }
            Self::Database(_) | Self::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The machine-readable code.
    pub fn code(&self) -> &'static str {
        match self {
            Self::Unauthorized => "unauthorized",
            Self::Forbidden(_) => "forbidden",
            Self::NotFound(_) => "not-found",
            Self::BadRequest { code, .. }
            | Self::Unprocessable { code, .. }
            | Self::Conflict { code, .. } => code,
            Self::MethodNotAllowed => "method-not-allowed",
            Self::PayloadTooLarge => "payload-too-large",
            Self::Rejected { .. } => "rejected",
            Self::Overloaded => "overloaded",
            Self::ShuttingDown => "shutting-down",
            Self::Timeout => "timeout",
            Self::Database(_) | Self::Internal(_) => "internal",
        }
    }

    /// The JSON body.
    pub fn body(&self) -> ErrorBody {
        ErrorBody {
            error: self.code().to_owned(),
            message: self.to_string(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        match &self {
            Self::Database(e) => tracing::error!(error = %e, "database error"),
            Self::Internal(e) => tracing::error!(error = %e, "internal error"),
            _ => tracing::debug!(status = %self.status(), error = %self, "request refused"),
        }
        let mut response = (self.status(), axum::Json(self.body())).into_response();
        if matches!(self, Self::Overloaded | Self::ShuttingDown | Self::Timeout) {
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
        }
        response
    }
}

impl From<JsonRejection> for ApiError {
    fn from(r: JsonRejection) -> Self {
        match r {
            JsonRejection::JsonSyntaxError(e) => Self::bad_request("malformed-json", e.body_text()),
            JsonRejection::JsonDataError(e) => Self::unprocessable("invalid-json", e.body_text()),
            other if other.status() == StatusCode::PAYLOAD_TOO_LARGE => Self::PayloadTooLarge,
            other => Self::Rejected {
                status: other.status(),
                message: other.body_text(),
            },
        }
    }
}

impl From<PathRejection> for ApiError {
    fn from(r: PathRejection) -> Self {
        match r {
            // `/sessions/abc/…`: the route exists, its id is malformed
            PathRejection::FailedToDeserializePathParams(e) => {
                Self::bad_request("invalid-path", e.body_text())
            }
            other => Self::Internal(other.body_text()),
        }
    }
}

impl From<WebSocketUpgradeRejection> for ApiError {
    fn from(r: WebSocketUpgradeRejection) -> Self {
        let message = format!(
            "this route is a WebSocket: {}",
            r.body_text().to_lowercase()
        );
        match r.status() {
            StatusCode::BAD_REQUEST => Self::BadRequest {
                code: "websocket-required",
                message,
            },
            status => Self::Rejected { status, message },
        }
    }
}

impl From<QueryRejection> for ApiError {
    fn from(r: QueryRejection) -> Self {
        Self::bad_request("invalid-query", r.body_text())
    }
}

/// `Json` whose rejections are [`ApiError`]s.
#[derive(Debug, axum::extract::FromRequest)]
#[from_request(via(axum::Json), rejection(ApiError))]
pub struct ApiJson<T>(pub T);

/// `Path` whose rejections are [`ApiError`]s.
#[derive(Debug, axum::extract::FromRequestParts)]
#[from_request(via(axum::extract::Path), rejection(ApiError))]
pub struct ApiPath<T>(pub T);

/// `WebSocketUpgrade` whose rejections (a plain request to a WebSocket route) are
/// [`ApiError`]s.
#[derive(Debug)]
pub struct ApiWebSocket(pub WebSocketUpgrade);

impl<S: Send + Sync> FromRequestParts<S> for ApiWebSocket {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        Ok(Self(
            WebSocketUpgrade::from_request_parts(parts, state).await?,
        ))
    }
}

/// `Query` whose rejections are [`ApiError`]s.
#[derive(Debug, axum::extract::FromRequestParts)]
#[from_request(via(axum::extract::Query), rejection(ApiError))]
pub struct ApiQuery<T>(pub T);

/// Why a command failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WriteError {
    /// No such session.
    #[error("session {0} does not exist")]
    NoSession(i64),
    /// A stride with this seq is stored with a different payload.
    #[error("stride {0} is already stored with a different payload")]
    Conflict(u64),
    /// The session was closed by its agent.
    #[error("session {0} is closed")]
    Closed(i64),
    /// A stride's seq is more than [`strider_protocol::MAX_SEQ_AHEAD`] above the
    /// session's acknowledged one.
    #[error("stride {seq} is too far above the acknowledged {acked_through}")]
    SeqAhead {
        /// The seq.
        seq: u64,
        /// The session's highest contiguous seq stored.
        acked_through: u64,
    },
    /// A stride starts before the stride below it (by seq) ended.
    #[error("stride {seq} starts before stride {prev_seq} ended")]
    TimesBackwards {
        /// The stride's seq.
        seq: u64,
        /// Its start (s).
        t_start_s: f64,
        /// The seq of the stride below it.
        prev_seq: u64,
        /// That stride's end (s).
        prev_t_end_s: f64,
    },
    /// A stride's time is more than [`strider_protocol::MAX_SESSION_SPAN_S`] from the
    /// session's first stride.
    #[error("stride {seq}: {field} is too far from the session's first stride")]
    TimeSpan {
        /// The stride's seq.
        seq: u64,
        /// The field.
        field: &'static str,
        /// Its value (s).
        value: f64,
        /// The first stride's `t_start_s` (s).
        first_s: f64,
    },
    /// A building part (plan, entrance) that does not exist.
    #[error("{0}")]
    Missing(String),
    /// A building part that would clash with a stored one (an entrance's name).
    #[error("{0}")]
    Taken(String),
    /// The database failed; the transaction was rolled back.
    #[error("database error: {0}")]
    Database(String),
}

impl From<sqlx::Error> for WriteError {
    fn from(e: sqlx::Error) -> Self {
        Self::Database(e.to_string())
    }
}

impl From<WriteError> for ApiError {
    fn from(e: WriteError) -> Self {
        match e {
            WriteError::NoSession(id) => ApiError::NotFound(format!("session {id} does not exist")),
            WriteError::Conflict(seq) => ApiError::Conflict {
                code: "conflicting-duplicate",
                message: format!(
                    "stride {seq} is already stored with a different payload; nothing of this batch was stored"
                ),
            },
            WriteError::Closed(id) => ApiError::Conflict {
                code: "session-closed",
                message: format!(
                    "session {id} was closed by its agent; open it again (the same client_session) or open a new one"
                ),
            },
            WriteError::SeqAhead { seq, acked_through } => ApiError::Unprocessable {
                code: "seq-out-of-window",
                message: format!(
                    "seq {seq} is more than {} above the session's acked_through ({acked_through}): \
                     seq must be at most {}; nothing of this batch was stored",
                    strider_protocol::MAX_SEQ_AHEAD,
                    acked_through.saturating_add(strider_protocol::MAX_SEQ_AHEAD)
                ),
            },
            WriteError::TimesBackwards {
                seq,
                t_start_s,
                prev_seq,
                prev_t_end_s,
            } => ApiError::Unprocessable {
                code: "stride-times-backwards",
                message: format!(
                    "stride {seq}: t_start_s = {t_start_s} s is before stride {prev_seq}'s \
                     t_end_s = {prev_t_end_s} s: a stride starts where the one before it ended, \
                     or later; nothing of this batch was stored"
                ),
            },
            WriteError::TimeSpan {
                seq,
                field,
                value,
                first_s,
            } => ApiError::Unprocessable {
                code: "stride-time-out-of-range",
                message: format!(
                    "stride {seq}: {field} = {value} s is more than {} s (7 days) from the \
                     session's first stride (t_start_s = {first_s} s); nothing of this batch \
                     was stored",
                    strider_protocol::MAX_SESSION_SPAN_S
                ),
            },
            WriteError::Missing(m) => ApiError::NotFound(m),
            WriteError::Taken(m) => ApiError::Conflict {
                code: "name-taken",
                message: m,
            },
            WriteError::Database(e) => ApiError::Internal(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_timeout_is_a_503_to_retry_that_says_it_may_have_been_applied() {
        let r = ApiError::Timeout.into_response();
        assert_eq!(r.status(), StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(
            r.headers()
                .get(header::RETRY_AFTER)
                .map(HeaderValue::as_bytes),
            Some(&b"1"[..])
        );
        let body = ApiError::Timeout.body();
        assert_eq!(body.error, "timeout");
        assert!(
            body.message.contains("may have been applied")
                && body.message.contains("safe to retry"),
            "{}",
            body.message
        );
    }
}
