//! The HTTP API against a real server on 127.0.0.1:0: ingest and its acknowledgements,
//! every class of bad input, tracks in every format, anchors, and the router alone.

use crate::common::*;
use axum::body::Body;
use axum::http::Request;
use reqwest::StatusCode;
use serde_json::{Value, json};
use std::sync::Arc;
use tower::ServiceExt;

#[tokio::test]
async fn acknowledges_the_contiguous_prefix_reports_gaps_and_counts_duplicates() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let (status, ack) = s.ingest("ana", id, &strides(1, 5)).await;
    assert_eq!(status, StatusCode::OK, "{ack}");
    assert_eq!(
        (ack["acked_through"].as_u64(), ack["stored"].as_u64()),
        (Some(5), Some(5))
    );
    // out of order: 8..9 arrive before 6..7
    let (_, ack) = s.ingest("ana", id, &strides(8, 9)).await;
    assert_eq!(ack["acked_through"], 5);
    assert_eq!(ack["gaps"], json!([[6, 7]]));
    // a repeated batch is a duplicate, not an error, and fills nothing twice
    let (status, ack) = s.ingest("ana", id, &strides(4, 7)).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(
        (ack["duplicates"].as_u64(), ack["stored"].as_u64()),
        (Some(2), Some(2))
    );
    assert_eq!(ack["acked_through"], 9);
    assert_eq!(ack["gaps"], json!([]));
    assert!(ack["server_time_ms"].as_i64().unwrap() > 1_600_000_000_000);
    // an empty batch is a heartbeat
    let (status, ack) = s.ingest("ana", id, &[]).await;
    assert_eq!(
        (status, ack["acked_through"].as_u64()),
        (StatusCode::OK, Some(9))
    );
    let seqs: Vec<u64> = s
        .points("ana")
        .await
        .iter()
        .map(|p| p["seq"].as_u64().unwrap())
        .collect();
    assert_eq!(seqs, (1..=9).collect::<Vec<_>>());
    s.stop().await;
}

#[tokio::test]
async fn a_restarted_agent_resumes_its_session_and_learns_what_to_resend() {
    let s = TestServer::start().await;
    let open = json!({ "responder": "ana", "agent_started_ms": 5, "north": "initial-heading", "client_session": "run-7" });
    let (status, first) = s.post(s.agent("ana"), "/api/v1/sessions", &open).await;
    assert_eq!(status, StatusCode::CREATED, "{first}");
    let id = first["session_id"].as_i64().unwrap();
    s.ingest("ana", id, &[stride(1), stride(2), stride(4)])
        .await;
    let (status, again) = s.post(s.agent("ana"), "/api/v1/sessions", &open).await;
    assert_eq!(status, StatusCode::OK, "{again}");
    assert_eq!(again["session_id"].as_i64(), Some(id));
    assert_eq!(again["resumed"], true);
    assert_eq!(again["acked_through"], 2);
    assert_eq!(again["gaps"], json!([[3, 3]]));
    s.stop().await;
}

#[tokio::test]
async fn responders_list_names_status_and_position() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    s.ingest("ana", id, &strides(1, 10)).await;
    let (status, list) = s.get("/api/v1/responders").await;
    assert_eq!(status, StatusCode::OK);
    let ana = &list.as_array().unwrap()[0];
    assert_eq!(ana["name"], "ana");
    assert_eq!(ana["status"], "live");
    assert_eq!(ana["motion"], "moving");
    assert_eq!(ana["strides"], 10);
    let expected_north: f64 = strides(1, 10).iter().map(|w| w.dn_m).sum();
    assert!((ana["position"]["north_m"].as_f64().unwrap() - expected_north).abs() < 1e-9);
    assert!((ana["position"]["east_m"].as_f64().unwrap() - 3.5).abs() < 1e-9);
    assert!((ana["position"]["up_m"].as_f64().unwrap() - 0.17).abs() < 1e-9);
    assert!(ana["last_contact_ms"].as_i64().is_some() && ana["last_stride_ms"].as_i64().is_some());
    s.stop().await;
}

#[tokio::test]
async fn csv_tracks_are_the_agents_rows_and_move_with_the_anchor() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let mut walk = strides(1, 3);
    walk[1].flags = strider_protocol::StrideFlags::GAP | strider_protocol::StrideFlags::UNTRACKED;
    walk[1].heading_source = strider_protocol::HeadingSource::Magnetometer;
    walk[1].gait = Some(strider_protocol::Gait::Run);
    // an older agent's stride says nothing of its motion
    walk[2].gait = None;
    s.ingest("ana", id, &walk).await;
    let (status, csv) = s.get_text("/api/v1/responders/ana/track?format=csv").await;
    assert_eq!(status, StatusCode::OK);
    // the rows agent/src/output.rs writes for the same strides
    let expected = "t_s,north_m,east_m,up_m,stride,length_m,heading_deg,dn_m,de_m,du_m,heading_source,flags,gait\n\
        1.000000,0.0000,0.0000,0.0000,0,0.0000,,0.0000,0.0000,0.0000,,,\n\
        2.000000,0.6010,0.3500,0.0000,1,0.6955,29.79,0.6010,0.3500,0.0000,gyroscope,,walk\n\
        3.000000,1.2030,0.7000,0.0000,2,0.6964,29.79,0.6020,0.3500,0.0000,magnetometer,gap|untracked,run\n\
        4.000000,1.8060,1.0500,0.0000,3,0.6972,29.79,0.6030,0.3500,0.0000,gyroscope,,\n";
    assert_eq!(csv, expected);
    // the commander sees how the responder moves now: the latest stride that says, and
    // the track's JSON and GeoJSON carry each stride's class
    let (_, list) = s.get("/api/v1/responders").await;
    assert_eq!(list[0]["gait"], "run");
    let (_, doc) = s.get("/api/v1/responders/ana/track").await;
    let gaits: Vec<&serde_json::Value> = doc["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| &p["gait"])
        .collect();
    assert_eq!(gaits, [&json!("walk"), &json!("run"), &json!(null)]);
    let (_, geo) = s.get("/api/v1/responders/ana/track?format=geojson").await;
    assert_eq!(
        geo["features"][0]["properties"]["gait"],
        json!([null, "walk", "run", null])
    );
    // a quarter turn and an offset re-project the whole history
    let anchor =
        json!({ "north_m": 100.0, "east_m": 50.0, "up_m": 3.0, "rotation_deg": 90.0, "floor": 1 });
    let r = s
        .http
        .put(s.url(&format!("/api/v1/sessions/{id}/anchor")))
        .bearer_auth(&s.commander)
        .json(&anchor)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let (_, csv) = s.get_text("/api/v1/responders/ana/track?format=csv").await;
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(
        rows[1],
        "1.000000,100.0000,50.0000,3.0000,0,0.0000,,0.0000,0.0000,0.0000,,,"
    );
    assert!(
        rows[3].starts_with("3.000000,99.3000,51.2030,3.0000,2,0.6964,119.79,"),
        "{}",
        rows[3]
    );
    let (_, list) = s.get("/api/v1/responders").await;
    assert_eq!(list[0]["position"]["floor"], 1);
    assert!((list[0]["position"]["east_m"].as_f64().unwrap() - 51.8060).abs() < 1e-9);
    s.stop().await;
}

#[tokio::test]
async fn json_tracks_page_with_cursors_and_filter_by_seq_and_time() {
    let s = TestServer::start().await;
    let id = s.session("bo").await;
    s.ingest("bo", id, &strides(1, 25)).await;
    let (_, page) = s.get("/api/v1/responders/bo/track?limit=10").await;
    assert_eq!(page["points"].as_array().unwrap().len(), 10);
    assert!(page["standing_start"].is_object());
    let cursor = page["next_cursor"].as_str().unwrap().to_owned();
    let (_, page2) = s
        .get(&format!(
            "/api/v1/responders/bo/track?limit=10&cursor={cursor}"
        ))
        .await;
    assert_eq!(page2["points"][0]["seq"], 11);
    assert!(page2.get("standing_start").is_none());
    // positions on a later page continue the running sum
    let all = s.points("bo").await;
    assert_eq!(page2["points"][0]["position"], all[10]["position"]);
    let (_, mid) = s
        .get("/api/v1/responders/bo/track?from_seq=5&to_seq=7")
        .await;
    let seqs: Vec<u64> = mid["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["seq"].as_u64().unwrap())
        .collect();
    assert_eq!(seqs, vec![5, 6, 7]);
    assert_eq!(mid["next_cursor"], Value::Null);
    let (_, timed) = s.get("/api/v1/responders/bo/track?from_t=10&to_t=12").await;
    assert_eq!(timed["points"].as_array().unwrap().len(), 3);
    let (status, body) = s.get("/api/v1/responders/bo/track?cursor=zz").await;
    assert_json_error(status, &body, StatusCode::BAD_REQUEST);
    s.stop().await;
}

#[tokio::test]
async fn exports_geojson_always_and_gpx_only_with_a_geographic_anchor() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    s.ingest("ana", id, &strides(1, 3)).await;
    let (status, geo) = s.get("/api/v1/responders/ana/track?format=geojson").await;
    assert_eq!(status, StatusCode::OK);
    let coords = geo["features"][0]["geometry"]["coordinates"]
        .as_array()
        .unwrap();
    assert_eq!(coords.len(), 4, "standing start + 3 stances");
    assert!(
        (coords[1][0].as_f64().unwrap() - 0.35).abs() < 1e-12,
        "x is east"
    );
    let (status, body) = s.get("/api/v1/responders/ana/track?format=gpx").await;
    assert_json_error(status, &body, StatusCode::CONFLICT);
    assert_eq!(body["error"], "no-geographic-anchor");
    let anchor = json!({ "lat": 48.137, "lon": 11.575 });
    let r = s
        .http
        .put(s.url(&format!("/api/v1/sessions/{id}/anchor")))
        .bearer_auth(&s.commander)
        .json(&anchor)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let (status, gpx) = s.get_text("/api/v1/responders/ana/track?format=gpx").await;
    assert_eq!(status, StatusCode::OK);
    assert!(
        gpx.contains("<trkpt lat=\"48.13700000\" lon=\"11.57500000\">"),
        "{gpx}"
    );
    assert_eq!(gpx.matches("<trkpt").count(), 4);
    let (_, geo) = s.get("/api/v1/responders/ana/track?format=geojson").await;
    let lon = geo["features"][0]["geometry"]["coordinates"][3][0]
        .as_f64()
        .unwrap();
    assert!(
        lon > 11.575 && lon < 11.5751,
        "WGS84 with a geographic anchor: {lon}"
    );
    s.stop().await;
}

// ---- bad input: one test per class; each checks nothing was stored and the server still serves

async fn still_serves_and_stored(s: &TestServer, id: i64, expected: u64) {
    let (status, ack) = s.ingest("ana", id, &[]).await;
    assert_eq!(status, StatusCode::OK, "still serving: {ack}");
    assert_eq!(ack["acked_through"].as_u64(), Some(expected), "{ack}");
    let (status, _) = s.get("/api/v1/responders").await;
    assert_eq!(status, StatusCode::OK);
}

#[tokio::test]
async fn malformed_json_is_a_400_with_a_json_body() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let (status, body) = s
        .post_raw(
            s.agent("ana"),
            &format!("/api/v1/sessions/{id}/strides"),
            r#"{"strides": [{"seq": 1,"#,
        )
        .await;
    assert_json_error(status, &body, StatusCode::BAD_REQUEST);
    still_serves_and_stored(&s, id, 0).await;
    s.stop().await;
}

#[tokio::test]
async fn wrong_types_are_a_422() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let mut bad = serde_json::to_value(strides(1, 2)).unwrap();
    bad[1]["dn_m"] = json!("far");
    let (status, body) = s
        .post(
            s.agent("ana"),
            &format!("/api/v1/sessions/{id}/strides"),
            &json!({ "strides": bad }),
        )
        .await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    still_serves_and_stored(&s, id, 0).await;
    s.stop().await;
}

#[tokio::test]
async fn nan_and_absurd_values_are_refused_whole() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    // serde_json cannot write NaN: send the literal, which is not JSON
    let raw = serde_json::to_string(&json!({ "strides": strides(1, 2) }))
        .unwrap()
        .replacen("0.35", "NaN", 1);
    let (status, body) = s
        .post_raw(
            s.agent("ana"),
            &format!("/api/v1/sessions/{id}/strides"),
            raw,
        )
        .await;
    assert!(status.is_client_error(), "{status}");
    assert!(body["error"].is_string());
    let mut absurd = strides(1, 3);
    absurd[2].dn_m = 400.0;
    let (status, body) = s.ingest("ana", id, &absurd).await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    // the batch did not deserialise: the stride's rule says why
    assert_eq!(body["error"], "invalid-json");
    assert!(
        body["message"]
            .as_str()
            .unwrap()
            .contains("beyond the 10 m"),
        "{body}"
    );
    let mut wild = strides(1, 3);
    wild[0].heading_rad = 7.0;
    let (status, body) = s.ingest("ana", id, &wild).await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    let mut backwards = strides(1, 1);
    backwards[0].t_end_s = 0.0;
    let (status, body) = s.ingest("ana", id, &backwards).await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    still_serves_and_stored(&s, id, 0).await;
    s.stop().await;
}

#[tokio::test]
async fn an_unknown_session_is_a_404() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let (status, body) = s.ingest("ana", 9999, &strides(1, 2)).await;
    assert_json_error(status, &body, StatusCode::NOT_FOUND);
    // an id that cannot be one is a malformed path, refused before any lookup
    let (status, body) = s.ingest("ana", -1, &strides(1, 2)).await;
    assert_json_error(status, &body, StatusCode::BAD_REQUEST);
    assert_eq!(body["error"], "invalid-path");
    let (status, body) = s
        .post_raw(
            s.agent("ana"),
            "/api/v1/sessions/abc/strides",
            "{\"strides\":[]}",
        )
        .await;
    assert!(
        status.is_client_error() && body["error"].is_string(),
        "{status} {body}"
    );
    still_serves_and_stored(&s, id, 0).await;
    s.stop().await;
}

#[tokio::test]
async fn seq_zero_is_a_422_and_stores_nothing_of_its_batch() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let mut batch = serde_json::json!({ "strides": strides(1, 3) });
    batch["strides"][1]["seq"] = 0.into();
    let (status, body) = s
        .post(
            s.agent("ana"),
            &format!("/api/v1/sessions/{id}/strides"),
            &batch,
        )
        .await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(
        body["message"]
            .as_str()
            .unwrap()
            .contains("seq must be between 1"),
        "{body}"
    );
    still_serves_and_stored(&s, id, 0).await;
    assert!(s.points("ana").await.is_empty());
    s.stop().await;
}

#[tokio::test]
async fn a_conflicting_duplicate_is_a_409_and_its_whole_batch_is_dropped() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    s.ingest("ana", id, &strides(1, 3)).await;
    let mut batch = strides(3, 6);
    batch[0].dn_m += 0.5; // seq 3 differs from what is stored
    let (status, body) = s.ingest("ana", id, &batch).await;
    assert_json_error(status, &body, StatusCode::CONFLICT);
    assert_eq!(body["error"], "conflicting-duplicate");
    still_serves_and_stored(&s, id, 3).await;
    assert_eq!(s.points("ana").await.len(), 3, "4..6 were not stored");
    // the same seq twice within one batch, differently
    let mut twice = strides(4, 5);
    twice.push(strider_protocol::WireStride {
        dn_m: 1.0,
        ..stride(5)
    });
    let (status, body) = s.ingest("ana", id, &twice).await;
    assert_json_error(status, &body, StatusCode::CONFLICT);
    still_serves_and_stored(&s, id, 3).await;
    s.stop().await;
}

#[tokio::test]
async fn an_oversized_body_is_a_413() {
    let s = TestServer::with(|c| c.max_body_bytes = 16 * 1024).await;
    let id = s.session("ana").await;
    let (status, body) = s.ingest("ana", id, &strides(1, 400)).await;
    assert_json_error(status, &body, StatusCode::PAYLOAD_TOO_LARGE);
    still_serves_and_stored(&s, id, 0).await;
    s.stop().await;
}

#[tokio::test]
async fn a_too_long_batch_is_a_422() {
    let s = TestServer::with(|c| c.max_batch = 20).await;
    let id = s.session("ana").await;
    let (status, body) = s.ingest("ana", id, &strides(1, 21)).await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(body["error"], "batch-too-long");
    still_serves_and_stored(&s, id, 0).await;
    s.stop().await;
}

#[tokio::test]
async fn a_missing_or_unknown_token_is_a_401() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let r = s
        .http
        .post(s.url(&format!("/api/v1/sessions/{id}/strides")))
        .json(&json!({ "strides": strides(1, 2) }))
        .send()
        .await
        .unwrap();
    let status = r.status();
    assert_json_error(status, &r.json().await.unwrap(), StatusCode::UNAUTHORIZED);
    let (status, body) = s.ingest_as("not-a-token", id).await;
    assert_json_error(status, &body, StatusCode::UNAUTHORIZED);
    let r = s
        .http
        .get(s.url("/api/v1/responders"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    still_serves_and_stored(&s, id, 0).await;
    s.stop().await;
}

#[tokio::test]
async fn the_wrong_responder_or_role_is_a_403() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    // bo's agent may not feed ana's session, nor open one for her
    let (status, body) = s.ingest_as(s.agent("bo"), id).await;
    assert_json_error(status, &body, StatusCode::FORBIDDEN);
    let (status, body) = s
        .post(
            s.agent("bo"),
            "/api/v1/sessions",
            &json!({ "responder": "ana", "agent_started_ms": 1, "north": "true" }),
        )
        .await;
    assert_json_error(status, &body, StatusCode::FORBIDDEN);
    // agents do not read; commanders do not ingest
    let r = s
        .http
        .get(s.url("/api/v1/responders"))
        .bearer_auth(s.agent("ana"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN);
    let (status, body) = s.ingest_as(&s.commander, id).await;
    assert_json_error(status, &body, StatusCode::FORBIDDEN);
    still_serves_and_stored(&s, id, 0).await;
    s.stop().await;
}

trait IngestAs {
    async fn ingest_as(&self, token: &str, id: i64) -> (StatusCode, Value);
}

impl IngestAs for TestServer {
    async fn ingest_as(&self, token: &str, id: i64) -> (StatusCode, Value) {
        self.post(
            token,
            &format!("/api/v1/sessions/{id}/strides"),
            &json!({ "strides": strides(1, 2) }),
        )
        .await
    }
}

// ---- the router alone, through tower's oneshot

async fn router() -> (
    axum::Router,
    strider_server::Server,
    tempfile::TempDir,
    String,
) {
    let dir = tempfile::tempdir().unwrap();
    let db = fresh_backend(dir.path());
    let (commander, _) = tokens(&db, &["ana"]).await;
    let server = strider_server::Server::start(
        strider_server::Config::new(&db),
        Arc::new(strider_server::clock::SystemClock),
    )
    .await
    .unwrap();
    (server.router(), server, dir, commander)
}

async fn body_json(r: axum::response::Response) -> Value {
    let bytes = axum::body::to_bytes(r.into_body(), 1 << 20).await.unwrap();
    serde_json::from_slice(&bytes).unwrap()
}

#[tokio::test]
async fn healthz_answers_without_a_token_and_errors_are_json() {
    let (app, server, _dir, commander) = router().await;
    let r = app
        .clone()
        .oneshot(Request::get("/healthz").body(Body::empty()).unwrap())
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert!(r.headers().contains_key("x-request-id"));
    let r = app
        .clone()
        .oneshot(Request::get("/nowhere").body(Body::empty()).unwrap())
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    assert_eq!(body_json(r).await["error"], "not-found");
    let r = app
        .clone()
        .oneshot(
            Request::get("/api/v1/responders")
                .body(Body::empty())
                .unwrap(),
        )
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    let r = app
        .clone()
        .oneshot(
            Request::get("/api/v1/responders")
                .header("authorization", format!("Bearer {commander}"))
                .body(Body::empty())
                .unwrap(),
        )
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(body_json(r).await, json!([]));
    let r = app
        .clone()
        .oneshot(
            Request::get("/api/v1/responders/ghost/track")
                .header("authorization", format!("Bearer {commander}"))
                .body(Body::empty())
                .unwrap(),
        )
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    server.stop().await;
}

/// Every `(path, method)` the router serves, read from the source of its `.route(...)`
/// calls (axum's router cannot list its routes): the path literal, then the method
/// routers (`get(`, `.post(`, ...) within the call.
fn routed() -> std::collections::BTreeSet<(String, String)> {
    let source = [
        include_str!("../../src/router.rs"),
        include_str!("../../src/building_api.rs"),
    ];
    let mut routes = std::collections::BTreeSet::new();
    for text in source {
        for after in text.split(".route(").skip(1) {
            // the call's arguments: up to the parenthesis that closes `.route(`
            let mut depth = 1;
            let end = after
                .char_indices()
                .find(|&(_, c)| {
                    depth += match c {
                        '(' => 1,
                        ')' => -1,
                        _ => 0,
                    };
                    depth == 0
                })
                .map_or(after.len(), |(at, _)| at);
            let call = &after[..end];
            let path = call.split('"').nth(1).expect("a path literal");
            let rest = &call[call.find(path).expect("the path") + path.len()..];
            for method in ["get", "post", "put", "delete", "patch"] {
                let called = rest.match_indices(&format!("{method}(")).any(|(at, _)| {
                    !rest[..at].ends_with(|c: char| c.is_alphanumeric() || c == '_')
                });
                if called {
                    routes.insert((path.to_owned(), method.to_owned()));
                }
            }
        }
    }
    routes
}

#[tokio::test]
async fn the_openapi_document_lists_every_route_the_router_serves_and_no_other() {
    let (app, server, _dir, _) = router().await;
    let r = app
        .clone()
        .oneshot(
            Request::get("/api/v1/openapi.json")
                .body(Body::empty())
                .unwrap(),
        )
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let doc = body_json(r).await;
    assert_eq!(doc["openapi"], "3.1.0");
    let documented: std::collections::BTreeSet<(String, String)> = doc["paths"]
        .as_object()
        .expect("paths")
        .iter()
        .flat_map(|(path, ops)| {
            let ops = ops.as_object().expect("operations");
            ops.keys().map(move |m| (path.clone(), m.clone()))
        })
        .collect();
    let routed = routed();
    assert!(routed.len() >= 20, "{routed:?}");
    let undocumented: Vec<_> = routed.difference(&documented).collect();
    let unrouted: Vec<_> = documented.difference(&routed).collect();
    assert!(
        undocumented.is_empty(),
        "served but not documented: {undocumented:?}"
    );
    assert!(
        unrouted.is_empty(),
        "documented but not served: {unrouted:?}"
    );
    // and the router answers each documented operation itself, not its fallbacks
    for (path, method) in &documented {
        let uri = path
            .replace("{id}", "1")
            .replace("{name}", "ana")
            .replace("{floor}", "0");
        let request = Request::builder()
            .method(method.to_uppercase().as_str())
            .uri(&uri)
            .body(Body::empty())
            .unwrap();
        let r = app.clone().oneshot(request).await.unwrap();
        let status = r.status();
        let body = body_json(r).await;
        assert_ne!(
            status,
            StatusCode::METHOD_NOT_ALLOWED,
            "{method} {uri}: {body}"
        );
        assert_ne!(body["message"], "no such route", "{method} {uri}");
    }
    server.stop().await;
}

/// serde's derive takes a struct from a JSON array of its fields; the document says each
/// body is an object, and so must the server (schemathesis found `[]` taken as an anchor).
#[tokio::test]
async fn every_json_body_is_an_object_and_an_array_is_refused() {
    let (app, server, _dir, commander) = router().await;
    let doc = serde_json::to_value(strider_server::openapi::spec()).unwrap();
    let mut routes = 0;
    for (path, item) in doc["paths"].as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            if op["requestBody"]["content"]
                .get("application/json")
                .is_none()
            {
                continue;
            }
            routes += 1;
            let uri = path.replace("{id}", "1").replace("{floor}", "0");
            for body in ["[]", "[0, 0, 0, 0, 0]", r#"["ana", 0, "true"]"#] {
                let request = Request::builder()
                    .method(method.to_uppercase().as_str())
                    .uri(&uri)
                    .header("authorization", format!("Bearer {commander}"))
                    .header("content-type", "application/json")
                    .body(Body::from(body))
                    .unwrap();
                let r = app.clone().oneshot(request).await.unwrap();
                let status = r.status();
                let answer = body_json(r).await;
                assert_eq!(
                    (status, answer["error"].as_str()),
                    (StatusCode::UNPROCESSABLE_ENTITY, Some("invalid-json")),
                    "{method} {uri} {body}: {answer}"
                );
            }
        }
    }
    assert!(routes >= 7, "{routes} routes take JSON");
    server.stop().await;
}

#[tokio::test]
async fn a_full_writer_queue_answers_503_with_retry_after() {
    let s = TestServer::with(|c| {
        c.writer_queue = 1;
        c.writer_batch = 1;
    })
    .await;
    let id = s.session("ana").await;
    let mut tasks = Vec::new();
    for k in 0..40u64 {
        let http = s.http.clone();
        let url = s.url(&format!("/api/v1/sessions/{id}/strides"));
        let token = s.agent("ana").to_owned();
        tasks.push(tokio::spawn(async move {
            let r = http
                .post(url)
                .bearer_auth(token)
                .json(&json!({ "strides": strides(k * 10 + 1, k * 10 + 10) }))
                .send()
                .await
                .unwrap();
            (r.status(), r.headers().get("retry-after").cloned())
        }));
    }
    let mut busy = 0;
    for t in tasks {
        let (status, retry) = t.await.unwrap();
        if status == StatusCode::SERVICE_UNAVAILABLE {
            busy += 1;
            assert_eq!(retry.unwrap(), "1");
        } else {
            assert_eq!(status, StatusCode::OK);
        }
    }
    assert!(busy > 0, "40 concurrent batches must overflow a queue of 1");
    s.stop().await;
}

#[tokio::test]
async fn track_and_event_queries_that_select_nothing_sensible_are_refused() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    s.ingest("ana", id, &strides(1, 5)).await;
    for query in [
        "from_t=NaN",
        "to_t=inf",
        "from_t=-inf",
        "from_t=5&to_t=2",
        "from_seq=4&to_seq=2",
        "to_seq=9223372036854775808",
        "limit=0",
        "limit=10001",
        "limit=-1",
    ] {
        let (status, body) = s
            .get(&format!("/api/v1/responders/ana/track?{query}"))
            .await;
        assert_json_error(status, &body, StatusCode::BAD_REQUEST);
        assert_eq!(body["error"], "invalid-query", "{query}: {body}");
    }
    for query in ["limit=0", "limit=10001", "limit=-1"] {
        let (status, body) = s.get(&format!("/api/v1/events?{query}")).await;
        assert_json_error(status, &body, StatusCode::BAD_REQUEST);
        assert_eq!(body["error"], "invalid-query", "{query}: {body}");
    }
    let (status, body) = s.get("/api/v1/events?responder=nobody").await;
    assert_json_error(status, &body, StatusCode::NOT_FOUND);
    // the edges still answer
    for path in [
        "/api/v1/responders/ana/track?from_t=2&to_t=2&from_seq=2&to_seq=2&limit=10000",
        "/api/v1/responders/ana/track?limit=1",
        "/api/v1/events?responder=ana&limit=1",
        "/api/v1/events?limit=10000",
    ] {
        let (status, body) = s.get(path).await;
        assert_eq!(status, StatusCode::OK, "{path}: {body}");
    }
    s.stop().await;
}

#[tokio::test]
async fn wrong_methods_plain_requests_to_websockets_and_malformed_ids_get_json_errors() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let check = |r: reqwest::Response, expected: StatusCode, code: &'static str| async move {
        let status = r.status();
        let allow = r.headers().get("allow").cloned();
        let body: Value = r.json().await.unwrap_or(Value::Null);
        assert_json_error(status, &body, expected);
        assert_eq!(body["error"], code, "{body}");
        allow
    };
    let r = s
        .http
        .get(s.url("/api/v1/sessions"))
        .bearer_auth(s.agent("ana"))
        .send()
        .await
        .unwrap();
    let allow = check(r, StatusCode::METHOD_NOT_ALLOWED, "method-not-allowed").await;
    assert!(allow.is_some_and(|a| a.to_str().unwrap().contains("POST")));
    let r = s
        .http
        .delete(s.url("/api/v1/responders"))
        .bearer_auth(&s.commander)
        .send()
        .await
        .unwrap();
    check(r, StatusCode::METHOD_NOT_ALLOWED, "method-not-allowed").await;
    let r = s
        .http
        .get(s.url(&format!("/api/v1/live?token={}", s.commander)))
        .send()
        .await
        .unwrap();
    check(r, StatusCode::BAD_REQUEST, "websocket-required").await;
    let r = s
        .http
        .get(s.url(&format!(
            "/api/v1/sessions/{id}/ingest?token={}",
            s.agent("ana")
        )))
        .send()
        .await
        .unwrap();
    check(r, StatusCode::BAD_REQUEST, "websocket-required").await;
    let (status, body) = s
        .post_raw(
            s.agent("ana"),
            "/api/v1/sessions/abc/strides",
            "{\"strides\":[]}",
        )
        .await;
    assert_json_error(status, &body, StatusCode::BAD_REQUEST);
    assert_eq!(body["error"], "invalid-path");
    let (status, body) = s.get("/api/v1/sessions/99999999999999999999/anchor").await;
    assert_json_error(status, &body, StatusCode::BAD_REQUEST);
    still_serves_and_stored(&s, id, 0).await;
    s.stop().await;
}

#[tokio::test]
async fn exports_hold_only_valid_coordinates_and_times() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let mut walk = strides(1, 3);
    walk[1].agent_time_ms = i64::MAX;
    walk[2].agent_time_ms = -62_300_000_000_000; // the year -4
    let (status, _) = s.ingest("ana", id, &walk).await;
    assert_eq!(
        status,
        StatusCode::OK,
        "an odd agent clock is stored as sent"
    );
    let put = |anchor: Value| {
        s.http
            .put(s.url(&format!("/api/v1/sessions/{id}/anchor")))
            .bearer_auth(&s.commander)
            .json(&anchor)
            .send()
    };
    let r = put(json!({ "lat": 90.0, "lon": 0.0 })).await.unwrap();
    assert_eq!(
        r.status(),
        StatusCode::UNPROCESSABLE_ENTITY,
        "no anchor at a pole"
    );
    // a walk east over the date line
    let r = put(json!({ "lat": 0.0, "lon": 179.999995 })).await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let (_, geo) = s.get("/api/v1/responders/ana/track?format=geojson").await;
    let lons: Vec<f64> = geo["features"][0]["geometry"]["coordinates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c[0].as_f64().unwrap())
        .collect();
    assert!(lons.iter().all(|l| l.abs() <= 180.0), "{lons:?}");
    assert!(lons[3] < -179.99, "wrapped to the west: {lons:?}");
    let (status, gpx) = s.get_text("/api/v1/responders/ana/track?format=gpx").await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(gpx.matches("<trkpt").count(), 4, "every stance kept: {gpx}");
    let times: Vec<&str> = gpx
        .split("<time>")
        .skip(1)
        .map(|t| &t[..t.find("</time>").unwrap()])
        .collect();
    assert_eq!(times, ["2023-11-14T22:13:21.000Z"], "{gpx}");
    for lon in gpx.split("lon=\"").skip(1) {
        let lon: f64 = lon[..lon.find('"').unwrap()].parse().unwrap();
        assert!(lon.abs() <= 180.0, "{gpx}");
    }
    s.stop().await;
}

#[tokio::test]
async fn acks_list_at_most_a_hundred_gaps_lowest_first() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    // 150 holes: every even seq from 2 to 300
    let even: Vec<_> = (1..=150).map(|k| stride(2 * k)).collect();
    let (status, ack) = s.ingest("ana", id, &even).await;
    assert_eq!(status, StatusCode::OK, "{ack}");
    let (_, ack) = s.ingest("ana", id, &[]).await;
    let gaps = ack["gaps"].as_array().unwrap();
    assert_eq!(gaps.len(), 100, "{ack}");
    assert_eq!((&gaps[0], &gaps[99]), (&json!([1, 1]), &json!([199, 199])));
    assert_eq!(ack["gaps_truncated"], true);
    // resending what is listed brings the rest into view
    let odd: Vec<_> = (0..100).map(|k| stride(2 * k + 1)).collect();
    let (_, ack) = s.ingest("ana", id, &odd).await;
    assert_eq!(ack["acked_through"], 200);
    assert_eq!(ack["gaps"].as_array().unwrap().len(), 50);
    assert_eq!(ack["gaps_truncated"], false);
    let open = json!({ "responder": "ana", "agent_started_ms": 1, "north": "true" });
    let (_, created) = s.post(s.agent("ana"), "/api/v1/sessions", &open).await;
    assert_eq!(created["gaps_truncated"], false);
    s.stop().await;
}

/// `?token=` is only for the WebSocket routes (a browser cannot give a WebSocket a header);
/// on every other route it is refused, with the header named, and nothing is done.
#[tokio::test]
async fn a_token_in_the_query_is_refused_outside_the_websockets() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    for (method, path) in [
        (reqwest::Method::GET, "/api/v1/responders".to_owned()),
        (
            reqwest::Method::GET,
            "/api/v1/responders/ana/track?format=csv".to_owned(),
        ),
        (
            reqwest::Method::POST,
            format!("/api/v1/sessions/{id}/strides"),
        ),
    ] {
        let sep = if path.contains('?') { '&' } else { '?' };
        let token = if method == reqwest::Method::POST {
            s.agent("ana").to_owned()
        } else {
            s.commander.clone()
        };
        let r = s
            .http
            .request(method.clone(), s.url(&format!("{path}{sep}token={token}")))
            .json(&json!({ "strides": [stride(1)] }))
            .send()
            .await
            .expect("request");
        let status = r.status();
        let body: Value = r.json().await.expect("json");
        assert_error_naming(
            status,
            &body,
            StatusCode::BAD_REQUEST,
            "token-in-query",
            "Authorization",
        );
    }
    let (_, ana) = s.get("/api/v1/responders/ana").await;
    assert_eq!(ana["strides"], 0, "the refused ingest stored nothing");
    // the live feed's handshake still takes it
    let url = format!("ws://{}/api/v1/live?token={}", s.addr, s.commander);
    assert!(tokio_tungstenite::connect_async(url).await.is_ok());
    s.stop().await;
}

/// Values that cannot be real are refused with a 422 that names the field, and nothing is
/// stored: a start before the Unix epoch or after 2100, an anchor 2^31 storeys up or 100 km
/// high.
#[tokio::test]
async fn impossible_starts_and_anchors_are_refused_naming_the_field() {
    let s = TestServer::start().await;
    for started in [i64::MIN, -1, strider_protocol::MAX_AGENT_STARTED_MS + 1] {
        let (status, body) = s
            .post(
                s.agent("ana"),
                "/api/v1/sessions",
                &json!({ "responder": "ana", "agent_started_ms": started, "north": "true" }),
            )
            .await;
        assert_error_naming(
            status,
            &body,
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid-agent-started-ms",
            "agent_started_ms",
        );
    }
    let (_, list) = s.get("/api/v1/responders").await;
    assert!(
        list.as_array().is_some_and(|a| a.is_empty()),
        "no session was opened: {list}"
    );
    let id = s.session("ana").await;
    for (anchor, field) in [
        (
            json!({ "north_m": 0.0, "east_m": 0.0, "up_m": 0.0, "rotation_deg": 0.0, "floor": 2147483647 }),
            "floor",
        ),
        (
            json!({ "north_m": 0.0, "east_m": 0.0, "up_m": 0.0, "rotation_deg": 0.0, "floor": -21 }),
            "floor",
        ),
        (
            json!({ "north_m": 0.0, "east_m": 0.0, "up_m": 100000.0, "rotation_deg": 0.0, "floor": 0 }),
            "up_m",
        ),
    ] {
        let (status, body) = s
            .put(
                &s.commander,
                &format!("/api/v1/sessions/{id}/anchor"),
                &anchor,
            )
            .await;
        assert_error_naming(
            status,
            &body,
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid-anchor",
            field,
        );
    }
    let (_, anchor) = s.get(&format!("/api/v1/sessions/{id}/anchor")).await;
    assert_eq!(anchor["floor"], 0, "the anchor stayed as it was: {anchor}");
    s.stop().await;
}

/// A seq more than `MAX_SEQ_AHEAD` above the acknowledged one would leave a gap nothing
/// fills: the batch is refused with a 422 naming the seq, and none of it is stored.
#[tokio::test]
async fn a_seq_too_far_above_the_acknowledged_one_is_refused() {
    use strider_protocol::MAX_SEQ_AHEAD;
    // stride 1's payload under another seq, at that seq's time
    let at = |seq: u64| strider_protocol::WireStride {
        seq: strider_protocol::Seq::new(seq).expect("a seq"),
        ..timed(1, seq as f64, seq as f64 + 1.0)
    };
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let (status, body) = s.ingest("ana", id, &[at(1), at(MAX_SEQ_AHEAD + 1)]).await;
    assert_error_naming(
        status,
        &body,
        StatusCode::UNPROCESSABLE_ENTITY,
        "seq-out-of-window",
        &(MAX_SEQ_AHEAD + 1).to_string(),
    );
    let (_, ana) = s.get("/api/v1/responders/ana").await;
    assert_eq!(ana["strides"], 0, "nothing of the batch was stored: {ana}");
    // the window moves with acked_through: its edge is taken, one past it is not
    let (status, body) = s.ingest("ana", id, &strides(1, 10)).await;
    assert_eq!(
        (status, body["acked_through"].as_u64()),
        (StatusCode::OK, Some(10))
    );
    let (status, body) = s.ingest("ana", id, &[at(10 + MAX_SEQ_AHEAD)]).await;
    assert_eq!(status, StatusCode::OK, "{body}");
    let (status, body) = s.ingest("ana", id, &[at(11 + MAX_SEQ_AHEAD)]).await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    s.stop().await;
}

/// Stride `seq` from `t_start_s` to `t_end_s`.
fn timed(seq: u64, t_start_s: f64, t_end_s: f64) -> strider_protocol::WireStride {
    strider_protocol::WireStride {
        t_start_s,
        t_depart_s: t_start_s,
        t_end_s,
        ..stride(seq)
    }
}

#[tokio::test]
async fn stride_times_run_forwards_across_seqs_and_stay_within_a_week_of_the_first() {
    let s = TestServer::start().await;
    let id = s.session("ana").await;
    let refused = |status, body: &Value, code, names: &str| {
        assert_error_naming(status, body, StatusCode::UNPROCESSABLE_ENTITY, code, names);
    };
    // within one batch: stride 2 starts before stride 1 ended
    let (status, body) = s
        .ingest("ana", id, &[timed(1, 0.0, 1.0), timed(2, 0.5, 2.0)])
        .await;
    refused(status, &body, "stride-times-backwards", "stride 2");
    let (_, ana) = s.get("/api/v1/responders/ana").await;
    assert_eq!(ana["strides"], 0, "nothing of the batch was stored: {ana}");
    // against the stored prefix, and against the strides stored above a gap
    let (status, body) = s
        .ingest(
            "ana",
            id,
            &[timed(1, 0.0, 1.0), timed(2, 1.0, 2.0), timed(5, 5.0, 6.0)],
        )
        .await;
    assert_eq!(
        (status, body["acked_through"].as_u64()),
        (StatusCode::OK, Some(2)),
        "{body}"
    );
    let (status, body) = s.ingest("ana", id, &[timed(3, 1.5, 3.0)]).await;
    refused(status, &body, "stride-times-backwards", "t_start_s = 1.5");
    let (status, body) = s.ingest("ana", id, &[timed(4, 4.0, 5.5)]).await;
    refused(status, &body, "stride-times-backwards", "stride 5");
    // beyond the highest stored, and a week from the first stride
    let (status, body) = s.ingest("ana", id, &[timed(6, 5.9, 7.0)]).await;
    refused(status, &body, "stride-times-backwards", "stride 6");
    let week = strider_protocol::MAX_SESSION_SPAN_S;
    let (status, body) = s.ingest("ana", id, &[timed(6, 6.0, week + 1.0)]).await;
    refused(status, &body, "stride-time-out-of-range", "t_end_s");
    // and the same after a restart, when the writer reads the neighbours back
    let s = s.restart(|_| {}).await;
    let (status, body) = s.ingest("ana", id, &[timed(3, 1.5, 3.0)]).await;
    refused(status, &body, "stride-times-backwards", "stride 3");
    let (status, body) = s.ingest("ana", id, &[timed(6, 6.0, week + 1.0)]).await;
    refused(status, &body, "stride-time-out-of-range", "t_end_s");
    let (status, body) = s
        .ingest(
            "ana",
            id,
            &[timed(3, 2.0, 3.0), timed(4, 3.0, 5.0), timed(6, 6.0, week)],
        )
        .await;
    assert_eq!(
        (status, body["acked_through"].as_u64()),
        (StatusCode::OK, Some(6)),
        "{body}"
    );
    // a time outside +-2100-01-01 in seconds is refused as it is read
    let mut wild = serde_json::to_value(timed(7, week, week + 1.0)).expect("json");
    wild["t_end_s"] = json!(1e308);
    let path = format!("/api/v1/sessions/{id}/strides");
    let (status, body) = s
        .post(s.agent("ana"), &path, &json!({ "strides": [wild] }))
        .await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    assert!(
        body["message"]
            .as_str()
            .is_some_and(|m| m.contains("t_end_s")),
        "{body}"
    );
    s.stop().await;
}
