//! The dashboard's page and assets as served (no browser): status, content types, caching
//! headers, the first-load size budget, and that nothing points at another origin.

use crate::common::*;
use reqwest::StatusCode;
use reqwest::header::{CACHE_CONTROL, CONTENT_TYPE, ETAG, IF_NONE_MATCH};

/// HTML + JS + CSS of the first load must stay under this (bytes).
const FIRST_LOAD_BUDGET: usize = 200 * 1024;

const ASSETS: [(&str, &str); 3] = [
    ("/", "text/html"),
    ("/app.js", "text/javascript"),
    ("/app.css", "text/css"),
];

async fn fetch(s: &TestServer, path: &str) -> reqwest::Response {
    let r = s.http.get(s.url(path)).send().await.expect("get");
    assert_eq!(r.status(), StatusCode::OK, "{path}");
    r
}

/// Every place in `text` that names another origin: an absolute or protocol-relative URL,
/// an `@import`, or a `url(`, `src=` or `href=` that is not relative.
fn external_references(text: &str) -> Vec<String> {
    let lower = text.to_ascii_lowercase();
    let mut found = Vec::new();
    let context = |at: usize| {
        let start = lower[..at]
            .char_indices()
            .rev()
            .nth(20)
            .map_or(0, |(i, _)| i);
        let end = lower[at..]
            .char_indices()
            .nth(40)
            .map_or(lower.len(), |(i, _)| at + i);
        text[start..end].to_owned()
    };
    for scheme in ["http://", "https://", "ws://", "wss://", "ftp://"] {
        found.extend(lower.match_indices(scheme).map(|(at, _)| context(at)));
    }
    // protocol-relative: `//host` right after a quote, `(` or `=` (a comment's `//` is not)
    for (at, _) in lower.match_indices("//") {
        let before = lower[..at].chars().next_back();
        let after = lower[at + 2..].chars().next();
        if matches!(before, Some('"' | '\'' | '`' | '(' | '='))
            && after.is_some_and(|c| c.is_ascii_alphanumeric())
        {
            found.push(context(at));
        }
    }
    found.extend(lower.match_indices("@import").map(|(at, _)| context(at)));
    for attr in ["url(", "src=", "href=", "action="] {
        for (at, _) in lower.match_indices(attr) {
            let value = lower[at + attr.len()..].trim_start_matches(['"', '\'', ' ']);
            let relative = value.starts_with(|c: char| c.is_ascii_alphanumeric() || c == '.')
                && !value
                    .split(['"', '\'', ')', ' '])
                    .next()
                    .unwrap_or("")
                    .contains(':')
                || value.starts_with('/') && !value.starts_with("//")
                || value.starts_with("data:")
                || value.starts_with('#');
            if !relative {
                found.push(context(at));
            }
        }
    }
    found
}

#[tokio::test]
async fn the_page_its_script_and_its_style_are_served_with_types_and_caching_headers() {
    let s = TestServer::start().await;
    for (path, kind) in ASSETS {
        let r = fetch(&s, path).await;
        let headers = r.headers().clone();
        let content_type = headers[CONTENT_TYPE].to_str().unwrap();
        assert!(content_type.starts_with(kind), "{path}: {content_type}");
        assert_eq!(headers[CACHE_CONTROL], "no-cache", "{path}");
        assert_eq!(headers["x-content-type-options"], "nosniff", "{path}");
        let csp = headers["content-security-policy"].to_str().unwrap();
        assert!(csp.starts_with("default-src 'self'"), "{path}: {csp}");
        let etag = headers[ETAG].clone();
        assert!(!r.text().await.unwrap().is_empty(), "{path}");
        let again = s
            .http
            .get(s.url(path))
            .header(IF_NONE_MATCH, etag)
            .send()
            .await
            .unwrap();
        assert_eq!(again.status(), StatusCode::NOT_MODIFIED, "{path}");
    }
    s.stop().await;
}

#[tokio::test]
async fn the_first_load_is_under_200_kb_and_names_no_other_origin() {
    let s = TestServer::start().await;
    let mut total = 0;
    for (path, _) in ASSETS {
        let body = fetch(&s, path).await.text().await.unwrap();
        total += body.len();
        let external = external_references(&body);
        assert!(
            external.is_empty(),
            "{path} references another origin: {external:#?}"
        );
    }
    println!("dashboard first load: {total} bytes (HTML + JS + CSS)");
    assert!(
        total < FIRST_LOAD_BUDGET,
        "first load is {total} bytes, over {FIRST_LOAD_BUDGET}"
    );
    // the page loads exactly the script and the style served here
    let html = fetch(&s, "/").await.text().await.unwrap();
    assert!(html.contains(r#"src="app.js""#) && html.contains(r#"href="app.css""#));
    s.stop().await;
}

#[test]
fn the_external_reference_check_catches_what_it_should() {
    for bad in [
        r#"<script src="https://cdn.example.com/x.js"></script>"#,
        r#"<link href="//fonts.example.com/a.css">"#,
        "@import url(theme.css);",
        "body { background: url(http://x.test/a.png) }",
        "fetch('wss://elsewhere.test/live')",
        r#"<img src="data2://x">"#,
    ] {
        assert!(!external_references(bad).is_empty(), "missed: {bad}");
    }
    for good in [
        r#"<script type="module" src="app.js"></script><link rel="stylesheet" href="app.css">"#,
        "// a comment\nconst u = new URL('/api/v1/live', location.href);",
        "a { background: url(data:image/png;base64,AAAA) } b { background: url(/x.png) }",
    ] {
        assert!(external_references(good).is_empty(), "false alarm: {good}");
    }
}

#[tokio::test]
async fn the_api_still_answers_json_errors_beside_the_page() {
    let s = TestServer::start().await;
    let (status, body) = s.get("/api/v1/nothing-here").await;
    assert_json_error(status, &body, StatusCode::NOT_FOUND);
    let r = s
        .http
        .get(s.url("/api/v1/responders"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    s.stop().await;
}

fn assets_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets")
}

/// Every file of `server/assets/` by name (the folder is flat).
fn asset_files() -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(assets_dir())
        .expect("the assets folder")
        .map(|e| {
            e.expect("an entry")
                .file_name()
                .into_string()
                .expect("a UTF-8 name")
        })
        .collect();
    names.sort();
    names
}

/// The content type a file of the dashboard must be served with, by its extension.
fn expected_type(name: &str) -> &'static str {
    match name.rsplit_once('.').map(|(_, ext)| ext) {
        Some("html") => "text/html; charset=utf-8",
        Some("js") => "text/javascript; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
        _ => panic!("{name}: a kind of file the dashboard does not serve yet"),
    }
}

#[tokio::test]
async fn every_file_of_the_dashboard_is_served_as_it_is_on_disk_with_a_strong_etag_and_a_304() {
    let s = TestServer::start().await;
    let files = asset_files();
    assert!(files.iter().any(|f| f == "index.html") && files.iter().any(|f| f == "app.js"));
    let mut etags = Vec::new();
    for name in &files {
        let path = format!("/{name}");
        let r = fetch(&s, &path).await;
        let headers = r.headers().clone();
        assert_eq!(headers[CONTENT_TYPE], expected_type(name), "{path}");
        assert_eq!(headers[CACHE_CONTROL], "no-cache", "{path}");
        assert_eq!(headers["x-content-type-options"], "nosniff", "{path}");
        let csp = headers["content-security-policy"].to_str().unwrap();
        assert!(csp.contains("script-src 'self'"), "{path}: {csp}");
        let etag = headers[ETAG].to_str().unwrap().to_owned();
        assert!(
            etag.len() > 2 && etag.starts_with('"') && etag.ends_with('"'),
            "{path}: a strong ETag, not {etag:?}"
        );
        let disk = std::fs::read(assets_dir().join(name)).expect("the file");
        assert_eq!(r.bytes().await.unwrap(), disk, "{path}: the bytes on disk");

        let unchanged = s
            .http
            .get(s.url(&path))
            .header(IF_NONE_MATCH, format!("\"older\", {etag}"))
            .send()
            .await
            .unwrap();
        assert_eq!(unchanged.status(), StatusCode::NOT_MODIFIED, "{path}");
        assert_eq!(unchanged.headers()[ETAG], etag.as_str(), "{path}");
        assert!(unchanged.bytes().await.unwrap().is_empty(), "{path}");
        let changed = s
            .http
            .get(s.url(&path))
            .header(IF_NONE_MATCH, "\"older\"")
            .send()
            .await
            .unwrap();
        assert_eq!(changed.status(), StatusCode::OK, "{path}: another version");
        etags.push(etag);
    }
    etags.sort();
    etags.dedup();
    assert_eq!(etags.len(), files.len(), "one ETag per file's content");
    s.stop().await;
}

#[tokio::test]
async fn a_path_that_names_no_file_of_the_dashboard_is_the_apis_json_404() {
    let s = TestServer::start().await;
    for path in [
        "/nothing.js",
        "/assets/app.js",
        "/app.js/more",
        "/APP.JS",
        "/build.rs",
    ] {
        let (status, body) = s.get(path).await;
        assert_json_error(status, &body, StatusCode::NOT_FOUND);
    }
    s.stop().await;
}

/// The module specifiers `source` imports statically: the quoted name ending each
/// `import … from '…';` or `import '…';` that starts a line (over several lines or one).
fn imports(source: &str) -> Vec<String> {
    let mut found = Vec::new();
    for (at, _) in source.match_indices("import") {
        let line_start = source[..at].rfind('\n').map_or(0, |i| i + 1);
        let after = &source[at + "import".len()..];
        if !source[line_start..at].trim().is_empty()
            || !after.starts_with([' ', '{', '*', '\'', '"'])
        {
            continue;
        }
        let statement = after.split(';').next().unwrap_or("");
        let Some(end) = statement.rfind(['\'', '"']) else {
            continue;
        };
        let quote = &statement[end..=end];
        if let Some(start) = statement[..end].rfind(quote) {
            found.push(statement[start + 1..end].to_owned());
        }
    }
    found
}

/// The file a specifier of a dashboard module names: `./x.js` is `x.js`.
fn module_file(specifier: &str) -> &str {
    specifier
        .strip_prefix("./")
        .filter(|f| f.ends_with(".js") && !f.contains('/'))
        .unwrap_or_else(|| panic!("{specifier:?}: a module of the dashboard is ./name.js"))
}

/// Every module of the dashboard on disk, with the files it imports.
fn module_graph() -> std::collections::BTreeMap<String, Vec<String>> {
    asset_files()
        .into_iter()
        .filter(|f| f.ends_with(".js"))
        .map(|f| {
            let text = std::fs::read_to_string(assets_dir().join(&f)).expect("a module");
            let deps = imports(&text)
                .iter()
                .map(|s| module_file(s).to_owned())
                .collect();
            (f, deps)
        })
        .collect()
}

#[test]
fn the_import_reader_finds_every_kind_of_import() {
    let source = "// a comment that says import from './no.js';\n\
                  import { a, b } from './one.js';\n\
                  import {\n  c,\n  d,\n} from \"./two.js\";\n\
                  import './three.js';\n\
                  import * as all from './four.js';\n\
                  const later = import('./dynamic.js'); // not static\n\
                  export const imports = 1;\n";
    assert_eq!(
        imports(source),
        ["./one.js", "./two.js", "./three.js", "./four.js"]
    );
}

#[tokio::test]
async fn every_module_the_page_loads_is_served_as_javascript_with_an_etag_and_revalidates() {
    let s = TestServer::start().await;
    let html = fetch(&s, "/").await.text().await.unwrap();
    assert!(html.contains(r#"<script type="module" src="app.js">"#));
    let mut reached = std::collections::BTreeSet::new();
    let mut queue = vec!["app.js".to_owned()];
    while let Some(file) = queue.pop() {
        if !reached.insert(file.clone()) {
            continue;
        }
        let path = format!("/{file}");
        let r = fetch(&s, &path).await;
        let content_type = r.headers()[CONTENT_TYPE].to_str().unwrap().to_owned();
        assert!(
            content_type.starts_with("text/javascript"),
            "{path}: {content_type}"
        );
        let etag = r.headers()[ETAG].clone();
        let text = r.text().await.unwrap();
        let again = s
            .http
            .get(s.url(&path))
            .header(IF_NONE_MATCH, etag)
            .send()
            .await
            .unwrap();
        assert_eq!(again.status(), StatusCode::NOT_MODIFIED, "{path}");
        queue.extend(imports(&text).iter().map(|i| module_file(i).to_owned()));
    }
    let on_disk: std::collections::BTreeSet<String> = module_graph().into_keys().collect();
    assert_eq!(
        reached, on_disk,
        "the page loads every module of the folder, and no other"
    );
    assert!(reached.len() > 10, "one module per concern: {reached:?}");
    s.stop().await;
}

#[test]
fn no_module_imports_a_module_that_imports_it() {
    let graph = module_graph();
    // depth-first; `path` is the chain of imports from the module the search started at
    fn visit<'a>(
        graph: &'a std::collections::BTreeMap<String, Vec<String>>,
        file: &'a str,
        path: &mut Vec<&'a str>,
        done: &mut std::collections::BTreeSet<&'a str>,
    ) {
        if let Some(at) = path.iter().position(|p| *p == file) {
            panic!("an import cycle: {} -> {file}", path[at..].join(" -> "));
        }
        if !done.insert(file) {
            return;
        }
        path.push(file);
        for dep in &graph[file] {
            assert!(
                graph.contains_key(dep),
                "{file} imports {dep}, which is not there"
            );
            visit(graph, dep, path, done);
        }
        path.pop();
    }
    let mut done = std::collections::BTreeSet::new();
    for file in graph.keys() {
        visit(&graph, file, &mut Vec::new(), &mut done);
    }
}

#[test]
fn only_the_test_hooks_put_anything_on_window() {
    for (file, _) in module_graph() {
        let text = std::fs::read_to_string(assets_dir().join(&file)).unwrap();
        let assigns: Vec<&str> = text
            .match_indices("window.")
            .filter_map(|(at, _)| {
                let rest = &text[at + "window.".len()..];
                let name = rest
                    .split(|c: char| !(c.is_alphanumeric() || c == '_' || c == '$'))
                    .next()
                    .unwrap_or("");
                let after = rest[name.len()..].trim_start();
                (after.starts_with('=') && !after.starts_with("==")).then_some(name)
            })
            .collect();
        let allowed: &[&str] = if file == "hooks.js" {
            &["__strider"]
        } else {
            &[]
        };
        assert_eq!(assigns, allowed, "{file} puts something on window");
    }
}

#[tokio::test]
async fn the_first_load_with_every_module_is_under_200_kb_and_names_no_other_origin() {
    let s = TestServer::start().await;
    let mut total = 0;
    for name in asset_files() {
        let body = fetch(&s, &format!("/{name}")).await.text().await.unwrap();
        total += body.len();
        let external = external_references(&body);
        assert!(
            external.is_empty(),
            "{name} references another origin: {external:#?}"
        );
    }
    println!("dashboard first load: {total} bytes (every file)");
    assert!(
        total < FIRST_LOAD_BUDGET,
        "first load is {total} bytes, over {FIRST_LOAD_BUDGET}"
    );
    s.stop().await;
}
