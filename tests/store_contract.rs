//! One contract for both stores: every test body below runs on a temporary SQLite file and on a fresh
//! Postgres database (`tests/support/pg.rs`), through the public `Store` trait only, so the two
//! implementations cannot drift apart. Where a test needs two replicas, it opens a second store on the
//! same database (for SQLite, a second process would do the same).

#[path = "support/mimic.rs"]
mod mimic;
#[path = "support/pg.rs"]
mod pg;

use std::collections::{BTreeSet, HashSet};
use std::sync::Arc;
use std::time::Duration;

use libtest_mimic::{Arguments, Trial};
use mimic::run;
use serde_json::json;
use taskplace::store::model::{
    EventKind, JobFailure, JobProgress, JobStatus, NewEvent, Outcome, StatusChange, StoredEvent,
};
use taskplace::store::{
    CancelOutcome, Inserted, JobFilter, Lease, NewJob, NewStudy, Opened, QueueCaps, RunState, Signal, Store,
    StoreError, StudyInserted, UnitEnd, UnitOutcome,
};

/// A bound on any single wait, so that a bug fails instead of hanging.
const GUARD: Duration = Duration::from_secs(60);
const ROOMY: QueueCaps = QueueCaps {
    total: 1000,
    per_owner: 1000,
};
const TTL: Duration = Duration::from_secs(30);

/// A job's reference document as its holder stores it with the opening (the store keeps it as given).
fn reference(n: u32) -> serde_json::Value {
    json!({"reference": {"f1": n, "f2": 1.5}, "made_by": "a test"})
}

enum Db {
    Sqlite(tempfile::TempDir),
    Postgres(pg::PgDb),
}

struct Backend {
    db: Db,
    store: Arc<dyn Store>,
}

impl Backend {
    fn url(db: &Db) -> String {
        match db {
            Db::Sqlite(dir) => format!("sqlite://{}", dir.path().join("t.db").display()),
            Db::Postgres(p) => p.url.clone(),
        }
    }

    async fn with(db: Db) -> Backend {
        let store = taskplace::store::connect(&Self::url(&db), Default::default())
            .await
            .expect("the store opens");
        Backend { db, store }
    }

    async fn sqlite() -> Backend {
        Self::with(Db::Sqlite(tempfile::tempdir().unwrap())).await
    }

    async fn postgres() -> Backend {
        Self::with(Db::Postgres(pg::PgDb::create().await)).await
    }

    /// Another store on the same database: a second replica.
    async fn open(&self) -> Arc<dyn Store> {
        taskplace::store::connect(&Self::url(&self.db), Default::default())
            .await
            .expect("a second store opens")
    }
}

/// Each body runs as `NAME::sqlite` and `NAME::postgres` (the latter reported as ignored where Postgres
/// does not answer, outside CI: `pg::ignored`).
macro_rules! contract {
    ($($name:ident),* $(,)?) => {
        fn contract_trials(ignore_postgres: bool) -> Vec<Trial> {
            vec![$(
                Trial::test(concat!(stringify!($name), "::sqlite"), || {
                    run(async { $name(&Backend::sqlite().await).await })
                }),
                Trial::test(concat!(stringify!($name), "::postgres"), || {
                    run(async { $name(&Backend::postgres().await).await })
                })
                .with_ignored_flag(ignore_postgres),
            )*]
        }
    };
}

contract!(
    insert_get_list_and_events,
    idempotency_keys_and_caps,
    concurrent_inserts_hold_caps_and_keys,
    claims_are_fifo_and_exclusive,
    writes_are_fenced_by_the_lease,
    expired_leases_are_requeued_then_abandoned,
    cancellation,
    events_page_in_order,
    a_retried_batch_is_recorded_once,
    k_values_are_claimed_leased_and_ended_like_jobs,
    the_holder_claims_its_share_as_it_opens_the_k_values,
    pruning_deletes_the_events_and_k_values_of_jobs_ended_before_a_time,
    expired_k_values_are_requeued_then_abandon_their_job,
    studies_insert_with_their_jobs_or_not_at_all,
    the_reference_is_stored_with_the_first_opening,
    a_k_is_recorded_done_once,
    a_job_cancelled_while_queued_again_keeps_its_ended_k_values,
    a_k_values_end_claims_the_jobs_next_k_for_the_same_replica,
);

fn new_job(id: &str, owner: &str, key: Option<&str>) -> NewJob {
    NewJob {
        id: id.to_string(),
        spec: json!({"robot": "scara", "id": id, "nested": {"b": 1, "a": [0.1, 1e-300]}}),
        k_total: 3,
        created_at: taskplace::store::model::now_rfc3339(),
        owner: owner.to_string(),
        idempotency_key: key.map(str::to_string),
    }
}

async fn insert(store: &dyn Store, id: &str) -> StoredEvent {
    match store.insert_job(&new_job(id, "", None), ROOMY).await.unwrap() {
        Inserted::New(rec, ev) => {
            assert_eq!((rec.id.as_str(), rec.status, rec.attempts), (id, JobStatus::Queued, 0));
            ev
        }
        other => panic!("{other:?}"),
    }
}

fn iteration(i: u64) -> NewEvent {
    NewEvent {
        kind: EventKind::Iteration,
        data: json!({"k_index": 0, "cycle": i, "f4": 1.0 / (i as f64 + 3.0)}),
    }
}

fn k_done(k: u32, by: &str) -> NewEvent {
    NewEvent {
        kind: EventKind::KDone,
        data: json!({"k_index": k, "by": by}),
    }
}

fn progress(k_done: u32) -> JobProgress {
    JobProgress {
        k_total: 3,
        k_done,
        ..Default::default()
    }
}

async fn all_events(store: &dyn Store, id: &str) -> Vec<StoredEvent> {
    store.events_after(id, 0, 100_000).await.unwrap()
}

fn statuses(evs: &[StoredEvent]) -> Vec<JobStatus> {
    evs.iter().filter_map(StoredEvent::status).collect()
}

fn assert_gap_free(evs: &[StoredEvent]) {
    let seqs: Vec<u64> = evs.iter().map(|e| e.seq).collect();
    assert_eq!(
        seqs,
        (1..=evs.len() as u64).collect::<Vec<_>>(),
        "sequence numbers 1..N"
    );
}

async fn insert_get_list_and_events(b: &Backend) {
    let s = &*b.store;
    for id in ["a", "b", "c"] {
        let ev = insert(s, id).await;
        assert_eq!((ev.seq, ev.status()), (1, Some(JobStatus::Queued)));
    }
    let a = s.get_job("a").await.unwrap().unwrap();
    // The document comes back exactly (key order and numbers included).
    assert_eq!(a.spec.to_string(), new_job("a", "", None).spec.to_string());
    assert_eq!(a.progress, progress(0));
    // A row says which shape of documents it holds.
    assert_eq!(a.schema_version, taskplace::store::model::SCHEMA_VERSION);
    assert!(s.get_job("nope").await.unwrap().is_none());
    let list = s
        .list_jobs(&JobFilter {
            limit: 10,
            ..Default::default()
        })
        .await
        .unwrap();
    assert_eq!(list.iter().map(|j| j.id.as_str()).collect::<Vec<_>>(), ["c", "b", "a"]);
    let page = s
        .list_jobs(&JobFilter {
            limit: 10,
            before_seq: Some(list[1].seq),
            ..Default::default()
        })
        .await
        .unwrap();
    assert_eq!(page.iter().map(|j| j.id.as_str()).collect::<Vec<_>>(), ["a"]);
    let none = s
        .list_jobs(&JobFilter {
            limit: 10,
            status: Some(JobStatus::Running),
            ..Default::default()
        })
        .await
        .unwrap();
    assert!(none.is_empty());
    let counts = s.counts().await.unwrap();
    assert_eq!((counts.queued, counts.running), (3, 0));
    s.ping().await.unwrap();
}

async fn idempotency_keys_and_caps(b: &Backend) {
    let s = &*b.store;
    let first = match s.insert_job(&new_job("k1", "alice", Some("key")), ROOMY).await.unwrap() {
        Inserted::New(rec, _) => rec,
        other => panic!("{other:?}"),
    };
    match s.insert_job(&new_job("k2", "alice", Some("key")), ROOMY).await.unwrap() {
        Inserted::Existing(rec) => assert_eq!(rec, first),
        other => panic!("{other:?}"),
    }
    // Keys are per owner.
    assert!(matches!(
        s.insert_job(&new_job("k3", "bob", Some("key")), ROOMY).await.unwrap(),
        Inserted::New(..)
    ));
    // Two jobs queued (alice's and bob's): alice is at her cap of one, the queue has one place left.
    let caps = QueueCaps { total: 3, per_owner: 1 };
    assert!(matches!(
        s.insert_job(&new_job("k4", "alice", None), caps).await.unwrap(),
        Inserted::OwnerQueueFull
    ));
    assert!(matches!(
        s.insert_job(&new_job("k5", "carol", None), caps).await.unwrap(),
        Inserted::New(..)
    ));
    assert!(matches!(
        s.insert_job(&new_job("k6", "dave", None), caps).await.unwrap(),
        Inserted::QueueFull
    ));
    let owned = s
        .list_jobs(&JobFilter {
            owner: Some("alice".into()),
            limit: 10,
            ..Default::default()
        })
        .await
        .unwrap();
    assert_eq!(owned.iter().map(|j| j.id.as_str()).collect::<Vec<_>>(), ["k1"]);
}

/// Two replicas submitting at once: an owner's cap admits exactly its number, the queue's capacity admits
/// at least its number and never more than one more per submission in flight, and one idempotency key
/// makes one job.
async fn concurrent_inserts_hold_caps_and_keys(b: &Backend) {
    let stores = [b.store.clone(), b.open().await];
    let burst = |prefix: &'static str, owner: &'static str, caps: QueueCaps| {
        let tasks: Vec<_> = (0..24)
            .map(|i| {
                let s = stores[i % 2].clone();
                tokio::spawn(async move {
                    s.insert_job(&new_job(&format!("{prefix}{i}"), owner, None), caps)
                        .await
                        .unwrap()
                })
            })
            .collect();
        async move {
            let mut new = 0;
            for t in tasks {
                match tokio::time::timeout(GUARD, t).await.unwrap().unwrap() {
                    Inserted::New(..) => new += 1,
                    Inserted::QueueFull | Inserted::OwnerQueueFull => {}
                    other => panic!("{other:?}"),
                }
            }
            new
        }
    };
    let per_owner = QueueCaps {
        total: 1000,
        per_owner: 10,
    };
    assert_eq!(burst("o", "olga", per_owner).await, 10);
    let total = QueueCaps {
        total: 20,
        per_owner: u64::MAX,
    };
    // 10 queued already: the capacity has 10 places left.
    let new = burst("c", "", total).await;
    assert!((10..=24).contains(&new), "{new} of 24 admitted");
    // Once the burst is in, the capacity holds exactly.
    assert!(matches!(
        b.store.insert_job(&new_job("late", "", None), total).await.unwrap(),
        Inserted::QueueFull
    ));

    let tasks: Vec<_> = (0..8)
        .map(|i| {
            let s = stores[i % 2].clone();
            tokio::spawn(async move {
                s.insert_job(&new_job(&format!("idem{i}"), "erin", Some("same")), ROOMY)
                    .await
                    .unwrap()
            })
        })
        .collect();
    let mut ids = HashSet::new();
    let mut created = 0;
    for t in tasks {
        match tokio::time::timeout(GUARD, t).await.unwrap().unwrap() {
            Inserted::New(rec, _) => {
                created += 1;
                ids.insert(rec.id);
            }
            Inserted::Existing(rec) => {
                ids.insert(rec.id);
            }
            other => panic!("{other:?}"),
        }
    }
    assert_eq!((created, ids.len()), (1, 1), "{ids:?}");
}

/// The oldest queued job is claimed first; claimers on two replicas never take one job twice.
async fn claims_are_fifo_and_exclusive(b: &Backend) {
    let s = &*b.store;
    assert!(s.claim_next("r0", TTL).await.unwrap().is_none());
    insert(s, "old").await;
    insert(s, "new").await;
    let c = s.claim_next("r0", TTL).await.unwrap().unwrap();
    assert_eq!(
        (c.job.id.as_str(), c.job.status, c.job.attempts),
        ("old", JobStatus::Running, 1)
    );
    assert_eq!(
        c.lease,
        Lease {
            job_id: "old".into(),
            replica: "r0".into(),
            attempt: 1,
            unit: None,
        }
    );
    assert_eq!((c.event.seq, c.event.status()), (2, Some(JobStatus::Running)));
    assert_eq!(s.claim_next("r0", TTL).await.unwrap().unwrap().job.id, "new");

    for i in 0..16 {
        insert(s, &format!("q{i}")).await;
    }
    let stores = [b.store.clone(), b.open().await];
    let claimers: Vec<_> = (0..6)
        .map(|i| {
            let s = stores[i % 2].clone();
            tokio::spawn(async move {
                let mut mine = Vec::new();
                while let Some(c) = s.claim_next(&format!("r{i}"), TTL).await.unwrap() {
                    mine.push(c.job.id);
                }
                mine
            })
        })
        .collect();
    let mut all = Vec::new();
    for c in claimers {
        all.extend(tokio::time::timeout(GUARD, c).await.unwrap().unwrap());
    }
    let distinct: BTreeSet<_> = all.iter().cloned().collect();
    assert_eq!(all.len(), 16, "{all:?}");
    assert_eq!(distinct.len(), 16, "a job claimed twice: {all:?}");
    assert_eq!(s.counts().await.unwrap().running, 18);
}

/// Progress, the end and a requeue are recorded only while the caller holds the lease.
async fn writes_are_fenced_by_the_lease(b: &Backend) {
    let s = &*b.store;
    insert(s, "f").await;
    let lease = s.claim_next("r1", TTL).await.unwrap().unwrap().lease;
    let stored = s
        .append_events(&lease, "b1", &[iteration(0), iteration(1)], &progress(0))
        .await
        .unwrap()
        .expect("the holder records");
    assert_eq!(stored.iter().map(|e| e.seq).collect::<Vec<_>>(), [3, 4]);
    assert!(s.renew(&lease, TTL).await.unwrap());

    for stale in [
        Lease {
            attempt: 2,
            ..lease.clone()
        },
        Lease {
            replica: "r2".into(),
            ..lease.clone()
        },
    ] {
        assert!(
            s.append_events(&stale, "b2", &[iteration(9)], &progress(3))
                .await
                .unwrap()
                .is_none()
        );
        assert!(!s.renew(&stale, TTL).await.unwrap());
        assert!(s.finish(&stale, &Outcome::Cancelled).await.unwrap().is_none());
        let change = StatusChange::new(JobStatus::Queued);
        assert!(s.requeue(&stale, &change).await.unwrap().is_none());
    }
    let job = s.get_job("f").await.unwrap().unwrap();
    assert_eq!((job.status, job.progress.k_done), (JobStatus::Running, 0));

    let end = s
        .finish(&lease, &Outcome::Succeeded(json!({"best": 1})))
        .await
        .unwrap()
        .expect("the holder finishes");
    assert_eq!(end.status(), Some(JobStatus::Succeeded));
    // Finished: the lease holds nothing any more.
    assert!(
        s.append_events(&lease, "b3", &[iteration(2)], &progress(3))
            .await
            .unwrap()
            .is_none()
    );
    assert!(!s.renew(&lease, TTL).await.unwrap());
    let job = s.get_job("f").await.unwrap().unwrap();
    assert_eq!(job.result, Some(json!({"best": 1})));
    let evs = all_events(s, "f").await;
    assert_gap_free(&evs);
    assert_eq!(
        statuses(&evs),
        [JobStatus::Queued, JobStatus::Running, JobStatus::Succeeded]
    );
    // Graceful requeue by the holder.
    insert(s, "g").await;
    let lease = s.claim_next("r1", TTL).await.unwrap().unwrap().lease;
    let change = StatusChange::new(JobStatus::Queued).with_reason("stopping");
    assert!(s.requeue(&lease, &change).await.unwrap().is_some());
    assert_eq!(s.get_job("g").await.unwrap().unwrap().status, JobStatus::Queued);
}

/// A lapsed lease is taken back (with a `status` event naming its replica); the old holder's writes are
/// refused; past `max_attempts` the job fails `abandoned`. A live lease is left alone.
async fn expired_leases_are_requeued_then_abandoned(b: &Backend) {
    let s = &*b.store;
    let short = Duration::from_millis(50);
    insert(s, "live").await;
    s.claim_next("alive", TTL).await.unwrap().unwrap();
    insert(s, "x").await;
    let first = s.claim_next("dies", short).await.unwrap().unwrap().lease;
    s.append_events(&first, "b4", &[iteration(0)], &progress(0))
        .await
        .unwrap()
        .unwrap();
    tokio::time::sleep(short * 4).await;

    let reaped = b.open().await.reap_expired(2).await.unwrap();
    assert_eq!(reaped.len(), 1, "only the lapsed lease: {reaped:?}");
    assert_eq!(
        (reaped[0].job_id.as_str(), reaped[0].status()),
        ("x", Some(JobStatus::Queued))
    );
    assert!(
        reaped[0].data["reason"].as_str().unwrap().contains("`dies`"),
        "{reaped:?}"
    );
    assert!(
        s.append_events(&first, "b5", &[iteration(1)], &progress(1))
            .await
            .unwrap()
            .is_none()
    );
    assert!(s.finish(&first, &Outcome::Cancelled).await.unwrap().is_none());
    assert_eq!(s.get_job("live").await.unwrap().unwrap().status, JobStatus::Running);

    let second = s.claim_next("dies-again", short).await.unwrap().unwrap();
    assert_eq!((second.job.id.as_str(), second.lease.attempt), ("x", 2));
    tokio::time::sleep(short * 4).await;
    let reaped = s.reap_expired(2).await.unwrap();
    assert_eq!(reaped.len(), 1);
    assert_eq!(reaped[0].status(), Some(JobStatus::Failed));
    let job = s.get_job("x").await.unwrap().unwrap();
    assert_eq!((job.status, job.attempts), (JobStatus::Failed, 2));
    assert_eq!(job.error.unwrap().code, "abandoned");
    let evs = all_events(s, "x").await;
    assert_gap_free(&evs);
    use JobStatus::*;
    assert_eq!(statuses(&evs), [Queued, Running, Queued, Running, Failed]);
    assert!(s.reap_expired(2).await.unwrap().is_empty());
}

async fn cancellation(b: &Backend) {
    let s = &*b.store;
    assert!(matches!(s.cancel("none").await.unwrap(), CancelOutcome::NotFound));
    insert(s, "q").await;
    match s.cancel("q").await.unwrap() {
        CancelOutcome::CancelledQueued(rec, ev) => {
            assert_eq!(rec.status, JobStatus::Cancelled);
            assert_eq!((ev.seq, ev.status()), (2, Some(JobStatus::Cancelled)));
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        s.cancel("q").await.unwrap(),
        CancelOutcome::AlreadyFinished(_)
    ));
    assert!(
        s.claim_next("r", TTL).await.unwrap().is_none(),
        "a cancelled job is not claimed"
    );

    insert(s, "run").await;
    let short = Duration::from_millis(50);
    s.claim_next("r", short).await.unwrap().unwrap();
    let state = |c| {
        Some(RunState {
            status: JobStatus::Running,
            cancel_requested: c,
        })
    };
    assert_eq!(s.run_state("run").await.unwrap(), state(false));
    assert_eq!(s.run_state("none").await.unwrap(), None);
    // Requested through another replica.
    assert!(matches!(
        b.open().await.cancel("run").await.unwrap(),
        CancelOutcome::Requested(_)
    ));
    assert_eq!(s.run_state("run").await.unwrap(), state(true));
    // Its holder died before it stopped: the reaper ends it as cancelled instead of running it again.
    tokio::time::sleep(short * 4).await;
    let reaped = s.reap_expired(3).await.unwrap();
    assert_eq!(reaped.len(), 1);
    assert_eq!(reaped[0].status(), Some(JobStatus::Cancelled));
    assert_eq!(s.get_job("run").await.unwrap().unwrap().status, JobStatus::Cancelled);
    assert_eq!(
        s.run_state("run").await.unwrap().map(|r| r.status),
        Some(JobStatus::Cancelled)
    );
}

async fn events_page_in_order(b: &Backend) {
    let s = &*b.store;
    insert(s, "p").await;
    let lease = s.claim_next("r", TTL).await.unwrap().unwrap().lease;
    for batch in 0..5u64 {
        let evs: Vec<NewEvent> = (0..250).map(|i| iteration(batch * 250 + i)).collect();
        s.append_events(&lease, &format!("page{batch}"), &evs, &progress(0))
            .await
            .unwrap()
            .unwrap();
    }
    let mut after = 0;
    let mut all = Vec::new();
    loop {
        let page = s.events_after("p", after, 400).await.unwrap();
        if page.is_empty() {
            break;
        }
        assert!(page.len() <= 400);
        after = page.last().unwrap().seq;
        all.extend(page);
    }
    assert_eq!(all.len(), 1252);
    assert_gap_free(&all);
    assert_eq!(all[2].data["cycle"], 0);
    assert_eq!(all[1251].data["cycle"], 1249);
}

/// A commit whose answer was lost (the connection died after the commit) is retried with the same batch
/// id, possibly through another replica's connections: the store returns what it recorded the first time
/// and records nothing twice. A batch id reused for other events is refused.
async fn a_retried_batch_is_recorded_once(b: &Backend) {
    let s = &*b.store;
    insert(s, "r").await;
    let lease = s.claim_next("r1", TTL).await.unwrap().unwrap().lease;
    let first = s
        .append_events(&lease, "one", &[iteration(0), iteration(1)], &progress(0))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(first.iter().map(|e| e.seq).collect::<Vec<_>>(), [3, 4]);
    for store in [b.store.clone(), b.open().await] {
        let again = store
            .append_events(&lease, "one", &[iteration(0), iteration(1)], &progress(1))
            .await
            .unwrap()
            .expect("the holder still holds the lease");
        assert_eq!(again, first);
    }
    let next = s
        .append_events(&lease, "two", &[iteration(2)], &progress(1))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(next[0].seq, 5);
    // The same id with other events: a caller's bug, never silently merged.
    for other in [vec![iteration(0)], vec![iteration(0), iteration(9)]] {
        match s.append_events(&lease, "one", &other, &progress(1)).await {
            Err(StoreError::Corrupt(m)) => assert!(m.contains("`one`"), "{m}"),
            r => panic!("{r:?}"),
        }
    }
    let evs = all_events(s, "r").await;
    assert_gap_free(&evs);
    let cycles: Vec<_> = evs
        .iter()
        .filter(|e| e.kind == EventKind::Iteration)
        .map(|e| e.data["cycle"].clone())
        .collect();
    assert_eq!(cycles, [json!(0), json!(1), json!(2)]);
    // The retry's progress is the one kept.
    assert_eq!(s.get_job("r").await.unwrap().unwrap().progress.k_done, 1);
}

/// The holder's opening stores the job's reference, which every replica's claim of a k value carries;
/// a later opening (a later holder) keeps the first.
async fn the_reference_is_stored_with_the_first_opening(b: &Backend) {
    let s = &*b.store;
    insert(s, "r").await;
    assert_eq!(s.get_job("r").await.unwrap().unwrap().reference, None);
    let job = s.claim_next("r0", TTL).await.unwrap().unwrap().lease;
    s.open_units(&job, 2, 0, TTL, &reference(1)).await.unwrap().unwrap();
    assert_eq!(s.get_job("r").await.unwrap().unwrap().reference, Some(reference(1)));
    let claimed = b.open().await.claim_unit("r1", TTL, 5).await.unwrap().unwrap();
    assert_eq!(claimed.job.reference, Some(reference(1)));
    s.open_units(&job, 2, 0, TTL, &reference(2)).await.unwrap().unwrap();
    assert_eq!(s.get_job("r").await.unwrap().unwrap().reference, Some(reference(1)));
}

/// A job's log holds one `k_done` per k, the first to reach the store: a k's own end and its holder's
/// report of it as interrupted (a cancel racing the k's end) are never both recorded, in either order,
/// and a retried batch that lost one is still found recorded.
async fn a_k_is_recorded_done_once(b: &Backend) {
    let s = &*b.store;
    insert(s, "once").await;
    let job = s.claim_next("r0", TTL).await.unwrap().unwrap().lease;
    let opened = s.open_units(&job, 3, 3, TTL, &reference(0)).await.unwrap().unwrap();
    let (k0, k1) = (&opened.claimed[0], &opened.claimed[1]);
    let own = s
        .append_events(k0, "k0", &[k_done(0, "k")], &progress(1))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(own.len(), 1);
    // The holder reports k 0 (already done: left out), k 1 and k 2 as interrupted, and k 1 twice.
    let batch = [
        k_done(0, "holder"),
        k_done(1, "holder"),
        k_done(1, "holder"),
        k_done(2, "holder"),
    ];
    let stored = s
        .append_events(&job, "cut", &batch, &progress(1))
        .await
        .unwrap()
        .unwrap();
    let ks: Vec<_> = stored.iter().map(|e| e.data["k_index"].clone()).collect();
    assert_eq!(ks, [json!(1), json!(2)]);
    assert_eq!(
        s.append_events(&job, "cut", &batch, &progress(1))
            .await
            .unwrap()
            .unwrap(),
        stored,
        "a retry finds the batch recorded"
    );
    // k 1's own end, after the holder's report: left out.
    assert_eq!(
        s.append_events(k1, "k1", &[k_done(1, "k")], &progress(1))
            .await
            .unwrap(),
        Some(vec![])
    );
    let evs = all_events(s, "once").await;
    assert_gap_free(&evs);
    let ends: Vec<_> = evs
        .iter()
        .filter(|e| e.kind == EventKind::KDone)
        .map(|e| (e.data["k_index"].clone(), e.data["by"].clone()))
        .collect();
    assert_eq!(
        ends,
        [
            (json!(0), json!("k")),
            (json!(1), json!("holder")),
            (json!(2), json!("holder"))
        ]
    );
}

/// A job queued again (its holder's lease lapsed) and then cancelled keeps the k values that had ended:
/// their ends stay in its log, and its record and its `cancelled` status say how many.
async fn a_job_cancelled_while_queued_again_keeps_its_ended_k_values(b: &Backend) {
    let s = &*b.store;
    let short = Duration::from_millis(50);
    insert(s, "again").await;
    let job = s.claim_next("dies", short).await.unwrap().unwrap().lease;
    let opened = s.open_units(&job, 3, 0, TTL, &reference(0)).await.unwrap().unwrap();
    assert!(opened.claimed.is_empty());
    let other = b.open().await;
    for _ in 0..2 {
        let k = claim_k(&*other, "r1", TTL, 5).await.unwrap();
        let (i, batch) = (k.unit.unwrap(), format!("end{:?}", k.unit));
        other
            .append_events(&k, &batch, &[k_done(i, "k")], &progress(0))
            .await
            .unwrap()
            .unwrap();
        assert!(
            other
                .finish_unit(&k, &UnitOutcome::Done(json!({})), None)
                .await
                .unwrap()
                .is_recorded()
        );
    }
    tokio::time::sleep(short * 4).await;
    let reaped = other.reap_expired(3).await.unwrap();
    assert_eq!(reaped[0].status(), Some(JobStatus::Queued), "{reaped:?}");
    let CancelOutcome::CancelledQueued(rec, ev) = s.cancel("again").await.unwrap() else {
        panic!("a queued job is cancelled at once");
    };
    assert_eq!(
        (rec.status, rec.progress.k_done, rec.progress.k_total),
        (JobStatus::Cancelled, 2, 3)
    );
    let reason = ev.data["reason"].as_str().unwrap();
    assert!(reason.contains("2 of its 3 k values had ended"), "{reason}");
    let evs = all_events(s, "again").await;
    assert_gap_free(&evs);
    assert_eq!(evs.iter().filter(|e| e.kind == EventKind::KDone).count(), 2);
    let kept = s.unit_outcomes("again").await.unwrap();
    assert_eq!(kept.iter().filter(|o| o.is_some()).count(), 2, "{kept:?}");
    // One cancelled before it ever started says so.
    insert(s, "never").await;
    let CancelOutcome::CancelledQueued(_, ev) = s.cancel("never").await.unwrap() else {
        panic!("a queued job is cancelled at once");
    };
    assert_eq!(ev.data["reason"], "cancelled before it started");
}

/// The end of a k value may claim the job's next queued k for the same replica, in k order and with its
/// own attempt, as `claim_unit` would; none once the job's cancellation is requested or it has ended, and
/// never one another replica holds. `units_ended` counts the k values that ended.
async fn a_k_values_end_claims_the_jobs_next_k_for_the_same_replica(b: &Backend) {
    let s = &*b.store;
    let other = b.open().await;
    insert(s, "chain").await;
    let job = s.claim_next("r0", TTL).await.unwrap().unwrap().lease;
    let opened = s.open_units(&job, 5, 1, TTL, &reference(0)).await.unwrap().unwrap();
    let k0 = opened.claimed[0].clone();
    assert_eq!(s.units_ended("chain").await.unwrap(), 0);
    let k1 = claim_k(&*other, "r1", TTL, 1).await.unwrap();
    assert_eq!(k1.unit, Some(1));
    let done = UnitOutcome::Done(json!({}));
    let UnitEnd::Recorded { next: Some(k2) } = s.finish_unit(&k0, &done, Some(TTL)).await.unwrap() else {
        panic!("the end of k 0 claims the next queued k");
    };
    assert_eq!((k2.unit, k2.attempt, k2.replica.as_str()), (Some(2), 1, "r0"));
    assert_eq!(other.units_ended("chain").await.unwrap(), 1);
    // The k claimed is held: its events are recorded under its lease, another replica does not get it.
    assert!(
        s.append_events(&k2, "k2", &[iteration(0)], &progress(0))
            .await
            .unwrap()
            .is_some()
    );
    let k3 = claim_k(&*other, "r1", TTL, 5).await.unwrap();
    assert_eq!(k3.unit, Some(3));
    // A k given back is the next again, with its next attempt.
    assert!(other.release_unit(&k1).await.unwrap());
    let UnitEnd::Recorded { next: Some(k1b) } = s.finish_unit(&k2, &done, Some(TTL)).await.unwrap() else {
        panic!("the end of k 2 claims k 1, given back");
    };
    assert_eq!((k1b.unit, k1b.attempt), (Some(1), 2));
    // Without asking, nothing is claimed.
    assert_eq!(
        other.finish_unit(&k3, &done, None).await.unwrap(),
        UnitEnd::Recorded { next: None }
    );
    assert_eq!(s.units_ended("chain").await.unwrap(), 3);
    // Once cancellation is requested, an end claims nothing.
    assert!(matches!(s.cancel("chain").await.unwrap(), CancelOutcome::Requested(_)));
    assert_eq!(
        s.finish_unit(&k1b, &done, Some(TTL)).await.unwrap(),
        UnitEnd::Recorded { next: None }
    );
    assert_eq!(s.unit_outcomes("chain").await.unwrap().iter().flatten().count(), 4);
    // An end refused (recorded already) claims nothing either.
    assert_eq!(s.finish_unit(&k1b, &done, Some(TTL)).await.unwrap(), UnitEnd::Refused);
    assert_eq!(s.units_ended("chain").await.unwrap(), 4);
    assert_eq!(s.units_ended("nope").await.unwrap(), 0);
    // Nor once the job has ended.
    insert(s, "ended").await;
    let job = s.claim_next("r0", TTL).await.unwrap().unwrap().lease;
    let opened = s.open_units(&job, 2, 1, TTL, &reference(0)).await.unwrap().unwrap();
    assert!(s.finish(&job, &Outcome::Cancelled).await.unwrap().is_some());
    assert_eq!(
        s.finish_unit(&opened.claimed[0], &done, Some(TTL)).await.unwrap(),
        UnitEnd::Refused
    );
    assert!(claim_k(s, "r0", TTL, 5).await.is_none());
}

async fn claim_k(store: &dyn Store, replica: &str, ttl: Duration, per_job: u32) -> Option<Lease> {
    store.claim_unit(replica, ttl, per_job).await.unwrap().map(|c| c.lease)
}

/// Pruning deletes the events and k values of the jobs that ended before the cutoff, oldest first and at
/// most `limit` at a time, and keeps their records and results; running and queued jobs keep everything.
async fn pruning_deletes_the_events_and_k_values_of_jobs_ended_before_a_time(b: &Backend) {
    let s = &*b.store;
    insert(s, "done").await;
    let job = s.claim_next("r0", TTL).await.unwrap().unwrap().lease;
    let opened = s.open_units(&job, 2, 2, TTL, &reference(0)).await.unwrap().unwrap();
    for k in &opened.claimed {
        s.append_events(k, &format!("b{:?}", k.unit), &[iteration(0)], &progress(0))
            .await
            .unwrap()
            .unwrap();
        assert!(
            s.finish_unit(k, &UnitOutcome::Done(json!({"k": k.unit})), None)
                .await
                .unwrap()
                .is_recorded()
        );
    }
    let result = json!({"best": {"f4": 0.25}});
    s.finish(&job, &Outcome::Succeeded(result.clone()))
        .await
        .unwrap()
        .unwrap();
    // Ended a few milliseconds later (the stores keep milliseconds).
    tokio::time::sleep(Duration::from_millis(5)).await;
    insert(s, "cancelled").await;
    s.cancel("cancelled").await.unwrap();
    insert(s, "running").await;
    let running = s.claim_next("r0", TTL).await.unwrap().unwrap().lease;
    assert!(
        s.open_units(&running, 1, 0, TTL, &reference(0))
            .await
            .unwrap()
            .is_some()
    );
    insert(s, "queued").await;

    let earlier = humantime::format_rfc3339_millis(std::time::SystemTime::now() - Duration::from_secs(3600));
    assert_eq!(
        s.prune(&earlier.to_string(), 10).await.unwrap(),
        0,
        "nothing ended an hour ago"
    );
    let later = humantime::format_rfc3339_millis(std::time::SystemTime::now() + Duration::from_secs(1)).to_string();
    assert_eq!(s.prune(&later, 1).await.unwrap(), 1, "at most `limit`");
    assert!(all_events(s, "done").await.is_empty(), "the oldest end first");
    assert_eq!(all_events(s, "cancelled").await.len(), 2);
    assert_eq!(s.prune(&later, 10).await.unwrap(), 1);
    assert_eq!(s.prune(&later, 10).await.unwrap(), 0, "a job is pruned once");

    for id in ["done", "cancelled"] {
        assert!(all_events(s, id).await.is_empty());
        assert!(s.unit_outcomes(id).await.unwrap().is_empty());
    }
    let done = s.get_job("done").await.unwrap().unwrap();
    assert_eq!((done.status, done.result), (JobStatus::Succeeded, Some(result)));
    assert_eq!(
        s.get_job("cancelled").await.unwrap().unwrap().status,
        JobStatus::Cancelled
    );
    assert_eq!(
        statuses(&all_events(s, "running").await),
        [JobStatus::Queued, JobStatus::Running]
    );
    assert_eq!(s.unit_outcomes("running").await.unwrap(), [None]);
    assert_eq!(statuses(&all_events(s, "queued").await), [JobStatus::Queued]);
}

/// Opening claims the first `claim` queued k values for the holder's replica, leased like any claim; the
/// rest stay for other replicas, and a later holder (the first died) claims only k values still queued.
async fn the_holder_claims_its_share_as_it_opens_the_k_values(b: &Backend) {
    let s = &*b.store;
    insert(s, "h").await;
    let job = s.claim_next("r0", TTL).await.unwrap().unwrap().lease;
    let opened = s.open_units(&job, 4, 2, TTL, &reference(0)).await.unwrap().unwrap();
    assert!(opened.unclaimed);
    let ks: Vec<_> = opened
        .claimed
        .iter()
        .map(|l| (l.unit, l.attempt, l.replica.as_str()))
        .collect();
    assert_eq!(ks, [(Some(0), 1, "r0"), (Some(1), 1, "r0")]);
    assert!(
        s.renew(&opened.claimed[1], TTL).await.unwrap(),
        "a lease like any claim's"
    );
    // Another replica claims the others.
    let k2 = claim_k(&*b.open().await, "r1", TTL, 5).await.unwrap();
    assert_eq!(k2.unit, Some(2));
    assert!(
        s.finish_unit(&opened.claimed[0], &UnitOutcome::Done(json!({})), None)
            .await
            .unwrap()
            .is_recorded()
    );
    assert!(s.release_unit(&opened.claimed[1]).await.unwrap());
    // A second opening (a later holder) claims what is queued, k 1 (given back) and 3, never k 0 (done)
    // nor k 2 (running elsewhere).
    let again = s.open_units(&job, 4, 5, TTL, &reference(0)).await.unwrap().unwrap();
    let ks: Vec<_> = again.claimed.iter().map(|l| (l.unit, l.attempt)).collect();
    assert_eq!(ks, [(Some(1), 2), (Some(3), 1)]);
    assert!(!again.unclaimed);
    assert!(claim_k(s, "r2", TTL, 5).await.is_none(), "every k is taken");
}

/// The k values of a running job, opened by its holder, are claimed one by one by any replica (at most
/// `per_job` of one job per replica, never one twice), their writes fenced by their own lease, their
/// outcomes kept in k order; they end with their job.
async fn k_values_are_claimed_leased_and_ended_like_jobs(b: &Backend) {
    let s = &*b.store;
    let other = b.open().await;
    insert(s, "u").await;
    let job = s.claim_next("r0", TTL).await.unwrap().unwrap().lease;
    assert!(claim_k(s, "r1", TTL, 5).await.is_none(), "none open yet");
    let none_claimed = Opened {
        claimed: vec![],
        unclaimed: true,
    };
    assert_eq!(
        s.open_units(&job, 3, 0, TTL, &reference(0)).await.unwrap(),
        Some(none_claimed.clone())
    );
    assert_eq!(
        s.open_units(&job, 3, 0, TTL, &reference(0)).await.unwrap(),
        Some(none_claimed),
        "opening again changes nothing"
    );
    let k0 = claim_k(s, "r1", TTL, 1).await.unwrap();
    assert_eq!((k0.unit, k0.attempt, k0.replica.as_str()), (Some(0), 1, "r1"));
    assert!(
        claim_k(s, "r1", TTL, 1).await.is_none(),
        "r1 holds its share of the job"
    );
    let k1 = claim_k(&*other, "r2", TTL, 5).await.unwrap();
    let k2 = claim_k(&*other, "r2", TTL, 5).await.unwrap();
    assert_eq!((k1.unit, k2.unit), (Some(1), Some(2)));
    assert!(claim_k(&*other, "r3", TTL, 5).await.is_none(), "every k is taken");

    // A k's events: recorded under its lease (the job's progress is its holder's to write).
    let ev = s
        .append_events(&k0, "k0", &[iteration(0)], &progress(3))
        .await
        .unwrap()
        .expect("the k's holder records");
    assert_eq!(ev[0].seq, 3);
    assert_eq!(s.get_job("u").await.unwrap().unwrap().progress.k_done, 0);
    assert!(s.renew(&k0, TTL).await.unwrap());
    let stale = Lease {
        attempt: 2,
        ..k0.clone()
    };
    assert!(
        s.append_events(&stale, "x", &[iteration(9)], &progress(0))
            .await
            .unwrap()
            .is_none()
    );
    assert!(!s.renew(&stale, TTL).await.unwrap());
    let done = UnitOutcome::Done(json!({"k_index": 0, "f4": 0.1 + 0.2, "tiny": 1e-300}));
    assert!(!s.finish_unit(&stale, &done, None).await.unwrap().is_recorded());
    // A k's lease cannot end, requeue or open its job.
    assert!(s.finish(&k0, &Outcome::Cancelled).await.unwrap().is_none());
    assert!(
        s.requeue(&k0, &StatusChange::new(JobStatus::Queued))
            .await
            .unwrap()
            .is_none()
    );
    assert_eq!(s.open_units(&k0, 3, 0, TTL, &reference(0)).await.unwrap(), None);

    assert!(s.finish_unit(&k0, &done, None).await.unwrap().is_recorded());
    assert!(
        !s.finish_unit(&k0, &done, None).await.unwrap().is_recorded(),
        "ended once"
    );
    assert!(
        s.append_events(&k0, "k0b", &[iteration(1)], &progress(0))
            .await
            .unwrap()
            .is_none()
    );
    // Given back, a k runs again (its next attempt), and the old lease is fenced off.
    assert!(other.release_unit(&k1).await.unwrap());
    assert!(!other.release_unit(&k1).await.unwrap());
    let k1b = claim_k(s, "r3", TTL, 5).await.unwrap();
    assert_eq!((k1b.unit, k1b.attempt), (Some(1), 2));
    assert!(
        other
            .append_events(&k1, "k1", &[iteration(1)], &progress(0))
            .await
            .unwrap()
            .is_none()
    );
    let failed = UnitOutcome::Failed(JobFailure::new("infeasible", "no feasible placement at k index 1"));
    assert!(s.finish_unit(&k1b, &failed, None).await.unwrap().is_recorded());
    assert_eq!(
        other.unit_outcomes("u").await.unwrap(),
        [Some(done.clone()), Some(failed.clone()), None]
    );
    assert!(other.finish_unit(&k2, &done, None).await.unwrap().is_recorded());
    assert_eq!(
        s.unit_outcomes("u").await.unwrap(),
        [Some(done.clone()), Some(failed), Some(done)]
    );
    assert!(s.unit_outcomes("nope").await.unwrap().is_empty());

    // A job that ends takes its k values' leases with it; its queued k values are claimed no more.
    insert(s, "w").await;
    let job_w = s.claim_next("r0", TTL).await.unwrap().unwrap().lease;
    assert!(s.open_units(&job_w, 2, 0, TTL, &reference(0)).await.unwrap().is_some());
    let w0 = claim_k(s, "r1", TTL, 5).await.unwrap();
    assert_eq!(w0.job_id, "w");
    assert!(s.finish(&job_w, &Outcome::Cancelled).await.unwrap().is_some());
    assert!(
        s.append_events(&w0, "w0", &[iteration(0)], &progress(0))
            .await
            .unwrap()
            .is_none()
    );
    assert!(
        !s.finish_unit(&w0, &UnitOutcome::Done(json!({})), None)
            .await
            .unwrap()
            .is_recorded()
    );
    assert!(claim_k(s, "r1", TTL, 5).await.is_none());
    let evs = all_events(s, "w").await;
    assert_gap_free(&evs);
    assert_eq!(evs.last().unwrap().status(), Some(JobStatus::Cancelled));
    // Nor those of a job whose cancellation was requested.
    insert(s, "c").await;
    let job_c = s.claim_next("r0", TTL).await.unwrap().unwrap().lease;
    assert!(s.open_units(&job_c, 2, 0, TTL, &reference(0)).await.unwrap().is_some());
    assert!(matches!(s.cancel("c").await.unwrap(), CancelOutcome::Requested(_)));
    assert!(claim_k(s, "r1", TTL, 5).await.is_none());
}

/// A k whose lease lapsed is queued again by any replica's reaper (its job is still running, with no
/// event), the old holder's writes are refused; after `max_attempts` runs of that k the job fails
/// `abandoned`, naming the k.
async fn expired_k_values_are_requeued_then_abandon_their_job(b: &Backend) {
    let s = &*b.store;
    let short = Duration::from_millis(50);
    insert(s, "v").await;
    let job = s.claim_next("holder", TTL).await.unwrap().unwrap().lease;
    assert!(s.open_units(&job, 2, 0, TTL, &reference(0)).await.unwrap().is_some());
    let live = claim_k(s, "alive", TTL, 1).await.unwrap();
    let first = claim_k(s, "dies", short, 1).await.unwrap();
    assert_eq!((live.unit, first.unit), (Some(0), Some(1)));
    tokio::time::sleep(short * 4).await;
    let reaped = b.open().await.reap_expired(2).await.unwrap();
    assert!(reaped.is_empty(), "a k's requeueing records no event: {reaped:?}");
    assert_eq!(s.get_job("v").await.unwrap().unwrap().status, JobStatus::Running);
    assert!(
        s.append_events(&first, "v1", &[iteration(0)], &progress(0))
            .await
            .unwrap()
            .is_none()
    );
    assert!(
        s.append_events(&live, "v0", &[iteration(0)], &progress(0))
            .await
            .unwrap()
            .is_some()
    );
    let second = claim_k(s, "dies-again", short, 1).await.unwrap();
    assert_eq!((second.unit, second.attempt), (Some(1), 2));
    tokio::time::sleep(short * 4).await;
    let reaped = s.reap_expired(2).await.unwrap();
    assert_eq!(reaped.len(), 1, "{reaped:?}");
    assert_eq!(
        (reaped[0].job_id.as_str(), reaped[0].status()),
        ("v", Some(JobStatus::Failed))
    );
    let job = s.get_job("v").await.unwrap().unwrap();
    let error = job.error.clone().unwrap();
    assert_eq!(error.code, "abandoned");
    assert!(
        error.message.contains("k index 1") && error.message.contains("`dies-again`"),
        "{}",
        error.message
    );
    // The job has ended: the live k's writes are refused too, and its holder's.
    assert!(
        s.append_events(&live, "v0b", &[iteration(1)], &progress(0))
            .await
            .unwrap()
            .is_none()
    );
    assert!(s.finish(&job_lease(&job), &Outcome::Cancelled).await.unwrap().is_none());
    assert_gap_free(&all_events(s, "v").await);
}

fn job_lease(job: &taskplace::store::model::JobRecord) -> Lease {
    Lease::job(&job.id, "holder", job.attempts)
}

/// Postgres: replicas starting at once on a fresh database migrate it once (sqlx's migrator takes a
/// session advisory lock), and all of them work.
async fn postgres_replicas_starting_at_once_migrate_safely() {
    let db = pg::PgDb::create().await;
    let starts: Vec<_> = (0..4)
        .map(|_| {
            let url = db.url.clone();
            tokio::spawn(async move { taskplace::store::connect(&url, Default::default()).await })
        })
        .collect();
    let mut stores = Vec::new();
    for s in starts {
        stores.push(
            tokio::time::timeout(GUARD, s)
                .await
                .unwrap()
                .unwrap()
                .expect("each replica starts"),
        );
    }
    for (i, s) in stores.iter().enumerate() {
        insert(&**s, &format!("m{i}")).await;
    }
    assert_eq!(stores[0].counts().await.unwrap().queued, 4);
    use sqlx::Connection;
    let mut c = sqlx::PgConnection::connect(&db.url).await.unwrap();
    let applied: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM _sqlx_migrations")
        .fetch_one(&mut c)
        .await
        .unwrap();
    let files = std::fs::read_dir("migrations/postgres").unwrap().count();
    assert_eq!(applied as usize, files);
}

/// Postgres: what one replica does signals the others: recorded events (with the job's last sequence
/// number), work to claim, a k value's end, a cancellation and a job's end.
async fn postgres_signals_other_replicas() {
    let b = Backend::postgres().await;
    let other = b.open().await;
    let mut rx = other.signals().expect("Postgres signals");
    let mut next = async || {
        tokio::time::timeout(GUARD, rx.recv())
            .await
            .expect("a signal arrives")
            .unwrap()
    };
    let recorded = |seq| Signal::Recorded {
        job_id: "n".into(),
        seq,
    };
    insert(&*b.store, "n").await;
    assert_eq!([next().await, next().await], [recorded(1), Signal::JobQueued]);
    let lease = b.store.claim_next("r", TTL).await.unwrap().unwrap().lease;
    assert_eq!(next().await, recorded(2));
    b.store
        .append_events(&lease, "b7", &[iteration(0), iteration(1)], &progress(0))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(next().await, recorded(4), "one signal for the batch of two");
    assert!(
        b.store
            .open_units(&lease, 1, 0, TTL, &reference(0))
            .await
            .unwrap()
            .is_some()
    );
    assert_eq!(next().await, Signal::UnitsQueued);
    let k = claim_k(&*b.store, "r", TTL, 4).await.unwrap();
    assert!(
        b.store
            .finish_unit(&k, &UnitOutcome::Done(json!({})), None)
            .await
            .unwrap()
            .is_recorded()
    );
    assert_eq!(next().await, Signal::UnitEnded { job_id: "n".into() });
    b.store.cancel("n").await.unwrap();
    assert_eq!(next().await, Signal::CancelRequested { job_id: "n".into() });
    b.store.finish(&lease, &Outcome::Cancelled).await.unwrap().unwrap();
    assert_eq!(
        [next().await, next().await],
        [Signal::Ended { job_id: "n".into() }, recorded(5)]
    );
}

async fn an_unknown_database_scheme_is_refused() {
    let e = taskplace::store::connect("mysql://x/y", Default::default())
        .await
        .err()
        .unwrap();
    assert!(e.to_string().contains("sqlite:// or postgres://"), "{e}");
}

fn new_study(id: &str, owner: &str, key: Option<&str>) -> NewStudy {
    NewStudy {
        id: id.to_string(),
        spec: json!({"job": {"epsilon": 0.001}, "candidates": [{"robot": "ur5e"}, {"robot": "ur10e"}], "id": id}),
        created_at: taskplace::store::model::now_rfc3339(),
        owner: owner.to_string(),
        idempotency_key: key.map(str::to_string),
    }
}

/// A study and its jobs go in together (queued, in candidate order) or not at all: the queue's caps
/// count every job of it; an idempotency key returns the first study; the cancel flag sticks.
async fn studies_insert_with_their_jobs_or_not_at_all(b: &Backend) {
    let s = &*b.store;
    let jobs = |p: &str| {
        vec![
            new_job(&format!("{p}-0"), "alice", None),
            new_job(&format!("{p}-1"), "alice", None),
        ]
    };
    let first = match s
        .insert_study(&new_study("s1", "alice", Some("key")), &jobs("s1"), ROOMY)
        .await
        .unwrap()
    {
        StudyInserted::New(rec, events) => {
            assert_eq!(events.len(), 2);
            assert!(events.iter().all(|e| e.seq == 1 && e.kind == EventKind::Status));
            rec
        }
        other => panic!("{other:?}"),
    };
    let ids: Vec<&str> = first.jobs.iter().map(|j| j.id.as_str()).collect();
    assert_eq!(ids, ["s1-0", "s1-1"]);
    assert!(
        first
            .jobs
            .iter()
            .all(|j| j.status == JobStatus::Queued && j.owner == "alice")
    );
    assert_eq!(first.spec["id"], "s1", "the document reads back as stored");
    assert!(!first.cancel_requested);
    // Its jobs are ordinary jobs.
    assert_eq!(s.get_job("s1-1").await.unwrap().unwrap().status, JobStatus::Queued);
    // The same key: the first study, no new jobs.
    match s
        .insert_study(&new_study("s2", "alice", Some("key")), &jobs("s2"), ROOMY)
        .await
        .unwrap()
    {
        StudyInserted::Existing(rec) => assert_eq!(rec.id, "s1"),
        other => panic!("{other:?}"),
    }
    assert!(s.get_job("s2-0").await.unwrap().is_none());
    // Two jobs queued: a study of two more does not fit in three places, nor in alice's cap of three.
    let caps = QueueCaps {
        total: 3,
        per_owner: 10,
    };
    assert!(matches!(
        s.insert_study(&new_study("s3", "bob", None), &jobs("s3"), caps)
            .await
            .unwrap(),
        StudyInserted::QueueFull
    ));
    let caps = QueueCaps {
        total: 10,
        per_owner: 3,
    };
    assert!(matches!(
        s.insert_study(&new_study("s4", "alice", None), &jobs("s4"), caps)
            .await
            .unwrap(),
        StudyInserted::OwnerQueueFull
    ));
    for id in ["s3-0", "s3-1", "s4-0", "s4-1"] {
        assert!(
            s.get_job(id).await.unwrap().is_none(),
            "{id} was inserted without its study"
        );
    }
    assert!(s.get_study("s3").await.unwrap().is_none());
    assert!(matches!(
        s.insert_study(&new_study("s5", "bob", None), &jobs("s5"), ROOMY)
            .await
            .unwrap(),
        StudyInserted::New(..)
    ));
    // Newest first, by owner, a page at a time.
    let all: Vec<String> = s
        .list_studies(None, None, 10)
        .await
        .unwrap()
        .into_iter()
        .map(|r| r.id)
        .collect();
    assert_eq!(all, ["s5", "s1"]);
    let alices = s.list_studies(Some("alice"), None, 10).await.unwrap();
    assert_eq!(alices.len(), 1);
    assert_eq!(alices[0].jobs.len(), 2);
    let newest = s.list_studies(None, None, 1).await.unwrap();
    let older = s.list_studies(None, Some(newest[0].seq), 10).await.unwrap();
    assert_eq!(older.iter().map(|r| r.id.as_str()).collect::<Vec<_>>(), ["s1"]);
    assert!(s.request_study_cancel("s1").await.unwrap());
    assert!(!s.request_study_cancel("nonesuch").await.unwrap());
    assert!(s.get_study("s1").await.unwrap().unwrap().cancel_requested);
    // Another replica reads the same.
    let other = b.open().await;
    assert_eq!(other.get_study("s5").await.unwrap().unwrap().jobs.len(), 2);
}

/// A harness of our own (libtest-mimic), so that a Postgres test that cannot reach Postgres is reported
/// as ignored, not as passed.
fn main() -> std::process::ExitCode {
    let args = Arguments::from_args();
    let ignore_postgres = pg::ignored();
    let mut trials = contract_trials(ignore_postgres);
    trials.extend([
        Trial::test("postgres_replicas_starting_at_once_migrate_safely", || {
            run(postgres_replicas_starting_at_once_migrate_safely())
        })
        .with_ignored_flag(ignore_postgres),
        Trial::test("postgres_signals_other_replicas", || {
            run(postgres_signals_other_replicas())
        })
        .with_ignored_flag(ignore_postgres),
        Trial::test("an_unknown_database_scheme_is_refused", || {
            run(an_unknown_database_scheme_is_refused())
        }),
    ]);
    libtest_mimic::run(&args, trials).exit_code()
}
