//! The WebSockets against a real server: the live feed (snapshot, deltas, lag, resume,
//! anchors), status and PASS alarms at the real timings on a stepped server, and the ingest
//! socket.

use crate::common::*;
use futures_util::{SinkExt, StreamExt};
use reqwest::StatusCode;
use serde_json::{Value, json};
use std::sync::Arc;
use strider_protocol::WireStride;
use strider_protocol::live::AlarmKind;
use strider_server::clock::{Clock, ManualClock};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

type Ws = WebSocketStream<MaybeTlsStream<TcpStream>>;

async fn connect(s: &TestServer, path_and_query: &str) -> Ws {
    let url = format!("ws://{}{path_and_query}", s.addr);
    let (ws, _) = tokio::time::timeout(STEP, tokio_tungstenite::connect_async(url))
        .await
        .expect("in time")
        .expect("connect");
    ws
}

async fn live(s: &TestServer, since: Option<u64>) -> Ws {
    let since = since.map(|k| format!("&since={k}")).unwrap_or_default();
    connect(s, &format!("/api/v1/live?token={}{since}", s.commander)).await
}

/// The next JSON text message (pings and pongs skipped).
async fn next(ws: &mut Ws) -> Value {
    loop {
        let m = tokio::time::timeout(STEP, ws.next())
            .await
            .expect("a message in time")
            .expect("open")
            .expect("ok");
        if let Message::Text(t) = m {
            return serde_json::from_str(t.as_str()).expect("json");
        }
    }
}

/// Reads until a message satisfies `pred`.
async fn until(ws: &mut Ws, pred: impl Fn(&Value) -> bool) -> Value {
    loop {
        let m = next(ws).await;
        if pred(&m) {
            return m;
        }
    }
}

#[tokio::test]
async fn the_feed_starts_with_a_snapshot_then_sends_positions_in_seq_order() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    s.ingest("ana", id, &strides(1, 2)).await;
    let mut ws = live(&s, None).await;
    let snap = next(&mut ws).await;
    assert_eq!(snap["type"], "snapshot");
    assert_eq!(snap["responders"][0]["name"], "ana");
    assert_eq!(snap["responders"][0]["strides"], 2);
    let base = snap["seq"].as_u64().unwrap();
    s.ingest("ana", id, &strides(3, 5)).await;
    for (k, stride_seq) in (3..=5).enumerate() {
        let m = next(&mut ws).await;
        assert_eq!(m["type"], "position", "{m}");
        assert_eq!(m["seq"].as_u64(), Some(base + 1 + k as u64));
        assert_eq!(m["stride_seq"], stride_seq);
        assert_eq!(m["responder"], "ana");
    }
    // a moved anchor is published with the new position
    let r = s
        .http
        .put(s.url(&format!("/api/v1/sessions/{id}/anchor")))
        .bearer_auth(&s.commander)
        .json(&json!({ "north_m": 7.0 }))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let m = until(&mut ws, |m| m["type"] == "anchor").await;
    assert!(m["position"]["north_m"].as_f64().unwrap() > 7.0);
    s.stop().await;
}

#[tokio::test]
async fn the_feed_needs_a_commander_token() {
    let s = TestServer::start().await;
    let url = format!("ws://{}/api/v1/live?token=nope", s.addr);
    assert!(tokio_tungstenite::connect_async(url).await.is_err());
    let url = format!("ws://{}/api/v1/live?token={}", s.addr, s.agent("ana"));
    assert!(tokio_tungstenite::connect_async(url).await.is_err());
    s.stop().await;
}

#[tokio::test]
async fn a_lagging_client_gets_a_fresh_snapshot_not_silence() {
    let s = TestServer::with(|c| c.live_buffer = 4).await;
    let id = s.session("ana").await;
    let mut ws = live(&s, None).await;
    assert_eq!(next(&mut ws).await["type"], "snapshot");
    // 100 positions published at once overflow a buffer of 4
    s.ingest("ana", id, &strides(1, 100)).await;
    let m = until(&mut ws, |m| m["type"] == "snapshot").await;
    let ana = &m["responders"][0];
    assert_eq!(
        ana["strides"], 100,
        "the fresh snapshot holds everything committed"
    );
    s.stop().await;
}

#[tokio::test]
async fn since_replays_held_deltas_or_falls_back_to_a_snapshot() {
    let s = TestServer::with(|c| c.replay_ring = 20).await;
    let id = s.session("ana").await;
    let mut ws = live(&s, None).await;
    let seq = next(&mut ws).await["seq"].as_u64().unwrap();
    drop(ws);
    s.ingest("ana", id, &strides(1, 3)).await;
    let mut ws = live(&s, Some(seq)).await;
    let first = next(&mut ws).await;
    assert_eq!(
        first["type"], "position",
        "replayed, not a snapshot: {first}"
    );
    assert_eq!(first["seq"].as_u64(), Some(seq + 1));
    assert_eq!(first["stride_seq"], 1);
    drop(ws);
    // far more than the ring holds: a snapshot
    s.ingest("ana", id, &strides(4, 60)).await;
    let mut ws = live(&s, Some(seq)).await;
    assert_eq!(next(&mut ws).await["type"], "snapshot");
    s.stop().await;
}

#[tokio::test]
async fn pass_pre_alert_alarm_ack_and_clear_are_stored_and_published_and_silence_goes_stale_then_lost()
 {
    // the real timings, on a clock the test moves and a ticker it steps
    let (s, stepper, clock) = TestServer::stepped().await;
    let id = s.session("ana").await;
    let mut ws = live(&s, None).await;
    next(&mut ws).await;
    s.ingest("ana", id, &[made_now(1, &clock)]).await;
    // kept in contact without moving (heartbeats): pre-alert at 20 s, alarm at 30 s
    let raised = s.seconds(&stepper, &clock, 30, &[("ana", id)]).await;
    assert_eq!(
        raised.iter().map(|(t, _, k)| (*t, *k)).collect::<Vec<_>>(),
        [(20, AlarmKind::PreAlert), (30, AlarmKind::Alarm)]
    );
    let pre = until(&mut ws, |m| m["type"] == "alarm").await;
    assert_eq!(pre["event"]["kind"], "pre-alert");
    let alarm = until(&mut ws, |m| m["type"] == "alarm").await;
    assert_eq!(alarm["event"]["kind"], "alarm");
    let (_, list) = s.get("/api/v1/responders").await;
    assert_eq!(
        (list[0]["status"].as_str(), list[0]["motion"].as_str()),
        (Some("live"), Some("alarm"))
    );
    let r = s
        .http
        .post(s.url("/api/v1/responders/ana/alarm/ack"))
        .bearer_auth(&s.commander)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(
        until(&mut ws, |m| m["type"] == "alarm").await["event"]["kind"],
        "ack"
    );
    let r = s
        .http
        .post(s.url("/api/v1/responders/ana/alarm/ack"))
        .bearer_auth(&s.commander)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::CONFLICT, "already acknowledged");
    // moving again clears it
    s.ingest("ana", id, &[made_now(2, &clock)]).await;
    let raised = s.seconds(&stepper, &clock, 1, &[]).await;
    assert_eq!(kinds_of(&raised), [AlarmKind::Clear]);
    assert_eq!(
        until(&mut ws, |m| m["type"] == "alarm").await["event"]["kind"],
        "clear"
    );
    // silence: stale at 5 s, then lost at 30 s (and lost contact), on the feed
    let raised = s.seconds(&stepper, &clock, 29, &[]).await;
    assert_eq!(kinds_of(&raised), [AlarmKind::LostContact]);
    let stale = until(&mut ws, |m| m["type"] == "status" && m["status"] != "live").await;
    assert_eq!(stale["status"], "stale");
    let lost = until(&mut ws, |m| m["type"] == "status" && m["status"] != "stale").await;
    assert_eq!(lost["status"], "lost");
    let kinds = s.event_kinds("ana").await;
    assert_eq!(
        &kinds[..4],
        &["pre-alert", "alarm", "ack", "clear"],
        "{kinds:?}"
    );
    s.stop().await;
}

#[tokio::test]
async fn the_ingest_socket_acks_batches_and_refuses_bad_ones_on_the_socket() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let mut ws = connect(
        &s,
        &format!("/api/v1/sessions/{id}/ingest?token={}", s.agent("ana")),
    )
    .await;
    let send = |v: Value| Message::Text(v.to_string().into());
    ws.send(send(json!({ "type": "strides", "strides": strides(1, 4) })))
        .await
        .unwrap();
    let ack = next(&mut ws).await;
    assert_eq!(
        (ack["type"].as_str(), ack["acked_through"].as_u64()),
        (Some("ack"), Some(4)),
        "{ack}"
    );
    ws.send(Message::Text("{not json".into())).await.unwrap();
    let e = next(&mut ws).await;
    assert_eq!(
        (e["type"].as_str(), e["status"].as_u64()),
        (Some("error"), Some(400)),
        "{e}"
    );
    let mut conflicting = strides(4, 5);
    conflicting[0].de_m = 2.0;
    ws.send(send(json!({ "type": "strides", "strides": conflicting })))
        .await
        .unwrap();
    let e = next(&mut ws).await;
    assert_eq!(
        (e["status"].as_u64(), e["error"].as_str()),
        (Some(409), Some("conflicting-duplicate"))
    );
    ws.send(send(json!({ "type": "strides", "strides": [] })))
        .await
        .unwrap();
    assert_eq!(
        next(&mut ws).await["acked_through"],
        4,
        "still serving, nothing of the refused batch stored"
    );
    // another responder's socket is refused before the upgrade
    let url = format!(
        "ws://{}/api/v1/sessions/{id}/ingest?token={}",
        s.addr,
        s.agent("bo")
    );
    assert!(tokio_tungstenite::connect_async(url).await.is_err());
    s.stop().await;
}

/// A step made now, seq `seq`.
fn made_now(seq: u64, clock: &ManualClock) -> WireStride {
    WireStride {
        agent_time_ms: clock.now_ms(),
        ..stride(seq)
    }
}

#[tokio::test]
async fn an_acknowledged_alarm_is_still_an_acknowledged_alarm_after_a_restart() {
    let (s, stepper, clock) = TestServer::stepped().await;
    let id = s.session("ana").await;
    s.ingest("ana", id, &[made_now(1, &clock)]).await;
    s.seconds(&stepper, &clock, 30, &[("ana", id)]).await;
    s.responder_until("ana", "an alarm", |v| v["motion"] == "alarm")
        .await;
    let r = s
        .http
        .post(s.url("/api/v1/responders/ana/alarm/ack"))
        .bearer_auth(&s.commander)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    s.responder_until("ana", "acknowledged", |v| v["alarm_acknowledged"] == true)
        .await;
    assert_eq!(s.event_kinds("ana").await, ["pre-alert", "alarm", "ack"]);
    // restarted while the agent is silent (past the lost time): the ticker does not
    // re-evaluate the motion of a responder out of contact; what the hub shows is what it
    // rebuilt from the stored events
    clock.advance(31_000);
    let (s, stepper) = s.restart_stepped(Arc::clone(&clock)).await;
    assert_eq!(
        kinds_of(&s.seconds(&stepper, &clock, 1, &[]).await),
        [AlarmKind::LostContact]
    );
    let (_, ana) = s.get("/api/v1/responders/ana").await;
    assert_eq!(
        (&ana["status"], &ana["motion"], &ana["alarm_acknowledged"]),
        (&json!("lost"), &json!("alarm"), &json!(true)),
        "{ana}"
    );
    // restarted, and heard from: contact is restored, and the ticker finds the alarm it
    // would raise already raised
    let (s, stepper) = s.restart_stepped(Arc::clone(&clock)).await;
    assert_eq!(
        kinds_of(&s.seconds(&stepper, &clock, 1, &[("ana", id)]).await),
        [AlarmKind::ContactRestored]
    );
    s.responder_until("ana", "live", |v| v["status"] == "live")
        .await;
    let (_, ana) = s.get("/api/v1/responders/ana").await;
    assert_eq!(
        (&ana["status"], &ana["motion"], &ana["alarm_acknowledged"]),
        (&json!("live"), &json!("alarm"), &json!(true)),
        "{ana}"
    );
    // the silence raised lost contact (no sign-off came); heard from again, restored
    assert_eq!(
        s.event_kinds_once("ana", 5).await,
        [
            "pre-alert",
            "alarm",
            "ack",
            "lost-contact",
            "contact-restored"
        ],
        "no alarm raised twice, no acknowledgement lost"
    );
    s.stop().await;
}

#[tokio::test]
async fn a_since_from_before_a_restart_gets_a_snapshot_not_a_silent_skip() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let mut ws = live(&s, None).await;
    next(&mut ws).await;
    s.ingest("ana", id, &strides(1, 3)).await;
    let old = until(&mut ws, |m| m["stride_seq"] == 3).await["seq"]
        .as_u64()
        .unwrap();
    drop(ws);
    let s = s.restart(|_| {}).await;
    // straight after the restart, before any delta: the loaded responders, not nothing
    let mut ws = live(&s, Some(0)).await;
    let first = next(&mut ws).await;
    assert_eq!(first["type"], "snapshot", "{first}");
    assert_eq!(first["responders"][0]["strides"], 3);
    drop(ws);
    // once the new process sent more deltas (10) than the old one (4), the old seq is
    // still stale
    s.ingest("ana", id, &strides(4, 13)).await;
    let mut ws = live(&s, Some(old)).await;
    let first = next(&mut ws).await;
    assert_eq!(first["type"], "snapshot", "{first}");
    assert_eq!(first["responders"][0]["strides"], 13);
    s.stop().await;
}

#[tokio::test]
async fn a_secret_with_plus_slash_and_equals_works_percent_encoded_in_the_query() {
    let s = TestServer::start().await;
    let secret = "Abc+def/ghij=klmnop123";
    s.store_token(secret, strider_server::auth::Role::Commander, None)
        .await;
    // what a browser's URLSearchParams makes of it
    let mut ws = connect(&s, "/api/v1/live?token=Abc%2Bdef%2Fghij%3Dklmnop123").await;
    assert_eq!(next(&mut ws).await["type"], "snapshot");
    s.stop().await;
}

#[tokio::test]
async fn an_oversized_ingest_message_is_a_413_and_a_1009_close() {
    let s = TestServer::with(|c| c.max_body_bytes = 16 * 1024).await;
    let id = s.session("ana").await;
    // over the limit, and over the transport's own cap (twice the limit)
    for size in [20 * 1024, 40 * 1024] {
        let mut ws = connect(
            &s,
            &format!("/api/v1/sessions/{id}/ingest?token={}", s.agent("ana")),
        )
        .await;
        let mut batch = json!({ "type": "strides", "strides": strides(1, 2) }).to_string();
        batch.insert_str(1, &format!("{:width$},", "\"pad\":\"\"", width = size));
        ws.send(Message::Text(batch.into())).await.unwrap();
        let e = next(&mut ws).await;
        assert_eq!(
            (
                e["type"].as_str(),
                e["status"].as_u64(),
                e["error"].as_str()
            ),
            (Some("error"), Some(413), Some("payload-too-large")),
            "{size} bytes: {e}"
        );
        let close = tokio::time::timeout(STEP, ws.next())
            .await
            .expect("a close in time")
            .expect("open")
            .expect("ok");
        let Message::Close(Some(frame)) = close else {
            panic!("{size} bytes: a close frame expected, got {close:?}");
        };
        assert_eq!(u16::from(frame.code), 1009, "{size} bytes: {frame:?}");
    }
    let (status, ack) = s.ingest("ana", id, &[]).await;
    assert_eq!(
        (status, ack["acked_through"].as_u64()),
        (StatusCode::OK, Some(0))
    );
    s.stop().await;
}

#[tokio::test]
async fn the_ingest_socket_refuses_unknown_fields_as_http_does() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let typo = json!({ "type": "strides", "strides": [], "stride": strides(1, 1) });
    let (status, body) = s
        .post(
            s.agent("ana"),
            &format!("/api/v1/sessions/{id}/strides"),
            &json!({ "strides": [], "stride": strides(1, 1) }),
        )
        .await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    let mut ws = connect(
        &s,
        &format!("/api/v1/sessions/{id}/ingest?token={}", s.agent("ana")),
    )
    .await;
    ws.send(Message::Text(typo.to_string().into()))
        .await
        .unwrap();
    let e = next(&mut ws).await;
    assert_eq!(
        (
            e["type"].as_str(),
            e["status"].as_u64(),
            e["error"].as_str()
        ),
        (Some("error"), Some(422), Some("invalid-json")),
        "{e}"
    );
    s.stop().await;
}

#[tokio::test]
async fn concurrent_acknowledgements_store_exactly_one_ack() {
    let (s, stepper, clock) = TestServer::stepped().await;
    let id = s.session("ana").await;
    s.ingest("ana", id, &[made_now(1, &clock)]).await;
    // 20 s still: a pre-alert, and 16 commanders acknowledge it at once
    s.seconds(&stepper, &clock, 20, &[("ana", id)]).await;
    s.responder_until("ana", "a pre-alert", |v| v["motion"] == "pre-alert")
        .await;
    let acks: Vec<_> = (0..16)
        .map(|_| {
            let (http, url, token) = (
                s.http.clone(),
                s.url("/api/v1/responders/ana/alarm/ack"),
                s.commander.clone(),
            );
            tokio::spawn(async move {
                let r = http.post(url).bearer_auth(token).send().await.unwrap();
                let status = r.status();
                (status, r.json::<Value>().await.unwrap())
            })
        })
        .collect();
    let mut statuses = Vec::new();
    for a in acks {
        let (status, body) = a.await.unwrap();
        if status == StatusCode::CONFLICT {
            assert_eq!(body["error"], "nothing-to-acknowledge", "{body}");
        }
        statuses.push(status);
    }
    let ok = statuses.iter().filter(|s| **s == StatusCode::OK).count();
    let refused = statuses
        .iter()
        .filter(|s| **s == StatusCode::CONFLICT)
        .count();
    assert_eq!((ok, refused), (1, 15), "{statuses:?}");
    assert_eq!(s.event_kinds("ana").await, ["pre-alert", "ack"]);
    s.stop().await;
}

#[tokio::test]
async fn a_live_client_sending_a_large_message_is_closed_with_1009() {
    let s = TestServer::start().await;
    let mut ws = live(&s, None).await;
    assert_eq!(next(&mut ws).await["type"], "snapshot");
    ws.send(Message::Text("x".repeat(100_000).into()))
        .await
        .unwrap();
    let close = tokio::time::timeout(STEP, ws.next())
        .await
        .expect("closed in time, not buffered and ignored")
        .expect("open")
        .expect("ok");
    let Message::Close(Some(frame)) = close else {
        panic!("a close frame expected, got {close:?}");
    };
    assert_eq!(u16::from(frame.code), 1009, "{frame:?}");
    s.stop().await;
}
