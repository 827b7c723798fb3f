//! Shared by the benchmarks: a server on 127.0.0.1:0 over a fresh database, with tokens.

#![allow(dead_code, unreachable_pub)]

use std::sync::Arc;
use strider_protocol::{HeadingSource, StrideFlags, WireStride};
use strider_server::auth::Role;
use strider_server::clock::SystemClock;
use strider_server::{Config, Server, store};

/// The name of the variable that turns on [`smoke`] mode.
pub const SMOKE_VAR: &str = "STRIDER_BENCH_SMOKE";

/// `STRIDER_BENCH_SMOKE=1`: every benchmark once at small sizes, to show that it runs (CI
/// does this); the figures it prints are not measurements. Unset or `0`: full size. Any
/// other value panics.
pub fn smoke() -> bool {
    match std::env::var(SMOKE_VAR) {
        Err(std::env::VarError::NotPresent) => false,
        Ok(v) if v == "0" => false,
        Ok(v) if v == "1" => true,
        Ok(v) => panic!(
            "{SMOKE_VAR}={v:?}: the accepted values are 1 (smoke run) and 0 or unset (full size)"
        ),
        Err(std::env::VarError::NotUnicode(v)) => panic!(
            "{SMOKE_VAR}={v:?}: the accepted values are 1 (smoke run) and 0 or unset (full size)"
        ),
    }
}

/// `full`, or `smoke` under `STRIDER_BENCH_SMOKE=1` (see [`smoke`]): every benchmark once
/// at small sizes, to show that it runs (CI does this); the figures it prints are not
/// measurements.
pub fn sized<T>(full: T, smoke: T) -> T {
    if self::smoke() { smoke } else { full }
}

/// Says so, as a benchmark's first line, when this is a [`smoke`] run; nothing otherwise.
pub fn announce() {
    if smoke() {
        println!("smoke run ({SMOKE_VAR}=1): sizes reduced, figures are not measurements");
    }
}

/// A running benchmark server.
pub struct Bench {
    pub base: String,
    pub addr: std::net::SocketAddr,
    pub commander: String,
    pub agents: Vec<(String, String)>,
    pub dir: tempfile::TempDir,
    pub stop: tokio::sync::oneshot::Sender<()>,
    pub task: tokio::task::JoinHandle<()>,
}

/// A server on a fresh SQLite file.
pub async fn start(responders: usize) -> Bench {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = store::Backend::Sqlite(dir.path().join("bench.db"));
    start_on(db, dir, responders).await
}

/// A server on `db` (fresh, or at least without these responders' tokens); `dir` lives as
/// long as the server.
pub async fn start_on(db: store::Backend, dir: tempfile::TempDir, responders: usize) -> Bench {
    start_serving(db, dir, responders, None).await
}

/// As [`start_on`], over HTTPS with `tls` (a certificate for `localhost`): `base` is
/// `https://localhost:PORT`.
pub async fn start_tls(
    db: store::Backend,
    dir: tempfile::TempDir,
    responders: usize,
    tls: Arc<strider_server::tls::Tls>,
) -> Bench {
    start_serving(db, dir, responders, Some(tls)).await
}

async fn start_serving(
    db: store::Backend,
    dir: tempfile::TempDir,
    responders: usize,
    tls: Option<Arc<strider_server::tls::Tls>>,
) -> Bench {
    let mut conn = store::open_writer(db.clone()).await.expect("open");
    let commander = store::create_token(conn.conn(), Role::Commander, None, 0)
        .await
        .expect("token");
    let mut agents = Vec::new();
    for k in 0..responders {
        let name = format!("r{k:03}");
        let t = store::create_token(conn.conn(), Role::Agent, Some(&name), 0)
            .await
            .expect("token");
        agents.push((name, t));
    }
    conn.close().await.expect("close");
    let mut server = Server::start(Config::new(db), Arc::new(SystemClock))
        .await
        .expect("start");
    let scheme = if tls.is_some() { "https" } else { "http" };
    if let Some(tls) = tls {
        server = server.with_tls(tls);
    }
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let addr = listener.local_addr().expect("addr");
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        let _ = server
            .serve(listener, async {
                let _ = stopped.await;
            })
            .await;
    });
    Bench {
        base: match scheme {
            "https" => format!("https://localhost:{}", addr.port()),
            _ => format!("http://{addr}"),
        },
        addr,
        commander,
        agents,
        dir,
        stop,
        task,
    }
}

impl Bench {
    /// Stops the server and waits for it.
    pub async fn stop(self) {
        let _ = self.stop.send(());
        let _ = self.task.await;
    }
}

/// Every agent of `bench` posting `batches` batches of `batch` strides at once, each on
/// its own session, through `http`: strides/s and the number of 503s retried.
pub async fn post_batches(
    bench: &Bench,
    http: &reqwest::Client,
    batch: u64,
    batches: u64,
) -> (f64, u64) {
    let mut sessions = Vec::new();
    for (name, token) in &bench.agents {
        sessions.push((
            open_session(http, &bench.base, name, token).await,
            token.clone(),
        ));
    }
    let started = std::time::Instant::now();
    let mut tasks = Vec::new();
    for (id, token) in sessions {
        let (http, base) = (http.clone(), bench.base.clone());
        tasks.push(tokio::spawn(async move {
            let url = format!("{base}/api/v1/sessions/{id}/strides");
            let mut busy = 0u64;
            let mut b = 0;
            while b < batches {
                let strides: Vec<_> = (b * batch + 1..=b * batch + batch).map(stride).collect();
                let r = http
                    .post(&url)
                    .bearer_auth(&token)
                    .json(&serde_json::json!({ "strides": strides }))
                    .send()
                    .await
                    .expect("post");
                match r.status().as_u16() {
                    200 => b += 1,
                    503 => busy += 1,
                    s => panic!("status {s}"),
                }
            }
            busy
        }));
    }
    let mut busy = 0;
    for t in tasks {
        busy += t.await.expect("client");
    }
    let elapsed = started.elapsed().as_secs_f64();
    let total = bench.agents.len() as u64 * batch * batches;
    (total as f64 / elapsed, busy)
}

pub fn stride(seq: u64) -> WireStride {
    let t = seq as f64;
    WireStride {
        seq: strider_protocol::Seq::new(seq).expect("a seq"),
        agent_time_ms: 1_700_000_000_000 + seq as i64 * 500,
        t_start_s: t,
        t_depart_s: t + 0.3,
        t_end_s: t + 1.0,
        dn_m: 0.6,
        de_m: 0.35,
        du_m: 0.0,
        heading_rad: 0.52,
        heading_source: HeadingSource::Gyroscope,
        flags: StrideFlags::NONE,
        gait: Some(strider_protocol::Gait::Walk),
    }
}

pub async fn open_session(http: &reqwest::Client, base: &str, responder: &str, token: &str) -> i64 {
    let body =
        serde_json::json!({ "responder": responder, "agent_started_ms": 0, "north": "true" });
    let r: serde_json::Value = http
        .post(format!("{base}/api/v1/sessions"))
        .bearer_auth(token)
        .json(&body)
        .send()
        .await
        .expect("session")
        .json()
        .await
        .expect("json");
    r["session_id"].as_i64().expect("id")
}

pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The value at fraction `p` of `sorted` (NaN when empty).
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() as f64 * p).ceil() as usize)
        .saturating_sub(1)
        .min(sorted.len() - 1)]
}

/// The machine's baseline for tail latency: how late (ms) a thread sleeping 1 ms at a
/// time woke, each time it was over 5 ms late, until `stop`. Such a stall is the machine
/// (the virtual CPU not running), not the server.
pub fn spin_probe(stop: Arc<std::sync::atomic::AtomicBool>) -> std::thread::JoinHandle<Vec<f64>> {
    std::thread::spawn(move || {
        let mut gaps = Vec::new();
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            let before = std::time::Instant::now();
            std::thread::sleep(std::time::Duration::from_millis(1));
            let late = before.elapsed().as_secs_f64() * 1e3 - 1.0;
            if late > 5.0 {
                gaps.push(late);
            }
        }
        gaps
    })
}

/// A free port on 127.0.0.1.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// Stops a server child with SIGTERM (a graceful stop, as an operator's) and waits.
pub fn stop(mut child: std::process::Child) {
    let _ = std::process::Command::new("kill")
        .arg(child.id().to_string())
        .status();
    let _ = child.wait();
}

/// Strides `seqs` of [`stride`] as the writer stores them, the running sums carried on
/// from `sums`.
pub fn stored(seqs: std::ops::Range<u64>, sums: &mut store::Sums) -> Vec<store::StoredStride> {
    seqs.map(|s| {
        let stride = stride(s);
        *sums = sums.after(&stride);
        store::StoredStride {
            stride,
            received_ms: 0,
            step_ms: Some(0),
            sums: Some(*sums),
        }
    })
    .collect()
}

/// The release server binary on `db` (a path or URL) on a free port: the child, its
/// address (`127.0.0.1:PORT`) and the time to a healthy `/healthz` (s), polled every 2 ms.
pub async fn serve_binary(
    db: impl AsRef<std::ffi::OsStr>,
    http: &reqwest::Client,
) -> (std::process::Child, String, f64) {
    let addr = format!("127.0.0.1:{}", free_port());
    let started = std::time::Instant::now();
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_strider-server"))
        .args(["--listen", &addr, "--db"])
        .arg(db)
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("the server starts");
    loop {
        if let Ok(r) = http.get(format!("http://{addr}/healthz")).send().await
            && r.status().is_success()
        {
            break;
        }
        assert!(
            started.elapsed() < std::time::Duration::from_secs(120),
            "never healthy"
        );
        tokio::time::sleep(std::time::Duration::from_millis(2)).await;
    }
    (child, addr, started.elapsed().as_secs_f64())
}

/// One simulated agent posting one stride (seqs 1 to `strides`) every `period` on
/// `client`, the first after `delay`; each POST's send time is recorded in `sent` by
/// (responder, seq). Returns how many POSTs failed or were not 200.
#[allow(clippy::too_many_arguments)]
pub async fn paced_agent(
    client: reqwest::Client,
    url: String,
    token: String,
    name: String,
    delay: std::time::Duration,
    period: std::time::Duration,
    strides: u64,
    sent: Arc<std::sync::Mutex<std::collections::HashMap<(String, u64), std::time::Instant>>>,
) -> u64 {
    tokio::time::sleep(delay).await;
    let mut tick = tokio::time::interval(period);
    let mut errors = 0;
    for seq in 1..=strides {
        tick.tick().await;
        let body = serde_json::json!({ "strides": [stride(seq)] });
        sent.lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .insert((name.clone(), seq), std::time::Instant::now());
        let ok = client
            .post(&url)
            .bearer_auth(&token)
            .json(&body)
            .send()
            .await
            .is_ok_and(|r| r.status() == 200);
        if !ok {
            errors += 1;
        }
    }
    errors
}
