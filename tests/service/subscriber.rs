//! A subscriber that stops reading: the job must not wait for it, and once it reads again it must get
//! every event, in order, exactly as recorded.

use std::time::Duration;

use futures::StreamExt;
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use crate::common::*;

/// A Cartesian (P-P-P) robot following a vertical path: f1 and f2 are the same at every placement, so
/// f3 is flat, every tunneling phase tunnels at once and each k runs exactly `max_cycles` cycles, each a
/// few evaluations. 101 k × 100 cycles: over ten thousand events in well under a second of computing
/// (5,050 cycles took 0.2 s in the test profile), far more than the live channel (1024) and a follower's
/// buffer (64) hold.
fn chatty_job() -> Value {
    let joint = |theta: f64, alpha: f64| {
        json!({"type": "prismatic", "a": 0.0, "alpha": alpha, "d": 0.0, "theta": theta, "limits": [-1.0, 1.0],
               "mass": 1.0, "com": [0.0, 0.0, 0.0], "inertia": [0.01, 0.01, 0.01, 0.0, 0.0, 0.0]})
    };
    let half_pi = std::f64::consts::FRAC_PI_2;
    json!({
        "robot": {"name": "cartesian", "convention": "standard", "gravity": [0.0, 0.0, -9.81],
                  "home": [0.4, 0.3, 0.3],
                  "joints": [joint(0.0, -half_pi), joint(half_pi, half_pi), joint(0.0, 0.0)]},
        "task": {"points": [[0.0, 0.3, 0.3, 0.3], [1.0, 0.3, 0.3, 0.5], [2.0, 0.3, 0.3, 0.3]], "samples": 9},
        "epsilon": 0.001,
        "k": (0..=100).map(|i| i as f64 / 100.0).collect::<Vec<_>>(),
        "bounds": {"beta": [-0.5, 0.5], "dx": [-0.1, 0.1], "dy": [-0.1, 0.1], "dz": [-0.1, 0.1]},
        // The paper's tunneling (12 start directions): on this flat landscape every phase tunnels, so each
        // k runs its 100 cycles.
        "optimizer": paper_method(json!({"max_cycles": 100, "patience": 1000, "seed": 1}))
    })
}

/// Experiment 3 over 101 values of k: it holds the only running slot until it is cancelled.
fn blocker_job() -> Value {
    let mut v = big_job();
    v["k"] = json!((0..=100).map(|i| i as f64 / 100.0).collect::<Vec<_>>());
    v
}

/// `GET /v1/jobs/{id}/events` on a raw socket with a small receive buffer; the response is not read.
async fn raw_sse(base: &str, id: &str) -> tokio::net::TcpStream {
    let addr: std::net::SocketAddr = base.strip_prefix("http://").unwrap().parse().unwrap();
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let mut s = socket.connect(addr).await.unwrap();
    let req = format!("GET /v1/jobs/{id}/events HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    s.write_all(req.as_bytes()).await.unwrap();
    s
}

/// Read a raw HTTP/1.1 response to its end and return its events.
async fn read_raw_sse(mut s: tokio::net::TcpStream) -> Vec<Sse> {
    let mut bytes = Vec::new();
    tokio::time::timeout(GUARD, s.read_to_end(&mut bytes))
        .await
        .expect("the response ends")
        .unwrap();
    let text = String::from_utf8(bytes).unwrap();
    let (head, mut body) = text.split_once("\r\n\r\n").expect("a header block");
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    assert!(
        head.to_ascii_lowercase().contains("transfer-encoding: chunked"),
        "{head}"
    );
    // De-chunk.
    let mut payload = String::new();
    loop {
        let (size, rest) = body.split_once("\r\n").expect("a chunk size line");
        let size = usize::from_str_radix(size.trim(), 16).expect("a hex chunk size");
        if size == 0 {
            break;
        }
        payload.push_str(&rest[..size]);
        body = rest[size..].strip_prefix("\r\n").expect("CRLF after a chunk");
    }
    payload.split("\n\n").filter_map(parse_block).collect()
}

async fn status(base: &str, id: &str) -> String {
    get_job(base, id).await["status"].as_str().unwrap().to_string()
}

/// Needs the optimiser: three subscribers stall (the library stream, an SSE response held unread, a raw
/// SSE socket with a 4 KiB receive buffer) while a job records over ten thousand events. The job
/// finishes regardless, and then each subscriber gets every event 1..N in order, as the store holds them,
/// ending after the terminal status.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_subscriber_neither_blocks_the_job_nor_loses_events() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    assert_eq!(s.server.jobs().config().max_running, 1);

    // The chatty job waits behind the blocker while the subscribers attach.
    let blocker = submit_ok(&s.base, &blocker_job()).await;
    let id = submit_ok(&s.base, &chatty_job()).await;
    let lib = s
        .server
        .jobs()
        .events(&taskplace::jobs::Caller::Open, &id, 0)
        .await
        .unwrap();
    let held = events(&s.base, &id, None).await;
    let raw = raw_sse(&s.base, &id).await;
    assert_eq!(
        status(&s.base, &id).await,
        "queued",
        "the chatty job must wait behind the blocker"
    );

    let r = http()
        .delete(format!("{}/v1/jobs/{blocker}", s.base))
        .send()
        .await
        .unwrap();
    assert!([200, 202].contains(&r.status().as_u16()), "{r:?}");

    // Nobody reads the three streams; the job runs to its end anyway.
    let wait = async {
        loop {
            match status(&s.base, &id).await.as_str() {
                "queued" | "running" => tokio::time::sleep(Duration::from_millis(20)).await,
                other => return other.to_string(),
            }
        }
    };
    let end = tokio::time::timeout(GUARD, wait)
        .await
        .expect("the job finishes while its subscribers do not read");
    assert_eq!(end, "succeeded");
    assert_eq!(status(&s.base, &blocker).await, "cancelled");

    // What the store holds, read fresh.
    let recorded = follow(&s.base, &id).await;
    let n = recorded.len();
    assert!(n > 10_000, "the job records more events than the channels hold: {n}");
    for (i, e) in recorded.iter().enumerate() {
        assert_eq!(e.id, Some(i as u64 + 1), "sequence numbers 1..N without gaps");
    }
    assert_eq!(status_of(&recorded[n - 1]), Some("succeeded"));
    let statuses: Vec<&str> = recorded.iter().filter_map(status_of).collect();
    assert_eq!(statuses, ["queued", "running", "succeeded"]);
    assert_eq!(recorded.iter().filter(|e| e.event == "iteration").count(), 101 * 100);

    // Now each stalled subscriber reads: everything, in order, then the end.
    let from_lib: Vec<Sse> = tokio::time::timeout(GUARD, lib.collect::<Vec<_>>())
        .await
        .expect("the library stream ends")
        .into_iter()
        .map(|r| {
            let ev = r.expect("no error in the stream");
            Sse {
                id: Some(ev.seq),
                event: ev.kind.as_str().to_string(),
                data: ev.data,
            }
        })
        .collect();
    assert_eq!(from_lib.len(), n);
    assert!(from_lib == recorded, "the library stream differs from the store");
    let from_held = read_sse(held).await;
    assert_eq!(from_held.len(), n);
    assert!(from_held == recorded, "the held SSE response differs from the store");
    let from_raw = read_raw_sse(raw).await;
    assert_eq!(from_raw.len(), n);
    assert!(from_raw == recorded, "the raw SSE stream differs from the store");
    s.server.shutdown().await.unwrap();
}

/// Needs the optimiser: a graceful shutdown completes although a client has stopped reading an SSE
/// response in the middle (its socket buffers full).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_completes_with_a_stalled_sse_connection() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    let id = submit_ok(&s.base, &chatty_job()).await;
    let raw = raw_sse(&s.base, &id).await;
    let wait = async {
        loop {
            match status(&s.base, &id).await.as_str() {
                "queued" | "running" => tokio::time::sleep(Duration::from_millis(20)).await,
                other => return other.to_string(),
            }
        }
    };
    let end = tokio::time::timeout(GUARD, wait).await.expect("the job finishes");
    assert_eq!(end, "succeeded");
    tokio::time::timeout(GUARD, s.server.shutdown())
        .await
        .expect("shutdown completes with a stalled subscriber")
        .unwrap();
    drop(raw);
}
