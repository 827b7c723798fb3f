//! The outbox: every stride is appended to a file on disk and fsync'd before it is sent,
//! and dropped only once the server has acknowledged it.
//!
//! # Layout of the outbox folder
//!
//! - `state.json`: which session this is (`client_session`, the responder), the current
//!   leg of input (its source and the seq before its first stride) and a checkpoint of the
//!   highest seq ever written. Replaced atomically (write, fsync, rename, fsync the folder).
//! - `strides-NNNNNNNNNN.jsonl`: segments, append-only, one [`WireStride`] as JSON per line.
//!   A new segment begins every `segment_strides` strides; a segment whose strides are all
//!   acknowledged is deleted (after the checkpoint in `state.json` covers it).
//! - `lock`: held with an exclusive file lock while an agent uses the folder.
//!
//! A crash can leave a torn last line (no newline, or not JSON): it is reported, cut off
//! and the rest is used. A line that does not parse in the middle of a segment cannot come
//! from a crash (each line is fsync'd before the next is written): the outbox is damaged,
//! and opening it fails with the file and line, rather than lose that stride and wait for
//! ever for the server to acknowledge past it.
//!
//! # Sequence numbers and legs
//!
//! Seqs start at 1 and never repeat. A *leg* is one run of the tracker over one input;
//! its stride with tracker index `i` gets seq `seq_base + i`. When an agent restarts on the
//! same replayable input (a file or a simulated walk: the tracker is deterministic), it
//! resumes the last leg: strides with index up to what the outbox already holds are
//! recomputed and skipped. Any other input starts a new leg after the highest seq.

use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::io::{self, BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use strider_protocol::WireStride;

/// Strides in one segment file before a new one begins.
pub const DEFAULT_SEGMENT_STRIDES: usize = 1000;

const STATE_FILE: &str = "state.json";
const LOCK_FILE: &str = "lock";
const STATE_VERSION: u32 = 1;

/// What can go wrong with the outbox.
#[derive(Debug, thiserror::Error)]
pub enum OutboxError {
    /// A file of the outbox cannot be read or written.
    #[error("outbox {path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: io::Error,
    },
    /// Another agent holds the outbox.
    #[error("outbox {0} is in use by another agent (its lock file is held)")]
    Locked(PathBuf),
    /// `state.json` is not an outbox state.
    #[error("outbox {path}: state.json is unreadable: {message}")]
    BadState {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        message: String,
    },
    /// The outbox belongs to another responder.
    #[error(
        "outbox {path} belongs to responder `{owner}`, not `{responder}`: use another --outbox"
    )]
    OtherResponder {
        /// The folder.
        path: PathBuf,
        /// The responder in the outbox.
        owner: String,
        /// The responder asked for.
        responder: String,
    },
    /// A line in the middle of a segment is not a stride: the file was damaged.
    #[error(
        "outbox {path}: line {line} is not a stride, and strides follow it: the outbox is damaged. Mend or remove that line (its stride is lost), or move the folder away to start a new session"
    )]
    Corrupt {
        /// The segment.
        path: PathBuf,
        /// The line (from 1).
        line: u64,
    },
    /// A stride was appended out of sequence (a bug in the caller).
    #[error("stride seq {got} appended after seq {last}: seqs must follow one another")]
    OutOfSequence {
        /// The highest seq written.
        last: u64,
        /// The seq appended.
        got: u64,
    },
}

/// What `state.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct State {
    version: u32,
    /// Sent as `client_session` so the server resumes the same session.
    client_session: String,
    responder: String,
    /// The source identity of the current leg ("" before any).
    leg_source: String,
    /// The seq before the current leg's first stride.
    leg_seq_base: u64,
    /// Highest seq written as of the last state write.
    checkpoint_seq: u64,
}

/// Where a leg starts: how to number its strides and which to skip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Leg {
    /// Seq of the leg's stride `i` is `seq_base + i`.
    pub seq_base: u64,
    /// Strides with tracker index up to this are already in the outbox (or acknowledged).
    pub skip_through_index: u64,
}

/// What opening the outbox found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Recovery {
    /// Strides read back from segments.
    pub strides: usize,
    /// Torn last lines cut off.
    pub torn: usize,
}

#[derive(Debug)]
struct Segment {
    number: u64,
    path: PathBuf,
    /// Highest seq in the segment (0: empty).
    last_seq: u64,
    count: usize,
}

/// The outbox of one responder's session. See the module docs.
#[derive(Debug)]
pub struct Outbox {
    dir: PathBuf,
    state: State,
    /// Unacknowledged strides, in seq order.
    pending: VecDeque<WireStride>,
    /// Segments, oldest first; the last is the one appended to.
    segments: Vec<Segment>,
    active: File,
    last_seq: u64,
    acked_through: u64,
    segment_strides: usize,
    recovery: Recovery,
    _lock: File,
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> OutboxError + '_ {
    move |source| OutboxError::Io {
        path: path.to_owned(),
        source,
    }
}

fn segment_name(number: u64) -> String {
    format!("strides-{number:010}.jsonl")
}

fn segment_number(name: &str) -> Option<u64> {
    name.strip_prefix("strides-")?
        .strip_suffix(".jsonl")?
        .parse()
        .ok()
}

fn sync_dir(dir: &Path) -> Result<(), OutboxError> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io_err(dir))
}

/// A fresh client session id: the responder, the wall clock and 64 random bits.
fn new_client_session(responder: &str) -> String {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let name: String = responder.chars().take(48).collect();
    format!("{name}-{now:x}-{:016x}", rand::random::<u64>())
}

impl Outbox {
    /// Opens (or creates) the outbox in `dir` for `responder`, reading back every stride
    /// still in it. Torn or unreadable lines are reported in [`Outbox::recovery`] and
    /// logged, never fatal.
    pub fn open(dir: &Path, responder: &str, segment_strides: usize) -> Result<Self, OutboxError> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let lock_path = dir.join(LOCK_FILE);
        let lock = OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&lock_path)
            .map_err(io_err(&lock_path))?;
        match lock.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                return Err(OutboxError::Locked(dir.to_owned()));
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(io_err(&lock_path)(e)),
        }
        let state_path = dir.join(STATE_FILE);
        let state = match std::fs::read_to_string(&state_path) {
            Ok(text) => {
                let state: State =
                    serde_json::from_str(&text).map_err(|e| OutboxError::BadState {
                        path: state_path.clone(),
                        message: e.to_string(),
                    })?;
                if state.responder != responder {
                    return Err(OutboxError::OtherResponder {
                        path: dir.to_owned(),
                        owner: state.responder,
                        responder: responder.to_owned(),
                    });
                }
                state
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => State {
                version: STATE_VERSION,
                client_session: new_client_session(responder),
                responder: responder.to_owned(),
                leg_source: String::new(),
                leg_seq_base: 0,
                checkpoint_seq: 0,
            },
            Err(e) => return Err(io_err(&state_path)(e)),
        };
        let mut recovery = Recovery::default();
        let mut segments = Vec::new();
        let mut pending = VecDeque::new();
        for (number, path) in list_segments(dir)? {
            let strides = read_segment(&path, &mut recovery)?;
            let last_seq = strides.last().map_or(0, |s| s.seq.get());
            segments.push(Segment {
                number,
                path,
                last_seq,
                count: strides.len(),
            });
            pending.extend(strides);
        }
        // seqs only grow: a stride at or below one before it is a leftover, not a new one
        let mut highest = 0;
        pending.retain(|s| {
            let keep = s.seq.get() > highest;
            highest = highest.max(s.seq.get());
            keep
        });
        recovery.strides = pending.len();
        let last_seq = state.checkpoint_seq.max(highest);
        let next_number = segments.last().map_or(1, |s| s.number + 1);
        let path = dir.join(segment_name(next_number));
        let active = open_append(&path)?;
        segments.push(Segment {
            number: next_number,
            path,
            last_seq: 0,
            count: 0,
        });
        let mut outbox = Self {
            dir: dir.to_owned(),
            state,
            pending,
            segments,
            active,
            last_seq,
            acked_through: 0,
            segment_strides: segment_strides.max(1),
            recovery,
            _lock: lock,
        };
        outbox.write_state()?;
        sync_dir(dir)?;
        Ok(outbox)
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The id sent as `client_session`.
    pub fn client_session(&self) -> &str {
        &self.state.client_session
    }

    /// What opening found.
    pub fn recovery(&self) -> Recovery {
        self.recovery
    }

    /// Highest seq ever written (0: none).
    pub fn last_seq(&self) -> u64 {
        self.last_seq
    }

    /// Highest seq the server acknowledged in this run.
    pub fn acked_through(&self) -> u64 {
        self.acked_through
    }

    /// Strides not yet acknowledged.
    pub fn pending_len(&self) -> usize {
        self.pending.len()
    }

    /// The oldest unacknowledged strides, at most `max`.
    pub fn batch(&self, max: usize) -> Vec<WireStride> {
        self.pending.iter().take(max).copied().collect()
    }

    /// Whether the server, acknowledging through `server_acked`, lacks strides that this
    /// outbox has already dropped (the server lost them, or the outbox belongs to another
    /// server's session).
    pub fn server_is_missing_dropped(&self, server_acked: u64) -> bool {
        let first_held = self
            .pending
            .front()
            .map_or(self.last_seq + 1, |s| s.seq.get());
        server_acked + 1 < first_held
    }

    /// Begins a leg of input identified by `source`. A `replayable` source equal to the
    /// last leg's resumes it (see the module docs); anything else starts a new leg.
    pub fn begin_leg(&mut self, source: &str, replayable: bool) -> Result<Leg, OutboxError> {
        if replayable && !self.state.leg_source.is_empty() && self.state.leg_source == source {
            return Ok(Leg {
                seq_base: self.state.leg_seq_base,
                skip_through_index: self.last_seq.saturating_sub(self.state.leg_seq_base),
            });
        }
        self.state.leg_source = source.to_owned();
        self.state.leg_seq_base = self.last_seq;
        self.write_state()?;
        Ok(Leg {
            seq_base: self.last_seq,
            skip_through_index: 0,
        })
    }

    /// Appends `stride` (whose seq must follow the last) and fsyncs it.
    pub fn append(&mut self, stride: &WireStride) -> Result<(), OutboxError> {
        if stride.seq.get() != self.last_seq + 1 {
            return Err(OutboxError::OutOfSequence {
                last: self.last_seq,
                got: stride.seq.get(),
            });
        }
        let mut line = serde_json::to_vec(stride).map_err(|e| OutboxError::Io {
            path: self.dir.clone(),
            source: io::Error::other(e),
        })?;
        line.push(b'\n');
        let active = self.segments.last_mut().ok_or_else(|| OutboxError::Io {
            path: self.dir.clone(),
            source: io::Error::other("no active segment"),
        })?;
        self.active
            .write_all(&line)
            .and_then(|()| self.active.sync_data())
            .map_err(io_err(&active.path))?;
        active.last_seq = stride.seq.get();
        active.count += 1;
        let full = active.count >= self.segment_strides;
        self.last_seq = stride.seq.get();
        self.pending.push_back(*stride);
        if full {
            self.rotate()?;
        }
        Ok(())
    }

    /// Drops every stride with seq up to `through` and deletes segments that hold nothing
    /// else.
    pub fn ack(&mut self, through: u64) -> Result<(), OutboxError> {
        if through <= self.acked_through {
            return Ok(());
        }
        self.acked_through = through;
        while self.pending.front().is_some_and(|s| s.seq.get() <= through) {
            self.pending.pop_front();
        }
        let closed = self.segments.len().saturating_sub(1);
        let done = self.segments[..closed]
            .iter()
            .take_while(|s| s.last_seq <= through)
            .count();
        if done > 0 {
            // the checkpoint must cover the seqs before their only copy goes
            self.write_state()?;
            for s in self.segments.drain(..done) {
                match std::fs::remove_file(&s.path) {
                    Ok(()) => {}
                    Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                    Err(e) => return Err(io_err(&s.path)(e)),
                }
            }
            sync_dir(&self.dir)?;
        }
        Ok(())
    }

    /// At a clean end with nothing pending: deletes every segment (the checkpoint in
    /// `state.json` keeps the seqs going). Nothing may be appended afterwards.
    pub fn compact_finished(&mut self) -> Result<(), OutboxError> {
        if !self.pending.is_empty() {
            return Ok(());
        }
        self.write_state()?;
        for s in self.segments.drain(..) {
            match std::fs::remove_file(&s.path) {
                Ok(()) => {}
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                Err(e) => return Err(io_err(&s.path)(e)),
            }
        }
        sync_dir(&self.dir)
    }

    fn rotate(&mut self) -> Result<(), OutboxError> {
        let number = self.segments.last().map_or(1, |s| s.number + 1);
        let path = self.dir.join(segment_name(number));
        self.active = open_append(&path)?;
        sync_dir(&self.dir)?;
        self.segments.push(Segment {
            number,
            path,
            last_seq: 0,
            count: 0,
        });
        Ok(())
    }

    fn write_state(&mut self) -> Result<(), OutboxError> {
        self.state.checkpoint_seq = self.last_seq;
        let path = self.dir.join(STATE_FILE);
        let tmp = self.dir.join("state.json.tmp");
        let text = serde_json::to_string_pretty(&self.state).map_err(|e| OutboxError::Io {
            path: path.clone(),
            source: io::Error::other(e),
        })?;
        let mut f = File::create(&tmp).map_err(io_err(&tmp))?;
        f.write_all(text.as_bytes())
            .and_then(|()| f.write_all(b"\n"))
            .and_then(|()| f.sync_all())
            .map_err(io_err(&tmp))?;
        std::fs::rename(&tmp, &path).map_err(io_err(&path))?;
        sync_dir(&self.dir)
    }
}

fn open_append(path: &Path) -> Result<File, OutboxError> {
    OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(io_err(path))
}

fn list_segments(dir: &Path) -> Result<Vec<(u64, PathBuf)>, OutboxError> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io_err(dir))? {
        let entry = entry.map_err(io_err(dir))?;
        let name = entry.file_name();
        if let Some(n) = name.to_str().and_then(segment_number) {
            found.push((n, entry.path()));
        }
    }
    found.sort();
    Ok(found)
}

/// Reads one segment; cuts off a torn last line (and reports it); refuses an unreadable
/// line before others.
fn read_segment(path: &Path, recovery: &mut Recovery) -> Result<Vec<WireStride>, OutboxError> {
    let file = File::open(path).map_err(io_err(path))?;
    let mut reader = BufReader::new(file);
    let mut strides = Vec::new();
    let mut line = Vec::new();
    let mut good_end = 0u64;
    let mut offset = 0u64;
    let mut line_no = 0u64;
    let mut bad_tail: Option<u64> = None;
    loop {
        line.clear();
        let n = reader.read_until(b'\n', &mut line).map_err(io_err(path))?;
        if n == 0 {
            break;
        }
        line_no += 1;
        offset += n as u64;
        let complete = line.last() == Some(&b'\n');
        if let Some(line) = bad_tail {
            return Err(OutboxError::Corrupt {
                path: path.to_owned(),
                line,
            });
        }
        match serde_json::from_slice::<WireStride>(&line) {
            Ok(s) if complete => {
                strides.push(s);
                good_end = offset;
            }
            _ => bad_tail = Some(line_no),
        }
    }
    if let Some(bad) = bad_tail {
        tracing::warn!(
            file = %path.display(),
            line = bad,
            "outbox: the last line is torn (a crash while writing it); cutting it off"
        );
        recovery.torn += 1;
        let f = OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(io_err(path))?;
        f.set_len(good_end)
            .and_then(|()| f.sync_all())
            .map_err(io_err(path))?;
    }
    Ok(strides)
}

#[cfg(test)]
mod tests {
    use super::*;
    use strider_protocol::{HeadingSource, StrideFlags};

    fn stride(seq: u64) -> WireStride {
        WireStride {
            seq: strider_protocol::Seq::new(seq).expect("a seq"),
            agent_time_ms: 1_700_000_000_000 + seq as i64,
            t_start_s: seq as f64,
            t_depart_s: seq as f64 + 0.3,
            t_end_s: seq as f64 + 1.0,
            dn_m: 1.0,
            de_m: 0.25,
            du_m: 0.0,
            heading_rad: 0.1,
            heading_source: HeadingSource::Gyroscope,
            flags: StrideFlags::NONE,
            gait: Some(strider_protocol::Gait::Walk),
        }
    }

    fn seqs(o: &Outbox) -> Vec<u64> {
        o.batch(usize::MAX).iter().map(|s| s.seq.get()).collect()
    }

    fn segment_files(dir: &Path) -> Vec<PathBuf> {
        list_segments(dir)
            .unwrap()
            .into_iter()
            .map(|(_, p)| p)
            .collect()
    }

    #[test]
    fn unacknowledged_strides_survive_a_restart_and_acked_ones_do_not() {
        let dir = tempfile::tempdir().unwrap();
        let session;
        {
            let mut o = Outbox::open(dir.path(), "ana", 4).unwrap();
            session = o.client_session().to_owned();
            o.begin_leg("file:a", true).unwrap();
            for seq in 1..=10 {
                o.append(&stride(seq)).unwrap();
            }
            o.ack(5).unwrap();
            assert_eq!(seqs(&o), (6..=10).collect::<Vec<_>>());
        }
        let o = Outbox::open(dir.path(), "ana", 4).unwrap();
        assert_eq!(o.client_session(), session, "the same session resumes");
        assert_eq!(o.last_seq(), 10);
        // segment 1 (seqs 1-4) was fully acknowledged and deleted; 5 comes back and is
        // dropped again when the server repeats its ack
        assert_eq!(seqs(&o)[0], 5);
        assert_eq!(*seqs(&o).last().unwrap(), 10);
        assert_eq!(o.batch(1)[0], stride(5), "payloads come back byte for byte");
    }

    #[test]
    fn a_torn_last_line_is_cut_off_with_a_warning_not_a_panic() {
        let dir = tempfile::tempdir().unwrap();
        {
            let mut o = Outbox::open(dir.path(), "ana", 100).unwrap();
            for seq in 1..=3 {
                o.append(&stride(seq)).unwrap();
            }
        }
        let file = segment_files(dir.path())[0].clone();
        let mut f = OpenOptions::new().append(true).open(&file).unwrap();
        f.write_all(br#"{"seq":4,"agent_time_ms":17000"#).unwrap();
        drop(f);
        let mut o = Outbox::open(dir.path(), "ana", 100).unwrap();
        assert_eq!(o.recovery().torn, 1);
        assert_eq!(seqs(&o), vec![1, 2, 3]);
        assert_eq!(o.last_seq(), 3);
        // the next stride follows on a clean line
        o.append(&stride(4)).unwrap();
        drop(o);
        let o = Outbox::open(dir.path(), "ana", 100).unwrap();
        assert_eq!(
            o.recovery(),
            Recovery {
                strides: 4,
                torn: 0
            }
        );
        assert_eq!(seqs(&o), vec![1, 2, 3, 4]);
    }

    #[test]
    fn garbage_in_the_middle_is_refused_with_its_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join(segment_name(1)),
            format!(
                "{}\nnot json\n{}\n",
                serde_json::to_string(&stride(1)).unwrap(),
                serde_json::to_string(&stride(2)).unwrap()
            ),
        )
        .unwrap();
        let err = Outbox::open(dir.path(), "ana", 100).unwrap_err();
        assert!(
            matches!(&err, OutboxError::Corrupt { path, line: 2 } if path.ends_with(segment_name(1))),
            "{err}"
        );
        assert!(err.to_string().contains("line 2 is not a stride"), "{err}");
        // nothing was cut: the damaged file is left as it was, to be mended
        let text = std::fs::read_to_string(dir.path().join(segment_name(1))).unwrap();
        assert_eq!(text.lines().count(), 3);
    }

    #[test]
    fn seqs_continue_after_everything_was_acknowledged_and_compacted() {
        let dir = tempfile::tempdir().unwrap();
        {
            let mut o = Outbox::open(dir.path(), "ana", 2).unwrap();
            o.begin_leg("stdin:1", false).unwrap();
            for seq in 1..=6 {
                o.append(&stride(seq)).unwrap();
            }
            o.ack(6).unwrap();
            assert_eq!(o.pending_len(), 0);
        }
        let files = segment_files(dir.path());
        assert!(
            files.len() <= 2,
            "acknowledged segments are deleted: {files:?}"
        );
        let mut o = Outbox::open(dir.path(), "ana", 2).unwrap();
        assert_eq!(o.last_seq(), 6);
        let leg = o.begin_leg("serial:/dev/ttyUSB0", false).unwrap();
        assert_eq!(
            leg,
            Leg {
                seq_base: 6,
                skip_through_index: 0
            }
        );
        assert!(matches!(
            o.append(&stride(6)),
            Err(OutboxError::OutOfSequence { last: 6, got: 6 })
        ));
        o.append(&stride(7)).unwrap();
    }

    #[test]
    fn the_same_replayable_source_resumes_its_leg_and_skips_what_is_recorded() {
        let dir = tempfile::tempdir().unwrap();
        {
            let mut o = Outbox::open(dir.path(), "ana", 100).unwrap();
            o.begin_leg("stdin", false).unwrap();
            o.append(&stride(1)).unwrap();
            o.append(&stride(2)).unwrap();
            let leg = o.begin_leg("file:walk.csv", true).unwrap();
            assert_eq!(leg.seq_base, 2);
            for seq in 3..=9 {
                o.append(&stride(seq)).unwrap();
            }
        }
        let mut o = Outbox::open(dir.path(), "ana", 100).unwrap();
        assert_eq!(
            o.begin_leg("file:walk.csv", true).unwrap(),
            Leg {
                seq_base: 2,
                skip_through_index: 7
            }
        );
        let mut o2 = {
            drop(o);
            Outbox::open(dir.path(), "ana", 100).unwrap()
        };
        assert_eq!(
            o2.begin_leg("file:other.csv", true).unwrap(),
            Leg {
                seq_base: 9,
                skip_through_index: 0
            }
        );
        o = o2;
        assert_eq!(o.last_seq(), 9);
    }

    #[test]
    fn a_second_agent_and_another_responder_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let o = Outbox::open(dir.path(), "ana", 100).unwrap();
        assert!(matches!(
            Outbox::open(dir.path(), "ana", 100),
            Err(OutboxError::Locked(_))
        ));
        drop(o);
        let e = Outbox::open(dir.path(), "ben", 100).unwrap_err();
        assert!(matches!(e, OutboxError::OtherResponder { .. }), "{e}");
    }

    #[test]
    fn a_clean_finish_leaves_only_the_state_and_the_seq_counter() {
        let dir = tempfile::tempdir().unwrap();
        {
            let mut o = Outbox::open(dir.path(), "ana", 100).unwrap();
            o.begin_leg("file:a", true).unwrap();
            for seq in 1..=3 {
                o.append(&stride(seq)).unwrap();
            }
            o.ack(3).unwrap();
            o.compact_finished().unwrap();
        }
        assert!(segment_files(dir.path()).is_empty());
        let mut o = Outbox::open(dir.path(), "ana", 100).unwrap();
        assert_eq!(o.last_seq(), 3);
        assert_eq!(o.pending_len(), 0);
        assert_eq!(o.begin_leg("file:a", true).unwrap().skip_through_index, 3);
    }

    #[test]
    fn a_server_that_lost_dropped_strides_is_noticed() {
        let dir = tempfile::tempdir().unwrap();
        let mut o = Outbox::open(dir.path(), "ana", 2).unwrap();
        assert!(!o.server_is_missing_dropped(0), "nothing dropped yet");
        for seq in 1..=4 {
            o.append(&stride(seq)).unwrap();
        }
        assert!(!o.server_is_missing_dropped(0));
        o.ack(3).unwrap();
        assert!(!o.server_is_missing_dropped(3));
        assert!(o.server_is_missing_dropped(0), "a fresh server lacks 1-3");
    }
}
