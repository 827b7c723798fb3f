//! Bearer tokens: creating them, hashing them (only SHA-256 hashes are stored), and the
//! extractor that turns a request's token into a [`Principal`].
//!
//! HTTP requests carry `Authorization: Bearer TOKEN`; WebSockets, whose browser API cannot
//! set headers, carry `?token=TOKEN`, URL-encoded like any query parameter.

use crate::AppState;
use crate::error::ApiError;
use axum::extract::FromRequestParts;
use axum::http::header::AUTHORIZATION;
use axum::http::request::Parts;
use rand::RngCore;
use sha2::{Digest, Sha256};

/// What a token may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// An agent: create and feed sessions of its own responder.
    Agent,
    /// A commander: read everything, set anchors, acknowledge alarms.
    Commander,
}

impl Role {
    /// The name stored in the tokens table.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Agent => "agent",
            Self::Commander => "commander",
        }
    }
}

/// Who a request comes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Principal {
    /// The agent of the named responder.
    Agent(String),
    /// A commander.
    Commander,
}

impl Principal {
    /// Ok when this is the agent of `responder`; 403 otherwise.
    pub fn require_agent_of(&self, responder: &str) -> Result<(), ApiError> {
        match self {
            Self::Agent(name) if name == responder => Ok(()),
            Self::Agent(name) => Err(ApiError::Forbidden(format!(
                "this token belongs to the agent of `{name}`, not of `{responder}`"
            ))),
            Self::Commander => Err(ApiError::Forbidden(
                "commander tokens cannot ingest strides".into(),
            )),
        }
    }

    /// Ok for a commander; 403 otherwise.
    pub fn require_commander(&self) -> Result<(), ApiError> {
        match self {
            Self::Commander => Ok(()),
            Self::Agent(_) => Err(ApiError::Forbidden("this needs a commander token".into())),
        }
    }
}

/// A new random token: 32 bytes from the thread's CSPRNG, hex-encoded.
pub fn new_token() -> String {
    let mut bytes = [0u8; 32];
    rand::rng().fill_bytes(&mut bytes);
    hex(&bytes)
}

/// The SHA-256 of a token, as stored.
pub fn hash_token(token: &str) -> [u8; 32] {
    Sha256::digest(token.as_bytes()).into()
}

fn hex(bytes: &[u8]) -> String {
    use std::fmt::Write;
    bytes
        .iter()
        .fold(String::with_capacity(bytes.len() * 2), |mut s, b| {
            let _ = write!(s, "{b:02x}");
            s
        })
}

/// The `token` of a query string.
#[derive(Debug, serde::Deserialize)]
struct TokenQuery {
    token: Option<String>,
}

/// The token a request carries: the bearer token, or else, where `query` allows it (the
/// WebSocket handlers, see [`WsPrincipal`]: a browser cannot give a WebSocket a header),
/// the `?token=` query parameter, URL-decoded (what a browser's `URLSearchParams` sends for
/// a secret with `+`, `/` or `=`). A `?token=` anywhere else is refused: query strings end
/// up in proxies' logs and browsers' histories.
fn token_of(parts: &Parts, query: bool) -> Result<Option<String>, ApiError> {
    if let Some(value) = parts.headers.get(AUTHORIZATION) {
        let bearer = value.to_str().ok().and_then(|v| {
            v.strip_prefix("Bearer ")
                .or_else(|| v.strip_prefix("bearer "))
        });
        return Ok(bearer.map(|t| t.trim().to_owned()));
    }
    let Some(token) = axum::extract::Query::<TokenQuery>::try_from_uri(&parts.uri)
        .ok()
        .and_then(|q| q.0.token)
    else {
        return Ok(None);
    };
    if query {
        Ok(Some(token))
    } else {
        Err(ApiError::BadRequest {
            code: "token-in-query",
            message: "?token= is taken only on the WebSocket routes (/api/v1/live, \
                      /api/v1/sessions/{id}/ingest); send the token as `Authorization: \
                      Bearer TOKEN`"
                .into(),
        })
    }
}

/// The principal of `parts`, its token taken from the query too when `query`.
async fn principal_of(parts: &Parts, state: &AppState, query: bool) -> Result<Principal, ApiError> {
    let Some(token) = token_of(parts, query)? else {
        return Err(ApiError::Unauthorized);
    };
    state
        .authenticate(&token)
        .await?
        .ok_or(ApiError::Unauthorized)
}

impl FromRequestParts<AppState> for Principal {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &AppState,
    ) -> Result<Self, Self::Rejection> {
        principal_of(parts, state, false).await
    }
}

/// The principal of a WebSocket handshake: as [`Principal`], but the token may also come
/// as `?token=`. Only the WebSocket handlers take it.
#[derive(Debug, Clone)]
pub struct WsPrincipal(pub Principal);

impl FromRequestParts<AppState> for WsPrincipal {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &AppState,
    ) -> Result<Self, Self::Rejection> {
        principal_of(parts, state, true).await.map(WsPrincipal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_long_random_hex_and_hash_stably() {
        let (a, b) = (new_token(), new_token());
        assert_eq!(a.len(), 64);
        assert_ne!(a, b);
        assert!(a.bytes().all(|c| c.is_ascii_hexdigit()));
        assert_eq!(hash_token(&a), hash_token(&a));
        assert_ne!(hash_token(&a), hash_token(&b));
    }

    fn parts(uri: &str) -> Parts {
        axum::http::Request::get(uri)
            .body(())
            .expect("a request")
            .into_parts()
            .0
    }

    fn token(parts: &Parts) -> Option<String> {
        token_of(parts, true).expect("a WebSocket handler takes a token in the query")
    }

    #[test]
    fn a_query_token_is_url_decoded_as_browsers_encode_it() {
        let secret = "Abc+def/ghij=klmnop123";
        let encoded = "Abc%2Bdef%2Fghij%3Dklmnop123";
        let t = token(&parts(&format!("/api/v1/live?since=3&token={encoded}")));
        assert_eq!(t.as_deref(), Some(secret));
        // written unencoded, `+` is a space as in any query: not the secret
        let t = token(&parts(&format!("/api/v1/live?token={secret}")));
        assert_eq!(t.as_deref(), Some("Abc def/ghij=klmnop123"));
        assert_eq!(
            token(&parts("/api/v1/live?token=abc")).as_deref(),
            Some("abc")
        );
        assert_eq!(token(&parts("/api/v1/live?since=1")), None);
    }

    #[test]
    fn a_query_token_is_refused_where_a_header_is_expected() {
        for uri in [
            "/api/v1/responders?token=abc",
            "/api/v1/sessions/12/strides?token=abc",
            "/api/v1/responders/ana/track?format=csv&token=abc",
        ] {
            match token_of(&parts(uri), false) {
                Err(ApiError::BadRequest { code, message }) => {
                    assert_eq!(code, "token-in-query");
                    assert!(message.contains("Authorization"), "{message}");
                }
                other => panic!("{uri}: {other:?}"),
            }
        }
        // no token at all is not this error, and the header is taken as before
        assert!(matches!(
            token_of(&parts("/api/v1/responders"), false),
            Ok(None)
        ));
        let mut p = parts("/api/v1/responders");
        p.headers
            .insert(AUTHORIZATION, "Bearer abc".parse().expect("a header"));
        assert_eq!(
            token_of(&p, false).expect("a header token").as_deref(),
            Some("abc")
        );
    }

    #[test]
    fn agents_ingest_only_for_themselves() {
        let p = Principal::Agent("ana".into());
        assert!(p.require_agent_of("ana").is_ok());
        assert!(matches!(
            p.require_agent_of("bo"),
            Err(ApiError::Forbidden(_))
        ));
        assert!(p.require_commander().is_err());
        assert!(Principal::Commander.require_commander().is_ok());
    }
}
