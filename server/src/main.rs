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
use std::sync::Arc;
use std::time::Duration;
use strider_server::auth::Role;
use strider_server::clock::{Clock, SystemClock};
use strider_server::tls::Tls;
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
    /// Seconds a connection may take to send a whole request head (from its first byte, or
    /// from being accepted, TLS handshake included); then it is closed.
    #[arg(long, env = "STRIDER_HEADER_TIMEOUT_S", default_value_t = 10.0)]
    header_timeout_s: f64,
    /// Seconds a kept-alive connection may wait for its next request; then it is closed.
    #[arg(long, env = "STRIDER_IDLE_TIMEOUT_S", default_value_t = 60.0)]
    idle_timeout_s: f64,
    /// Most client connections served at once; beyond, a connection gets /healthz and 503.
    /// Default: 4096, or less if the descriptor limit (raised to its hard limit at start)
    /// leaves less room.
    #[arg(long, env = "STRIDER_MAX_CONNECTIONS")]
    max_connections: Option<usize>,
    /// The server's certificate chain (PEM): serve HTTPS and WSS. Read again on SIGHUP.
    #[arg(long, env = "STRIDER_TLS_CERT", requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// The certificate's private key (PEM). Read again on SIGHUP.
    #[arg(long, env = "STRIDER_TLS_KEY", requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// Serve plain HTTP on an address other than loopback (tokens and positions then
    /// travel in clear text; for a TLS-terminating proxy in front).
    #[arg(long, env = "STRIDER_ALLOW_PLAIN_HTTP")]
    allow_plain_http: bool,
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
        /// For an https URL: the authority that signed the server's certificate (PEM);
        /// otherwise the system's roots.
        #[arg(long, env = "STRIDER_HEALTHCHECK_CA_CERT")]
        ca_cert: Option<PathBuf>,
    },
    /// Make a throwaway certificate authority and a server certificate it signs, for a
    /// demo or a first try: writes ca.pem (give it to agents: --ca-cert), cert.pem and
    /// key.pem (give them to the server: --tls-cert, --tls-key) into DIR.
    TlsCert {
        /// The folder to write into (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// A DNS name or IP address the certificate is for (repeat for several).
        #[arg(long = "name", required = true)]
        names: Vec<String>,
        /// Keep the files if all three are there already (for a container started again).
        #[arg(long)]
        keep: bool,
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
        let header_timeout = seconds("header-timeout-s", self.header_timeout_s)?;
        let idle_timeout = seconds("idle-timeout-s", self.idle_timeout_s)?;
        if header_timeout.is_zero() || idle_timeout.is_zero() {
            bail!("--header-timeout-s and --idle-timeout-s must be more than 0 s");
        }
        config.connections = strider_server::conn::Limits {
            header_timeout,
            idle_timeout,
            max_connections: strider_server::conn::cap(self.max_connections)?,
        };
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
        Some(Command::Healthcheck {
            ref url,
            timeout_s,
            ref ca_cert,
        }) => {
            let timeout = seconds("timeout-s", timeout_s)?.max(Duration::from_millis(10));
            if let Err(e) = healthcheck::check(url, ca_cert.as_deref(), timeout).await {
                eprintln!("strider-server healthcheck: unhealthy: {e:#}");
                std::process::exit(1);
            }
            println!("healthy: {url}");
            return Ok(());
        }
        Some(Command::TlsCert {
            ref out,
            ref names,
            keep,
        }) => return tls_cert(out, names, keep),
        None => {}
    }
    let config = cli.config()?;
    let tls = match (&cli.tls_cert, &cli.tls_key) {
        (Some(cert), Some(key)) => Some(Arc::new(Tls::load(cert, key)?)),
        _ => None,
    };
    if tls.is_none() && !cli.listen.ip().is_loopback() {
        if !cli.allow_plain_http {
            bail!(
                "{} is not a loopback address: give --tls-cert and --tls-key to serve HTTPS \
                 (`strider-server tls-cert` makes a throwaway pair), or --allow-plain-http \
                 behind a TLS-terminating proxy",
                cli.listen
            );
        }
        tracing::warn!(
            listen = %cli.listen,
            "serving plain HTTP beyond loopback: tokens and positions travel in clear text"
        );
    }
    store_bootstrap_tokens(&cli).await?;
    let listener = tokio::net::TcpListener::bind(cli.listen)
        .await
        .with_context(|| format!("cannot listen on {}", cli.listen))?;
    let addr = listener.local_addr().context("reading the bound address")?;
    let scheme = if tls.is_some() { "https" } else { "http" };
    tracing::info!(
        db = %config.db,
        max_connections = config.connections.max_connections,
        "listening on {scheme}://{addr}"
    );
    println!("listening on {scheme}://{addr}");
    let server = strider_server::Server::start(config, Arc::new(SystemClock))
        .await
        .with_context(|| format!("opening {}", cli.db))?;
    let server = match tls {
        Some(tls) => {
            tokio::spawn(reload_on_sighup(Arc::clone(&tls)));
            server.with_tls(tls)
        }
        None => server,
    };
    server
        .serve(listener, strider_server::shutdown_signal())
        .await
        .with_context(|| format!("serving {}", cli.db))?;
    Ok(())
}

/// Reads the certificate and key again at each SIGHUP; a failure keeps the old pair.
async fn reload_on_sighup(tls: Arc<Tls>) {
    use tokio::signal::unix::{SignalKind, signal};
    let mut hup = match signal(SignalKind::hangup()) {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!(error = %e, "no SIGHUP handler: the certificate is not reloaded");
            return;
        }
    };
    while hup.recv().await.is_some() {
        match tls.reload() {
            Ok(()) => tracing::info!("SIGHUP: TLS certificate and key read again"),
            Err(e) => tracing::error!(error = %e, "SIGHUP: keeping the certificate in use"),
        }
    }
}

/// `strider-server tls-cert`.
fn tls_cert(out: &std::path::Path, names: &[String], keep: bool) -> anyhow::Result<()> {
    let files = ["ca.pem", "cert.pem", "key.pem"].map(|f| out.join(f));
    if keep && files.iter().all(|f| f.exists()) {
        println!("keeping the certificate in {}", out.display());
        return Ok(());
    }
    let made = strider_server::tls::self_signed("Strider throwaway CA", names)
        .context("making the certificate")?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // the key is created readable by its owner alone (0600): never, even briefly, by others
    for (k, (path, text)) in files
        .iter()
        .zip([&made.ca_pem, &made.cert_pem, &made.key_pem])
        .enumerate()
    {
        use std::io::Write;
        use std::os::unix::fs::OpenOptionsExt;
        let _ = std::fs::remove_file(path);
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(if k == 2 { 0o600 } else { 0o644 })
            .open(path)
            .with_context(|| format!("creating {}", path.display()))?;
        file.write_all(text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    println!(
        "wrote {} (for agents: --ca-cert), {} and {} (for the server: --tls-cert, --tls-key), for {}",
        files[0].display(),
        files[1].display(),
        files[2].display(),
        names.join(", ")
    );
    Ok(())
}
