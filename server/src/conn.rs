//! Connections: accepted by the server's own loop over hyper rather than by `axum::serve`,
//! for the limits production HTTP servers have and `axum::serve` does not.
//!
//! - **Header timeout**: a connection that has not sent a whole request head within
//!   [`Limits::header_timeout`] of its first byte (or of being accepted, TLS handshake
//!   included) is closed. A client that sends half a header and stops holds nothing.
//! - **Idle timeout**: a kept-alive connection with no request for [`Limits::idle_timeout`]
//!   is closed; so is one serving a request when no byte has moved either way for as long
//!   (a client that stopped reading its answer). A request's own time is bounded by the
//!   request timeout (a slow body is answered 503), and a streamed answer moves bytes.
//! - **Stopping**: accepting stops, every connection is asked to finish its request and
//!   close, and one still open after [`SHUTDOWN_GRACE`] is closed.
//! - **Connection cap**: at most [`Limits::max_connections`] connections are served. Beyond
//!   it a connection goes to the overflow lane: at most [`OVERFLOW`] connections, each with
//!   a header timeout of at most [`OVERFLOW_HEADER_TIMEOUT`], which answer `/healthz` and
//!   answer everything else 503 `too-many-connections` (with `Retry-After`), then close. A
//!   newcomer to a full lane evicts its oldest member still sending its request, so a
//!   health probe always gets in, and one whose request is in is answered however many
//!   come after it.
//! - **Descriptors**: [`cap`] (for the binary's flag) and [`serve`] (for any embedding)
//!   raise the soft descriptor limit to the hard one and keep the cap
//!   [`RESERVED_DESCRIPTORS`] below it (the database, the overflow lane).
//!
//! A WebSocket leaves these timeouts when it is upgraded (its own pings keep it honest),
//! but keeps its seat within the cap until its socket closes.

use crate::tls::Tls;
use axum::Router;
use axum::body::{Body, Bytes};
use axum::http::{Request, Response, StatusCode, header};
use hyper::body::{Frame, Incoming, SizeHint};
use hyper::server::conn::http1;
use hyper_util::rt::TokioIo;
use std::collections::VecDeque;
use std::convert::Infallible;
use std::future::Future;
use std::io;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Notify, OwnedSemaphorePermit, Semaphore, mpsc, oneshot, watch};
use tokio::time::Instant;
use tower::ServiceExt;

/// Most connections in the overflow lane (see the module's documentation).
pub const OVERFLOW: usize = 64;

/// Longest an overflow connection may take to send its request head.
pub const OVERFLOW_HEADER_TIMEOUT: Duration = Duration::from_secs(1);

/// Descriptors kept free below the limit for what is not a client connection: the
/// database's files and connections, the overflow lane, the log.
pub const RESERVED_DESCRIPTORS: u64 = 256;

/// The default connection cap, when the descriptor limit allows it.
pub const DEFAULT_MAX_CONNECTIONS: usize = 4096;

/// The connection limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Longest from a connection's first byte (or its acceptance) to a whole request head.
    pub header_timeout: Duration,
    /// Longest a kept-alive connection waits for its next request.
    pub idle_timeout: Duration,
    /// Most connections served at once (beyond: the overflow lane).
    pub max_connections: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            header_timeout: Duration::from_secs(10),
            idle_timeout: Duration::from_secs(60),
            max_connections: DEFAULT_MAX_CONNECTIONS,
        }
    }
}

/// Why the connection cap cannot be what was asked.
#[derive(Debug, thiserror::Error)]
#[error(
    "--max-connections {asked} is more than the descriptor limit ({limit}) allows: at most \
     {most} (the limit less {RESERVED_DESCRIPTORS} for the database and the overflow lane); \
     raise the hard limit (ulimit -Hn, LimitNOFILE= in a systemd unit, nofile in Docker) \
     or ask for fewer"
)]
pub struct CapError {
    asked: usize,
    limit: u64,
    most: usize,
}

/// Raises the soft descriptor limit as far as the hard limit allows and returns the
/// connection cap: `asked`, or [`DEFAULT_MAX_CONNECTIONS`], at most the limit less
/// [`RESERVED_DESCRIPTORS`]. Asking for more than that is an error; the default shrinks.
pub fn cap(asked: Option<usize>) -> Result<usize, CapError> {
    let (limit, most) = room();
    match asked {
        Some(asked) if asked > most => Err(CapError { asked, limit, most }),
        Some(asked) => Ok(asked.max(1)),
        None => Ok(DEFAULT_MAX_CONNECTIONS.min(most)),
    }
}

/// Raises the soft descriptor limit to the hard one; the limit, and the most connections
/// that leave [`RESERVED_DESCRIPTORS`] free below it.
fn room() -> (u64, usize) {
    let limit = match rlimit::increase_nofile_limit(u64::MAX) {
        Ok(n) => n,
        Err(e) => {
            tracing::warn!(error = %e, "could not raise the descriptor limit");
            rlimit::getrlimit(rlimit::Resource::NOFILE).map_or(1024, |(soft, _)| soft)
        }
    };
    let most = usize::try_from(limit.saturating_sub(RESERVED_DESCRIPTORS))
        .unwrap_or(usize::MAX)
        .max(1);
    (limit, most)
}

/// Serves `router` on `listener` within `limits`, over TLS when `tls` is given, until
/// `shutdown` turns true; then stops accepting, asks every connection to finish its
/// request and close, and returns when all have.
pub async fn serve(
    listener: TcpListener,
    router: Router,
    limits: Limits,
    tls: Option<Arc<Tls>>,
    mut shutdown: watch::Receiver<bool>,
) {
    // the binary checks its flag against the limit ([`cap`]); an embedding (the demo, the
    // tests) may not have, and the cap must stay below the descriptors there are
    let mut limits = limits;
    let (limit, most) = room();
    if limits.max_connections > most {
        tracing::warn!(
            asked = limits.max_connections,
            descriptors = limit,
            cap = most,
            "the connection cap is lowered below the descriptor limit"
        );
        limits.max_connections = most;
    }
    let main = Arc::new(Semaphore::new(limits.max_connections));
    let overflow = Arc::new(Lane::default());
    // every connection task holds a sender: when all are dropped, all have finished
    let (alive, mut finished) = mpsc::channel::<()>(1);
    let mut complaint = Complaint::default();
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            _ = shutdown.wait_for(|&s| s) => break,
        };
        let stream = match accepted {
            Ok((stream, _)) => stream,
            Err(e) if is_per_connection(&e) => continue,
            Err(e) => {
                // out of descriptors, most often: wait for some to close
                complaint.say(|| tracing::warn!(error = %e, "accepting a connection failed"));
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let _ = stream.set_nodelay(true);
        let seat = match Arc::clone(&main).try_acquire_owned() {
            Ok(permit) => Seat::Main(permit),
            Err(_) => {
                complaint.say(|| {
                    tracing::warn!(
                        cap = limits.max_connections,
                        "the connection cap is reached: new connections get /healthz only"
                    );
                });
                Seat::Overflow(overflow.admit())
            }
        };
        let job = Connection {
            router: router.clone(),
            limits,
            tls: tls.clone(),
            shutdown: shutdown.clone(),
            _alive: alive.clone(),
        };
        tokio::spawn(job.run(stream, seat));
    }
    drop(alive);
    // each connection ends within the grace; the bound is for the one that would not
    let _ = tokio::time::timeout(SHUTDOWN_GRACE + Duration::from_secs(1), finished.recv()).await;
}

/// Accept errors that concern one connection only (it was reset before it was accepted).
fn is_per_connection(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::ConnectionRefused
            | io::ErrorKind::ConnectionAborted
            | io::ErrorKind::ConnectionReset
    )
}

/// A warning said at most once a second.
#[derive(Default)]
struct Complaint {
    last: Option<Instant>,
}

impl Complaint {
    fn say(&mut self, say: impl FnOnce()) {
        let now = Instant::now();
        if self
            .last
            .is_none_or(|t| now.duration_since(t) >= Duration::from_secs(1))
        {
            self.last = Some(now);
            say();
        }
    }
}

/// Where a connection is served.
enum Seat {
    /// Within the cap.
    Main(OwnedSemaphorePermit),
    /// Beyond it.
    Overflow(LaneSeat),
}

/// The overflow lane: its members, oldest first, each with the sender whose drop evicts it.
#[derive(Default)]
struct Lane {
    next: AtomicU64,
    members: Mutex<VecDeque<(u64, oneshot::Sender<()>)>>,
}

impl Lane {
    fn admit(self: &Arc<Self>) -> LaneSeat {
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        let (evict, evicted) = oneshot::channel();
        let mut members = self.members.lock().unwrap_or_else(|p| p.into_inner());
        if members.len() >= OVERFLOW {
            members.pop_front();
        }
        members.push_back((id, evict));
        LaneSeat {
            id,
            evicted,
            lane: Arc::clone(self),
        }
    }

    /// Takes member `id` out of the eviction queue, now that its request head is in and
    /// is being answered (a flood of newcomers must not cut a probe off mid-answer): the
    /// caller holds the returned sender for as long as the connection lasts. Such a member
    /// closes once answered (no keep-alive in the lane), so the lane exceeds
    /// [`OVERFLOW`] only by the answers being written.
    fn answering(&self, id: u64) -> Option<oneshot::Sender<()>> {
        let mut members = self.members.lock().unwrap_or_else(|p| p.into_inner());
        let at = members.iter().position(|(m, _)| *m == id)?;
        members.remove(at).map(|(_, evict)| evict)
    }
}

/// A seat in the overflow lane; leaving it frees it.
struct LaneSeat {
    id: u64,
    evicted: oneshot::Receiver<()>,
    lane: Arc<Lane>,
}

impl Drop for LaneSeat {
    fn drop(&mut self) {
        let mut members = self.lane.members.lock().unwrap_or_else(|p| p.into_inner());
        members.retain(|(id, _)| *id != self.id);
    }
}

/// What a connection is doing, for its timeouts.
#[derive(Debug, Clone, Copy)]
enum Phase {
    /// Reading a request head since then (or accepted then, or shaking hands).
    Reading(Instant),
    /// Serving this many requests (one, in HTTP/1.1).
    Busy(u32),
    /// Waiting for the next request since then.
    Idle(Instant),
}

/// A connection's phase, shared by its socket (bytes read), its requests (begun, ended)
/// and its watchdog (woken at each change).
struct Activity {
    phase: Mutex<Phase>,
    changed: Notify,
    /// When the connection began, and when a byte last moved either way since (ms after).
    born: Instant,
    moved_ms: AtomicU64,
}

impl Activity {
    fn new() -> Arc<Self> {
        let now = Instant::now();
        Arc::new(Self {
            phase: Mutex::new(Phase::Reading(now)),
            changed: Notify::new(),
            born: now,
            moved_ms: AtomicU64::new(0),
        })
    }

    /// Bytes went in or out.
    fn moved(&self) {
        let ms = self.born.elapsed().as_millis() as u64;
        self.moved_ms.fetch_max(ms, Ordering::Relaxed);
    }

    fn set(&self, f: impl FnOnce(Phase) -> Option<Phase>) {
        let mut phase = self.phase.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(next) = f(*phase) {
            *phase = next;
            drop(phase);
            self.changed.notify_one();
        }
    }

    fn read_some(&self) {
        self.set(|p| matches!(p, Phase::Idle(_)).then(|| Phase::Reading(Instant::now())));
    }

    fn begin(self: &Arc<Self>) -> Busy {
        self.set(|p| match p {
            Phase::Busy(n) => Some(Phase::Busy(n + 1)),
            _ => Some(Phase::Busy(1)),
        });
        Busy(Arc::clone(self))
    }

    fn deadline(&self, header: Duration, idle: Duration) -> Option<Instant> {
        match *self.phase.lock().unwrap_or_else(|p| p.into_inner()) {
            Phase::Reading(t) => Some(t + header),
            Phase::Idle(t) => Some(t + idle),
            // a request may wait (for its commit, within the request timeout), but not for
            // ever: no byte either way for the idle timeout, and a client that stopped
            // reading its answer is closed
            Phase::Busy(_) => {
                let moved = Duration::from_millis(self.moved_ms.load(Ordering::Relaxed));
                Some(self.born + moved + idle)
            }
        }
    }

    /// Resolves when the connection has overstayed its phase's timeout.
    async fn expired(&self, header: Duration, idle: Duration) {
        loop {
            let changed = self.changed.notified();
            tokio::pin!(changed);
            changed.as_mut().enable();
            match self.deadline(header, idle) {
                Some(d) if d <= Instant::now() => return,
                Some(d) => {
                    tokio::select! {
                        () = tokio::time::sleep_until(d) => {}
                        () = changed => {}
                    }
                }
                None => changed.await,
            }
        }
    }
}

/// A request in progress: dropped with its answer's body (or its handler, if cut short).
struct Busy(Arc<Activity>);

impl Drop for Busy {
    fn drop(&mut self) {
        self.0.set(|p| match p {
            Phase::Busy(n) if n > 1 => Some(Phase::Busy(n - 1)),
            _ => Some(Phase::Idle(Instant::now())),
        });
    }
}

/// An answer's body that holds its request's [`Busy`] until hyper has sent it all.
struct Answer {
    body: Body,
    _busy: Busy,
}

impl hyper::body::Body for Answer {
    type Data = Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, axum::Error>>> {
        Pin::new(&mut self.body).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.body.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.body.size_hint()
    }
}

/// A socket that tells its [`Activity`] when bytes arrive.
struct Watched<S> {
    io: S,
    activity: Arc<Activity>,
    /// The connection's seat within the cap: it goes with the socket, into a WebSocket
    /// when the connection is upgraded, and is freed when the socket closes.
    _permit: Option<OwnedSemaphorePermit>,
}

impl<S: AsyncRead + Unpin> AsyncRead for Watched<S> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let before = buf.filled().len();
        let r = Pin::new(&mut self.io).poll_read(cx, buf);
        if matches!(r, Poll::Ready(Ok(()))) && buf.filled().len() > before {
            self.activity.moved();
            self.activity.read_some();
        }
        r
    }
}

impl<S: AsyncWrite + Unpin> AsyncWrite for Watched<S> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let r = Pin::new(&mut self.io).poll_write(cx, buf);
        if matches!(r, Poll::Ready(Ok(n)) if n > 0) {
            self.activity.moved();
        }
        r
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.io).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.io).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let r = Pin::new(&mut self.io).poll_write_vectored(cx, bufs);
        if matches!(r, Poll::Ready(Ok(n)) if n > 0) {
            self.activity.moved();
        }
        r
    }

    fn is_write_vectored(&self) -> bool {
        self.io.is_write_vectored()
    }
}

/// One accepted connection's task.
struct Connection {
    router: Router,
    limits: Limits,
    tls: Option<Arc<Tls>>,
    shutdown: watch::Receiver<bool>,
    _alive: mpsc::Sender<()>,
}

/// What a connection is served with, once accepted (and its TLS handshake done).
struct Ctx {
    /// Its seat within the cap (`None` in the overflow lane).
    permit: Option<OwnedSemaphorePermit>,
    activity: Arc<Activity>,
    header: Duration,
    idle: Duration,
    /// In the overflow lane: `/healthz` only, then close.
    overflowing: bool,
    /// Its lane and id there, when overflowing.
    lane: Option<(Arc<Lane>, u64)>,
}

impl Connection {
    async fn run(self, stream: TcpStream, seat: Seat) {
        let activity = Activity::new();
        let (header, overflowing) = match &seat {
            Seat::Main(_) => (self.limits.header_timeout, false),
            Seat::Overflow(_) => (
                self.limits.header_timeout.min(OVERFLOW_HEADER_TIMEOUT),
                true,
            ),
        };
        let (permit, lane) = match seat {
            Seat::Main(permit) => (Some(permit), None),
            Seat::Overflow(s) => (None, Some(s)),
        };
        let ctx = Ctx {
            permit,
            activity,
            header,
            idle: self.limits.idle_timeout,
            overflowing,
            lane: lane.as_ref().map(|s| (Arc::clone(&s.lane), s.id)),
        };
        let evicted = async {
            match lane {
                Some(mut s) => {
                    let _ = (&mut s.evicted).await;
                }
                None => std::future::pending().await,
            }
        };
        tokio::pin!(evicted);
        match self.tls.clone() {
            None => self.serve(stream, ctx, evicted).await,
            Some(tls) => {
                let deadline = Instant::now() + header;
                // a TLS connection begins with a handshake record; anything else is plain
                // HTTP sent to the TLS port, and gets told so in plain HTTP
                let mut first = [0u8; 1];
                match tokio::time::timeout_at(deadline, stream.peek(&mut first)).await {
                    Ok(Ok(1)) if first[0] != TLS_HANDSHAKE => {
                        https_required(stream).await;
                        return;
                    }
                    Ok(Ok(1)) => {}
                    _ => return,
                }
                let handshake = tokio::time::timeout_at(deadline, tls.acceptor().accept(stream));
                let stream = tokio::select! {
                    h = handshake => match h {
                        Ok(Ok(s)) => s,
                        Ok(Err(e)) => {
                            tracing::debug!(error = %e, "TLS handshake failed");
                            return;
                        }
                        Err(_) => return,
                    },
                    () = &mut evicted => return,
                };
                self.serve(stream, ctx, evicted).await
            }
        }
    }

    async fn serve<S>(mut self, io: S, ctx: Ctx, mut evicted: Pin<&mut impl Future<Output = ()>>)
    where
        S: AsyncRead + AsyncWrite + Unpin + Send + 'static,
    {
        let Ctx {
            permit,
            activity,
            header,
            idle,
            overflowing,
            lane,
        } = ctx;
        // the lane's evicting sender, once this connection's request is being answered:
        // held by the service, which lives as long as the connection
        let hold = Arc::new(Mutex::new(None));
        let activity = &activity;
        let io = TokioIo::new(Watched {
            io,
            activity: Arc::clone(activity),
            _permit: permit,
        });
        let router = self.router.clone();
        let for_requests = Arc::clone(activity);
        let service = hyper::service::service_fn(move |req: Request<Incoming>| {
            let busy = for_requests.begin();
            let router = router.clone();
            if let Some((lane, id)) = &lane {
                let evict = lane.answering(*id);
                *hold.lock().unwrap_or_else(|p| p.into_inner()) = evict;
            }
            async move {
                let answer = if overflowing && req.uri().path() != "/healthz" {
                    too_many_connections()
                } else {
                    match router.oneshot(req.map(Body::new)).await {
                        Ok(a) => a,
                        Err(never) => match never {},
                    }
                };
                Ok::<_, Infallible>(answer.map(|body| Answer { body, _busy: busy }))
            }
        });
        let conn = http1::Builder::new()
            .keep_alive(!overflowing)
            .serve_connection(io, service)
            .with_upgrades();
        tokio::pin!(conn);
        let mut closing = false;
        // once closing, a request gets this long to finish: a client that stops reading a
        // long answer must not hold the stop (and the writer's last commit) for ever
        let grace = tokio::time::sleep(Duration::MAX / 4);
        tokio::pin!(grace);
        loop {
            tokio::select! {
                r = conn.as_mut() => {
                    if let Err(e) = r {
                        tracing::debug!(error = %e, "connection ended with an error");
                    }
                    return;
                }
                () = activity.expired(header, idle) => {
                    tracing::debug!("connection closed: it overstayed its timeout");
                    return;
                }
                () = &mut evicted => return,
                _ = self.shutdown.wait_for(|&s| s), if !closing => {
                    closing = true;
                    conn.as_mut().graceful_shutdown();
                    grace.as_mut().reset(Instant::now() + SHUTDOWN_GRACE);
                }
                () = &mut grace => {
                    tracing::debug!("connection closed: it outlasted the shutdown grace");
                    return;
                }
            }
        }
    }
}

/// How long a connection may take to finish its request once the server is stopping.
pub const SHUTDOWN_GRACE: Duration = Duration::from_secs(15);

/// The first byte of a TLS connection: a handshake record.
const TLS_HANDSHAKE: u8 = 0x16;

/// The answer, in plain HTTP, to plain HTTP sent to the TLS port; then the connection
/// closes.
async fn https_required(mut stream: TcpStream) {
    use tokio::io::AsyncWriteExt;
    let body = serde_json::json!({
        "error": "https-required",
        "message": "this server speaks HTTPS only: use an https:// URL",
    })
    .to_string();
    let answer = format!(
        "HTTP/1.1 400 Bad Request\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
        body.len()
    );
    let write = async {
        stream.write_all(answer.as_bytes()).await?;
        stream.shutdown().await?;
        // unread input at close would reset the connection, and the client could lose the
        // answer: read (and drop) what it sent until it closes
        use tokio::io::AsyncReadExt;
        let mut sink = [0u8; 1024];
        while stream.read(&mut sink).await? > 0 {}
        io::Result::Ok(())
    };
    let _ = tokio::time::timeout(Duration::from_secs(1), write).await;
}

/// The overflow lane's answer to anything but `/healthz`.
fn too_many_connections() -> Response<Body> {
    let body = serde_json::json!({
        "error": "too-many-connections",
        "message": "the server holds as many connections as it may; retry shortly",
    });
    let mut r = Response::new(Body::from(body.to_string()));
    *r.status_mut() = StatusCode::SERVICE_UNAVAILABLE;
    let h = r.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        header::HeaderValue::from_static("application/json"),
    );
    h.insert(header::RETRY_AFTER, header::HeaderValue::from_static("1"));
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(start_paused = true)]
    async fn a_connection_expires_by_its_phase() {
        let (header, idle) = (Duration::from_secs(2), Duration::from_secs(5));
        let a = Activity::new();
        let t0 = Instant::now();
        a.expired(header, idle).await;
        assert_eq!(
            t0.elapsed(),
            header,
            "accepted and silent: the header timeout"
        );
        // a request in progress lasts while bytes move, and ends the idle time after the
        // last of them
        let busy = a.begin();
        for _ in 0..20 {
            let waited = tokio::time::timeout(Duration::from_secs(1), a.expired(header, idle));
            assert!(waited.await.is_err(), "bytes moved within the idle time");
            a.moved();
        }
        let t = Instant::now();
        a.expired(header, idle).await;
        assert_eq!(t.elapsed(), idle, "no byte for the idle time");
        drop(busy);
        let t1 = Instant::now();
        tokio::time::sleep(Duration::from_secs(1)).await;
        // bytes of the next request: the header timeout runs from them
        a.read_some();
        a.expired(header, idle).await;
        assert_eq!(t1.elapsed(), Duration::from_secs(1) + header);
    }

    #[test]
    fn a_full_lane_evicts_its_oldest() {
        let lane = Arc::new(Lane::default());
        use tokio::sync::oneshot::error::TryRecvError;
        let mut seats: Vec<LaneSeat> = (0..OVERFLOW).map(|_| lane.admit()).collect();
        let waiting = |s: &mut LaneSeat| s.evicted.try_recv() == Err(TryRecvError::Empty);
        assert!(seats.iter_mut().all(waiting));
        let newest = lane.admit();
        assert!(!waiting(&mut seats[0]), "the oldest is evicted");
        assert!(seats[1..].iter_mut().all(waiting));
        drop(seats);
        let members = lane.members.lock().expect("lock").len();
        assert_eq!(members, 1, "leaving frees the seats");
        drop(newest);
        // a member whose request is being answered is out of the queue: a flood of
        // newcomers evicts the others, not it, while its sender is held
        let mut seats: Vec<LaneSeat> = (0..OVERFLOW).map(|_| lane.admit()).collect();
        let held = lane.answering(seats[0].id).expect("a member");
        let flood: Vec<LaneSeat> = (0..2 * OVERFLOW).map(|_| lane.admit()).collect();
        assert!(waiting(&mut seats[0]), "answered, not evicted");
        assert!(seats[1..].iter_mut().all(|s| !waiting(s)));
        drop(held);
        assert!(!waiting(&mut seats[0]), "its connection's end lets it go");
        drop(flood);
    }
}
