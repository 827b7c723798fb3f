//! Cost against history: a database of 10 M strides (ten sessions of 1 M, written as the
//! writer writes them, running sums included), served by the release `strider-server`
//! binary as a child process. Measured, each the median of several runs, against a
//! baseline measured in the same run on a database of one 1000-stride session:
//!
//! - restart to a healthy `/healthz`;
//! - resident memory at rest after the restart;
//! - the first and the last page (1000 points) of a 1 M-stride track;
//! - the whole CSV of a 1 M-stride session: time, bytes, and the server's peak resident
//!   memory while it streams.
//!
//! `cargo bench -p strider-server --bench history` (release). `STRIDER_BENCH_STRIDES`
//! sets the total (default 10 000 000, in sessions of at most 1 M).
//! `STRIDER_BENCH_SMOKE=1` (see `common::smoke`): 10 000 strides in sessions of 5000, one run.

use sqlx::Connection;
use std::time::{Duration, Instant};
use strider_server::auth::Role;
use strider_server::store::{self, Sums};

mod common;

/// The longest session (strides).
fn session() -> u64 {
    common::sized(1_000_000, 5_000)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// `n` strides in sessions of at most [`session`], one responder each; returns the
/// commander's token and the sessions' (responder, length).
async fn fill(db: &std::path::Path, n: u64) -> (String, Vec<(String, u64)>) {
    let mut opened = store::open_writer(db).await.expect("open");
    let commander = store::create_token(opened.conn(), Role::Commander, None, 0)
        .await
        .expect("token");
    let mut sessions = Vec::new();
    let mut left = n;
    let mut id = 0;
    while left > 0 {
        id += 1;
        let len = left.min(session());
        left -= len;
        let name = format!("r{id:02}");
        store::create_token(opened.conn(), Role::Agent, Some(&name), 0)
            .await
            .expect("token");
        let store::Connection::Sqlite(conn) = &mut opened else {
            panic!("a path opens SQLite");
        };
        sqlx::query(
            "INSERT INTO sessions (responder, agent_started_ms, north, created_ms, last_contact_ms, \
             acked_through, max_seq, last_stride_ms) VALUES (?, 0, 'true', 0, 0, ?, ?, 0)",
        )
        .bind(&name)
        .bind(len as i64)
        .bind(len as i64)
        .execute(&mut *conn)
        .await
        .expect("a session");
        let mut sums = Sums::default();
        let mut seq = 1;
        while seq <= len {
            let mut tx = conn.begin().await.expect("begin");
            for _ in 0..200 {
                if seq > len {
                    break;
                }
                let batch = common::stored(seq..(seq + 64).min(len + 1), &mut sums);
                seq += batch.len() as u64;
                store::strides::insert_strides(store::Conn::Sqlite(&mut tx), id, &batch)
                    .await
                    .expect("insert");
            }
            tx.commit().await.expect("commit");
        }
        sessions.push((name, len));
    }
    opened
        .conn()
        .execute("PRAGMA wal_checkpoint(TRUNCATE)")
        .await
        .expect("checkpoint");
    (commander, sessions)
}

/// Resident memory of `pid` (MB).
fn rss_mb(pid: u32) -> f64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Median time (ms) of `runs` GETs of `url`.
async fn get_ms(http: &reqwest::Client, url: &str, token: &str, runs: usize) -> f64 {
    let mut times = Vec::new();
    for _ in 0..runs {
        let t = Instant::now();
        let r = http.get(url).bearer_auth(token).send().await.expect("get");
        assert!(r.status().is_success(), "{url}: {}", r.status());
        let body = r.bytes().await.expect("body");
        assert!(!body.is_empty());
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    median(times)
}

/// Streams `url` to its end: (seconds, bytes, the server's peak RSS in MB meanwhile).
async fn stream(http: &reqwest::Client, url: &str, token: &str, pid: u32) -> (f64, u64, f64) {
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let watcher = {
        let done = done.clone();
        std::thread::spawn(move || {
            let mut peak = 0.0f64;
            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                peak = peak.max(rss_mb(pid));
                std::thread::sleep(Duration::from_millis(5));
            }
            peak
        })
    };
    let t = Instant::now();
    let mut r = http.get(url).bearer_auth(token).send().await.expect("get");
    assert!(r.status().is_success());
    let mut bytes = 0u64;
    while let Some(chunk) = r.chunk().await.expect("a chunk") {
        bytes += chunk.len() as u64;
    }
    let secs = t.elapsed().as_secs_f64();
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    (secs, bytes, watcher.join().expect("the watcher"))
}

#[tokio::main]
async fn main() {
    if std::env::args().any(|a| a == "--list") {
        println!("history: benchmark");
        return;
    }
    common::announce();
    let total: u64 = std::env::var("STRIDER_BENCH_STRIDES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(common::sized(10_000_000, 10_000));
    let (runs, gets, csv_runs) = common::sized((5, 21, 3), (1, 3, 1));
    let http = reqwest::Client::new();
    let dir = tempfile::tempdir().expect("tempdir");
    let (empty, full) = (dir.path().join("empty.db"), dir.path().join("full.db"));
    let (empty_commander, _) = fill(&empty, 1000).await;
    let t = Instant::now();
    let (commander, sessions) = fill(&full, total).await;
    let size = std::fs::metadata(&full).map_or(0, |m| m.len());
    println!(
        "built {total} strides in {} sessions in {:.0} s ({:.0} MB on disk)",
        sessions.len(),
        t.elapsed().as_secs_f64(),
        size as f64 / 1e6
    );
    let (name, len) = sessions[0].clone();
    let mut restart = (Vec::new(), Vec::new());
    let mut rest = (Vec::new(), Vec::new());
    for _ in 0..runs {
        for (db, times, rss) in [
            (&empty, &mut restart.0, &mut rest.0),
            (&full, &mut restart.1, &mut rest.1),
        ] {
            let (child, _, secs) = common::serve_binary(db, &http).await;
            tokio::time::sleep(Duration::from_millis(500)).await;
            times.push(secs);
            rss.push(rss_mb(child.id()));
            common::stop(child);
        }
    }
    let (child, addr, _) = common::serve_binary(&full, &http).await;
    let base = format!("http://{addr}");
    let (small, small_addr, _) = common::serve_binary(&empty, &http).await;
    let small_base = format!("http://{small_addr}");
    let track = format!("{base}/api/v1/responders/{name}/track");
    let first = get_ms(&http, &track, &commander, gets).await;
    let last = get_ms(
        &http,
        &format!("{track}?cursor={}", len - 1000),
        &commander,
        gets,
    )
    .await;
    let small_track = format!("{small_base}/api/v1/responders/r01/track");
    let one_page = get_ms(&http, &small_track, &empty_commander, gets).await;
    let mut csv = Vec::new();
    for _ in 0..csv_runs {
        csv.push(
            stream(
                &http,
                &format!("{track}?format=csv"),
                &commander,
                child.id(),
            )
            .await,
        );
    }
    csv.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (csv_s, csv_bytes, csv_peak) = csv[csv.len() / 2];
    let at_rest = rss_mb(child.id());
    common::stop(child);
    common::stop(small);
    println!("\n| measure | {total} strides | baseline | target |");
    println!("|---|---|---|---|");
    println!(
        "| restart to healthy /healthz (s) | {:.3} | {:.3} (1000-stride database) | 2 |",
        median(restart.1),
        median(restart.0)
    );
    println!(
        "| RSS at rest after a restart (MB) | {:.1} | {:.1} (1000-stride database) | 100 |",
        median(rest.1),
        median(rest.0)
    );
    println!(
        "| first page of a {len}-stride track (ms) | {first:.2} | {one_page:.2} (the only page of 1000) | 50 |"
    );
    println!(
        "| last page of a {len}-stride track (ms) | {last:.2} | {one_page:.2} (the only page of 1000) | 50 |"
    );
    println!(
        "| whole CSV of a {len}-stride session: peak server RSS (MB) | {csv_peak:.1} | {at_rest:.1} (at rest after it) | 100 |"
    );
    println!(
        "| whole CSV: time (s), size (MB) | {csv_s:.2}, {:.0} | | |",
        csv_bytes as f64 / 1e6
    );
}
