//! Bootstrap tokens: tokens chosen by the operator, given at start (for example by
//! `docker compose` through `STRIDER_BOOTSTRAP_TOKENS`) and upserted, hashed, into the
//! store, so that agents started beside the server can hold a known token.
//!
//! The format is a comma-separated list of `commander:SECRET` and `agent:NAME:SECRET`;
//! secrets contain no `,` or `:` and must look random (see [`check_secret`]): only each
//! secret's SHA-256 is stored, as with `token create`, which is safe for a random secret of
//! 128 bits and not for a word someone chose.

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
        if let Err(why) = check_secret(secret) {
            bail!(
                "bootstrap token {}: {why}; make one with `openssl rand -hex 16` (32 hex \
                 characters) or `head -c 16 /dev/urandom | base64` (22 or more)",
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

/// Whether `secret` can hold 128 random bits and does not look chosen: 32 characters or
/// more if it is all hexadecimal digits, else 22 or more (base64) with at least two of
/// lower case, upper case and digits; and no character in more than 40 % of it, nor runs
/// like `abcd` or `4321` over half of it. These catch words, names and patterns, not every
/// weak secret, and a secret from a random source passes them: by the binomial tails, a
/// random 32-digit hex secret fails the repeats with a chance of 4 in 10^7 (one digit 13
/// times or more), a random 22-character base64 one the classes with 2.5 in 10^8.
pub(crate) fn check_secret(secret: &str) -> Result<(), String> {
    let chars: Vec<char> = secret.chars().collect();
    let n = chars.len();
    let hex = chars.iter().all(char::is_ascii_hexdigit);
    if hex && n < 32 {
        return Err(format!(
            "the secret has {n} hexadecimal digits, fewer than the 32 of 128 bits"
        ));
    }
    if !hex && n < 22 {
        return Err(format!(
            "the secret has {n} characters, fewer than the 22 of 128 bits in base64"
        ));
    }
    if !hex {
        let classes = [
            chars.iter().any(char::is_ascii_lowercase),
            chars.iter().any(char::is_ascii_uppercase),
            chars.iter().any(char::is_ascii_digit),
        ];
        if classes.iter().filter(|c| **c).count() < 2 {
            return Err(
                "the secret does not look random: it lacks two of lower case, \
                        upper case and digits"
                    .into(),
            );
        }
    }
    let most = chars
        .iter()
        .map(|c| chars.iter().filter(|d| *d == c).count())
        .max()
        .unwrap_or(0);
    if most * 5 > n * 2 {
        return Err("the secret does not look random: one character is over 40 % of it".into());
    }
    let steps = chars
        .windows(2)
        .filter(|w| (w[1] as i64 - w[0] as i64).abs() == 1)
        .count();
    if steps * 2 > n {
        return Err("the secret does not look random: it runs like abcd or 4321".into());
    }
    Ok(())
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
    use super::{check_secret, parse};

    #[test]
    fn entries_parse_and_bad_ones_say_which() {
        let t = parse(&format!("commander:{HEX}, agent:ana:{B64}")).unwrap_or_default();
        assert_eq!(t.len(), 2);
        assert_eq!(t[1].responder.as_deref(), Some("ana"));
        assert!(parse("commander:short").is_err());
        assert!(parse(&format!("agent:{HEX}")).is_err());
        assert!(parse(&format!("agent:bad name:{HEX}")).is_err());
        assert_eq!(parse("").map(|v| v.len()).ok(), Some(0));
    }

    /// `openssl rand -hex 16` and `head -c 16 /dev/urandom | base64`.
    const HEX: &str = "9f3c1e7a5b0d4c2e8a6f1b3d7e9c0a42";
    const B64: &str = "kX8vQ2mZ/pL4tR7wYb1nEg==";

    /// Secrets from a random source pass: 10 000 of `openssl rand -hex 16`'s shape and
    /// 10 000 of `head -c 16 /dev/urandom | base64`'s (with repeats refused over a quarter,
    /// about 0.17 % of random hex secrets were, by the binomial tail).
    #[test]
    fn random_secrets_pass() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(16);
        const B64: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        for _ in 0..10_000 {
            let hex: String = (0..16)
                .map(|_| format!("{:02x}", rng.random::<u8>()))
                .collect();
            assert_eq!(check_secret(&hex), Ok(()), "{hex}");
            let b64: String = (0..22)
                .map(|_| B64[rng.random_range(0..64)] as char)
                .chain("==".chars())
                .collect();
            assert_eq!(check_secret(&b64), Ok(()), "{b64}");
        }
    }

    #[test]
    fn secrets_must_look_random_and_the_error_says_how_to_make_one() {
        for good in [HEX, B64, "Qm9vdHN0cmFwU2VjcmV0IQ", "7Hq2-Lw9_xPz4Rk8Vt3mNc"] {
            assert_eq!(check_secret(good), Ok(()), "{good}");
        }
        for bad in [
            "0123456789abcdef",                         // 64 bits
            "9f3c1e7a5b0d4c2e8a6f1b3d7e9c0a4",          // 31 hex digits
            "kX8vQ2mZ/pL4tR7wYb1nE",                    // 21 characters
            "correct-horse-battery-staple",             // words
            "CORRECTHORSEBATTERYSTAPLE",                // one class
            "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa",         // one character
            "abcdefghijklmnopqrstuvwxyz0123456789ABCD", // runs
            "0123456789abcdef0123456789abcdef",         // runs, hexadecimal
        ] {
            assert!(check_secret(bad).is_err(), "{bad}");
        }
        let e = parse("commander:correct-horse-battery-staple")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            e.contains("bootstrap token 1") && e.contains("openssl rand -hex 16"),
            "{e}"
        );
    }
}
