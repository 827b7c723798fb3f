//! `strider-server healthcheck`: one `GET` of the health route over HTTP/1.1, plain or over
//! TLS, for container health checks in images without a shell or curl. Exit 0 on `200`,
//! else 1 with the reason on stderr. The request goes through hyper's client and rustls,
//! the HTTP and TLS stacks the server already links.

use anyhow::{Context, bail};
use http_body_util::Empty;
use hyper::Uri;
use hyper::body::Bytes;
use hyper_util::rt::TokioIo;
use std::path::Path;
use std::time::Duration;

/// The address (`host:port`, port 80 or 443 by default), the request target of an
/// `http://` or `https://` URL, and whether it is https.
fn target(url: &str) -> anyhow::Result<(String, Uri, bool)> {
    let uri: Uri = url
        .parse()
        .with_context(|| format!("--url {url:?}: not a URL"))?;
    let tls = match uri.scheme_str() {
        Some("http") => false,
        Some("https") => true,
        _ => bail!("--url {url:?}: expected http://HOST:PORT/PATH or https://HOST:PORT/PATH"),
    };
    let Some(authority) = uri.authority().filter(|a| !a.host().is_empty()) else {
        bail!("--url {url:?}: no host");
    };
    let address = format!(
        "{}:{}",
        authority.host(),
        authority.port_u16().unwrap_or(if tls { 443 } else { 80 })
    );
    Ok((address, uri, tls))
}

/// The client side of TLS: trusting `ca_cert` alone, or the system's roots.
fn connector(ca_cert: Option<&Path>) -> anyhow::Result<tokio_rustls::TlsConnector> {
    use rustls_pki_types::CertificateDer;
    use rustls_pki_types::pem::PemObject;
    let mut roots = rustls::RootCertStore::empty();
    match ca_cert {
        Some(path) => {
            for cert in CertificateDer::pem_file_iter(path)
                .with_context(|| format!("--ca-cert {}", path.display()))?
            {
                roots
                    .add(cert.with_context(|| format!("--ca-cert {}", path.display()))?)
                    .with_context(|| format!("--ca-cert {}", path.display()))?;
            }
        }
        None => {
            let found = rustls_native_certs::load_native_certs();
            roots.add_parsable_certificates(found.certs);
        }
    }
    if roots.is_empty() {
        bail!("no certificate authority to trust: give --ca-cert");
    }
    let config = rustls::ClientConfig::builder_with_provider(strider_server::tls::provider())
        .with_safe_default_protocol_versions()?
        .with_root_certificates(roots)
        .with_no_client_auth();
    Ok(tokio_rustls::TlsConnector::from(std::sync::Arc::new(
        config,
    )))
}

/// Fetches `url` within `timeout`; `Ok` only on status 200.
pub(crate) async fn check(
    url: &str,
    ca_cert: Option<&Path>,
    timeout: Duration,
) -> anyhow::Result<()> {
    let (address, uri, tls) = target(url)?;
    let connector = tls.then(|| connector(ca_cert)).transpose()?;
    let fetch = async {
        let stream = tokio::net::TcpStream::connect(&address)
            .await
            .with_context(|| format!("cannot connect to {address}"))?;
        let mut sender = match connector {
            None => handshake(stream).await?,
            Some(connector) => {
                let host = uri.host().unwrap_or_default().trim_matches(['[', ']']);
                let name = rustls_pki_types::ServerName::try_from(host.to_owned())
                    .with_context(|| format!("{host:?} is not a server name"))?;
                let stream = connector
                    .connect(name, stream)
                    .await
                    .with_context(|| format!("TLS with {address} failed"))?;
                handshake(stream).await?
            }
        };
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

async fn handshake<S>(
    io: S,
) -> anyhow::Result<hyper::client::conn::http1::SendRequest<Empty<Bytes>>>
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
{
    let (sender, connection) = hyper::client::conn::http1::handshake(TokioIo::new(io))
        .await
        .context("cannot speak HTTP/1.1 to the server")?;
    tokio::spawn(connection);
    Ok(sender)
}

#[cfg(test)]
mod tests {
    use super::target;

    #[test]
    fn urls_split_into_address_and_path() {
        let (address, uri, tls) = target("http://127.0.0.1:8080/healthz").expect("a target");
        assert_eq!(
            (address.as_str(), uri.path(), tls),
            ("127.0.0.1:8080", "/healthz", false)
        );
        let (address, uri, tls) = target("http://server").expect("a target");
        assert_eq!(
            (address.as_str(), uri.path(), tls),
            ("server:80", "/", false)
        );
        let (address, _, tls) = target("https://server/healthz").expect("a target");
        assert_eq!((address.as_str(), tls), ("server:443", true));
        assert!(target("ftp://x/").is_err());
        assert!(target("http:///x").is_err());
        assert!(target("not a url").is_err());
    }
}
