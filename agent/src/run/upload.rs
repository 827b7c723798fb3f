//! The uploader: opens (or resumes) the session, posts the outbox's strides in batches,
//! sends heartbeats while there is nothing to send, drops what the server acknowledges,
//! and retries with exponential backoff and jitter whatever the network does.
//!
//! The waits are backon's exponential backoff; its retry loop is not used, because one run
//! of failures spans the session's three kinds of request, giving up is by the time since
//! the last success, and a forgotten session is opened again rather than the request
//! repeated: [`Link`] keeps that state and draws the next wait on each failure.

use super::Shared;
use super::outbox::OutboxError;
use super::status::Connection;
use backon::{BackoffBuilder, ExponentialBackoff, ExponentialBuilder};
use std::time::{Duration, Instant};
use strider_protocol::{
    CloseReason, CloseSession, CreateSession, ErrorBody, IngestAck, NorthReference, SessionClosed,
    SessionCreated, StrideBatch, WireStride,
};

/// How the uploader talks to the server.
#[derive(Debug, Clone)]
pub struct UploadConfig {
    /// The server's base URLs (http or https), such as `http://127.0.0.1:8080`, the API's
    /// paths appended to their paths: several instances of one server on one database. The
    /// first is used until a request to it fails, then the next, and so on around.
    pub servers: Vec<reqwest::Url>,
    /// The agent's bearer token.
    pub token: String,
    /// The responder.
    pub responder: strider_protocol::ResponderName,
    /// The building entrance the session starts at (`None`: where the last one ended).
    pub entrance: Option<String>,
    /// Most strides in one batch.
    pub batch_max: usize,
    /// Longest a stride waits for its batch.
    pub batch_interval: Duration,
    /// Longest silence towards the server: an empty batch is sent after it.
    pub heartbeat: Duration,
    /// Give up when no request has succeeded for this long (`None`: never).
    pub give_up_after: Option<Duration>,
    /// Timeout of one request.
    pub request_timeout: Duration,
    /// Retry delays.
    pub backoff: Backoff,
    /// The authorities an https server's certificate must be signed by (`--ca-cert`, every
    /// certificate of the file), trusted alone; empty: the system's roots.
    pub ca_certs: Vec<reqwest::Certificate>,
}

/// How long the agent keeps an unused connection open: below the server's idle timeout
/// (60 s by default), so that the agent closes an idle connection before the server does
/// and never sends a request into one the server is closing.
pub const POOL_IDLE: Duration = Duration::from_secs(30);

/// Exponential backoff with jitter: the `n`th consecutive failure waits a random time in
/// `[d/2, d]` with `d = min(max, initial * 2^(n-1))`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backoff {
    /// The first delay.
    pub initial: Duration,
    /// The longest delay.
    pub max: Duration,
}

impl Default for Backoff {
    fn default() -> Self {
        Self {
            initial: Duration::from_millis(100),
            max: Duration::from_secs(2),
        }
    }
}

impl Backoff {
    /// The waits after one failure, two in a row, and so on, without end.
    fn waits(&self) -> ExponentialBackoff {
        self.builder().build()
    }

    /// backon's jitter adds a random fraction of the delay on top of it: over delays of
    /// half the size that is a wait between half the delay and the whole.
    fn builder(&self) -> ExponentialBuilder {
        ExponentialBuilder::new()
            .with_min_delay(self.initial / 2)
            .with_max_delay(self.max / 2)
            .with_factor(2.0)
            .with_jitter()
            .without_max_times()
    }
}

/// Why uploading stopped for good.
#[derive(Debug, thiserror::Error)]
pub enum UploadError {
    /// The server refused the token (401 or 403).
    #[error("the server refused the token (HTTP {status}): {message}")]
    Refused {
        /// The status.
        status: u16,
        /// The server's message.
        message: String,
    },
    /// No request succeeded for `--give-up-after`.
    #[error(
        "the server at {server} was unreachable for {waited_s:.0} s (--give-up-after); last error: {last}"
    )]
    Unreachable {
        /// The server's URL.
        server: String,
        /// How long it was tried (s).
        waited_s: f64,
        /// The last failure.
        last: String,
    },
    /// The server refused a request for good (not a network or load problem).
    #[error("the server refused the request (HTTP {status}): {message}")]
    Rejected {
        /// The status.
        status: u16,
        /// The server's message.
        message: String,
    },
    /// The server lacks strides that it acknowledged earlier and the outbox dropped.
    #[error(
        "the server's session {session_id} holds strides only through seq {server_acked}, but this outbox ({dir}) already dropped strides up to seq {dropped_through} as acknowledged: it belongs to another server or database. Use another --outbox (or remove this one) to start a new session"
    )]
    Diverged {
        /// The server's session.
        session_id: i64,
        /// What the server holds.
        server_acked: u64,
        /// What the outbox dropped.
        dropped_through: u64,
        /// The outbox folder.
        dir: String,
    },
    /// TLS failed with every server before any request succeeded: a certificate the agent
    /// does not trust, or https to a plain server. (http to a TLS server is answered 400
    /// `https-required`, a [`UploadError::Rejected`].)
    #[error(
        "TLS with {server} failed: {reason}. The server's certificate must be signed by the --ca-cert authority (without --ca-cert: by one of the system's) and name the URL's host; an http:// URL needs a plain server, an https:// URL a TLS one"
    )]
    Tls {
        /// The server's URL.
        server: String,
        /// rustls's reason.
        reason: String,
    },
    /// The outbox failed.
    #[error(transparent)]
    Outbox(#[from] OutboxError),
}

enum Failure {
    Fatal(UploadError),
    /// The session is unknown to the server: open it again.
    SessionGone,
    Retry(String),
}

/// The connection's state across requests: when one last succeeded, how many have failed
/// since, and the waits still to come.
struct Link<'a> {
    config: &'a UploadConfig,
    /// The server in use, in `config.servers`.
    current: usize,
    http: reqwest::Client,
    last_ok: Instant,
    /// Whether any request has succeeded in this run (before, TLS failing with every
    /// server is fatal).
    ever_ok: bool,
    /// The servers TLS has failed with, before any request succeeded.
    tls_failed: Vec<std::sync::atomic::AtomicBool>,
    failures: u32,
    waits: ExponentialBackoff,
}

impl Link<'_> {
    /// The server's URL as written, without a trailing `/`.
    fn base(&self) -> &str {
        self.config
            .servers
            .get(self.current)
            .map_or("", |u| u.as_str().trim_end_matches('/'))
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base())
    }

    async fn send<T: serde::de::DeserializeOwned>(
        &self,
        request: reqwest::RequestBuilder,
        ingest: bool,
    ) -> Result<T, Failure> {
        let response = request
            .bearer_auth(&self.config.token)
            .send()
            .await
            .map_err(|e| match tls_failure(&e) {
                // on first contact with every server, a configuration error; otherwise
                // another server may do, or a certificate is being renewed: retried
                Some(reason) if !self.ever_ok => {
                    use std::sync::atomic::Ordering::Relaxed;
                    if let Some(failed) = self.tls_failed.get(self.current) {
                        failed.store(true, Relaxed);
                    }
                    if self.tls_failed.iter().all(|f| f.load(Relaxed)) {
                        Failure::Fatal(UploadError::Tls {
                            server: self.base().to_owned(),
                            reason,
                        })
                    } else {
                        Failure::Retry(describe(&e))
                    }
                }
                _ => Failure::Retry(describe(&e)),
            })?;
        let status = response.status();
        if status.is_success() {
            return response
                .json::<T>()
                .await
                .map_err(|e| Failure::Retry(format!("unreadable answer: {}", describe(&e))));
        }
        let code = status.as_u16();
        let text = response.text().await.unwrap_or_default();
        let message = serde_json::from_str::<ErrorBody>(&text)
            .map_or_else(|_| text.trim().to_owned(), |b| b.message);
        Err(match code {
            401 | 403 => Failure::Fatal(UploadError::Refused {
                status: code,
                message,
            }),
            404 if ingest => Failure::SessionGone,
            408 | 429 | 500..=599 => Failure::Retry(format!("HTTP {code}: {message}")),
            _ => Failure::Fatal(UploadError::Rejected {
                status: code,
                message,
            }),
        })
    }

    fn ok(&mut self, stats: &super::status::Stats) {
        if self.failures > 0 {
            tracing::info!(server = self.base(), "connected again");
            self.waits = self.config.backoff.waits();
        }
        self.failures = 0;
        self.ever_ok = true;
        self.last_ok = Instant::now();
        stats.connection(Connection::Connected);
    }

    /// Notes a failure; waits the backoff, or gives up.
    async fn failed(
        &mut self,
        why: String,
        stats: &super::status::Stats,
    ) -> Result<(), UploadError> {
        self.failures += 1;
        stats.connection(Connection::Retrying);
        let waited = self.last_ok.elapsed();
        if let Some(limit) = self.config.give_up_after
            && waited >= limit
        {
            return Err(UploadError::Unreachable {
                server: self.base().to_owned(),
                waited_s: waited.as_secs_f64(),
                last: why,
            });
        }
        // endless: without_max_times
        let delay = self.waits.next().unwrap_or(self.config.backoff.max);
        if self.config.servers.len() > 1 {
            // the next instance: the same session lives in their shared database
            self.current = (self.current + 1) % self.config.servers.len();
            tracing::info!(server = self.base(), "trying the next server");
        }
        if self.failures == 1 || self.failures.is_multiple_of(10) {
            tracing::warn!(
                server = self.base(),
                failures = self.failures,
                retry_in_ms = delay.as_millis() as u64,
                "{why}"
            );
        }
        tokio::time::sleep(delay).await;
        Ok(())
    }
}

/// rustls's error somewhere in `e`'s causes, if TLS failed.
fn tls_failure(e: &reqwest::Error) -> Option<String> {
    rustls_cause(e)
}

fn rustls_cause(e: &(dyn std::error::Error + 'static)) -> Option<String> {
    if let Some(r) = e.downcast_ref::<rustls::Error>() {
        return Some(r.to_string());
    }
    // an io::Error hides the error it wraps (often another io::Error) from `source`
    let wrapped = e
        .downcast_ref::<std::io::Error>()
        .and_then(|io| io.get_ref())
        .and_then(|inner| rustls_cause(inner));
    wrapped.or_else(|| e.source().and_then(rustls_cause))
}

fn describe(e: &reqwest::Error) -> String {
    use std::error::Error;
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}

/// Uploads until the input has ended and every stride is acknowledged.
pub(super) async fn upload(
    config: &UploadConfig,
    shared: &Shared,
    north: NorthReference,
) -> Result<(), UploadError> {
    let mut http = reqwest::Client::builder()
        .timeout(config.request_timeout)
        .connect_timeout(config.request_timeout)
        .pool_idle_timeout(POOL_IDLE);
    if !config.ca_certs.is_empty() {
        http = http.tls_built_in_root_certs(false);
        for ca in &config.ca_certs {
            http = http.add_root_certificate(ca.clone());
        }
    }
    let http = http.build().map_err(|e| UploadError::Rejected {
        status: 0,
        message: format!("cannot build the HTTP client: {e}"),
    })?;
    let mut link = Link {
        config,
        current: 0,
        http,
        last_ok: Instant::now(),
        ever_ok: false,
        tls_failed: config
            .servers
            .iter()
            .map(|_| std::sync::atomic::AtomicBool::new(false))
            .collect(),
        failures: 0,
        waits: config.backoff.waits(),
    };
    let mut session = open_session(&mut link, shared, north).await?;
    let mut last_post = Instant::now();
    let mut stop_asked: Option<Instant> = None;
    loop {
        if shared.stopping() && stop_asked.is_none() {
            stop_asked = Some(Instant::now());
        }
        let (batch, pending) = {
            let outbox = shared.lock();
            (outbox.batch(config.batch_max), outbox.pending_len())
        };
        // stopped: the thread ends its input at the next sample, or is left after a grace
        let done =
            shared.input_done() || stop_asked.is_some_and(|t| t.elapsed() >= super::STOP_GRACE);
        if done && pending == 0 {
            let reason = if shared.stopping() {
                CloseReason::Stopped
            } else {
                CloseReason::Done
            };
            return close_session(&mut link, shared, session, reason).await;
        }
        let since = last_post.elapsed();
        let send = batch.len() >= config.batch_max
            || (!batch.is_empty() && (done || since >= config.batch_interval))
            || since >= config.heartbeat;
        if !send {
            let wait = if batch.is_empty() {
                config.heartbeat - since
            } else {
                config.batch_interval - since
            };
            let wait = if stop_asked.is_some() {
                wait.min(Duration::from_millis(100))
            } else {
                wait
            };
            tokio::select! {
                () = shared.notify.notified() => {}
                () = tokio::time::sleep(wait) => {}
            }
            continue;
        }
        match post(&link, session, &batch).await {
            Ok(ack) => {
                let mut outbox = shared.lock();
                outbox.ack(ack.acked_through)?;
                shared
                    .stats
                    .queue(outbox.pending_len(), outbox.acked_through());
                drop(outbox);
                link.ok(&shared.stats);
                last_post = Instant::now();
            }
            Err(Failure::Fatal(e)) => return Err(e),
            Err(Failure::SessionGone) => {
                tracing::warn!(
                    session,
                    "the server does not know the session: opening it again"
                );
                session = open_session(&mut link, shared, north).await?;
            }
            Err(Failure::Retry(why)) => link.failed(why, &shared.stats).await?,
        }
    }
}

async fn post(link: &Link<'_>, session: i64, batch: &[WireStride]) -> Result<IngestAck, Failure> {
    let body = StrideBatch {
        strides: batch.to_vec(),
    };
    let request = link
        .http
        .post(link.url(&format!("/api/v1/sessions/{session}/strides")))
        .json(&body);
    let ack: IngestAck = link.send(request, true).await?;
    tracing::debug!(
        session,
        sent = batch.len(),
        acked_through = ack.acked_through,
        stored = ack.stored,
        duplicates = ack.duplicates,
        "batch acknowledged"
    );
    Ok(ack)
}

/// Signs off: closes the session, saying why, retrying like every request. A session the
/// server no longer knows needs no closing.
async fn close_session(
    link: &mut Link<'_>,
    shared: &Shared,
    session: i64,
    reason: CloseReason,
) -> Result<(), UploadError> {
    let body = CloseSession { reason };
    loop {
        let request = link
            .http
            .post(link.url(&format!("/api/v1/sessions/{session}/close")))
            .json(&body);
        match link.send::<SessionClosed>(request, true).await {
            Ok(closed) => {
                link.ok(&shared.stats);
                tracing::info!(
                    session_id = closed.session_id,
                    reason = reason.as_str(),
                    "signed off"
                );
                return Ok(());
            }
            Err(Failure::SessionGone) => return Ok(()),
            Err(Failure::Fatal(e)) => return Err(e),
            Err(Failure::Retry(why)) => link.failed(why, &shared.stats).await?,
        }
    }
}

/// Opens or resumes the session, retrying until it works or the budget is spent.
async fn open_session(
    link: &mut Link<'_>,
    shared: &Shared,
    north: NorthReference,
) -> Result<i64, UploadError> {
    let client_session = shared.lock().client_session().to_owned();
    let body = CreateSession {
        responder: link.config.responder.clone(),
        agent_started_ms: super::now_ms(),
        north,
        client_session: Some(client_session.clone()),
        entrance: link.config.entrance.clone(),
    };
    loop {
        let request = link.http.post(link.url("/api/v1/sessions")).json(&body);
        match link.send::<SessionCreated>(request, false).await {
            Ok(created) => {
                let mut outbox = shared.lock();
                if outbox.server_is_missing_dropped(created.acked_through) {
                    return Err(UploadError::Diverged {
                        session_id: created.session_id,
                        server_acked: created.acked_through,
                        dropped_through: outbox.acked_through().max(
                            outbox
                                .batch(1)
                                .first()
                                .map_or(outbox.last_seq(), |s| s.seq.get() - 1),
                        ),
                        dir: outbox.dir().display().to_string(),
                    });
                }
                outbox.ack(created.acked_through)?;
                shared
                    .stats
                    .queue(outbox.pending_len(), outbox.acked_through());
                drop(outbox);
                link.ok(&shared.stats);
                tracing::info!(
                    session_id = created.session_id,
                    resumed = created.resumed,
                    acked_through = created.acked_through,
                    client_session,
                    "session open"
                );
                return Ok(created.session_id);
            }
            Err(Failure::Fatal(e)) => return Err(e),
            Err(Failure::SessionGone) => {
                link.failed("session route not found".into(), &shared.stats)
                    .await?;
            }
            Err(Failure::Retry(why)) => link.failed(why, &shared.stats).await?,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The `n`th wait of `runs` runs of failures, each with its own jitter.
    fn nth_waits(b: &Backoff, n: usize, runs: u64) -> Vec<Duration> {
        (0..runs)
            .map(|seed| {
                let mut waits = b.builder().with_jitter_seed(seed).build();
                waits.nth(n - 1).unwrap()
            })
            .collect()
    }

    #[test]
    fn backoff_doubles_to_its_ceiling_and_jitters_down_to_half() {
        let b = Backoff {
            initial: Duration::from_millis(100),
            max: Duration::from_secs(2),
        };
        // backon computes in f32: a microsecond either way
        let slack = Duration::from_micros(1);
        for (n, d_ms) in [
            (1, 100),
            (2, 200),
            (3, 400),
            (4, 800),
            (5, 1600),
            (6, 2000),
            (40, 2000),
        ] {
            let d = Duration::from_millis(d_ms);
            let waits = nth_waits(&b, n, 400);
            let (least, most) = (waits.iter().min().unwrap(), waits.iter().max().unwrap());
            assert!(
                *least + slack >= d / 2 && *most <= d + slack,
                "failure {n}: {least:?}..{most:?}, expected {:?}..{d:?}",
                d / 2
            );
            // the jitter spans the range: some waits near half, some near the whole
            assert!(
                *least < d.mul_f64(0.55) && *most > d.mul_f64(0.95),
                "failure {n}: {least:?}..{most:?}"
            );
        }
    }

    #[test]
    fn every_run_of_failures_starts_from_the_first_delay_and_never_runs_out() {
        let b = Backoff::default();
        let mut waits = b.waits();
        let first = waits.next().unwrap();
        assert!(first >= Duration::from_millis(50) - Duration::from_micros(1));
        assert!(first <= Duration::from_millis(100) + Duration::from_micros(1));
        assert_eq!(waits.take(10_000).count(), 10_000);
    }
}
