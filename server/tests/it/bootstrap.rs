//! The real binary: `STRIDER_BOOTSTRAP_TOKENS` makes known tokens work, bad ones stop the
//! start with a reason, and `healthcheck` exits 0 on a healthy server and 1 otherwise.

use crate::common::{db_arg, fresh_backend};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_strider-server");
const COMMANDER: &str = "4e1b9c7d2a8f6e3b0c5d9a1f7e2b4c86";
const ANA: &str = "Zq3Lw8Xk1Vn6Tp9Rb2Mc5Hf";

struct Running(Child);

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[tokio::test]
async fn bootstrap_tokens_work_and_the_healthcheck_sees_the_server() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut child = Command::new(BIN)
        .args(["--listen", "127.0.0.1:0", "--db"])
        .arg(db_arg(&fresh_backend(dir.path())))
        .env(
            "STRIDER_BOOTSTRAP_TOKENS",
            format!("commander:{COMMANDER}, agent:ana:{ANA}"),
        )
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    let stdout = child.stdout.take().expect("stdout");
    let server = Running(child);
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(stdout).read_line(&mut line);
        let _ = tx.send(line);
    });
    let line = rx
        .recv_timeout(Duration::from_secs(20))
        .expect("address line");
    let base = line
        .trim()
        .strip_prefix("listening on ")
        .expect("listening on")
        .to_owned();

    let http = reqwest::Client::new();
    let get = |token: &'static str| {
        http.get(format!("{base}/api/v1/responders"))
            .bearer_auth(token)
            .send()
    };
    assert_eq!(get(COMMANDER).await.expect("request").status(), 200);
    assert_eq!(
        get("not-a-token-at-all-000")
            .await
            .expect("request")
            .status(),
        401
    );
    // the agent token opens a session for ana, which the commander then sees
    let opened = http
        .post(format!("{base}/api/v1/sessions"))
        .bearer_auth(ANA)
        .json(&strider_protocol::CreateSession {
            responder: "ana".parse().expect("a name"),
            agent_started_ms: 1,
            north: strider_protocol::NorthReference::InitialHeading,
            client_session: None,
            entrance: None,
        })
        .send()
        .await
        .expect("request");
    assert!(
        opened.status().is_success(),
        "the agent token is accepted: {}",
        opened.status()
    );
    let body: serde_json::Value = get(COMMANDER)
        .await
        .expect("request")
        .json()
        .await
        .expect("json");
    assert!(
        body.to_string().contains("\"ana\""),
        "ana is listed: {body}"
    );

    let ok = Command::new(BIN)
        .args(["healthcheck", "--url", &format!("{base}/healthz")])
        .output()
        .expect("healthcheck");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let missing = Command::new(BIN)
        .args(["healthcheck", "--url", &format!("{base}/no-such-route")])
        .output()
        .expect("healthcheck");
    assert_eq!(missing.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("expected 200"));
    drop(server);
    let down = Command::new(BIN)
        .args([
            "healthcheck",
            "--url",
            &format!("{base}/healthz"),
            "--timeout-s",
            "1",
        ])
        .output()
        .expect("healthcheck");
    assert_eq!(down.status.code(), Some(1), "a stopped server is unhealthy");
}

#[test]
fn a_malformed_bootstrap_token_stops_the_start() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = Command::new(BIN)
        .args(["--listen", "127.0.0.1:0", "--db"])
        .arg(db_arg(&fresh_backend(dir.path())))
        .env("STRIDER_BOOTSTRAP_TOKENS", "agent:ana:short")
        .output()
        .expect("run");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("fewer than the 22 of 128 bits"), "{err}");
    // a long secret someone chose is refused too, saying how to make a random one
    let out = Command::new(BIN)
        .args(["--listen", "127.0.0.1:0", "--db"])
        .arg(db_arg(&fresh_backend(dir.path())))
        .env(
            "STRIDER_BOOTSTRAP_TOKENS",
            format!("commander:{COMMANDER},agent:ana:correct-horse-battery-staple"),
        )
        .output()
        .expect("run");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bootstrap token 2") && err.contains("openssl rand -hex 16"),
        "{err}"
    );
}
