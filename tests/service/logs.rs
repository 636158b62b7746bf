//! The real binary's log: the access log names the key, never the key itself nor a ticket.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::Value;
use taskplace::api::grpc::pb;
use taskplace::api::grpc::pb::taskplace_client::TaskplaceClient;

use crate::common::*;

const KEY: &str = "s3cret-alice-key-9f8e7d6c5b4a";
const WRONG: &str = "wrong-key-that-is-long-enough-1234";

struct Running {
    child: Child,
    log: Arc<Mutex<String>>,
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Start `taskplace serve` on a free port; returns it with its base URL (read from its own log).
fn serve(args: &[&str]) -> (Running, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_taskplace"))
        .arg("serve")
        .args(["--addr", "127.0.0.1:0"])
        .args(args)
        .env("TASKPLACE_LOG", "info,taskplace=debug")
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let log = Arc::new(Mutex::new(String::new()));
    let (tx, rx) = std::sync::mpsc::channel();
    let sink = log.clone();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Some(addr) = line.strip_prefix("taskplace listening on ") {
                let _ = tx.send(addr.to_string());
            }
            let mut l = sink.lock().unwrap();
            l.push_str(&line);
            l.push('\n');
        }
    });
    let base = rx.recv_timeout(GUARD).expect("the server starts");
    (Running { child, log }, base)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keys_and_tickets_never_reach_the_log() {
    let dir = tempfile::tempdir().unwrap();
    let keys = dir.path().join("keys");
    std::fs::write(&keys, format!("alice {KEY}\n")).unwrap();
    let db = format!("sqlite://{}", dir.path().join("t.db").display());
    let (mut server, base) = serve(&["--database-url", &db, "--api-keys-file", keys.to_str().unwrap()]);

    let c = http();
    assert_eq!(
        c.get(format!("{base}/v1/robots"))
            .bearer_auth(KEY)
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    assert_eq!(
        c.get(format!("{base}/v1/robots"))
            .bearer_auth(WRONG)
            .send()
            .await
            .unwrap()
            .status(),
        401
    );
    let r = c
        .post(format!("{base}/v1/jobs"))
        .bearer_auth(KEY)
        .json(&small_job())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_string();
    let t: Value = c
        .post(format!("{base}/v1/jobs/{id}/events/ticket"))
        .bearer_auth(KEY)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let ticket = t["ticket"].as_str().unwrap().to_string();
    let r = c
        .get(format!("{base}{}", t["events_url"].as_str().unwrap()))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    read_sse(r).await;
    let mut g = TaskplaceClient::connect(base.clone()).await.unwrap();
    g.get_job(with_key(pb::GetJobRequest { id: id.clone() }, KEY))
        .await
        .unwrap();

    // A graceful stop flushes the log.
    let pid = server.child.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    let deadline = std::time::Instant::now() + GUARD;
    while server.child.try_wait().unwrap().is_none() {
        assert!(std::time::Instant::now() < deadline, "the server did not stop");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(200));
    let log = server.log.lock().unwrap().clone();
    let mac = ticket.rsplit('.').next().unwrap();
    for secret in [KEY, WRONG, mac, "ticket="] {
        assert!(!log.contains(secret), "the log contains `{secret}`:\n{log}");
    }
    // The access log is there, with the key's name.
    let access: Vec<&str> = log.lines().filter(|l| l.contains("taskplace::access")).collect();
    assert!(
        access
            .iter()
            .any(|l| l.contains("key=alice") && l.contains("/v1/robots")),
        "{log}"
    );
    assert!(access.iter().any(|l| l.contains("status=401")), "{log}");
    assert!(
        access.iter().any(|l| l.contains(&format!("/v1/jobs/{id}/events"))),
        "{log}"
    );
}
