//! `strider-server healthcheck`: one `GET` of the health route over plain HTTP/1.1, for
//! container health checks in images without a shell or curl. Exit 0 on `200`, else 1 with
//! the reason on stderr.

use anyhow::{Context, bail};
use std::io::{Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::time::Duration;

/// Splits `http://host:port/path` into the address and the path.
fn parse(url: &str) -> anyhow::Result<(String, String)> {
    let Some(rest) = url.strip_prefix("http://") else {
        bail!("--url {url:?}: expected http://HOST:PORT/PATH (https is not supported here)");
    };
    let (authority, path) = match rest.find('/') {
        Some(i) => (&rest[..i], &rest[i..]),
        None => (rest, "/"),
    };
    if authority.is_empty() {
        bail!("--url {url:?}: no host");
    }
    let authority = if authority
        .rsplit_once(':')
        .is_some_and(|(_, p)| p.parse::<u16>().is_ok())
    {
        authority.to_owned()
    } else {
        format!("{authority}:80")
    };
    Ok((authority, path.to_owned()))
}

/// Fetches `url` within `timeout`; `Ok` only on status 200.
pub(crate) fn check(url: &str, timeout: Duration) -> anyhow::Result<()> {
    let (authority, path) = parse(url)?;
    let addr = authority
        .to_socket_addrs()
        .with_context(|| format!("cannot resolve {authority}"))?
        .next()
        .with_context(|| format!("{authority} resolves to no address"))?;
    let mut stream = TcpStream::connect_timeout(&addr, timeout)
        .with_context(|| format!("cannot connect to {addr}"))?;
    stream.set_read_timeout(Some(timeout))?;
    stream.set_write_timeout(Some(timeout))?;
    let host = authority
        .rsplit_once(':')
        .map_or(authority.as_str(), |(h, _)| h);
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\nUser-Agent: strider-healthcheck\r\n\r\n"
    )
    .context("cannot send the request")?;
    let mut head = Vec::new();
    let mut buf = [0u8; 512];
    while !head.windows(2).any(|w| w == b"\r\n") && head.len() < 8192 {
        let n = stream.read(&mut buf).context("cannot read the answer")?;
        if n == 0 {
            break;
        }
        head.extend_from_slice(&buf[..n]);
    }
    let text = String::from_utf8_lossy(&head);
    let status_line = text.lines().next().unwrap_or_default();
    let code = status_line.split_whitespace().nth(1).unwrap_or_default();
    if code != "200" {
        bail!("{url}: expected 200, got {status_line:?}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::parse;

    #[test]
    fn urls_split_into_address_and_path() {
        assert_eq!(
            parse("http://127.0.0.1:8080/healthz").ok(),
            Some(("127.0.0.1:8080".into(), "/healthz".into()))
        );
        assert_eq!(
            parse("http://server").ok(),
            Some(("server:80".into(), "/".into()))
        );
        assert!(parse("https://x/").is_err());
        assert!(parse("http:///x").is_err());
    }
}
