//! Who may call: API keys over REST and gRPC, per-key ownership, key reloading, event-stream tickets,
//! CORS, idempotent submission and the per-key queue quota.

use std::path::Path;
use std::time::Duration;

use serde_json::Value;
use taskplace::api::grpc::convert;
use taskplace::api::grpc::pb;
use taskplace::api::grpc::pb::taskplace_client::TaskplaceClient;
use taskplace::domain::spec::JobSpec;
use tonic::Code;

use crate::common::*;

const ALICE: &str = "alice-key-0123456789abcdef";
const BOB: &str = "bob-key-fedcba9876543210xyz";

fn write_keys(path: &Path, lines: &str) {
    // Write then rename, as an operator's deployment would, so a reload never sees half a file.
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, lines).unwrap();
    std::fs::rename(&tmp, path).unwrap();
}

/// A server with keys for alice and bob; jobs stay queued (nothing runs) unless `run` is set.
async fn keyed_server(dir: &Path, run: bool) -> TestServer {
    let keys = dir.join("keys");
    write_keys(&keys, &format!("# test keys\nalice {ALICE}\nbob   {BOB}\n"));
    let mut c = config(&dir.join("t.db"));
    c.api_keys_file = Some(keys);
    c.jobs.run_jobs = run;
    c.cors_origins = vec!["https://planner.example.com".into()];
    start(c).await
}

fn req(method: reqwest::Method, url: String, key: Option<&str>) -> reqwest::RequestBuilder {
    let r = http().request(method, url);
    match key {
        Some(k) => r.bearer_auth(k),
        None => r,
    }
}

/// The status of `GET url` with this key, or without one.
async fn get_status(url: String, key: Option<&str>) -> u16 {
    req(reqwest::Method::GET, url, key)
        .send()
        .await
        .unwrap()
        .status()
        .as_u16()
}

/// Poll `GET url` with `key` until it answers `want`: the server has seen a change of the keys file.
async fn wait_status(url: &str, key: &str, want: u16, failure: &str) {
    let deadline = tokio::time::Instant::now() + GUARD;
    while get_status(url.to_string(), Some(key)).await != want {
        assert!(tokio::time::Instant::now() < deadline, "{failure}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

async fn submit_as(base: &str, key: &str, job: &Value) -> reqwest::Response {
    req(reqwest::Method::POST, format!("{base}/v1/jobs"), Some(key))
        .json(job)
        .send()
        .await
        .unwrap()
}

async fn error_code(r: reqwest::Response) -> (u16, String, Option<String>) {
    let status = r.status().as_u16();
    let v: Value = r.json().await.unwrap();
    (
        status,
        v["error"]["code"].as_str().unwrap().to_string(),
        v["error"]["field"].as_str().map(str::to_string),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_a_valid_key_only_the_probes_answer() {
    let dir = tempfile::tempdir().unwrap();
    let s = keyed_server(dir.path(), false).await;
    for path in ["/healthz", "/readyz"] {
        let r = http().get(format!("{}{path}", s.base)).send().await.unwrap();
        assert_eq!(r.status(), 200, "{path}");
    }
    let cases: Vec<(reqwest::Method, &str)> = vec![
        (reqwest::Method::GET, "/v1/robots"),
        (reqwest::Method::GET, "/v1/robots/puma560"),
        (reqwest::Method::GET, "/v1/jobs"),
        (reqwest::Method::POST, "/v1/jobs"),
        (reqwest::Method::POST, "/v1/evaluate"),
        (reqwest::Method::GET, "/v1/jobs/some-id"),
        (reqwest::Method::DELETE, "/v1/jobs/some-id"),
        (reqwest::Method::GET, "/v1/jobs/some-id/events"),
        (reqwest::Method::POST, "/v1/jobs/some-id/events/ticket"),
        (reqwest::Method::GET, "/metrics"),
    ];
    let bad_keys = [None, Some("not-a-key-at-all-000"), Some("")];
    for (method, path) in &cases {
        for key in bad_keys {
            let r = req(method.clone(), format!("{}{path}", s.base), key)
                .json(&small_job())
                .send()
                .await
                .unwrap();
            assert_eq!(
                r.headers().get("www-authenticate").map(|v| v.to_str().unwrap()),
                Some("Bearer realm=\"taskplace\""),
                "{method} {path}"
            );
            let (status, code, _) = error_code(r).await;
            assert_eq!(
                (status, code.as_str()),
                (401, "unauthenticated"),
                "{method} {path} {key:?}"
            );
        }
    }
    // The wrong scheme is refused too, and a valid key opens everything.
    let r = http()
        .get(format!("{}/v1/robots", s.base))
        .header("authorization", format!("Basic {ALICE}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);
    let r = req(reqwest::Method::GET, format!("{}/v1/robots", s.base), Some(ALICE))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let r = req(reqwest::Method::GET, format!("{}/metrics", s.base), Some(BOB))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert!(r.text().await.unwrap().contains("taskplace_auth_failures_total"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn jobs_belong_to_the_key_that_submitted_them() {
    let dir = tempfile::tempdir().unwrap();
    let s = keyed_server(dir.path(), false).await;
    let r = submit_as(&s.base, ALICE, &small_job()).await;
    assert_eq!(r.status(), 202);
    let alice_job = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_string();
    let r = submit_as(&s.base, BOB, &small_job()).await;
    let bob_job = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_string();

    let get = |key: &'static str, method: reqwest::Method, path: String| {
        let base = s.base.clone();
        async move { req(method, format!("{base}{path}"), Some(key)).send().await.unwrap() }
    };
    // Bob cannot see, watch, ticket or cancel Alice's job: it does not exist for him.
    for (method, path) in [
        (reqwest::Method::GET, format!("/v1/jobs/{alice_job}")),
        (reqwest::Method::GET, format!("/v1/jobs/{alice_job}/events")),
        (reqwest::Method::POST, format!("/v1/jobs/{alice_job}/events/ticket")),
        (reqwest::Method::DELETE, format!("/v1/jobs/{alice_job}")),
    ] {
        let (status, code, _) = error_code(get(BOB, method.clone(), path.clone()).await).await;
        assert_eq!((status, code.as_str()), (404, "not_found"), "{method} {path}");
    }
    // Alice's job is untouched by Bob's cancel, and lists show each their own.
    let v: Value = get(ALICE, reqwest::Method::GET, format!("/v1/jobs/{alice_job}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(v["status"], "queued");
    let ids = |v: Value| -> Vec<String> {
        v["jobs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|j| j["id"].as_str().unwrap().to_string())
            .collect()
    };
    let a = ids(get(ALICE, reqwest::Method::GET, "/v1/jobs".into())
        .await
        .json()
        .await
        .unwrap());
    let b = ids(get(BOB, reqwest::Method::GET, "/v1/jobs?status=queued".into())
        .await
        .json()
        .await
        .unwrap());
    assert_eq!(a, vec![alice_job.clone()]);
    assert_eq!(b, vec![bob_job.clone()]);

    // The same over gRPC.
    let mut c = TaskplaceClient::connect(s.base.clone()).await.unwrap();
    let get = |id: &str| pb::GetJobRequest { id: id.into() };
    assert_eq!(
        c.get_job(with_key(get(&alice_job), BOB)).await.unwrap_err().code(),
        Code::NotFound
    );
    assert_eq!(
        c.get_job(with_key(get(&alice_job), ALICE))
            .await
            .unwrap()
            .into_inner()
            .id,
        alice_job
    );
    let list = with_key(pb::ListJobsRequest::default(), BOB);
    let jobs = c.list_jobs(list).await.unwrap().into_inner().jobs;
    assert_eq!(jobs.iter().map(|j| j.id.clone()).collect::<Vec<_>>(), vec![bob_job]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_needs_the_key_in_metadata_and_health_stays_open() {
    let dir = tempfile::tempdir().unwrap();
    let s = keyed_server(dir.path(), false).await;
    let mut c = TaskplaceClient::connect(s.base.clone()).await.unwrap();
    let e = c.list_robots(pb::ListRobotsRequest {}).await.unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated, "{e:?}");
    let r = with_key(pb::ListRobotsRequest {}, "wrong-key-000000000000");
    assert_eq!(c.list_robots(r).await.unwrap_err().code(), Code::Unauthenticated);
    let r = with_key(pb::ListRobotsRequest {}, ALICE);
    assert!(!c.list_robots(r).await.unwrap().into_inner().robots.is_empty());

    let channel = tonic::transport::Channel::from_shared(s.base.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut h = tonic_health::pb::health_client::HealthClient::new(channel);
    let st = h
        .check(tonic_health::pb::HealthCheckRequest { service: String::new() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        st.status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keys_are_rotated_by_rewriting_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let s = keyed_server(dir.path(), false).await;
    let r = submit_as(&s.base, ALICE, &small_job()).await;
    let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_string();
    let new_alice = "alice-rotated-key-55555555";
    write_keys(&dir.path().join("keys"), &format!("alice {new_alice}\nbob {BOB}\n"));
    let url = format!("{}/v1/jobs/{id}", s.base);
    let status = |key: &'static str| get_status(url.clone(), Some(key));
    wait_status(&url, ALICE, 401, "the old key still works").await;
    // The new key speaks for the same owner: Alice's job is hers still.
    assert_eq!(status(new_alice).await, 200);
    assert_eq!(status(BOB).await, 404);
    // A broken file leaves the keys in force.
    write_keys(&dir.path().join("keys"), "this line is not a key\n");
    tokio::time::sleep(Duration::from_secs(3)).await;
    assert_eq!(status(new_alice).await, 200);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_event_stream_ticket_opens_one_jobs_stream_without_a_header() {
    let dir = tempfile::tempdir().unwrap();
    let s = keyed_server(dir.path(), false).await;
    let a = submit_as(&s.base, ALICE, &small_job())
        .await
        .json::<Value>()
        .await
        .unwrap();
    let b = submit_as(&s.base, ALICE, &small_job())
        .await
        .json::<Value>()
        .await
        .unwrap();
    let (a, b) = (a["id"].as_str().unwrap(), b["id"].as_str().unwrap());
    let r = req(
        reqwest::Method::POST,
        format!("{}/v1/jobs/{a}/events/ticket", s.base),
        Some(ALICE),
    )
    .send()
    .await
    .unwrap();
    assert_eq!(r.status(), 201);
    let t: Value = r.json().await.unwrap();
    let url = t["events_url"].as_str().unwrap();
    assert!(url.starts_with(&format!("/v1/jobs/{a}/events?ticket=")), "{url}");
    assert!(!t["ticket"].as_str().unwrap().contains(ALICE));
    assert!(t["expires_at"].is_string());
    // As a browser's EventSource would: no Authorization header.
    let r = http().get(format!("{}{url}", s.base)).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let first = read_sse_until(r, |_| true).await;
    assert_eq!(status_of(&first[0]), Some("queued"));
    // Bound to its job, and only to reading the stream.
    let ticket = t["ticket"].as_str().unwrap();
    for url in [
        format!("/v1/jobs/{b}/events?ticket={ticket}"),
        format!("/v1/jobs/{a}?ticket={ticket}"),
        format!("/v1/jobs/{a}/events?ticket=v1.alice.99999999999.00"),
        format!("/v1/jobs/{a}/events?ticket=garbage"),
    ] {
        let r = http().get(format!("{}{url}", s.base)).send().await.unwrap();
        assert_eq!(r.status(), 401, "{url}");
    }
}

/// Key rotation: alice has two keys; a ticket asked for with the new one keeps opening its
/// stream when the old key's line is removed, and a ticket asked for with the old one stops.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ticket_survives_the_removal_of_another_key_of_its_owner() {
    let dir = tempfile::tempdir().unwrap();
    let s = keyed_server(dir.path(), false).await;
    let alice2 = "alice-second-key-77777777";
    let keys = dir.path().join("keys");
    write_keys(&keys, &format!("alice {ALICE}\nalice {alice2}\nbob {BOB}\n"));
    // Wait for the reload: the second key is accepted.
    let jobs = format!("{}/v1/jobs", s.base);
    wait_status(&jobs, alice2, 200, "the new key is never accepted").await;
    let id = submit_as(&s.base, alice2, &small_job())
        .await
        .json::<Value>()
        .await
        .unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let ticket = |key: &'static str| {
        let url = format!("{}/v1/jobs/{id}/events/ticket", s.base);
        async move {
            let r = req(reqwest::Method::POST, url, Some(key)).send().await.unwrap();
            assert_eq!(r.status(), 201);
            r.json::<Value>().await.unwrap()["events_url"]
                .as_str()
                .unwrap()
                .to_string()
        }
    };
    let (old_url, new_url) = (ticket(ALICE).await, ticket(alice2).await);
    for url in [&old_url, &new_url] {
        assert_eq!(
            get_status(format!("{}{url}", s.base), None).await,
            200,
            "before the rotation"
        );
    }
    // Remove the old key's line; once the reload is seen (the old key is refused) ...
    write_keys(&keys, &format!("alice {alice2}\nbob {BOB}\n"));
    wait_status(&jobs, ALICE, 401, "the old key still works").await;
    // ... the new key's ticket still opens the stream, and the old key's does not.
    let r = http().get(format!("{}{new_url}", s.base)).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let first = read_sse_until(r, |_| true).await;
    assert_eq!(status_of(&first[0]), Some("queued"));
    assert_eq!(get_status(format!("{}{old_url}", s.base), None).await, 401);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cors_answers_allowed_origins_only() {
    let dir = tempfile::tempdir().unwrap();
    let s = keyed_server(dir.path(), false).await;
    let preflight = |origin: &'static str| {
        http()
            .request(reqwest::Method::OPTIONS, format!("{}/v1/jobs", s.base))
            .header("origin", origin)
            .header("access-control-request-method", "POST")
            .header(
                "access-control-request-headers",
                "authorization, content-type, idempotency-key",
            )
            .send()
    };
    let r = preflight("https://planner.example.com").await.unwrap();
    assert!(r.status().is_success(), "{}", r.status());
    let h = r.headers();
    assert_eq!(h["access-control-allow-origin"], "https://planner.example.com");
    let allowed = h["access-control-allow-headers"].to_str().unwrap().to_ascii_lowercase();
    for needed in ["authorization", "content-type", "idempotency-key"] {
        assert!(allowed.contains(needed), "{allowed}");
    }
    let r = preflight("https://evil.example.net").await.unwrap();
    assert!(r.headers().get("access-control-allow-origin").is_none());
    // A real request from the allowed origin exposes the headers a planner reads.
    let r = http()
        .post(format!("{}/v1/jobs", s.base))
        .header("origin", "https://planner.example.com")
        .bearer_auth(ALICE)
        .json(&small_job())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    assert_eq!(
        r.headers()["access-control-allow-origin"],
        "https://planner.example.com"
    );
    let exposed = r.headers()["access-control-expose-headers"]
        .to_str()
        .unwrap()
        .to_ascii_lowercase();
    assert!(
        exposed.contains("location") && exposed.contains("retry-after"),
        "{exposed}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_retried_submission_with_an_idempotency_key_returns_the_same_job() {
    let dir = tempfile::tempdir().unwrap();
    let s = keyed_server(dir.path(), false).await;
    let post = |key: &'static str, idem: &'static str, job: Value| {
        let base = s.base.clone();
        async move {
            req(reqwest::Method::POST, format!("{base}/v1/jobs"), Some(key))
                .header("idempotency-key", idem)
                .json(&job)
                .send()
                .await
                .unwrap()
        }
    };
    let first = post(ALICE, "retry-1", small_job()).await;
    assert_eq!(first.status(), 202);
    let first: Value = first.json().await.unwrap();
    assert_eq!(first["idempotency_key"], "retry-1");
    let again = post(ALICE, "retry-1", small_job()).await;
    assert_eq!(again.status(), 200);
    assert_eq!(again.headers()["idempotent-replayed"], "true");
    assert_eq!(
        again.headers()["location"].to_str().unwrap(),
        format!("/v1/jobs/{}", first["id"].as_str().unwrap())
    );
    let again: Value = again.json().await.unwrap();
    assert_eq!(again["id"], first["id"]);
    // Another document under the same key is a client bug, not a retry.
    let mut other = small_job();
    other["epsilon"] = serde_json::json!(0.002);
    let (status, code, field) = error_code(post(ALICE, "retry-1", other).await).await;
    assert_eq!(
        (status, code.as_str(), field.as_deref()),
        (422, "invalid_input", Some("Idempotency-Key"))
    );
    // Keys are per API key: Bob's "retry-1" is his own job.
    let bob: Value = post(BOB, "retry-1", small_job()).await.json().await.unwrap();
    assert_ne!(bob["id"], first["id"]);
    // Malformed keys.
    for bad in ["has space", ""] {
        let (status, _, field) = error_code(post(ALICE, bad, small_job()).await).await;
        assert_eq!((status, field.as_deref()), (422, Some("Idempotency-Key")), "{bad:?}");
    }
    let long: &'static str = Box::leak("x".repeat(256).into_boxed_str());
    let (status, _, field) = error_code(post(ALICE, long, small_job()).await).await;
    assert_eq!((status, field.as_deref()), (422, Some("Idempotency-Key")));
    // Alice has exactly one job.
    let list: Value = req(reqwest::Method::GET, format!("{}/v1/jobs", s.base), Some(ALICE))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list["jobs"].as_array().unwrap().len(), 1);

    // gRPC: the same key returns the same job.
    let mut c = TaskplaceClient::connect(s.base.clone()).await.unwrap();
    let spec = convert::pb_job_spec(&JobSpec::from_json(&small_job().to_string()).unwrap());
    let submit = |idem: &str| {
        let job = pb::SubmitJobRequest {
            job: Some(spec.clone()),
            idempotency_key: idem.into(),
        };
        with_key(job, ALICE)
    };
    let one = c.submit_job(submit("grpc-1")).await.unwrap();
    assert!(one.metadata().get("idempotent-replayed").is_none());
    let two = c.submit_job(submit("grpc-1")).await.unwrap();
    assert_eq!(two.metadata().get("idempotent-replayed").unwrap(), "true");
    assert_eq!(one.into_inner().id, two.into_inner().id);
    let e = c.submit_job(submit("bad key")).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert_eq!(e.metadata().get("taskplace-field").unwrap(), "idempotency_key");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_key_cannot_fill_the_queue() {
    let dir = tempfile::tempdir().unwrap();
    let keys = dir.path().join("keys");
    write_keys(&keys, &format!("alice {ALICE}\nbob {BOB}\n"));
    let mut c = config(&dir.path().join("t.db"));
    c.api_keys_file = Some(keys);
    c.jobs.run_jobs = false;
    c.jobs.limits.max_queued_per_key = Some(2);
    let s = start(c).await;
    for _ in 0..2 {
        assert_eq!(submit_as(&s.base, ALICE, &small_job()).await.status(), 202);
    }
    let r = submit_as(&s.base, ALICE, &small_job()).await;
    assert_eq!(r.headers()["retry-after"], "7");
    let (status, code, _) = error_code(r).await;
    assert_eq!((status, code.as_str()), (429, "quota_exceeded"));
    assert_eq!(submit_as(&s.base, BOB, &small_job()).await.status(), 202);
}

/// Without a keys file, no key is asked for and every caller sees every job (one tenant).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_keys_the_server_is_open() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("t.db"));
    c.jobs.run_jobs = false;
    let s = start(c).await;
    let id = submit_ok(&s.base, &small_job()).await;
    let r = http()
        .get(format!("{}/v1/jobs/{id}", s.base))
        .bearer_auth("anything-at-all-0000")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let t: Value = http()
        .post(format!("{}/v1/jobs/{id}/events/ticket", s.base))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let r = http()
        .get(format!("{}{}", s.base, t["events_url"].as_str().unwrap()))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
}

/// A keys file that does not parse stops the start, naming the line but not the key.
#[tokio::test]
async fn a_bad_keys_file_is_a_start_up_error() {
    let dir = tempfile::tempdir().unwrap();
    let keys = dir.path().join("keys");
    write_keys(&keys, "alice 0123456789abcdef0000\nbob tooshort\n");
    let mut c = config(&dir.path().join("t.db"));
    c.api_keys_file = Some(keys);
    let e = taskplace::server::Server::bind(c)
        .await
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("line 2"), "{e}");
    assert!(!e.contains("tooshort") && !e.contains("0123456789abcdef0000"), "{e}");
}
