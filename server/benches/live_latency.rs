//! Ingest-to-live-feed latency: 200 agents posting one stride every 500 ms (2 strides/s
//! each, 400 strides/s in all) while a commander watches `/api/v1/live`; the latency of a
//! stride is from just before its POST is sent to the arrival of its `position` delta.
//! Five rounds of 15 s, each on a fresh server; the figure is the median of the rounds.
//!
//! The baseline, in the same rounds: a thread that sleeps 1 ms at a time records every
//! wake-up more than 5 ms late. Such a stall is the machine (the virtual CPU not running),
//! not the server (a thread that only spins sees the same gaps), and it puts a floor under
//! any tail latency.
//!
//! `cargo bench -p strider-server --bench live_latency` (release profile).
//! `STRIDER_BENCH_SMOKE=1` (see `common::smoke`): 5 agents x 4 strides, one round.

mod common;

use futures_util::StreamExt;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

const PERIOD: Duration = Duration::from_millis(500);

#[tokio::main]
async fn main() {
    common::announce();
    let agents: usize = common::sized(200, 5);
    let strides_per_agent: u64 = common::sized(30, 4);
    let rounds: usize = common::sized(5, 1);
    println!(
        "live latency: {agents} agents x 2 strides/s for {} s, {rounds} rounds",
        strides_per_agent as f64 * PERIOD.as_secs_f64()
    );
    let mut p99s = Vec::new();
    for round in 1..=rounds {
        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let probe = common::spin_probe(Arc::clone(&stop));
        let started = Instant::now();
        let lat = one_round(agents, strides_per_agent).await;
        let elapsed = started.elapsed().as_secs_f64();
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let mut gaps = probe.join().expect("probe");
        gaps.sort_by(f64::total_cmp);
        let p99 = common::percentile(&lat, 0.99);
        p99s.push(p99);
        println!(
            "  round {round}: {} positions: p50 {:.2} ms, p90 {:.2} ms, p99 {:.2} ms, max {:.2} ms | \
             machine: {} stalls > 5 ms, {:.1} % of the time, longest {:.0} ms",
            lat.len(),
            common::percentile(&lat, 0.50),
            common::percentile(&lat, 0.90),
            p99,
            lat[lat.len() - 1],
            gaps.len(),
            gaps.iter().sum::<f64>() / 10.0 / elapsed,
            gaps.last().copied().unwrap_or(0.0),
        );
    }
    p99s.sort_by(f64::total_cmp);
    println!(
        "  median p99 over {rounds} rounds: {:.2} ms (target <= 50 ms)",
        p99s[rounds / 2]
    );
}

/// One round on a fresh server, `agents` agents posting `strides_per_agent` strides each:
/// the latencies (ms, sorted) of every stride after each agent's first (whose latency
/// includes setting up its connection).
async fn one_round(agents: usize, strides_per_agent: u64) -> Vec<f64> {
    let bench = common::start(agents).await;
    let http = reqwest::Client::builder()
        .pool_max_idle_per_host(agents)
        .build()
        .expect("client");
    let mut sessions = Vec::new();
    for (name, token) in &bench.agents {
        sessions.push((
            name.clone(),
            common::open_session(&http, &bench.base, name, token).await,
            token.clone(),
        ));
    }
    let sent: Arc<Mutex<HashMap<(String, u64), Instant>>> = Arc::default();
    let url = format!("ws://{}/api/v1/live?token={}", bench.addr, bench.commander);
    let (mut ws, _) = tokio_tungstenite::connect_async(url)
        .await
        .expect("live feed");
    let expected = agents as u64 * strides_per_agent;
    let watcher = {
        let sent = Arc::clone(&sent);
        tokio::spawn(async move {
            let mut latencies = Vec::with_capacity(expected as usize);
            let mut snapshots = 0;
            while (latencies.len() as u64) < expected {
                let Ok(Some(Ok(m))) =
                    tokio::time::timeout(Duration::from_secs(10), ws.next()).await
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
                        if let Some(t0) = sent.lock().unwrap().get(&key) {
                            latencies.push((key.1, now.duration_since(*t0).as_secs_f64() * 1e3));
                        }
                    }
                    Some("snapshot") => snapshots += 1,
                    _ => {}
                }
            }
            (latencies, snapshots)
        })
    };
    let mut posting = Vec::new();
    for (k, (name, id, token)) in sessions.into_iter().enumerate() {
        let url = format!("{}/api/v1/sessions/{id}/strides", bench.base);
        // spread the agents over the period
        let delay = PERIOD * k as u32 / agents as u32;
        posting.push(tokio::spawn(common::paced_agent(
            http.clone(),
            url,
            token,
            name,
            delay,
            PERIOD,
            strides_per_agent,
            Arc::clone(&sent),
        )));
    }
    for a in posting {
        assert_eq!(a.await.expect("agent"), 0, "every POST answered 200");
    }
    let (seen, snapshots) = watcher.await.expect("watcher");
    let _ = bench.stop.send(());
    let _ = bench.task.await;
    assert_eq!(
        seen.len() as u64,
        expected,
        "every position reaches the feed"
    );
    assert_eq!(snapshots, 1, "no client lagged into a fresh snapshot");
    let mut lat: Vec<f64> = seen
        .iter()
        .filter(|(s, _)| *s > 1)
        .map(|(_, l)| *l)
        .collect();
    lat.sort_by(f64::total_cmp);
    lat
}
