//! `strider-agent`: the responder's agent. Offline commands: `track` turns a recording into
//! strides, `calibrate` fits sensor corrections, `eval` scores recordings against truth.
//! Live: `run` tracks a file, stdin, a serial IMU or a simulated walk and uploads the
//! strides to the server through an outbox on disk.
//!
//! This file parses the command line ([`cli`]), sets up logging for `run`, dispatches and
//! turns an error into its exit status.

mod cli;

use cli::Command;
use std::io::IsTerminal;
use strider_agent::input::InputError;
use strider_agent::run::source::SourceError;
use strider_agent::run::{RunError, UploadError};
use strider_agent::track::TrackError;

/// Exit status of bad input: a malformed recording, or samples the tracker cannot use.
const EXIT_BAD_INPUT: i32 = 2;
/// Exit status of `run` when the server refuses the token.
const EXIT_REFUSED: i32 = 3;
/// Exit status of `run` when the server stayed unreachable for `--give-up-after`.
const EXIT_UNREACHABLE: i32 = 4;
/// Exit status of `run` when TLS with the server fails on first contact (a certificate not
/// signed by the trusted authority, or the wrong scheme).
const EXIT_TLS: i32 = 5;

fn main() {
    let cli = cli::parse();
    let result = match cli.command {
        Command::Track(cmd) => cli::track::run(&cmd),
        Command::Calibrate(cmd) => cli::calibrate::run(&cmd),
        Command::Eval(cmd) => cli::eval::run(&cmd),
        Command::Config(cmd) => cli::config::run(&cmd),
        Command::Simulate(cmd) => cli::simulate::run(&cmd),
        Command::Demo(cmd) => cli::demo::run(&cmd),
        Command::Run(cmd) => {
            init_logging(cmd.status_line());
            cli::run::run(&cmd)
        }
    };
    if let Err(e) = result {
        eprintln!("strider-agent: error: {e:#}");
        std::process::exit(exit_code(&e));
    }
}

/// 2 for bad input, 3 and 4 for a refused token and an unreachable server, 5 for TLS
/// refused, else 1.
fn exit_code(e: &anyhow::Error) -> i32 {
    for cause in e.chain() {
        if cause.is::<InputError>()
            || cause.is::<TrackError>()
            || cause.is::<SourceError>()
            || cause.is::<strider_agent::calibrate::Refused>()
        {
            return EXIT_BAD_INPUT;
        }
        let upload = match cause.downcast_ref::<RunError>() {
            Some(RunError::Upload(u)) => Some(u),
            Some(
                RunError::Input(_)
                | RunError::Source(_)
                | RunError::Track(_)
                | RunError::Device(
                    strider_agent::device::DeviceError::Serial { .. }
                    | strider_agent::device::DeviceError::Udp { .. },
                ),
            ) => {
                return EXIT_BAD_INPUT;
            }
            _ => cause.downcast_ref::<UploadError>(),
        };
        match upload {
            Some(UploadError::Refused { .. }) => return EXIT_REFUSED,
            Some(UploadError::Unreachable { .. }) => return EXIT_UNREACHABLE,
            Some(UploadError::Tls { .. }) => return EXIT_TLS,
            _ => {}
        }
    }
    1
}

/// Logs to stderr (`RUST_LOG` overrides): warnings only under a live status line, else
/// info without the HTTP stack's chatter.
fn init_logging(terminal_status: bool) {
    use tracing_subscriber::EnvFilter;
    let default = if terminal_status {
        "warn"
    } else {
        "info,hyper=warn,hyper_util=warn,reqwest=warn"
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default)),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
}
