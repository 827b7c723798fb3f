//! The server's settings, as the library receives them (the binary parses them from flags
//! and the environment).

use std::time::Duration;

/// Status and PASS alarm timings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timings {
    /// A responder whose agent has not been heard from for this long is stale.
    pub stale: Duration,
    /// ... and for this long, lost.
    pub lost: Duration,
    /// In contact without a new stride for this long: PASS pre-alert (NFPA 1982: 20 s).
    pub pre_alert: Duration,
    /// ... and for this long: PASS alarm (NFPA 1982: 30 s).
    pub alarm: Duration,
    /// How often the status ticker evaluates the timings.
    pub tick: Duration,
    /// How often the live feed pings its clients.
    pub ping: Duration,
}

impl Default for Timings {
    fn default() -> Self {
        Self {
            stale: Duration::from_secs(5),
            lost: Duration::from_secs(30),
            pre_alert: Duration::from_secs(20),
            alarm: Duration::from_secs(30),
            tick: Duration::from_millis(250),
            ping: Duration::from_secs(15),
        }
    }
}

/// Everything the server needs to run.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// The store: a SQLite file (created if missing) or a PostgreSQL URL.
    pub db: crate::store::Backend,
    /// Status and alarm timings.
    pub timings: Timings,
    /// Height of one storey (m), for floors from height.
    pub storey_height_m: f64,
    /// Most strides accepted in one batch.
    pub max_batch: usize,
    /// Largest request body accepted (bytes).
    pub max_body_bytes: usize,
    /// Capacity of the writer's queue; a full queue answers 503 with Retry-After.
    pub writer_queue: usize,
    /// Most queued commands the writer puts in one transaction.
    pub writer_batch: usize,
    /// Longest a request may take before it is answered 503 with `Retry-After` (it may
    /// have been applied); more than zero.
    pub request_timeout: Duration,
    /// Capacity of the live feed's broadcast channel: a subscriber further behind than
    /// this gets a fresh snapshot.
    pub live_buffer: usize,
    /// How many recent live deltas are kept for `?since=` resumption.
    pub replay_ring: usize,
    /// Read pool size.
    pub read_connections: u32,
    /// Timeouts and the cap on client connections.
    pub connections: crate::conn::Limits,
}

impl Config {
    /// Defaults for the store `db` (a path is a SQLite file).
    pub fn new(db: impl Into<crate::store::Backend>) -> Self {
        Self {
            db: db.into(),
            timings: Timings::default(),
            storey_height_m: 3.0,
            max_batch: 500,
            max_body_bytes: 1 << 20,
            writer_queue: 4096,
            writer_batch: 256,
            request_timeout: Duration::from_secs(10),
            live_buffer: 4096,
            replay_ring: 4096,
            read_connections: 4,
            connections: crate::conn::Limits::default(),
        }
    }
}
