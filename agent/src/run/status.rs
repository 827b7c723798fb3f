//! The agent's live counters and how they are shown: a one-line status on a terminal, a
//! structured log line every ten seconds otherwise.

use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// The uploader's connection to the server.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Connection {
    /// Not yet connected.
    Connecting = 0,
    /// The last request succeeded.
    Connected = 1,
    /// The last request failed; retrying with backoff.
    Retrying = 2,
}

impl Connection {
    fn from_u8(v: u8) -> Self {
        match v {
            1 => Self::Connected,
            2 => Self::Retrying,
            _ => Self::Connecting,
        }
    }

    /// A word for the status line.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Connecting => "connecting",
            Self::Connected => "connected",
            Self::Retrying => "retrying",
        }
    }
}

/// Counters shared by the tracking thread, the uploader and the status display.
#[derive(Debug, Default)]
pub struct Stats {
    samples: AtomicU64,
    strides: AtomicU64,
    /// Horizontal distance (m) as `f64` bits.
    distance_bits: AtomicU64,
    queue: AtomicUsize,
    acked: AtomicU64,
    connection: AtomicU8,
    backpressure: AtomicBool,
}

/// A copy of the counters at one moment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    /// Samples read.
    pub samples: u64,
    /// Strides tracked (skipped ones included).
    pub strides: u64,
    /// Horizontal distance walked (m).
    pub distance_m: f64,
    /// Strides in the outbox not yet acknowledged.
    pub queue: usize,
    /// Highest seq acknowledged.
    pub acked: u64,
    /// The connection.
    pub connection: Connection,
    /// Whether reading is paused because the outbox is full.
    pub backpressure: bool,
}

impl Stats {
    /// Counts one sample.
    pub fn sample(&self) {
        self.samples.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts one stride of `length_m` metres.
    pub fn stride(&self, length_m: f64) {
        self.strides.fetch_add(1, Ordering::Relaxed);
        let d = f64::from_bits(self.distance_bits.load(Ordering::Relaxed)) + length_m;
        self.distance_bits.store(d.to_bits(), Ordering::Relaxed);
    }

    /// Sets the outbox's queue length and the highest acknowledged seq.
    pub fn queue(&self, len: usize, acked: u64) {
        self.queue.store(len, Ordering::Relaxed);
        self.acked.store(acked, Ordering::Relaxed);
    }

    /// Sets the connection state.
    pub fn connection(&self, c: Connection) {
        self.connection.store(c as u8, Ordering::Relaxed);
    }

    /// Sets whether reading is paused by a full outbox.
    pub fn backpressure(&self, on: bool) {
        self.backpressure.store(on, Ordering::Relaxed);
    }

    /// The counters now.
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            samples: self.samples.load(Ordering::Relaxed),
            strides: self.strides.load(Ordering::Relaxed),
            distance_m: f64::from_bits(self.distance_bits.load(Ordering::Relaxed)),
            queue: self.queue.load(Ordering::Relaxed),
            acked: self.acked.load(Ordering::Relaxed),
            connection: Connection::from_u8(self.connection.load(Ordering::Relaxed)),
            backpressure: self.backpressure.load(Ordering::Relaxed),
        }
    }
}

/// The status line for `now` after `then`, `dt` apart.
pub fn line(now: &Snapshot, then: &Snapshot, dt: Duration) -> String {
    let rate = (now.samples - then.samples) as f64 / dt.as_secs_f64().max(1e-3);
    format!(
        "{rate:5.0} samples/s | {} strides | {:.1} m | queue {}{} | {}",
        now.strides,
        now.distance_m,
        now.queue,
        if now.backpressure {
            " (FULL: input paused)"
        } else {
            ""
        },
        now.connection.as_str()
    )
}

/// Shows the status until `done` says stop: a spinner line on a terminal, a log line
/// every ten seconds otherwise.
pub async fn report(stats: std::sync::Arc<Stats>, terminal: bool) {
    let period = if terminal {
        Duration::from_millis(500)
    } else {
        Duration::from_secs(10)
    };
    let bar = terminal.then(|| {
        let bar = indicatif::ProgressBar::new_spinner();
        bar.set_style(
            indicatif::ProgressStyle::with_template("{spinner} {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
        );
        bar
    });
    let mut then = stats.snapshot();
    let mut at = Instant::now();
    let mut tick = tokio::time::interval(period);
    tick.tick().await;
    loop {
        tick.tick().await;
        let now = stats.snapshot();
        let dt = at.elapsed();
        match &bar {
            Some(bar) => {
                bar.set_message(line(&now, &then, dt));
                bar.tick();
            }
            None => tracing::info!(
                samples_per_s = ((now.samples - then.samples) as f64 / dt.as_secs_f64()).round(),
                strides = now.strides,
                distance_m = (now.distance_m * 10.0).round() / 10.0,
                queue = now.queue,
                acked_through = now.acked,
                connection = now.connection.as_str(),
                "status"
            ),
        }
        then = now;
        at = Instant::now();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_status_line_names_rate_strides_distance_queue_and_connection() {
        let stats = Stats::default();
        let then = stats.snapshot();
        for _ in 0..400 {
            stats.sample();
        }
        stats.stride(1.25);
        stats.stride(1.25);
        stats.queue(3, 7);
        stats.connection(Connection::Retrying);
        let now = stats.snapshot();
        assert_eq!(
            line(&now, &then, Duration::from_secs(2)),
            "  200 samples/s | 2 strides | 2.5 m | queue 3 | retrying"
        );
        stats.backpressure(true);
        assert!(line(&stats.snapshot(), &then, Duration::from_secs(2)).contains("FULL"));
    }
}
