//! `strider-server`: serves the tracking API until SIGINT or SIGTERM, creates tokens, or
//! checks a running server's health. (The one-command demo is `strider-demo`.)
//!
//! ```text
//! strider-server --listen 127.0.0.1:8080 --db strider.db
//! strider-server --db strider.db token create --role agent --responder ana
//! strider-server --db strider.db token create --role commander
//! strider-server healthcheck --url http://127.0.0.1:8080/healthz
//! ```
//!
//! Addresses and names are parsed where clap reads them (`SocketAddr`, `ResponderName`).
//! The timings stay plain seconds in flags that name their unit (`--stale-s 5`), the form
//! the compose file and the READMEs use: the agent's duration parser lives in the agent,
//! which this binary does not link.

mod bootstrap;
mod healthcheck;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::time::Duration;
use strider_server::auth::Role;
use strider_server::clock::{Clock, SystemClock};
use strider_server::{Config, Timings, store};

/// The Strider tracking server.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    /// Address to listen on (port 0 picks a free port).
    #[arg(long, env = "STRIDER_LISTEN", default_value = "127.0.0.1:8080")]
    listen: std::net::SocketAddr,
    /// The store: a SQLite file (created if missing), or a PostgreSQL URL
    /// (`postgres://user:password@host:5432/strider`) for several instances on one database.
    #[arg(long, env = "STRIDER_DB", default_value = "strider.db")]
    db: store::Backend,
    /// Seconds without contact before a responder is stale.
    #[arg(long, env = "STRIDER_STALE_S", default_value_t = 5.0)]
    stale_s: f64,
    /// Seconds without contact before a responder is lost.
    #[arg(long, env = "STRIDER_LOST_S", default_value_t = 30.0)]
    lost_s: f64,
    /// Seconds in contact without a stride before the PASS pre-alert (NFPA 1982: 20).
    #[arg(long, env = "STRIDER_PRE_ALERT_S", default_value_t = 20.0)]
    pre_alert_s: f64,
    /// Seconds in contact without a stride before the PASS alarm (NFPA 1982: 30).
    #[arg(long, env = "STRIDER_ALARM_S", default_value_t = 30.0)]
    alarm_s: f64,
    /// How often the status timings are evaluated (ms).
    #[arg(long, env = "STRIDER_TICK_MS", default_value_t = 250)]
    tick_ms: u64,
    /// How often live-feed clients are pinged (s).
    #[arg(long, env = "STRIDER_PING_S", default_value_t = 15.0)]
    ping_s: f64,
    /// Height of one storey (m), for floors from height.
    #[arg(long, env = "STRIDER_STOREY_HEIGHT_M", default_value_t = 3.0)]
    storey_height_m: f64,
    /// Most strides in one batch.
    #[arg(long, env = "STRIDER_MAX_BATCH", default_value_t = 500)]
    max_batch: usize,
    /// Largest request body (bytes).
    #[arg(long, env = "STRIDER_MAX_BODY_BYTES", default_value_t = 1 << 20)]
    max_body_bytes: usize,
    /// Writer queue capacity (requests); beyond it the server answers 503.
    #[arg(long, env = "STRIDER_WRITER_QUEUE", default_value_t = 4096)]
    writer_queue: usize,
    /// Request timeout (s).
    #[arg(long, env = "STRIDER_REQUEST_TIMEOUT_S", default_value_t = 10.0)]
    request_timeout_s: f64,
    /// Tokens to store (hashed) at start: `commander:SECRET,agent:NAME:SECRET,...`
    /// (random secrets of 128 bits or more: 32 hex or 22 base64 characters, without `,` or
    /// `:`; `openssl rand -hex 16` makes one).
    #[arg(long, env = "STRIDER_BOOTSTRAP_TOKENS", hide_env_values = true)]
    bootstrap_tokens: Option<String>,
    /// A file holding bootstrap tokens in the same format (commas or newlines between them).
    #[arg(long, env = "STRIDER_BOOTSTRAP_TOKENS_FILE")]
    bootstrap_tokens_file: Option<PathBuf>,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Manage bearer tokens.
    Token {
        #[command(subcommand)]
        action: TokenAction,
    },
    /// GET the health route once: exit 0 on 200, else 1 with the reason (for containers).
    Healthcheck {
        /// The URL to fetch (plain http).
        #[arg(
            long,
            env = "STRIDER_HEALTHCHECK_URL",
            default_value = "http://127.0.0.1:8080/healthz"
        )]
        url: String,
        /// Give up after this many seconds.
        #[arg(long, default_value_t = 3.0)]
        timeout_s: f64,
    },
}

#[derive(Debug, Subcommand)]
enum TokenAction {
    /// Create a token and print it alone on stdout (only its hash is stored).
    Create {
        /// What the token may do.
        #[arg(long, value_enum)]
        role: RoleArg,
        /// The responder an agent token belongs to.
        #[arg(long, required_if_eq("role", "agent"))]
        responder: Option<strider_protocol::ResponderName>,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum RoleArg {
    /// Ingest for one responder.
    Agent,
    /// Read, anchor, acknowledge.
    Commander,
}

fn seconds(name: &str, s: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(s)
        .with_context(|| format!("--{name} must be a non-negative number of seconds, got {s}"))
}

impl Cli {
    fn config(&self) -> anyhow::Result<Config> {
        let timings = Timings {
            stale: seconds("stale-s", self.stale_s)?,
            lost: seconds("lost-s", self.lost_s)?,
            pre_alert: seconds("pre-alert-s", self.pre_alert_s)?,
            alarm: seconds("alarm-s", self.alarm_s)?,
            tick: Duration::from_millis(self.tick_ms.max(1)),
            ping: seconds("ping-s", self.ping_s)?.max(Duration::from_millis(100)),
        };
        if timings.lost < timings.stale || timings.alarm < timings.pre_alert {
            bail!("timings must grow: --stale-s <= --lost-s and --pre-alert-s <= --alarm-s");
        }
        if !(self.storey_height_m.is_finite() && self.storey_height_m > 0.5) {
            bail!(
                "--storey-height-m must be more than 0.5 m, got {}",
                self.storey_height_m
            );
        }
        let mut config = Config::new(self.db.clone());
        config.timings = timings;
        config.storey_height_m = self.storey_height_m;
        config.max_batch = self.max_batch.max(1);
        config.max_body_bytes = self.max_body_bytes.max(1024);
        config.writer_queue = self.writer_queue.max(1);
        config.request_timeout = seconds("request-timeout-s", self.request_timeout_s)?;
        if config.request_timeout.is_zero() {
            bail!("--request-timeout-s must be more than 0 s: every request would time out");
        }
        Ok(config)
    }
}

async fn create_token(
    db: &store::Backend,
    role: RoleArg,
    responder: Option<strider_protocol::ResponderName>,
) -> anyhow::Result<()> {
    let role = match role {
        RoleArg::Agent => Role::Agent,
        RoleArg::Commander => Role::Commander,
    };
    let responder = if role == Role::Agent { responder } else { None };
    let mut conn = store::open_writer(db)
        .await
        .with_context(|| format!("opening {db}"))?;
    let token = store::create_token(
        conn.conn(),
        role,
        responder.as_ref().map(|r| r.as_str()),
        SystemClock.now_ms(),
    )
    .await
    .context("storing the token")?;
    println!("{token}");
    Ok(())
}

/// Stores the `--bootstrap-tokens` and `--bootstrap-tokens-file` tokens, if any.
async fn store_bootstrap_tokens(cli: &Cli) -> anyhow::Result<()> {
    let mut tokens = Vec::new();
    if let Some(text) = &cli.bootstrap_tokens {
        tokens.extend(bootstrap::parse(text).context("--bootstrap-tokens")?);
    }
    if let Some(path) = &cli.bootstrap_tokens_file {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let text = text.replace(['\n', '\r'], ",");
        tokens.extend(bootstrap::parse(&text).with_context(|| format!("{}", path.display()))?);
    }
    if tokens.is_empty() {
        return Ok(());
    }
    let mut conn = store::open_writer(&cli.db)
        .await
        .with_context(|| format!("opening {}", cli.db))?;
    bootstrap::upsert(&mut conn, &tokens, SystemClock.now_ms()).await?;
    tracing::info!(tokens = tokens.len(), "bootstrap tokens stored");
    Ok(())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    strider_server::init_logging();
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Token {
            action: TokenAction::Create { role, responder },
        }) => return create_token(&cli.db, role, responder).await,
        Some(Command::Healthcheck { ref url, timeout_s }) => {
            let timeout = seconds("timeout-s", timeout_s)?.max(Duration::from_millis(10));
            if let Err(e) = healthcheck::check(url, timeout).await {
                eprintln!("strider-server healthcheck: unhealthy: {e:#}");
                std::process::exit(1);
            }
            println!("healthy: {url}");
            return Ok(());
        }
        None => {}
    }
    let config = cli.config()?;
    store_bootstrap_tokens(&cli).await?;
    let listener = tokio::net::TcpListener::bind(cli.listen)
        .await
        .with_context(|| format!("cannot listen on {}", cli.listen))?;
    let addr = listener.local_addr().context("reading the bound address")?;
    tracing::info!(db = %config.db, "listening on {addr}");
    println!("listening on http://{addr}");
    strider_server::run(listener, config, strider_server::shutdown_signal())
        .await
        .with_context(|| format!("serving {}", cli.db))?;
    Ok(())
}
