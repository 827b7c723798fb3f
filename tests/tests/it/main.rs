//! The end-to-end tests, in one binary: real `strider-server` and `strider-agent`
//! processes on 127.0.0.1 (`e2e`), and the compose file and Dockerfiles checked against the
//! binaries' flags (`compose`), each crate's module graph free of cycles (`modules`), and
//! two server instances on one PostgreSQL database, one killed again and again
//! (`instances`), and every command block of the READMEs run in order (`readme`).

mod compose;
mod e2e;
mod instances;
mod modules;
mod readme;
