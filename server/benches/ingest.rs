//! Ingest throughput, on SQLite and on PostgreSQL: 50 concurrent clients posting batches
//! of 10 strides over HTTP, against the raw insert rate of the same rows on the same
//! machine in the same run (one connection, 1000 rows per transaction, one prepared INSERT
//! per row; SQLite in WAL with synchronous=FULL, PostgreSQL with fsync and
//! synchronous_commit on); and 10 clients posting batches of 500 (an agent's outbox
//! catching up), against the same rows inserted by the writer's own statement
//! (`store::strides::insert_strides`), one transaction per batch.
//!
//! PostgreSQL is a throwaway cluster of the distribution's packages ([`strider_e2e::postgres`])
//! on this machine, with fsync on; without PostgreSQL installed its half says so and is
//! skipped.
//!
//! `cargo bench -p strider-server --bench ingest` (release profile; median of 3 runs);
//! `STRIDER_BENCH_BACKENDS=sqlite` or `=postgres` runs one half.
//! `STRIDER_BENCH_SMOKE=1` (see `common::smoke`): 4 clients x 25 batches of 10, 2 x 2 of
//! 500, one run.

mod common;

use sqlx::Connection;
use std::time::Instant;
use strider_e2e::postgres::Cluster;
use strider_server::store::{self, Sums};

const BATCH: u64 = 10;
/// The large batch: an outbox catching up.
const LARGE_BATCH: u64 = 500;

/// The clients posting batches of [`BATCH`].
fn clients() -> usize {
    common::sized(50, 4)
}

/// The batches of [`BATCH`] each of [`clients`] posts.
fn batches_per_client() -> u64 {
    common::sized(200, 25)
}

/// The clients posting batches of [`LARGE_BATCH`], and how many each.
fn large_sizes() -> (usize, u64) {
    common::sized((10, 20), (2, 2))
}

/// Runs per backend.
fn runs() -> usize {
    common::sized(3, 1)
}

/// Which database a run uses: each run gets a fresh one.
#[derive(Clone, Copy)]
enum Target {
    Sqlite,
    Postgres(&'static Cluster),
}

impl Target {
    fn fresh(self) -> (store::Backend, tempfile::TempDir) {
        let dir = tempfile::tempdir().expect("tempdir");
        let db = match self {
            Target::Sqlite => store::Backend::Sqlite(dir.path().join("bench.db")),
            Target::Postgres(cluster) => cluster.database().parse().expect("a postgres URL"),
        };
        (db, dir)
    }

    fn name(self) -> &'static str {
        match self {
            Target::Sqlite => "sqlite",
            Target::Postgres(_) => "postgres",
        }
    }
}

/// The same code on either connection type (the server's own `on!` is private to it).
macro_rules! each {
    ($conn:expr, |$c:ident| $body:expr) => {
        match $conn {
            store::Connection::Sqlite($c) => $body,
            store::Connection::Postgres($c) => $body,
        }
    };
}

/// `clients` clients each posting `batches` batches of `batch` strides; strides/s and
/// the number of 503s retried.
async fn http_run(target: Target, clients: usize, batch: u64, batches: u64) -> (f64, u64) {
    let (db, dir) = target.fresh();
    let bench = common::start_on(db, dir, clients).await;
    let http = reqwest::Client::builder()
        .pool_max_idle_per_host(clients)
        .build()
        .expect("client");
    let r = common::post_batches(&bench, &http, batch, batches).await;
    bench.stop().await;
    r
}

/// A fresh database with one responder and one session; the connection and the session.
async fn raw_db(target: Target) -> (tempfile::TempDir, store::Connection, i64) {
    let (db, dir) = target.fresh();
    let mut conn = store::open_writer(db).await.expect("open");
    let id = each!(&mut conn, |c| {
        sqlx::query("INSERT INTO responders (name, created_ms) VALUES ('raw', 0)")
            .execute(&mut *c)
            .await
            .expect("responder");
        sqlx::query_scalar::<_, i64>(
            "INSERT INTO sessions (responder, agent_started_ms, north, created_ms, last_contact_ms) \
             VALUES ('raw', 0, 'true', 0, 0) RETURNING id",
        )
        .fetch_one(&mut *c)
        .await
        .expect("session")
    });
    (dir, conn, id)
}

/// One prepared single-row INSERT per stride, 1000 per transaction.
async fn raw_run(target: Target) -> f64 {
    let (_dir, mut conn, id) = raw_db(target).await;
    let total = clients() as u64 * BATCH * batches_per_client();
    let started = Instant::now();
    let mut seq = 1;
    while seq <= total {
        each!(&mut conn, |c| {
            let mut tx = c.begin().await.expect("begin");
            for _ in 0..1000 {
                let w = common::stride(seq);
                sqlx::query(
                    "INSERT INTO strides (session_id, seq, agent_time_ms, t_start_s, t_depart_s, t_end_s, dn_m, de_m, du_m, heading_rad, heading_source, flags, received_ms) \
                     VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, 'gyroscope', 0, 0)",
                )
                .bind(id)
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
        });
    }
    total as f64 / started.elapsed().as_secs_f64()
}

/// `total` rows inserted the way the writer does (its own `insert_strides`, with the
/// running sums): `rows`-row multi-value INSERTs, `per_tx` of them per transaction.
async fn raw_batched_run(target: Target, total: u64, rows: u64, per_tx: usize) -> f64 {
    let (_dir, mut conn, id) = raw_db(target).await;
    let started = Instant::now();
    let mut seq = 1;
    let mut sums = Sums::default();
    while seq <= total {
        let mut batches = Vec::new();
        for _ in 0..per_tx {
            if seq > total {
                break;
            }
            batches.push(common::stored(seq..(seq + rows).min(total + 1), &mut sums));
            seq += rows;
        }
        match &mut conn {
            store::Connection::Sqlite(c) => {
                let mut tx = c.begin().await.expect("begin");
                for b in &batches {
                    store::strides::insert_strides(store::Conn::Sqlite(&mut tx), id, b)
                        .await
                        .expect("insert");
                }
                tx.commit().await.expect("commit");
            }
            store::Connection::Postgres(c) => {
                let mut tx = c.begin().await.expect("begin");
                for b in &batches {
                    store::strides::insert_strides(store::Conn::Postgres(&mut tx), id, b)
                        .await
                        .expect("insert");
                }
                tx.commit().await.expect("commit");
            }
        }
    }
    total as f64 / started.elapsed().as_secs_f64()
}

/// The medians of [`runs`] runs on `target`: (small-batch ingest, 1-row raw, 10-row raw,
/// 500-batch ingest, 64-row raw).
async fn measure(target: Target) -> [f64; 5] {
    let name = target.name();
    let (mut http, mut raw, mut batched) = (Vec::new(), Vec::new(), Vec::new());
    let (mut large, mut large_raw) = (Vec::new(), Vec::new());
    let (clients, batches_per_client) = (clients(), batches_per_client());
    let (large_clients, large_batches) = large_sizes();
    let total = clients as u64 * BATCH * batches_per_client;
    for run in 1..=runs() {
        let r = raw_run(target).await;
        let rb = raw_batched_run(target, total, BATCH, 100).await;
        let (h, busy) = http_run(target, clients, BATCH, batches_per_client).await;
        let (l, large_busy) = http_run(target, large_clients, LARGE_BATCH, large_batches).await;
        // one 500-stride batch per transaction, inserted as the writer inserts it
        let large_total = large_clients as u64 * LARGE_BATCH * large_batches;
        let lr = raw_batched_run(target, large_total, LARGE_BATCH, 1).await;
        println!(
            "  {name} run {run}: {large_clients} clients x {large_batches} batches of {LARGE_BATCH}: http ingest {l:>7.0} strides/s (503 retries: {large_busy}) | raw, the writer's INSERT of 500 {lr:>7.0} rows/s"
        );
        println!(
            "  {name} run {run}: {clients} clients x {batches_per_client} batches of {BATCH}: http ingest {h:>7.0} strides/s (503 retries: {busy}) | raw, 1 row/INSERT {r:>7.0} rows/s | raw, 10 rows/INSERT {rb:>7.0} rows/s"
        );
        http.push(h);
        raw.push(r);
        batched.push(rb);
        large.push(l);
        large_raw.push(lr);
    }
    [
        common::median(http),
        common::median(raw),
        common::median(batched),
        common::median(large),
        common::median(large_raw),
    ]
}

fn report(target: Target, [h, r, rb, l, lr]: [f64; 5], large_target: u32) {
    let name = target.name();
    println!(
        "{name} median: http ingest {h:.0} strides/s; raw 1 row/INSERT {r:.0} rows/s (ingest/raw {:.2}); raw 10 rows/INSERT {rb:.0} rows/s (ingest/raw {:.2})",
        h / r,
        h / rb
    );
    println!(
        "{name} median, batches of 500: http ingest {l:.0} strides/s (target >= {large_target}); raw, the writer's INSERT of 500 rows {lr:.0} rows/s (ingest/raw {:.2})",
        l / lr
    );
}

#[tokio::main]
async fn main() {
    common::announce();
    let (large_clients, large_batches) = large_sizes();
    println!(
        "ingest: {} clients x {} batches of {BATCH} strides, and {large_clients} clients x {large_batches} batches of {LARGE_BATCH}, over HTTP; {} runs per backend",
        clients(),
        batches_per_client(),
        runs()
    );
    // `STRIDER_BENCH_BACKENDS=postgres` (or `sqlite`) measures one of the two
    let only = std::env::var("STRIDER_BENCH_BACKENDS").unwrap_or_default();
    let wants = |name: &str| only.is_empty() || only.split(',').any(|b| b.trim() == name);
    let sqlite = if wants("sqlite") {
        let m = measure(Target::Sqlite).await;
        report(Target::Sqlite, m, 100_000);
        Some(m)
    } else {
        None
    };
    if !wants("postgres") {
        return;
    }
    // a cluster of its own, fsync on: commits wait for the disk as in production
    match Cluster::start(true) {
        Ok(cluster) => {
            let cluster: &'static Cluster = Box::leak(Box::new(cluster));
            let pg = measure(Target::Postgres(cluster)).await;
            if let Some(m) = sqlite {
                report(Target::Sqlite, m, 100_000);
            }
            report(Target::Postgres(cluster), pg, 50_000);
        }
        Err(e) => println!("postgres: not measured: {e}"),
    }
}
