//! The end-to-end tests, in one binary: real `strider-server` and `strider-agent`
//! processes on 127.0.0.1 (`e2e`), and the compose file and Dockerfiles checked against the
//! binaries' flags (`compose`), and each crate's module graph free of cycles (`modules`).

mod compose;
mod e2e;
mod modules;
