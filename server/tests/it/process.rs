//! The real `strider-server` binary: token creation on the command line, the bound
//! address on stdout, SIGKILL after acknowledgements losing nothing, SIGTERM exiting 0.

use crate::common::*;
use serde_json::json;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_strider-server");

fn token(db: &str, args: &[&str]) -> String {
    let out = Command::new(BIN)
        .arg("--db")
        .arg(db)
        .args(["token", "create"])
        .args(args)
        .output()
        .expect("run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).expect("utf-8");
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 1, "the token alone on stdout: {stdout:?}");
    lines[0].to_owned()
}

/// Starts the binary on 127.0.0.1:0 and reads the port from its stdout.
fn spawn(db: &str) -> (Child, String) {
    let mut child = Command::new(BIN)
        .args(["--listen", "127.0.0.1:0", "--db"])
        .arg(db)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    let stdout = child.stdout.take().expect("stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(stdout).read_line(&mut line);
        let _ = tx.send(line);
    });
    let line = rx.recv_timeout(STEP).expect("the address line in time");
    let base = line
        .trim()
        .strip_prefix("listening on ")
        .expect("listening on http://…")
        .to_owned();
    assert!(base.starts_with("http://127.0.0.1:"), "{base}");
    (child, base)
}

fn wait(child: &mut Child) -> std::process::ExitStatus {
    let until = Instant::now() + STEP;
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            return status;
        }
        assert!(Instant::now() < until, "the server did not exit in time");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[tokio::test]
async fn every_acknowledged_stride_survives_sigkill() {
    let dir = tempfile::tempdir().unwrap();
    let db = db_arg(&fresh_backend(dir.path()));
    let agent = token(&db, &["--role", "agent", "--responder", "ana"]);
    let commander = token(&db, &["--role", "commander"]);
    let http = reqwest::Client::builder().timeout(STEP).build().unwrap();
    let (mut child, base) = spawn(&db);
    let r = http.get(format!("{base}/healthz")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let open = |k: usize| json!({ "responder": "ana", "agent_started_ms": 1, "north": "true", "client_session": format!("boot-{k}") });
    // four agents post batches of 10 as fast as acks come back; the server is killed mid-stream
    let mut uploaders = Vec::new();
    for k in 0..4 {
        let (http, base, agent, open) = (http.clone(), base.clone(), agent.clone(), open(k));
        uploaders.push(tokio::spawn(async move {
            let created: serde_json::Value = http
                .post(format!("{base}/api/v1/sessions"))
                .bearer_auth(&agent)
                .json(&open)
                .send()
                .await
                .unwrap()
                .json()
                .await
                .unwrap();
            let id = created["session_id"].as_i64().unwrap();
            let mut acked = 0u64;
            for batch in 0..10_000u64 {
                let body = json!({ "strides": strides(batch * 10 + 1, batch * 10 + 10) });
                let sent = http
                    .post(format!("{base}/api/v1/sessions/{id}/strides"))
                    .bearer_auth(&agent)
                    .json(&body)
                    .send()
                    .await;
                let Ok(r) = sent else { break };
                let Ok(ack) = r.json::<serde_json::Value>().await else {
                    break;
                };
                acked = ack["acked_through"].as_u64().unwrap();
            }
            (id, acked)
        }));
    }
    tokio::time::sleep(Duration::from_millis(600)).await;
    child.kill().expect("SIGKILL");
    let _ = child.wait();
    let mut sessions = Vec::new();
    for u in uploaders {
        sessions.push(
            tokio::time::timeout(STEP, u)
                .await
                .expect("uploaders notice the kill")
                .unwrap(),
        );
    }
    assert!(
        sessions.iter().all(|(_, acked)| *acked >= 10),
        "uploads were under way: {sessions:?}"
    );

    let (mut child, base) = spawn(&db);
    for (k, (id, acked)) in sessions.iter().enumerate() {
        let again: serde_json::Value = http
            .post(format!("{base}/api/v1/sessions"))
            .bearer_auth(&agent)
            .json(&open(k))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        assert_eq!(again["session_id"].as_i64(), Some(*id));
        let stored = again["acked_through"].as_u64().unwrap();
        assert!(
            stored >= *acked,
            "session {id}: acked {acked}, only {stored} survived"
        );
        let track: serde_json::Value = http
            .get(format!(
                "{base}/api/v1/responders/ana/track?session={id}&limit=10000"
            ))
            .bearer_auth(&commander)
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let seqs: Vec<u64> = track["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["seq"].as_u64().unwrap())
            .collect();
        assert_eq!(
            seqs,
            (1..=stored).collect::<Vec<_>>(),
            "whole batches only, none half"
        );
        assert_eq!(stored % 10, 0, "a batch is stored whole or not at all");
    }
    let list: serde_json::Value = http
        .get(format!("{base}/api/v1/responders"))
        .bearer_auth(&commander)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list[0]["name"], "ana", "the live state is rebuilt");

    // SIGTERM: graceful, exit 0
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    assert!(wait(&mut child).success(), "exit 0 after SIGTERM");
}

#[test]
fn an_agent_token_needs_a_responder() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(BIN)
        .arg("--db")
        .arg(dir.path().join("t.db"))
        .args(["token", "create", "--role", "agent"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(out.stdout.is_empty());
}

/// Starts the server with `args` (and a fresh `--db`) and expects it to stop at once,
/// failing; returns its stderr.
fn start_refused(args: &[&str]) -> String {
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(BIN)
        .arg("--db")
        .arg(dir.path().join("t.db"))
        .args(args)
        .env("STRIDER_LISTEN", "127.0.0.1:0")
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let until = Instant::now() + Duration::from_secs(5);
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait") {
            break status;
        }
        if Instant::now() > until {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{args:?}: the server started");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert!(!status.success(), "{args:?}");
    stderr
}

#[test]
fn a_request_timeout_that_is_not_a_positive_number_of_seconds_stops_the_start() {
    for value in ["0", "-1", "inf", "NaN"] {
        let stderr = start_refused(&[&format!("--request-timeout-s={value}")]);
        assert!(stderr.contains("--request-timeout-s"), "{value}: {stderr}");
    }
}

#[test]
fn plain_http_beyond_loopback_bad_connection_limits_and_unreadable_certificates_stop_the_start() {
    // checked before anything is bound: nothing listens on 0.0.0.0
    let stderr = start_refused(&["--listen", "0.0.0.0:0"]);
    assert!(
        stderr.contains("--allow-plain-http") && stderr.contains("--tls-cert"),
        "{stderr}"
    );
    for (args, says) in [
        (&["--header-timeout-s", "0"][..], "--header-timeout-s"),
        (&["--idle-timeout-s=-1"][..], "--idle-timeout-s"),
        (
            &["--max-connections", "1000000000000"][..],
            "descriptor limit",
        ),
        (
            &[
                "--tls-cert",
                "/nonexistent/cert.pem",
                "--tls-key",
                "/nonexistent/key.pem",
            ][..],
            "/nonexistent/cert.pem",
        ),
        (&["--tls-cert", "/nonexistent/cert.pem"][..], "--tls-key"),
    ] {
        let stderr = start_refused(args);
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
}

#[test]
fn the_connection_cap_stays_below_the_descriptor_limit() {
    // a hard limit of 600 descriptors: at most 344 connections
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    let run = |args: &str| {
        let script = format!(
            "ulimit -S -n 600 && ulimit -H -n 600 && exec \"$0\" --listen 127.0.0.1:0 --db \"$1\" {args}"
        );
        Command::new("sh")
            .args(["-c", &script, BIN])
            .arg(&db)
            .env("RUST_LOG", "info")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn")
    };
    let out = run("--max-connections 1000")
        .wait_with_output()
        .expect("wait");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("descriptor limit (600)") && stderr.contains("at most 344"),
        "{stderr}"
    );
    // without the flag the default shrinks to fit, and the server starts
    let mut child = run("");
    let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    std::io::BufRead::read_line(&mut stdout, &mut line).expect("the address line");
    assert!(line.starts_with("listening on http://127.0.0.1:"), "{line}");
    let _ = child.kill();
    let out = child.wait_with_output().expect("wait");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("max_connections=344"), "{stderr}");
}
