//! The agent's integration tests, in one binary (one link instead of six): accuracy on
//! `../shared/data` and `../shared/corpus` against their truth, simulated walks against
//! their exact truth, the command line as a process, the tracker's settings as a user
//! gives them, and the plots. Run one group with, for example,
//! `cargo test -p strider-agent --test it corpus::`.

mod common;

mod accuracy;
mod cli;
mod corpus;
mod devices;
mod plot;
mod reader;
mod settings;
mod simulated;
