//! `strider-demo`: the whole system on one machine, no hardware and no download. It runs
//! the server in-process and agents as real HTTP clients walking simulated (or recorded)
//! walks; it lives in its own crate so that the server links no agent, simulator or
//! tracker.
//!
//! ```text
//! strider-demo --listen 127.0.0.1:8080 --agents 4 --speed 1
//! ```

mod demo;

use clap::Parser;
use std::path::PathBuf;
use strider_agent::run::source::Speed;

/// The whole Strider system on one machine: a server and simulated responders.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    /// Address to listen on (port 0 picks a free port).
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: std::net::SocketAddr,
    /// Number of agents (responders), 1 to 64.
    #[arg(long, default_value_t = 4)]
    agents: usize,
    /// Replay speed: 1 = real time, 10 = ten times faster, `max` = as fast as it tracks
    /// (as `strider-agent run --speed`).
    #[arg(long, default_value = "1")]
    speed: Speed,
    /// A recorded walk (IMU CSV) to replay instead of the simulated ones; repeatable.
    #[arg(long = "source")]
    sources: Vec<PathBuf>,
    /// SQLite database file (default: a file in a fresh temporary folder).
    #[arg(long)]
    db: Option<PathBuf>,
}

#[tokio::main]
async fn main() {
    strider_server::init_logging();
    let cli = Cli::parse();
    let options = demo::DemoOptions {
        listen: cli.listen,
        agents: cli.agents,
        speed: cli.speed,
        sources: cli.sources,
        db: cli.db,
    };
    if let Err(e) = demo::run(options, strider_server::shutdown_signal()).await {
        eprintln!("strider-demo: error: {e:#}");
        std::process::exit(1);
    }
}
