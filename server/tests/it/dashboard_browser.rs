//! The dashboard in a real browser: headless Chromium driven through ChromeDriver, against
//! a real server on 127.0.0.1 with short status and PASS timings and three replay agents
//! (in-process tasks posting strides over HTTP). Markers appear and move, a responder that
//! stops raises the pre-alert then the alarm, acknowledging clears it, fit-all, replay at
//! 32x, stale, lost contact (banner, sound, acknowledgement) for an agent that dies and
//! signed off for one that ends its walk, reconnect, anchoring and export work.
//! Screenshots go to `target/dashboard-screenshots/`. The frame rate with a large incident
//! is measured by `cargo bench -p strider-server --bench dashboard`, not here.
//!
//! Skips (loudly) when `/usr/bin/chromium` or `/usr/bin/chromedriver` is missing.

use crate::browser::{browser, start_driver, tools_present};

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

/// Clicks the element `id`. The dashboard redraws its lists as the live feed goes on, so
/// the element found may be replaced before the click reaches it: then it is found again,
/// as a user's second click would.
async fn click(c: &Client, id: &str) {
    for _ in 0..20 {
        let element = c
            .find(Locator::Id(id))
            .await
            .unwrap_or_else(|e| panic!("#{id}: {e}"));
        match element.click().await {
            Ok(()) => return,
            Err(e) if e.is_stale_element_reference() => continue,
            Err(e) => panic!("click #{id}: {e}"),
        }
    }
    panic!("click #{id}: replaced before every one of 20 clicks");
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
    c.find(Locator::Id("token"))
        .await
        .expect("login form")
        .send_keys(&srv.commander)
        .await
        .expect("type the token");
    click(c, "login-button").await;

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
