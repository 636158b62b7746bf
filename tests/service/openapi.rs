//! The served OpenAPI document is the one in the repository. Regenerate it with
//! `UPDATE_OPENAPI=1 cargo test openapi`.

use serde_json::Value;

use crate::common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn openapi_document_matches_the_repository() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    let served: Value = http()
        .get(format!("{}/openapi.json", s.base))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("openapi/openapi.json");
    let pretty = serde_json::to_string_pretty(&served).unwrap() + "\n";
    if std::env::var_os("UPDATE_OPENAPI").is_some() {
        std::fs::write(&path, &pretty).unwrap();
    }
    let in_repo = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        in_repo == pretty,
        "openapi/openapi.json differs from the served document; run `UPDATE_OPENAPI=1 cargo test openapi`"
    );
    // Every route of the API is in it.
    for p in [
        "/healthz",
        "/readyz",
        "/metrics",
        "/v1/robots",
        "/v1/robots/{name}",
        "/v1/evaluate",
        "/v1/jobs",
        "/v1/jobs/{id}",
        "/v1/jobs/{id}/events",
    ] {
        assert!(served["paths"].get(p).is_some(), "{p} missing");
    }
    s.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn swagger_ui_is_served_from_the_binary() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    let r = http().get(format!("{}/docs/", s.base)).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let html = r.text().await.unwrap();
    assert!(html.contains("swagger"), "{html}");
    let r = http()
        .get(format!("{}/docs/swagger-ui.css", s.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    s.server.shutdown().await.unwrap();
}
