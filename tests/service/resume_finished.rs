//! Resuming the events of a finished job after its last event (an `EventSource` reconnecting with
//! `Last-Event-ID`, `?after=`, a gRPC watch with `after_sequence`) gets the rest, possibly nothing, and
//! then the end of the stream, rather than a stream that stays open forever.

use futures::StreamExt;
use taskplace::api::grpc::pb;
use taskplace::api::grpc::pb::taskplace_client::TaskplaceClient;

use crate::common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn resuming_a_finished_job_after_its_last_event_ends() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    let id = submit_ok(&s.base, &small_job()).await;
    let evs = follow(&s.base, &id).await;
    let last = evs.last().and_then(|e| e.id).expect("events have ids");
    assert!(status_of(evs.last().unwrap()).is_some_and(|s| s != "queued" && s != "running"));

    // read_sse fails the test (GUARD) if the server does not end the stream.
    assert_eq!(read_sse(events(&s.base, &id, Some(last)).await).await, vec![]);
    assert_eq!(
        read_sse(events(&s.base, &id, Some(last - 1)).await).await,
        evs[evs.len() - 1..].to_vec()
    );
    let r = http()
        .get(format!("{}/v1/jobs/{id}/events?after={}", s.base, last + 100))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(read_sse(r).await, vec![]);

    let mut c = TaskplaceClient::connect(s.base.clone()).await.unwrap();
    let mut stream = c
        .watch_job(pb::WatchJobRequest {
            id: id.clone(),
            after_sequence: last,
        })
        .await
        .unwrap()
        .into_inner();
    let rest = tokio::time::timeout(GUARD, async {
        let mut n = 0;
        while let Some(ev) = stream.next().await {
            ev.unwrap();
            n += 1;
        }
        n
    })
    .await
    .expect("the watch ends");
    assert_eq!(rest, 0);
    s.server.shutdown().await.unwrap();
}
