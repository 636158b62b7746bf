//! The web console: the static files of `console/`, embedded in the binary at build time and
//! served at `/console/`, with `/` redirecting there. It calls only the public REST API, so it needs no
//! route of its own beyond its files, and no API key to load (its pages ask for one when the API does).

use axum::extract::Path;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Redirect, Response};
use axum::routing::get;
use rust_embed::Embed;

use crate::error::ServiceError;

/// The console's files (`console/` in the repository). Embedded in every build profile (`debug-embed`),
/// so the binary that tests run serves exactly what a release serves.
#[derive(Embed)]
#[folder = "console/"]
struct Files;

/// Only this origin's scripts, styles, images and connections; no inline script or style, no plugins,
/// no framing, no `<base>` rewriting.
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'self'; script-src 'self'; style-src 'self'; \
     img-src 'self'; connect-src 'self'; font-src 'self'; object-src 'none'; base-uri 'none'; \
     form-action 'self'; frame-ancestors 'none'";

/// `/`, `/console` and `/console/…`.
pub fn router() -> axum::Router {
    axum::Router::new()
        .route("/", get(|| async { Redirect::permanent("/console/") }))
        .route("/console", get(|| async { Redirect::permanent("/console/") }))
        .route("/console/", get(|h: HeaderMap| async move { file("index.html", &h) }))
        .route(
            "/console/{*path}",
            get(|Path(p): Path<String>, h: HeaderMap| async move { file(&p, &h) }),
        )
}

/// One file, revalidated by its content hash at every use (`no-cache` + `ETag`): the file names carry no
/// version, so a cached copy must never outlive a new build, and a 304 costs one round trip.
fn file(path: &str, headers: &HeaderMap) -> Response {
    let Some(f) = Files::get(path) else {
        return ServiceError::not_found("console file", path.to_string()).into_response();
    };
    let etag = format!("\"{}\"", hex::encode(f.metadata.sha256_hash()));
    let fresh = headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == etag));
    let content_type = match f.metadata.mimetype() {
        m if m.starts_with("text/") || m == "application/json" || m == "image/svg+xml" => {
            format!("{m}; charset=utf-8")
        }
        m => m.to_string(),
    };
    let mut resp = if fresh {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        ([(header::CONTENT_TYPE, content_type)], f.data.into_owned()).into_response()
    };
    let h = resp.headers_mut();
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CONTENT_SECURITY_POLICY),
    );
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    h.insert(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer"));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    if let Ok(v) = HeaderValue::from_str(&etag) {
        h.insert(header::ETAG, v);
    }
    resp
}
