//! Every command block of README.md and of the crates' READMEs, run as a stranger would:
//! in order, by bash with `-euo pipefail`, in a temporary folder that holds the
//! repository's files (linked) and has `../shared` beside it, with the binaries of this
//! build first on `PATH`. A block that fails fails the test, with its file, line and output.
//!
//! A block is a command block when its fence says `sh`; any other fence holds no command
//! of ours (the test checks that too). The blocks it does not run are listed in [`NOT_RUN`],
//! each with its reason; a listed block that is no longer there fails the test, so the list
//! cannot go stale. The one change made to what runs: the ports 8080 and 8443 of
//! 127.0.0.1 become free ones (servers in tests never take a fixed port).
//!
//! The blocks in [`RELEASE`] build in release (`cargo install`, the resource measurement
//! that uses what it installed, the benchmarks): minutes each, so they are left out of
//! `cargo test --workspace` and run by the ignored test
//! `release_command_blocks_run_in_order`, which CI runs (checked below). It installs into the
//! temporary folder (`CARGO_INSTALL_ROOT`), builds into this build's target folder, puts
//! what it installed first on `PATH`, and sets `STRIDER_BENCH_SMOKE=1`: each benchmark
//! runs once at small sizes, to show that it still runs; its figures are not measurements.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};
use strider_e2e::bins;

/// The READMEs, in the order a stranger reads them.
const READMES: [&str; 3] = ["README.md", "sim/README.md", "server/README.md"];

/// The command blocks not run here, by file and first line, with the reason.
const NOT_RUN: [(&str, &str, &str); 6] = [
    (
        "README.md",
        "cargo run --release -p strider-demo",
        "what CI itself runs: .ci/run calls the test command (checked below), and demo/tests runs the demo binary",
    ),
    (
        "README.md",
        "docker compose up --build",
        "no Docker daemon in CI; tests/it/compose.rs checks the compose files and Dockerfiles",
    ),
    (
        "README.md",
        "docker compose -f docker-compose.postgres.yml up --build",
        "no Docker daemon in CI; tests/it/compose.rs checks the compose files and Dockerfiles",
    ),
    (
        "README.md",
        "strider-agent run --server https://HOST:8443",
        "a template for a real sensor and server: HOST, TOKEN, a serial device",
    ),
    (
        "README.md",
        "rustup target add aarch64-unknown-linux-musl",
        "this machine cannot fetch rustup targets; the block after it cross-builds with Debian's Rust",
    ),
    (
        "server/README.md",
        "python3 -m venv /tmp/st && /tmp/st/bin/pip install schemathesis==4.32.5",
        "what .ci/run runs after the tests (checked below)",
    ),
];

/// The command blocks that build in release, by file and first line: run, in order, by
/// the ignored test `release_command_blocks_run_in_order` alone.
const RELEASE: [(&str, &str); 4] = [
    ("README.md", "cargo install --locked --path agent"),
    ("README.md", "RUSTC=/usr/bin/rustc RUSTFLAGS="),
    (
        "README.md",
        "agent=$(strider-server --db m.db token create --role agent --responder ana)",
    ),
    (
        "server/README.md",
        "cargo bench -p strider-server --bench ingest",
    ),
];

/// Words that start a command of ours: a block with one of them must be `sh`, or listed.
const COMMANDS: [&str; 6] = [
    "strider-",
    "cargo ",
    "docker ",
    "python3 ",
    ".ci/",
    "/usr/bin/time",
];

/// How long one block may take (the `eval` over both folders is the longest).
const BLOCK_LIMIT: Duration = Duration::from_secs(600);

/// How long a release block may take: three release builds from nothing on two cores.
const RELEASE_BLOCK_LIMIT: Duration = Duration::from_secs(2400);

#[derive(Debug)]
struct Block {
    file: &'static str,
    line: usize,
    info: String,
    text: String,
}

impl Block {
    fn first_line(&self) -> &str {
        self.text.lines().next().unwrap_or_default().trim()
    }

    fn listed(&self) -> Option<&'static str> {
        NOT_RUN
            .iter()
            .find(|(f, first, _)| *f == self.file && self.first_line().starts_with(first))
            .map(|(_, _, why)| *why)
    }

    fn release(&self) -> bool {
        RELEASE
            .iter()
            .any(|(f, first)| *f == self.file && self.first_line().starts_with(first))
    }
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn blocks(file: &'static str) -> Vec<Block> {
    let text = std::fs::read_to_string(root().join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
    let mut out = Vec::new();
    let mut open: Option<(usize, String, String)> = None;
    for (k, line) in text.lines().enumerate() {
        match (&mut open, line.strip_prefix("```")) {
            (None, Some(info)) => open = Some((k + 1, info.trim().to_owned(), String::new())),
            (Some(_), Some(_)) => {
                let (line, info, text) = open.take().expect("an open block");
                out.push(Block {
                    file,
                    line,
                    info,
                    text,
                });
            }
            (Some((_, _, text)), None) => {
                text.push_str(line);
                text.push('\n');
            }
            (None, None) => {}
        }
    }
    assert!(open.is_none(), "{file}: a block is not closed");
    out
}

/// A port free now on 127.0.0.1.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// A folder that looks like a clone (every top-level entry linked, but `target/`), with
/// `../shared` beside it, so that relative paths resolve as they do for a reader.
fn workspace() -> tempfile::TempDir {
    let top = tempfile::tempdir().expect("a temporary folder");
    let work = top.path().join("strider");
    std::fs::create_dir(&work).expect("the work folder");
    for entry in std::fs::read_dir(root()).expect("the repository") {
        let entry = entry.expect("an entry");
        let name = entry.file_name();
        if name == "target" || name == ".git" {
            continue;
        }
        std::os::unix::fs::symlink(entry.path(), work.join(&name)).expect("a link");
    }
    let shared = root().join("../shared");
    if shared.exists() {
        std::os::unix::fs::symlink(
            shared.canonicalize().expect("../shared"),
            top.path().join("shared"),
        )
        .expect("the shared link");
    }
    top
}

/// How a block runs: what goes on `PATH` first, the environment added, the time allowed.
struct Setting {
    path: std::ffi::OsString,
    env: Vec<(String, std::ffi::OsString)>,
    limit: Duration,
}

fn run_block(block: &Block, dir: &Path, setting: &Setting) -> Result<(), String> {
    // the agent's outbox and anything else kept under the home folder stay in the test's
    let home = dir.parent().unwrap_or(dir).join("home");
    std::fs::create_dir_all(&home).map_err(|e| format!("{}: {e}", home.display()))?;
    let script = block
        .text
        .replace("127.0.0.1:8080", &format!("127.0.0.1:{}", free_port()))
        .replace("127.0.0.1:8443", &format!("127.0.0.1:{}", free_port()));
    let started = Instant::now();
    // its own process group: whatever the block leaves running (a server it started
    // before a command failed) is stopped with it
    let mut child = Command::new("bash")
        .process_group(0)
        .args(["-euo", "pipefail", "-c", &script])
        .current_dir(dir)
        .env("PATH", &setting.path)
        .env("HOME", &home)
        .env("XDG_STATE_HOME", home.join(".local/state"))
        .env("RUST_LOG", "warn")
        .envs(setting.env.iter().map(|(k, v)| (k, v)))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| format!("bash: {e}"))?;
    // read both pipes on threads, so that a chatty block cannot block on a full pipe
    let (mut out, mut err) = (
        child.stdout.take().expect("stdout"),
        child.stderr.take().expect("stderr"),
    );
    let out = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut out, &mut s).ok();
        s
    });
    let err = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut err, &mut s).ok();
        s
    });
    let group = format!("-{}", child.id());
    let stop_group = || {
        let _ = Command::new("kill")
            .args(["-KILL", "--", &group])
            .stderr(std::process::Stdio::null())
            .status();
    };
    let status = loop {
        if let Some(status) = child.try_wait().map_err(|e| e.to_string())? {
            break status;
        }
        if started.elapsed() > setting.limit {
            stop_group();
            let _ = child.wait();
            return Err(format!("took longer than {:?}", setting.limit));
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    // a block that failed may have left a background server holding the pipes
    stop_group();
    let (out, err) = (
        out.join().unwrap_or_default(),
        err.join().unwrap_or_default(),
    );
    if status.success() {
        Ok(())
    } else {
        Err(format!(
            "{status}\n--- stdout (tail) ---\n{}\n--- stderr (tail) ---\n{}",
            tail(&out),
            tail(&err)
        ))
    }
}

fn tail(s: &str) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(30)..].join("\n")
}

/// `dir`'s `PATH`: `first`, then the caller's.
fn path_with(first: PathBuf) -> std::ffi::OsString {
    std::env::join_paths(std::iter::once(first).chain(std::env::split_paths(
        &std::env::var_os("PATH").unwrap_or_default(),
    )))
    .expect("PATH")
}

/// Runs the command blocks of every README in order: the [`RELEASE`] ones when `release`,
/// else the others but those in [`NOT_RUN`]. Returns how many ran, and the listed blocks
/// seen (file, first line).
fn run_readmes(release: bool) -> (usize, Vec<(&'static str, String)>) {
    let mut ran = 0;
    let mut seen = Vec::new();
    for file in READMES {
        let top = workspace();
        let dir = top.path().join("strider");
        let setting = if release {
            release_setting(top.path())
        } else {
            let bins = bins();
            Setting {
                path: path_with(
                    bins.agent
                        .parent()
                        .expect("the binaries' folder")
                        .to_owned(),
                ),
                env: Vec::new(),
                limit: BLOCK_LIMIT,
            }
        };
        for block in blocks(file) {
            let commands = block
                .text
                .lines()
                .any(|l| COMMANDS.iter().any(|c| l.trim_start().starts_with(c)));
            if let Some(why) = block.listed() {
                seen.push((block.file, block.first_line().to_owned()));
                if !release {
                    eprintln!("not run: {}:{}: {why}", block.file, block.line);
                }
                continue;
            }
            if block.info != "sh" {
                assert!(
                    !commands,
                    "{}:{}: a block of commands is fenced `{}`: fence it `sh` (and it runs), or list it in NOT_RUN with the reason",
                    block.file, block.line, block.info
                );
                continue;
            }
            if block.release() {
                seen.push((block.file, block.first_line().to_owned()));
            }
            if block.release() != release {
                if !release {
                    eprintln!(
                        "release: {}:{}: run by release_command_blocks_run_in_order",
                        block.file, block.line
                    );
                }
                continue;
            }
            let started = Instant::now();
            if block.text.contains("../shared") && !top.path().join("shared").exists() {
                // as the accuracy tests: missing fails, unless told to skip (and it says so)
                assert!(
                    std::env::var("STRIDER_SKIP_REAL_DATA").is_ok_and(|v| v == "1"),
                    "{}:{} reads ../shared, which is missing beside the repository (STRIDER_SKIP_REAL_DATA=1 skips it)",
                    block.file,
                    block.line
                );
                use std::io::Write;
                let _ = writeln!(
                    std::io::stderr(),
                    "SKIPPED: {}:{} reads ../shared (STRIDER_SKIP_REAL_DATA=1)",
                    block.file,
                    block.line
                );
                continue;
            }
            if let Err(e) = run_block(&block, &dir, &setting) {
                panic!(
                    "{}:{}: the block failed: {e}\n--- the block ---\n{}",
                    block.file, block.line, block.text
                );
            }
            eprintln!(
                "ran: {}:{} in {:.1} s",
                block.file,
                block.line,
                started.elapsed().as_secs_f64()
            );
            ran += 1;
            if release {
                check_release_block(&block, top.path());
            }
        }
    }
    (ran, seen)
}

/// The release blocks' setting: install into `top/install` (first on `PATH`), build into
/// this build's target folder (so that CI builds each crate once), with cargo's and
/// rustup's own homes (the block's HOME is a temporary one), and benchmarks in smoke mode.
fn release_setting(top: &Path) -> Setting {
    let exe = std::env::current_exe().expect("the test executable's path");
    // <target>/<profile>/deps/it-HASH
    let target = exe
        .ancestors()
        .nth(3)
        .expect("the target folder")
        .to_owned();
    let home = PathBuf::from(std::env::var_os("HOME").expect("HOME"));
    let cargo_home = std::env::var_os("CARGO_HOME").unwrap_or_else(|| home.join(".cargo").into());
    let rustup_home =
        std::env::var_os("RUSTUP_HOME").unwrap_or_else(|| home.join(".rustup").into());
    let install = top.join("install");
    Setting {
        path: path_with(install.join("bin")),
        env: vec![
            ("CARGO_INSTALL_ROOT".into(), install.into()),
            ("CARGO_TARGET_DIR".into(), target.into()),
            ("CARGO_HOME".into(), cargo_home),
            ("RUSTUP_HOME".into(), rustup_home),
            ("STRIDER_BENCH_SMOKE".into(), "1".into()),
        ],
        limit: RELEASE_BLOCK_LIMIT,
    }
}

/// What a release block leaves behind: after `cargo install`, the three binaries in the
/// install folder answer `--version` with this version. (The replay's own exit status
/// says that every stride was acknowledged.)
fn check_release_block(block: &Block, top: &Path) {
    if block.first_line().starts_with("cargo install") {
        for bin in ["strider-agent", "strider-server", "strider-demo"] {
            let path = top.join("install/bin").join(bin);
            let out = Command::new(&path)
                .arg("--version")
                .output()
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let version = String::from_utf8_lossy(&out.stdout);
            assert!(
                out.status.success() && version.contains(env!("CARGO_PKG_VERSION")),
                "{} --version: {} {version}",
                path.display(),
                out.status
            );
        }
    }
}

#[test]
fn every_readme_command_block_runs_in_order() {
    let (ran, listed_seen) = run_readmes(false);
    for (file, first, _) in NOT_RUN {
        assert!(
            listed_seen
                .iter()
                .any(|(f, l)| *f == file && l.starts_with(first)),
            "NOT_RUN lists {file}: {first:?}, which is no longer a block there"
        );
    }
    assert!(ran >= 4, "{ran} blocks ran");
    // what the listed first block promises is what CI runs
    let ci = std::fs::read_to_string(root().join(".ci/run")).expect(".ci/run");
    let readme = std::fs::read_to_string(root().join("README.md")).expect("README.md");
    let test_command = readme
        .lines()
        .skip_while(|l| !l.starts_with("cargo run --release -p strider-demo"))
        .nth(1)
        .expect("the README's second command")
        .trim();
    assert!(
        ci.lines().any(|l| l.trim() == test_command),
        ".ci/run runs the README's test command `{test_command}`"
    );
    assert!(
        ci.contains(".ci/schemathesis.py"),
        ".ci/run runs schemathesis"
    );
    assert!(
        ci.lines()
            .any(|l| l.trim() == "cargo test -p strider-e2e --test it readme -- --ignored"),
        ".ci/run runs the release blocks"
    );
    for (file, first) in RELEASE {
        assert!(
            listed_seen
                .iter()
                .any(|(f, l)| *f == file && l.starts_with(first)),
            "RELEASE lists {file}: {first:?}, which is no longer a `sh` block there"
        );
    }
}

/// The [`RELEASE`] blocks, in order; `.ci/run` runs this.
#[test]
#[ignore = "release builds: minutes each; .ci/run runs it"]
fn release_command_blocks_run_in_order() {
    let (ran, _) = run_readmes(true);
    let expected = if std::env::var("STRIDER_SKIP_REAL_DATA").is_ok_and(|v| v == "1") {
        RELEASE.len() - 1
    } else {
        RELEASE.len()
    };
    assert!(
        ran >= expected,
        "{ran} of {} release blocks ran",
        RELEASE.len()
    );
}
