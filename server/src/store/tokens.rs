//! Bearer tokens: stored as the SHA-256 of the token, agent tokens with their responder.

use crate::auth::{Principal, Role};
use sqlx::{Connection, SqliteConnection, SqlitePool};

/// Creates a token for `role` (agent tokens name their responder) and returns it; only
/// its SHA-256 is stored.
pub async fn create_token(
    conn: &mut SqliteConnection,
    role: Role,
    responder: Option<&str>,
    now_ms: i64,
) -> Result<String, sqlx::Error> {
    let token = crate::auth::new_token();
    let mut tx = conn.begin().await?;
    insert(
        &mut tx,
        role,
        responder,
        &crate::auth::hash_token(&token),
        now_ms,
        false,
    )
    .await?;
    tx.commit().await?;
    Ok(token)
}

/// Stores the token whose hash is `hash` for `role`, creating an agent token's responder,
/// inside the caller's transaction. With `replace`, a token already stored is given this
/// role and responder (the bootstrap tokens an operator may re-assign); without, a second
/// token with the same hash is an error.
pub async fn insert(
    conn: &mut SqliteConnection,
    role: Role,
    responder: Option<&str>,
    hash: &[u8; 32],
    now_ms: i64,
    replace: bool,
) -> Result<(), sqlx::Error> {
    if let Some(name) = responder {
        sqlx::query(
            "INSERT INTO responders (name, created_ms) VALUES (?, ?) ON CONFLICT DO NOTHING",
        )
        .bind(name)
        .bind(now_ms)
        .execute(&mut *conn)
        .await?;
    }
    let sql = if replace {
        "INSERT INTO tokens (hash, role, responder, created_ms) VALUES (?, ?, ?, ?) \
         ON CONFLICT (hash) DO UPDATE SET role = excluded.role, responder = excluded.responder"
    } else {
        "INSERT INTO tokens (hash, role, responder, created_ms) VALUES (?, ?, ?, ?)"
    };
    sqlx::query(sql)
        .bind(&hash[..])
        .bind(role.as_str())
        .bind(responder)
        .bind(now_ms)
        .execute(&mut *conn)
        .await?;
    Ok(())
}

/// The principal a token hash belongs to, if any.
pub async fn lookup_token(
    pool: &SqlitePool,
    hash: &[u8; 32],
) -> Result<Option<Principal>, sqlx::Error> {
    let row: Option<(String, Option<String>)> =
        sqlx::query_as("SELECT role, responder FROM tokens WHERE hash = ?")
            .bind(&hash[..])
            .fetch_optional(pool)
            .await?;
    Ok(
        row.and_then(|(role, responder)| match (role.as_str(), responder) {
            ("agent", Some(name)) => Some(Principal::Agent(name)),
            ("commander", _) => Some(Principal::Commander),
            _ => None,
        }),
    )
}
