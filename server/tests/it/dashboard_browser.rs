//! The dashboard in a real browser: headless Chromium driven through ChromeDriver, against
//! a real server on 127.0.0.1 with short status and PASS timings and three replay agents
//! (in-process tasks posting strides over HTTP). Markers appear and move, a responder that
//! stops raises the pre-alert then the alarm, acknowledging clears it, fit-all, replay at
//! 32x, stale, lost contact (banner, sound, acknowledgement) for an agent that dies and
//! signed off for one that ends its walk, reconnect, anchoring and export work. Another
//! drives every control of the page once (zoom, wheel, drag, filters, sound, picks,
//! exports, replay, the building's forms, a lost contact's acknowledgement, log-out) and
//! fails on any uncaught script error.
//! Screenshots go to `target/dashboard-screenshots/`. The frame rate with a large incident
//! is measured by `cargo bench -p strider-server --bench dashboard`, not here.
//!
//! Skips (loudly) when `/usr/bin/chromium` or `/usr/bin/chromedriver` is missing.

use crate::browser::{browser, browser_with, start_driver, tools_present};

use crate::common::{STEP, TestServer, stride};
use fantoccini::{Client, Locator};
use futures_util::FutureExt;
use serde_json::{Value, json};
use std::f64::consts::PI;
use std::panic::AssertUnwindSafe;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use strider_server::Timings;
use tokio::task::JoinHandle;

const RESPONDERS: [&str; 3] = ["ana", "bo", "cy"];

/// A real server with short timings and an agent token for each of [`RESPONDERS`].
async fn server() -> TestServer {
    TestServer::for_responders(&RESPONDERS, |config| {
        config.timings = Timings {
            stale: Duration::from_secs(2),
            lost: Duration::from_secs(6),
            pre_alert: Duration::from_secs(2),
            alarm: Duration::from_secs(4),
            tick: Duration::from_millis(100),
            ping: Duration::from_secs(2),
        };
    })
    .await
}

/// A replay agent's switches: walking (strides) and connected (heartbeats at least).
#[derive(Clone)]
struct AgentSwitch {
    walking: Arc<AtomicBool>,
    connected: Arc<AtomicBool>,
    /// Ends the walk as a real agent does at the end of its input: closes the session.
    sign_off: Arc<AtomicBool>,
    /// Restarts the agent: it opens a new session (without an entrance) and walks on.
    restart: Arc<AtomicBool>,
    /// Its strides are crawls.
    crawling: Arc<AtomicBool>,
}

impl AgentSwitch {
    fn new() -> Self {
        Self {
            walking: Arc::new(AtomicBool::new(true)),
            connected: Arc::new(AtomicBool::new(true)),
            sign_off: Arc::new(AtomicBool::new(false)),
            restart: Arc::new(AtomicBool::new(false)),
            crawling: Arc::new(AtomicBool::new(false)),
        }
    }
}

/// Posts one stride every 250 ms while walking (turning by `turn_rad` every `leg`
/// strides), an empty heartbeat batch while standing, nothing once disconnected (a killed
/// agent, or a dead battery: no close); once told to sign off it closes its session with
/// reason `done` and stops.
fn replay_agent(
    base: String,
    token: String,
    name: String,
    turn_rad: f64,
    leg: u64,
    switch: AgentSwitch,
) -> JoinHandle<()> {
    tokio::spawn(async move {
        let http = reqwest::Client::builder().timeout(STEP).build().unwrap();
        let open = || async {
            let created: Value = http
                .post(format!("{base}/api/v1/sessions"))
                .bearer_auth(&token)
                .json(&json!({ "responder": name, "agent_started_ms": 1, "north": "true" }))
                .send()
                .await
                .expect("session")
                .json()
                .await
                .expect("json");
            created["session_id"].as_i64().expect("session id")
        };
        let mut id = open().await;
        let mut url = format!("{base}/api/v1/sessions/{id}/strides");
        let (mut seq, mut heading) = (0u64, 0.0f64);
        loop {
            tokio::time::sleep(Duration::from_millis(250)).await;
            if !switch.connected.load(Ordering::Relaxed) {
                continue;
            }
            if switch.restart.swap(false, Ordering::Relaxed) {
                id = open().await;
                url = format!("{base}/api/v1/sessions/{id}/strides");
                seq = 0;
            }
            if switch.sign_off.load(Ordering::Relaxed) {
                let closed = http
                    .post(format!("{base}/api/v1/sessions/{id}/close"))
                    .bearer_auth(&token)
                    .json(&json!({ "reason": "done" }))
                    .send()
                    .await
                    .expect("close");
                assert!(closed.status().is_success(), "close: {}", closed.status());
                return;
            }
            let mut batch = Vec::new();
            if switch.walking.load(Ordering::Relaxed) {
                seq += 1;
                if seq.is_multiple_of(leg) {
                    heading = (heading + turn_rad + PI).rem_euclid(2.0 * PI) - PI;
                }
                let mut s = stride(seq);
                s.dn_m = 0.7 * heading.cos();
                s.de_m = 0.7 * heading.sin();
                s.du_m = 0.0;
                s.heading_rad = heading;
                if switch.crawling.load(Ordering::Relaxed) {
                    s.gait = Some(strider_protocol::Gait::Crawl);
                    s.dn_m *= 0.4;
                    s.de_m *= 0.4;
                }
                batch.push(s);
            }
            let _ = http
                .post(&url)
                .bearer_auth(&token)
                .json(&json!({ "strides": batch }))
                .send()
                .await;
        }
    })
}

fn screenshot_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target"));
    let dir = target.join("dashboard-screenshots");
    std::fs::create_dir_all(&dir).expect("screenshot dir");
    dir
}

async fn shot(c: &Client, name: &str) {
    let png = c.screenshot().await.expect("screenshot");
    let path = screenshot_dir().join(format!("{name}.png"));
    std::fs::write(&path, png).expect("write screenshot");
    eprintln!("screenshot: {}", path.display());
}

async fn state(c: &Client) -> Value {
    c.execute(
        "return window.__strider ? window.__strider.state() : null;",
        vec![],
    )
    .await
    .expect("state")
}

fn responder<'a>(s: &'a Value, name: &str) -> &'a Value {
    s["responders"]
        .as_array()
        .and_then(|a| a.iter().find(|r| r["name"] == name))
        .unwrap_or(&Value::Null)
}

/// Polls the page state until `pred` holds (at most `limit`).
async fn until(c: &Client, what: &str, limit: Duration, pred: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + limit;
    loop {
        let s = state(c).await;
        if pred(&s) {
            return s;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}; page state: {s:#}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Logs in on the page's form with the commander token.
async fn log_in(c: &Client, srv: &TestServer) {
    c.find(Locator::Id("token"))
        .await
        .expect("login form")
        .send_keys(&srv.commander)
        .await
        .expect("type the token");
    click(c, "login-button").await;
}

/// Clicks the element `id`. The dashboard keeps its controls in place while the live
/// feed goes on, so the element found is the one clicked (a stale element is a failure: a
/// commander's click would be lost the same way).
async fn click(c: &Client, id: &str) {
    c.find(Locator::Id(id))
        .await
        .unwrap_or_else(|e| panic!("#{id}: {e}"))
        .click()
        .await
        .unwrap_or_else(|e| panic!("click #{id}: {e}"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn commanders_see_responders_move_stop_alarm_and_replay_in_a_real_browser() {
    if !tools_present() {
        return;
    }
    let srv = server().await;
    let tmp = tempfile::tempdir().expect("tempdir");
    let driver = start_driver(&tmp.path().join("chromedriver.log")).await;
    let switches: Vec<AgentSwitch> = RESPONDERS.iter().map(|_| AgentSwitch::new()).collect();
    let legs = [(std::f64::consts::FRAC_PI_2, 12), (-2.0, 9), (0.3, 1000)];
    let agents: Vec<JoinHandle<()>> = srv
        .agents
        .iter()
        .zip(&switches)
        .zip(legs)
        .map(|(((name, token), switch), (turn, leg))| {
            replay_agent(
                srv.base.clone(),
                token.clone(),
                name.clone(),
                turn,
                leg,
                switch.clone(),
            )
        })
        .collect();
    // a few seconds of history before the commander logs in, for the replay
    tokio::time::sleep(Duration::from_secs(3)).await;
    let client = browser(&driver, &tmp.path().join("profile")).await;
    let outcome = AssertUnwindSafe(scenario(&client, &srv, &switches))
        .catch_unwind()
        .await;
    if outcome.is_err() {
        let _ = tokio::time::timeout(STEP, shot(&client, "failure")).await;
    }
    let _ = tokio::time::timeout(STEP, client.close()).await;
    drop(driver);
    for a in agents {
        a.abort();
    }
    srv.stop().await;
    if let Err(panic) = outcome {
        std::panic::resume_unwind(panic);
    }
}

async fn scenario(c: &Client, srv: &TestServer, switches: &[AgentSwitch]) {
    let long = Duration::from_secs(15);
    c.set_window_size(1400, 900).await.expect("window size");
    c.goto(&srv.base).await.expect("open the page");
    log_in(c, srv).await;

    // markers appear, with their trails, and the feed is live
    let first = until(c, "three responders with trails", long, |s| {
        s["connection"] == "on"
            && s["list"].as_array().map_or(0, Vec::len) == 3
            && RESPONDERS
                .iter()
                .all(|n| responder(s, n)["trail"].as_u64().unwrap_or(0) > 3)
    })
    .await;
    let items = c.find_all(Locator::Css("#list li")).await.expect("list");
    assert_eq!(items.len(), 3, "every responder is in the list");

    // positions move
    let (n0, e0) = (
        responder(&first, "ana")["north"].clone(),
        responder(&first, "ana")["east"].clone(),
    );
    until(c, "ana to move", long, |s| {
        let r = responder(s, "ana");
        r["north"] != n0 || r["east"] != e0
    })
    .await;
    c.execute("window.__strider.fitAll();", vec![])
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(600)).await;
    shot(c, "01-live").await;

    // cy stops but stays in contact: pre-alert, then alarm, banner and sound
    switches[2].walking.store(false, Ordering::Relaxed);
    let pre = until(c, "cy's pre-alert banner", long, |s| {
        responder(s, "cy")["motion"] == "pre-alert"
            && s["banner"] == true
            && s["bannerText"].as_str().unwrap_or("").contains("cy")
    })
    .await;
    assert!(
        pre["bannerText"]
            .as_str()
            .unwrap_or("")
            .contains("Pre-alert"),
        "{pre:#}"
    );
    shot(c, "02-pre-alert").await;
    let alarm = until(c, "cy's alarm", long, |s| {
        responder(s, "cy")["motion"] == "alarm"
            && s["sound"] == "alarm"
            && s["bannerText"].as_str().unwrap_or("").contains("ALARM")
    })
    .await;
    assert!(
        alarm["bannerText"].as_str().unwrap_or("").contains("ALARM"),
        "{alarm:#}"
    );
    until(c, "cy first in the list", long, |s| s["list"][0] == "cy").await;
    c.execute("window.__strider.fitAll();", vec![])
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(400)).await;
    shot(c, "03-alarm").await;
    click(c, "ack-cy").await;
    until(c, "the banner to clear", long, |s| {
        s["banner"] == false && responder(s, "cy")["acknowledged"] == true
    })
    .await;
    let beeps = state(c).await["beeps"].as_u64().unwrap_or(0);
    assert!(beeps > 0, "the alarm sounded");

    // fit-all brings every marker into view
    c.execute("window.__strider.setView(5000, -5000, 40);", vec![])
        .await
        .unwrap();
    let away = state(c).await;
    assert!(
        RESPONDERS
            .iter()
            .all(|n| responder(&away, n)["inView"] == false),
        "{away:#}"
    );
    click(c, "fit").await;
    until(c, "every marker in view after fit-all", long, |s| {
        RESPONDERS.iter().all(|n| responder(s, n)["inView"] == true)
    })
    .await;

    // replay: start from the beginning, pause, then play at 32x until it joins the live feed
    click(c, "play").await;
    until(c, "replay", long, |s| s["mode"] == "replay").await;
    click(c, "play").await;
    let paused = until(c, "a paused replay", long, |s| s["playing"] == false).await;
    assert_eq!(paused["mode"], "replay", "{paused:#}");
    tokio::time::sleep(Duration::from_millis(300)).await;
    shot(c, "04-replay-paused").await;
    let still = state(c).await;
    assert_eq!(
        still["displayTimeMs"], paused["displayTimeMs"],
        "paused means paused"
    );
    c.find(Locator::Id("speed"))
        .await
        .expect("speed")
        .select_by_value("32")
        .await
        .expect("32x");
    let from = paused["displayTimeMs"].as_f64().unwrap();
    let wall = Instant::now();
    click(c, "play").await;
    let back = until(c, "the 32x replay to catch up with live", long, |s| {
        s["mode"] == "live"
    })
    .await;
    let covered_ms = back["displayTimeMs"].as_f64().unwrap() - from;
    let rate = covered_ms / wall.elapsed().as_millis() as f64;
    println!("replay covered {covered_ms:.0} ms of the incident at {rate:.1}x wall time");
    assert!(
        covered_ms > 8000.0 && rate > 8.0,
        "32x replay: {covered_ms} ms at {rate}x"
    );

    // bo's agent dies without a word: stale, then lost contact, raised as an alarm with
    // its own banner and sound, until acknowledged
    switches[1].connected.store(false, Ordering::Relaxed);
    until(c, "bo stale", long, |s| {
        responder(s, "bo")["status"] == "stale"
    })
    .await;
    shot(c, "05-stale").await;
    let lost = until(c, "bo's lost-contact banner", long, |s| {
        let r = responder(s, "bo");
        r["status"] == "lost"
            && r["lostContact"] == true
            && s["sound"] == "lost-contact"
            && s["bannerText"]
                .as_str()
                .unwrap_or("")
                .contains("LOST CONTACT — bo")
    })
    .await;
    assert_eq!(responder(&lost, "bo")["motion"], "moving", "{lost:#}");
    // how long after the lost time the banner showed (same machine, same clock): printed;
    // the bound that matters is the hub's (raised on the first tick past the lost time)
    let (_, bo) = srv.get("/api/v1/responders/bo").await;
    let lost_at = bo["last_contact_ms"].as_f64().unwrap_or(0.0) + 6000.0;
    let shown = lost["alarmSeen"]["bo:lost-contact"]
        .as_f64()
        .expect("when the banner showed");
    println!(
        "lost-contact banner {:.0} ms after the lost time",
        shown - lost_at
    );
    assert!(shown - lost_at < 5000.0, "{shown} vs {lost_at}");
    let beeps = lost["beeps"].as_u64().unwrap_or(0);
    until(c, "the lost-contact sound", long, |s| {
        s["beeps"].as_u64().unwrap_or(0) > beeps
    })
    .await;
    // "seen N s ago" counts on by itself, once a second
    let seen = |s: &Value| -> u64 {
        let text = responder(s, "bo")["seenText"]
            .as_str()
            .unwrap_or("")
            .to_owned();
        let secs = text
            .strip_prefix("seen ")
            .and_then(|t| t.split(' ').next())
            .and_then(|n| n.parse().ok());
        secs.unwrap_or_else(|| panic!("no seconds in {text:?}"))
    };
    let first_seen = seen(&lost);
    until(c, "bo's 'seen ago' to count on", long, |s| {
        seen(s) >= first_seen + 2
    })
    .await;
    c.execute("window.__strider.fitAll();", vec![])
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    shot(c, "05b-lost-contact").await;
    click(c, "ack-contact-bo").await;
    until(c, "the lost-contact banner to clear", long, |s| {
        s["banner"] == false && responder(s, "bo")["lostContactAcknowledged"] == true
    })
    .await;

    // cy's agent ends its walk normally: signed off, no alarm at all
    switches[2].sign_off.store(true, Ordering::Relaxed);
    until(c, "cy signed off", long, |s| {
        responder(s, "cy")["status"] == "signed-off"
    })
    .await;
    // past the lost time (6 s here): a signed-off responder never becomes lost contact
    tokio::time::sleep(Duration::from_secs(7)).await;
    let after = state(c).await;
    let cy = responder(&after, "cy");
    assert_eq!(cy["status"], "signed-off", "{after:#}");
    assert_eq!(cy["lostContact"], false, "{after:#}");
    assert_eq!(after["banner"], false, "{after:#}");

    // the feed drops and resumes
    let before = state(c).await;
    c.execute("window.__strider.dropSocket();", vec![])
        .await
        .unwrap();
    let seq_before = responder(&before, "ana")["lastSeq"].as_u64().unwrap_or(0);
    until(c, "a resumed feed", long, |s| {
        s["connection"] == "on"
            && s["reconnects"].as_u64().unwrap_or(0) >= 1
            && responder(s, "ana")["lastSeq"].as_u64().unwrap_or(0) > seq_before + 2
    })
    .await;

    // anchoring ana 100 m further north moves her whole track
    let north = responder(&state(c).await, "ana")["north"].as_f64().unwrap();
    c.find(Locator::Css("#list li[data-name='ana']"))
        .await
        .expect("ana in the list")
        .click()
        .await
        .expect("select ana");
    let field = c.find(Locator::Id("a-north")).await.expect("north field");
    let deadline = Instant::now() + STEP;
    while !field.is_displayed().await.unwrap_or(false) {
        assert!(Instant::now() < deadline, "the anchor form did not show");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    field.clear().await.expect("clear");
    field.send_keys("100").await.expect("type");
    click(c, "a-set").await;
    until(c, "ana re-anchored", long, |s| {
        responder(s, "ana")["north"].as_f64().unwrap_or(0.0) > north + 90.0
    })
    .await;

    // export of one track
    click(c, "x-csv").await;
    let exported = until(c, "the CSV export", long, |s| {
        s["lastExport"]["name"] == "ana.csv"
    })
    .await;
    assert!(exported["lastExport"]["bytes"].as_u64().unwrap_or(0) > 100);
    shot(c, "06-anchored").await;
}

/// A real PNG of `w` x `h` pixels: a white sheet with a dark border and a corridor.
fn plan_png(w: u32, h: u32) -> Vec<u8> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().expect("header");
    let wall = |x: u32, y: u32| x < 6 || y < 6 || x >= w - 6 || y >= h - 6 || (y / 6 == h / 12);
    let data: Vec<u8> = (0..h)
        .flat_map(|y| (0..w).map(move |x| if wall(x, y) { 10 } else { 250 }))
        .collect();
    writer.write_image_data(&data).expect("data");
    writer.finish().expect("finish");
    out
}

async fn building(c: &Client) -> Value {
    c.execute("return window.__strider.building();", vec![])
        .await
        .expect("building")
}

async fn until_building(c: &Client, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + Duration::from_secs(15);
    loop {
        let b = building(c).await;
        if pred(&b) {
            return b;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}: {b:#}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Centres the view on building point (east, north) and clicks the plan there.
async fn click_plan_at(c: &Client, east: f64, north: f64) {
    c.execute(
        &format!("window.__strider.setView({east}, {north}, 8);"),
        vec![],
    )
    .await
    .expect("view");
    tokio::time::sleep(Duration::from_millis(100)).await;
    click(c, "plan").await;
}

async fn fill(c: &Client, id: &str, value: &str) {
    let field = c
        .find(Locator::Id(id))
        .await
        .unwrap_or_else(|e| panic!("#{id}: {e}"));
    field.clear().await.expect("clear");
    field.send_keys(value).await.expect("type");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn commanders_place_a_floor_plan_and_responders_start_at_its_entrance() {
    if !tools_present() {
        return;
    }
    let srv = server().await;
    let tmp = tempfile::tempdir().expect("tempdir");
    let driver = start_driver(&tmp.path().join("chromedriver.log")).await;
    let switch = AgentSwitch::new();
    let (name, token) = srv.agents[0].clone();
    let agent = replay_agent(
        srv.base.clone(),
        token,
        name,
        std::f64::consts::FRAC_PI_2,
        10,
        switch.clone(),
    );
    let plan = tmp.path().join("first-floor.png");
    std::fs::write(&plan, plan_png(400, 300)).expect("plan file");
    let client = browser(&driver, &tmp.path().join("profile")).await;
    let outcome = AssertUnwindSafe(building_scenario(&client, &srv, &switch, &plan))
        .catch_unwind()
        .await;
    if outcome.is_err() {
        let _ = tokio::time::timeout(STEP, shot(&client, "failure-building")).await;
    }
    let _ = tokio::time::timeout(STEP, client.close()).await;
    drop(driver);
    agent.abort();
    srv.stop().await;
    if let Err(panic) = outcome {
        std::panic::resume_unwind(panic);
    }
}

async fn building_scenario(
    c: &Client,
    srv: &TestServer,
    switch: &AgentSwitch,
    plan: &std::path::Path,
) {
    let long = Duration::from_secs(15);
    c.set_window_size(1400, 900).await.expect("window size");
    c.goto(&srv.base).await.expect("open the page");
    fill(c, "token", &srv.commander).await;
    click(c, "login-button").await;
    until(c, "ana on the list", long, |s| {
        responder(s, "ana")["trail"].as_u64().unwrap_or(0) > 3
    })
    .await;

    // upload the plan of storey 1
    click(c, "building-toggle").await;
    fill(c, "b-floor", "1").await;
    fill(c, "b-name", "first floor").await;
    c.find(Locator::Id("b-file"))
        .await
        .expect("file field")
        .send_keys(&plan.display().to_string())
        .await
        .expect("choose the file");
    click(c, "b-send").await;
    let b = until_building(c, "the plan to load", |b| {
        b["plans"]
            .as_array()
            .is_some_and(|p| p.iter().any(|p| p["floor"] == 1 && p["loaded"] == true))
    })
    .await;
    assert_eq!(b["shownStorey"], 1, "the uploaded storey is shown: {b:#}");

    // place it by two points: its top-left corner (pixel 0, 0, at building 0, 0 as
    // uploaded) is at building (10, 30), its top-right (pixel 400, 0, at 20, 0) at (30, 30)
    click(c, "b-two").await;
    click_plan_at(c, 0.0, 0.0).await;
    click_plan_at(c, 20.0, 0.0).await;
    fill(c, "p1-e", "10").await;
    fill(c, "p1-n", "30").await;
    fill(c, "p2-e", "30").await;
    fill(c, "p2-n", "30").await;
    click(c, "two-apply").await;
    let b = until_building(c, "the placed plan", |b| {
        let p = &b["plans"][0]["placement"];
        (p["origin_east_m"].as_f64().unwrap_or(0.0) - 10.0).abs() < 0.2
            && (p["origin_north_m"].as_f64().unwrap_or(0.0) - 30.0).abs() < 0.2
    })
    .await;
    let p = &b["plans"][0]["placement"];
    assert!(
        (p["scale_m_per_px"].as_f64().unwrap_or(0.0) - 0.05).abs() < 0.001,
        "{b:#}"
    );
    assert!(
        p["rotation_deg"].as_f64().unwrap_or(9.0).abs() < 0.5,
        "{b:#}"
    );
    // the plan's far corner (pixel 400, 300) is at (30, 15)
    let far = &b["plans"][0]["corners"][2];
    assert!(
        (far[0].as_f64().unwrap_or(0.0) - 30.0).abs() < 0.3
            && (far[1].as_f64().unwrap_or(0.0) - 15.0).abs() < 0.3,
        "{b:#}"
    );

    // an entrance picked on the plan
    fill(c, "e-name", "Door A").await;
    fill(c, "e-heading", "0").await;
    click(c, "e-pick").await;
    click_plan_at(c, 12.0, 25.0).await;
    click(c, "e-add").await;
    until_building(c, "the entrance", |b| b["entrances"][0] == "Door A").await;
    let (_, stored) = srv.get("/api/v1/building").await;
    let door = &stored["entrances"][0];
    assert!(
        (door["north_m"].as_f64().unwrap_or(0.0) - 25.0).abs() < 0.2,
        "{stored:#}"
    );
    assert_eq!(door["floor"], 1, "picked on storey 1's plan: {stored:#}");

    // ana starts at it: her whole track moves there, on storey 1
    c.find(Locator::Css("#list li[data-name='ana']"))
        .await
        .expect("ana")
        .click()
        .await
        .expect("select ana");
    // the list of entrances is drawn again when the building changes: retry until it holds
    // Door A and the choice sticks
    let deadline = Instant::now() + long;
    loop {
        if let Ok(select) = c.find(Locator::Id("a-entrance")).await
            && select.select_by_value("Door A").await.is_ok()
            && select.prop("value").await.ok().flatten().as_deref() == Some("Door A")
        {
            break;
        }
        assert!(Instant::now() < deadline, "Door A never became a choice");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    click(c, "a-at-entrance").await;
    let s = until(c, "ana at Door A", long, |s| {
        responder(s, "ana")["floor"] == 1
    })
    .await;
    let session = responder(&s, "ana")["session"].as_i64().expect("session");
    let (_, anchor) = srv.get(&format!("/api/v1/sessions/{session}/anchor")).await;
    assert!(
        (anchor["north_m"].as_f64().unwrap_or(0.0) - 25.0).abs() < 0.2 && anchor["floor"] == 1,
        "{anchor}"
    );
    c.execute("window.__strider.fitAll();", vec![])
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    shot(c, "08-floor-plan").await;

    // her agent restarts: the new session goes on from where she was, the trail stays
    let before = responder(&state(c).await, "ana")["trail"]
        .as_u64()
        .unwrap_or(0);
    switch.restart.store(true, Ordering::Relaxed);
    let s = until(c, "ana's next session", long, |s| {
        let r = responder(s, "ana");
        r["session"].as_i64().unwrap_or(session) != session
            && r["trail"].as_u64().unwrap_or(0) > before + 2
    })
    .await;
    assert_eq!(responder(&s, "ana")["floor"], 1, "{s:#}");

    // she crawls: the trail shows crawl marks
    switch.crawling.store(true, Ordering::Relaxed);
    tokio::time::sleep(Duration::from_secs(2)).await;
    let north = responder(&state(c).await, "ana")["north"]
        .as_f64()
        .unwrap_or(0.0);
    let east = responder(&state(c).await, "ana")["east"]
        .as_f64()
        .unwrap_or(0.0);
    c.execute(
        &format!("window.__strider.setView({east}, {north}, 30);"),
        vec![],
    )
    .await
    .unwrap();
    let s = until(c, "crawl marks", long, |s| {
        s["crawlMarks"].as_u64().unwrap_or(0) > 0
    })
    .await;
    assert!(s["crawlMarks"].as_u64().unwrap_or(0) > 0);
    shot(c, "09-crawl").await;

    // a phone: nothing runs off the side, the list is there
    c.set_window_size(360, 740).await.expect("phone size");
    until_building(c, "no sideways scrolling at 360 px", |b| {
        b["overflowX"].as_i64().unwrap_or(1) <= 0
    })
    .await;
    let li = c
        .find(Locator::Css("#list li[data-name='ana']"))
        .await
        .expect("ana");
    assert!(
        li.is_displayed().await.unwrap_or(false),
        "the list shows at 360 px"
    );
    shot(c, "10-phone").await;
    c.set_window_size(2560, 1440).await.expect("wall size");
    until_building(c, "no sideways scrolling on a wall screen", |b| {
        b["overflowX"].as_i64().unwrap_or(1) <= 0
    })
    .await;
}

/// The text of element `id` as shown, or its value for a form field.
async fn text_of(c: &Client, id: &str) -> String {
    c.execute(
        "const el = document.getElementById(arguments[0]); \
         return el ? ('value' in el && el.tagName !== 'BUTTON' ? el.value : el.textContent) : null;",
        vec![json!(id)],
    )
    .await
    .expect("text")
    .as_str()
    .unwrap_or("")
    .to_owned()
}

/// Waits until element `id` says something containing `what`.
async fn until_text(c: &Client, id: &str, what: &str) -> String {
    let deadline = Instant::now() + Duration::from_secs(15);
    loop {
        let text = text_of(c, id).await;
        if text.contains(what) {
            return text;
        }
        assert!(
            Instant::now() < deadline,
            "#{id} never said {what:?}; it says {text:?}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The scale of the view (CSS px per metre) and its centre (east, north, m).
async fn view_of(c: &Client) -> (f64, f64, f64) {
    let v = state(c).await["view"].clone();
    let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    (f("scale"), f("e"), f("n"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_control_of_the_page_does_its_part_without_a_script_error() {
    if !tools_present() {
        return;
    }
    let srv = server().await;
    let tmp = tempfile::tempdir().expect("tempdir");
    let driver = start_driver(&tmp.path().join("chromedriver.log")).await;
    let switch = AgentSwitch::new();
    let (name, token) = srv.agents[0].clone();
    let agent = replay_agent(srv.base.clone(), token, name, 0.3, 8, switch.clone());
    let client = browser(&driver, &tmp.path().join("profile")).await;
    let outcome = AssertUnwindSafe(controls_scenario(&client, &srv, &switch))
        .catch_unwind()
        .await;
    if outcome.is_err() {
        let _ = tokio::time::timeout(STEP, shot(&client, "failure-controls")).await;
    }
    let _ = tokio::time::timeout(STEP, client.close()).await;
    drop(driver);
    agent.abort();
    srv.stop().await;
    if let Err(panic) = outcome {
        std::panic::resume_unwind(panic);
    }
}

async fn controls_scenario(c: &Client, srv: &TestServer, switch: &AgentSwitch) {
    use fantoccini::actions::{
        InputSource, MOUSE_BUTTON_LEFT, MouseActions, PointerAction, WheelAction, WheelActions,
    };
    let long = Duration::from_secs(15);
    c.set_window_size(1400, 900).await.expect("window size");
    c.goto(&srv.base).await.expect("open the page");
    // every uncaught error and unhandled rejection of the page from here on
    c.execute(
        "window.__errors = []; \
         addEventListener('error', (e) => window.__errors.push(String(e.message))); \
         addEventListener('unhandledrejection', (e) => window.__errors.push(String(e.reason)));",
        vec![],
    )
    .await
    .expect("error trap");
    fill(c, "token", &srv.commander).await;
    click(c, "login-button").await;
    until(c, "ana with a trail", long, |s| {
        s["connection"] == "on" && responder(s, "ana")["trail"].as_u64().unwrap_or(0) > 3
    })
    .await;
    tokio::time::sleep(Duration::from_millis(500)).await; // the first fit-all is done

    // zoom by the buttons, by the wheel, and pan by a drag
    let (s0, _, _) = view_of(c).await;
    click(c, "zoom-in").await;
    let (s1, _, _) = view_of(c).await;
    assert!((s1 / s0 - 1.5).abs() < 1e-9, "zoom in: {s0} -> {s1}");
    click(c, "zoom-out").await;
    let (s2, e2, n2) = view_of(c).await;
    assert!((s2 - s0).abs() < 1e-9, "zoom out: {s0} -> {s2}");
    let centre = c
        .execute(
            "const r = document.getElementById('plan').getBoundingClientRect(); \
             return [Math.round(r.left + r.width / 2), Math.round(r.top + r.height / 2)];",
            vec![],
        )
        .await
        .expect("the plan's centre");
    let (cx, cy) = (
        centre[0].as_i64().unwrap_or(0),
        centre[1].as_i64().unwrap_or(0),
    );
    let mut wheel = WheelActions::new("wheel".into());
    wheel.push(WheelAction::Scroll {
        duration: None,
        x: cx,
        y: cy,
        delta_x: 0,
        delta_y: -200,
    });
    c.perform_actions(wheel).await.expect("wheel");
    let (s3, _, _) = view_of(c).await;
    assert!(s3 > s2 * 1.1, "the wheel zooms in: {s2} -> {s3}");
    let plan = c.find(Locator::Id("plan")).await.expect("the plan");
    let drag = MouseActions::new("mouse".into())
        .then(PointerAction::MoveToElement {
            element: plan.clone(),
            duration: None,
            x: 0.0,
            y: 0.0,
        })
        .then(PointerAction::Down {
            button: MOUSE_BUTTON_LEFT,
        })
        .then(PointerAction::MoveBy {
            duration: Some(Duration::from_millis(200)),
            x: 120.0,
            y: 0.0,
        })
        .then(PointerAction::Up {
            button: MOUSE_BUTTON_LEFT,
        });
    c.perform_actions(drag).await.expect("drag");
    c.release_actions().await.expect("release");
    let (s4, e4, n4) = view_of(c).await;
    let moved = (e2 - e4) * s4;
    assert!(
        (moved - 120.0).abs() < 3.0 && ((n4 - n2) * s4).abs() < 3.0,
        "a drag of 120 px east moves the view {moved} px west (from {e2}, {n2} to {e4}, {n4})"
    );
    click(c, "fit").await;
    until(c, "ana in view after fit-all", long, |s| {
        responder(s, "ana")["inView"] == true
    })
    .await;

    // the floor, hide-other and trail choices
    let floor = c.find(Locator::Id("floor")).await.expect("floor");
    floor.select_by_value("0").await.expect("floor 0");
    click(c, "hide-other").await;
    let trail = c.find(Locator::Id("trail")).await.expect("trail");
    trail.select_by_value("-1").await.expect("no trail");
    let s = state(c).await;
    assert_eq!(
        responder(&s, "ana")["shown"],
        true,
        "ana is on floor 0: {s:#}"
    );
    floor.select_by_value("all").await.expect("all floors");
    click(c, "hide-other").await;
    trail.select_by_value("900").await.expect("15 min");

    // sound off and on again
    click(c, "sound").await;
    until_text(c, "sound", "Sound off").await;
    click(c, "sound").await;
    until_text(c, "sound", "Sound on").await;

    // select and follow ana, stop following, pick a start point on the plan
    c.find(Locator::Css("#list li[data-name='ana']"))
        .await
        .expect("ana")
        .click()
        .await
        .expect("select ana");
    until(c, "ana followed", long, |s| s["follow"] == "ana").await;
    until_text(c, "detail-name", "ana").await;
    click(c, "unfollow").await;
    until(c, "nobody followed", long, |s| s["follow"].is_null()).await;
    click(c, "a-pick").await;
    assert!(
        c.find(Locator::Id("pick-hint"))
            .await
            .expect("hint")
            .is_displayed()
            .await
            .unwrap_or(false),
        "the pick says what to do"
    );
    let (_, _, north) = view_of(c).await;
    click(c, "plan").await;
    let picked: f64 = text_of(c, "a-north").await.parse().unwrap_or(f64::NAN);
    assert!(
        (picked - north).abs() < 0.2,
        "the plan's centre is picked: {picked} vs {north}"
    );
    click(c, "a-at-entrance").await;
    until_text(c, "a-msg", "choose an entrance").await;

    // every export
    for (button, file) in [
        ("export-csv", "strider-tracks.csv"),
        ("export-geojson", "strider-tracks.geojson"),
        ("x-geojson", "ana.geojson"),
    ] {
        click(c, button).await;
        until(c, file, long, |s| s["lastExport"]["name"] == file).await;
    }

    // replay: play, a speed, scrub to the start, back to live
    click(c, "play").await;
    until(c, "a replay", long, |s| s["mode"] == "replay").await;
    c.find(Locator::Id("speed"))
        .await
        .expect("speed")
        .select_by_value("4")
        .await
        .expect("4x");
    until_text(c, "clock", "replay 4×").await;
    c.execute(
        "const t = document.getElementById('timebar'); t.value = '0'; \
         t.dispatchEvent(new Event('input'));",
        vec![],
    )
    .await
    .expect("scrub");
    click(c, "live").await;
    until(c, "live again", long, |s| s["mode"] == "live").await;
    until_text(c, "clock", "live").await;

    // the building panel: each form answers
    click(c, "building-toggle").await;
    click(c, "b-two").await;
    until_text(c, "b-msg", "floor 0 has no plan to place").await;
    click(c, "b-place-set").await;
    until_text(c, "b-msg", "404").await;
    fill(c, "b-storey", "3.5").await;
    click(c, "b-save").await;
    until_text(c, "b-msg", "building saved").await;
    let (_, stored) = srv.get("/api/v1/building").await;
    assert_eq!(stored["storey_height_m"], 3.5, "{stored}");
    fill(c, "e-name", "Door B").await;
    click(c, "e-add").await;
    until_text(c, "b-msg", "entrance Door B added").await;
    until_building(c, "Door B", |b| b["entrances"][0] == "Door B").await;
    c.find(Locator::Css("#b-entrances li button"))
        .await
        .expect("Door B's remove button")
        .click()
        .await
        .expect("remove Door B");
    until_building(c, "no entrance", |b| {
        b["entrances"].as_array().is_some_and(Vec::is_empty)
    })
    .await;

    // a lost contact's line counts its seconds in place: its button stays the element a
    // commander (or a test) found and clicks
    switch.connected.store(false, Ordering::Relaxed);
    let lost = until(c, "ana's lost-contact banner", long, |s| {
        s["bannerText"]
            .as_str()
            .unwrap_or("")
            .contains("LOST CONTACT — ana")
    })
    .await;
    let button = c
        .find(Locator::Id("ack-contact-ana"))
        .await
        .expect("the acknowledge button");
    let said = lost["bannerText"].clone();
    until(c, "the seconds to tick on", long, |s| {
        s["bannerText"] != said && responder(s, "ana")["lostContact"] == true
    })
    .await;
    button
        .click()
        .await
        .expect("the same button, still on the page");
    until(c, "the lost contact acknowledged", long, |s| {
        s["banner"] == false && responder(s, "ana")["lostContactAcknowledged"] == true
    })
    .await;

    let errors = c
        .execute("return window.__errors;", vec![])
        .await
        .expect("errors");
    assert_eq!(errors, json!([]), "the page threw");

    // log out: the login again, and the token forgotten
    click(c, "logout").await;
    let deadline = Instant::now() + long;
    loop {
        let login = c
            .execute(
                "const l = document.getElementById('login'); \
                 return !!l && !l.hidden && sessionStorage.getItem('strider.token') === null \
                   && document.getElementById('app').hidden;",
                vec![],
            )
            .await
            .unwrap_or(Value::Null);
        if login == true {
            break;
        }
        assert!(Instant::now() < deadline, "the login did not come back");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The page over HTTPS, its live feed over WSS: the browser trusts the server's key by its
/// hash alone (Chromium's `--ignore-certificate-errors-spki-list`), logs in, and sees a
/// responder's strides arrive live.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_and_its_live_feed_work_over_https() {
    if !tools_present() {
        return;
    }
    let (srv, made, _) = TestServer::over_tls().await;
    assert!(srv.base.starts_with("https://"), "{}", srv.base);
    let spki = spki_sha256_base64(&made.key_pem);
    let tmp = tempfile::tempdir().expect("tempdir");
    let driver = start_driver(&tmp.path().join("chromedriver.log")).await;
    let c = browser_with(
        &driver,
        &tmp.path().join("profile"),
        &[&format!("--ignore-certificate-errors-spki-list={spki}")],
    )
    .await;
    let outcome = AssertUnwindSafe(async {
        let id = srv.session("ana").await;
        let (status, body) = srv.ingest("ana", id, &[stride(1), stride(2)]).await;
        assert!(status.is_success(), "{body}");
        c.goto(&srv.base).await.expect("open the page over https");
        log_in(&c, &srv).await;
        until(&c, "the feed on over wss, with ana", STEP, |s| {
            s["connection"] == "on" && responder(s, "ana")["trail"].as_u64().is_some()
        })
        .await;
        // strides posted now arrive through the live feed
        let more: Vec<_> = (3..=12).map(stride).collect();
        let (status, body) = srv.ingest("ana", id, &more).await;
        assert!(status.is_success(), "{body}");
        until(&c, "ana's new strides, live", STEP, |s| {
            responder(s, "ana")["trail"].as_u64().unwrap_or(0) >= 10
        })
        .await;
        let url = c.current_url().await.expect("url");
        assert_eq!(url.scheme(), "https");
    })
    .catch_unwind()
    .await;
    if outcome.is_err() {
        let _ = tokio::time::timeout(STEP, shot(&c, "tls-failure")).await;
    }
    let _ = tokio::time::timeout(STEP, c.close()).await;
    drop(driver);
    srv.stop().await;
    if let Err(panic) = outcome {
        std::panic::resume_unwind(panic);
    }
}

/// The base64 SHA-256 of the public key of the PEM private key `key_pem`, as Chromium's
/// `--ignore-certificate-errors-spki-list` takes it.
fn spki_sha256_base64(key_pem: &str) -> String {
    use sha2::Digest;
    let key = rcgen::KeyPair::from_pem(key_pem).expect("a key");
    let digest = sha2::Sha256::digest(rcgen::PublicKeyData::subject_public_key_info(&key));
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in digest.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[((n >> (18 - 6 * k)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}
