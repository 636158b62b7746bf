//! The compute pool, shared fairly between running jobs, and the separate lane of `evaluate`.
//!
//! A job is a set of units of work ([`Scheduler::run`]): [`prepare`](crate::domain::solve::prepare)
//! (validation, reference placement), one [`run_k`](crate::domain::solve::Prepared::run_k) per k
//! (claimed from the store, by this replica or another: `units`), then
//! [`finish`](crate::domain::solve::Prepared::finish). The units of one job on this replica share a
//! *lane*. The pool has `workers` *slots*: a unit computes only while it holds one. A free slot goes to
//! the lane holding the fewest (the one served longest ago on a tie), so each of n running jobs gets
//! ⌈workers / n⌉ or ⌊workers / n⌋ of them, re-balanced as jobs start and end; a job with fewer units than
//! its share leaves the rest to the others.
//!
//! A new job must not wait for the k values already running, which may take seconds each. So a unit
//! also gives its slot back in the middle of its k: when a job holds two slots more than another job
//! that waits, the first of its units to reach a checkpoint (polled between objective evaluations,
//! [`Observer::cancelled`]) hands its slot over and waits, its thread parked, until a slot is free for
//! it again. A parked unit costs a thread but no CPU.
//!
//! Nothing computed depends on this: a k's result depends only on the job and the k's index, so the
//! result is the same bit for bit whatever share a job gets or when it is paused.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use crate::domain::solve::{Observer, Progress};
use crate::error::ServiceError;

/// The observer a job gives the scheduler: it lives as long as the job's units.
pub type JobObserverArc = Arc<dyn Observer + Send + Sync>;

/// The shared compute pool.
pub struct Scheduler {
    shared: Arc<Shared>,
}

struct Shared {
    workers: usize,
    pool: rayon::ThreadPool,
    state: Mutex<State>,
    /// Signalled when a slot is granted to a parked unit.
    granted: Condvar,
    /// True while some job holds two slots more than a job that waits for one: its units then hand one
    /// over at their next checkpoint. Read without the lock at every objective evaluation.
    rebalance: AtomicBool,
}

#[derive(Default)]
struct State {
    lanes: BTreeMap<u64, Lane>,
    next_lane: u64,
    /// Slots held or granted, over all lanes.
    busy: usize,
    /// Counts grants, to serve the lane served longest ago first among equals.
    clock: u64,
    /// Slots handed over in the middle of a unit (for the tests).
    handovers: u64,
    /// The lane of each job that runs units through [`Scheduler::run`].
    keys: HashMap<String, u64>,
}

type Unit = Box<dyn FnOnce(&Slot) + Send>;

/// One job's units.
#[derive(Default)]
struct Lane {
    /// Slots of this job's units, including those granted to a parked unit that has not yet woken.
    held: usize,
    /// Units on a thread, waiting for a slot.
    parked: usize,
    /// Slots granted to parked units and not yet taken.
    grants: usize,
    /// Units not started yet.
    pending: VecDeque<Unit>,
    /// `clock` when the lane last got a slot.
    served: u64,
    /// The job's id, for a lane of [`Scheduler::run`].
    key: Option<String>,
}

impl Lane {
    fn wants_slot(&self) -> bool {
        self.parked > self.grants || !self.pending.is_empty()
    }

    fn is_empty(&self) -> bool {
        self.held == 0 && self.parked == 0 && self.pending.is_empty()
    }
}

/// The slot a running unit holds, and the way back to its lane.
pub struct Slot {
    shared: Arc<Shared>,
    lane: u64,
}

impl Slot {
    /// Called between objective evaluations: hand the slot over if another job needs it more, and wait
    /// for one again. Allocates nothing (the numeric hot loop calls it).
    fn checkpoint(&self) {
        if !self.shared.rebalance.load(Ordering::Relaxed) {
            return;
        }
        let sh = &self.shared;
        let mut st = sh.lock();
        let held = st.lanes.get(&self.lane).map_or(0, |l| l.held);
        let neediest = st
            .lanes
            .iter()
            .filter(|(id, l)| **id != self.lane && l.wants_slot())
            .map(|(_, l)| l.held)
            .min();
        if neediest.is_none_or(|n| held < n + 2) {
            return;
        }
        {
            let lane = st.lanes.get_mut(&self.lane).expect("a running unit's lane exists");
            lane.held -= 1;
            lane.parked += 1;
        }
        st.busy -= 1;
        st.handovers += 1;
        sh.fill(&mut st);
        loop {
            let lane = st.lanes.get_mut(&self.lane).expect("a parked unit's lane exists");
            if lane.grants > 0 {
                lane.grants -= 1;
                lane.parked -= 1;
                break;
            }
            st = sh.granted.wait(st).unwrap_or_else(|p| p.into_inner());
        }
        sh.update_rebalance(&st);
    }
}

/// Gives the slot back when the unit ends, however it ends.
struct Release<'a>(&'a Slot);

impl Drop for Release<'_> {
    fn drop(&mut self) {
        let sh = &self.0.shared;
        let mut st = sh.lock();
        let lane = st.lanes.get_mut(&self.0.lane).expect("a running unit's lane exists");
        lane.held -= 1;
        if lane.is_empty()
            && let Some(key) = st.lanes.remove(&self.0.lane).and_then(|l| l.key)
        {
            st.keys.remove(&key);
        }
        st.busy -= 1;
        sh.fill(&mut st);
    }
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // The lock is never held across user code, so a poisoned lock still holds consistent counts.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Hand out the free slots, one at a time, to the lane that holds the fewest.
    fn fill(self: &Arc<Self>, st: &mut State) {
        while st.busy < self.workers {
            let Some((&id, _)) = st
                .lanes
                .iter()
                .filter(|(_, l)| l.wants_slot())
                .min_by_key(|(_, l)| (l.held, l.served))
            else {
                break;
            };
            st.clock += 1;
            st.busy += 1;
            let clock = st.clock;
            let lane = st.lanes.get_mut(&id).expect("just found");
            lane.held += 1;
            lane.served = clock;
            if lane.parked > lane.grants {
                lane.grants += 1;
                self.granted.notify_all();
            } else {
                let unit = lane.pending.pop_front().expect("a lane that wants a slot has a unit");
                self.start(id, unit);
            }
        }
        self.update_rebalance(st);
    }

    fn update_rebalance(&self, st: &State) {
        let neediest = st.lanes.values().filter(|l| l.wants_slot()).map(|l| l.held).min();
        let most = st.lanes.values().map(|l| l.held).max().unwrap_or(0);
        let needed = neediest.is_some_and(|n| most >= n + 2);
        self.rebalance.store(needed, Ordering::Relaxed);
    }

    /// Run a unit that holds a slot of lane `lane`.
    fn start(self: &Arc<Self>, lane: u64, unit: Unit) {
        let slot = Slot {
            shared: self.clone(),
            lane,
        };
        self.pool.spawn(move || {
            let _release = Release(&slot);
            // Units catch their own panics to report them; this only keeps a bug from aborting the process.
            if let Err(p) = catch_unwind(AssertUnwindSafe(|| unit(&slot))) {
                tracing::error!(panic = %super::failure::panic_message(&p), "a unit of work panicked outside its job");
            }
        });
    }
}

impl Scheduler {
    /// A pool of `workers` computing slots for up to `max_running` jobs at once.
    pub fn new(workers: usize, max_running: usize) -> Result<Scheduler, ServiceError> {
        let workers = workers.max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            // Each running job may have up to `workers` units on threads (computing or parked): the
            // dispatcher claims at most `workers × max_running` k values; plus one reference or end
            // per job this replica holds, so that no unit granted a slot waits for a thread.
            .num_threads((workers + 1) * max_running.max(1))
            .thread_name(|i| format!("taskplace-worker-{i}"))
            .build()
            .map_err(|e| ServiceError::Internal(format!("worker pool: {e}")))?;
        Ok(Scheduler {
            shared: Arc::new(Shared {
                workers,
                pool,
                state: Mutex::new(State::default()),
                granted: Condvar::new(),
                rebalance: AtomicBool::new(false),
            }),
        })
    }
}

impl Scheduler {
    /// Run one unit of work of the job `job` (its reference, one of its k values, or its end) with the
    /// job's fair share of the pool: the units of one job on this replica share one lane, however they
    /// were claimed. `work` gets an observer that forwards to `observer` and also hands the slot over at
    /// its checkpoints; `done` gets what `work` returned (or its panic), after `observer` is dropped.
    pub fn run<T: Send + 'static>(
        &self,
        job: &str,
        observer: JobObserverArc,
        work: impl FnOnce(&dyn Observer) -> T + Send + 'static,
        done: impl FnOnce(std::thread::Result<T>) + Send + 'static,
    ) {
        let unit: Unit = Box::new(move |slot: &Slot| {
            let r = {
                let obs = SlotObserver {
                    observer: &*observer,
                    slot,
                };
                catch_unwind(AssertUnwindSafe(|| work(&obs)))
            };
            drop(observer);
            done(r);
        });
        let mut st = self.shared.lock();
        let id = match st.keys.get(job) {
            Some(&id) => id,
            None => {
                let id = st.next_lane;
                st.next_lane += 1;
                st.keys.insert(job.to_string(), id);
                st.lanes.insert(
                    id,
                    Lane {
                        key: Some(job.to_string()),
                        ..Lane::default()
                    },
                );
                id
            }
        };
        st.lanes
            .get_mut(&id)
            .expect("just found or made")
            .pending
            .push_back(unit);
        self.shared.fill(&mut st);
    }
}

/// The observer of a unit of [`Scheduler::run`]: its job's, plus the slot's checkpoint.
struct SlotObserver<'a> {
    observer: &'a (dyn Observer + Send + Sync),
    slot: &'a Slot,
}

impl Observer for SlotObserver<'_> {
    fn on_progress(&self, event: &Progress) {
        self.observer.on_progress(event);
    }

    fn cancelled(&self) -> bool {
        self.slot.checkpoint();
        self.observer.cancelled()
    }
}

/// The capacity of `evaluate`: its own threads, which jobs cannot take, and a cap on concurrent
/// evaluations beyond which callers are told to come back (never queued without bound).
pub struct EvaluateLane {
    pool: rayon::ThreadPool,
    permits: Arc<Semaphore>,
    max: usize,
    retry_after_secs: u64,
}

impl EvaluateLane {
    pub fn new(max_evaluates: usize, retry_after_secs: u64) -> Result<EvaluateLane, ServiceError> {
        let max = max_evaluates.max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(max)
            .thread_name(|i| format!("taskplace-evaluate-{i}"))
            .build()
            .map_err(|e| ServiceError::Internal(format!("evaluate pool: {e}")))?;
        Ok(EvaluateLane {
            pool,
            permits: Arc::new(Semaphore::new(max)),
            max,
            retry_after_secs,
        })
    }

    /// Run `f` on the lane, or refuse at once with [`ServiceError::Busy`] when `max_evaluates` run. `f`
    /// gets a flag that is set when the caller stops waiting (this future is dropped: a REST client that
    /// went away, a passed gRPC deadline); its place on the lane is free at that moment, and `f` should
    /// stop soon after (an evaluation checks the flag at every sample).
    pub async fn run<T: Send + 'static>(
        &self,
        f: impl FnOnce(&Arc<AtomicBool>) -> T + Send + 'static,
    ) -> Result<T, ServiceError> {
        let permit: OwnedSemaphorePermit = self.permits.clone().try_acquire_owned().map_err(|_| {
            ::metrics::counter!(super::metrics::REJECTED, "reason" => "evaluate_busy").increment(1);
            ServiceError::Busy {
                what: "evaluations",
                limit: self.max,
                flag: "--max-evaluates",
                retry_after_secs: self.retry_after_secs,
            }
        })?;
        let mut abandoned = StopOnDrop {
            flag: Arc::new(AtomicBool::new(false)),
            armed: true,
            _permit: permit,
        };
        let (tx, rx) = tokio::sync::oneshot::channel();
        let flag = abandoned.flag.clone();
        self.pool.spawn(move || {
            let r = catch_unwind(AssertUnwindSafe(|| f(&flag)));
            if flag.load(Ordering::Relaxed) {
                ::metrics::counter!(super::metrics::EVALUATIONS_ABANDONED).increment(1);
            }
            let _ = tx.send(r);
        });
        let r = rx.await;
        // Answered: nothing to stop any more.
        abandoned.armed = false;
        drop(abandoned);
        match r {
            Ok(Ok(r)) => Ok(r),
            Ok(Err(p)) => Err(ServiceError::Internal(format!(
                "evaluation panicked: {}",
                super::failure::panic_message(&p)
            ))),
            Err(_) => Err(ServiceError::Internal(
                "the evaluate pool dropped the evaluation".into(),
            )),
        }
    }
}

/// An evaluation's place on the lane, held by its caller's future: dropped with that future before the
/// evaluation answered (`armed`), it tells the evaluation to stop; either way the place is free at once.
struct StopOnDrop {
    flag: Arc<AtomicBool>,
    armed: bool,
    _permit: OwnedSemaphorePermit,
}

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        if self.armed {
            self.flag.store(true, Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::mpsc;
    use std::time::{Duration, Instant};

    use super::*;
    use crate::domain::DomainError;
    use crate::domain::error::from_json_value;
    use crate::domain::solve::{self, KOutcome, NoObserver, SolveResult};
    use crate::domain::spec::JobSpec;

    fn exp1(k: serde_json::Value, optimizer: serde_json::Value) -> JobSpec {
        let mut v: serde_json::Value = serde_json::from_str(include_str!("../../examples/experiment1.json")).unwrap();
        v["k"] = k;
        v["optimizer"] = optimizer;
        from_json_value(v).unwrap()
    }

    /// When the job first reported progress; cancels the job on request.
    struct Watch {
        first_cycle: Mutex<Option<Instant>>,
        cancel: AtomicBool,
    }

    impl Watch {
        fn new() -> Arc<Watch> {
            Arc::new(Watch {
                first_cycle: Mutex::new(None),
                cancel: AtomicBool::new(false),
            })
        }
    }

    impl Observer for Watch {
        fn on_progress(&self, _: &Progress) {
            self.first_cycle.lock().unwrap().get_or_insert_with(Instant::now);
        }
        fn cancelled(&self) -> bool {
            self.cancel.load(Ordering::Relaxed)
        }
    }

    type SolveOutput = std::thread::Result<Result<SolveResult, DomainError>>;

    /// Run `work` as a unit of `job` on the pool; the receiver gets its outcome.
    fn on<T: Send + 'static>(
        s: &Scheduler,
        job: &str,
        obs: &JobObserverArc,
        work: impl FnOnce(&dyn Observer) -> T + Send + 'static,
    ) -> mpsc::Receiver<std::thread::Result<T>> {
        let (tx, rx) = mpsc::channel();
        s.run(job, obs.clone(), work, move |r| {
            let _ = tx.send(r);
        });
        rx
    }

    /// A job as the service runs it on one replica: its reference, then every k, then its end, each a
    /// unit of the job's lane; the first failure in k order, as `solve` reports it.
    fn solve_units(s: &Scheduler, job: &str, spec: JobSpec, obs: JobObserverArc) -> SolveOutput {
        let prepared = match on(s, job, &obs, move |o| solve::prepare(&spec, o)).recv().unwrap()? {
            Ok(p) => Arc::new(p),
            Err(e) => return Ok(Err(e)),
        };
        let ks: Vec<_> = (0..prepared.k_count())
            .map(|k| {
                let p = prepared.clone();
                on(s, job, &obs, move |o| p.run_k(k, o))
            })
            .collect();
        let per_k: Vec<std::thread::Result<Result<KOutcome, DomainError>>> =
            ks.into_iter().map(|rx| rx.recv().unwrap()).collect();
        let mut optima = Vec::new();
        for r in per_k {
            match r? {
                Ok(k) => optima.push(k),
                Err(e) => return Ok(Err(e)),
            }
        }
        on(s, job, &obs, move |_| prepared.finish(optima)).recv().unwrap()
    }

    fn start(s: &Arc<Scheduler>, job: &'static str, spec: JobSpec, obs: Arc<Watch>) -> mpsc::Receiver<SolveOutput> {
        let (tx, rx) = mpsc::channel();
        let s = s.clone();
        std::thread::spawn(move || {
            let _ = tx.send(solve_units(&s, job, spec, obs));
        });
        rx
    }

    fn json(r: SolveOutput) -> String {
        serde_json::to_string(&r.expect("no panic").expect("solved")).unwrap()
    }

    #[test]
    fn a_job_sharing_the_pool_gets_the_result_it_gets_alone() {
        let spec = exp1(serde_json::json!([0.2, 0.9, 0.5]), serde_json::json!({"seed": 3}));
        let alone = solve::solve(&spec, &NoObserver).unwrap();
        let s = Arc::new(Scheduler::new(2, 2).unwrap());
        // A long job takes the pool first; ours shares it, paused and resumed at the scheduler's will.
        // Long for real: experiment 1's k values end when no tunnel point is found, whatever the budget,
        // so each of its evaluations is made 20 times dearer (540 samples instead of 27).
        let mut big = exp1(
            serde_json::json!([0.0, 0.1, 0.3, 0.6, 0.8, 1.0]),
            serde_json::json!({"max_cycles": 10000, "patience": 1000, "seed": 1}),
        );
        big.task.samples = Some(540);
        let big_watch = Watch::new();
        let big_rx = start(&s, "big", big, big_watch.clone());
        // Both slots computing the long job's k values, so that ours can only get one by a handover.
        let deadline = Instant::now() + Duration::from_secs(60);
        while big_watch.first_cycle.lock().unwrap().is_none() || s.shared.lock().busy < 2 {
            assert!(Instant::now() < deadline, "the long job never took both slots");
            std::thread::sleep(Duration::from_millis(5));
        }
        let shared = json(start(&s, "small", spec, Watch::new()).recv().unwrap());
        assert_eq!(shared, serde_json::to_string(&alone).unwrap());
        // The long job's units did hand their slots over in the middle of their k values.
        assert!(s.shared.lock().handovers > 0);
        // The long job is still running (it shared the pool), and stops when cancelled.
        assert!(big_rx.try_recv().is_err(), "the long job ended before the short one");
        big_watch.cancel.store(true, Ordering::Relaxed);
        assert!(matches!(big_rx.recv().unwrap(), Ok(Err(DomainError::Cancelled))));
        wait_idle(&s);
    }

    /// Every slot comes back and every lane goes once the jobs ended (just after `done`).
    fn wait_idle(s: &Scheduler) {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            {
                let st = s.shared.lock();
                if st.lanes.is_empty() && st.busy == 0 {
                    return;
                }
            }
            assert!(Instant::now() < deadline, "the scheduler kept slots or lanes");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    #[test]
    fn errors_are_those_of_solve_and_panics_are_reported_as_units_end() {
        let s = Arc::new(Scheduler::new(2, 1).unwrap());
        let bad = exp1(serde_json::json!([0.5]), serde_json::json!({"patience": 0}));
        let want = solve::solve(&bad, &NoObserver).unwrap_err();
        assert_eq!(start(&s, "bad", bad, Watch::new()).recv().unwrap().unwrap(), Err(want));

        struct Panics;
        impl Observer for Panics {
            fn on_progress(&self, e: &Progress) {
                if let Progress::Iteration(i) = e
                    && i.k_index == 1
                {
                    panic!("observer bug at k 1");
                }
            }
        }
        let spec = exp1(serde_json::json!([0.2, 0.5, 0.9]), serde_json::json!({"seed": 3}));
        let p = solve_units(&s, "panics", spec, Arc::new(Panics)).unwrap_err();
        assert_eq!(super::super::failure::panic_message(&p), "observer bug at k 1");
        wait_idle(&s);
    }

    #[tokio::test]
    async fn evaluations_over_the_cap_are_refused_at_once() {
        let lane = EvaluateLane::new(1, 1).unwrap();
        let (hold_tx, hold_rx) = mpsc::channel::<()>();
        let first = lane.run(move |_| hold_rx.recv().is_ok());
        tokio::pin!(first);
        // Poll the first once so that it holds the only permit.
        assert!(futures::poll!(&mut first).is_pending());
        match lane.run(|_| ()).await {
            Err(ServiceError::Busy { limit: 1, .. }) => {}
            other => panic!("{other:?}"),
        }
        hold_tx.send(()).unwrap();
        assert!(first.await.unwrap());
        assert_eq!(lane.run(|_| 7).await.unwrap(), 7);
    }

    #[tokio::test]
    async fn an_evaluation_whose_caller_has_gone_frees_its_place_at_once_and_is_told_to_stop() {
        let lane = EvaluateLane::new(1, 1).unwrap();
        let (stopped_tx, stopped_rx) = mpsc::channel::<()>();
        let first = lane.run(move |stop| {
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(1));
            }
            let _ = stopped_tx.send(());
        });
        let mut first = Box::pin(first);
        assert!(futures::poll!(&mut first).is_pending());
        // The caller goes: its place is free before the evaluation has even seen the flag.
        drop(first);
        let mut second = Box::pin(lane.run(|_| 7));
        // Taken at its first poll: refused as busy, it would be ready already.
        assert!(futures::poll!(&mut second).is_pending());
        stopped_rx
            .recv_timeout(Duration::from_secs(60))
            .expect("the abandoned evaluation was told to stop");
        assert_eq!(second.await.unwrap(), 7);
    }
}
