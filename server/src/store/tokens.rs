//! Bearer tokens: stored as the SHA-256 of the token, agent tokens with their responder.

use super::{Conn, on};
use crate::auth::{Principal, Role};

/// Creates a token for `role` (agent tokens name their responder) and returns it; only
/// its SHA-256 is stored.
pub async fn create_token(
    mut c: Conn<'_>,
    role: Role,
    responder: Option<&str>,
    now_ms: i64,
) -> Result<String, sqlx::Error> {
    let token = crate::auth::new_token();
    let hash = crate::auth::hash_token(&token);
    c.begin().await?;
    insert(c.reborrow(), role, responder, &hash, now_ms, false).await?;
    c.commit().await?;
    Ok(token)
}

/// Stores responder `name` if it is not stored yet.
pub async fn insert_responder(c: Conn<'_>, name: &str, now_ms: i64) -> Result<(), sqlx::Error> {
    let sql = "INSERT INTO responders (name, created_ms) VALUES ($1, $2) ON CONFLICT DO NOTHING";
    on!(c, |c| sqlx::query(sql)
        .bind(name)
        .bind(now_ms)
        .execute(&mut *c)
        .await
        .map(|_| ()))
}

/// Stores the token whose hash is `hash` for `role`, creating an agent token's responder,
/// inside the caller's transaction. With `replace`, a token already stored is given this
/// role and responder (the bootstrap tokens an operator may re-assign); without, a second
/// token with the same hash is an error.
pub async fn insert(
    mut c: Conn<'_>,
    role: Role,
    responder: Option<&str>,
    hash: &[u8; 32],
    now_ms: i64,
    replace: bool,
) -> Result<(), sqlx::Error> {
    if let Some(name) = responder {
        insert_responder(c.reborrow(), name, now_ms).await?;
    }
    let sql = if replace {
        "INSERT INTO tokens (hash, role, responder, created_ms) VALUES ($1, $2, $3, $4) \
         ON CONFLICT (hash) DO UPDATE SET role = excluded.role, responder = excluded.responder"
    } else {
        "INSERT INTO tokens (hash, role, responder, created_ms) VALUES ($1, $2, $3, $4)"
    };
    on!(c, |c| sqlx::query(sql)
        .bind(&hash[..])
        .bind(role.as_str())
        .bind(responder)
        .bind(now_ms)
        .execute(&mut *c)
        .await
        .map(|_| ()))
}

/// The principal a token hash belongs to, if any.
pub async fn lookup_token(c: Conn<'_>, hash: &[u8; 32]) -> Result<Option<Principal>, sqlx::Error> {
    let sql = "SELECT role, responder FROM tokens WHERE hash = $1";
    let row: Option<(String, Option<String>)> = on!(c, |c| sqlx::query_as(sql)
        .bind(&hash[..])
        .fetch_optional(&mut *c)
        .await)?;
    Ok(
        row.and_then(|(role, responder)| match (role.as_str(), responder) {
            ("agent", Some(name)) => Some(Principal::Agent(name)),
            ("commander", _) => Some(Principal::Commander),
            _ => None,
        }),
    )
}
