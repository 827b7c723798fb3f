//! Bootstrap tokens: tokens chosen by the operator, given at start (for example by
//! `docker compose` through `STRIDER_BOOTSTRAP_TOKENS`) and upserted, hashed, into the
//! store, so that agents started beside the server can hold a known token.
//!
//! The format is a comma-separated list of `commander:SECRET` and `agent:NAME:SECRET`;
//! secrets are at least 16 characters and contain no `,` or `:`. Only each secret's
//! SHA-256 is stored, as with `token create`.

use anyhow::{Context, bail};
use strider_server::auth::{Role, hash_token};
use strider_server::store;

/// One bootstrap token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Bootstrap {
    role: Role,
    responder: Option<String>,
    secret: String,
}

/// Parses `commander:SECRET,agent:NAME:SECRET,...` (whitespace around entries ignored).
pub(crate) fn parse(text: &str) -> anyhow::Result<Vec<Bootstrap>> {
    let mut out = Vec::new();
    for (i, entry) in text.split(',').map(str::trim).enumerate() {
        if entry.is_empty() {
            continue;
        }
        let parts: Vec<&str> = entry.split(':').collect();
        let (role, responder, secret) = match parts.as_slice() {
            ["commander", secret] => (Role::Commander, None, *secret),
            ["agent", name, secret] => {
                let name: strider_protocol::ResponderName = name
                    .parse()
                    .map_err(|e| anyhow::anyhow!("bootstrap token {}: {e}", i + 1))?;
                (Role::Agent, Some(name.into_string()), *secret)
            }
            _ => bail!(
                "bootstrap token {}: expected `commander:SECRET` or `agent:NAME:SECRET`",
                i + 1
            ),
        };
        if secret.len() < 16 {
            bail!(
                "bootstrap token {}: the secret must have at least 16 characters",
                i + 1
            );
        }
        out.push(Bootstrap {
            role,
            responder,
            secret: secret.to_owned(),
        });
    }
    Ok(out)
}

/// Stores every token (hashed), creating agent tokens' responders; a token already there
/// is given the role and responder asked for.
pub(crate) async fn upsert(
    conn: &mut store::Connection,
    tokens: &[Bootstrap],
    now_ms: i64,
) -> anyhow::Result<()> {
    let mut c = conn.conn();
    c.begin().await.context("starting a transaction")?;
    for t in tokens {
        let hash = hash_token(&t.secret);
        store::tokens::insert(
            c.reborrow(),
            t.role,
            t.responder.as_deref(),
            &hash,
            now_ms,
            true,
        )
        .await
        .context("storing a bootstrap token")?;
    }
    c.commit()
        .await
        .context("committing the bootstrap tokens")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::parse;

    #[test]
    fn entries_parse_and_bad_ones_say_which() {
        let t = parse("commander:0123456789abcdef, agent:ana:fedcba9876543210").unwrap_or_default();
        assert_eq!(t.len(), 2);
        assert_eq!(t[1].responder.as_deref(), Some("ana"));
        assert!(parse("commander:short").is_err());
        assert!(parse("agent:0123456789abcdef").is_err());
        assert!(parse("agent:bad name:0123456789abcdef").is_err());
        assert_eq!(parse("").map(|v| v.len()).ok(), Some(0));
    }
}
