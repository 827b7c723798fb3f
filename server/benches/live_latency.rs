//! Ingest-to-live-feed latency: 200 agents posting one stride every 500 ms (2 strides/s
//! each, 400 strides/s in all) while a commander watches `/api/v1/live`; the latency of a
//! stride is from just before its POST is sent to the arrival of its `position` delta.
//!
//! `cargo bench -p strider-server --bench live_latency` (release profile).

mod common;

use futures_util::StreamExt;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

const AGENTS: usize = 200;
const PERIOD: Duration = Duration::from_millis(500);
const STRIDES_PER_AGENT: u64 = 30;

#[tokio::main]
async fn main() {
    let bench = common::start(AGENTS).await;
    let http = reqwest::Client::builder()
        .pool_max_idle_per_host(AGENTS)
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
    let expected = AGENTS as u64 * STRIDES_PER_AGENT;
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
    println!(
        "live latency: {AGENTS} agents x 2 strides/s for {} s",
        STRIDES_PER_AGENT as f64 * PERIOD.as_secs_f64()
    );
    let mut agents = Vec::new();
    for (k, (name, id, token)) in sessions.into_iter().enumerate() {
        let (http, base, sent) = (http.clone(), bench.base.clone(), Arc::clone(&sent));
        agents.push(tokio::spawn(async move {
            // spread the agents over the period
            tokio::time::sleep(PERIOD * k as u32 / AGENTS as u32).await;
            let mut tick = tokio::time::interval(PERIOD);
            let url = format!("{base}/api/v1/sessions/{id}/strides");
            for seq in 1..=STRIDES_PER_AGENT {
                tick.tick().await;
                let body = serde_json::json!({ "strides": [common::stride(seq)] });
                sent.lock()
                    .unwrap()
                    .insert((name.clone(), seq), Instant::now());
                let r = http
                    .post(&url)
                    .bearer_auth(&token)
                    .json(&body)
                    .send()
                    .await
                    .expect("post");
                assert_eq!(r.status(), 200);
            }
        }));
    }
    for a in agents {
        a.await.expect("agent");
    }
    let (seen, snapshots) = watcher.await.expect("watcher");
    let report = |label: &str, mut lat: Vec<f64>| {
        lat.sort_by(f64::total_cmp);
        let pct = |p: f64| {
            lat[((lat.len() as f64 * p).ceil() as usize)
                .saturating_sub(1)
                .min(lat.len() - 1)]
        };
        println!(
            "  {label}: {} positions: p50 {:.2} ms, p90 {:.2} ms, p99 {:.2} ms, max {:.2} ms (target p99 <= 50 ms)",
            lat.len(),
            pct(0.50),
            pct(0.90),
            pct(0.99),
            lat[lat.len() - 1]
        );
    };
    println!(
        "  {} of {expected} positions seen, extra snapshots: {}",
        seen.len(),
        snapshots - 1
    );
    report("all strides", seen.iter().map(|(_, l)| *l).collect());
    report(
        "after each agent's first (connection set-up)",
        seen.iter()
            .filter(|(s, _)| *s > 1)
            .map(|(_, l)| *l)
            .collect(),
    );
    let _ = bench.stop.send(());
    let _ = bench.task.await;
}
