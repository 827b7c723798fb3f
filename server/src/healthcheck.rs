//! `strider-server healthcheck`: one `GET` of the health route over plain HTTP/1.1, for
//! container health checks in images without a shell or curl. Exit 0 on `200`, else 1 with
//! the reason on stderr. The request goes through hyper's client, the HTTP stack the server
//! already links.

use anyhow::{Context, bail};
use http_body_util::Empty;
use hyper::Uri;
use hyper::body::Bytes;
use hyper_util::rt::TokioIo;
use std::time::Duration;

/// The address (`host:port`, port 80 by default) and the request target of a plain
/// `http://` URL.
fn target(url: &str) -> anyhow::Result<(String, Uri)> {
    let uri: Uri = url
        .parse()
        .with_context(|| format!("--url {url:?}: not a URL"))?;
    if uri.scheme_str() != Some("http") {
        bail!("--url {url:?}: expected http://HOST:PORT/PATH (https is not supported here)");
    }
    let Some(authority) = uri.authority().filter(|a| !a.host().is_empty()) else {
        bail!("--url {url:?}: no host");
    };
    let address = format!(
        "{}:{}",
        authority.host(),
        authority.port_u16().unwrap_or(80)
    );
    Ok((address, uri))
}

/// Fetches `url` within `timeout`; `Ok` only on status 200.
pub(crate) async fn check(url: &str, timeout: Duration) -> anyhow::Result<()> {
    let (address, uri) = target(url)?;
    let fetch = async {
        let stream = tokio::net::TcpStream::connect(&address)
            .await
            .with_context(|| format!("cannot connect to {address}"))?;
        let (mut sender, connection) = hyper::client::conn::http1::handshake(TokioIo::new(stream))
            .await
            .context("cannot speak HTTP/1.1 to the server")?;
        tokio::spawn(connection);
        let path = uri.path_and_query().map_or("/", |p| p.as_str());
        let request = hyper::Request::get(path)
            .header(
                hyper::header::HOST,
                uri.authority().map_or("", |a| a.as_str()),
            )
            .header(hyper::header::USER_AGENT, "strider-healthcheck")
            .body(Empty::<Bytes>::new())
            .context("building the request")?;
        let answer = sender
            .send_request(request)
            .await
            .context("cannot read the answer")?;
        anyhow::Ok(answer.status())
    };
    let status = tokio::time::timeout(timeout, fetch)
        .await
        .with_context(|| format!("{url}: no answer within {timeout:?}"))??;
    if status != hyper::StatusCode::OK {
        bail!("{url}: expected 200, got {status}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::target;

    #[test]
    fn urls_split_into_address_and_path() {
        let (address, uri) = target("http://127.0.0.1:8080/healthz").expect("a target");
        assert_eq!(
            (address.as_str(), uri.path()),
            ("127.0.0.1:8080", "/healthz")
        );
        let (address, uri) = target("http://server").expect("a target");
        assert_eq!((address.as_str(), uri.path()), ("server:80", "/"));
        assert!(target("https://x/").is_err());
        assert!(target("http:///x").is_err());
        assert!(target("not a url").is_err());
    }
}
