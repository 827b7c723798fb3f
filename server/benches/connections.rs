//! Half-open connections against the release server binary: 2000 connections that each
//! send half a request head and stop, while a health probe asks `GET /healthz` on a fresh
//! connection every 20 ms until the last of them is closed. Measured: the probe's latency
//! (against the same probe with no half-open connection, in the same run), and when each
//! half-open connection was closed, against the header timeout.
//!
//! Two settings: the default cap (4096, so all 2000 are served and wait out the header
//! timeout) and `--max-connections 1000` (1000 served, the rest through the overflow lane:
//! evicted, or closed after its 1 s). 3 runs each; medians.
//!
//! `STRIDER_BENCH_SMOKE=1` (see `common::smoke`): 200 half-open, cap 100, one run each.
//!
//! `cargo bench -p strider-server --bench connections`

mod common;

use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

const HEADER_TIMEOUT_S: f64 = 10.0;

/// The half-open connections of a run.
fn half_open() -> usize {
    common::sized(2000, 200)
}

/// The smaller cap, under [`half_open`] (the rest through the overflow lane of 64).
fn small_cap() -> usize {
    common::sized(1000, 100)
}

/// Runs per setting.
fn runs() -> usize {
    common::sized(3, 1)
}

/// One `GET /healthz` on a fresh connection: its latency (ms), or `None` if it failed.
async fn probe(addr: &str) -> Option<f64> {
    let t0 = Instant::now();
    let ask = async {
        let mut c = TcpStream::connect(addr).await.ok()?;
        c.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
            .await
            .ok()?;
        let mut answer = Vec::new();
        c.read_to_end(&mut answer).await.ok()?;
        answer.starts_with(b"HTTP/1.1 200").then_some(())
    };
    tokio::time::timeout(Duration::from_secs(5), ask)
        .await
        .ok()??;
    Some(t0.elapsed().as_secs_f64() * 1e3)
}

struct Run {
    probes_ms: Vec<f64>,
    failed: usize,
    /// When each half-open connection was closed, from its opening (s).
    closed_s: Vec<f64>,
    never_closed: usize,
}

async fn run(extra: &[&str]) -> Run {
    let dir = tempfile::tempdir().expect("tempdir");
    let addr = format!("127.0.0.1:{}", common::free_port());
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_strider-server"))
        .args(["--listen", &addr, "--db"])
        .arg(dir.path().join("bench.db"))
        .args(["--header-timeout-s", &HEADER_TIMEOUT_S.to_string()])
        .args(extra)
        .env("RUST_LOG", "error")
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("the server starts");
    while probe(&addr).await.is_none() {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    // the half-open connections, each watched for its close
    let mut watchers = Vec::new();
    for _ in 0..half_open() {
        let mut c = TcpStream::connect(&addr).await.expect("connect");
        let opened = Instant::now();
        c.write_all(b"GET /api/v1/responders HTTP/1.1\r\nHost: x\r\n")
            .await
            .expect("half a header");
        watchers.push(tokio::spawn(async move {
            let mut buf = [0u8; 256];
            let limit = Duration::from_secs_f64(HEADER_TIMEOUT_S * 3.0);
            loop {
                match tokio::time::timeout(limit, c.read(&mut buf)).await {
                    Ok(Ok(0) | Err(_)) => return Some(opened.elapsed().as_secs_f64()),
                    Ok(Ok(_)) => {}
                    Err(_) => return None,
                }
            }
        }));
    }
    let all = async {
        let mut closed = Vec::new();
        for w in watchers {
            closed.push(w.await.expect("watcher"));
        }
        closed
    };
    tokio::pin!(all);
    let (mut probes_ms, mut failed) = (Vec::new(), 0);
    let closed = loop {
        tokio::select! {
            closed = &mut all => break closed,
            () = tokio::time::sleep(Duration::from_millis(20)) => {
                match probe(&addr).await {
                    Some(ms) => probes_ms.push(ms),
                    None => failed += 1,
                }
            }
        }
    };
    common::stop(child);
    let never_closed = closed.iter().filter(|c| c.is_none()).count();
    Run {
        probes_ms,
        failed,
        closed_s: closed.into_iter().flatten().collect(),
        never_closed,
    }
}

fn summary(name: &str, runs: &[Run]) {
    let pct = |r: &Run, p: f64| {
        let mut v = r.probes_ms.clone();
        v.sort_by(f64::total_cmp);
        common::percentile(&v, p)
    };
    let med = |f: &dyn Fn(&Run) -> f64| common::median(runs.iter().map(f).collect());
    let max_close = |r: &Run| r.closed_s.iter().copied().fold(0.0, f64::max);
    let min_close = |r: &Run| r.closed_s.iter().copied().fold(f64::INFINITY, f64::min);
    println!(
        "{name}: /healthz p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms over {:.0} probes ({} failed in all); \
         half-open closed from {:.2} s to {:.2} s after opening ({} never); median of {} runs",
        med(&|r| pct(r, 0.5)),
        med(&|r| pct(r, 0.99)),
        med(&|r| r.probes_ms.iter().copied().fold(0.0, f64::max)),
        med(&|r| r.probes_ms.len() as f64),
        runs.iter().map(|r| r.failed).sum::<usize>(),
        med(&min_close),
        med(&max_close),
        runs.iter().map(|r| r.never_closed).sum::<usize>(),
        runs.len(),
    );
    for (k, r) in runs.iter().enumerate() {
        println!(
            "  run {}: max /healthz {:.2} ms, last close {:.2} s",
            k + 1,
            r.probes_ms.iter().copied().fold(0.0, f64::max),
            max_close(r)
        );
    }
    assert!(
        runs.iter().all(|r| r.failed == 0 && r.never_closed == 0),
        "{name}: a health probe failed, or a half-open connection was never closed"
    );
}

fn main() {
    common::announce();
    let (half_open, small_cap) = (half_open(), small_cap());
    // the client's half of 2000 sockets, and the server's, need more than 1024 descriptors
    let limit = rlimit::increase_nofile_limit(u64::MAX).expect("the descriptor limit");
    assert!(
        limit as usize > half_open + 100,
        "a descriptor limit of {limit}"
    );
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("runtime");
    rt.block_on(async {
        // the baseline: the same probe, nothing else connected
        let dir = tempfile::tempdir().expect("tempdir");
        let http = reqwest::Client::new();
        let (child, addr, _) = common::serve_binary(dir.path().join("base.db"), &http).await;
        let mut base = Vec::new();
        for _ in 0..common::sized(200, 20) {
            if let Some(ms) = probe(&addr).await {
                base.push(ms);
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        common::stop(child);
        base.sort_by(f64::total_cmp);
        println!(
            "baseline, no half-open connection: /healthz p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms over {} probes",
            common::percentile(&base, 0.5),
            common::percentile(&base, 0.99),
            base.last().copied().unwrap_or(f64::NAN),
            base.len()
        );
        let mut default_cap = Vec::new();
        let mut small_capped = Vec::new();
        let cap = small_cap.to_string();
        for _ in 0..runs() {
            default_cap.push(run(&[]).await);
            small_capped.push(run(&["--max-connections", &cap]).await);
        }
        summary(&format!("{half_open} half-open, default cap (4096), header timeout {HEADER_TIMEOUT_S} s"), &default_cap);
        summary(&format!("{half_open} half-open, --max-connections {small_cap}, header timeout {HEADER_TIMEOUT_S} s"), &small_capped);
    });
}
