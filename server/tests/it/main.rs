//! The server's integration tests, in one binary (one link instead of eight): a real server
//! on 127.0.0.1 (port 0) in every test, driven over HTTP and WebSockets, the binary itself
//! as a process, and the dashboard in a headless Chromium. Run one group with, for example,
//! `cargo test -p strider-server --test it pass::`.

/// This binary's backend: SQLite (`tests/it_postgres` runs the same tests on PostgreSQL).
pub(crate) const POSTGRES: bool = false;

mod browser;
mod common;

mod api;
mod bootstrap;
mod building;
mod connections;
mod dashboard;
mod dashboard_browser;
mod history;
mod live;
mod numbers;
mod pass;
mod process;
mod timing;
mod tls;
