//! Connection limits over real sockets: half-open connections beyond the cap, a header
//! sent a byte at a time, an idle kept-alive connection (see `strider_server::conn`).

use crate::common::*;
use reqwest::StatusCode;
use std::time::Duration;
use strider_server::conn::{Limits, OVERFLOW};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::time::Instant;

const HEADER: Duration = Duration::from_secs(1);

/// Far more than any timeout here: a connection not closed by then never will be. (The
/// bounds here say that a timeout closes, and not before its time; how promptly, under
/// load, is measured by `cargo bench -p strider-server --bench connections`.)
const GRACE: Duration = Duration::from_secs(5);

async fn limited(max_connections: usize, idle_timeout: Duration) -> TestServer {
    TestServer::with(|c| {
        c.connections = Limits {
            header_timeout: HEADER,
            idle_timeout,
            max_connections,
        };
    })
    .await
}

/// A connection that has sent half a request head.
async fn half_open(s: &TestServer) -> TcpStream {
    let mut c = TcpStream::connect(s.addr).await.expect("connect");
    c.write_all(b"GET /api/v1/responders HTTP/1.1\r\nHost: x\r\n")
        .await
        .expect("half a header");
    c
}

/// Waits for the server to close `c` (end of stream or reset); how long it took.
async fn closed(c: &mut TcpStream) -> Duration {
    let t0 = Instant::now();
    let mut buf = [0u8; 512];
    loop {
        match tokio::time::timeout(GRACE, c.read(&mut buf)).await {
            Ok(Ok(0) | Err(_)) => return t0.elapsed(),
            Ok(Ok(_)) => {}
            Err(_) => panic!("not closed within {GRACE:?}"),
        }
    }
}

/// One GET on a fresh connection: the status and the body.
async fn get_fresh(s: &TestServer, path: &str) -> (u16, String) {
    let mut c = TcpStream::connect(s.addr).await.expect("connect");
    let request = format!("GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
    c.write_all(request.as_bytes()).await.expect("request");
    let mut answer = String::new();
    tokio::time::timeout(GRACE, c.read_to_string(&mut answer))
        .await
        .expect("answered in time")
        .expect("read");
    let status = answer
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (status, answer)
}

#[tokio::test]
async fn half_open_connections_beyond_the_cap_leave_healthz_answering_and_are_closed_in_time() {
    let cap = 20;
    let s = limited(cap, Duration::from_secs(60)).await;
    // the cap, then more than the overflow lane holds
    let mut held = Vec::new();
    for _ in 0..cap + OVERFLOW + 16 {
        held.push(half_open(&s).await);
    }
    let opened = Instant::now();
    let (status, answer) = get_fresh(&s, "/healthz").await;
    assert_eq!(status, 200, "{answer}");
    let (status, answer) = get_fresh(&s, "/api/v1/responders").await;
    assert_eq!(status, 503, "{answer}");
    assert!(
        answer.contains("too-many-connections")
            && answer.to_ascii_lowercase().contains("retry-after: 1"),
        "{answer}"
    );
    // every one is closed, within the header timeout of being opened (the overflow lane's
    // own is shorter); the oldest of the lane were evicted at once
    for c in &mut held {
        closed(c).await;
    }
    let all_closed = opened.elapsed();
    assert!(
        all_closed < HEADER + GRACE,
        "the last was closed {all_closed:?} after they were opened"
    );
    // and the cap is free again
    let (status, body) = s.get("/api/v1/responders").await;
    assert_eq!(status, StatusCode::OK, "{body}");
    s.stop().await;
}

#[tokio::test]
async fn a_header_sent_a_byte_at_a_time_is_cut_at_the_header_timeout() {
    let s = limited(100, Duration::from_secs(60)).await;
    let mut c = TcpStream::connect(s.addr).await.expect("connect");
    let t0 = Instant::now();
    let header = b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa\r\n\r\n";
    let mut cut = false;
    for b in header {
        if c.write_all(&[*b]).await.is_err() {
            cut = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        if t0.elapsed() > HEADER + GRACE {
            break;
        }
    }
    // the whole header would take about 5 s; the server closes at 1 s
    if !cut {
        closed(&mut c).await;
    }
    let took = t0.elapsed();
    assert!(
        took < HEADER + GRACE && took >= HEADER,
        "closed after {took:?}"
    );
    s.stop().await;
}

#[tokio::test]
async fn a_kept_alive_connection_is_closed_when_idle_and_not_while_it_asks() {
    let idle = Duration::from_secs(1);
    let s = limited(100, idle).await;
    let mut c = TcpStream::connect(s.addr).await.expect("connect");
    // four requests 0.7 s apart on one connection, 2.8 s in all: each restarts the idle time
    for _ in 0..4 {
        c.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            .await
            .expect("request");
        let mut buf = [0u8; 1024];
        let n = tokio::time::timeout(GRACE, c.read(&mut buf))
            .await
            .expect("answered")
            .expect("read");
        assert!(
            buf[..n].starts_with(b"HTTP/1.1 200"),
            "{}",
            String::from_utf8_lossy(&buf[..n])
        );
        tokio::time::sleep(Duration::from_millis(700)).await;
    }
    // measured from after the last answer was read, a little after the server sent it
    let took = closed(&mut c).await + Duration::from_millis(700);
    assert!(
        took >= idle - Duration::from_millis(50) && took < idle + GRACE,
        "closed {took:?} after its last answer"
    );
    s.stop().await;
}

#[tokio::test]
async fn an_open_websocket_keeps_its_seat_within_the_cap() {
    let s = limited(2, Duration::from_secs(60)).await;
    let url = format!("ws://{}/api/v1/live?token={}", s.addr, s.commander);
    let mut feeds = Vec::new();
    for _ in 0..2 {
        let (feed, _) = tokio::time::timeout(GRACE, tokio_tungstenite::connect_async(url.clone()))
            .await
            .expect("in time")
            .expect("a live feed");
        feeds.push(feed);
    }
    // both seats are the sockets': the next connection is in the overflow lane
    let (status, answer) = get_fresh(&s, "/api/v1/responders").await;
    assert_eq!(status, 503, "{answer}");
    let (status, answer) = get_fresh(&s, "/healthz").await;
    assert_eq!(status, 200, "{answer}");
    // a socket closed frees its seat
    drop(feeds.pop());
    let until = Instant::now() + GRACE;
    loop {
        let (status, _) = get_fresh(&s, "/api/v1/openapi.json").await;
        if status == 200 {
            break;
        }
        assert!(Instant::now() < until, "the seat was not freed");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    drop(feeds);
    s.stop().await;
}
