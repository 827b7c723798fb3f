//! The dashboard's frame rate with a large incident, in headless Chromium: 200 responders
//! with an hour of trail each (3,600 strides, 720,000 points in all) over a 4000 x 4000
//! pixel floor plan, panned and zoomed through three octaves each way, 150 frames a run.
//! The figure is the median of five runs; the baseline, in the same browser and the same
//! run, is the same pan and zoom over an empty plan (what the browser's frame clock allows
//! at all). The target is 30 frames/s or more. It prints the machine it ran on.
//!
//! `cargo bench -p strider-server --bench dashboard` (needs `/usr/bin/chromium` and
//! `/usr/bin/chromedriver`).
//!
//! `STRIDER_BENCH_SMOKE=1` (see `common::smoke`): 5 responders x 60 strides over a 500 px
//! plan, 10 frames, one run of each.

#[path = "../tests/it/browser/mod.rs"]
mod browser;
mod common;

use fantoccini::{Client, Locator};
use serde_json::Value;
use std::time::Duration;

/// The sizes of a run: full, or [`common::smoke`]'s.
struct Sizes {
    responders: u64,
    strides: u64,
    plan_px: u32,
    frames: u64,
    runs: usize,
    /// Runs of each breakdown (without trails, without labels).
    breakdown_runs: usize,
}

fn sizes() -> Sizes {
    common::sized(
        Sizes {
            responders: 200,
            strides: 3600,
            plan_px: 4000,
            frames: 150,
            runs: 5,
            breakdown_runs: 3,
        },
        Sizes {
            responders: 5,
            strides: 60,
            plan_px: 500,
            frames: 10,
            runs: 1,
            breakdown_runs: 1,
        },
    )
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let chromium = std::process::Command::new(browser::CHROMIUM)
        .arg("--version")
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_else(|| "unknown Chromium".into());
    format!("{cpu}, {cores} cores, {chromium} headless (software rendering)")
}

async fn runs(c: &Client, label: &str, opts: &str, frames: u64, n: usize) -> f64 {
    let mut fps = Vec::new();
    for _ in 0..n {
        let out: Value = tokio::time::timeout(
            Duration::from_secs(120),
            c.execute_async(
                &format!(
                    "const done = arguments[arguments.length - 1]; \
                     window.__strider.benchmark({frames}, {opts}).then(done);"
                ),
                vec![],
            ),
        )
        .await
        .expect("a run in time")
        .expect("a run");
        eprintln!("{label}: {out}");
        fps.push(out["fps"].as_f64().unwrap_or(0.0));
    }
    let median = common::median(fps.clone());
    println!("{label}: median {median:.1} frames/s (runs {fps:.1?})");
    median
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    common::announce();
    let Sizes {
        responders,
        strides,
        plan_px,
        frames,
        runs: n,
        breakdown_runs,
    } = sizes();
    if !browser::tools_present() {
        std::process::exit(2);
    }
    let bench = common::start(0).await;
    let tmp = tempfile::tempdir().expect("tempdir");
    let driver = browser::start_driver(&tmp.path().join("chromedriver.log")).await;
    let c = browser::browser(&driver, &tmp.path().join("profile")).await;
    c.set_window_size(1400, 900).await.expect("window size");
    c.goto(&bench.base).await.expect("open the page");
    c.find(Locator::Id("token"))
        .await
        .expect("login form")
        .send_keys(&bench.commander)
        .await
        .expect("token");
    c.find(Locator::Id("login-button"))
        .await
        .expect("login button")
        .click()
        .await
        .expect("log in");
    tokio::time::sleep(Duration::from_secs(1)).await;
    c.execute("window.__strider.setTrail(0);", vec![])
        .await
        .expect("trail");
    let plan: Value = tokio::time::timeout(
        Duration::from_secs(60),
        c.execute_async(
            &format!(
                "const done = arguments[arguments.length - 1]; \
                 window.__strider.injectPlan({plan_px}).then(done);"
            ),
            vec![],
        ),
    )
    .await
    .expect("plan in time")
    .expect("plan");
    eprintln!("plan: {plan}");
    let baseline = runs(&c, "baseline: the plan, no responders", "{}", frames, n).await;
    let points = c
        .execute(
            &format!("return window.__strider.injectSynthetic({responders}, {strides});"),
            vec![],
        )
        .await
        .expect("inject");
    let label = format!(
        "{responders} responders x {strides} strides ({points} points) over a \
         {plan_px} x {plan_px} px plan"
    );
    let fps = runs(&c, &label, "{}", frames, n).await;
    // where the time goes: the same without the trails, and without the labels
    runs(
        &c,
        "  without trails",
        "{noTrails: true}",
        frames,
        breakdown_runs,
    )
    .await;
    runs(
        &c,
        "  without labels",
        "{noText: true}",
        frames,
        breakdown_runs,
    )
    .await;
    println!("machine: {}", machine());
    println!(
        "dashboard: {fps:.1} frames/s against a baseline of {baseline:.1} (target 30): {}",
        if fps >= 30.0 { "met" } else { "NOT met" }
    );
    let _ = c.close().await;
    drop(driver);
    let _ = bench.stop.send(());
    let _ = bench.task.await;
}
