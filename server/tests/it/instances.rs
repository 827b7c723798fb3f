//! Several server instances on one PostgreSQL database (only in `it_postgres`): what one
//! commits the other's live hub hears (LISTEN/NOTIFY), an agent moves between them within
//! one session, and the alarms are decided by one instance at a time and heard by all.

use crate::common::*;
use futures_util::StreamExt;
use reqwest::StatusCode;
use serde_json::Value;
use std::sync::Arc;
use std::time::Duration;
use strider_protocol::live::AlarmKind;
use strider_server::clock::ManualClock;
use strider_server::{Config, Server, Stepper};
use tokio_tungstenite::tungstenite::Message;

/// A second instance on `first`'s database, with its tokens.
async fn second(first: &TestServer) -> TestServer {
    let dir = tempfile::tempdir().expect("tempdir");
    TestServer::launch(
        Config::new(&first.backend),
        dir,
        first.commander.clone(),
        first.agents.clone(),
    )
    .await
}

/// A stepped instance on `backend` (its ticker moves only when told), on `clock`.
async fn stepped_on(first: &TestServer, clock: Arc<ManualClock>) -> (TestServer, Stepper) {
    let dir = tempfile::tempdir().expect("tempdir");
    let (server, stepper) = Server::start_stepped(Config::new(&first.backend), clock)
        .await
        .expect("start");
    (
        TestServer::serve(server, dir, first.commander.clone(), first.agents.clone()).await,
        stepper,
    )
}

/// Polls `s`'s view of `name` until `pred` holds (at most [`STEP`]).
async fn view_until(
    s: &TestServer,
    name: &str,
    what: &str,
    pred: impl Fn(&Value) -> bool,
) -> Value {
    s.responder_until(name, what, pred).await
}

#[tokio::test]
async fn an_agent_moves_between_instances_in_one_session_and_both_see_it_live() {
    let a = TestServer::start().await;
    let b = second(&a).await;
    // a commander on b, subscribed before anything happens
    let url = format!("ws://{}/api/v1/live?token={}", b.addr, b.commander);
    let (mut feed, _) = tokio::time::timeout(STEP, tokio_tungstenite::connect_async(url))
        .await
        .expect("in time")
        .expect("connect");
    let id = a.session("ana").await;
    let (status, body) = a.ingest("ana", id, &strides(1, 20)).await;
    assert_eq!(
        (status, body["acked_through"].as_u64()),
        (StatusCode::OK, Some(20))
    );
    view_until(&b, "ana", "20 strides on the other instance", |v| {
        v["strides"] == 20
    })
    .await;
    // the agent fails over to b mid-walk: the same session, the next seqs, a resend
    let (status, body) = b.ingest("ana", id, &strides(15, 40)).await;
    assert_eq!(status, StatusCode::OK, "{body}");
    assert_eq!(
        (body["acked_through"].as_u64(), body["duplicates"].as_u64()),
        (Some(40), Some(6)),
        "{body}"
    );
    view_until(&a, "ana", "40 strides back on the first", |v| {
        v["strides"] == 40
    })
    .await;
    // and back to a, whose writer last wrote the session at 20: what b stored since counts
    let (status, body) = a.ingest("ana", id, &strides(35, 45)).await;
    assert_eq!(status, StatusCode::OK, "{body}");
    assert_eq!(
        (body["acked_through"].as_u64(), body["duplicates"].as_u64()),
        (Some(45), Some(6)),
        "{body}"
    );
    // b stores one above a gap, a fills the gap below it
    let (_, body) = b.ingest("ana", id, &strides(50, 50)).await;
    assert_eq!(body["acked_through"].as_u64(), Some(45), "{body}");
    let (_, body) = a.ingest("ana", id, &strides(46, 49)).await;
    assert_eq!(
        (body["acked_through"].as_u64(), body["duplicates"].as_u64()),
        (Some(50), Some(0)),
        "{body}"
    );
    view_until(&b, "ana", "50 strides on the second", |v| {
        v["strides"] == 50
    })
    .await;
    // b's feed carried every position once, whichever instance stored it
    let mut seen = Vec::new();
    while seen.len() < 50 {
        let m = tokio::time::timeout(STEP, feed.next())
            .await
            .expect("a message in time")
            .expect("open")
            .expect("ok");
        if let Message::Text(t) = m {
            let v: Value = serde_json::from_str(t.as_str()).expect("json");
            if v["type"] == "position" {
                seen.push(v["stride_seq"].as_u64().expect("seq"));
            }
        }
    }
    // in the order each instance heard of them, not seq order
    seen.sort_unstable();
    assert_eq!(seen, (1..=50).collect::<Vec<_>>());
    // both instances serve the same track, and the same view
    let (_, ta) = a.get_text("/api/v1/responders/ana/track?format=csv").await;
    let (_, tb) = b.get_text("/api/v1/responders/ana/track?format=csv").await;
    assert_eq!(ta, tb);
    assert_eq!(stride_rows(&ta), 50);
    // the positions are the running sums in seq order, whoever stored what
    let north: f64 = strides(1, 50).iter().map(|w| w.dn_m).sum();
    let (_, last) = a.get("/api/v1/responders/ana").await;
    let served = last["position"]["north_m"].as_f64().expect("north");
    assert!((served - north).abs() < 1e-9, "{served} against {north}");
    let (_, va) = a.get("/api/v1/responders/ana").await;
    let (_, vb) = b.get("/api/v1/responders/ana").await;
    for k in ["strides", "last_seq", "session_id", "gait"] {
        assert_eq!(va[k], vb[k], "{k}");
    }
    // the live view adds distances in the order its instance heard the strides (50 came
    // before 46-49 on one of them); the track's stored sums are the seq-order ones
    let (da, db) = (va["distance_m"].as_f64(), vb["distance_m"].as_f64());
    assert!(
        (da.expect("a") - db.expect("b")).abs() < 1e-9,
        "{da:?} {db:?}"
    );
    // an anchor set on b moves ana on a
    let anchor = serde_json::json!({ "north_m": 10.0, "east_m": -4.0, "up_m": 0.0,
        "rotation_deg": 0.0, "floor": 2 });
    let (status, body) = b
        .put(
            &b.commander,
            &format!("/api/v1/sessions/{id}/anchor"),
            &anchor,
        )
        .await;
    assert_eq!(status, StatusCode::OK, "{body}");
    view_until(&a, "ana", "the anchor from the other instance", |v| {
        v["anchor"]["floor"] == 2
    })
    .await;
    b.stop().await;
    a.stop().await;
}

/// The CSV's stride rows (the header and the standing start are not strides).
fn stride_rows(csv: &str) -> usize {
    csv.lines().skip(2).count()
}

#[tokio::test]
async fn one_instance_decides_the_alarms_and_another_takes_over_when_it_dies() {
    let clock = Arc::new(ManualClock::new(T0_MS));
    let (a, step_a) = TestServer::stepped_on(clock.clone()).await;
    let (b, step_b) = stepped_on(&a, clock.clone()).await;
    let id = a.session("ana").await;
    assert_eq!(a.ingest("ana", id, &strides(1, 3)).await.0, StatusCode::OK);
    // ana stands still in contact, heard through b; both instances tick every second
    let both = [("a", &step_a), ("b", &step_b)];
    let raised = stand(&b, id, &clock, &both, 1, 21).await;
    assert_eq!(
        raised,
        [("a", 20, AlarmKind::PreAlert)],
        "decided once, by a"
    );
    view_until(&b, "ana", "the pre-alert on b", |v| {
        v["motion"] == "pre-alert"
    })
    .await;
    // a commander on b acknowledges; a hears it
    let (status, body) = b
        .post(
            &b.commander,
            "/api/v1/responders/ana/alarm/ack",
            &serde_json::json!({}),
        )
        .await;
    assert_eq!(status, StatusCode::OK, "{body}");
    view_until(&a, "ana", "the acknowledgement on a", |v| {
        v["alarm_acknowledged"] == true
    })
    .await;
    // a dies; b takes the timer (its advisory lock is free once a's connection is gone)
    a.stop().await;
    let deadline = tokio::time::Instant::now() + STEP;
    while !b.leadership.as_ref().is_some_and(|l| l.held()) {
        assert!(
            tokio::time::Instant::now() < deadline,
            "b never took the timer"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let raised = stand(&b, id, &clock, &[("b", &step_b)], 22, 9).await;
    assert_eq!(
        raised,
        [("b", 30, AlarmKind::Alarm)],
        "b goes on where a stopped"
    );
    let kinds = b.event_kinds_once("ana", 3).await;
    assert_eq!(kinds, ["pre-alert", "ack", "alarm"], "each stored once");
    b.stop().await;
}

/// Seconds `from` to `from + n - 1`: the clock moves a second, ana's agent heartbeats
/// through `via`, and each of `instances` ticks once; what they raised, by instance and
/// second.
async fn stand(
    via: &TestServer,
    id: i64,
    clock: &ManualClock,
    instances: &[(&'static str, &Stepper)],
    from: u32,
    n: u32,
) -> Vec<(&'static str, u32, AlarmKind)> {
    let mut raised = Vec::new();
    for second in from..from + n {
        clock.advance(1000);
        let (status, body) = via.ingest("ana", id, &[]).await;
        assert_eq!(status, StatusCode::OK, "{body}");
        for (name, stepper) in instances {
            for c in stepper.tick().await {
                raised.push((*name, second, c.kind));
            }
        }
    }
    raised
}
