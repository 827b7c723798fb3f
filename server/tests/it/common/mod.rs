//! Shared test harness: a real server on 127.0.0.1 port 0 over a fresh store, with an agent
//! token per responder and a commander token. The store is a SQLite file in a temporary
//! directory, or, in the `it_postgres` binary (which compiles the same tests again), a
//! fresh database in a throwaway PostgreSQL cluster ([`strider_e2e::postgres`]).

#![allow(dead_code, unreachable_pub)]

use reqwest::StatusCode;
use serde_json::Value;
use std::sync::Arc;
use std::time::Duration;
use strider_protocol::live::AlarmKind;
use strider_protocol::{HeadingSource, StrideFlags, WireStride};
use strider_server::Stepper;
use strider_server::auth::Role;
use strider_server::clock::{ManualClock, SystemClock};
use strider_server::store::Backend;
use strider_server::{Config, Server, store};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// Where the stepped servers' clocks start: a plausible wall time (ms).
pub const T0_MS: i64 = 1_800_000_000_000;

/// The kinds of what [`TestServer::seconds`] raised.
pub fn kinds_of(raised: &[(u32, String, AlarmKind)]) -> Vec<AlarmKind> {
    raised.iter().map(|(_, _, k)| *k).collect()
}

/// Every test step is bounded by this.
pub const STEP: Duration = Duration::from_secs(10);

/// A running server.
pub struct TestServer {
    pub base: String,
    pub addr: std::net::SocketAddr,
    pub commander: String,
    pub agents: Vec<(String, String)>,
    pub http: reqwest::Client,
    pub dir: tempfile::TempDir,
    /// The store it serves.
    pub backend: Backend,
    /// Whether it decides the alarms ([`strider_server::fanout`]).
    pub leadership: Option<strider_server::fanout::Leadership>,
    stop: Option<oneshot::Sender<()>>,
    task: Option<JoinHandle<()>>,
}

/// A fresh store for one test: `dir/strider.db`, or a new PostgreSQL database in the
/// `it_postgres` binary.
pub fn fresh_backend(dir: &std::path::Path) -> Backend {
    if crate::POSTGRES {
        Backend::Postgres(strider_e2e::postgres::Cluster::shared().database())
    } else {
        Backend::Sqlite(dir.join("strider.db"))
    }
}

/// `--db`'s value for `backend`.
pub fn db_arg(backend: &Backend) -> String {
    match backend {
        Backend::Sqlite(p) => p.to_string_lossy().into_owned(),
        Backend::Postgres(url) => url.clone(),
    }
}

/// Creates tokens in the store `db` (migrating it first).
pub async fn tokens(
    db: impl Into<Backend>,
    responders: &[&str],
) -> (String, Vec<(String, String)>) {
    let mut conn = store::open_writer(db).await.expect("open");
    let commander = store::create_token(conn.conn(), Role::Commander, None, 0)
        .await
        .expect("token");
    let mut agents = Vec::new();
    for r in responders {
        let t = store::create_token(conn.conn(), Role::Agent, Some(r), 0)
            .await
            .expect("token");
        agents.push(((*r).to_owned(), t));
    }
    (commander, agents)
}

impl TestServer {
    /// A server with default settings and agents `ana` and `bo`.
    pub async fn start() -> Self {
        Self::with(|_| {}).await
    }

    /// A server whose config `tweak` adjusts, with agents `ana` and `bo`.
    pub async fn with(tweak: impl FnOnce(&mut Config)) -> Self {
        Self::for_responders(&["ana", "bo"], tweak).await
    }

    /// A server whose config `tweak` adjusts, with an agent token per responder.
    pub async fn for_responders(responders: &[&str], tweak: impl FnOnce(&mut Config)) -> Self {
        let dir = tempfile::tempdir().expect("tempdir");
        let db = fresh_backend(dir.path());
        let (commander, agents) = tokens(&db, responders).await;
        let mut config = Config::new(&db);
        tweak(&mut config);
        Self::launch(config, dir, commander, agents).await
    }

    /// A server at the default (real) timings whose clock moves only when told, from
    /// [`T0_MS`], and whose status ticker evaluates the timings only when the returned
    /// stepper says; agents `ana` and `bo`.
    pub async fn stepped() -> (Self, Stepper, Arc<ManualClock>) {
        let clock = Arc::new(ManualClock::new(T0_MS));
        let (s, stepper) = Self::stepped_on(Arc::clone(&clock)).await;
        (s, stepper, clock)
    }

    /// As [`TestServer::stepped`], on `clock`.
    pub async fn stepped_on(clock: Arc<ManualClock>) -> (Self, Stepper) {
        let dir = tempfile::tempdir().expect("tempdir");
        let db = fresh_backend(dir.path());
        let (commander, agents) = tokens(&db, &["ana", "bo"]).await;
        let (server, stepper) = Server::start_stepped(Config::new(&db), clock)
            .await
            .expect("start");
        (Self::serve(server, dir, commander, agents).await, stepper)
    }

    /// Moves `clock` `n` seconds on, one at a time; each second heartbeats `heartbeats`
    /// (responder and session; a closed session's refusal is its sign-off's silence) and
    /// steps the ticker once. Returns what was raised: the second (from 1), the responder
    /// and the kind.
    pub async fn seconds(
        &self,
        stepper: &Stepper,
        clock: &ManualClock,
        n: u32,
        heartbeats: &[(&str, i64)],
    ) -> Vec<(u32, String, AlarmKind)> {
        let mut raised = Vec::new();
        for second in 1..=n {
            clock.advance(1000);
            for (name, id) in heartbeats {
                let (status, body) = self.ingest(name, *id, &[]).await;
                assert!(
                    status == StatusCode::OK || body["error"] == "session-closed",
                    "{status} {body}"
                );
            }
            for c in stepper.tick().await {
                raised.push((second, c.responder, c.kind));
            }
        }
        raised
    }

    /// A server with default settings and agents `ana` and `bo`, over HTTPS with a
    /// throwaway authority's certificate for `localhost` and 127.0.0.1 (written to `dir`
    /// as ca.pem, cert.pem and key.pem): `base` is `https://localhost:PORT` and `http`
    /// trusts that authority alone. Returns the certificates and the server's [`Tls`].
    ///
    /// [`Tls`]: strider_server::tls::Tls
    pub async fn over_tls() -> (
        Self,
        strider_server::tls::SelfSigned,
        Arc<strider_server::tls::Tls>,
    ) {
        let dir = tempfile::tempdir().expect("tempdir");
        let db = fresh_backend(dir.path());
        let (commander, agents) = tokens(&db, &["ana", "bo"]).await;
        let made = strider_server::tls::self_signed(
            "Test CA",
            &["localhost".to_owned(), "127.0.0.1".to_owned()],
        )
        .expect("certificates");
        for (name, text) in [
            ("ca.pem", &made.ca_pem),
            ("cert.pem", &made.cert_pem),
            ("key.pem", &made.key_pem),
        ] {
            std::fs::write(dir.path().join(name), text).expect("write");
        }
        let tls = Arc::new(
            strider_server::tls::Tls::load(
                &dir.path().join("cert.pem"),
                &dir.path().join("key.pem"),
            )
            .expect("load"),
        );
        let server = Server::start(Config::new(&db), Arc::new(SystemClock))
            .await
            .expect("start")
            .with_tls(Arc::clone(&tls));
        let mut s = Self::serve(server, dir, commander, agents).await;
        s.base = format!("https://localhost:{}", s.addr.port());
        s.http = reqwest::Client::builder()
            .timeout(STEP)
            .tls_built_in_root_certs(false)
            .add_root_certificate(
                reqwest::Certificate::from_pem(made.ca_pem.as_bytes()).expect("ca"),
            )
            .build()
            .expect("client");
        (s, made, tls)
    }

    /// Starts a server with `config` (whose database is in `dir`) on 127.0.0.1:0.
    pub async fn launch(
        config: Config,
        dir: tempfile::TempDir,
        commander: String,
        agents: Vec<(String, String)>,
    ) -> Self {
        let server = Server::start(config, Arc::new(SystemClock))
            .await
            .expect("start");
        Self::serve(server, dir, commander, agents).await
    }

    /// Serves `server` on 127.0.0.1:0.
    pub async fn serve(
        server: Server,
        dir: tempfile::TempDir,
        commander: String,
        agents: Vec<(String, String)>,
    ) -> Self {
        let backend = server.state().config.db.clone();
        let leadership = Some(server.state().leadership.clone());
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let addr = listener.local_addr().expect("addr");
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            server
                .serve(listener, async {
                    let _ = stopped.await;
                })
                .await
                .expect("serve");
        });
        let http = reqwest::Client::builder()
            .timeout(STEP)
            .build()
            .expect("client");
        Self {
            base: format!("http://{addr}"),
            addr,
            commander,
            agents,
            http,
            dir,
            backend,
            leadership,
            stop: Some(stop),
            task: Some(task),
        }
    }

    /// Stops gracefully and starts a new server (a new process's state: hub, feed, caches)
    /// over the same database and tokens, with the config `tweak` adjusts.
    pub async fn restart(mut self, tweak: impl FnOnce(&mut Config)) -> Self {
        self.shut_down().await;
        let mut config = Config::new(&self.backend);
        tweak(&mut config);
        let Self {
            dir,
            commander,
            agents,
            ..
        } = self;
        Self::launch(config, dir, commander, agents).await
    }

    /// As [`TestServer::restart`], onto a stepped server on `clock` (default timings).
    pub async fn restart_stepped(mut self, clock: Arc<ManualClock>) -> (Self, Stepper) {
        self.shut_down().await;
        let config = Config::new(&self.backend);
        let Self {
            dir,
            commander,
            agents,
            ..
        } = self;
        let (server, stepper) = Server::start_stepped(config, clock).await.expect("start");
        (Self::serve(server, dir, commander, agents).await, stepper)
    }

    /// Polls `GET /api/v1/responders/{name}` until `pred` holds (at most [`STEP`]): a
    /// transition is published once it is committed, a few milliseconds on.
    pub async fn responder_until(
        &self,
        name: &str,
        what: &str,
        pred: impl Fn(&Value) -> bool,
    ) -> Value {
        let deadline = tokio::time::Instant::now() + STEP;
        loop {
            let (status, view) = self.get(&format!("/api/v1/responders/{name}")).await;
            assert_eq!(status, StatusCode::OK, "{view}");
            if pred(&view) {
                return view;
            }
            assert!(
                tokio::time::Instant::now() < deadline,
                "never {what}: {view}"
            );
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }

    /// The kinds of `name`'s stored events, oldest first.
    pub async fn event_kinds(&self, name: &str) -> Vec<String> {
        let (_, events) = self.get(&format!("/api/v1/events?responder={name}")).await;
        events
            .as_array()
            .expect("events")
            .iter()
            .map(|e| e["kind"].as_str().expect("kind").to_owned())
            .collect()
    }

    /// `name`'s stored events once there are at least `n` (at most [`STEP`]): the ticker
    /// queues the events it raises without waiting for them to be stored.
    pub async fn event_kinds_once(&self, name: &str, n: usize) -> Vec<String> {
        self.event_kinds_until(name, |k| k.len() >= n).await
    }

    /// `name`'s stored events once `pred` holds of them, or after [`STEP`] as they are.
    pub async fn event_kinds_until(
        &self,
        name: &str,
        pred: impl Fn(&[String]) -> bool,
    ) -> Vec<String> {
        let deadline = tokio::time::Instant::now() + STEP;
        loop {
            let kinds = self.event_kinds(name).await;
            if pred(&kinds) || tokio::time::Instant::now() > deadline {
                return kinds;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// The agent token of `responder`.
    pub fn agent(&self, responder: &str) -> &str {
        &self
            .agents
            .iter()
            .find(|(r, _)| r == responder)
            .expect("known responder")
            .1
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// Opens a session for `responder`; returns its id.
    pub async fn session(&self, responder: &str) -> i64 {
        let (status, body) = self
            .post(
                self.agent(responder),
                "/api/v1/sessions",
                &serde_json::json!({ "responder": responder, "agent_started_ms": 1, "north": "true" }),
            )
            .await;
        assert_eq!(status, StatusCode::CREATED, "{body}");
        body["session_id"].as_i64().expect("session id")
    }

    /// POSTs JSON with a bearer token; returns the status and the JSON body.
    pub async fn post(&self, token: &str, path: &str, body: &Value) -> (StatusCode, Value) {
        self.send_json(reqwest::Method::POST, token, path, body)
            .await
    }

    /// PUTs JSON with a bearer token; returns the status and the JSON body.
    pub async fn put(&self, token: &str, path: &str, body: &Value) -> (StatusCode, Value) {
        self.send_json(reqwest::Method::PUT, token, path, body)
            .await
    }

    async fn send_json(
        &self,
        method: reqwest::Method,
        token: &str,
        path: &str,
        body: &Value,
    ) -> (StatusCode, Value) {
        let r = self
            .http
            .request(method.clone(), self.url(path))
            .bearer_auth(token)
            .json(body)
            .send()
            .await
            .unwrap_or_else(|e| panic!("{method} {path}: {e}"));
        let status = r.status();
        (status, r.json().await.unwrap_or(Value::Null))
    }

    /// POSTs a raw body with a content type.
    pub async fn post_raw(
        &self,
        token: &str,
        path: &str,
        body: impl Into<reqwest::Body>,
    ) -> (StatusCode, Value) {
        let r = self
            .http
            .post(self.url(path))
            .bearer_auth(token)
            .header("content-type", "application/json")
            .body(body)
            .send()
            .await
            .expect("post");
        let status = r.status();
        (status, r.json().await.unwrap_or(Value::Null))
    }

    /// Posts `strides` to session `id` as `responder`.
    pub async fn ingest(
        &self,
        responder: &str,
        id: i64,
        strides: &[WireStride],
    ) -> (StatusCode, Value) {
        self.post(
            self.agent(responder),
            &format!("/api/v1/sessions/{id}/strides"),
            &serde_json::json!({ "strides": strides }),
        )
        .await
    }

    /// GETs with the commander token; returns status and body text.
    pub async fn get_text(&self, path: &str) -> (StatusCode, String) {
        let r = self
            .http
            .get(self.url(path))
            .bearer_auth(&self.commander)
            .send()
            .await
            .expect("get");
        let status = r.status();
        (status, r.text().await.expect("text"))
    }

    /// GETs JSON with the commander token.
    pub async fn get(&self, path: &str) -> (StatusCode, Value) {
        let (status, text) = self.get_text(path).await;
        (status, serde_json::from_str(&text).unwrap_or(Value::Null))
    }

    /// The JSON track of `responder` (all points).
    pub async fn points(&self, responder: &str) -> Vec<Value> {
        let (status, body) = self
            .get(&format!("/api/v1/responders/{responder}/track?limit=10000"))
            .await;
        assert_eq!(status, StatusCode::OK, "{body}");
        body["points"].as_array().cloned().unwrap_or_default()
    }

    /// Stops gracefully and waits.
    pub async fn stop(mut self) {
        self.shut_down().await;
    }

    async fn shut_down(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.task.take() {
            tokio::time::timeout(STEP, t)
                .await
                .expect("stops in time")
                .expect("task");
        }
    }
}

/// A plausible stride `seq`: 0.7 m north-east-ish, one second per stride.
pub fn stride(seq: u64) -> WireStride {
    let t = seq as f64;
    WireStride {
        seq: strider_protocol::Seq::new(seq).expect("a seq"),
        agent_time_ms: 1_700_000_000_000 + seq as i64 * 1000,
        t_start_s: t,
        t_depart_s: t + 0.3,
        t_end_s: t + 1.0,
        dn_m: 0.6 + 0.001 * seq as f64,
        de_m: 0.35,
        du_m: if seq.is_multiple_of(10) { 0.17 } else { 0.0 },
        heading_rad: 0.52,
        heading_source: HeadingSource::Gyroscope,
        flags: StrideFlags::NONE,
        gait: Some(strider_protocol::Gait::Walk),
    }
}

pub fn strides(from: u64, to: u64) -> Vec<WireStride> {
    (from..=to).map(stride).collect()
}

/// Asserts an error answer `expected` with code `code` whose message mentions `word`.
pub fn assert_error_naming(
    status: StatusCode,
    body: &Value,
    expected: StatusCode,
    code: &str,
    word: &str,
) {
    assert_json_error(status, body, expected);
    assert_eq!(body["error"], code, "{body}");
    assert!(
        body["message"].as_str().is_some_and(|m| m.contains(word)),
        "the message names {word}: {body}"
    );
}

/// Asserts a 4xx error with a JSON `{ error, message }` body.
pub fn assert_json_error(status: StatusCode, body: &Value, expected: StatusCode) {
    assert_eq!(status, expected, "{body}");
    assert!(
        body["error"].is_string() && body["message"].is_string(),
        "JSON error body expected, got {body}"
    );
}

impl TestServer {
    /// Stores a token with `secret` for `role` (and `responder`) in this server's store.
    pub async fn store_token(&self, secret: &str, role: Role, responder: Option<&str>) {
        let mut conn = store::open_writer(&self.backend).await.expect("open");
        let hash = strider_server::auth::hash_token(secret);
        store::tokens::insert(conn.conn(), role, responder, &hash, 0, false)
            .await
            .expect("a token");
        conn.close().await.expect("closed");
    }
}
