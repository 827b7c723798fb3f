//! The server's integration tests again, on PostgreSQL: the same modules as `tests/it`,
//! compiled a second time with every test server's store a fresh database in a throwaway
//! PostgreSQL cluster ([`strider_e2e::postgres`]) instead of a SQLite file. Tests that are
//! about SQLite itself (a database from before the stored positions, the binary's own
//! argument checks) use SQLite in both. The dashboard's browser test, where the store is
//! only a source of strides, and the socket tests (`connections`, `tls`), where the store
//! plays no part, run once, in `it`. Run one group with, for example,
//! `cargo test -p strider-server --test it_postgres pass::`.

/// This binary's backend: read by the harness ([`common::fresh_backend`]).
pub(crate) const POSTGRES: bool = true;

#[path = "../it/common/mod.rs"]
mod common;

#[path = "../it/api.rs"]
mod api;
#[path = "../it/bootstrap.rs"]
mod bootstrap;
#[path = "../it/building.rs"]
mod building;
#[path = "../it/dashboard.rs"]
mod dashboard;
#[path = "../it/history.rs"]
mod history;
#[path = "../it/instances.rs"]
mod instances;
#[path = "../it/live.rs"]
mod live;
#[path = "../it/numbers.rs"]
mod numbers;
#[path = "../it/pass.rs"]
mod pass;
#[path = "../it/process.rs"]
mod process;
#[path = "../it/timing.rs"]
mod timing;
