//! The Strider tracking server as a library: [`Server::start`] opens the store and starts
//! the writer and the status ticker; [`app`] is the axum router (for `oneshot` tests);
//! [`run`] serves a bound listener until a shutdown future resolves, then flushes the
//! writer.
//!
//! ```text
//! request ─▶ auth ─▶ validate ─▶ writer queue (bounded) ─▶ BEGIN IMMEDIATE … COMMIT
//!                                                              │
//!                                        answer ◀── hub (positions, status) ──▶ live feed
//! ```

pub mod api;
pub mod auth;
pub mod building;
pub mod building_api;
pub mod clock;
pub mod config;
pub mod conn;
pub mod dashboard;
pub mod error;
pub mod fanout;
pub mod hub;
pub mod ingest;
pub mod live;
pub mod openapi;
pub mod positions;
pub mod router;
pub mod store;
pub mod tls;
pub mod track;
pub mod writer;

pub use config::{Config, Timings};

use crate::auth::Principal;
use crate::clock::Clock;
use crate::hub::{Hub, MotionChange};
use crate::store::StoreError;
use crate::writer::WriterHandle;
use axum::Router;
use std::collections::HashMap;
use std::future::Future;
use std::sync::{Arc, PoisonError, RwLock};
use tokio::net::TcpListener;
use tokio::sync::{mpsc, oneshot, watch};
use tokio::task::JoinHandle;

/// What every handler shares: small and cheap to clone.
#[derive(Debug, Clone)]
pub struct AppState {
    /// Readers' connection pool.
    pub read: store::Db,
    /// The writer's queue.
    pub writer: WriterHandle,
    /// Live positions, status and the feed.
    pub hub: Arc<Hub>,
    /// Whether this instance decides the alarms' transitions ([`fanout`]).
    pub leadership: fanout::Leadership,
    /// Settings.
    pub config: Arc<Config>,
    /// The wall clock.
    pub clock: Arc<dyn Clock>,
    /// Turns true when the server begins to shut down.
    pub shutdown: watch::Receiver<bool>,
    /// Tokens already seen, by hash (tokens are never revoked while the server runs).
    tokens: Arc<RwLock<HashMap<[u8; 32], Principal>>>,
}

impl AppState {
    /// The principal holding `token`, if the token is known.
    pub async fn authenticate(&self, token: &str) -> Result<Option<Principal>, error::ApiError> {
        let hash = auth::hash_token(token);
        if let Some(p) = self
            .tokens
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .get(&hash)
        {
            return Ok(Some(p.clone()));
        }
        let found = store::lookup_token(self.read.acquire().await?.conn(), &hash).await?;
        if let Some(p) = &found {
            self.tokens
                .write()
                .unwrap_or_else(PoisonError::into_inner)
                .insert(hash, p.clone());
        }
        Ok(found)
    }
}

/// A started server: store open, writer and status ticker running.
#[derive(Debug)]
pub struct Server {
    state: AppState,
    writer: JoinHandle<()>,
    ticker: JoinHandle<()>,
    shutdown: Arc<watch::Sender<bool>>,
    close_writer: watch::Sender<bool>,
    tls: Option<Arc<tls::Tls>>,
}

/// Why the server failed.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The store could not be opened.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// Serving failed.
    #[error("serving failed: {0}")]
    Io(#[from] std::io::Error),
}

impl From<sqlx::Error> for ServerError {
    fn from(e: sqlx::Error) -> Self {
        Self::Store(e.into())
    }
}

impl Server {
    /// Opens the store at `config.db` (migrating it), loads the live state and starts the
    /// writer and the status ticker, which evaluates the timings every `config.timings.tick`.
    pub async fn start(config: Config, clock: Arc<dyn Clock>) -> Result<Self, ServerError> {
        let every = config.timings.tick;
        Self::start_ticking(config, clock, Ticks::Every(every)).await
    }

    /// As [`Server::start`], with a status ticker that evaluates the timings only when the
    /// returned [`Stepper`] says: with a [`clock::ManualClock`], a test walks the real
    /// timings (PASS 20 s / 30 s, stale 5 s / lost 30 s) second by second without waiting
    /// for any of them.
    pub async fn start_stepped(
        config: Config,
        clock: Arc<dyn Clock>,
    ) -> Result<(Self, Stepper), ServerError> {
        let (steps, rx) = mpsc::channel(1);
        let server = Self::start_ticking(config, clock, Ticks::Stepped(rx)).await?;
        Ok((server, Stepper(steps)))
    }

    async fn start_ticking(
        config: Config,
        clock: Arc<dyn Clock>,
        ticks: Ticks,
    ) -> Result<Self, ServerError> {
        let mut conn = store::open_writer(&config.db).await?;
        let sync = store::durability(&mut conn, &config.db).await?;
        let read = store::open_readers(&config.db, config.read_connections).await?;
        let mut db = read.acquire().await?;
        // a storey height the commander set overrides the command line's
        let storey_height_m = building::settings(db.conn())
            .await?
            .map_or(config.storey_height_m, |b| b.storey_height_m);
        let hub = Arc::new(Hub::new(
            storey_height_m,
            config.live_buffer,
            config.replay_ring,
        ));
        drop(db);
        load_live(&read, &hub, clock.now_ms(), &config.timings).await?;
        // several instances may share a PostgreSQL database: this one's id in its notes
        let instance = match &config.db {
            store::Backend::Sqlite(_) => None,
            store::Backend::Postgres(_) => Some(rand::random::<u64>()),
        };
        let (close_writer, close_rx) = watch::channel(false);
        let (writer, writer_task) = writer::spawn(
            conn,
            sync,
            Arc::clone(&hub),
            Arc::clone(&clock),
            writer::Limits {
                capacity: config.writer_queue,
                batch: config.writer_batch,
                gather: if instance.is_some() {
                    writer::SHARED_GATHER
                } else {
                    std::time::Duration::ZERO
                },
                instance,
            },
            close_rx,
        );
        let (shutdown, shutdown_rx) = watch::channel(false);
        let leadership = match instance {
            None => fanout::Leadership::always(),
            Some(_) => fanout::Leadership::contested(),
        };
        let state = AppState {
            read,
            writer,
            leadership,
            hub,
            config: Arc::new(config),
            clock,
            shutdown: shutdown_rx,
            tokens: Arc::default(),
        };
        let ticker = tokio::spawn(status_ticker(state.clone(), ticks));
        match (&state.config.db, instance) {
            (store::Backend::Sqlite(path), _) => {
                tokio::spawn(store::checkpoint_loop(
                    path.clone(),
                    std::time::Duration::from_secs(1),
                    state.shutdown.clone(),
                ));
            }
            (store::Backend::Postgres(url), Some(instance)) => {
                tokio::spawn(fanout::listen(
                    url.clone(),
                    state.read.clone(),
                    Arc::clone(&state.hub),
                    instance,
                    state.config.timings,
                    Arc::clone(&state.clock),
                    state.shutdown.clone(),
                ));
                let held = fanout::take_timer(url, &state.leadership).await;
                tokio::spawn(fanout::lead(
                    url.clone(),
                    state.leadership.clone(),
                    held,
                    state.shutdown.clone(),
                ));
            }
            (store::Backend::Postgres(_), None) => {}
        }
        Ok(Self {
            state,
            writer: writer_task,
            ticker,
            shutdown: Arc::new(shutdown),
            close_writer,
            tls: None,
        })
    }

    /// The shared state (for tests and tools).
    pub fn state(&self) -> &AppState {
        &self.state
    }

    /// The router over this server's state.
    pub fn router(&self) -> Router {
        app(self.state.clone())
    }

    /// Serves HTTPS and WSS with `tls` (see [`tls::Tls`]) rather than plain HTTP.
    pub fn with_tls(mut self, tls: Arc<tls::Tls>) -> Self {
        self.tls = Some(tls);
        self
    }

    /// Serves `listener` until `shutdown` resolves, then stops (see [`Server::stop`]):
    /// within the connection limits of [`Config::connections`] (see [`conn`]).
    pub async fn serve(
        mut self,
        listener: TcpListener,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> Result<(), ServerError> {
        let notify = Arc::clone(&self.shutdown);
        let (stop_accepting, stopping) = watch::channel(false);
        tokio::spawn(async move {
            shutdown.await;
            tracing::info!("shutting down: finishing requests");
            let _ = notify.send(true);
            let _ = stop_accepting.send(true);
        });
        let tls = self.tls.take();
        conn::serve(
            listener,
            self.router(),
            self.state.config.connections,
            tls,
            stopping,
        )
        .await;
        self.stop().await;
        Ok(())
    }

    /// Stops the ticker and the sockets, lets the writer commit everything queued, and
    /// waits for it.
    pub async fn stop(self) {
        let _ = self.shutdown.send(true);
        let _ = self.ticker.await;
        let _ = self.close_writer.send(true);
        if let Err(e) = self.writer.await {
            tracing::error!(error = %e, "the writer task failed");
        }
        self.state.read.close().await;
        tracing::info!("stopped: every acknowledged stride is committed");
    }
}

/// Fills `hub` with every session's owner and every responder's live state, read from
/// `read` ([`live_state`]): at start, and when an instance may have missed other
/// instances' changes.
pub(crate) async fn load_live(
    read: &store::Db,
    hub: &Hub,
    now_ms: i64,
    timings: &Timings,
) -> Result<(), sqlx::Error> {
    let mut db = read.acquire().await?;
    let owners = store::sessions::session_owners(db.conn()).await?;
    let mut latest = Vec::new();
    for row in store::sessions::latest_sessions(db.conn()).await? {
        latest.push(live_state(db.conn(), row).await?);
    }
    hub.load(owners, latest, now_ms, timings);
    Ok(())
}

/// What the live hub needs of `row`, a responder's latest session, read without reading
/// its strides: the running sums at its `acked_through` (one row), the strides above it
/// (only while a gap is open), the events since its alarms were last reset, its latest
/// step over its sessions and where its still time counts from.
async fn live_state(
    mut db: store::Conn<'_>,
    row: store::SessionRow,
) -> Result<hub::Loaded, sqlx::Error> {
    use store::{events, sessions, strides};
    let (at, sums) =
        strides::sums_below(db.reborrow(), row.id, row.acked_through.saturating_add(1)).await?;
    if at != row.acked_through {
        return Err(sqlx::Error::Decode(
            format!(
                "session {}: stride {} is counted as stored but has no sums",
                row.id, row.acked_through
            )
            .into(),
        ));
    }
    let above = strides::range(
        db.reborrow(),
        row.id,
        row.acked_through,
        u64::MAX,
        usize::MAX,
    )
    .await?;
    let events = events::deciding_events(db.reborrow(), &row.responder).await?;
    let last_step_ms = sessions::last_step_ms(db.reborrow(), &row.responder).await?;
    let still_from_ms = sessions::still_from_ms(db, &row.responder, row.id)
        .await?
        .unwrap_or(row.created_ms);
    Ok(hub::Loaded {
        alarms: hub::Alarms::replay(events.iter().map(|e| e.kind)),
        sums,
        above,
        row,
        last_step_ms,
        still_from_ms,
    })
}

/// Serves `listener` with `config` until `shutdown` resolves; flushes the writer before
/// returning.
pub async fn run(
    listener: TcpListener,
    config: Config,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServerError> {
    let server = Server::start(config, Arc::new(clock::SystemClock)).await?;
    server.serve(listener, shutdown).await
}

/// The router: every route, the body limit, the request timeout, request ids and tracing;
/// the dashboard's page and assets at `/`.
pub fn app(state: AppState) -> Router {
    router::router(state).merge(dashboard::router())
}

/// Resolves once `flag` is true (or its sender is gone).
pub(crate) async fn stopped(flag: &mut watch::Receiver<bool>) {
    let _ = flag.wait_for(|s| *s).await;
}

/// What makes the status ticker evaluate the timings.
enum Ticks {
    /// Every this long.
    Every(std::time::Duration),
    /// When a [`Stepper`] asks; the answer is what that evaluation raised.
    Stepped(mpsc::Receiver<oneshot::Sender<Vec<MotionChange>>>),
}

/// Steps a server started with [`Server::start_stepped`]: one evaluation of the status
/// timings per [`Stepper::tick`].
#[derive(Debug, Clone)]
pub struct Stepper(mpsc::Sender<oneshot::Sender<Vec<MotionChange>>>);

impl Stepper {
    /// Evaluates the timings once, at the server clock's now; returns the transitions it
    /// raised (handed to the writer, published once stored). Empty once the server stopped.
    pub async fn tick(&self) -> Vec<MotionChange> {
        let (reply, answer) = oneshot::channel();
        if self.0.send(reply).await.is_err() {
            return Vec::new();
        }
        answer.await.unwrap_or_default()
    }
}

/// Evaluates the status timings at each tick; PASS transitions go to the writer and are
/// published once stored.
async fn status_ticker(state: AppState, ticks: Ticks) {
    let timings = state.config.timings;
    let mut shutdown = state.shutdown.clone();
    let evaluate = || {
        let raise = state.leadership.held();
        let changes = state.hub.evaluate(state.clock.now_ms(), &timings, raise);
        for change in &changes {
            if !state.writer.event_nowait(change.clone()) {
                state.hub.motion_event(&change.responder, change.kind, None);
            }
        }
        changes
    };
    match ticks {
        Ticks::Every(every) => {
            let mut interval = tokio::time::interval(every);
            interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            loop {
                tokio::select! {
                    _ = interval.tick() => {
                        evaluate();
                    }
                    _ = crate::stopped(&mut shutdown) => break,
                }
            }
        }
        Ticks::Stepped(mut steps) => loop {
            tokio::select! {
                step = steps.recv() => match step {
                    Some(reply) => {
                        let _ = reply.send(evaluate());
                    }
                    None => break,
                },
                _ = crate::stopped(&mut shutdown) => break,
            }
        },
    }
}

/// Resolves on the first SIGINT or SIGTERM (logging which): the servers' and the demo's
/// graceful stop.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(e) = tokio::signal::ctrl_c().await {
            tracing::error!(error = %e, "cannot listen for SIGINT");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::error!(error = %e, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => tracing::info!("SIGINT"),
        _ = term => tracing::info!("SIGTERM"),
    }
}

/// Logs to stderr at `RUST_LOG` (default `info`), in colour on a terminal: the server's and
/// the demo's.
pub fn init_logging() {
    use tracing_subscriber::EnvFilter;
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}
