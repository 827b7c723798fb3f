//! The status timings at their real values (PASS pre-alert 20 s and alarm 30 s, stale 5 s
//! and lost 30 s), walked second by second on a clock that moves only when told, with a
//! status ticker stepped by the test: a real server and real HTTP, and no wait for any
//! timing.
//!
//! Why not tokio's paused clock: paused time jumps to the next timer whenever the runtime
//! idles, and it idles while sqlx's SQLite worker thread commits, so the clock would run
//! ahead of the very requests it times. The server's [`Clock`] and its stepped ticker give
//! the same control without that race.

use crate::common::{TestServer, kinds_of, stride};
use reqwest::StatusCode;
use serde_json::json;
use strider_protocol::live::AlarmKind;
use strider_protocol::{Seq, WireStride};
use strider_server::Stepper;
use strider_server::clock::{Clock, ManualClock};

/// Opens ana's session; the agent started now.
async fn session(s: &TestServer, clock: &ManualClock) -> i64 {
    let (status, body) = s
        .post(
            s.agent("ana"),
            "/api/v1/sessions",
            &json!({ "responder": "ana", "agent_started_ms": clock.now_ms(), "north": "true" }),
        )
        .await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    body["session_id"].as_i64().expect("session id")
}

/// A step made now (its seq `seq`).
fn step_now(seq: u64, clock: &ManualClock) -> WireStride {
    WireStride {
        seq: Seq::new(seq).expect("a seq"),
        agent_time_ms: clock.now_ms(),
        ..stride(seq)
    }
}

/// One second on (heartbeating ana's session `id` when `heartbeat`): what it raised.
async fn second(
    s: &TestServer,
    stepper: &Stepper,
    clock: &ManualClock,
    id: i64,
    heartbeat: bool,
) -> Vec<AlarmKind> {
    let beats: &[(&str, i64)] = if heartbeat { &[("ana", id)] } else { &[] };
    kinds_of(&s.seconds(stepper, clock, 1, beats).await)
}

#[tokio::test]
async fn pass_pre_alerts_at_20_s_and_alarms_at_30_s_without_a_step_and_a_step_clears_it() {
    let (s, stepper, clock) = TestServer::stepped().await;
    let id = session(&s, &clock).await;
    let (status, body) = s.ingest("ana", id, &[step_now(1, &clock)]).await;
    assert_eq!(status, StatusCode::OK, "{body}");
    let mut raised = Vec::new();
    for t in 1..=35 {
        for kind in second(&s, &stepper, &clock, id, true).await {
            raised.push((t, kind));
        }
    }
    assert_eq!(
        raised,
        [(20, AlarmKind::PreAlert), (30, AlarmKind::Alarm)],
        "the transitions and the second of each"
    );
    s.responder_until("ana", "in alarm", |v| v["motion"] == "alarm")
        .await;
    assert_eq!(
        s.get("/api/v1/responders/ana").await.1["status"],
        "live",
        "heartbeats kept it in contact"
    );
    // a real step, and the next evaluation clears the alarm
    let (status, body) = s.ingest("ana", id, &[step_now(2, &clock)]).await;
    assert_eq!(status, StatusCode::OK, "{body}");
    assert_eq!(
        second(&s, &stepper, &clock, id, true).await,
        [AlarmKind::Clear]
    );
    s.responder_until("ana", "moving", |v| v["motion"] == "moving")
        .await;
    // and the count starts again from that step
    for t in 2..=19 {
        assert_eq!(
            second(&s, &stepper, &clock, id, true).await,
            [],
            "{t} s after the step"
        );
    }
    assert_eq!(
        second(&s, &stepper, &clock, id, true).await,
        [AlarmKind::PreAlert]
    );
    s.stop().await;
}

#[tokio::test]
async fn a_silent_agent_is_stale_at_5_s_and_lost_contact_at_30_s() {
    let (s, stepper, clock) = TestServer::stepped().await;
    let id = session(&s, &clock).await;
    let (status, body) = s.ingest("ana", id, &[step_now(1, &clock)]).await;
    assert_eq!(status, StatusCode::OK, "{body}");
    let mut raised = Vec::new();
    for t in 1..=30 {
        for kind in second(&s, &stepper, &clock, id, false).await {
            raised.push((t, kind));
        }
        let view = s.get("/api/v1/responders/ana").await.1;
        let expected = match t {
            ..=4 => "live",
            5..=29 => "stale",
            _ => "lost",
        };
        assert_eq!(
            view["status"], expected,
            "{t} s after the last contact: {view}"
        );
    }
    // PASS is judged only in contact: the silence raises lost contact, not a PASS alarm
    assert_eq!(raised, [(30, AlarmKind::LostContact)], "the transitions");
    s.responder_until("ana", "lost contact", |v| v["lost_contact"] == true)
        .await;
    // the agent is heard again, 31 s after its last step: contact is restored, and PASS,
    // judged again, finds the responder still past the alarm time at once
    assert_eq!(
        second(&s, &stepper, &clock, id, true).await,
        [AlarmKind::ContactRestored, AlarmKind::Alarm]
    );
    s.responder_until("ana", "in alarm", |v| {
        v["motion"] == "alarm" && v["status"] == "live"
    })
    .await;
    s.stop().await;
}
