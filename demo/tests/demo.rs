//! The real `strider-demo`: on port 0 it prints the dashboard URL and the commander
//! token, its agents' responders appear and move, and SIGTERM ends it with exit 0.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_strider-demo");

/// Kills the demo if the test fails before SIGTERM.
struct Demo(Child);

impl Drop for Demo {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// The `dashboard: URL  commander token: TOKEN` line, split.
fn parse_line(line: &str) -> Option<(String, String)> {
    let rest = line.trim().strip_prefix("dashboard: ")?;
    let (url, token) = rest.split_once("  commander token: ")?;
    Some((url.to_owned(), token.to_owned()))
}

/// (name, north, east) of every responder with a position.
async fn positions(http: &reqwest::Client, url: &str, token: &str) -> Vec<(String, f64, f64)> {
    let Ok(res) = http
        .get(format!("{url}api/v1/responders"))
        .bearer_auth(token)
        .send()
        .await
    else {
        return Vec::new();
    };
    assert_eq!(res.status(), 200, "the commander token reads responders");
    let body: serde_json::Value = res.json().await.expect("json");
    body.as_array()
        .expect("an array")
        .iter()
        .filter_map(|r| {
            let p = r.get("position")?;
            Some((
                r.get("name")?.as_str()?.to_owned(),
                p.get("north_m")?.as_f64()?,
                p.get("east_m")?.as_f64()?,
            ))
        })
        .collect()
}

#[tokio::test]
async fn the_demo_walks_three_responders_and_stops_on_sigterm() {
    let dir = tempfile::tempdir().expect("tempdir");
    let child = Command::new(BIN)
        .args([
            "--listen",
            "127.0.0.1:0",
            "--agents",
            "3",
            "--speed",
            "20",
            "--db",
        ])
        .arg(dir.path().join("demo.db"))
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    let mut demo = Demo(child);
    let stdout = demo.0.stdout.take().expect("stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { return };
            if let Some(found) = parse_line(&line) {
                let _ = tx.send(found);
            }
        }
    });
    let (url, token) = rx
        .recv_timeout(Duration::from_secs(30))
        .expect("the dashboard line in time");
    assert!(
        url.starts_with("http://127.0.0.1:") && url.ends_with('/'),
        "{url}"
    );
    assert!(!url.ends_with(":0/"), "the real port: {url}");
    assert!(token.len() >= 16, "{token}");

    let http = reqwest::Client::new();
    let page = http.get(&url).send().await.expect("the dashboard");
    assert_eq!(page.status(), 200);

    // three responders, each seen at two different positions
    let mut first: Vec<(String, f64, f64)> = Vec::new();
    let mut moved = std::collections::BTreeSet::new();
    let until = Instant::now() + Duration::from_secs(30);
    while moved.len() < 3 {
        assert!(
            Instant::now() < until,
            "3 responders moving in time; moved so far: {moved:?}, first seen: {first:?}"
        );
        for (name, n, e) in positions(&http, &url, &token).await {
            match first.iter().find(|(f, ..)| *f == name) {
                None => first.push((name, n, e)),
                Some((_, n0, e0)) if (n - n0).hypot(e - e0) > 0.5 => {
                    moved.insert(name);
                }
                Some(_) => {}
            }
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert_eq!(first.len(), 3, "exactly the 3 demo responders: {first:?}");

    let killed = Command::new("kill")
        .args(["-TERM", &demo.0.id().to_string()])
        .status()
        .expect("kill");
    assert!(killed.success());
    let until = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(status) = demo.0.try_wait().expect("wait") {
            break status;
        }
        assert!(Instant::now() < until, "the demo did not exit in time");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "exit 0 after SIGTERM: {status:?}");
}

#[test]
fn the_line_parses() {
    assert_eq!(
        parse_line("dashboard: http://127.0.0.1:8080/  commander token: abc"),
        Some(("http://127.0.0.1:8080/".into(), "abc".into()))
    );
    assert_eq!(parse_line("agent ana: walking"), None);
}
