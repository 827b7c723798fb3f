//! HTTPS and WSS: the API and the live feed over TLS, a client that trusts another
//! authority refused, plain HTTP to the TLS port told to use https, and a certificate
//! replaced by a reload.

use crate::common::*;
use futures_util::StreamExt;
use reqwest::StatusCode;
use tokio_tungstenite::tungstenite::Message;

/// A client that trusts the authority `ca_pem` alone.
fn trusting(ca_pem: &str) -> reqwest::Client {
    reqwest::Client::builder()
        .timeout(STEP)
        .tls_built_in_root_certs(false)
        .add_root_certificate(reqwest::Certificate::from_pem(ca_pem.as_bytes()).expect("ca"))
        .build()
        .expect("client")
}

/// The causes of `e`, joined.
fn causes(e: &reqwest::Error) -> String {
    let mut text = e.to_string();
    let mut cause = std::error::Error::source(e);
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}

#[tokio::test]
async fn the_api_and_the_live_feed_answer_over_tls() {
    let (s, made, _) = TestServer::over_tls().await;
    let id = s.session("ana").await;
    let (status, body) = s.ingest("ana", id, &strides(1, 5)).await;
    assert_eq!(
        (status, body["acked_through"].as_u64()),
        (StatusCode::OK, Some(5)),
        "{body}"
    );
    let (status, ana) = s.get("/api/v1/responders/ana").await;
    assert_eq!(
        (status, ana["strides"].as_u64()),
        (StatusCode::OK, Some(5)),
        "{ana}"
    );
    // the live feed over wss, trusting the same authority
    let url = format!(
        "wss://localhost:{}/api/v1/live?token={}",
        s.addr.port(),
        s.commander
    );
    let connector = strider_e2e::ws_trusting(made.ca_pem.as_bytes());
    let (mut feed, _) = tokio::time::timeout(
        STEP,
        tokio_tungstenite::connect_async_tls_with_config(url, None, false, Some(connector)),
    )
    .await
    .expect("in time")
    .expect("wss");
    let first = tokio::time::timeout(STEP, feed.next())
        .await
        .expect("a message");
    let Some(Ok(Message::Text(text))) = first else {
        panic!("not a text message: {first:?}");
    };
    assert!(
        text.contains("\"snapshot\"") && text.contains("\"ana\""),
        "{text}"
    );
    s.stop().await;
}

#[tokio::test]
async fn another_authority_and_plain_http_are_refused_with_what_went_wrong() {
    let (s, _, _) = TestServer::over_tls().await;
    let other = strider_server::tls::self_signed("Other CA", &["localhost".to_owned()])
        .expect("certificates");
    let e = trusting(&other.ca_pem)
        .get(s.url("/healthz"))
        .send()
        .await
        .expect_err("an unknown issuer");
    let why = causes(&e);
    assert!(why.contains("UnknownIssuer"), "{why}");
    // plain HTTP to the TLS port: a plain answer that says to use https
    let r = reqwest::get(format!("http://127.0.0.1:{}/healthz", s.addr.port()))
        .await
        .expect("a plain answer");
    assert_eq!(r.status(), StatusCode::BAD_REQUEST);
    let body: serde_json::Value = r.json().await.expect("json");
    assert_eq!(body["error"], "https-required", "{body}");
    s.stop().await;
}

#[tokio::test]
async fn a_reload_serves_the_new_certificate_and_a_bad_one_keeps_the_old() {
    let (s, made, tls) = TestServer::over_tls().await;
    let next = strider_server::tls::self_signed("Next CA", &["localhost".to_owned()])
        .expect("certificates");
    // a broken key: the reload fails, the old certificate is still served
    std::fs::write(s.dir.path().join("key.pem"), "not a key").expect("write");
    assert!(tls.reload().is_err());
    let r = trusting(&made.ca_pem).get(s.url("/healthz")).send().await;
    assert_eq!(r.expect("old certificate").status(), StatusCode::OK);
    std::fs::write(s.dir.path().join("cert.pem"), &next.cert_pem).expect("write");
    std::fs::write(s.dir.path().join("key.pem"), &next.key_pem).expect("write");
    tls.reload().expect("reload");
    let r = trusting(&next.ca_pem).get(s.url("/healthz")).send().await;
    assert_eq!(r.expect("new certificate").status(), StatusCode::OK);
    let e = trusting(&made.ca_pem)
        .get(s.url("/healthz"))
        .send()
        .await
        .expect_err("the old authority no longer signs it");
    assert!(causes(&e).contains("UnknownIssuer"), "{}", causes(&e));
    s.stop().await;
}
