//! The router: every route of the API (the handlers in [`crate::api`], [`crate::live`],
//! [`crate::building_api`], and [`crate::openapi`]'s document), with the body limit, request
//! timeout, request ids, tracing and the JSON fallbacks. Apart from the handlers, so that
//! the document (which lists the handlers) and the router (which serves it) use each other
//! through neither.

use crate::AppState;
use crate::api;
use crate::error::ApiError;
use axum::Router;
use axum::error_handling::HandleErrorLayer;
use axum::extract::DefaultBodyLimit;
use axum::http::{HeaderName, Request};
use axum::routing::{get, post, put};
use tower::ServiceBuilder;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::trace::TraceLayer;

/// Every route, with the body limit, request timeout, request ids and tracing.
pub fn router(state: AppState) -> Router {
    let x_request_id = HeaderName::from_static("x-request-id");
    let timeout = state.config.request_timeout;
    let body_limit = state.config.max_body_bytes;
    Router::new()
        .route("/healthz", get(api::healthz))
        .route("/api/v1/openapi.json", get(crate::openapi::document))
        .route("/api/v1/sessions", post(api::create_session))
        .route("/api/v1/sessions/{id}/strides", post(api::ingest))
        .route("/api/v1/sessions/{id}/ingest", get(crate::live::ingest_socket))
        .route("/api/v1/sessions/{id}/close", post(api::close_session))
        .route("/api/v1/sessions/{id}/anchor", put(api::set_anchor).get(api::get_anchor))
        .route("/api/v1/responders", get(api::responders))
        .route("/api/v1/responders/{name}", get(api::responder))
        .route("/api/v1/responders/{name}/track", get(api::track))
        .route("/api/v1/responders/{name}/sessions", get(api::sessions))
        .route("/api/v1/responders/{name}/alarm/ack", post(api::acknowledge))
        .route(
            "/api/v1/responders/{name}/contact/ack",
            post(api::acknowledge_contact),
        )
        .route("/api/v1/events", get(api::events))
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
