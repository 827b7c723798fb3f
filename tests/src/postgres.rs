//! A throwaway PostgreSQL cluster for the tests: `initdb` into a temporary folder, the
//! server on 127.0.0.1 at a free port, one fresh database per test. PostgreSQL comes from
//! the distribution's packages (`apt-get install postgresql`: its programs are in
//! `/usr/lib/postgresql/VERSION/bin`, or on `PATH`).
//!
//! PostgreSQL refuses to run as root, so where the tests run as root (as CI does) the
//! cluster's folder is given to the `postgres` user the package creates and its programs
//! run as that user (`setpriv`). The server runs under a small shell that holds the read
//! end of a pipe whose write end only this process has: when this process ends, however it
//! ends, the shell reads end-of-file, stops the server and removes the folder. No cluster
//! outlives its tests.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

/// A running cluster.
#[derive(Debug)]
pub struct Cluster {
    bin: PathBuf,
    port: u16,
    /// Held until the process exits: its closing stops the cluster.
    _lifeline: Mutex<ChildStdin>,
    _shell: Mutex<Child>,
    databases: Mutex<u32>,
}

/// The programs' folder: `PATH`'s `initdb`, else the newest `/usr/lib/postgresql/*/bin`.
fn bin_dir() -> Result<PathBuf, String> {
    if let Some(path) = std::env::var_os("PATH") {
        for dir in std::env::split_paths(&path) {
            let initdb = dir.join("initdb");
            if initdb.exists() {
                // a symbolic link to the package's folder: its other programs are there
                let real = std::fs::canonicalize(&initdb).unwrap_or(initdb);
                if let Some(d) = real.parent() {
                    return Ok(d.to_owned());
                }
            }
        }
    }
    let mut versions: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .map_err(|_| no_postgres())?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let v = e.file_name().to_string_lossy().parse().ok()?;
            let bin = e.path().join("bin");
            bin.join("initdb").exists().then_some((v, bin))
        })
        .collect();
    versions.sort();
    versions.pop().map(|(_, b)| b).ok_or_else(no_postgres)
}

fn no_postgres() -> String {
    "PostgreSQL is not installed: `apt-get install postgresql` (the tests look for initdb on \
     PATH and in /usr/lib/postgresql/*/bin)"
        .into()
}

/// `(uid, gid)` of the `postgres` user when this process is root; `None` otherwise.
fn run_as() -> Result<Option<(u32, u32)>, String> {
    use std::os::unix::fs::MetadataExt;
    let probe = tempfile::tempdir().map_err(|e| e.to_string())?;
    if std::fs::metadata(probe.path())
        .map_err(|e| e.to_string())?
        .uid()
        != 0
    {
        return Ok(None);
    }
    let id = |flag: &str| -> Result<u32, String> {
        let out = Command::new("id")
            .args([flag, "postgres"])
            .output()
            .map_err(|e| e.to_string())?;
        String::from_utf8_lossy(&out.stdout)
            .trim()
            .parse()
            .map_err(|_| {
                "running as root, and there is no `postgres` user to run PostgreSQL as \
                 (the postgresql package creates it)"
                    .to_owned()
            })
    };
    Ok(Some((id("-u")?, id("-g")?)))
}

/// `program` run as the `postgres` user when this process is root.
fn command(program: &Path, user: Option<(u32, u32)>) -> Command {
    match user {
        None => Command::new(program),
        Some((uid, gid)) => {
            let mut c = Command::new("setpriv");
            c.arg(format!("--reuid={uid}"))
                .arg(format!("--regid={gid}"))
                .arg("--clear-groups")
                .arg("--")
                .arg(program);
            c
        }
    }
}

fn free_port() -> Result<u16, String> {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|e| e.to_string())
}

impl Cluster {
    /// The cluster of this process, started on first use; `fsync` off (a test's data
    /// need not survive the machine). Panics, saying what to install, without PostgreSQL.
    pub fn shared() -> &'static Cluster {
        static CLUSTER: OnceLock<Result<Cluster, String>> = OnceLock::new();
        match CLUSTER.get_or_init(|| Cluster::start(false)) {
            Ok(c) => c,
            Err(e) => panic!("cannot start a throwaway PostgreSQL cluster: {e}"),
        }
    }

    /// A new cluster; with `fsync`, commits wait for the disk as in production (what a
    /// benchmark measures).
    pub fn start(fsync: bool) -> Result<Cluster, String> {
        let bin = bin_dir()?;
        let user = run_as()?;
        let dir = tempfile::Builder::new()
            .prefix("strider-pg-")
            .tempdir()
            .map_err(|e| e.to_string())?
            .keep();
        if let Some((uid, gid)) = user {
            std::os::unix::fs::chown(&dir, Some(uid), Some(gid)).map_err(|e| e.to_string())?;
        }
        let data = dir.join("data");
        let out = command(&bin.join("initdb"), user)
            .arg("-D")
            .arg(&data)
            .args(["-U", "strider", "--auth=trust", "-E", "UTF8", "--no-sync"])
            .output()
            .map_err(|e| format!("initdb: {e}"))?;
        if !out.status.success() {
            return Err(format!(
                "initdb failed: {}",
                String::from_utf8_lossy(&out.stderr)
            ));
        }
        let port = free_port()?;
        // the server's life is the pipe's: end-of-file on it stops the server and removes
        // the folder
        let script = r#"
"$0" -D "$1/data" -p "$2" -k "$1" -c listen_addresses=127.0.0.1 -c fsync="$3" \
    -c max_connections=300 -c shared_buffers=64MB >"$1/log" 2>&1 &
pid=$!
cat >/dev/null
kill -INT "$pid"
wait "$pid"
rm -rf "$1"
"#;
        let mut shell = command(Path::new("/bin/sh"), user)
            .arg("-c")
            .arg(script)
            .arg(bin.join("postgres"))
            .arg(&dir)
            .arg(port.to_string())
            .arg(if fsync { "on" } else { "off" })
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| format!("starting postgres: {e}"))?;
        let lifeline = shell.stdin.take().ok_or("no pipe to the cluster's shell")?;
        let cluster = Cluster {
            bin,
            port,
            _lifeline: Mutex::new(lifeline),
            _shell: Mutex::new(shell),
            databases: Mutex::new(0),
        };
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let ready = Command::new(cluster.bin.join("pg_isready"))
                .args(["-h", "127.0.0.1", "-p", &port.to_string(), "-U", "strider"])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .map_err(|e| format!("pg_isready: {e}"))?;
            if ready.success() {
                break;
            }
            if Instant::now() > deadline {
                let mut log = String::new();
                let _ =
                    std::fs::File::open(dir.join("log")).map(|mut f| f.read_to_string(&mut log));
                return Err(format!("PostgreSQL did not start in 60 s: {log}"));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        Ok(cluster)
    }

    /// The port it listens on (127.0.0.1).
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The URL of database `name`.
    pub fn url(&self, name: &str) -> String {
        format!("postgres://strider@127.0.0.1:{}/{name}", self.port)
    }

    /// Creates a fresh, empty database and returns its URL.
    pub fn database(&self) -> String {
        let name = {
            let mut n = self.databases.lock().unwrap_or_else(|e| e.into_inner());
            *n += 1;
            format!("t{}_{}", std::process::id(), *n)
        };
        let out = Command::new(self.bin.join("createdb"))
            .args([
                "-h",
                "127.0.0.1",
                "-p",
                &self.port.to_string(),
                "-U",
                "strider",
            ])
            .arg(&name)
            .output()
            .expect("createdb runs");
        assert!(
            out.status.success(),
            "createdb {name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        self.url(&name)
    }
}
