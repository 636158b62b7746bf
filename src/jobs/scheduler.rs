//! The compute pool, shared fairly between running jobs, and the separate lane of `evaluate`.
//!
//! A job is a chain of units of work: [`solve::prepare`] (validation, reference placement), then one
//! [`Prepared::run_k`] per k, then [`Prepared::finish`] in whichever unit ends last. The pool has
//! `workers` *slots*: a unit computes only while it holds one. A free slot goes to the job holding the
//! fewest (the one served longest ago on a tie), so each of n running jobs gets ⌈workers / n⌉ or
//! ⌊workers / n⌋ of them, re-balanced as jobs start and end; a job with fewer units than its share leaves
//! the rest to the others.
//!
//! A new job must not wait for the k values already running, which may take seconds each. So a unit
//! also gives its slot back in the middle of its k: when a job holds two slots more than another job
//! that waits, the first of its units to reach a checkpoint (polled between objective evaluations,
//! [`Observer::cancelled`]) hands its slot over and waits, its thread parked, until a slot is free for
//! it again. A parked unit costs a thread but no CPU, so the pool has `workers × max_running` threads
//! of which at most `workers` compute.
//!
//! Nothing computed depends on this: a k's result depends only on the job and the k's index, so the
//! result is the same bit for bit whatever share a job gets or when it is paused.

use std::collections::{BTreeMap, VecDeque};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use crate::domain::DomainError;
use crate::domain::solve::{self, KOptimum, Observer, Prepared, Progress, SolveResult};
use crate::domain::spec::JobSpec;
use crate::error::ServiceError;

/// What a solve ends with: a panic of one of its units, or the solver's answer.
pub type SolveOutput = std::thread::Result<Result<SolveResult, DomainError>>;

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

    /// Queue more units of this unit's job (they get slots like any other).
    fn push(&self, units: impl IntoIterator<Item = Unit>) {
        let mut st = self.shared.lock();
        st.lanes
            .get_mut(&self.lane)
            .expect("a running unit's lane exists")
            .pending
            .extend(units);
        self.shared.fill(&mut st);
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
        if lane.is_empty() {
            st.lanes.remove(&self.0.lane);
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
                tracing::error!(panic = %super::run::panic_message(&p), "a unit of work panicked outside its job");
            }
        });
    }
}

impl Scheduler {
    /// A pool of `workers` computing slots for up to `max_running` jobs at once.
    pub fn new(workers: usize, max_running: usize) -> Result<Scheduler, ServiceError> {
        let workers = workers.max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            // Each running job may have up to `workers` units on threads (computing or parked).
            .num_threads(workers * max_running.max(1))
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

    /// Solve a job with its fair share of the pool; `done` gets the outcome once every unit has ended
    /// (after which the scheduler holds nothing of the job, its observer included).
    pub fn solve(&self, spec: JobSpec, observer: JobObserverArc, done: impl FnOnce(SolveOutput) + Send + 'static) {
        let job = Arc::new(JobRun {
            spec,
            observer,
            aborted: AtomicBool::new(false),
            done: Mutex::new(Some(Box::new(done))),
        });
        let mut st = self.shared.lock();
        let id = st.next_lane;
        st.next_lane += 1;
        let mut lane = Lane::default();
        lane.pending.push_back(Box::new(move |slot: &Slot| job.prepare(slot)));
        st.lanes.insert(id, lane);
        self.shared.fill(&mut st);
    }
}

/// Where a job's outcome goes.
type Done = Box<dyn FnOnce(SolveOutput) + Send>;

/// One job's run, shared by its units.
struct JobRun {
    spec: JobSpec,
    observer: JobObserverArc,
    /// Set when a unit panicked: the others stop at their next checkpoint.
    aborted: AtomicBool,
    done: Mutex<Option<Done>>,
}

/// The observer of one unit: the job's, plus the slot's checkpoint and the job's abort.
struct UnitObserver<'a> {
    job: &'a JobRun,
    slot: &'a Slot,
}

impl Observer for UnitObserver<'_> {
    fn on_progress(&self, event: &Progress) {
        self.job.observer.on_progress(event);
    }

    fn cancelled(&self) -> bool {
        self.slot.checkpoint();
        self.job.stopped()
    }
}

/// The k phase of a job: its reference, and each k's outcome as it comes.
struct KPhase {
    job: Arc<JobRun>,
    prepared: Prepared,
    per_k: Vec<Mutex<Option<Result<KOptimum, DomainError>>>>,
    remaining: AtomicUsize,
    panic: Mutex<Option<Box<dyn std::any::Any + Send>>>,
}

impl JobRun {
    fn stopped(&self) -> bool {
        self.aborted.load(Ordering::Relaxed) || self.observer.cancelled()
    }

    fn end(&self, out: SolveOutput) {
        let done = self.done.lock().unwrap_or_else(|p| p.into_inner()).take();
        if let Some(done) = done {
            done(out);
        }
    }

    /// The first unit: validation and the reference; then one unit per k.
    fn prepare(self: Arc<Self>, slot: &Slot) {
        let obs = UnitObserver { job: &self, slot };
        let prepared = match catch_unwind(AssertUnwindSafe(|| solve::prepare(&self.spec, &obs))) {
            Ok(Ok(p)) => p,
            Ok(Err(e)) => return self.end(Ok(Err(e))),
            Err(p) => return self.end(Err(p)),
        };
        let n = prepared.k_count();
        let phase = Arc::new(KPhase {
            job: self.clone(),
            prepared,
            per_k: (0..n).map(|_| Mutex::new(None)).collect(),
            remaining: AtomicUsize::new(n),
            panic: Mutex::new(None),
        });
        slot.push((0..n).map(|k_index| {
            let phase = phase.clone();
            Box::new(move |slot: &Slot| phase.run_k(k_index, slot)) as Unit
        }));
    }
}

impl KPhase {
    fn run_k(&self, k_index: usize, slot: &Slot) {
        let job = &self.job;
        let outcome = if job.stopped() {
            // Cancelled, timed out or aborted before this k started: nothing to compute.
            Err(DomainError::Cancelled)
        } else {
            let obs = UnitObserver { job, slot };
            match catch_unwind(AssertUnwindSafe(|| self.prepared.run_k(k_index, &obs))) {
                Ok(r) => r,
                Err(p) => {
                    job.aborted.store(true, Ordering::Relaxed);
                    self.panic.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert(p);
                    Err(DomainError::Cancelled)
                }
            }
        };
        *self.per_k[k_index].lock().unwrap_or_else(|p| p.into_inner()) = Some(outcome);
        if self.remaining.fetch_sub(1, Ordering::AcqRel) == 1 {
            job.end(self.outcome());
        }
    }

    /// Once every k has ended: a panic if one panicked, else the first error in k order (as
    /// [`solve::solve`] reports it), else the result.
    fn outcome(&self) -> SolveOutput {
        if let Some(p) = self.panic.lock().unwrap_or_else(|p| p.into_inner()).take() {
            return Err(p);
        }
        let per_k: Result<Vec<KOptimum>, DomainError> = self
            .per_k
            .iter()
            .map(|r| {
                r.lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .take()
                    .expect("every k has ended")
            })
            .collect();
        catch_unwind(AssertUnwindSafe(|| per_k.and_then(|v| self.prepared.finish(v))))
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

    /// Run `f` on the lane, or refuse at once with [`ServiceError::Busy`] when `max_evaluates` run.
    pub async fn run<T: Send + 'static>(&self, f: impl FnOnce() -> T + Send + 'static) -> Result<T, ServiceError> {
        let permit: OwnedSemaphorePermit = self.permits.clone().try_acquire_owned().map_err(|_| {
            ::metrics::counter!(super::metrics::REJECTED, "reason" => "evaluate_busy").increment(1);
            ServiceError::Busy {
                what: "evaluations",
                limit: self.max,
                flag: "--max-evaluates",
                retry_after_secs: self.retry_after_secs,
            }
        })?;
        let (tx, rx) = tokio::sync::oneshot::channel();
        self.pool.spawn(move || {
            let r = catch_unwind(AssertUnwindSafe(f));
            drop(permit);
            let _ = tx.send(r);
        });
        match rx.await {
            Ok(Ok(r)) => Ok(r),
            Ok(Err(p)) => Err(ServiceError::Internal(format!(
                "evaluation panicked: {}",
                super::run::panic_message(&p)
            ))),
            Err(_) => Err(ServiceError::Internal(
                "the evaluate pool dropped the evaluation".into(),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::mpsc;
    use std::time::{Duration, Instant};

    use super::*;
    use crate::domain::error::from_json_value;
    use crate::domain::solve::NoObserver;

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

    fn start(s: &Scheduler, spec: JobSpec, obs: Arc<Watch>) -> mpsc::Receiver<SolveOutput> {
        let (tx, rx) = mpsc::channel();
        s.solve(spec, obs, move |r| tx.send(r).unwrap());
        rx
    }

    fn json(r: SolveOutput) -> String {
        serde_json::to_string(&r.expect("no panic").expect("solved")).unwrap()
    }

    #[test]
    fn a_job_sharing_the_pool_gets_the_result_it_gets_alone() {
        let spec = exp1(serde_json::json!([0.2, 0.9, 0.5]), serde_json::json!({"seed": 3}));
        let alone = solve::solve(&spec, &NoObserver).unwrap();
        let s = Scheduler::new(2, 2).unwrap();
        // A long job takes the pool first; ours shares it, paused and resumed at the scheduler's will.
        let big = exp1(
            serde_json::json!([0.0, 0.1, 0.3, 0.6, 0.8, 1.0]),
            serde_json::json!({"max_cycles": 10000, "patience": 1000, "seed": 1}),
        );
        let big_watch = Watch::new();
        let big_rx = start(&s, big, big_watch.clone());
        while big_watch.first_cycle.lock().unwrap().is_none() {
            std::thread::sleep(Duration::from_millis(5));
        }
        let shared = json(start(&s, spec, Watch::new()).recv().unwrap());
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
    fn errors_are_those_of_solve_and_panics_are_reported() {
        let s = Scheduler::new(2, 1).unwrap();
        let bad = exp1(serde_json::json!([0.5]), serde_json::json!({"patience": 0}));
        let want = solve::solve(&bad, &NoObserver).unwrap_err();
        assert_eq!(start(&s, bad, Watch::new()).recv().unwrap().unwrap(), Err(want));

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
        let (tx, rx) = mpsc::channel();
        let spec = exp1(serde_json::json!([0.2, 0.5, 0.9]), serde_json::json!({"seed": 3}));
        s.solve(spec, Arc::new(Panics), move |r| tx.send(r).unwrap());
        let p = rx.recv().unwrap().unwrap_err();
        assert_eq!(super::super::run::panic_message(&p), "observer bug at k 1");
        wait_idle(&s);
    }

    #[tokio::test]
    async fn evaluations_over_the_cap_are_refused_at_once() {
        let lane = EvaluateLane::new(1, 1).unwrap();
        let (hold_tx, hold_rx) = mpsc::channel::<()>();
        let first = lane.run(move || hold_rx.recv().is_ok());
        tokio::pin!(first);
        // Poll the first once so that it holds the only permit.
        assert!(futures::poll!(&mut first).is_pending());
        match lane.run(|| ()).await {
            Err(ServiceError::Busy { limit: 1, .. }) => {}
            other => panic!("{other:?}"),
        }
        hold_tx.send(()).unwrap();
        assert!(first.await.unwrap());
        assert_eq!(lane.run(|| 7).await.unwrap(), 7);
    }
}
