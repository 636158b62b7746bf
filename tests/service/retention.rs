//! Retention: once a job has ended longer ago than `--retention`, its events and k values are deleted and
//! its record kept: `GET` answers as before, and its event stream replays its status only.

use std::time::Duration;

use crate::common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_old_jobs_events_give_way_to_a_short_log_and_its_result_stays() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(&dir.path().join("t.db"));
    cfg.jobs.retention = Some(Duration::from_millis(1));
    let s = start(cfg).await;
    let id = submit_ok(&s.base, &small_job()).await;
    let before = wait_finished(&s.base, &id).await;
    assert_eq!(before["status"], "succeeded", "{before}");

    // Pruning runs every second here; wait (within the guard) until it has reached this job.
    let deadline = tokio::time::Instant::now() + GUARD;
    let log = loop {
        let evs = read_sse(events(&s.base, &id, None).await).await;
        if evs.iter().all(|e| e.event == "status") {
            break evs;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "the job's events were never pruned"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let statuses: Vec<_> = log.iter().map(|e| (e.id, status_of(e))).collect();
    assert_eq!(statuses, [(Some(1), Some("queued")), (Some(2), Some("succeeded"))]);
    assert!(
        log[1].data["reason"]
            .as_str()
            .is_some_and(|r| r.contains("--retention")),
        "{}",
        log[1].data
    );
    // Resuming after the short log's end ends at once.
    assert!(read_sse(events(&s.base, &id, Some(2)).await).await.is_empty());
    // The record and its result are as they were.
    let after = get_job(&s.base, &id).await;
    assert_eq!(after["result"], before["result"]);
    assert_eq!(after["progress"], before["progress"]);
}
