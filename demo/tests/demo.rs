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
fn a_source_that_cannot_be_walked_is_refused_before_the_demo_starts() {
    let dir = tempfile::tempdir().expect("tempdir");
    let broken = dir.path().join("broken.csv");
    std::fs::write(&broken, "t_s,ax,ay,az,gx,gy,gz\n0,1,2\n").expect("write");
    let still = dir.path().join("still.csv");
    let mut text = String::from("t_s,ax,ay,az,gx,gy,gz\n");
    for i in 0..2000 {
        text.push_str(&format!("{},0,0,9.8,0.001,0,0\n", f64::from(i) * 0.005));
    }
    std::fs::write(&still, text).expect("write");
    for (source, reason) in [
        (&broken, "line 2: expected 7 fields, found 3"),
        (&still, "stands still for all of its 10.0 s"),
        (&dir.path().join("none.csv"), "cannot open it"),
    ] {
        let o = Command::new(BIN)
            .args(["--listen", "127.0.0.1:0", "--source"])
            .arg(source)
            .output()
            .expect("run");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(
            err.contains(&format!(
                "strider-demo: error: --source {}",
                source.display()
            )) && err.contains(reason),
            "{reason:?} not in {err}"
        );
        assert!(
            o.stdout.is_empty(),
            "nothing started: {}",
            String::from_utf8_lossy(&o.stdout)
        );
    }
}

#[test]
fn the_demo_takes_speed_max_and_its_agents_lines_name_their_responder() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut child = Command::new(BIN)
        .args([
            "--listen",
            "127.0.0.1:0",
            "--agents",
            "2",
            "--speed",
            "max",
            "--db",
        ])
        .arg(dir.path().join("demo.db"))
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let stderr = child.stderr.take().expect("stderr");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { return };
            let _ = tx.send(line);
        }
    });
    let mut demo = Demo(child);
    // at full speed both agents finish walks within seconds: lines of both, each named
    let mut named = std::collections::BTreeSet::new();
    let until = Instant::now() + Duration::from_secs(60);
    while named.len() < 2 {
        assert!(
            Instant::now() < until,
            "lines of both agents in time: {named:?}"
        );
        let Ok(line) = rx.recv_timeout(Duration::from_secs(1)) else {
            continue;
        };
        // the agents' own lines (upload, outbox) carry their span
        if line.contains("strider_agent::") {
            let name = line
                .split("agent{responder=")
                .nth(1)
                .and_then(|r| r.split('}').next())
                .unwrap_or_else(|| panic!("an agent's line without its responder: {line}"));
            named.insert(name.to_owned());
        }
    }
    assert_eq!(named, ["ana", "ben"].map(str::to_owned).into(), "{named:?}");
    let _ = demo.0.kill();
    let _ = demo.0.wait();
}

#[test]
fn the_line_parses() {
    assert_eq!(
        parse_line("dashboard: http://127.0.0.1:8080/  commander token: abc"),
        Some(("http://127.0.0.1:8080/".into(), "abc".into()))
    );
    assert_eq!(parse_line("agent ana: walking"), None);
}
