//! The agent's integration tests, in one binary (one link instead of five): accuracy on
//! `../shared/data` and `../shared/corpus` against their truth, simulated walks against
//! their exact truth, the command line as a process, and the plots. Run one group with,
//! for example, `cargo test -p strider-agent --test it corpus::`.

mod common;

mod accuracy;
mod cli;
mod corpus;
mod plot;
mod simulated;
