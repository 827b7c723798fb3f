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

/// The token a request carries: the bearer token, or else the `?token=` query parameter,
/// URL-decoded (what a browser's `URLSearchParams` sends for a secret with `+`, `/` or
/// `=`).
fn token_of(parts: &Parts) -> Option<String> {
    if let Some(value) = parts.headers.get(AUTHORIZATION) {
        let bearer = value.to_str().ok().and_then(|v| {
            v.strip_prefix("Bearer ")
                .or_else(|| v.strip_prefix("bearer "))
        });
        return bearer.map(|t| t.trim().to_owned());
    }
    axum::extract::Query::<TokenQuery>::try_from_uri(&parts.uri)
        .ok()
        .and_then(|q| q.0.token)
}

impl FromRequestParts<AppState> for Principal {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &AppState,
    ) -> Result<Self, Self::Rejection> {
        let Some(token) = token_of(parts) else {
            return Err(ApiError::Unauthorized);
        };
        state
            .authenticate(&token)
            .await?
            .ok_or(ApiError::Unauthorized)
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

    #[test]
    fn a_query_token_is_url_decoded_as_browsers_encode_it() {
        let secret = "Abc+def/ghij=klmnop123";
        let encoded = "Abc%2Bdef%2Fghij%3Dklmnop123";
        let token = token_of(&parts(&format!("/api/v1/live?since=3&token={encoded}")));
        assert_eq!(token.as_deref(), Some(secret));
        // written unencoded, `+` is a space as in any query: not the secret
        let token = token_of(&parts(&format!("/api/v1/live?token={secret}")));
        assert_eq!(token.as_deref(), Some("Abc def/ghij=klmnop123"));
        assert_eq!(
            token_of(&parts("/api/v1/live?token=abc")).as_deref(),
            Some("abc")
        );
        assert_eq!(token_of(&parts("/api/v1/live?since=1")), None);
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
