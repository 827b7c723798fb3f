//! `docker-compose.yml`, `docker-compose.postgres.yml` and `docker/*.Dockerfile` against
//! the real binaries: every subcommand, flag and `STRIDER_*` variable they use must appear
//! in the `--help` of the binary that reads it, every agent's token must be one each server
//! bootstraps for that responder, servers on PostgreSQL dial the database service with its
//! own user, password and database and wait for it to be healthy, and agents dial only
//! servers' addresses and wait for every one of them. No Docker engine is needed.
//!
//! The compose file is read with yaml-rust2 into a small tree of strings.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use strider_e2e::bins;

use yaml_rust2::{Yaml, YamlLoader};

/// A YAML value, its scalars as strings.
#[derive(Debug, Clone, PartialEq)]
enum Node {
    Scalar(String),
    List(Vec<Node>),
    Map(Vec<(String, Node)>),
}

impl Node {
    fn get(&self, key: &str) -> Option<&Node> {
        match self {
            Node::Map(m) => m.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }

    fn str(&self) -> Option<&str> {
        match self {
            Node::Scalar(s) => Some(s),
            _ => None,
        }
    }

    fn strings(&self) -> Vec<String> {
        match self {
            Node::List(l) => l
                .iter()
                .filter_map(|n| n.str().map(str::to_owned))
                .collect(),
            Node::Scalar(s) => vec![s.clone()],
            Node::Map(_) => Vec::new(),
        }
    }

    fn map(&self) -> &[(String, Node)] {
        match self {
            Node::Map(m) => m,
            _ => &[],
        }
    }
}

/// The document as a tree of strings (scalars of every type as written).
fn node(y: &Yaml) -> Node {
    match y {
        Yaml::Hash(h) => Node::Map(
            h.iter()
                .map(|(k, v)| (node(k).str().unwrap_or_default().to_owned(), node(v)))
                .collect(),
        ),
        Yaml::Array(a) => Node::List(a.iter().map(node).collect()),
        Yaml::String(s) | Yaml::Real(s) => Node::Scalar(s.clone()),
        Yaml::Integer(i) => Node::Scalar(i.to_string()),
        Yaml::Boolean(b) => Node::Scalar(b.to_string()),
        _ => Node::Scalar(String::new()),
    }
}

fn parse_yaml(text: &str) -> Node {
    let docs = YamlLoader::load_from_str(text).expect("valid YAML");
    node(docs.first().expect("one document"))
}

fn interpolate(s: &str) -> String {
    let mut out = String::new();
    let mut rest = s;
    while let Some(start) = rest.find("${") {
        out.push_str(&rest[..start]);
        let end = rest[start..]
            .find('}')
            .map(|e| start + e)
            .expect("a closing brace");
        let inner = &rest[start + 2..end];
        let (_, default) = inner
            .split_once(":-")
            .expect("every variable has a default");
        out.push_str(default);
        rest = &rest[end + 1..];
    }
    out.push_str(rest);
    out
}

fn help(bin: &Path, args: &[&str]) -> String {
    let out = Command::new(bin)
        .args(args)
        .arg("--help")
        .output()
        .expect("run --help");
    assert!(
        out.status.success(),
        "{} {args:?} --help failed",
        bin.display()
    );
    String::from_utf8(out.stdout).expect("utf-8")
}

/// Whether `help` documents the environment variable `name`.
fn has_env(help: &str, name: &str) -> bool {
    help.contains(&format!("[env: {name}=")) || help.contains(&format!("[env: {name}]"))
}

/// Whether `help` lists `sub` as a subcommand.
fn has_subcommand(help: &str, sub: &str) -> bool {
    help.lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .any(|l| l.split_whitespace().next() == Some(sub))
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A Dockerfile's instructions, as (instruction, arguments).
fn dockerfile(path: &Path) -> Vec<(String, String)> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| {
            let (i, a) = l.split_once(' ').unwrap_or((l, ""));
            (i.to_ascii_uppercase(), a.trim().to_owned())
        })
        .collect()
}

/// A JSON-form instruction argument (`["/strider-server"]`).
fn exec_form(args: &str) -> Vec<String> {
    serde_json::from_str(args).unwrap_or_else(|e| panic!("not exec form: {args}: {e}"))
}

/// Checks `args` (a command line after the binary) against the binary's help: each
/// subcommand exists, and each `--flag` is in the help of the subcommand it follows.
fn check_command(bin: &Path, args: &[String]) {
    let mut path: Vec<&str> = Vec::new();
    let mut current = help(bin, &[]);
    for arg in args {
        if let Some(flag) = arg.strip_prefix("--") {
            let flag = flag.split('=').next().unwrap_or_default();
            assert!(
                current.contains(&format!("--{flag} ")) || current.contains(&format!("--{flag}\n")),
                "{} {path:?} has no --{flag}",
                bin.display()
            );
        } else if arg.starts_with('-') || arg.contains('/') || arg.contains(':') {
            // a value
        } else if has_subcommand(&current, arg) {
            path.push(arg);
            current = help(bin, &path);
        }
    }
}

#[test]
fn compose_and_dockerfiles_use_only_real_flags_and_variables() {
    check_compose("docker-compose.yml", 1);
}

#[test]
fn the_postgresql_compose_runs_two_instances_on_one_database() {
    check_compose("docker-compose.postgres.yml", 2);
}

/// Checks the multi-stage build of `file` (the instructions `all`) for `binary`, and
/// returns the final stage's instructions: a Rust stage at the workspace's toolchain that
/// builds the binary from this tree (locked, static musl for the platform being built) and
/// copies it out, then `FROM scratch` with that binary alone.
fn final_stage(file: &str, all: &[(String, String)], binary: &str) -> Vec<(String, String)> {
    let stages: Vec<usize> = all
        .iter()
        .enumerate()
        .filter(|(_, (i, _))| i == "FROM")
        .map(|(k, _)| k)
        .collect();
    assert_eq!(stages.len(), 2, "{file}: a build stage and the image");
    let builder = &all[stages[0]].1;
    let workspace = std::fs::read_to_string(root().join("Cargo.toml")).expect("Cargo.toml");
    let rust = workspace
        .lines()
        .find_map(|l| l.strip_prefix("rust-version = "))
        .map(|v| v.trim_matches('"').to_owned())
        .expect("the workspace's rust-version");
    assert!(
        builder.starts_with(&format!("rust:{rust}")) && builder.ends_with(" AS build"),
        "{file}: FROM rust:{rust}... AS build, got {builder}"
    );
    let build = &all[stages[0]..stages[1]];
    let run = build
        .iter()
        .filter(|(i, _)| i == "RUN")
        .map(|(_, a)| a.as_str())
        .find(|a| a.contains("cargo build"))
        .unwrap_or_else(|| panic!("{file}: a RUN cargo build"));
    for part in [
        "--release",
        "--locked",
        "-unknown-linux-musl",
        &format!("-p {binary}"),
        &format!("/release/{binary}\" /{binary}"),
        "$(uname -m)",
    ] {
        assert!(run.contains(part), "{file}: the build has {part:?}: {run}");
    }
    assert!(
        build.iter().any(|(i, a)| i == "COPY" && a == ". ."),
        "{file}: the build stage copies the tree"
    );
    let image = all[stages[1]..].to_vec();
    assert_eq!(image[0].1, "scratch", "{file}: the image is FROM scratch");
    assert!(
        image
            .iter()
            .any(|(i, a)| i == "COPY" && *a == format!("--from=build /{binary} /{binary}")),
        "{file}: COPY --from=build /{binary} /{binary}"
    );
    image
}

#[test]
fn the_build_context_leaves_out_the_build_output_and_the_history() {
    let ignore = std::fs::read_to_string(root().join(".dockerignore")).expect(".dockerignore");
    let lines: Vec<&str> = ignore.lines().map(str::trim).collect();
    for entry in ["target/", ".git/"] {
        assert!(lines.contains(&entry), ".dockerignore: {entry}");
    }
}

/// Whether `service` waits for `other` to be healthy.
fn waits_for(service: &Node, other: &str) -> bool {
    service
        .get("depends_on")
        .and_then(|d| d.get(other))
        .and_then(|d| d.get("condition"))
        .and_then(Node::str)
        == Some("service_healthy")
}

/// Checks `file` (at the repository's root), which runs `servers` server instances.
fn check_compose(file: &str, servers: usize) {
    let bins = bins();
    let text = std::fs::read_to_string(root().join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
    let compose = parse_yaml(&text);
    let services = compose.get("services").expect("services").map();
    assert!(services.len() >= 2, "a server and agents");

    let mut bootstrap: BTreeMap<String, String> = BTreeMap::new();
    let mut server_names = Vec::new();
    let mut agents = Vec::new();
    // the PostgreSQL service: its name, address, and its user, password and database
    let mut database = None;
    // the certificate job: its name, volume, folder and the names it certifies
    let mut certs: Option<(String, String, String, Vec<String>)> = None;
    for (name, service) in services {
        if let Some(image) = service.get("image").and_then(Node::str) {
            assert!(
                image.starts_with("postgres:"),
                "{name}: the only image not built here is PostgreSQL's, got {image}"
            );
            let env = service.get("environment").expect("POSTGRES_* variables");
            let var = |k: &str| {
                interpolate(
                    env.get(k)
                        .and_then(Node::str)
                        .unwrap_or_else(|| panic!("{name}: {k}")),
                )
            };
            let test = service
                .get("healthcheck")
                .and_then(|h| h.get("test"))
                .map(Node::strings)
                .expect("a healthcheck");
            assert_eq!(
                test[..2],
                ["CMD".to_owned(), "pg_isready".to_owned()],
                "{name}"
            );
            database = Some((
                name.clone(),
                name.clone(),
                var("POSTGRES_USER"),
                var("POSTGRES_PASSWORD"),
                var("POSTGRES_DB"),
            ));
            continue;
        }
        let build = service
            .get("build")
            .expect("every other service is built here");
        assert_eq!(
            build.get("context").and_then(Node::str),
            Some("."),
            "{name}: context ."
        );
        let file = build
            .get("dockerfile")
            .and_then(Node::str)
            .expect("a dockerfile");
        let all = dockerfile(&root().join(file));
        let entry = all
            .iter()
            .find(|(i, _)| i == "ENTRYPOINT")
            .map(|(_, a)| exec_form(a))
            .expect("an ENTRYPOINT");
        let binary = entry[0].trim_start_matches('/').to_owned();
        let bin = match binary.as_str() {
            "strider-server" => &bins.server,
            "strider-agent" => &bins.agent,
            other => panic!("{file}: unknown binary {other}"),
        };
        // the image's instructions (its variables are the binary's, not the build's)
        let instructions = final_stage(file, &all, &binary);
        let default_cmd = instructions
            .iter()
            .find(|(i, _)| i == "CMD")
            .map(|(_, a)| exec_form(a))
            .unwrap_or_default();
        let command = service.get("command").map_or(default_cmd, Node::strings);
        check_command(bin, &command);
        let subcommand: Vec<&str> = command
            .iter()
            .take_while(|a| !a.starts_with('-'))
            .map(String::as_str)
            .collect();
        let env_help = help(bin, &subcommand);

        let mut env: Vec<(String, String)> = service
            .get("environment")
            .map(Node::map)
            .unwrap_or_default()
            .iter()
            .map(|(k, v)| (k.clone(), interpolate(v.str().unwrap_or_default())))
            .collect();
        // the image's variables are for its server; a one-off job of the same image
        // (tls-cert) ignores them
        let job = subcommand == ["tls-cert"];
        for (i, a) in instructions.iter().filter(|_| !job) {
            if i == "ENV" {
                let (k, v) = a.split_once('=').expect("ENV KEY=VALUE");
                env.push((k.to_owned(), v.to_owned()));
            }
        }
        for (key, _) in &env {
            assert!(
                key == "RUST_LOG" || has_env(&env_help, key),
                "{name}: {key} is not read by {binary} {subcommand:?}"
            );
        }
        let get = |k: &str| env.iter().find(|(key, _)| key == k).map(|(_, v)| v.clone());
        let volumes = service
            .get("volumes")
            .map(Node::strings)
            .unwrap_or_default();
        if binary == "strider-server" && subcommand == ["tls-cert"] {
            // the certificate job: where it writes, and for which names
            let out = command
                .iter()
                .skip_while(|a| *a != "--out")
                .nth(1)
                .expect("tls-cert --out");
            let volume = mounted_at(&volumes, out).expect("--out on a volume");
            let names: Vec<String> = command
                .windows(2)
                .filter(|w| w[0] == "--name")
                .map(|w| w[1].clone())
                .collect();
            assert!(
                command.iter().any(|a| a == "--keep"),
                "{name}: --keep, for a restart"
            );
            certs = Some((name.clone(), volume, out.clone(), names));
            continue;
        }
        if binary == "strider-server" {
            server_names.push(name.clone());
            let listen = get("STRIDER_LISTEN").expect("STRIDER_LISTEN");
            assert!(
                listen.starts_with("0.0.0.0:"),
                "the server listens beyond the container"
            );
            let db = get("STRIDER_DB").expect("STRIDER_DB");
            if db.starts_with("postgres://") {
                let (db_name, ip, user, password, database) = database
                    .as_ref()
                    .expect("a PostgreSQL service before the servers");
                assert_eq!(
                    db,
                    format!("postgres://{user}:{password}@{ip}:5432/{database}"),
                    "{name}: the database service's address, user, password and database"
                );
                assert!(
                    waits_for(service, db_name),
                    "{name} waits for a healthy database"
                );
            } else {
                assert!(db.starts_with("/data/"), "{name}: {db}");
                let vols = service
                    .get("volumes")
                    .map(Node::strings)
                    .unwrap_or_default();
                assert!(
                    vols.iter().any(|v| v.ends_with(":/data")),
                    "the database on a volume"
                );
            }
            let test = service
                .get("healthcheck")
                .and_then(|h| h.get("test"))
                .map(Node::strings)
                .expect("a healthcheck");
            assert_eq!(test[0], "CMD", "no shell in the image: exec form");
            assert_eq!(test[1], "/strider-server");
            check_command(bin, &test[2..]);
            assert_eq!(test[2], "healthcheck");
            // over TLS: the certificate job's files, and a health check over https
            let (job, volume, out, names) = certs
                .as_ref()
                .expect("a certificate job before the servers");
            for var in ["STRIDER_TLS_CERT", "STRIDER_TLS_KEY"] {
                let file =
                    get(var).unwrap_or_else(|| panic!("{name}: {var}: the demo runs over TLS"));
                let dir = file.rsplit_once('/').map_or("", |(d, _)| d);
                assert_eq!(
                    mounted_at(&volumes, dir).as_ref(),
                    Some(volume),
                    "{name}: {var} on {job}'s volume"
                );
                assert_eq!(dir, out, "{name}: {var} where {job} writes");
            }
            assert!(waits_for_completion(service, job), "{name} waits for {job}");
            let url = test
                .iter()
                .skip_while(|a| *a != "--url")
                .nth(1)
                .expect("--url");
            assert!(url.starts_with("https://"), "{name}: {url}");
            assert!(
                test.iter().any(|a| a == "--ca-cert"),
                "{name}: the health check trusts the authority"
            );
            assert!(
                names.contains(name),
                "{name}: the certificate names the service {name}, which agents dial"
            );
            assert!(
                service.get("networks").is_none(),
                "{name}: no fixed network or address"
            );
            let mut tokens = BTreeMap::new();
            for entry in get("STRIDER_BOOTSTRAP_TOKENS")
                .unwrap_or_default()
                .split(',')
            {
                let parts: Vec<&str> = entry.split(':').collect();
                match parts.as_slice() {
                    ["commander", secret] => {
                        tokens.insert("commander".to_owned(), (*secret).to_owned());
                    }
                    ["agent", who, secret] => {
                        tokens.insert((*who).to_owned(), (*secret).to_owned());
                    }
                    _ => panic!("bad bootstrap entry {entry:?}"),
                }
            }
            // every instance bootstraps the same tokens: an agent may reach any of them
            if server_names.len() > 1 {
                assert_eq!(
                    tokens, bootstrap,
                    "{name}: the same tokens as the first server"
                );
            }
            bootstrap = tokens;
        } else {
            agents.push((
                name.clone(),
                service.clone(),
                get("STRIDER_RESPONDER").expect("STRIDER_RESPONDER"),
                get("STRIDER_TOKEN").expect("STRIDER_TOKEN"),
                get("STRIDER_SERVER").expect("STRIDER_SERVER"),
                get("STRIDER_SOURCE").expect("STRIDER_SOURCE"),
            ));
        }
    }
    assert_eq!(
        server_names.len(),
        servers,
        "{file}: strider-server services"
    );
    assert!(bootstrap.contains_key("commander"));
    assert!(!agents.is_empty());
    let server_urls: BTreeMap<String, String> = server_names
        .iter()
        .map(|n| (format!("https://{n}:8080"), n.clone()))
        .collect();
    for (name, service, responder, token, server, source) in agents {
        assert_eq!(
            bootstrap.get(&responder),
            Some(&token),
            "{name}: its token is bootstrapped for {responder}"
        );
        // what the server takes as a bootstrap secret: 128 random bits (its own check
        // also refuses patterns; the bootstrap test of strider-server starts it)
        assert!(
            token.len() >= 32 && token.chars().all(|c| c.is_ascii_hexdigit()),
            "{name}: a demo secret of 32 hex digits, as `openssl rand -hex 16` makes"
        );
        let dialled: Vec<&str> = server.split(',').collect();
        assert_eq!(dialled.len(), servers, "{name}: knows every instance");
        for url in dialled {
            let target = server_urls
                .get(url)
                .unwrap_or_else(|| panic!("{name}: dials {url}, no server's address"));
            assert!(
                waits_for(&service, target),
                "{name} waits for a healthy {target}"
            );
        }
        assert!(source.starts_with("sim:"), "{name}: {source}");
        let (job, volume, out, _) = certs.as_ref().expect("a certificate job");
        let ca = service
            .get("environment")
            .and_then(|e| e.get("STRIDER_CA_CERT"))
            .and_then(Node::str)
            .unwrap_or_else(|| panic!("{name}: STRIDER_CA_CERT"));
        assert_eq!(ca, format!("{out}/ca.pem"), "{name}: {job}'s authority");
        let volumes = service
            .get("volumes")
            .map(Node::strings)
            .unwrap_or_default();
        assert_eq!(
            mounted_at(&volumes, out).as_ref(),
            Some(volume),
            "{name}: {job}'s volume at {out}"
        );
    }
}

/// The volume mounted at `dir` among `volumes` (`NAME:DIR` or `NAME:DIR:ro`).
fn mounted_at(volumes: &[String], dir: &str) -> Option<String> {
    volumes.iter().find_map(|v| {
        let mut parts = v.split(':');
        let (name, at) = (parts.next()?, parts.next()?);
        (at == dir).then(|| name.to_owned())
    })
}

/// Whether `service` waits for the job `other` to finish successfully.
fn waits_for_completion(service: &Node, other: &str) -> bool {
    service
        .get("depends_on")
        .and_then(|d| d.get(other))
        .and_then(|d| d.get("condition"))
        .and_then(Node::str)
        == Some("service_completed_successfully")
}

#[test]
fn the_tree_holds_maps_lists_and_scalars() {
    let n = parse_yaml("a:\n  b: \"x\" # c\n  l:\n    - one\n    - \"two\"\n  f: [\"p\", \"q\"]\n");
    let a = n.get("a").expect("a");
    assert_eq!(a.get("b").and_then(Node::str), Some("x"));
    assert_eq!(
        a.get("l").map(Node::strings),
        Some(vec!["one".into(), "two".into()])
    );
    assert_eq!(
        a.get("f").map(Node::strings),
        Some(vec!["p".into(), "q".into()])
    );
    assert_eq!(interpolate("a:${X:-b}c"), "a:bc");
}
