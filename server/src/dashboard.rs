//! The commanders' dashboard: every file of `server/assets/` (the page, its ES modules and
//! its stylesheet), embedded in the binary by rust-embed and served at `/<file>`, the page
//! also at `/`. A path that names no file falls through to the API's JSON `404`.
//!
//! The page loads nothing from any other origin (the `Content-Security-Policy` says so to
//! the browser too: module scripts are fetched from this origin, which `script-src 'self'`
//! allows) and talks to the REST API and the live WebSocket of this server only. Every
//! file carries a strong `ETag` (the SHA-256 of its bytes, computed by rust-embed at build
//! time) and `Cache-Control: no-cache`, so a browser revalidates (a `304` without a body)
//! and never runs a stale page after an upgrade.
//!
//! rust-embed's `debug-embed` feature (set in the workspace) embeds the files in debug
//! builds too, so tests and a debug binary serve what a release binary serves, wherever
//! they run. The content type comes from the file's extension in [`content_type`] rather
//! than from rust-embed's `mime-guess` feature, which would link mime_guess's table of
//! some 1,400 extensions (and the `unicase` crate) into the server to name the three kinds
//! of file this folder holds, and still without a charset.

use axum::Router;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use std::borrow::Cow;
use std::future::ready;
use std::sync::Arc;

/// The files of `server/assets/`, embedded at build time.
#[derive(rust_embed::RustEmbed)]
#[folder = "assets/"]
struct Assets;

/// The file served at `/`.
const INDEX: &str = "index.html";

/// What the page may load: itself, and sockets and fetches to this origin.
const CSP: &str = "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'; form-action 'self'";

/// One embedded file, ready to serve.
#[derive(Debug)]
struct Asset {
    body: Cow<'static, [u8]>,
    content_type: &'static str,
    /// The quoted hex SHA-256 of `body`.
    etag: HeaderValue,
}

impl Asset {
    /// The embedded file `name`; `None` if there is none, or its name could not be a route.
    fn load(name: &str) -> Option<Self> {
        if !routable(name) {
            return None;
        }
        let file = Assets::get(name)?;
        let hex: String = file
            .metadata
            .sha256_hash()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        Some(Self {
            body: file.data,
            content_type: content_type(name),
            etag: HeaderValue::from_str(&format!("\"{hex}\"")).ok()?,
        })
    }

    /// The file, or a `304` when `request` already holds this version of it.
    fn serve(&self, request: &HeaderMap) -> Response {
        let common = [
            (header::ETAG, self.etag.clone()),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-cache")),
            (
                header::X_CONTENT_TYPE_OPTIONS,
                HeaderValue::from_static("nosniff"),
            ),
            (
                header::CONTENT_SECURITY_POLICY,
                HeaderValue::from_static(CSP),
            ),
            (
                header::REFERRER_POLICY,
                HeaderValue::from_static("no-referrer"),
            ),
        ];
        let fresh = request
            .get(header::IF_NONE_MATCH)
            .and_then(|v| v.to_str().ok())
            .is_some_and(|v| {
                v.split(',')
                    .any(|t| t.trim().as_bytes() == self.etag.as_bytes())
            });
        if fresh {
            return (StatusCode::NOT_MODIFIED, common).into_response();
        }
        (
            common,
            [(
                header::CONTENT_TYPE,
                HeaderValue::from_static(self.content_type),
            )],
            self.body.clone(),
        )
            .into_response()
    }
}

/// Whether `name` can be a route as it is: letters, digits, `-`, `_`, `.` and `/` only.
fn routable(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.' | '/'))
}

/// The content type of a file of the dashboard, by its extension; a kind the folder does
/// not hold yet is `application/octet-stream` until it is named here.
fn content_type(name: &str) -> &'static str {
    match name.rsplit_once('.').map(|(_, ext)| ext) {
        Some("html") => "text/html; charset=utf-8",
        Some("js") => "text/javascript; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
        _ => "application/octet-stream",
    }
}

/// The dashboard's routes (no state needed): one per embedded file, and the page at `/`.
pub fn router() -> Router {
    let mut router = Router::new();
    for name in Assets::iter() {
        let Some(asset) = Asset::load(&name).map(Arc::new) else {
            continue;
        };
        if name == INDEX {
            let index = Arc::clone(&asset);
            router = router.route("/", get(move |h: HeaderMap| ready(index.serve(&h))));
        }
        router = router.route(
            &format!("/{name}"),
            get(move |h: HeaderMap| ready(asset.serve(&h))),
        );
    }
    router
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_file_of_the_folder_is_embedded_routable_and_of_a_known_type() {
        // the folder is flat: every entry is a file
        let mut on_disk: Vec<String> =
            std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/assets"))
                .expect("the assets folder")
                .map(|e| {
                    e.expect("an entry")
                        .file_name()
                        .into_string()
                        .expect("a UTF-8 name")
                })
                .collect();
        let mut embedded: Vec<String> = Assets::iter().map(String::from).collect();
        on_disk.sort();
        embedded.sort();
        assert_eq!(embedded, on_disk, "embedded is what the folder holds");
        for name in &embedded {
            assert!(routable(name), "{name} cannot be a route");
            assert_ne!(
                content_type(name),
                "application/octet-stream",
                "{name}: name its type in content_type"
            );
            assert!(Asset::load(name).is_some(), "{name} does not load");
        }
        assert!(embedded.iter().any(|n| n == INDEX), "the page is there");
    }

    #[test]
    fn the_etag_is_the_sha256_of_the_bytes_served() {
        use sha2::{Digest, Sha256};
        let asset = Asset::load(INDEX).expect("the page");
        let digest = Sha256::digest(&asset.body);
        let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(asset.etag, format!("\"{hex}\"").as_str());
    }

    #[test]
    fn names_that_are_not_plain_paths_are_refused_as_routes() {
        for bad in ["", "{x}.js", "*rest", "a b.js", "café.js", ":id"] {
            assert!(!routable(bad), "{bad:?}");
        }
        for good in ["app.js", "trail-layer.js", "sub/dir_1.css", "index.html"] {
            assert!(routable(good), "{good:?}");
        }
    }
}
