//! The end-to-end harness: real `strider-server` and `strider-agent` processes on
//! 127.0.0.1, a TCP proxy that can cut every connection or switch to a restarted server,
//! a live-feed subscriber, and the offline tracks to compare the server's with.
//!
//! The binaries are not built by this crate (Cargo gives `CARGO_BIN_EXE_*` only to the
//! package that owns them). Build them first, into the same target folder:
//!
//! ```text
//! cargo build -p strider-server -p strider-agent && cargo test -p strider-e2e
//! ```
//!
//! They are found next to the test executable: `target/debug/deps/e2e-…` → `target/debug/`.
//! Every child is started with `kill_on_drop`, so a failing or timed-out test leaves no
//! process behind.

pub mod postgres;

use futures_util::StreamExt;
use std::collections::{BTreeMap, BTreeSet};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::net::{TcpListener, TcpStream};
use tokio::process::{Child, Command};
use tokio::sync::watch;

/// The longest any single step (a process starting, a request) may take.
pub const STEP: Duration = Duration::from_secs(20);

/// Where the binaries are.
#[derive(Debug, Clone)]
pub struct Bins {
    /// `strider-server`.
    pub server: PathBuf,
    /// `strider-agent`.
    pub agent: PathBuf,
}

/// Finds the binaries next to the test executable, or panics saying how to build them.
pub fn bins() -> Bins {
    let exe = std::env::current_exe().expect("the test executable's path");
    let mut dir = exe.parent().expect("a folder").to_owned();
    if dir.ends_with("deps") {
        dir.pop();
    }
    let find = |name: &str| {
        let p = dir.join(name);
        assert!(
            p.exists(),
            "{} is missing: run `cargo build -p strider-server -p strider-agent` (same profile and target folder) before `cargo test -p strider-e2e`",
            p.display()
        );
        p
    };
    Bins {
        server: find("strider-server"),
        agent: find("strider-agent"),
    }
}

/// The recordings of `../shared/data`: every CSV with its `.json` description beside it.
/// Panics, saying where the folder should be, when it is missing, unless
/// `STRIDER_SKIP_REAL_DATA=1` says to skip: then `None`, said on the terminal.
pub fn recordings() -> Option<Vec<PathBuf>> {
    shared_recordings("data")
}

/// The recordings of `../shared/corpus` (hallway walks and runs, motion-capture trials),
/// as [`recordings`].
pub fn corpus() -> Option<Vec<PathBuf>> {
    shared_recordings("corpus")
}

fn shared_recordings(folder: &str) -> Option<Vec<PathBuf>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared")
        .join(folder);
    let entries = match std::fs::read_dir(&dir) {
        Ok(entries) => entries,
        Err(_) if std::env::var("STRIDER_SKIP_REAL_DATA").is_ok_and(|v| v == "1") => {
            use std::io::Write;
            // straight to the process's stderr: the test harness captures only print!s
            let _ = writeln!(
                std::io::stderr(),
                "SKIPPED: a test over ../shared/{folder} ({} is missing; STRIDER_SKIP_REAL_DATA=1)",
                dir.display()
            );
            return None;
        }
        Err(e) => panic!(
            "{} is missing ({e}): the recordings are test fixtures kept beside the repository, in ../shared/{folder} (STRIDER_SKIP_REAL_DATA=1 skips these tests)",
            dir.display()
        ),
    };
    let mut found: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "csv") && p.with_extension("json").exists())
        .collect();
    found.sort();
    assert!(!found.is_empty(), "no recordings in {}", dir.display());
    Some(found)
}

/// Creates a token with `strider-server token create` in the store `db` (a SQLite file or
/// a PostgreSQL URL).
pub async fn token(bins: &Bins, db: impl AsRef<std::ffi::OsStr>, args: &[&str]) -> String {
    let out = Command::new(&bins.server)
        .arg("--db")
        .arg(db)
        .args(["token", "create"])
        .args(args)
        .output()
        .await
        .expect("run strider-server token create");
    assert!(
        out.status.success(),
        "token create: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("utf-8")
        .trim()
        .to_owned()
}

/// A running `strider-server`.
#[derive(Debug)]
pub struct Server {
    child: Child,
    /// `http://127.0.0.1:PORT`.
    pub base: String,
    /// The bound address.
    pub addr: SocketAddr,
}

impl Server {
    /// Starts the server on 127.0.0.1:0 with the store `db` (a SQLite file or a PostgreSQL
    /// URL); reads the address from its stdout.
    pub async fn start(bins: &Bins, db: impl AsRef<std::ffi::OsStr>, log: &Path) -> Server {
        Self::start_with(bins, db, log, &[]).await
    }

    /// As [`Server::start`], with more flags (`--pre-alert-s 2`, ...).
    pub async fn start_with(
        bins: &Bins,
        db: impl AsRef<std::ffi::OsStr>,
        log: &Path,
        extra: &[&str],
    ) -> Server {
        let log = std::fs::File::create(log).expect("server log");
        let mut child = Command::new(&bins.server)
            .args(["--listen", "127.0.0.1:0", "--db"])
            .arg(db)
            .args(extra)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped())
            .stderr(log)
            .kill_on_drop(true)
            .spawn()
            .expect("spawn strider-server");
        let stdout = child.stdout.take().expect("stdout");
        let mut lines = BufReader::new(stdout).lines();
        let line = tokio::time::timeout(STEP, lines.next_line())
            .await
            .expect("the address line in time")
            .expect("stdout")
            .expect("a line");
        let base = line
            .trim()
            .strip_prefix("listening on ")
            .expect("`listening on http://…`")
            .to_owned();
        let addr: SocketAddr = base
            .strip_prefix("http://")
            .or_else(|| base.strip_prefix("https://"))
            .expect("http:// or https://")
            .parse()
            .expect("an address");
        assert!(addr.ip().is_loopback(), "{addr}");
        // keep draining stdout so the server never blocks on it
        tokio::spawn(async move { while let Ok(Some(_)) = lines.next_line().await {} });
        Server { child, base, addr }
    }

    /// Sends the server the signal `name` (`HUP`, `TERM`, ...).
    pub fn signal(&self, name: &str) {
        let pid = self.child.id().expect("the server runs");
        let status = std::process::Command::new("kill")
            .args([&format!("-{name}"), &pid.to_string()])
            .status()
            .expect("kill");
        assert!(status.success(), "kill -{name} {pid}");
    }

    /// SIGKILL, and wait for it to be gone.
    pub async fn kill(mut self) {
        let _ = self.child.kill().await;
    }
}

/// A TCP proxy on 127.0.0.1:0 in front of a server: it can cut every connection (and
/// refuse new ones) and switch to another upstream.
#[derive(Debug, Clone)]
pub struct Proxy {
    /// `http://127.0.0.1:PORT`.
    pub base: String,
    upstream: watch::Sender<Option<SocketAddr>>,
    generation: watch::Sender<u64>,
}

impl Proxy {
    /// Starts a proxy forwarding to `upstream`.
    pub async fn start(upstream: SocketAddr) -> Proxy {
        let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind proxy");
        let addr = listener.local_addr().expect("proxy address");
        let (up_tx, up_rx) = watch::channel(Some(upstream));
        let (gen_tx, gen_rx) = watch::channel(0u64);
        tokio::spawn(async move {
            while let Ok((inbound, _)) = listener.accept().await {
                let Some(target) = *up_rx.borrow() else {
                    drop(inbound);
                    continue;
                };
                let mut gen_rx = gen_rx.clone();
                gen_rx.mark_unchanged();
                tokio::spawn(async move {
                    let Ok(outbound) = TcpStream::connect(target).await else {
                        return;
                    };
                    let (mut a, mut b) = (inbound, outbound);
                    tokio::select! {
                        _ = tokio::io::copy_bidirectional(&mut a, &mut b) => {}
                        _ = gen_rx.changed() => {}
                    }
                });
            }
        });
        Proxy {
            base: format!("http://{addr}"),
            upstream: up_tx,
            generation: gen_tx,
        }
    }

    /// Closes every open connection and refuses new ones until [`Proxy::resume`].
    pub fn cut(&self) {
        self.upstream.send_replace(None);
        self.generation.send_modify(|g| *g += 1);
    }

    /// Forwards new connections to `upstream` again.
    pub fn resume(&self, upstream: SocketAddr) {
        self.upstream.send_replace(Some(upstream));
    }
}

/// A walk for one agent: its source argument and the IMU CSV that `track` reads offline.
#[derive(Debug, Clone)]
pub struct Walk {
    /// The responder's name.
    pub responder: String,
    /// `--source` for `run`.
    pub source: String,
    /// The same input as a file, for `strider-agent track`.
    pub csv: PathBuf,
}

/// A simulated walk along a built-in path, with its CSV written by `simulate`.
pub async fn sim_walk(bins: &Bins, dir: &Path, path: &str) -> Walk {
    let csv = dir.join(format!("sim-{path}.csv"));
    let out = Command::new(&bins.agent)
        .args(["simulate", "--path", path, "-o"])
        .arg(&csv)
        .output()
        .await
        .expect("run simulate");
    assert!(
        out.status.success(),
        "simulate {path}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Walk {
        responder: format!("sim-{path}"),
        source: format!("sim:{path}"),
        csv,
    }
}

/// A recording replayed from its file.
pub fn recording_walk(csv: &Path) -> Walk {
    let stem = csv
        .file_stem()
        .map_or_else(|| "rec".into(), |s| s.to_string_lossy().into_owned());
    let responder: String = stem
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .take(60)
        .collect();
    Walk {
        responder,
        source: csv.display().to_string(),
        csv: csv.to_owned(),
    }
}

/// The offline track of `walk` (`strider-agent track`, CSV).
pub async fn offline_track(bins: &Bins, walk: &Walk) -> String {
    let out = Command::new(&bins.agent)
        .arg("track")
        .arg(&walk.csv)
        .output()
        .await
        .expect("run track");
    assert!(
        out.status.success(),
        "track {}: {}",
        walk.csv.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8")
}

/// A running (or finished) agent process.
#[derive(Debug)]
pub struct Agent {
    child: Child,
    /// Its stderr log.
    pub log: PathBuf,
}

/// How to start an agent.
#[derive(Debug, Clone)]
pub struct AgentArgs {
    /// Server URL (a proxy's, usually).
    pub server: String,
    /// Agent token.
    pub token: String,
    /// The walk.
    pub walk: Walk,
    /// `--speed`.
    pub speed: String,
    /// The outbox folder.
    pub outbox: PathBuf,
    /// More arguments.
    pub extra: Vec<String>,
    /// A file to feed on standard input (for `--source -`).
    pub stdin: Option<PathBuf>,
}

impl Agent {
    /// Starts `strider-agent run`; its stderr goes to `log` (appended).
    pub fn start(bins: &Bins, args: &AgentArgs, log: &Path) -> Agent {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .expect("agent log");
        let child = Command::new(&bins.agent)
            .arg("run")
            .args(["--server", &args.server])
            .args(["--token", &args.token])
            .args(["--responder", &args.walk.responder])
            .args(["--source", &args.walk.source])
            .args(["--speed", &args.speed])
            .arg("--outbox")
            .arg(&args.outbox)
            .args([
                "--max-backoff-ms",
                "500",
                "--request-timeout",
                "3",
                "--no-status",
            ])
            .args(&args.extra)
            .env("RUST_LOG", "warn")
            .stdin(match &args.stdin {
                Some(p) => Stdio::from(std::fs::File::open(p).expect("stdin file")),
                None => Stdio::null(),
            })
            .stdout(Stdio::null())
            .stderr(file)
            .kill_on_drop(true)
            .spawn()
            .expect("spawn strider-agent");
        Agent {
            child,
            log: log.to_owned(),
        }
    }

    /// Waits for the agent to exit; returns its exit code.
    pub async fn wait(&mut self, within: Duration) -> Option<i32> {
        let status = tokio::time::timeout(within, self.child.wait())
            .await
            .unwrap_or_else(|_| {
                panic!(
                    "the agent did not finish in {within:?}; its log:\n{}",
                    std::fs::read_to_string(&self.log).unwrap_or_default()
                )
            })
            .expect("wait");
        status.code()
    }

    /// Whether it is still running.
    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// SIGKILL.
    pub async fn kill(&mut self) {
        let _ = self.child.kill().await;
    }

    /// SIGTERM: ask it to stop.
    pub fn terminate(&mut self) {
        if let Some(pid) = self.child.id() {
            let status = std::process::Command::new("kill")
                .args(["-TERM", &pid.to_string()])
                .status()
                .expect("kill -TERM");
            assert!(status.success(), "kill -TERM {pid}");
        }
    }
}

/// A commander's HTTP client.
#[derive(Debug, Clone)]
pub struct Commander {
    http: reqwest::Client,
    /// Commander token.
    pub token: String,
}

impl Commander {
    /// A client with a timeout of [`STEP`].
    pub fn new(token: String) -> Self {
        Self {
            http: reqwest::Client::builder()
                .timeout(STEP)
                .build()
                .expect("client"),
            token,
        }
    }

    /// As [`Commander::new`], trusting the authority in the PEM file `ca` alone.
    pub fn trusting(token: String, ca: &Path) -> Self {
        let pem = std::fs::read(ca).expect("the CA file");
        Self {
            http: reqwest::Client::builder()
                .timeout(STEP)
                .tls_built_in_root_certs(false)
                .add_root_certificate(reqwest::Certificate::from_pem(&pem).expect("a CA"))
                .build()
                .expect("client"),
            token,
        }
    }

    /// `GET /api/v1/responders`: the names of the responders the server knows.
    pub async fn responders(&self, base: &str) -> Vec<String> {
        let r = self
            .http
            .get(format!("{base}/api/v1/responders"))
            .bearer_auth(&self.token)
            .send()
            .await
            .expect("GET responders");
        assert_eq!(r.status(), 200, "responders");
        let list: serde_json::Value = r.json().await.expect("JSON");
        list.as_array()
            .expect("a list")
            .iter()
            .filter_map(|r| r["name"].as_str().map(str::to_owned))
            .collect()
    }

    /// `GET` a JSON document (`path` from `/api/v1/`), asserting 200.
    pub async fn get_json(&self, base: &str, path: &str) -> serde_json::Value {
        let r = self
            .http
            .get(format!("{base}{path}"))
            .bearer_auth(&self.token)
            .send()
            .await
            .expect("GET");
        assert_eq!(r.status(), 200, "GET {path}");
        r.json().await.expect("JSON")
    }

    /// `POST` JSON: the status and the JSON answer.
    pub async fn post_json(
        &self,
        base: &str,
        path: &str,
        body: &serde_json::Value,
    ) -> (u16, serde_json::Value) {
        let r = self
            .http
            .post(format!("{base}{path}"))
            .bearer_auth(&self.token)
            .json(body)
            .send()
            .await
            .expect("POST");
        let status = r.status().as_u16();
        (status, r.json().await.unwrap_or(serde_json::Value::Null))
    }

    /// The kinds of `responder`'s stored events, oldest first.
    pub async fn event_kinds(&self, base: &str, responder: &str) -> Vec<String> {
        let events = self
            .get_json(base, &format!("/api/v1/events?responder={responder}"))
            .await;
        events
            .as_array()
            .expect("a list")
            .iter()
            .filter_map(|e| e["kind"].as_str().map(str::to_owned))
            .collect()
    }

    /// `GET /api/v1/responders/{name}/track?format=csv`.
    pub async fn track_csv(&self, base: &str, responder: &str) -> String {
        let r = self
            .http
            .get(format!(
                "{base}/api/v1/responders/{responder}/track?format=csv"
            ))
            .bearer_auth(&self.token)
            .send()
            .await
            .expect("GET track");
        assert_eq!(r.status(), 200, "track of {responder}");
        r.text().await.expect("body")
    }
}

/// Checks that the server's CSV track equals the offline one: the same rows, every
/// stride exactly once in order, positions within a millimetre.
pub fn assert_same_track(responder: &str, server: &str, offline: &str) {
    let rows = |text: &str| -> Vec<Vec<String>> {
        text.lines()
            .map(|l| l.split(',').map(str::to_owned).collect())
            .collect()
    };
    let (s, o) = (rows(server), rows(offline));
    assert_eq!(s.first(), o.first(), "{responder}: the same header");
    let strides = |rows: &[Vec<String>]| -> Vec<String> {
        rows.iter().skip(1).map(|r| r[4].clone()).collect()
    };
    assert_eq!(
        strides(&s),
        strides(&o),
        "{responder}: every stride exactly once, in order (server vs offline)"
    );
    // every row as the offline one writes it: the same doubles (stored bit for bit,
    // summed in seq order as offline), the same text
    for (a, b) in s.iter().zip(&o).skip(1) {
        assert_eq!(a, b, "{responder}: stride {} (server, then offline)", a[4]);
    }
}

/// What a live-feed subscriber saw: per responder, the stride seqs of position updates.
#[derive(Debug, Default)]
pub struct LiveLog {
    /// Position updates' stride seqs, per responder.
    pub positions: BTreeMap<String, Vec<u64>>,
    /// Snapshots after the first (a lagging client).
    pub extra_snapshots: usize,
}

/// A WebSocket client's TLS that trusts the authorities in the PEM `ca_pem` alone.
pub fn ws_trusting(ca_pem: &[u8]) -> tokio_tungstenite::Connector {
    let mut roots = rustls::RootCertStore::empty();
    for cert in rustls_pki_types::pem::PemObject::pem_slice_iter(ca_pem) {
        roots.add(cert.expect("a certificate")).expect("a root");
    }
    #[allow(deprecated)] // ring, as the server and the agent use
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .expect("versions")
        .with_root_certificates(roots)
        .with_no_client_auth();
    tokio_tungstenite::Connector::Rustls(Arc::new(config))
}

/// Subscribes to `GET /api/v1/live?token=…` and records every position update.
pub async fn subscribe(base: &str, token: &str) -> Arc<Mutex<LiveLog>> {
    subscribe_trusting(base, token, None).await
}

/// As [`subscribe`]; over `wss://` when `base` is https, trusting the authority in the PEM
/// file `ca` alone (or the system's roots).
pub async fn subscribe_trusting(base: &str, token: &str, ca: Option<&Path>) -> Arc<Mutex<LiveLog>> {
    let url = format!(
        "{}/api/v1/live?token={token}",
        base.replacen("https://", "wss://", 1)
            .replacen("http://", "ws://", 1)
    );
    let connector = ca.map(|ca| ws_trusting(&std::fs::read(ca).expect("the CA file")));
    let connect = tokio_tungstenite::connect_async_tls_with_config(url, None, false, connector);
    let (mut socket, _) = tokio::time::timeout(STEP, connect)
        .await
        .expect("live feed in time")
        .expect("live feed");
    let log = Arc::new(Mutex::new(LiveLog::default()));
    let sink = Arc::clone(&log);
    let (first_tx, first_rx) = tokio::sync::oneshot::channel();
    tokio::spawn(async move {
        let mut first = Some(first_tx);
        let mut snapshots = 0;
        while let Some(Ok(msg)) = socket.next().await {
            let tokio_tungstenite::tungstenite::Message::Text(text) = msg else {
                continue;
            };
            let Ok(m) = serde_json::from_str::<strider_protocol::LiveMessage>(&text) else {
                continue;
            };
            let mut log = sink.lock().expect("live log");
            match m {
                strider_protocol::LiveMessage::Snapshot { .. } => {
                    snapshots += 1;
                    if snapshots > 1 {
                        log.extra_snapshots += 1;
                    }
                    if let Some(tx) = first.take() {
                        let _ = tx.send(());
                    }
                }
                strider_protocol::LiveMessage::Position {
                    responder,
                    stride_seq,
                    ..
                } => log.positions.entry(responder).or_default().push(stride_seq),
                _ => {}
            }
        }
    });
    tokio::time::timeout(STEP, first_rx)
        .await
        .expect("the first snapshot in time")
        .expect("the feed's first snapshot");
    log
}

/// Waits until the live log holds every seq `1..=n` for each `(responder, n)`.
pub async fn await_live(log: &Mutex<LiveLog>, expected: &[(String, u64)], within: Duration) {
    let until = tokio::time::Instant::now() + within;
    loop {
        let done = {
            let log = log.lock().expect("live log");
            expected.iter().all(|(name, n)| {
                let seen: BTreeSet<u64> = log
                    .positions
                    .get(name)
                    .map(|v| v.iter().copied().collect())
                    .unwrap_or_default();
                seen == (1..=*n).collect()
            })
        };
        if done {
            return;
        }
        if tokio::time::Instant::now() > until {
            let log = log.lock().expect("live log");
            let counts: Vec<(String, usize, u64)> = expected
                .iter()
                .map(|(name, n)| {
                    (
                        name.clone(),
                        log.positions.get(name).map_or(0, Vec::len),
                        *n,
                    )
                })
                .collect();
            panic!(
                "the live feed did not show every update (responder, seen, expected): {counts:?}; extra snapshots: {}",
                log.extra_snapshots
            );
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Number of strides in a track CSV (rows after the header and the standing start).
pub fn stride_rows(csv: &str) -> u64 {
    csv.lines().count().saturating_sub(2) as u64
}
