//! Ingest throughput: 50 concurrent clients posting batches of 10 strides over HTTP,
//! against the raw SQLite insert rate of the same rows on the same machine in the same
//! run (one connection, WAL, synchronous=FULL, 1000 rows per transaction, one prepared
//! INSERT per row); and 10 clients posting batches of 500 (an agent's outbox catching up),
//! against the same rows in the writer's own 64-row INSERTs, one transaction per batch.
//!
//! `cargo bench -p strider-server --bench ingest` (release profile; median of 3 runs).

mod common;

use sqlx::Connection;
use std::time::Instant;
use strider_server::store::{StoredStride, Sums};

const CLIENTS: usize = 50;
const BATCH: u64 = 10;
const BATCHES_PER_CLIENT: u64 = 200;
const RUNS: usize = 3;

/// `clients` clients each posting `batches` batches of `batch` strides; strides/s and
/// the number of 503s retried.
async fn http_run(clients: usize, batch: u64, batches: u64) -> (f64, u64) {
    let bench = common::start(clients).await;
    let http = reqwest::Client::builder()
        .pool_max_idle_per_host(clients)
        .build()
        .expect("client");
    let mut sessions = Vec::new();
    for (name, token) in &bench.agents {
        sessions.push((
            common::open_session(&http, &bench.base, name, token).await,
            token.clone(),
        ));
    }
    let started = Instant::now();
    let mut tasks = Vec::new();
    for (id, token) in sessions {
        let (http, base) = (http.clone(), bench.base.clone());
        tasks.push(tokio::spawn(async move {
            let url = format!("{base}/api/v1/sessions/{id}/strides");
            let mut busy = 0u64;
            let mut b = 0;
            while b < batches {
                let strides: Vec<_> = (b * batch + 1..=b * batch + batch)
                    .map(common::stride)
                    .collect();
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
    let _ = bench.stop.send(());
    let _ = bench.task.await;
    let total = clients as u64 * batch * batches;
    (total as f64 / elapsed, busy)
}

/// A fresh database with one responder and one session (id 1), on the writer's own
/// connection settings.
async fn raw_db() -> (tempfile::TempDir, sqlx::SqliteConnection) {
    let dir = tempfile::tempdir().expect("tempdir");
    let opened = strider_server::store::open_writer(&dir.path().join("raw.db"))
        .await
        .expect("open");
    let strider_server::store::Connection::Sqlite(mut conn) = opened else {
        panic!("a path opens SQLite");
    };
    sqlx::query("INSERT INTO responders (name, created_ms) VALUES ('raw', 0)")
        .execute(&mut conn)
        .await
        .expect("responder");
    sqlx::query("INSERT INTO sessions (responder, agent_started_ms, north, created_ms, last_contact_ms) VALUES ('raw', 0, 'true', 0, 0)")
        .execute(&mut conn)
        .await
        .expect("session");
    (dir, conn)
}

/// One prepared single-row INSERT per stride, 1000 per transaction.
async fn raw_run() -> f64 {
    let (_dir, mut conn) = raw_db().await;
    let total = CLIENTS as u64 * BATCH * BATCHES_PER_CLIENT;
    let started = Instant::now();
    let mut seq = 1;
    while seq <= total {
        let mut tx = conn.begin().await.expect("begin");
        for _ in 0..1000 {
            let w = common::stride(seq);
            sqlx::query(
                "INSERT INTO strides (session_id, seq, agent_time_ms, t_start_s, t_depart_s, t_end_s, dn_m, de_m, du_m, heading_rad, heading_source, flags, received_ms) \
                 VALUES (1, ?, ?, ?, ?, ?, ?, ?, ?, ?, 'gyroscope', 0, 0)",
            )
            .bind(seq as i64)
            .bind(w.agent_time_ms)
            .bind(w.t_start_s)
            .bind(w.t_depart_s)
            .bind(w.t_end_s)
            .bind(w.dn_m)
            .bind(w.de_m)
            .bind(w.du_m)
            .bind(w.heading_rad)
            .execute(&mut *tx)
            .await
            .expect("insert");
            seq += 1;
        }
        tx.commit().await.expect("commit");
    }
    total as f64 / started.elapsed().as_secs_f64()
}

/// `total` rows inserted the way the writer does (its own `insert_strides`, with the
/// running sums): `rows`-row multi-value INSERTs, `per_tx` of them per transaction.
async fn raw_batched_run(total: u64, rows: u64, per_tx: usize) -> f64 {
    let (_dir, mut conn) = raw_db().await;
    let started = Instant::now();
    let mut seq = 1;
    let mut sums = Sums::default();
    while seq <= total {
        let mut tx = conn.begin().await.expect("begin");
        for _ in 0..per_tx {
            if seq > total {
                break;
            }
            let batch: Vec<StoredStride> = (seq..(seq + rows).min(total + 1))
                .map(|s| {
                    let stride = common::stride(s);
                    sums = sums.after(&stride);
                    StoredStride {
                        stride,
                        received_ms: 0,
                        step_ms: Some(0),
                        sums: Some(sums),
                    }
                })
                .collect();
            strider_server::store::strides::insert_strides(
                strider_server::store::Conn::Sqlite(&mut tx),
                1,
                &batch,
            )
            .await
            .expect("insert");
            seq += rows;
        }
        tx.commit().await.expect("commit");
    }
    total as f64 / started.elapsed().as_secs_f64()
}

#[tokio::main]
async fn main() {
    println!(
        "ingest: {CLIENTS} clients x {BATCHES_PER_CLIENT} batches of {BATCH} strides over HTTP, {RUNS} runs"
    );
    let (mut http, mut raw, mut batched) = (Vec::new(), Vec::new(), Vec::new());
    let (mut large, mut large_raw) = (Vec::new(), Vec::new());
    let total = CLIENTS as u64 * BATCH * BATCHES_PER_CLIENT;
    for run in 1..=RUNS {
        let r = raw_run().await;
        let rb = raw_batched_run(total, BATCH, 100).await;
        let (h, busy) = http_run(CLIENTS, BATCH, BATCHES_PER_CLIENT).await;
        let (l, large_busy) = http_run(10, 500, 20).await;
        // one 500-stride batch: eight INSERTs of at most 64 rows, one transaction
        let lr = raw_batched_run(100_000, 64, 8).await;
        println!(
            "  run {run}: 10 clients x 20 batches of 500: http ingest {l:>7.0} strides/s (503 retries: {large_busy}) | raw, 64 rows/INSERT {lr:>7.0} rows/s"
        );
        large.push(l);
        large_raw.push(lr);
        println!(
            "  run {run}: http ingest {h:>7.0} strides/s (503 retries: {busy}) | raw sqlite, 1 row/INSERT {r:>7.0} rows/s | raw sqlite, 10 rows/INSERT {rb:>7.0} rows/s"
        );
        http.push(h);
        raw.push(r);
        batched.push(rb);
    }
    let (h, r, rb) = (
        common::median(http),
        common::median(raw),
        common::median(batched),
    );
    println!(
        "median: http ingest {h:.0} strides/s (target >= 20000); raw sqlite {r:.0} rows/s (ingest/raw {:.2}); raw batched {rb:.0} rows/s (ingest/raw batched {:.2})",
        h / r,
        h / rb
    );
    let (l, lr) = (common::median(large), common::median(large_raw));
    println!(
        "median, batches of 500: http ingest {l:.0} strides/s (target >= 100000); raw 64-row INSERTs {lr:.0} rows/s (ingest/raw {:.2})",
        l / lr
    );
}
