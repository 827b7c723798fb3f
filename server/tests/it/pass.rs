//! PASS that cannot be fooled, lost contact as an alarm, signing off: a real server on
//! 127.0.0.1 at the real timings (PASS 20 s / 30 s, stale 5 s / lost 30 s) on a clock the
//! test moves and a status ticker it steps (see `timing.rs`), driven over HTTP as agents and
//! a commander would.
//!
//! Every way a PASS alarm could clear is tried on a responder who never steps: strides
//! that are no steps (a flushed swing, a few millimetres, flagged untracked or across a
//! gap), an acknowledgement, strides resent and strides from before the alarm arriving
//! late and out of order, the agent restarted in a new session and resuming its old one,
//! the session closed, the server restarted. None clears it; a real step does.

use crate::common::{TestServer, kinds_of, stride};
use reqwest::StatusCode;
use serde_json::json;
use std::sync::Arc;
use strider_protocol::live::AlarmKind;
use strider_protocol::{StrideFlags, WireStride};
use strider_server::Stepper;
use strider_server::clock::{Clock, ManualClock};

/// Moves the clock `n` seconds on, heartbeating `heartbeats` each second: the kinds raised.
async fn seconds(
    s: &TestServer,
    stepper: &Stepper,
    clock: &ManualClock,
    n: u32,
    heartbeats: &[(&str, i64)],
) -> Vec<AlarmKind> {
    kinds_of(&s.seconds(stepper, clock, n, heartbeats).await)
}

/// Stride `seq` made by the agent at `agent_time_ms`.
fn made_at(seq: u64, agent_time_ms: i64) -> WireStride {
    WireStride {
        agent_time_ms,
        ..stride(seq)
    }
}

/// Lets a full alarm time pass, heartbeating (in contact), and checks that ana is still
/// in alarm and that nothing cleared it (nor fell back to a pre-alert).
async fn still_in_alarm(
    s: &TestServer,
    stepper: &Stepper,
    clock: &ManualClock,
    id: i64,
    after: &str,
) {
    let raised = seconds(s, stepper, clock, 31, &[("ana", id)]).await;
    assert_eq!(raised, [], "after {after}");
    let (_, view) = s.get("/api/v1/responders/ana").await;
    assert_eq!(view["motion"], "alarm", "after {after}: {view}");
    assert!(
        !s.event_kinds("ana").await.contains(&"clear".to_owned()),
        "after {after}: {:?}",
        s.event_kinds("ana").await
    );
}

#[tokio::test]
async fn nothing_but_a_step_clears_a_pass_alarm() {
    let (s, stepper, clock) = TestServer::stepped().await;
    let now_ms = || clock.now_ms();
    let id = s.session("ana").await;
    let t0 = now_ms();
    let (status, body) = s.ingest("ana", id, &[made_at(1, t0)]).await;
    assert_eq!(status, StatusCode::OK, "{body}");
    let raised = seconds(&s, &stepper, &clock, 30, &[("ana", id)]).await;
    assert_eq!(raised, [AlarmKind::PreAlert, AlarmKind::Alarm]);
    s.responder_until("ana", "an alarm", |v| v["motion"] == "alarm")
        .await;

    // strides that are no steps
    let mut flushed = made_at(2, now_ms());
    flushed.flags = StrideFlags::SWING_TIMEOUT;
    let mut tiny = made_at(3, now_ms());
    (tiny.dn_m, tiny.de_m, tiny.du_m) = (0.003, 0.002, 0.0);
    let mut untracked = made_at(4, now_ms());
    untracked.flags = StrideFlags::UNTRACKED;
    let mut gap = made_at(5, now_ms());
    gap.flags = StrideFlags::GAP;
    for (what, s_) in [
        ("a flushed swing", flushed),
        ("a stride of millimetres", tiny),
        ("an untracked stride", untracked),
        ("a stride across a gap", gap),
    ] {
        let (status, body) = s.ingest("ana", id, &[s_]).await;
        assert_eq!(status, StatusCode::OK, "{body}");
        still_in_alarm(&s, &stepper, &clock, id, what).await;
    }

    // an acknowledgement acknowledges, it does not clear
    let (status, body) = s
        .post(&s.commander, "/api/v1/responders/ana/alarm/ack", &json!({}))
        .await;
    assert_eq!(status, StatusCode::OK, "{body}");
    s.responder_until("ana", "acknowledged", |v| v["alarm_acknowledged"] == true)
        .await;
    still_in_alarm(&s, &stepper, &clock, id, "an acknowledgement").await;

    // the first stride resent, and strides made before the alarm arriving late, out of order
    let (_, body) = s.ingest("ana", id, &[made_at(1, t0)]).await;
    assert_eq!(body["duplicates"], 1, "{body}");
    still_in_alarm(&s, &stepper, &clock, id, "a stride resent").await;
    let (_, body) = s
        .ingest("ana", id, &[made_at(8, t0 + 20), made_at(7, t0 + 10)])
        .await;
    assert_eq!(body["stored"], 2, "{body}");
    still_in_alarm(
        &s,
        &stepper,
        &clock,
        id,
        "old strides late and out of order",
    )
    .await;

    // the agent restarted: resuming its session by client id, then in a new session
    let open = |client: &'static str| json!({ "responder": "ana", "agent_started_ms": now_ms(), "north": "true", "client_session": client });
    let (status, body) = s
        .post(s.agent("ana"), "/api/v1/sessions", &open("run-2"))
        .await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let id2 = body["session_id"].as_i64().expect("id");
    still_in_alarm(&s, &stepper, &clock, id2, "a new session").await;
    let (status, body) = s
        .post(s.agent("ana"), "/api/v1/sessions", &open("run-2"))
        .await;
    assert_eq!(
        (status, body["resumed"].clone()),
        (StatusCode::OK, json!(true)),
        "{body}"
    );
    still_in_alarm(&s, &stepper, &clock, id2, "a resumed session").await;
    let (_, view) = s.get("/api/v1/responders/ana").await;
    assert_eq!(
        view["alarm_acknowledged"], true,
        "the acknowledgement holds: {view}"
    );

    // the session closed: signed off, the alarm stays
    let (status, body) = s
        .post(
            s.agent("ana"),
            &format!("/api/v1/sessions/{id2}/close"),
            &json!({ "reason": "done" }),
        )
        .await;
    assert_eq!(status, StatusCode::OK, "{body}");
    assert_eq!(body["reason"], "done");
    let view = s
        .responder_until("ana", "signed off", |v| v["status"] == "signed-off")
        .await;
    assert_eq!(view["motion"], "alarm", "{view}");
    still_in_alarm(&s, &stepper, &clock, id2, "a sign-off").await;

    // the server restarted
    let (s, stepper) = s.restart_stepped(Arc::clone(&clock)).await;
    assert_eq!(
        seconds(&s, &stepper, &clock, 1, &[]).await,
        [],
        "a restart raises nothing"
    );
    let (_, view) = s.get("/api/v1/responders/ana").await;
    assert_eq!(
        (
            &view["status"],
            &view["motion"],
            &view["alarm_acknowledged"]
        ),
        (&json!("signed-off"), &json!("alarm"), &json!(true)),
        "{view}"
    );

    // a real step, in a new session after the sign-off: the one clear
    let (status, body) = s
        .post(s.agent("ana"), "/api/v1/sessions", &open("run-3"))
        .await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let id3 = body["session_id"].as_i64().expect("id");
    let (_, view) = s.get("/api/v1/responders/ana").await;
    assert_eq!(view["motion"], "alarm", "a new session is no step: {view}");
    let (status, body) = s.ingest("ana", id3, &[made_at(1, now_ms())]).await;
    assert_eq!(status, StatusCode::OK, "{body}");
    assert_eq!(
        seconds(&s, &stepper, &clock, 1, &[("ana", id3)]).await,
        [AlarmKind::Clear]
    );
    s.responder_until("ana", "moving", |v| v["motion"] == "moving")
        .await;
    let k = s
        .event_kinds_until("ana", |k| k.iter().any(|k| k == "clear"))
        .await;
    assert_eq!(k.iter().filter(|k| *k == "clear").count(), 1, "{k:?}");
    assert_eq!(k.last().map(String::as_str), Some("clear"), "{k:?}");
    assert_eq!(
        k.iter().filter(|k| *k == "signed-off").count(),
        1,
        "one sign-off: {k:?}"
    );
    s.stop().await;
}

#[tokio::test]
async fn a_closed_session_takes_no_strides_and_closing_twice_answers_the_same() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let close = |reason: &str| json!({ "reason": reason });
    let path = format!("/api/v1/sessions/{id}/close");
    let (status, first) = s.post(s.agent("ana"), &path, &close("stopped")).await;
    assert_eq!(status, StatusCode::OK, "{first}");
    let (status, again) = s.post(s.agent("ana"), &path, &close("done")).await;
    assert_eq!(status, StatusCode::OK, "{again}");
    assert_eq!(first, again, "the first close's time and reason");
    let (status, body) = s.ingest("ana", id, &[stride(1)]).await;
    assert_eq!(status, StatusCode::CONFLICT, "{body}");
    assert_eq!(body["error"], "session-closed");
    // another agent's token cannot close it, a commander's neither, nor a bad reason
    let (status, _) = s.post(s.agent("bo"), &path, &close("done")).await;
    assert_eq!(status, StatusCode::FORBIDDEN);
    let (status, _) = s.post(&s.commander, &path, &close("done")).await;
    assert_eq!(status, StatusCode::FORBIDDEN);
    let (status, body) = s.post(s.agent("ana"), &path, &close("bored")).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    let (status, _) = s
        .post(s.agent("ana"), "/api/v1/sessions/999/close", &close("done"))
        .await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    s.stop().await;
}

#[tokio::test]
async fn silence_raises_lost_contact_and_signing_off_does_not() {
    let (s, stepper, clock) = TestServer::stepped().await;
    let ana = s.session("ana").await;
    let bo = s.session("bo").await;
    s.ingest("ana", ana, &[made_at(1, clock.now_ms())]).await;
    s.ingest("bo", bo, &[made_at(1, clock.now_ms())]).await;
    let (status, body) = s
        .post(
            s.agent("bo"),
            &format!("/api/v1/sessions/{bo}/close"),
            &json!({ "reason": "done" }),
        )
        .await;
    assert_eq!(status, StatusCode::OK, "{body}");
    // both silent from now on: ana lost at 30 s, bo signed off, and nothing more in the
    // next half minute
    let raised = s.seconds(&stepper, &clock, 60, &[]).await;
    assert_eq!(raised, [(30, "ana".to_owned(), AlarmKind::LostContact)]);
    let view = s
        .responder_until("ana", "lost contact", |v| v["lost_contact"] == true)
        .await;
    assert_eq!(view["status"], "lost", "{view}");
    assert_eq!(view["lost_contact_acknowledged"], false);
    let (_, bo_view) = s.get("/api/v1/responders/bo").await;
    assert_eq!(
        (&bo_view["status"], &bo_view["lost_contact"]),
        (&json!("signed-off"), &json!(false)),
        "{bo_view}"
    );
    let (_, list) = s.get("/api/v1/responders").await;
    let lost: Vec<&str> = list
        .as_array()
        .expect("a list")
        .iter()
        .filter(|v| v["lost_contact"] == true)
        .filter_map(|v| v["name"].as_str())
        .collect();
    assert_eq!(lost, ["ana"]);
    // acknowledged once; a second acknowledgement has nothing to acknowledge
    let path = "/api/v1/responders/ana/contact/ack";
    let (status, event) = s.post(&s.commander, path, &json!({})).await;
    assert_eq!(status, StatusCode::OK, "{event}");
    assert_eq!(event["kind"], "contact-ack");
    let (status, body) = s.post(&s.commander, path, &json!({})).await;
    assert_eq!(status, StatusCode::CONFLICT, "{body}");
    let (status, _) = s
        .post(
            &s.commander,
            "/api/v1/responders/bo/contact/ack",
            &json!({}),
        )
        .await;
    assert_eq!(status, StatusCode::CONFLICT, "bo signed off: nothing lost");
    // heard again: restored, and (61 s without a step) in PASS alarm at once
    assert_eq!(
        seconds(&s, &stepper, &clock, 1, &[("ana", ana)]).await,
        [AlarmKind::ContactRestored, AlarmKind::Alarm]
    );
    let view = s
        .responder_until("ana", "contact restored", |v| v["lost_contact"] == false)
        .await;
    assert_eq!(view["status"], "live", "{view}");
    assert_eq!(
        s.event_kinds_once("ana", 4).await,
        ["lost-contact", "contact-ack", "contact-restored", "alarm"]
    );
    assert_eq!(s.event_kinds("bo").await, ["signed-off"]);
    s.stop().await;
}
