//! `docker-compose.yml` and `docker/*.Dockerfile` against the real binaries: every
//! subcommand, flag and `STRIDER_*` variable they use must appear in the `--help` of the
//! binary that reads it, every agent's token must be one the server bootstraps for that
//! responder, and agents wait for a healthy server. No Docker engine is needed.
//!
//! The compose file is read by a small parser of the YAML subset it is written in
//! (indented maps, `- ` lists, `[...]` lists of quoted strings, `#` comments).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use strider_e2e::bins;

/// A YAML value of the subset.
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

fn unquote(s: &str) -> String {
    let s = s.trim();
    if s.len() >= 2
        && ((s.starts_with('"') && s.ends_with('"')) || (s.starts_with('\'') && s.ends_with('\'')))
    {
        s[1..s.len() - 1].to_owned()
    } else {
        s.to_owned()
    }
}

/// A scalar or a flow list `["a", "b"]` (items without commas inside).
fn value(text: &str) -> Node {
    let t = text.trim();
    if let Some(inner) = t.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
        return Node::List(
            inner
                .split(',')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(|s| Node::Scalar(unquote(s)))
                .collect(),
        );
    }
    Node::Scalar(unquote(t))
}

/// Lines without comments or blanks, as (indent, text).
fn lines(text: &str) -> Vec<(usize, String)> {
    text.lines()
        .filter_map(|l| {
            let trimmed = l.trim_start();
            if trimmed.is_empty() || trimmed.starts_with('#') {
                return None;
            }
            // a comment after a value: ` #` outside quotes
            let body = l
                .match_indices(" #")
                .map(|(i, _)| i)
                .find(|&i| l[..i].matches('"').count() % 2 == 0)
                .map_or(l, |i| &l[..i]);
            Some((l.len() - trimmed.len(), body.trim().to_owned()))
        })
        .collect()
}

/// Parses the block starting at `lines[*i]` with indentation `indent`.
fn block(lines: &[(usize, String)], i: &mut usize, indent: usize) -> Node {
    if lines.get(*i).is_some_and(|(_, t)| t.starts_with("- ")) {
        let mut items = Vec::new();
        while let Some((ind, t)) = lines.get(*i) {
            if *ind != indent || !t.starts_with("- ") {
                break;
            }
            items.push(value(&t[2..]));
            *i += 1;
        }
        return Node::List(items);
    }
    let mut entries = Vec::new();
    while let Some((ind, t)) = lines.get(*i) {
        if *ind < indent {
            break;
        }
        assert_eq!(*ind, indent, "unexpected indentation at {t:?}");
        let (key, rest) = t
            .split_once(':')
            .unwrap_or_else(|| panic!("no `key:` in {t:?}"));
        let key = unquote(key);
        *i += 1;
        let node = if rest.trim().is_empty() {
            match lines.get(*i) {
                Some((next, _)) if *next > indent => block(lines, i, *next),
                _ => Node::Scalar(String::new()),
            }
        } else {
            value(rest)
        };
        entries.push((key, node));
    }
    Node::Map(entries)
}

fn parse_yaml(text: &str) -> Node {
    let lines = lines(text);
    let mut i = 0;
    let node = block(&lines, &mut i, 0);
    assert_eq!(i, lines.len(), "unparsed lines from {:?}", lines.get(i));
    node
}

/// `${NAME:-default}` replaced by its default (what compose uses without a `.env`).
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
    let bins = bins();
    let text =
        std::fs::read_to_string(root().join("docker-compose.yml")).expect("docker-compose.yml");
    let compose = parse_yaml(&text);
    let services = compose.get("services").expect("services").map();
    assert!(services.len() >= 2, "a server and agents");

    let mut bootstrap: BTreeMap<String, String> = BTreeMap::new();
    let mut server_name = None;
    let mut agents = Vec::new();
    for (name, service) in services {
        let build = service.get("build").expect("every service is built here");
        assert_eq!(
            build.get("context").and_then(Node::str),
            Some("."),
            "{name}: context ."
        );
        let file = build
            .get("dockerfile")
            .and_then(Node::str)
            .expect("a dockerfile");
        let instructions = dockerfile(&root().join(file));
        assert_eq!(
            instructions.first().map(|(i, a)| (i.as_str(), a.as_str())),
            Some(("FROM", "scratch")),
            "{file}: FROM scratch"
        );
        let entry = instructions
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
        // the binary copied is the one the static build makes, to where it is run
        assert!(
            instructions.iter().any(|(i, a)| i == "COPY"
                && *a == format!("target/x86_64-unknown-linux-gnu/release/{binary} /{binary}")),
            "{file}: COPY target/x86_64-unknown-linux-gnu/release/{binary} /{binary}"
        );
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
        for (i, a) in &instructions {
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
        if binary == "strider-server" {
            server_name = Some(name.clone());
            let listen = get("STRIDER_LISTEN").expect("STRIDER_LISTEN");
            assert!(
                listen.starts_with("0.0.0.0:"),
                "the server listens beyond the container"
            );
            assert!(get("STRIDER_DB").is_some_and(|db| db.starts_with("/data/")));
            let vols = service
                .get("volumes")
                .map(Node::strings)
                .unwrap_or_default();
            assert!(
                vols.iter().any(|v| v.ends_with(":/data")),
                "the database on a volume"
            );
            let test = service
                .get("healthcheck")
                .and_then(|h| h.get("test"))
                .map(Node::strings)
                .expect("a healthcheck");
            assert_eq!(test[0], "CMD", "no shell in the image: exec form");
            assert_eq!(test[1], "/strider-server");
            check_command(bin, &test[2..]);
            assert_eq!(test[2], "healthcheck");
            for entry in get("STRIDER_BOOTSTRAP_TOKENS")
                .unwrap_or_default()
                .split(',')
            {
                let parts: Vec<&str> = entry.split(':').collect();
                match parts.as_slice() {
                    ["commander", secret] => {
                        bootstrap.insert("commander".into(), (*secret).into());
                    }
                    ["agent", who, secret] => {
                        bootstrap.insert((*who).into(), (*secret).into());
                    }
                    _ => panic!("bad bootstrap entry {entry:?}"),
                }
            }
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
    let server_name = server_name.expect("a strider-server service");
    assert!(bootstrap.contains_key("commander"));
    assert!(!agents.is_empty());
    let server_ip = services
        .iter()
        .find(|(n, _)| *n == server_name)
        .and_then(|(_, s)| s.get("networks"))
        .and_then(|n| n.map().first().map(|(_, v)| v.clone()))
        .and_then(|v| v.get("ipv4_address").and_then(Node::str).map(str::to_owned))
        .expect("the server's fixed address");
    for (name, service, responder, token, server, source) in agents {
        assert_eq!(
            bootstrap.get(&responder),
            Some(&token),
            "{name}: its token is bootstrapped for {responder}"
        );
        assert!(token.len() >= 16);
        assert_eq!(
            server,
            format!("http://{server_ip}:8080"),
            "{name}: dials the server's IP"
        );
        assert!(source.starts_with("sim:"), "{name}: {source}");
        let depends = service.get("depends_on").and_then(|d| d.get(&server_name));
        assert_eq!(
            depends.and_then(|d| d.get("condition")).and_then(Node::str),
            Some("service_healthy"),
            "{name} waits for a healthy server"
        );
    }
}

#[test]
fn the_parser_reads_the_subset() {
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
