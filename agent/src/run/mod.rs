//! `strider-agent run`: the agent live. A dedicated thread reads the source, paces it,
//! runs the (synchronous) tracker and appends every stride to the [`outbox`] (fsync'd)
//! before it can be sent; an async uploader posts the outbox to the server in batches and
//! drops what the server acknowledges; a status task shows the counters.
//!
//! ```text
//! source ──▶ [thread: pace ─▶ Tracker::push ─▶ outbox.append + fsync] ──notify──▶
//!            [task: batch ─▶ POST /strides ─▶ ack ─▶ outbox.ack]   [task: status]
//! ```
//!
//! Back-pressure: when the outbox holds `outbox_max_strides` unacknowledged strides, the
//! thread stops reading the source and logs an error every five seconds until there is
//! room again. Nothing is ever dropped; a serial device's own buffer may overflow meanwhile,
//! which the tracker sees as a gap.

pub mod outbox;
pub mod source;
pub mod status;
pub mod upload;

use crate::input::{InputError, SampleReader, Units};
use outbox::{Leg, Outbox, OutboxError};
/// The server's URL in [`UploadConfig`], so that callers need not name the HTTP client.
pub use reqwest::Url;
use source::{Pacer, Source, SourceError, Speed};
use status::Stats;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use strider_protocol::NorthReference;
use strider_tracker::{Stride, Tracker, TrackerConfig};
use tracing::Instrument;
pub use upload::{Backoff, UploadConfig, UploadError};

/// Everything `run` needs, parsed and checked.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// Where samples come from.
    pub source: Source,
    /// Baud rate of a serial source.
    pub baud: u32,
    /// For a MIP source: configure the sensor to stream at this rate (Hz) first.
    pub mip_rate_hz: Option<u16>,
    /// Replay speed of files and simulations.
    pub speed: Speed,
    /// Units of the input's columns.
    pub units: Units,
    /// The tracker's settings.
    pub tracker: TrackerConfig,
    /// The outbox folder.
    pub outbox_dir: PathBuf,
    /// Most unacknowledged strides the outbox holds before reading pauses.
    pub outbox_max_strides: usize,
    /// Strides per outbox segment file.
    pub segment_strides: usize,
    /// The uploader's settings.
    pub upload: UploadConfig,
    /// Whether to draw a live status line (stderr is a terminal).
    pub status_line: bool,
}

/// Why `run` stopped without finishing.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The source cannot be opened.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// A sensor cannot be read.
    #[error(transparent)]
    Device(#[from] crate::device::DeviceError),
    /// The input is malformed.
    #[error(transparent)]
    Input(#[from] InputError),
    /// The outbox failed.
    #[error(transparent)]
    Outbox(#[from] OutboxError),
    /// Uploading stopped for good.
    #[error(transparent)]
    Upload(#[from] UploadError),
    /// The samples are not what the tracker needs.
    #[error(transparent)]
    Track(#[from] crate::track::TrackError),
    /// The tracker made a stride the server would refuse (a bug): it is not queued, so
    /// that it cannot block the strides after it.
    #[error("the tracker made a stride the server would refuse, so tracking stops: {source}")]
    InvalidStride {
        /// The tracker's stride number.
        index: u64,
        /// What is wrong with it.
        source: strider_protocol::StrideError,
    },
    /// The session's strides ran past the last seq the server can store.
    #[error("stride {index} has no seq left (the last is 2^63-1): {source}")]
    NoSeqLeft {
        /// The tracker's stride number.
        index: u64,
        /// Why.
        source: strider_protocol::IdError,
    },
    /// The runtime or a thread failed.
    #[error("{0}")]
    Internal(String),
}

/// What a finished run did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// The run was stopped by SIGINT or SIGTERM (and signed off as stopped) rather than
    /// reaching the end of its input.
    pub stopped: bool,
    /// Samples read.
    pub samples: u64,
    /// Strides tracked (including those recomputed and skipped on resume).
    pub strides: u64,
    /// Horizontal distance (m).
    pub distance_m: f64,
    /// Highest seq the server acknowledged.
    pub acked_through: u64,
}

/// State shared by the tracking thread and the uploader.
pub(crate) struct Shared {
    outbox: Mutex<Outbox>,
    notify: tokio::sync::Notify,
    done: AtomicBool,
    /// SIGINT or SIGTERM: stop reading, send what is tracked, sign off.
    stop: AtomicBool,
    stats: Arc<Stats>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Outbox> {
        // a panic elsewhere must not stop strides being written: the outbox is consistent
        // between calls
        self.outbox.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn input_done(&self) -> bool {
        self.done.load(Ordering::Acquire)
    }

    fn end_input(&self) {
        self.done.store(true, Ordering::Release);
        self.notify.notify_one();
    }

    fn stopping(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }

    fn request_stop(&self) {
        self.stop.store(true, Ordering::Release);
        self.notify.notify_one();
    }
}

/// How long a stopped agent waits for the tracking thread to end its input (a source may
/// block in a read that no signal interrupts) before it signs off without it.
const STOP_GRACE: Duration = Duration::from_secs(2);

/// The agent's clock: milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// Runs the agent until the source ends and every stride is acknowledged, or a fatal
/// error.
pub fn run(config: &RunConfig) -> Result<Summary, RunError> {
    // every line the run logs, from any of its threads and tasks, names its responder: a
    // process may run several (the demo does)
    let span = tracing::info_span!("agent", responder = %config.upload.responder);
    let _entered = span.enter();
    let outbox = Outbox::open(
        &config.outbox_dir,
        config.upload.responder.as_str(),
        config.segment_strides,
    )?;
    let recovered = outbox.recovery();
    if recovered.strides > 0 || outbox.last_seq() > 0 {
        tracing::info!(
            outbox = %config.outbox_dir.display(),
            unacknowledged = recovered.strides,
            last_seq = outbox.last_seq(),
            torn_lines = recovered.torn,
            "resuming from the outbox"
        );
    }
    let stats = Arc::new(Stats::default());
    stats.queue(outbox.pending_len(), 0);
    let shared = Arc::new(Shared {
        outbox: Mutex::new(outbox),
        notify: tokio::sync::Notify::new(),
        done: AtomicBool::new(false),
        stop: AtomicBool::new(false),
        stats: Arc::clone(&stats),
    });
    let (north_tx, north_rx) = tokio::sync::oneshot::channel();
    let thread = {
        let shared = Arc::clone(&shared);
        let config = config.clone();
        let span = span.clone();
        std::thread::Builder::new()
            .name("tracker".into())
            .spawn(move || {
                let _entered = span.enter();
                let result = track_source(&config, &shared, north_tx);
                shared.end_input();
                result
            })
            .map_err(|e| RunError::Internal(format!("cannot start the tracking thread: {e}")))?
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| RunError::Internal(format!("cannot start the async runtime: {e}")))?;
    let uploaded = runtime.block_on(async {
        let status = tokio::spawn(
            status::report(Arc::clone(&stats), config.status_line).instrument(span.clone()),
        );
        let signals = tokio::spawn(stop_on_signal(Arc::clone(&shared)).instrument(span.clone()));
        let result = match north_rx.await {
            Ok(north) => upload::upload(&config.upload, &shared, north)
                .await
                .map_err(RunError::from),
            // the thread ended before reading a header: its error says why
            Err(_) => Ok(()),
        };
        status.abort();
        signals.abort();
        result
    });
    // an upload failure ends the run at once: the thread may be blocked on a live source
    // or a full outbox, and everything it wrote is safe on disk
    uploaded?;
    let stopped = shared.stopping();
    if stopped && !thread.is_finished() {
        // blocked in a read: what it tracked is sent and the session signed off
        tracing::warn!("the source did not end when asked; leaving it");
    } else {
        thread
            .join()
            .map_err(|_| RunError::Internal("the tracking thread panicked".into()))??;
        shared.lock().compact_finished()?;
    }
    let s = stats.snapshot();
    Ok(Summary {
        stopped,
        samples: s.samples,
        strides: s.strides,
        distance_m: s.distance_m,
        acked_through: s.acked,
    })
}

/// The first SIGINT or SIGTERM asks the run to stop (the input ends, what was tracked is
/// sent, the session is signed off as stopped); a second one exits at once, leaving the
/// outbox to the next run.
async fn stop_on_signal(shared: Arc<Shared>) {
    let mut count = 0;
    loop {
        wait_for_signal().await;
        count += 1;
        if count > 1 {
            tracing::error!("a second signal: exiting now; the outbox keeps what was not sent");
            std::process::exit(130);
        }
        tracing::warn!("stopping: sending what was tracked, then signing off (again to exit now)");
        shared.request_stop();
    }
}

#[cfg(unix)]
async fn wait_for_signal() {
    use tokio::signal::unix::{SignalKind, signal};
    match (
        signal(SignalKind::interrupt()),
        signal(SignalKind::terminate()),
    ) {
        (Ok(mut int), Ok(mut term)) => {
            tokio::select! {
                _ = int.recv() => {}
                _ = term.recv() => {}
            }
        }
        _ => {
            if tokio::signal::ctrl_c().await.is_err() {
                std::future::pending::<()>().await;
            }
        }
    }
}

#[cfg(not(unix))]
async fn wait_for_signal() {
    if tokio::signal::ctrl_c().await.is_err() {
        std::future::pending::<()>().await;
    }
}

/// The tracking thread: source, pacing, tracker, outbox.
fn track_source(
    config: &RunConfig,
    shared: &Shared,
    north_tx: tokio::sync::oneshot::Sender<NorthReference>,
) -> Result<(), RunError> {
    if let Some((protocol, link)) = config.source.device(config.baud) {
        let init = match (protocol, config.mip_rate_hz) {
            (crate::device::Protocol::Mip, Some(rate)) => crate::device::mip::configure(
                crate::device::mip::GX5_BASE_RATE_HZ,
                rate,
                crate::device::mip::field::REFERENCE_TIME,
            ),
            _ => Vec::new(),
        };
        tracing::info!(%link, "reading the sensor (the session opens with its first sample)");
        let mut device = crate::device::DeviceSamples::open(
            protocol,
            link,
            &init,
            Box::new(|| shared.stopping()),
        )?;
        let Some(has_mag) = device.has_magnetometer()? else {
            return Ok(());
        };
        let result = track_samples(
            config,
            shared,
            north_tx,
            &mut device,
            has_mag,
            &format!("{}@{}", config.source, now_ms()),
            false,
            false,
        );
        device.summary();
        return result;
    }
    let opened = config
        .source
        .open(config.baud, Box::new(|| shared.stopping()))?;
    let mut reader = SampleReader::new(opened.reader, config.units)?;
    if let Some(warning) = reader.ignored_columns_warning() {
        tracing::warn!("{warning}");
    }
    let has_mag = reader.has_magnetometer();
    track_samples(
        config,
        shared,
        north_tx,
        &mut reader,
        has_mag,
        &opened.identity,
        opened.replayable,
        opened.paced,
    )
}

/// Samples from a CSV reader or a sensor.
trait Samples {
    fn next_sample(&mut self) -> Result<Option<strider_tracker::Sample>, RunError>;
}

impl<R: std::io::Read> Samples for SampleReader<R> {
    fn next_sample(&mut self) -> Result<Option<strider_tracker::Sample>, RunError> {
        Ok(SampleReader::next_sample(self)?)
    }
}

impl Samples for crate::device::DeviceSamples<'_> {
    fn next_sample(&mut self) -> Result<Option<strider_tracker::Sample>, RunError> {
        Ok(crate::device::DeviceSamples::next_sample(self)?)
    }
}

/// Opens the session's leg and tracks `samples` into the outbox.
#[allow(clippy::too_many_arguments)]
fn track_samples(
    config: &RunConfig,
    shared: &Shared,
    north_tx: tokio::sync::oneshot::Sender<NorthReference>,
    samples: &mut dyn Samples,
    has_magnetometer: bool,
    identity: &str,
    replayable: bool,
    paced: bool,
) -> Result<(), RunError> {
    // the session opens at once, before any sample (a sensor's first), so that the
    // responder is on the server (and watched for motion) from the start: north is what
    // the header says; the tracker decides at its standing start, and a difference is
    // reported
    let north = if config.tracker.heading.use_magnetometer && has_magnetometer {
        NorthReference::True
    } else {
        NorthReference::InitialHeading
    };
    let leg = shared.lock().begin_leg(identity, replayable)?;
    if leg.skip_through_index > 0 {
        tracing::info!(
            strides = leg.skip_through_index,
            "this input's first strides are already in the outbox: fast-forwarding over them"
        );
    }
    // the receiver is gone only if the run is already ending
    let _ = north_tx.send(north);
    let speed = if paced { config.speed } else { Speed::Max };
    let mut tracking = Tracking {
        shared,
        leg,
        tracker: Tracker::new(config.tracker),
        north: Some(north),
    };
    let result = tracking.samples(config, samples, speed);
    // the stride in flight when the input ends, or fails, is not lost
    let finished = match tracking.tracker.finish() {
        Some(stride) => tracking.emit(&stride),
        None => Ok(()),
    };
    result.and(finished)
}

/// The tracking thread's state once its source is open.
struct Tracking<'a> {
    shared: &'a Shared,
    leg: Leg,
    tracker: Tracker,
    /// What the session was opened with, until the first stride is checked against it.
    north: Option<NorthReference>,
}

impl Tracking<'_> {
    /// Reads, paces and tracks the samples until the source ends.
    fn samples(
        &mut self,
        config: &RunConfig,
        reader: &mut dyn Samples,
        speed: Speed,
    ) -> Result<(), RunError> {
        let mut pacer = Pacer::new(speed, Duration::from_millis(20));
        let mut skipping = self.leg.skip_through_index > 0;
        while let Some(sample) = {
            wait_for_room(self.shared, config.outbox_max_strides);
            if self.shared.stopping() {
                return Ok(());
            }
            reader.next_sample()?
        } {
            if !skipping {
                pacer.wait(sample.t_s());
            }
            self.shared.stats.sample();
            if let Some(stride) = self.tracker.push(&sample) {
                self.emit(&stride)?;
                if skipping && stride.index >= self.leg.skip_through_index {
                    skipping = false;
                    pacer.reanchor();
                }
            }
            // `track` reports this only at the end of a file; a live source would wait for
            // ever, and a still foot that does not read gravity never will
            if self.tracker.standing_start().is_none()
                && let Some(measured_m_s2) = self.tracker.implausible_gravity()
            {
                return Err(crate::track::TrackError::NotGravity {
                    measured_m_s2,
                    unit: config.units.accel,
                }
                .into());
            }
        }
        Ok(())
    }

    /// Records one stride: counted always, checked, appended (and fsync'd) unless already
    /// recorded.
    fn emit(&mut self, stride: &Stride) -> Result<(), RunError> {
        if let Some(opened) = self.north.take()
            && opened != crate::wire::north(stride.north)
        {
            tracing::warn!(
                session = opened.as_str(),
                track = stride.north.as_str(),
                "the header's magnetometer and the tracker's standing start disagree (a field of zero, or none, there): the server labels this session's north wrongly"
            );
        }
        self.shared.stats.stride(stride.length_m());
        if stride.index <= self.leg.skip_through_index {
            return Ok(());
        }
        let seq =
            strider_protocol::Seq::new(self.leg.seq_base + stride.index).map_err(|source| {
                RunError::NoSeqLeft {
                    index: stride.index,
                    source,
                }
            })?;
        let wire = crate::wire::stride(stride, seq, now_ms());
        wire.validate().map_err(|source| RunError::InvalidStride {
            index: stride.index,
            source,
        })?;
        let mut outbox = self.shared.lock();
        outbox.append(&wire)?;
        self.shared
            .stats
            .queue(outbox.pending_len(), outbox.acked_through());
        drop(outbox);
        self.shared.notify.notify_one();
        Ok(())
    }
}

/// Back-pressure: blocks while the outbox is full, saying so loudly.
fn wait_for_room(shared: &Shared, max: usize) {
    let mut said: Option<Instant> = None;
    loop {
        let len = shared.lock().pending_len();
        if len < max {
            if said.is_some() {
                tracing::warn!(queue = len, "the outbox has room again: reading resumes");
                shared.stats.backpressure(false);
            }
            return;
        }
        if said.is_none_or(|t| t.elapsed() >= Duration::from_secs(5)) {
            tracing::error!(
                queue = len,
                max,
                "OUTBOX FULL: {len} strides are not acknowledged (--outbox-max-strides {max}); reading the source is paused until the server acknowledges. No stride is dropped"
            );
            said = Some(Instant::now());
        }
        shared.stats.backpressure(true);
        std::thread::sleep(Duration::from_millis(100));
    }
}
