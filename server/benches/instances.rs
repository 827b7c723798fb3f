//! Stride-to-live-feed latency across two instances on one PostgreSQL database: 1000
//! agents posting one stride every 500 ms (2 strides/s each, 2000/s in all), half to
//! instance A and half to B, each agent on a keep-alive connection of its own, while a
//! commander watches `/api/v1/live` on both. A stride's latency is from just before its
//! POST is sent to the arrival of its `position` delta; "across" is a stride posted to one
//! instance and seen on the other (the path through PostgreSQL's LISTEN/NOTIFY), "same" one
//! seen on the instance that took it. Three rounds of 15 s, each on a fresh database with
//! fresh release `strider-server` processes; the figure is the median of the rounds' p99.
//!
//! Reported beside it, as in `live_latency`: the machine's own stalls (a thread sleeping
//! 1 ms at a time, every wake-up more than 5 ms late), and the CPU (% of one core) of the
//! load generator (this process), of each server and of PostgreSQL over the round, all on
//! the same two cores.
//!
//! `cargo bench -p strider-server --bench instances` (release). PostgreSQL is a throwaway
//! cluster of the distribution's packages with fsync on ([`strider_e2e::postgres`]).
//! `STRIDER_BENCH_SMOKE=1` (see `common::smoke`): 6 agents x 4 strides, one round.

use futures_util::{StreamExt, stream};
use std::collections::HashMap;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use strider_e2e::postgres::Cluster;
use strider_server::auth::Role;
use strider_server::store;
use tokio_tungstenite::tungstenite::Message;

mod common;

const PERIOD: Duration = Duration::from_millis(500);

/// Clock ticks per second of `/proc/*/stat`'s times.
fn ticks_per_s() -> f64 {
    Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or(100.0)
}

/// CPU time (ticks) of process `pid`: user + system, with its reaped children's when
/// `children` (PostgreSQL's postmaster reaps its backends).
fn cpu_ticks(pid: &str, children: bool) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // the fields after the command's closing parenthesis; utime is field 14 of the line
    let Some((_, rest)) = stat.rsplit_once(") ") else {
        return 0;
    };
    let f: Vec<u64> = rest
        .split_whitespace()
        .map(|x| x.parse().unwrap_or(0))
        .collect();
    let (utime, stime, cutime, cstime) = (f[11], f[12], f[13], f[14]);
    utime + stime + if children { cutime + cstime } else { 0 }
}

/// CPU time (ticks) of every process named `postgres`: the throwaway cluster's (nothing
/// else here runs PostgreSQL).
fn postgres_ticks() -> u64 {
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return 0;
    };
    dir.filter_map(Result::ok)
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|p| p.bytes().all(|b| b.is_ascii_digit()))
        .filter(|p| {
            std::fs::read_to_string(format!("/proc/{p}/comm")).is_ok_and(|c| c.trim() == "postgres")
        })
        .map(|p| cpu_ticks(&p, false))
        .sum()
}

/// What one round measured.
struct Round {
    across: Vec<f64>,
    same: Vec<f64>,
    errors: u64,
    missing: u64,
    lagged: u64,
    /// CPU, % of one core: generator, server A, server B, PostgreSQL.
    cpu: [f64; 4],
    stalls: Vec<f64>,
    secs: f64,
}

/// When each position arrived, by responder and seq.
type Arrivals = HashMap<(String, u64), Instant>;

/// A live feed on `addr` that records the arrival of every position, by responder and
/// seq, until it has `expected` or hears nothing for 10 s.
fn watch(addr: &str, token: &str, expected: usize) -> tokio::task::JoinHandle<(Arrivals, u64)> {
    let url = format!("ws://{addr}/api/v1/live?token={token}");
    tokio::spawn(async move {
        let (mut ws, _) = tokio_tungstenite::connect_async(url)
            .await
            .expect("live feed");
        let mut seen = HashMap::with_capacity(expected);
        let mut snapshots = 0u64;
        while seen.len() < expected {
            let Ok(Some(Ok(m))) = tokio::time::timeout(Duration::from_secs(10), ws.next()).await
            else {
                break;
            };
            let now = Instant::now();
            let Message::Text(t) = m else { continue };
            let v: serde_json::Value = serde_json::from_str(t.as_str()).expect("json");
            match v["type"].as_str() {
                Some("position") => {
                    let key = (
                        v["responder"].as_str().unwrap_or_default().to_owned(),
                        v["stride_seq"].as_u64().unwrap_or(0),
                    );
                    seen.entry(key).or_insert(now);
                }
                Some("snapshot") => snapshots += 1,
                _ => {}
            }
        }
        // the first snapshot is the feed's start; any more is a client that lagged
        (seen, snapshots.saturating_sub(1))
    })
}

/// One round: `agents` agents posting `strides_per_agent` strides each.
async fn one_round(cluster: &Cluster, tick: f64, agents: usize, strides_per_agent: u64) -> Round {
    let db = cluster.database();
    let http = reqwest::Client::new();
    let (commander, tokens) = {
        let mut conn = store::open_writer(db.parse::<store::Backend>().expect("a URL"))
            .await
            .expect("open");
        let commander = store::create_token(conn.conn(), Role::Commander, None, 0)
            .await
            .expect("token");
        let mut tokens = Vec::new();
        for k in 0..agents {
            let name = format!("r{k:04}");
            let t = store::create_token(conn.conn(), Role::Agent, Some(&name), 0)
                .await
                .expect("token");
            tokens.push((name, t));
        }
        conn.close().await.expect("close");
        (commander, tokens)
    };
    let (a, addr_a, _) = common::serve_binary(&db, &http).await;
    let (b, addr_b, _) = common::serve_binary(&db, &http).await;
    let addrs = [addr_a.clone(), addr_b.clone()];
    // every agent its own client (its own keep-alive connection), and its session, on its
    // instance: even agents on A, odd on B
    let sessions: Vec<(String, String, usize, reqwest::Client, i64)> =
        stream::iter(tokens.into_iter().enumerate())
            .map(|(k, (name, token))| {
                let base = format!("http://{}", addrs[k % 2]);
                async move {
                    let client = reqwest::Client::builder()
                        .pool_max_idle_per_host(1)
                        .build()
                        .expect("client");
                    let id = common::open_session(&client, &base, &name, &token).await;
                    (name, token, k % 2, client, id)
                }
            })
            .buffer_unordered(32)
            .collect()
            .await;
    let instance_of: HashMap<String, usize> = sessions
        .iter()
        .map(|(n, _, i, _, _)| (n.clone(), *i))
        .collect();
    let expected = agents * strides_per_agent as usize;
    let watchers = [
        watch(&addr_a, &commander, expected),
        watch(&addr_b, &commander, expected),
    ];
    // let both feeds subscribe before the first stride
    tokio::time::sleep(Duration::from_millis(500)).await;

    let stop_probe = Arc::new(AtomicBool::new(false));
    let probe = common::spin_probe(Arc::clone(&stop_probe));
    let ticks0 = [
        cpu_ticks("self", false),
        cpu_ticks(&a.id().to_string(), false),
        cpu_ticks(&b.id().to_string(), false),
        postgres_ticks(),
    ];
    let started = Instant::now();
    let sent: Arc<Mutex<HashMap<(String, u64), Instant>>> =
        Arc::new(Mutex::new(HashMap::with_capacity(expected)));
    let mut tasks = Vec::new();
    for (k, (name, token, instance, client, id)) in sessions.into_iter().enumerate() {
        let url = format!("http://{}/api/v1/sessions/{id}/strides", addrs[instance]);
        // spread the agents over the period
        let delay = PERIOD * k as u32 / agents as u32;
        tasks.push(tokio::spawn(common::paced_agent(
            client,
            url,
            token,
            name,
            delay,
            PERIOD,
            strides_per_agent,
            Arc::clone(&sent),
        )));
    }
    let mut errors = 0;
    for t in tasks {
        errors += t.await.expect("agent");
    }
    let secs = started.elapsed().as_secs_f64();
    let ticks1 = [
        cpu_ticks("self", false),
        cpu_ticks(&a.id().to_string(), false),
        cpu_ticks(&b.id().to_string(), false),
        postgres_ticks(),
    ];
    stop_probe.store(true, Ordering::Relaxed);
    let mut stalls = probe.join().expect("probe");
    stalls.sort_by(f64::total_cmp);
    let mut feeds = Vec::new();
    for w in watchers {
        feeds.push(w.await.expect("watcher"));
    }
    common::stop(a);
    common::stop(b);
    let sent = sent.lock().unwrap();
    let (mut across, mut same, mut missing, mut lagged) = (Vec::new(), Vec::new(), 0, 0);
    for (feed, (seen, snapshots)) in feeds.iter().enumerate() {
        lagged += snapshots;
        for (key, t0) in sent.iter() {
            let Some(t1) = seen.get(key) else {
                missing += 1;
                continue;
            };
            // an agent's first stride also pays for its connection's first use
            if key.1 == 1 {
                continue;
            }
            let ms = t1.saturating_duration_since(*t0).as_secs_f64() * 1e3;
            if instance_of[&key.0] == feed {
                same.push(ms);
            } else {
                across.push(ms);
            }
        }
    }
    across.sort_by(f64::total_cmp);
    same.sort_by(f64::total_cmp);
    let cpu = std::array::from_fn(|i| (ticks1[i] - ticks0[i]) as f64 / tick / secs * 100.0);
    Round {
        across,
        same,
        errors,
        missing,
        lagged,
        cpu,
        stalls,
        secs,
    }
}

#[tokio::main]
async fn main() {
    if std::env::args().any(|a| a == "--list") {
        println!("instances: benchmark");
        return;
    }
    common::announce();
    let agents: usize = common::sized(1000, 6);
    let strides_per_agent: u64 = common::sized(30, 4);
    let rounds: usize = common::sized(3, 1);
    let cluster = Cluster::start(true).unwrap_or_else(|e| panic!("no PostgreSQL: {e}"));
    let tick = ticks_per_s();
    println!(
        "instances: {agents} agents x 2 strides/s for {} s over two instances on one PostgreSQL, {rounds} rounds",
        strides_per_agent as f64 * PERIOD.as_secs_f64()
    );
    let (mut p99_across, mut p99_same, mut failures) = (Vec::new(), Vec::new(), 0);
    for round in 1..=rounds {
        let r = one_round(&cluster, tick, agents, strides_per_agent).await;
        println!(
            "  round {round}: across {} positions: p50 {:.2} ms, p90 {:.2} ms, p99 {:.2} ms, max {:.2} ms | \
             same instance {}: p50 {:.2} ms, p99 {:.2} ms",
            r.across.len(),
            common::percentile(&r.across, 0.50),
            common::percentile(&r.across, 0.90),
            common::percentile(&r.across, 0.99),
            r.across.last().copied().unwrap_or(f64::NAN),
            r.same.len(),
            common::percentile(&r.same, 0.50),
            common::percentile(&r.same, 0.99),
        );
        println!(
            "           errors {} | positions missing {} | feeds lagged {} | CPU % of one core: generator {:.0}, server A {:.0}, server B {:.0}, PostgreSQL {:.0} | machine: {} stalls > 5 ms, {:.1} % of {:.1} s, longest {:.0} ms",
            r.errors,
            r.missing,
            r.lagged,
            r.cpu[0],
            r.cpu[1],
            r.cpu[2],
            r.cpu[3],
            r.stalls.len(),
            r.stalls.iter().sum::<f64>() / 10.0 / r.secs,
            r.secs,
            r.stalls.last().copied().unwrap_or(0.0),
        );
        failures += r.errors + r.missing + r.lagged;
        p99_across.push(common::percentile(&r.across, 0.99));
        p99_same.push(common::percentile(&r.same, 0.99));
    }
    p99_across.sort_by(f64::total_cmp);
    p99_same.sort_by(f64::total_cmp);
    println!(
        "median p99 over {rounds} rounds: across instances {:.2} ms (target <= 100 ms), same instance {:.2} ms; errors + missing + lagged over all rounds: {failures} (target 0)",
        p99_across[rounds / 2],
        p99_same[rounds / 2]
    );
    assert_eq!(failures, 0, "errors, missing positions or lagged feeds");
}
