//! The agent's library: reading recordings, running the tracker over them, writing tracks
//! and scoring them against truth; live, the `run` loop with its sources, outbox and
//! uploader. The `strider-agent` binary is a thin CLI over it.

pub mod calibrate;
pub mod device;
pub mod eval;
pub mod evaluation;
pub mod input;
pub mod output;
pub mod plot;
pub mod run;
pub mod track;
pub mod wire;
