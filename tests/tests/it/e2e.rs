//! Strider end to end: a real server, several replay agents as processes walking different
//! paths, and faults (the server SIGKILLed and restarted, every connection cut, an agent
//! SIGKILLed and restarted). After each, the server's track of every responder must equal
//! the offline `strider-agent track` of the same input: nothing lost, nothing duplicated.
//!
//! Needs the binaries built first: `cargo build -p strider-server -p strider-agent`.
//! The tests run one at a time (the machine has two cores), each within its own timeout.

use std::path::Path;
use std::time::Duration;
use strider_e2e::*;
use tempfile::TempDir;

/// One test at a time: each starts a server and several agents.
pub(crate) static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

const SIMULATED: [&str; 4] = ["square", "rectangle", "j", "figure8"];

struct World {
    dir: TempDir,
    bins: Bins,
    commander: Commander,
    walks: Vec<(Walk, String)>,
}

impl World {
    /// Simulated walks (and `extra` files), a token per responder, a commander token.
    async fn new(extra: &[std::path::PathBuf]) -> World {
        let bins = bins();
        let dir = tempfile::tempdir().expect("temp dir");
        let db = dir.path().join("strider.db");
        let mut walks = Vec::new();
        for path in SIMULATED {
            walks.push(sim_walk(&bins, dir.path(), path).await);
        }
        walks.extend(extra.iter().map(|p| recording_walk(p)));
        let mut with_tokens = Vec::new();
        for w in walks {
            let t = token(
                &bins,
                &db,
                &["--role", "agent", "--responder", &w.responder],
            )
            .await;
            with_tokens.push((w, t));
        }
        let commander = Commander::new(token(&bins, &db, &["--role", "commander"]).await);
        World {
            dir,
            bins,
            commander,
            walks: with_tokens,
        }
    }

    fn db(&self) -> std::path::PathBuf {
        self.dir.path().join("strider.db")
    }

    async fn server(&self, n: u32) -> Server {
        Server::start(
            &self.bins,
            &self.db(),
            &self.dir.path().join(format!("server-{n}.log")),
        )
        .await
    }

    fn agent_args(&self, k: usize, server: &str, speed: &str) -> AgentArgs {
        let (walk, token) = &self.walks[k];
        AgentArgs {
            server: server.to_owned(),
            token: token.clone(),
            walk: walk.clone(),
            speed: speed.to_owned(),
            outbox: self.dir.path().join(format!("outbox-{}", walk.responder)),
            extra: vec![],
            stdin: None,
        }
    }

    fn start(&self, k: usize, server: &str, speed: &str) -> Agent {
        let log = self
            .dir
            .path()
            .join(format!("agent-{}.log", self.walks[k].0.responder));
        Agent::start(&self.bins, &self.agent_args(k, server, speed), &log)
    }

    fn start_all(&self, server: &str, speed: &str) -> Vec<Agent> {
        (0..self.walks.len())
            .map(|k| self.start(k, server, speed))
            .collect()
    }

    /// Runs one agent walking `walk` (as responder 0's, with `token`) to its end: its
    /// arguments, exit code and log.
    async fn run_to_end(
        &self,
        base: &str,
        walk: Walk,
        token: String,
        speed: &str,
    ) -> (AgentArgs, Option<i32>, String) {
        let mut args = self.agent_args(0, base, speed);
        let log = self.dir.path().join(format!(
            "{}.log",
            walk.csv
                .file_stem()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
        ));
        args.walk = walk;
        args.token = token;
        let code = Agent::start(&self.bins, &args, &log)
            .wait(Duration::from_secs(30))
            .await;
        (
            args,
            code,
            std::fs::read_to_string(&log).unwrap_or_default(),
        )
    }

    /// Checks that the server's track of `responder` is `offline`, row for row.
    async fn assert_arrived(&self, base: &str, responder: &str, offline: &str) {
        let on_server = self.commander.track_csv(base, responder).await;
        assert_same_track(responder, &on_server, offline);
    }

    /// Every agent exits 0, and every track on the server equals the offline one.
    /// Returns `(responder, strides)`.
    async fn check(&self, agents: &mut [Agent], base: &str) -> Vec<(String, u64)> {
        for (k, a) in agents.iter_mut().enumerate() {
            let code = a.wait(Duration::from_secs(60)).await;
            assert_eq!(
                code,
                Some(0),
                "agent {} exited {code:?}; its log:\n{}",
                self.walks[k].0.responder,
                std::fs::read_to_string(&a.log).unwrap_or_default()
            );
        }
        let mut counts = Vec::new();
        for (walk, _) in &self.walks {
            let offline = offline_track(&self.bins, walk).await;
            let server = self.commander.track_csv(base, &walk.responder).await;
            assert_same_track(&walk.responder, &server, &offline);
            counts.push((walk.responder.clone(), stride_rows(&offline)));
        }
        counts
    }
}

pub(crate) async fn within<F: std::future::Future<Output = ()>>(limit: Duration, test: F) {
    let _serial = SERIAL.lock().await;
    tokio::time::timeout(limit, test)
        .await
        .expect("the test did not finish within its time limit");
}

/// The recordings of `../shared/data`; none when `STRIDER_SKIP_REAL_DATA=1` skips them
/// (the simulated walks still run).
fn shared_recordings() -> Vec<std::path::PathBuf> {
    recordings().unwrap_or_default()
}

/// Every recording of `../shared/corpus` replayed at full speed, eight agents at a time,
/// against one server: each server track is the offline `strider-agent track`'s CSV, row
/// for row, character for character (the doubles stored bit for bit, summed in seq order
/// as offline).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_recording_of_the_corpus_arrives_row_for_row_as_tracked_offline() {
    let Some(corpus) = corpus() else { return };
    within(Duration::from_secs(900), async {
        let world = World::new(&corpus).await;
        let server = world.server(1).await;
        let all: Vec<usize> = (0..world.walks.len()).collect();
        for group in all.chunks(8) {
            let mut agents: Vec<Agent> = group
                .iter()
                .map(|&k| world.start(k, &server.base, "max"))
                .collect();
            for (a, &k) in agents.iter_mut().zip(group) {
                let code = a.wait(Duration::from_secs(300)).await;
                assert_eq!(
                    code,
                    Some(0),
                    "agent {} exited {code:?}; its log:\n{}",
                    world.walks[k].0.responder,
                    std::fs::read_to_string(&a.log).unwrap_or_default()
                );
            }
        }
        let mut rows = 0;
        for (walk, _) in &world.walks {
            let offline = offline_track(&world.bins, walk).await;
            world
                .assert_arrived(&server.base, &walk.responder, &offline)
                .await;
            rows += stride_rows(&offline);
        }
        assert!(rows > 1000, "{rows} strides in all");
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_stride_of_every_walk_arrives_once_as_tracked_offline_and_live() {
    within(Duration::from_secs(100), async {
        let world = World::new(&shared_recordings()).await;
        let server = world.server(1).await;
        let live = subscribe(&server.base, &world.commander.token).await;
        let mut agents = world.start_all(&server.base, "max");
        let counts = world.check(&mut agents, &server.base).await;
        assert!(counts.iter().all(|(_, n)| *n > 0), "{counts:?}");
        await_live(&live, &counts, Duration::from_secs(10)).await;
        server.kill().await;
    })
    .await;
}

/// The same walks over HTTPS and WSS, the server's certificate from `strider-server
/// tls-cert` and the agents trusting its authority alone (`--ca-cert`): every track equals
/// the offline one (as over plain HTTP, above) and the live feed over wss has every stride.
/// Then the faults of trust, each stopping the agent with exit 5 and saying why: another
/// authority, https to a plain server, http to the TLS one (which answers it in plain HTTP).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_stride_arrives_over_tls_and_a_server_not_trusted_stops_the_agent() {
    within(Duration::from_secs(120), async {
        let world = World::new(&shared_recordings()).await;
        let certs = world.dir.path().join("tls");
        let other = world.dir.path().join("other");
        tls_cert(&world.bins, &certs).await;
        tls_cert(&world.bins, &other).await;
        let (cert, key, ca) = (
            certs.join("cert.pem"),
            certs.join("key.pem"),
            certs.join("ca.pem"),
        );
        let server = Server::start_with(
            &world.bins,
            &world.db(),
            &world.dir.path().join("server-tls.log"),
            &[
                "--tls-cert",
                &cert.to_string_lossy(),
                "--tls-key",
                &key.to_string_lossy(),
            ],
        )
        .await;
        assert!(server.base.starts_with("https://"), "{}", server.base);
        // the image's health check over https: the authority trusted, then another
        let other_ca = other.join("ca.pem");
        for (trust, healthy) in [(&ca, true), (&other_ca, false)] {
            let out = tokio::process::Command::new(&world.bins.server)
                .args(["healthcheck", "--url", &format!("{}/healthz", server.base)])
                .arg("--ca-cert")
                .arg(trust)
                .output()
                .await
                .expect("healthcheck");
            let said = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.success(), healthy, "{}: {said}", trust.display());
        }
        let commander = Commander::trusting(world.commander.token.clone(), &ca);
        let live = subscribe_trusting(&server.base, &commander.token, Some(&ca)).await;
        // the agents get a bundle, another authority first: every certificate in it counts
        let bundle = world.dir.path().join("bundle.pem");
        let both =
            [other.join("ca.pem"), ca.clone()].map(|f| std::fs::read_to_string(f).expect("a CA"));
        std::fs::write(&bundle, both.concat()).expect("write the bundle");
        let trust = vec![
            "--ca-cert".to_owned(),
            bundle.to_string_lossy().into_owned(),
        ];
        let mut agents: Vec<Agent> = (0..world.walks.len())
            .map(|k| {
                let mut args = world.agent_args(k, &server.base, "max");
                args.extra.clone_from(&trust);
                let log = world.dir.path().join(format!("agent-tls-{k}.log"));
                Agent::start(&world.bins, &args, &log)
            })
            .collect();
        let mut counts = Vec::new();
        for (k, a) in agents.iter_mut().enumerate() {
            let code = a.wait(Duration::from_secs(60)).await;
            let log = std::fs::read_to_string(&a.log).unwrap_or_default();
            assert_eq!(code, Some(0), "agent {k} exited {code:?}; its log:\n{log}");
        }
        for (walk, _) in &world.walks {
            let offline = offline_track(&world.bins, walk).await;
            let on_server = commander.track_csv(&server.base, &walk.responder).await;
            assert_same_track(&walk.responder, &on_server, &offline);
            counts.push((walk.responder.clone(), stride_rows(&offline)));
        }
        assert!(counts.iter().all(|(_, n)| *n > 0), "{counts:?}");
        await_live(&live, &counts, Duration::from_secs(10)).await;

        // what the agent is told when it cannot trust, or reach, the server as asked
        let plain = world.server(2).await;
        let https_to_plain = plain.base.replacen("http://", "https://", 1);
        let http_to_tls = server.base.replacen("https://", "http://", 1);
        let other_ca = other_ca.to_string_lossy().into_owned();
        for (name, base, ca, says) in [
            (
                "another authority",
                server.base.as_str(),
                other_ca.as_str(),
                "invalid peer certificate",
            ),
            (
                "https to a plain server",
                https_to_plain.as_str(),
                &*ca.to_string_lossy(),
                "TLS with",
            ),
            (
                "http to the TLS server",
                http_to_tls.as_str(),
                &*ca.to_string_lossy(),
                "speaks HTTPS only",
            ),
        ] {
            let mut args = world.agent_args(0, base, "max");
            args.outbox = world
                .dir
                .path()
                .join(format!("outbox-{}", name.replace(' ', "-")));
            args.extra = vec!["--ca-cert".into(), ca.into()];
            let log = world
                .dir
                .path()
                .join(format!("{}.log", name.replace(' ', "-")));
            let code = Agent::start(&world.bins, &args, &log)
                .wait(Duration::from_secs(20))
                .await;
            let text = std::fs::read_to_string(&log).unwrap_or_default();
            let expected = if name.starts_with("http to") { 1 } else { 5 };
            assert_eq!(code, Some(expected), "{name}: exit {code:?}: {text}");
            assert!(text.contains(says), "{name}: {text}");
        }
        // one server of the list failing TLS is not the end: the agent moves to the next
        let mut args = world.agent_args(0, &format!("{https_to_plain},{}", server.base), "max");
        args.outbox = world.dir.path().join("outbox-failover");
        args.extra.clone_from(&trust);
        let log = world.dir.path().join("failover.log");
        let code = Agent::start(&world.bins, &args, &log)
            .wait(Duration::from_secs(60))
            .await;
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        assert_eq!(
            code,
            Some(0),
            "failover past a server that fails TLS: {text}"
        );
        plain.kill().await;
        server.kill().await;
    })
    .await;
}

/// `strider-server tls-cert` into `dir`, for `localhost` and 127.0.0.1.
async fn tls_cert(bins: &Bins, dir: &Path) {
    let out = tokio::process::Command::new(&bins.server)
        .arg("tls-cert")
        .arg("--out")
        .arg(dir)
        .args(["--name", "localhost", "--name", "127.0.0.1"])
        .output()
        .await
        .expect("tls-cert");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(dir.join("key.pem"))
        .expect("key.pem")
        .permissions()
        .mode();
    assert_eq!(mode & 0o777, 0o600, "the key is its owner's alone");
}

/// Whether `GET /healthz` answers 200 to a client trusting the authority `ca` alone.
async fn healthy_trusting(base: &str, ca: &Path) -> bool {
    let pem = std::fs::read(ca).expect("the CA file");
    let http = reqwest::Client::builder()
        .timeout(STEP)
        .tls_built_in_root_certs(false)
        .add_root_certificate(reqwest::Certificate::from_pem(&pem).expect("a CA"))
        .build()
        .expect("client");
    http.get(format!("{base}/healthz"))
        .send()
        .await
        .is_ok_and(|r| r.status().is_success())
}

/// The server binary reads its certificate and key again on SIGHUP: a renewed pair is
/// served without a restart, and a broken one leaves the pair in use.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sighup_serves_a_renewed_certificate_and_keeps_the_old_one_when_the_new_is_broken() {
    within(Duration::from_secs(60), async {
        let bins = bins();
        let dir = tempfile::tempdir().expect("temp dir");
        let (live, next) = (dir.path().join("live"), dir.path().join("next"));
        tls_cert(&bins, &live).await;
        tls_cert(&bins, &next).await;
        let (cert, key) = (live.join("cert.pem"), live.join("key.pem"));
        let server = Server::start_with(
            &bins,
            dir.path().join("strider.db"),
            &dir.path().join("server.log"),
            &[
                "--tls-cert",
                &cert.to_string_lossy(),
                "--tls-key",
                &key.to_string_lossy(),
            ],
        )
        .await;
        // kept apart from `live`, whose files are replaced
        let old_ca = dir.path().join("old-ca.pem");
        std::fs::copy(live.join("ca.pem"), &old_ca).expect("copy");
        assert!(healthy_trusting(&server.base, &old_ca).await);
        // a broken key: the reload fails, the old pair is still served
        std::fs::write(&key, "not a key").expect("write");
        server.signal("HUP");
        tokio::time::sleep(Duration::from_millis(500)).await;
        assert!(
            healthy_trusting(&server.base, &old_ca).await,
            "the old pair is kept"
        );
        let log = std::fs::read_to_string(dir.path().join("server.log")).unwrap_or_default();
        assert!(log.contains("keeping the certificate in use"), "{log}");
        // the renewed pair: served once the signal is handled
        std::fs::copy(next.join("cert.pem"), &cert).expect("copy");
        std::fs::copy(next.join("key.pem"), &key).expect("copy");
        server.signal("HUP");
        let until = tokio::time::Instant::now() + STEP;
        while !healthy_trusting(&server.base, &next.join("ca.pem")).await {
            assert!(
                tokio::time::Instant::now() < until,
                "the renewed certificate is not served"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        assert!(
            !healthy_trusting(&server.base, &old_ca).await,
            "the old one is gone"
        );
        server.kill().await;
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_killed_and_restarted_mid_walk_loses_and_duplicates_nothing() {
    within(Duration::from_secs(60), async {
        let world = World::new(&[]).await;
        let server = world.server(1).await;
        let proxy = Proxy::start(server.addr).await;
        let mut agents = world.start_all(&proxy.base, "20");
        tokio::time::sleep(Duration::from_millis(1200)).await;
        assert!(
            agents.iter_mut().all(Agent::running),
            "the walks are under way"
        );
        proxy.cut();
        server.kill().await;
        tokio::time::sleep(Duration::from_millis(1000)).await;
        let server = world.server(2).await;
        proxy.resume(server.addr);
        world.check(&mut agents, &server.base).await;
        server.kill().await;
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_connection_cut_for_two_seconds_loses_and_duplicates_nothing() {
    within(Duration::from_secs(60), async {
        let world = World::new(&[]).await;
        let server = world.server(1).await;
        let proxy = Proxy::start(server.addr).await;
        let mut agents = world.start_all(&proxy.base, "20");
        tokio::time::sleep(Duration::from_millis(1000)).await;
        assert!(
            agents.iter_mut().all(Agent::running),
            "the walks are under way"
        );
        proxy.cut();
        tokio::time::sleep(Duration::from_secs(2)).await;
        proxy.resume(server.addr);
        world.check(&mut agents, &server.base).await;
        server.kill().await;
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_killed_and_restarted_with_its_outbox_resumes_its_session() {
    within(Duration::from_secs(60), async {
        let world = World::new(&[]).await;
        let server = world.server(1).await;
        let mut agents = world.start_all(&server.base, "20");
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let victim = 2; // the longest walk, "j"
        assert!(agents[victim].running(), "the walk is under way");
        agents[victim].kill().await;
        let outbox = world.agent_args(victim, &server.base, "20").outbox;
        assert!(
            outbox_has_strides(&outbox),
            "the agent had written strides before it was killed"
        );
        tokio::time::sleep(Duration::from_millis(300)).await;
        agents[victim] = world.start(victim, &server.base, "20");
        world.check(&mut agents, &server.base).await;
        server.kill().await;
    })
    .await;
}

/// Whether the outbox recorded any stride: a non-empty segment, or a checkpoint past 0.
fn outbox_has_strides(dir: &Path) -> bool {
    let state = std::fs::read_to_string(dir.join("state.json")).unwrap_or_default();
    let checkpoint = serde_json::from_str::<serde_json::Value>(&state)
        .ok()
        .and_then(|v| v["checkpoint_seq"].as_u64())
        .unwrap_or(0);
    let segment = std::fs::read_dir(dir).is_ok_and(|entries| {
        entries.filter_map(Result::ok).any(|e| {
            e.file_name().to_string_lossy().starts_with("strides-")
                && e.metadata().is_ok_and(|m| m.len() > 0)
        })
    });
    segment || checkpoint > 0
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_token_exits_3_and_an_unreachable_server_exits_4_with_the_reason() {
    within(Duration::from_secs(30), async {
        let world = World::new(&[]).await;
        let server = world.server(1).await;
        let mut args = world.agent_args(0, &server.base, "max");
        args.token = "not-a-token".into();
        let log = world.dir.path().join("refused.log");
        let code = Agent::start(&world.bins, &args, &log)
            .wait(Duration::from_secs(20))
            .await;
        assert_eq!(code, Some(3));
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        assert!(text.contains("refused the token"), "{text}");
        server.kill().await;

        // a port nobody listens on: bind one, then let it go
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("a free port")
            .port();
        let mut args = world.agent_args(1, &format!("http://127.0.0.1:{port}"), "max");
        args.outbox = world.dir.path().join("outbox-unreachable");
        args.extra = vec!["--give-up-after".into(), "2".into()];
        let log = world.dir.path().join("unreachable.log");
        let mut agent = Agent::start(&world.bins, &args, &log);
        let code = agent.wait(Duration::from_secs(20)).await;
        assert_eq!(
            code,
            Some(4),
            "{}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        assert!(text.contains("unreachable"), "{text}");
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_walk_on_standard_input_arrives_as_tracked_offline() {
    within(Duration::from_secs(30), async {
        let world = World::new(&[]).await;
        let server = world.server(1).await;
        let mut args = world.agent_args(0, &server.base, "1");
        args.walk.source = "-".into();
        args.stdin = Some(args.walk.csv.clone());
        let log = world.dir.path().join("stdin.log");
        let mut agent = Agent::start(&world.bins, &args, &log);
        let code = agent.wait(Duration::from_secs(20)).await;
        assert_eq!(
            code,
            Some(0),
            "{}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
        let offline = offline_track(&world.bins, &args.walk).await;
        world
            .assert_arrived(&server.base, &args.walk.responder, &offline)
            .await;
        server.kill().await;
    })
    .await;
}

/// `walk`'s CSV with `edit` applied to its sample rows (numbered from 0), as a new walk.
fn edited_walk(
    world: &World,
    k: usize,
    name: &str,
    edit: impl Fn(usize, &str) -> Option<String>,
) -> (Walk, String) {
    let (walk, token) = &world.walks[k];
    let text = std::fs::read_to_string(&walk.csv).expect("the walk's CSV");
    let mut lines = text.lines();
    let mut out = format!("{}\n", lines.next().expect("a header"));
    for (i, line) in lines.enumerate() {
        if let Some(l) = edit(i, line) {
            out.push_str(&l);
            out.push('\n');
        }
    }
    let csv = world.dir.path().join(format!("{name}.csv"));
    std::fs::write(&csv, out).expect("write the edited walk");
    let walk = Walk {
        responder: walk.responder.clone(),
        source: csv.display().to_string(),
        csv,
    };
    (walk, token.clone())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_walk_with_a_second_of_samples_missing_arrives_whole() {
    within(Duration::from_secs(40), async {
        let world = World::new(&[]).await;
        let server = world.server(1).await;
        // one second dropped mid-walk, as a serial buffer overflow drops it
        let (walk, token) = edited_walk(&world, 0, "gap", |i, l| {
            (!(2000..2100).contains(&i)).then(|| l.to_owned())
        });
        let (args, code, log) = world.run_to_end(&server.base, walk, token, "max").await;
        assert_eq!(code, Some(0), "{log}");
        let offline = offline_track(&world.bins, &args.walk).await;
        assert!(
            offline.contains("untracked"),
            "the gap leaves an untracked stride: {offline}"
        );
        world
            .assert_arrived(&server.base, &args.walk.responder, &offline)
            .await;
        server.kill().await;
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_garbled_line_stops_the_run_with_its_line_after_sending_everything_before_it() {
    within(Duration::from_secs(40), async {
        let world = World::new(&[]).await;
        let server = world.server(1).await;
        const BAD: usize = 3000;
        let (walk, token) = edited_walk(&world, 0, "garbled", |i, l| {
            Some(if i == BAD {
                "0.1,2".to_owned()
            } else {
                l.to_owned()
            })
        });
        let (args, code, log) = world.run_to_end(&server.base, walk, token, "max").await;
        assert_eq!(code, Some(2), "{log}");
        // the header is line 1, sample row i is line i + 2
        assert!(log.contains(&format!("line {}", BAD + 2)), "{log}");
        // what arrived is the walk cut before the bad line, tracked offline: every stride
        // before it and the one in flight there
        let (cut, _) = edited_walk(&world, 0, "cut", |i, l| (i < BAD).then(|| l.to_owned()));
        let offline = offline_track(&world.bins, &cut).await;
        assert!(stride_rows(&offline) > 2, "{offline}");
        world
            .assert_arrived(&server.base, &args.walk.responder, &offline)
            .await;
        server.kill().await;
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_responder_who_stands_still_is_on_the_server_before_any_stride() {
    within(Duration::from_secs(40), async {
        let world = World::new(&[]).await;
        let server = world.server(1).await;
        // the walk's first 0.75 s (200 Hz), then five seconds more of its last sample:
        // standing still, no stride for the whole run
        let (walk, token) = edited_walk(&world, 0, "standing", |i, l| {
            (i < 150).then(|| l.to_owned())
        });
        let text = std::fs::read_to_string(&walk.csv).expect("the edited walk");
        let last = text.lines().last().expect("a row").to_owned();
        let t0: f64 = last.split(',').next().unwrap().parse().expect("t_s");
        let mut rows = text;
        for k in 1..=1000 {
            let mut f: Vec<String> = last.split(',').map(str::to_owned).collect();
            f[0] = format!("{:.6}", t0 + f64::from(k) * 0.005);
            rows.push_str(&f.join(","));
            rows.push('\n');
        }
        std::fs::write(&walk.csv, rows).expect("write");
        let mut args = world.agent_args(0, &server.base, "1");
        args.walk = walk;
        args.token = token;
        let log = world.dir.path().join("standing.log");
        let mut agent = Agent::start(&world.bins, &args, &log);
        // the responder is listed while the agent still stands (the walk lasts 5.75 s)
        let deadline = std::time::Instant::now() + Duration::from_secs(4);
        loop {
            let known = world.commander.responders(&server.base).await;
            if known.contains(&args.walk.responder) {
                break;
            }
            assert!(
                agent.running() && std::time::Instant::now() < deadline,
                "not on the server while standing: {known:?}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        assert!(agent.running(), "listed before the walk ended");
        let code = agent.wait(Duration::from_secs(20)).await;
        assert_eq!(
            code,
            Some(0),
            "{}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
        // and it made no stride, so it was the session that put it there
        let track = world
            .commander
            .track_csv(&server.base, &args.walk.responder)
            .await;
        assert_eq!(stride_rows(&track), 0, "{track}");
        server.kill().await;
    })
    .await;
}

/// The sample rows of walk `k` rebuilt: its standing start (rows before `stand_until`), that
/// last row repeated for `extra_s` more seconds, then rows `tail` of the walk moved in time
/// to follow, as a new walk named `name`.
fn standing_walk(
    world: &World,
    k: usize,
    name: &str,
    stand_until: usize,
    extra_s: f64,
    tail: std::ops::Range<usize>,
) -> (Walk, String) {
    let (walk, _) = &world.walks[k];
    let text = std::fs::read_to_string(&walk.csv).expect("the walk");
    let rows: Vec<&str> = text.lines().skip(1).collect();
    let t = |l: &str| -> f64 { l.split(',').next().unwrap().parse().expect("t_s") };
    let mut out: Vec<String> = rows[..stand_until]
        .iter()
        .map(|l| (*l).to_owned())
        .collect();
    let last = rows[stand_until - 1];
    let t_last = t(last);
    let samples = (extra_s * 200.0) as usize;
    for k in 1..=samples {
        let mut f: Vec<String> = last.split(',').map(str::to_owned).collect();
        f[0] = format!("{:.6}", t_last + k as f64 * 0.005);
        out.push(f.join(","));
    }
    let shift = t_last + samples as f64 * 0.005 + 0.005 - t(rows[tail.start]);
    for l in &rows[tail] {
        let mut f: Vec<String> = l.split(',').map(str::to_owned).collect();
        f[0] = format!("{:.6}", t(l) + shift);
        out.push(f.join(","));
    }
    edited_walk(world, k, name, |i, _| out.get(i).cloned())
}

/// Issue 15's case: a responder who never moves goes into alarm, is acknowledged, and
/// then his agent's input ends in the middle of a swing. The agent flushes that swing as a
/// stride (flagged swing-timeout) and signs off; the alarm must stand.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flushed_swing_at_the_end_of_the_input_does_not_clear_the_alarm() {
    within(Duration::from_secs(60), async {
        let world = World::new(&[]).await;
        let quick = ["--pre-alert-s", "2", "--alarm-s", "4", "--tick-ms", "100"];
        let server = Server::start_with(
            &world.bins,
            &world.db(),
            &world.dir.path().join("server.log"),
            &quick,
        )
        .await;
        // the square walk stands for its first 3 s and starts its first swing at row 612:
        // stand 3 s, then 7 s more, then the first 0.3 s of that swing, and the input ends
        let (walk, token) =
            standing_walk(&world, 0, "stands-then-ends-mid-swing", 600, 7.0, 612..672);
        let mut args = world.agent_args(0, &server.base, "1");
        args.walk = walk;
        args.token = token;
        let name = args.walk.responder.clone();
        let log = world.dir.path().join("ben.log");
        let mut agent = Agent::start(&world.bins, &args, &log);
        let c = &world.commander;
        let view_path = format!("/api/v1/responders/{name}");
        let deadline = std::time::Instant::now() + Duration::from_secs(9);
        loop {
            if c.responders(&server.base).await.contains(&name) {
                let v = c.get_json(&server.base, &view_path).await;
                if v["motion"] == "alarm" {
                    break;
                }
            }
            assert!(
                std::time::Instant::now() < deadline,
                "no alarm while standing"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let (status, body) = c
            .post_json(
                &server.base,
                &format!("{view_path}/alarm/ack"),
                &serde_json::json!({}),
            )
            .await;
        assert_eq!(status, 200, "{body}");
        assert!(agent.running(), "acknowledged while the agent still stands");
        let code = agent.wait(Duration::from_secs(20)).await;
        assert_eq!(
            code,
            Some(0),
            "{}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
        // the flushed swing reached the server, flagged
        let track = c
            .get_json(&server.base, &format!("{view_path}/track?format=json"))
            .await;
        let points = track["points"].as_array().expect("points");
        assert_eq!(points.len(), 1, "{track:#}");
        // bit 1: swing-timeout
        let flags = points[0]["flags"].as_u64().expect("flags");
        assert_eq!(flags & 2, 2, "{track:#}");
        tokio::time::sleep(Duration::from_millis(500)).await;
        let v = c.get_json(&server.base, &view_path).await;
        assert_eq!(
            (&v["status"], &v["motion"], &v["alarm_acknowledged"]),
            (
                &serde_json::json!("signed-off"),
                &serde_json::json!("alarm"),
                &serde_json::json!(true)
            ),
            "{v:#}"
        );
        assert_eq!(
            c.event_kinds(&server.base, &name).await,
            ["pre-alert", "alarm", "ack", "signed-off"]
        );
        server.kill().await;
    })
    .await;
}

/// An agent killed goes silent: lost contact, raised as an alarm. An agent stopped with
/// SIGTERM sends what it tracked and signs off: no alarm, however long it stays silent.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_agent_is_lost_contact_and_a_stopped_one_signs_off() {
    within(Duration::from_secs(60), async {
        let world = World::new(&[]).await;
        let quick = ["--stale-s", "1", "--lost-s", "3", "--tick-ms", "100"];
        let server = Server::start_with(
            &world.bins,
            &world.db(),
            &world.dir.path().join("server.log"),
            &quick,
        )
        .await;
        let c = &world.commander;
        let mut agents = Vec::new();
        for k in [0, 1] {
            let mut args = world.agent_args(k, &server.base, "1");
            // heartbeats faster than the stale time
            args.extra = vec!["--heartbeat-ms".into(), "300".into()];
            let log = world.dir.path().join(format!("agent-{k}.log"));
            agents.push((
                args.walk.responder.clone(),
                Agent::start(&world.bins, &args, &log),
                log,
            ));
        }
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        loop {
            let known = c.responders(&server.base).await;
            let walking = agents.iter().all(|(n, _, _)| known.contains(n));
            if walking {
                // a few strides each
                let mut all = true;
                for (n, _, _) in &agents {
                    let v = c
                        .get_json(&server.base, &format!("/api/v1/responders/{n}"))
                        .await;
                    all &= v["strides"].as_u64().unwrap_or(0) >= 2;
                }
                if all {
                    break;
                }
            }
            assert!(
                std::time::Instant::now() < deadline,
                "the agents did not start walking"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let (killed, stopped) = (agents[0].0.clone(), agents[1].0.clone());
        agents[0].1.kill().await;
        agents[1].1.terminate();
        let code = agents[1].1.wait(Duration::from_secs(10)).await;
        assert_eq!(
            code,
            Some(0),
            "{}",
            std::fs::read_to_string(&agents[1].2).unwrap_or_default()
        );
        let deadline = std::time::Instant::now() + Duration::from_secs(8);
        let lost = loop {
            let v = c
                .get_json(&server.base, &format!("/api/v1/responders/{killed}"))
                .await;
            if v["lost_contact"] == true {
                break v;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "no lost contact: {v:#}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        assert_eq!(lost["status"], "lost", "{lost:#}");
        // raised by the first tick past the lost time (3 s here; ticks every 100 ms): the
        // delay is printed, its bound is the hub's unit test (a busy machine may delay a tick)
        let events = c
            .get_json(&server.base, &format!("/api/v1/events?responder={killed}"))
            .await;
        let raised = events
            .as_array()
            .and_then(|e| e.iter().find(|e| e["kind"] == "lost-contact"))
            .and_then(|e| e["at_ms"].as_i64())
            .expect("a lost-contact event");
        let heard = lost["last_contact_ms"].as_i64().expect("last contact");
        println!(
            "lost contact raised {} ms after the lost time",
            raised - heard - 3000
        );
        assert!(
            raised >= heard + 3000,
            "raised before the lost time: {events:#}"
        );
        // well past the lost time: the stopped one is signed off, never lost
        tokio::time::sleep(Duration::from_secs(4)).await;
        let v = c
            .get_json(&server.base, &format!("/api/v1/responders/{stopped}"))
            .await;
        assert_eq!(
            (&v["status"], &v["lost_contact"]),
            (&serde_json::json!("signed-off"), &serde_json::json!(false)),
            "{v:#}"
        );
        assert!(
            c.event_kinds(&server.base, &killed)
                .await
                .contains(&"lost-contact".to_owned())
        );
        let stopped_kinds = c.event_kinds(&server.base, &stopped).await;
        assert!(
            stopped_kinds.ends_with(&["signed-off".to_owned()])
                && !stopped_kinds.contains(&"lost-contact".to_owned()),
            "{stopped_kinds:?}"
        );
        server.kill().await;
    })
    .await;
}

/// One MIP sensor-data packet, as the 3DM-GX5 documents it: scaled accelerometer (g),
/// gyroscope (rad/s), magnetometer (Gauss) if the row has one, reference time (ns); the
/// Fletcher checksum over everything before it.
fn mip_packet(row: &[f64], t_ns: u64) -> Vec<u8> {
    let mut p = vec![0x75, 0x65, 0x80, 0];
    let fields: &[(u8, &[f64], f64)] = if row.len() >= 10 {
        &[
            (0x04, &row[1..4], 9.80665),
            (0x05, &row[4..7], 1.0),
            (0x06, &row[7..10], 1.0),
        ]
    } else {
        &[(0x04, &row[1..4], 9.80665), (0x05, &row[4..7], 1.0)]
    };
    for (descriptor, v, scale) in fields {
        p.extend([14, *descriptor]);
        for x in *v {
            p.extend(((x / scale) as f32).to_be_bytes());
        }
    }
    p.extend([10, 0xD5]);
    p.extend(t_ns.to_be_bytes());
    p[3] = (p.len() - 4) as u8;
    let (mut a, mut b) = (0u8, 0u8);
    for x in p.clone() {
        a = a.wrapping_add(x);
        b = b.wrapping_add(a);
    }
    p.extend([a, b]);
    p
}

/// A pseudo-terminal whose slave is reached through the link `at`, as a USB serial
/// adapter's device node appears when it is plugged in: the master (written as the
/// sensor), and the slave held open in raw mode until the agent has it. Both are
/// close-on-exec: an agent started later must not hold the master, or pulling the cable
/// (closing it) would not hang its terminal up.
fn plug(at: &Path) -> (nix::pty::PtyMaster, std::fs::File) {
    use nix::fcntl::OFlag;
    use std::os::fd::AsRawFd;
    let master = nix::pty::posix_openpt(OFlag::O_RDWR | OFlag::O_NOCTTY | OFlag::O_CLOEXEC)
        .expect("a pseudo-terminal");
    nix::pty::grantpt(&master).expect("grantpt");
    nix::pty::unlockpt(&master).expect("unlockpt");
    let name = nix::pty::ptsname_r(&master).expect("its name");
    let slave = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(&name)
        .expect("the slave");
    let mut raw = nix::sys::termios::tcgetattr(slave.as_raw_fd()).expect("tcgetattr");
    nix::sys::termios::cfmakeraw(&mut raw);
    nix::sys::termios::tcsetattr(slave.as_raw_fd(), nix::sys::termios::SetArg::TCSANOW, &raw)
        .expect("raw mode");
    let _ = std::fs::remove_file(at);
    std::os::unix::fs::symlink(name, at).expect("the device link");
    (master, slave)
}

/// A MicroStrain sensor speaking MIP on a serial port (a pseudo-terminal here) walks the
/// simulated square into `strider-agent run --source mip:DEVICE`, with line noise between
/// two packets; halfway the cable is pulled, and plugged in again a second later with the
/// sensor's clock restarted. The agent logs the noise and both events, keeps its one
/// session, and the server gets the whole walk (the stride across the outage flagged).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mip_sensor_unplugged_mid_walk_keeps_its_session_and_its_strides() {
    within(Duration::from_secs(90), async {
        let world = World::new(&[]).await;
        let server = world.server(1).await;
        let text = std::fs::read_to_string(&world.walks[0].0.csv).expect("the walk's CSV");
        let rows: Vec<Vec<f64>> = text
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|f| f.parse().expect("a number")).collect())
            .collect();
        let half = rows.len() / 2;
        let packets = |rows: &[Vec<f64>], t0: f64| -> Vec<u8> {
            rows.iter()
                .flat_map(|r| mip_packet(r, ((r[0] - t0) * 1e9).round() as u64 + 1_000_000))
                .collect()
        };
        // line noise in the first half: counted and logged, nothing lost
        let mut first = packets(&rows[..100], 0.0);
        first.extend(b"line noise \x00\xff\x75 between packets");
        first.extend(packets(&rows[100..half], 0.0));
        let second = packets(&rows[half..], rows[half][0]);
        let device = world.dir.path().join("imu");
        let (mut master, slave) = plug(&device);
        let mut args = world.agent_args(0, &server.base, "1");
        args.walk.source = format!("mip:{}", device.display());
        let log = world.dir.path().join("mip.log");
        let mut agent = Agent::start(&world.bins, &args, &log);
        let responder = args.walk.responder.clone();
        let track_rows = |csv: &str| csv.lines().count().saturating_sub(1);
        // the first half, then the cable is pulled
        let writer = std::thread::spawn(move || {
            std::io::Write::write_all(&mut master, &first).expect("write");
            (master, slave)
        });
        let plugged = writer.join().expect("the writer");
        // the session opens with the sensor's first sample
        for _ in 0..100 {
            if world
                .commander
                .responders(&server.base)
                .await
                .contains(&responder)
            {
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        // everything written has been read and tracked: the server's count stands still
        let (mut before, mut still) = (0, 0);
        for _ in 0..200 {
            let now = track_rows(&world.commander.track_csv(&server.base, &responder).await);
            still = if now == before && now > 5 {
                still + 1
            } else {
                0
            };
            before = now;
            if still >= 5 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        drop(plugged);
        std::fs::remove_file(&device).expect("unplugged");
        tokio::time::sleep(Duration::from_secs(1)).await;
        let (mut master, slave) = plug(&device);
        tokio::time::sleep(Duration::from_millis(600)).await;
        let writer = std::thread::spawn(move || {
            std::io::Write::write_all(&mut master, &second).expect("write");
            (master, slave)
        });
        let _plugged = writer.join().expect("the writer");
        let offline = offline_track(&world.bins, &args.walk).await;
        let expected = track_rows(&offline);
        let mut rows_now = 0;
        for _ in 0..150 {
            rows_now = track_rows(&world.commander.track_csv(&server.base, &responder).await);
            if rows_now + 2 >= expected {
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        agent.terminate();
        let code = agent.wait(Duration::from_secs(20)).await;
        let log_text = std::fs::read_to_string(&log).unwrap_or_default();
        assert_eq!(code, Some(0), "{log_text}");
        assert!(log_text.contains("the sensor went away"), "{log_text}");
        assert!(log_text.contains("the sensor is back"), "{log_text}");
        // the line noise is logged as what it is, before the cable is pulled
        let noise = log_text
            .lines()
            .position(|l| {
                l.contains("the sensor's stream had faults")
                    && !l.contains("garbage_bytes=0 ")
                    && l.contains("garbage_bytes=")
            })
            .unwrap_or_else(|| panic!("no line about the noise:\n{log_text}"));
        let away = log_text
            .lines()
            .position(|l| l.contains("the sensor went away"))
            .expect("went away");
        assert!(noise < away, "{log_text}");
        let sessions = world
            .commander
            .get_json(
                &server.base,
                &format!("/api/v1/responders/{responder}/sessions"),
            )
            .await;
        let n = sessions.as_array().map_or(0, Vec::len);
        assert_eq!(n, 1, "one session: {sessions}");
        assert!(before > 5, "strides before the cable was pulled: {before}");
        assert!(
            rows_now + 2 >= expected && rows_now <= expected + 2,
            "{rows_now} strides on the server, {expected} offline\n{log_text}"
        );
        let csv = world.commander.track_csv(&server.base, &responder).await;
        assert!(
            csv.contains("untracked"),
            "the stride across the outage is flagged: {csv}"
        );
        server.kill().await;
    })
    .await;
}
