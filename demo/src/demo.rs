//! The demo: the whole system on one machine. Starts the server (in-process)
//! on a SQLite file, creates one agent token per responder and a commander token through
//! the same store functions as `token create`, and runs N agents as real HTTP clients
//! (the agent library's `run` loop, one thread each) walking the paper's experiments from
//! the simulator, or the given recordings, in real time or faster. When a walk ends, the
//! agent starts the next one in a new session of the same responder, so the dashboard
//! keeps moving. Runs until SIGINT or SIGTERM.

use anyhow::{Context, bail};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use strider_agent::input::Units;
use strider_agent::run::source::{Source, Speed};
use strider_agent::run::{Backoff, RunConfig, UploadConfig, Url};
use strider_protocol::ResponderName;
use strider_server::auth::Role;
use strider_server::clock::{Clock, SystemClock};
use strider_server::{Config, Server, store};
use strider_tracker::TrackerConfig;

/// The paper's experiments, walked in turn.
const PATHS: [&str; 5] = ["square", "rectangle", "j", "track", "stairs"];

/// Responders' names, then `responder-N`.
const NAMES: [&str; 8] = ["ana", "ben", "cleo", "dev", "eli", "fay", "gus", "hana"];

/// What the demo runs.
#[derive(Debug)]
pub(crate) struct DemoOptions {
    /// Address to listen on (port 0 picks a free port).
    pub(crate) listen: std::net::SocketAddr,
    /// Number of agents.
    pub(crate) agents: usize,
    /// Replay speed.
    pub(crate) speed: Speed,
    /// Recorded walks to replay instead of the simulated ones.
    pub(crate) sources: Vec<PathBuf>,
    /// The database file (`None`: a file in a fresh temporary folder).
    pub(crate) db: Option<PathBuf>,
}

fn speed_name(speed: Speed) -> String {
    match speed {
        Speed::Factor(f) => f.to_string(),
        Speed::Max => "max".to_owned(),
    }
}

/// Reads `file` as the agents will, and tracks it: a file that cannot be read, parsed or
/// tracked is refused with the reason before the demo starts.
fn check_source(file: &std::path::Path) -> anyhow::Result<()> {
    let opened = std::fs::File::open(file).context("cannot open it")?;
    let reader =
        strider_agent::input::SampleReader::new(std::io::BufReader::new(opened), Units::default())?;
    let track = strider_agent::track::track(reader, TrackerConfig::default(), Units::default())?;
    if track.strides.is_empty() {
        bail!("it tracks to no stride: nothing for an agent to walk");
    }
    Ok(())
}

fn responder_name(i: usize) -> String {
    NAMES
        .get(i)
        .map_or_else(|| format!("responder-{}", i + 1), |n| (*n).to_owned())
}

/// Runs the demo until `shutdown` resolves, then stops the agents and flushes the server.
pub(crate) async fn run(
    options: DemoOptions,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    if options.agents == 0 || options.agents > 64 {
        bail!("--agents must be between 1 and 64, got {}", options.agents);
    }
    // every source read and tracked once before anything starts: an agent would
    // otherwise replay a broken one in a loop, one empty session after another
    for file in &options.sources {
        check_source(file).with_context(|| format!("--source {}", file.display()))?;
    }
    let work = std::env::temp_dir().join(format!(
        "strider-demo-{}-{}",
        std::process::id(),
        SystemClock.now_ms()
    ));
    std::fs::create_dir_all(&work)
        .with_context(|| format!("cannot create the folder {}", work.display()))?;
    let db = options
        .db
        .clone()
        .unwrap_or_else(|| work.join("strider.db"));
    let config = Config::new(&db);

    // tokens first, through the store, exactly as `token create` makes them
    let names: Vec<ResponderName> = (0..options.agents)
        .map(|i| responder_name(i).parse())
        .collect::<Result<_, _>>()
        .context("naming the responders")?;
    let mut tokens = Vec::with_capacity(names.len());
    let commander = {
        let mut conn = store::open_writer(&db)
            .await
            .with_context(|| format!("opening {}", db.display()))?;
        for name in &names {
            let token = store::create_token(
                conn.conn(),
                Role::Agent,
                Some(name.as_str()),
                SystemClock.now_ms(),
            )
            .await
            .context("storing an agent token")?;
            tokens.push(token);
        }
        store::create_token(conn.conn(), Role::Commander, None, SystemClock.now_ms())
            .await
            .context("storing the commander token")?
    };

    let listener = tokio::net::TcpListener::bind(options.listen)
        .await
        .with_context(|| format!("cannot listen on {}", options.listen))?;
    let addr = listener.local_addr().context("reading the bound address")?;
    let server = Server::start(config, Arc::new(SystemClock))
        .await
        .with_context(|| format!("starting the server on {}", db.display()))?;
    let base = format!("http://{addr}");
    let server_url = Url::parse(&base).context("the server's URL")?;

    let stop = Arc::new(AtomicBool::new(false));
    let sources: Vec<Source> = if options.sources.is_empty() {
        PATHS.iter().map(|p| Source::Sim((*p).to_owned())).collect()
    } else {
        options.sources.iter().cloned().map(Source::File).collect()
    };
    let mut threads = Vec::new();
    for (i, (name, token)) in names.iter().zip(tokens).enumerate() {
        let first = sources.get(i % sources.len()).cloned();
        println!(
            "agent {name}: walking {} then the others in turn, at speed {}",
            first.map_or_else(String::new, |s| s.to_string()),
            speed_name(options.speed)
        );
        let agent = Agent {
            name: name.clone(),
            token,
            server: server_url.clone(),
            sources: sources.clone(),
            first: i,
            speed: options.speed,
            outboxes: work.join("outbox"),
            stop: Arc::clone(&stop),
        };
        let thread = std::thread::Builder::new()
            .name(format!("agent-{name}"))
            .spawn(move || agent.walk())
            .context("cannot start an agent thread")?;
        threads.push(thread);
    }
    println!("database: {}", db.display());
    println!("dashboard: {base}/  commander token: {commander}");
    tracing::info!("demo running: {} agents on {base}", names.len());

    let served = server.serve(listener, shutdown).await;
    // the server has flushed every acknowledged stride; agents start no new walk, and a
    // walk in progress is left with its outbox in the demo folder
    stop.store(true, Ordering::Release);
    let walking = threads.iter().filter(|t| !t.is_finished()).count();
    tracing::info!("stopped; {walking} agents were mid-walk and end with the process");
    if options.db.is_none() {
        tracing::info!(folder = %work.display(), "the demo's database stays for inspection");
    } else {
        // only the agents' outboxes were there
        let _ = std::fs::remove_dir_all(&work);
    }
    served.context("serving the demo")?;
    Ok(())
}

/// One demo agent: walks its sources in turn, one session per walk.
struct Agent {
    name: ResponderName,
    token: String,
    server: Url,
    sources: Vec<Source>,
    first: usize,
    speed: Speed,
    outboxes: PathBuf,
    stop: Arc<AtomicBool>,
}

impl Agent {
    fn walk(self) {
        let mut leg = 0usize;
        while !self.stop.load(Ordering::Acquire) {
            let Some(source) = self.sources.get((self.first + leg) % self.sources.len()) else {
                return;
            };
            let outbox_dir = self.outboxes.join(format!("{}-{leg}", self.name));
            let config = RunConfig {
                source: source.clone(),
                baud: 115_200,
                mip_rate_hz: None,
                speed: self.speed,
                units: Units::default(),
                tracker: TrackerConfig::default(),
                outbox_dir: outbox_dir.clone(),
                outbox_max_strides: 100_000,
                segment_strides: strider_agent::run::outbox::DEFAULT_SEGMENT_STRIDES,
                upload: UploadConfig {
                    servers: vec![self.server.clone()],
                    token: self.token.clone(),
                    responder: self.name.clone(),
                    entrance: None,
                    batch_max: 20,
                    batch_interval: Duration::from_millis(500),
                    heartbeat: Duration::from_millis(1000),
                    give_up_after: None,
                    request_timeout: Duration::from_secs(5),
                    backoff: Backoff {
                        initial: Duration::from_millis(100),
                        max: Duration::from_millis(2000),
                    },
                    // the demo's server is on loopback: plain http
                    ca_certs: Vec::new(),
                },
                status_line: false,
            };
            match strider_agent::run::run(&config) {
                Ok(s) => {
                    tracing::info!(
                        responder = %self.name,
                        "{source}: {} strides, {:.1} m, all acknowledged; next walk",
                        s.strides,
                        s.distance_m
                    );
                    let _ = std::fs::remove_dir_all(&outbox_dir);
                }
                Err(e) => {
                    tracing::error!(responder = %self.name, "{source}: {e}");
                    // a broken source must not spin: wait before the next one
                    std::thread::sleep(Duration::from_secs(1));
                }
            }
            leg += 1;
        }
    }
}
