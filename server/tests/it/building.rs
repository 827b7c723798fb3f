//! The building through the API: floor plans stored, placed (by scale and rotation, or by
//! two points), served back byte for byte; entrances that sessions start at; a responder's
//! new session going on where the last one ended; the storey height; GeoJSON in WGS84 once
//! the building is placed on the earth, in local metres before.

use crate::common::{TestServer, assert_json_error, strides};
use reqwest::StatusCode;
use serde_json::{Value, json};

/// A real PNG of `w` x `h` pixels: a white sheet with a dark border.
fn png(w: u32, h: u32) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().expect("header");
        let data: Vec<u8> = (0..h)
            .flat_map(|y| {
                (0..w).map(move |x| {
                    if x < 4 || y < 4 || x >= w - 4 || y >= h - 4 {
                        20
                    } else {
                        250
                    }
                })
            })
            .collect();
        writer.write_image_data(&data).expect("data");
    }
    out
}

async fn put_raw(
    srv: &TestServer,
    path: &str,
    content_type: &str,
    body: Vec<u8>,
) -> (StatusCode, Value) {
    let r = srv
        .http
        .put(srv.url(path))
        .bearer_auth(&srv.commander)
        .header("content-type", content_type)
        .body(body)
        .send()
        .await
        .expect("put");
    let status = r.status();
    (status, r.json().await.unwrap_or(Value::Null))
}

async fn put_json(srv: &TestServer, path: &str, body: &Value) -> (StatusCode, Value) {
    srv.put(&srv.commander, path, body).await
}

fn near(a: &Value, b: f64) -> bool {
    a.as_f64().is_some_and(|a| (a - b).abs() < 1e-6)
}

#[tokio::test]
async fn a_plan_is_stored_placed_by_two_points_and_served_back() {
    let srv = TestServer::start().await;
    let image = png(400, 300);
    let (status, plan) = put_raw(
        &srv,
        "/api/v1/building/plans/1?name=first%20floor",
        "image/png",
        image.clone(),
    )
    .await;
    assert_eq!(status, StatusCode::OK, "{plan}");
    assert_eq!(
        (plan["width_px"].as_u64(), plan["height_px"].as_u64()),
        (Some(400), Some(300))
    );
    assert_eq!(plan["name"], "first floor");
    assert!(near(&plan["placement"]["scale_m_per_px"], 0.05), "{plan}");

    // two points: pixel (0, 0) at building (10, 30) and (400, 0) at (10 + 20, 30): 5 cm/px,
    // not turned
    let (status, placed) = put_json(
        &srv,
        "/api/v1/building/plans/1/placement",
        &json!({ "points": [
            { "x_px": 0, "y_px": 0, "east_m": 10.0, "north_m": 30.0 },
            { "x_px": 400, "y_px": 0, "east_m": 30.0, "north_m": 30.0 },
        ]}),
    )
    .await;
    assert_eq!(status, StatusCode::OK, "{placed}");
    let p = &placed["placement"];
    assert!(
        near(&p["scale_m_per_px"], 0.05) && near(&p["rotation_deg"], 0.0),
        "{placed}"
    );
    assert!(
        near(&p["origin_east_m"], 10.0) && near(&p["origin_north_m"], 30.0),
        "{placed}"
    );
    // turned a quarter: the image's top edge runs south
    let (status, turned) = put_json(
        &srv,
        "/api/v1/building/plans/1/placement",
        &json!({ "points": [
            { "x_px": 0, "y_px": 0, "east_m": 0.0, "north_m": 0.0 },
            { "x_px": 100, "y_px": 0, "east_m": 0.0, "north_m": -10.0 },
        ]}),
    )
    .await;
    assert_eq!(status, StatusCode::OK, "{turned}");
    assert!(near(&turned["placement"]["rotation_deg"], 90.0), "{turned}");
    assert!(
        near(&turned["placement"]["scale_m_per_px"], 0.1),
        "{turned}"
    );
    // or by scale and rotation
    let (status, scaled) = put_json(&srv, "/api/v1/building/plans/1/placement", &json!({
        "scale_m_per_px": 0.02, "rotation_deg": -15.0, "origin_east_m": 1.0, "origin_north_m": 2.0 })).await;
    assert_eq!(status, StatusCode::OK, "{scaled}");

    let (status, building) = srv.get("/api/v1/building").await;
    assert_eq!(status, StatusCode::OK, "{building}");
    assert_eq!(
        building["plans"].as_array().map(Vec::len),
        Some(1),
        "{building}"
    );
    assert!(
        near(&building["plans"][0]["placement"]["rotation_deg"], -15.0),
        "{building}"
    );

    // the image comes back byte for byte, with a version a browser can revalidate
    let r = srv
        .http
        .get(srv.url("/api/v1/building/plans/1/image"))
        .bearer_auth(&srv.commander)
        .send()
        .await
        .expect("get");
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(r.headers()["content-type"], "image/png");
    let etag = r.headers()["etag"].to_str().expect("etag").to_owned();
    assert_eq!(r.bytes().await.expect("bytes").to_vec(), image);
    let again = srv
        .http
        .get(srv.url("/api/v1/building/plans/1/image"))
        .bearer_auth(&srv.commander)
        .header("if-none-match", &etag)
        .send()
        .await
        .expect("get");
    assert_eq!(again.status(), StatusCode::NOT_MODIFIED);

    // plans survive a restart
    let srv = srv.restart(|_| {}).await;
    let (_, building) = srv.get("/api/v1/building").await;
    assert_eq!(building["plans"][0]["name"], "first floor", "{building}");
    srv.stop().await;
}

#[tokio::test]
async fn svg_plans_are_taken_and_what_is_not_a_plan_is_refused() {
    let srv = TestServer::start().await;
    let svg = br#"<svg xmlns="http://www.w3.org/2000/svg" width="1200" height="800"><rect width="1200" height="800" fill="none" stroke="black"/></svg>"#;
    let (status, plan) = put_raw(
        &srv,
        "/api/v1/building/plans/0",
        "image/svg+xml",
        svg.to_vec(),
    )
    .await;
    assert_eq!(status, StatusCode::OK, "{plan}");
    assert_eq!(
        (plan["width_px"].as_u64(), plan["name"].as_str()),
        (Some(1200), Some("floor 0"))
    );
    let (status, body) = put_raw(
        &srv,
        "/api/v1/building/plans/0",
        "text/plain",
        b"hello".to_vec(),
    )
    .await;
    assert_json_error(status, &body, StatusCode::UNSUPPORTED_MEDIA_TYPE);
    let (status, body) = put_raw(&srv, "/api/v1/building/plans/0", "image/png", svg.to_vec()).await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    let (status, body) = put_raw(&srv, "/api/v1/building/plans/0", "image/jpeg", png(20, 20)).await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    let (status, body) =
        put_raw(&srv, "/api/v1/building/plans/999", "image/png", png(20, 20)).await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    let (status, body) = put_json(
        &srv,
        "/api/v1/building/plans/5/placement",
        &json!({ "scale_m_per_px": 0.1 }),
    )
    .await;
    assert_json_error(status, &body, StatusCode::NOT_FOUND);
    let (status, body) = put_json(
        &srv,
        "/api/v1/building/plans/0/placement",
        &json!({ "points": [
            { "x_px": 0, "y_px": 0, "east_m": 0.0, "north_m": 0.0 },
            { "x_px": 1, "y_px": 0, "east_m": 5.0, "north_m": 0.0 },
        ]}),
    )
    .await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    // the refused uploads changed nothing
    let (_, building) = srv.get("/api/v1/building").await;
    assert_eq!(
        building["plans"][0]["media_type"], "image/svg+xml",
        "{building}"
    );
    // agents cannot change the building
    let r = srv
        .http
        .put(srv.url("/api/v1/building/plans/0"))
        .bearer_auth(srv.agent("ana"))
        .header("content-type", "image/svg+xml")
        .body(svg.to_vec())
        .send()
        .await
        .expect("put");
    assert_eq!(r.status(), StatusCode::FORBIDDEN);
    let r = srv
        .http
        .delete(srv.url("/api/v1/building/plans/0"))
        .bearer_auth(&srv.commander)
        .send()
        .await
        .expect("delete");
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    let (status, _) = srv.get("/api/v1/building/plans/0/image").await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    srv.stop().await;
}

#[tokio::test]
async fn sessions_start_at_an_entrance_or_where_the_last_one_ended() {
    let srv = TestServer::start().await;
    let (status, door) = srv
        .post(
            &srv.commander,
            "/api/v1/building/entrances",
            &json!({
        "name": "Door A", "floor": 1, "north_m": 12.0, "east_m": -4.0, "heading_deg": 90.0 }),
        )
        .await;
    assert_eq!(status, StatusCode::CREATED, "{door}");
    let (status, body) = srv
        .post(
            &srv.commander,
            "/api/v1/building/entrances",
            &json!({
        "name": "Door A", "north_m": 0.0, "east_m": 0.0 }),
        )
        .await;
    assert_json_error(status, &body, StatusCode::CONFLICT);

    // a session at an unknown entrance is refused; at Door A it starts there
    let (status, body) = srv
        .post(
            srv.agent("ana"),
            "/api/v1/sessions",
            &json!({
        "responder": "ana", "agent_started_ms": 1, "north": "true", "entrance": "Door Z" }),
        )
        .await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    let (status, first) = srv
        .post(
            srv.agent("ana"),
            "/api/v1/sessions",
            &json!({
        "responder": "ana", "agent_started_ms": 1, "north": "true", "entrance": "Door A" }),
        )
        .await;
    assert_eq!(status, StatusCode::CREATED, "{first}");
    let s1 = first["session_id"].as_i64().expect("id");
    let (_, anchor) = srv.get(&format!("/api/v1/sessions/{s1}/anchor")).await;
    assert_eq!(
        (
            anchor["north_m"].as_f64(),
            anchor["east_m"].as_f64(),
            anchor["floor"].as_i64()
        ),
        (Some(12.0), Some(-4.0), Some(1)),
        "{anchor}"
    );
    // a true-north session in a building not placed on the earth is not turned
    assert_eq!(anchor["rotation_deg"].as_f64(), Some(0.0), "{anchor}");
    let (status, _) = srv.ingest("ana", s1, &strides(1, 10)).await;
    assert_eq!(status, StatusCode::OK);
    let (_, ana) = srv.get("/api/v1/responders/ana").await;
    let end = ana["position"].clone();

    // the agent restarts without an entrance: the new session starts where the last ended
    let s2 = srv.session("ana").await;
    assert_ne!(s1, s2);
    let (_, anchor) = srv.get(&format!("/api/v1/sessions/{s2}/anchor")).await;
    for k in ["north_m", "east_m", "up_m", "floor"] {
        assert!(
            near(&anchor[k], end[k].as_f64().expect("number")),
            "{k}: {anchor} vs {end}"
        );
    }
    let (_, ana) = srv.get("/api/v1/responders/ana").await;
    assert_eq!(ana["position"], end, "the responder stays where they were");
    let (status, list) = srv.get("/api/v1/responders/ana/sessions").await;
    assert_eq!(status, StatusCode::OK, "{list}");
    assert_eq!(
        list.as_array().map(|l| l
            .iter()
            .map(|s| s["session_id"].as_i64())
            .collect::<Vec<_>>()),
        Some(vec![Some(s1), Some(s2)]),
        "{list}"
    );

    // a commander re-anchors a session at an entrance by name
    let (status, anchor) = put_json(
        &srv,
        &format!("/api/v1/sessions/{s2}/anchor"),
        &json!({ "entrance": "Door A" }),
    )
    .await;
    assert_eq!(status, StatusCode::OK, "{anchor}");
    assert_eq!(anchor["north_m"].as_f64(), Some(12.0), "{anchor}");
    let (status, body) = put_json(
        &srv,
        &format!("/api/v1/sessions/{s2}/anchor"),
        &json!({ "entrance": "nowhere" }),
    )
    .await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);

    // a session whose heading is relative to its start faces the way one goes in
    let (status, bo) = srv.post(srv.agent("bo"), "/api/v1/sessions", &json!({
        "responder": "bo", "agent_started_ms": 1, "north": "initial-heading", "entrance": "Door A" })).await;
    assert_eq!(status, StatusCode::CREATED, "{bo}");
    let (_, anchor) = srv
        .get(&format!("/api/v1/sessions/{}/anchor", bo["session_id"]))
        .await;
    assert_eq!(anchor["rotation_deg"].as_f64(), Some(90.0), "{anchor}");
    srv.stop().await;
}

#[tokio::test]
async fn the_storey_height_is_set_and_a_placed_building_exports_wgs84() {
    let srv = TestServer::start().await;
    let s = srv.session("ana").await;
    // 10 strides, one climbing 0.17 m: 0.17 m up at the end
    let (status, _) = srv.ingest("ana", s, &strides(1, 10)).await;
    assert_eq!(status, StatusCode::OK);
    let (_, local) = srv.get("/api/v1/responders/ana/track?format=geojson").await;
    let props = &local["features"][0]["properties"];
    assert!(
        props["coordinates"]
            .as_str()
            .unwrap_or("")
            .starts_with("local metres"),
        "{props}"
    );
    let first = local["features"][0]["geometry"]["coordinates"][1].clone();
    assert!(
        first[1].as_f64().unwrap_or(0.0) > 0.5,
        "northing in metres: {first}"
    );

    let (status, body) =
        put_json(&srv, "/api/v1/building", &json!({ "storey_height_m": 0.3 })).await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    let (status, body) = put_json(
        &srv,
        "/api/v1/building",
        &json!({
        "storey_height_m": 3.5, "geo": { "lat": 48.137, "lon": 11.575, "rotation_deg": 90.0 } }),
    )
    .await;
    assert_eq!(status, StatusCode::OK, "{body}");
    let (_, building) = srv.get("/api/v1/building").await;
    assert_eq!(
        building["storey_height_m"].as_f64(),
        Some(3.5),
        "{building}"
    );
    let (_, geo) = srv.get("/api/v1/responders/ana/track?format=geojson").await;
    let props = &geo["features"][0]["properties"];
    assert!(
        props["coordinates"]
            .as_str()
            .unwrap_or("")
            .starts_with("WGS84"),
        "{props}"
    );
    let c = &geo["features"][0]["geometry"]["coordinates"];
    let (lon0, lat0) = (
        c[0][0].as_f64().expect("lon"),
        c[0][1].as_f64().expect("lat"),
    );
    assert!(
        (lat0 - 48.137).abs() < 1e-9 && (lon0 - 11.575).abs() < 1e-9,
        "{c}"
    );
    // the strides go north-east in the building; the building's north is the earth's east,
    // so they go east-south-east on the earth
    let last = c
        .as_array()
        .and_then(|a| a.last())
        .cloned()
        .unwrap_or_default();
    assert!(
        last[0].as_f64().unwrap_or(0.0) > lon0 && last[1].as_f64().unwrap_or(90.0) < lat0,
        "{last}"
    );
    let (status, gpx) = srv
        .get_text("/api/v1/responders/ana/track?format=gpx")
        .await;
    assert_eq!(status, StatusCode::OK, "{gpx}");
    srv.stop().await;
}

/// A PNG of `w` x `h` pixels of noise: it does not compress, so it is large.
fn noisy_png(w: u32, h: u32) -> Vec<u8> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().expect("header");
    let mut x: u32 = 12345;
    let data: Vec<u8> = (0..w * h)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            (x >> 24) as u8
        })
        .collect();
    writer.write_image_data(&data).expect("data");
    writer.finish().expect("finish");
    out
}

#[tokio::test]
async fn plans_far_larger_than_a_stride_batch_are_taken_up_to_their_own_limit() {
    let srv = TestServer::start().await;
    // about 4 MB: four times the default body limit of the other routes
    let big = noisy_png(2000, 2000);
    assert!(big.len() > 3 << 20, "{} bytes", big.len());
    let (status, plan) = put_raw(&srv, "/api/v1/building/plans/2", "image/png", big.clone()).await;
    assert_eq!(status, StatusCode::OK, "{plan}");
    assert_eq!(plan["bytes"].as_u64(), Some(big.len() as u64), "{plan}");
    // past the plans' own limit: 413, nothing stored
    let mut huge = big;
    huge.resize(33 << 20, 0);
    let (status, body) = put_raw(&srv, "/api/v1/building/plans/3", "image/png", huge).await;
    assert_json_error(status, &body, StatusCode::PAYLOAD_TOO_LARGE);
    let (_, building) = srv.get("/api/v1/building").await;
    assert_eq!(
        building["plans"].as_array().map(Vec::len),
        Some(1),
        "{building}"
    );
    srv.stop().await;
}

#[tokio::test]
async fn an_agent_resumes_its_session_after_its_entrance_was_removed() {
    let srv = TestServer::start().await;
    let (_, door) = srv
        .post(
            &srv.commander,
            "/api/v1/building/entrances",
            &json!({
            "name": "Door B", "north_m": 5.0, "east_m": 5.0 }),
        )
        .await;
    let open = json!({ "responder": "ana", "agent_started_ms": 1, "north": "true",
        "entrance": "Door B", "client_session": "ana-run-1" });
    let (status, first) = srv.post(srv.agent("ana"), "/api/v1/sessions", &open).await;
    assert_eq!(status, StatusCode::CREATED, "{first}");
    let r = srv
        .http
        .delete(srv.url(&format!("/api/v1/building/entrances/{}", door["id"])))
        .bearer_auth(&srv.commander)
        .send()
        .await
        .expect("delete");
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    // the same run comes back: its session, at its anchor
    let (status, again) = srv.post(srv.agent("ana"), "/api/v1/sessions", &open).await;
    assert_eq!(status, StatusCode::OK, "{again}");
    assert_eq!(again["session_id"], first["session_id"]);
    let (_, anchor) = srv
        .get(&format!("/api/v1/sessions/{}/anchor", first["session_id"]))
        .await;
    assert_eq!(anchor["north_m"].as_f64(), Some(5.0), "{anchor}");
    // a new run naming it is refused
    let (status, body) = srv
        .post(
            srv.agent("ana"),
            "/api/v1/sessions",
            &json!({ "responder": "ana",
            "agent_started_ms": 1, "north": "true", "entrance": "Door B" }),
        )
        .await;
    assert_json_error(status, &body, StatusCode::UNPROCESSABLE_ENTITY);
    srv.stop().await;
}
