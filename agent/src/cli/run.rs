//! `strider-agent run`: the live agent's flags, turned into a checked
//! [`RunConfig`](strider_agent::run::RunConfig), and the line it ends with. The default
//! outbox folder is named after the responder and a hash of the server's URL.

use super::UnitArgs;
use super::settings::TrackerArgs;
use anyhow::{Context, Result};
use clap::Args;
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub(crate) struct RunCmd {
    /// The server's base URL, such as http://127.0.0.1:8080.
    #[arg(long, env = "STRIDER_SERVER")]
    server: String,
    /// The agent's bearer token (`strider-server token create --role agent --responder NAME`).
    #[arg(long, env = "STRIDER_TOKEN", hide_env_values = true)]
    token: String,
    /// The responder this agent tracks (the token's).
    #[arg(long, env = "STRIDER_RESPONDER")]
    responder: String,
    /// The building entrance (by name, as the commander set it) the responder goes in at:
    /// the session starts there. Without it a session starts where the last one ended.
    #[arg(long, env = "STRIDER_ENTRANCE")]
    entrance: Option<String>,
    /// Samples: a CSV file, `-` for stdin, `serial:DEVICE` (for example
    /// serial:/dev/ttyUSB0) or `sim:PATH` (a simulated walk: square, rectangle, j, figure8, ...).
    #[arg(long, env = "STRIDER_SOURCE")]
    source: strider_agent::run::source::Source,
    /// Replay speed of files and simulations: 1 = real time, 10 = ten times faster, max.
    #[arg(long, default_value = "1", env = "STRIDER_SPEED")]
    speed: strider_agent::run::source::Speed,
    /// Baud rate of a serial source.
    #[arg(long, default_value_t = 115_200, env = "STRIDER_BAUD")]
    baud: u32,
    /// The outbox folder (default: $XDG_STATE_HOME/strider-agent/outbox/RESPONDER-SERVERHASH).
    #[arg(long, env = "STRIDER_OUTBOX")]
    outbox: Option<PathBuf>,
    /// Most unacknowledged strides in the outbox; when reached, reading the source pauses
    /// (loudly) until the server acknowledges. Nothing is dropped.
    #[arg(long, default_value_t = 100_000, env = "STRIDER_OUTBOX_MAX_STRIDES")]
    outbox_max_strides: usize,
    /// Strides per outbox segment file.
    #[arg(long, default_value_t = strider_agent::run::outbox::DEFAULT_SEGMENT_STRIDES, env = "STRIDER_OUTBOX_SEGMENT_STRIDES", hide = true)]
    outbox_segment_strides: usize,
    /// Give up (exit 4) when no request succeeded for this long (s; default: never).
    #[arg(long, env = "STRIDER_GIVE_UP_AFTER")]
    give_up_after: Option<f64>,
    /// Most strides in one batch.
    #[arg(long, default_value_t = 20, env = "STRIDER_BATCH_MAX")]
    batch_max: usize,
    /// Longest a stride waits for its batch (ms).
    #[arg(long, default_value_t = 500, env = "STRIDER_BATCH_INTERVAL_MS")]
    batch_interval_ms: u64,
    /// Heartbeat (an empty batch) after this much silence (ms).
    #[arg(long, default_value_t = 1000, env = "STRIDER_HEARTBEAT_MS")]
    heartbeat_ms: u64,
    /// Timeout of one request (s).
    #[arg(long, default_value_t = 5.0, env = "STRIDER_REQUEST_TIMEOUT")]
    request_timeout: f64,
    /// Longest wait between retries (ms); waits double from 100 ms up to it, with jitter.
    #[arg(long, default_value_t = 2000, env = "STRIDER_MAX_BACKOFF_MS")]
    max_backoff_ms: u64,
    /// No live status line, even on a terminal (logs instead).
    #[arg(long, env = "STRIDER_NO_STATUS")]
    no_status: bool,
    #[command(flatten)]
    units: UnitArgs,
    #[command(flatten)]
    pub(crate) tracker: TrackerArgs,
}

impl RunCmd {
    /// Whether to draw a live status line: stderr is a terminal and it was not refused.
    pub(crate) fn status_line(&self) -> bool {
        !self.no_status && std::io::stderr().is_terminal()
    }
}

/// Runs `run` (logging is set up by `main`).
pub(crate) fn run(cmd: &RunCmd) -> Result<()> {
    use std::time::Duration;
    use strider_agent::run::{Backoff, RunConfig, UploadConfig};
    let status_line = cmd.status_line();
    anyhow::ensure!(
        strider_protocol::valid_responder_name(&cmd.responder),
        "--responder {:?}: names are 1 to 64 ASCII letters, digits, '-', '_' or '.'",
        cmd.responder
    );
    anyhow::ensure!(
        cmd.server.starts_with("http://") || cmd.server.starts_with("https://"),
        "--server {:?}: expected a URL such as http://127.0.0.1:8080",
        cmd.server
    );
    anyhow::ensure!(cmd.batch_max >= 1, "--batch-max must be at least 1");
    anyhow::ensure!(
        cmd.outbox_max_strides >= 1,
        "--outbox-max-strides must be at least 1"
    );
    let seconds = |name: &str, s: f64| {
        Duration::try_from_secs_f64(s)
            .with_context(|| format!("--{name} must be a non-negative number of seconds, got {s}"))
    };
    let give_up_after = cmd
        .give_up_after
        .map(|s| seconds("give-up-after", s))
        .transpose()?;
    let outbox_dir = cmd
        .outbox
        .clone()
        .unwrap_or_else(|| default_outbox(&cmd.responder, &cmd.server));
    let config = RunConfig {
        source: cmd.source.clone(),
        baud: cmd.baud,
        speed: cmd.speed,
        units: cmd.units.units(),
        tracker: cmd.tracker.config()?,
        outbox_dir: outbox_dir.clone(),
        outbox_max_strides: cmd.outbox_max_strides,
        segment_strides: cmd.outbox_segment_strides.max(1),
        upload: UploadConfig {
            server: cmd.server.clone(),
            token: cmd.token.clone(),
            responder: cmd.responder.clone(),
            entrance: cmd.entrance.clone(),
            batch_max: cmd.batch_max,
            batch_interval: Duration::from_millis(cmd.batch_interval_ms),
            heartbeat: Duration::from_millis(cmd.heartbeat_ms.max(1)),
            give_up_after,
            request_timeout: seconds("request-timeout", cmd.request_timeout).and_then(|d| {
                anyhow::ensure!(
                    !d.is_zero(),
                    "--request-timeout must be more than 0 s: every request would time out"
                );
                Ok(d)
            })?,
            backoff: Backoff {
                initial: Duration::from_millis(100),
                max: Duration::from_millis(cmd.max_backoff_ms.max(100)),
            },
        },
        status_line,
    };
    let summary = strider_agent::run::run(&config)
        .with_context(|| format!("{} (outbox {})", cmd.source, outbox_dir.display()))?;
    if status_line {
        eprintln!();
    }
    eprintln!(
        "{}{} samples, {} strides, {:.2} m; every stride acknowledged (through seq {}); signed off",
        if summary.stopped { "stopped: " } else { "" },
        summary.samples,
        summary.strides,
        summary.distance_m,
        summary.acked_through
    );
    Ok(())
}

/// FNV-1a, 64 bits: a stable short name for a server URL.
fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// `$XDG_STATE_HOME/strider-agent/outbox/RESPONDER-SERVERHASH`.
fn default_outbox(responder: &str, server: &str) -> PathBuf {
    let base = std::env::var_os("XDG_STATE_HOME")
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".local").join("state")))
        .unwrap_or_else(|| PathBuf::from("."));
    let server = server.trim_end_matches('/');
    base.join("strider-agent")
        .join("outbox")
        .join(format!("{responder}-{:08x}", fnv1a(server) as u32))
}
