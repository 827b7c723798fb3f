//! `strider-agent run`: the live agent's flags, turned into a checked
//! [`RunConfig`](strider_agent::run::RunConfig), and the line it ends with. The default
//! outbox folder is named after the responder and a hash of the server's URL.

use super::UnitArgs;
use super::settings::TrackerArgs;
use anyhow::{Context, Result};
use clap::Args;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Duration;
use strider_agent::run::source::{Source, Speed};
use strider_agent::run::{Backoff, RunConfig, UploadConfig};

#[derive(Debug, Args)]
pub(crate) struct RunCmd {
    /// The server's base URL, such as http://127.0.0.1:8080. Repeat it (or separate URLs
    /// with commas in STRIDER_SERVER) for several instances of one server on one database:
    /// the agent moves to the next when one fails, in the same session.
    #[arg(
        long,
        env = "STRIDER_SERVER",
        value_parser = super::parse::server_url,
        value_delimiter = ',',
        required = true
    )]
    server: Vec<reqwest::Url>,
    /// The certificate authority (PEM, one certificate or a bundle) that signed the server's
    /// certificate, for an incident's own PKI (or `strider-server tls-cert`'s ca.pem):
    /// trusted alone, instead of the system's roots.
    #[arg(long, env = "STRIDER_CA_CERT")]
    ca_cert: Option<PathBuf>,
    /// Allow an http:// server beyond loopback (the token and every position then travel
    /// in clear text; for a TLS-terminating proxy on the same host, say).
    #[arg(long, env = "STRIDER_ALLOW_PLAIN_HTTP")]
    allow_plain_http: bool,
    /// The agent's bearer token (`strider-server token create --role agent --responder NAME`).
    #[arg(long, env = "STRIDER_TOKEN", hide_env_values = true)]
    token: String,
    /// The responder this agent tracks (the token's).
    #[arg(long, env = "STRIDER_RESPONDER")]
    responder: strider_protocol::ResponderName,
    /// The building entrance (by name, as the commander set it) the responder goes in at:
    /// the session starts there. Without it a session starts where the last one ended.
    #[arg(long, env = "STRIDER_ENTRANCE")]
    entrance: Option<String>,
    /// Samples: a CSV file, `-` for stdin, `serial:DEVICE` (CSV rows; for example
    /// serial:/dev/ttyUSB0), `sim:PATH` (a simulated walk: square, rectangle, j, figure8,
    /// ...), or a sensor in its own protocol: `mip:DEVICE` (MicroStrain 3DM-GX5/CX5/GX3),
    /// `osc-udp:ADDR:PORT` or `osc-serial:DEVICE` (x-io NGIMU). A sensor's units are its
    /// protocol's (the unit flags are for CSV), its time is its own clock.
    #[arg(long, env = "STRIDER_SOURCE")]
    source: Source,
    /// Replay speed of files and simulations: 1 = real time, 10 = ten times faster, max.
    #[arg(long, default_value = "1", env = "STRIDER_SPEED")]
    speed: Speed,
    /// Baud rate of a serial source.
    #[arg(long, default_value_t = 115_200, env = "STRIDER_BAUD")]
    baud: u32,
    /// For a `mip:` source: first configure the sensor (3DM-GX5/CX5: IMU base rate 1000 Hz)
    /// to stream scaled accelerometer, gyroscope, magnetometer and its reference timestamp
    /// at this rate (Hz). Without it the sensor streams as it was configured (MIP Monitor,
    /// SensorConnect).
    #[arg(long, env = "STRIDER_MIP_RATE", value_parser = clap::value_parser!(u16).range(1..=1000))]
    mip_rate: Option<u16>,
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
    /// Give up (exit 4) when no request succeeded for this long (30s, 5m; a plain number is
    /// seconds; default: never).
    #[arg(long, env = "STRIDER_GIVE_UP_AFTER", value_parser = super::parse::seconds)]
    give_up_after: Option<Duration>,
    /// Most strides in one batch.
    #[arg(long, default_value_t = 20, env = "STRIDER_BATCH_MAX")]
    batch_max: usize,
    /// Longest a stride waits for its batch (ms, or a duration such as 1s).
    #[arg(long, default_value = "500", env = "STRIDER_BATCH_INTERVAL_MS", value_parser = super::parse::millis)]
    batch_interval_ms: Duration,
    /// Heartbeat (an empty batch) after this much silence (ms, or a duration such as 2s).
    #[arg(long, default_value = "1000", env = "STRIDER_HEARTBEAT_MS", value_parser = super::parse::millis)]
    heartbeat_ms: Duration,
    /// Timeout of one request (s, or a duration such as 500ms).
    #[arg(long, default_value = "5", env = "STRIDER_REQUEST_TIMEOUT", value_parser = super::parse::seconds)]
    request_timeout: Duration,
    /// Longest wait between retries (ms, or a duration such as 5s); waits double from 100 ms
    /// up to it, with jitter.
    #[arg(long, default_value = "2000", env = "STRIDER_MAX_BACKOFF_MS", value_parser = super::parse::millis)]
    max_backoff_ms: Duration,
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

    /// The run's settings, checked.
    fn config(&self) -> Result<RunConfig> {
        anyhow::ensure!(self.batch_max >= 1, "--batch-max must be at least 1");
        anyhow::ensure!(
            self.outbox_max_strides >= 1,
            "--outbox-max-strides must be at least 1"
        );
        let tracker = self.tracker.config()?;
        anyhow::ensure!(
            !self.request_timeout.is_zero(),
            "--request-timeout must be more than 0 s: every request would time out"
        );
        for url in self.server.iter().filter(|u| u.scheme() == "http") {
            if super::parse::is_loopback(url) {
                continue;
            }
            anyhow::ensure!(
                self.allow_plain_http,
                "--server {url}: plain http beyond loopback sends the token and every position \
                 in clear text; use https:// (with --ca-cert for the incident's authority), or \
                 say --allow-plain-http"
            );
            tracing::warn!(server = %url, "plain http beyond loopback: the token and positions travel in clear text");
        }
        let ca_certs = match &self.ca_cert {
            None => Vec::new(),
            Some(path) => {
                let pem = std::fs::read(path)
                    .with_context(|| format!("--ca-cert {}: cannot read it", path.display()))?;
                // a bundle (an intermediate and its root, say): every certificate in it
                let certs = reqwest::Certificate::from_pem_bundle(&pem).with_context(|| {
                    format!("--ca-cert {}: not a PEM certificate", path.display())
                })?;
                anyhow::ensure!(
                    !certs.is_empty(),
                    "--ca-cert {}: no CERTIFICATE block in the file",
                    path.display()
                );
                certs
            }
        };
        Ok(RunConfig {
            source: self.source.clone(),
            baud: self.baud,
            mip_rate_hz: self.mip_rate,
            speed: self.speed,
            units: self.units.units(),
            tracker,
            outbox_dir: self.outbox_dir(),
            outbox_max_strides: self.outbox_max_strides,
            segment_strides: self.outbox_segment_strides.max(1),
            upload: UploadConfig {
                servers: self.server.clone(),
                token: self.token.clone(),
                responder: self.responder.clone(),
                entrance: self.entrance.clone(),
                batch_max: self.batch_max,
                batch_interval: self.batch_interval_ms,
                heartbeat: self.heartbeat_ms.max(Duration::from_millis(1)),
                give_up_after: self.give_up_after,
                request_timeout: self.request_timeout,
                backoff: Backoff {
                    initial: Duration::from_millis(100),
                    max: self.max_backoff_ms.max(Duration::from_millis(100)),
                },
                ca_certs,
            },
            status_line: self.status_line(),
        })
    }

    fn outbox_dir(&self) -> PathBuf {
        self.outbox
            .clone()
            .unwrap_or_else(|| default_outbox(self.responder.as_str(), &self.server[0]))
    }
}

/// Runs `run` (logging is set up by `main`).
pub(crate) fn run(cmd: &RunCmd) -> Result<()> {
    let config = cmd.config()?;
    let summary = strider_agent::run::run(&config)
        .with_context(|| format!("{} (outbox {})", cmd.source, config.outbox_dir.display()))?;
    if config.status_line {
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

/// `$XDG_STATE_HOME/strider-agent/outbox/RESPONDER-SERVERHASH`, the hash of the URL
/// without its trailing `/` (as typed before URLs were parsed: `http://host:8080`).
fn default_outbox(responder: &str, server: &reqwest::Url) -> PathBuf {
    let base = std::env::var_os("XDG_STATE_HOME")
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".local").join("state")))
        .unwrap_or_else(|| PathBuf::from("."));
    let server = server.as_str().trim_end_matches('/');
    base.join("strider-agent")
        .join("outbox")
        .join(format!("{responder}-{:08x}", fnv1a(server) as u32))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_outbox_of_a_server_keeps_the_name_it_had_before_urls_were_parsed() {
        let url = super::super::parse::server_url("http://127.0.0.1:8080").unwrap();
        let dir = default_outbox("ana", &url);
        let name = dir.file_name().unwrap().to_string_lossy().into_owned();
        assert_eq!(
            name,
            format!("ana-{:08x}", fnv1a("http://127.0.0.1:8080") as u32)
        );
    }
}
