//! Many seeded planner runs in parallel on a few threads. Run `i` of a batch seeded with `seed`
//! uses [`crate::rng::derive_seed`]`(seed, i)` and results come back in run order, so the same
//! seed gives the same candidates whatever the thread count (unless a time limit cuts runs
//! short). The PRM runs with equal settings share one [`prm::Roadmap`] seeded from the batch
//! seed, with the first paths the BiRRT runs found (as their trees found them, before
//! smoothing) as seed paths (so the PRM runs deliver whenever a BiRRT run did). The threads take
//! the batch's items from one queue: the roadmaps' first levels, the BiRRT runs, the PRM runs.

use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering as AtomicOrdering};
use std::sync::{Condvar, Mutex, OnceLock};
use std::time::{Duration, Instant};

use crate::error::{PlanError, Result};
use crate::planner::birrt::{self, BiRrtSettings};
use crate::planner::prm::{self, PrmCost, PrmSettings, Roadmap, ROADMAP_STREAM};
use crate::planner::{PlanOutcome, PlanStatus, Poll, Stop};
use crate::rng::derive_seed;
use crate::validity::Validator;

/// Which planner a run uses.
#[derive(Debug, Clone, PartialEq)]
pub enum RunSpec {
    BiRrt(BiRrtSettings),
    Prm(PrmSettings, PrmCost),
}

impl RunSpec {
    pub fn planner_name(&self) -> &'static str {
        match self {
            RunSpec::BiRrt(_) => "birrt",
            RunSpec::Prm(..) => "prm",
        }
    }
    pub fn cost_name(&self) -> &'static str {
        match self {
            RunSpec::BiRrt(_) => "length",
            RunSpec::Prm(_, c) => c.as_str(),
        }
    }
}

/// One finished run.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub index: usize,
    pub seed: u64,
    pub outcome: PlanOutcome,
    /// The path's trail, when [`run_batch_with`] was given a trail function and the run solved.
    pub trail: Option<Vec<f64>>,
}

/// What [`run_batch_with`] computes from each solved path on the thread that planned it (a
/// robot's workspace trail): flat values.
pub type TrailFn<'a> = &'a (dyn Fn(&[f64]) -> Vec<f64> + Sync);

/// Checks a configuration's dimension, finiteness and bounds (for start and goal).
pub fn check_configuration<V: Validator>(v: &V, what: &str, q: &[f64], hint: &str) -> Result<()> {
    if q.len() != v.dim() {
        return Err(PlanError::WrongDimension { what: what.into(), expected: v.dim(), got: q.len() });
    }
    if let Some(index) = q.iter().position(|x| !x.is_finite()) {
        return Err(PlanError::NonFinite { what: what.into(), index });
    }
    for (index, ((&value, &lower), &upper)) in q.iter().zip(v.lower()).zip(v.upper()).enumerate() {
        if value < lower || value > upper {
            return Err(PlanError::OutOfBounds { what: what.into(), index, value, lower, upper, hint: hint.into() });
        }
    }
    Ok(())
}

/// Most worker threads a batch may ask for.
pub const MAX_THREADS: usize = 256;

/// The number of threads to use: `threads`, else `VLMPLAN_NUM_THREADS`, else all cores.
pub fn resolve_threads(threads: Option<usize>) -> Result<usize> {
    let check = |t: usize, what: &str| {
        if t == 0 || t > MAX_THREADS {
            Err(PlanError::InvalidSettings(format!("{what} must be between 1 and {MAX_THREADS}, got {t}")))
        } else {
            Ok(t)
        }
    };
    if let Some(t) = threads {
        return check(t, "threads");
    }
    if let Ok(s) = std::env::var("VLMPLAN_NUM_THREADS") {
        return match s.trim().parse::<usize>() {
            Ok(t) => check(t, "VLMPLAN_NUM_THREADS"),
            _ => Err(PlanError::InvalidSettings(format!("VLMPLAN_NUM_THREADS must be a positive integer, got '{s}'"))),
        };
    }
    Ok(std::thread::available_parallelism().map_or(1, |n| n.get()).min(MAX_THREADS))
}

/// Runs every spec from `start` to `goal` on `threads` threads. `time_limit` bounds the whole
/// batch: runs still going stop with `Timeout`, runs not yet started end at once as `Timeout`.
/// `cancel` stops every run (status `Cancelled`).
#[allow(clippy::too_many_arguments)]
pub fn run_batch<V: Validator>(
    v: &V,
    start: &[f64],
    goal: &[f64],
    specs: &[RunSpec],
    seed: u64,
    threads: Option<usize>,
    time_limit: Option<Duration>,
    cancel: Option<&AtomicBool>,
) -> Result<Vec<RunResult>> {
    run_batch_with(v, start, goal, specs, seed, threads, time_limit, cancel, None, None)
}

/// A check the calling thread of [`run_batch_with`] makes about every [`Poll::EVERY`] while
/// the batch runs, whether it plans itself (one thread) or waits for the workers: once it returns
/// true, every run stops as `Cancelled` (the binding's Ctrl-C check, which only the main thread
/// can make).
pub type PollFn<'a> = &'a (dyn Fn() -> bool + Sync);

/// [`run_batch`], and `trail` of every solved path computed by the worker that planned it (in
/// parallel, outside the run's `seconds`), in [`RunResult::trail`], and `poll` made by the
/// calling thread (see [`PollFn`]).
#[allow(clippy::too_many_arguments)]
pub fn run_batch_with<V: Validator>(
    v: &V,
    start: &[f64],
    goal: &[f64],
    specs: &[RunSpec],
    seed: u64,
    threads: Option<usize>,
    time_limit: Option<Duration>,
    cancel: Option<&AtomicBool>,
    trail: Option<TrailFn<'_>>,
    poll: Option<PollFn<'_>>,
) -> Result<Vec<RunResult>> {
    let threads = resolve_threads(threads)?;
    let poll = poll.map(Poll::new);
    // The workers' stop, and the calling thread's (it makes the poll when it works itself).
    let stop = Stop { deadline: time_limit.map(|l| Instant::now() + l), cancel, poll: poll.as_ref(), polls: false };
    let here = Stop { polls: true, ..stop };
    let run_one = |(index, spec): (usize, &RunSpec), roadmaps: &[(PrmSettings, Roadmap)], stop: Stop| {
        let run_seed = derive_seed(seed, index as u64);
        v.forget(); // a run answers the same on whichever thread, after whatever ran there
        let outcome = if let Some(status) = stop.check() {
            PlanOutcome {
                status,
                path: Vec::new(),
                iterations: 0,
                cost: f64::NAN,
                seconds: 0.0,
                unsmoothed: Vec::new(),
            }
        } else {
            match spec {
                RunSpec::BiRrt(s) => birrt::plan(v, start, goal, s, run_seed, stop),
                RunSpec::Prm(s, c) => match roadmaps.iter().find(|(t, _)| t == s) {
                    Some((_, map)) => prm::plan_on(v, map, *c, s, run_seed, stop),
                    None => prm::plan(v, start, goal, *c, s, run_seed, stop),
                },
            }
        };
        let trail = match trail {
            Some(f) if outcome.status == PlanStatus::Solved => Some(f(&outcome.path)),
            _ => None,
        };
        RunResult { index, seed: run_seed, outcome, trail }
    };
    // One roadmap per distinct PRM settings, in order of first use, seeded with the first
    // MAX_SEED_PATHS paths the BiRRT runs found in run order (as their trees found them).
    let birrts: Vec<usize> = (0..specs.len()).filter(|&i| matches!(specs[i], RunSpec::BiRrt(_))).collect();
    let mut roadmaps: Vec<(PrmSettings, Roadmap)> = Vec::new();
    for spec in specs {
        if let RunSpec::Prm(s, _) = spec {
            if !roadmaps.iter().any(|(t, _)| t == s) {
                let map_seed = derive_seed(seed, ROADMAP_STREAM - roadmaps.len() as u64);
                let map = Roadmap::new(start, goal, s, map_seed);
                roadmaps.push((s.clone(), if birrts.is_empty() { map } else { map.expecting_seed_paths() }));
            }
        }
    }
    // The queue every thread takes its next item from: each roadmap's first level (which no seed
    // path enters; its outcome is the PRM runs' to report), the BiRRT runs, then the PRM runs, each
    // in run order. A PRM run starts as soon as a thread is free; one that needs a level beyond
    // the first waits for the seed paths (outside the roadmap's lock, and not on its own clock),
    // which are known once the BiRRT runs before the fifth solved one (in run order) have
    // finished. One thread takes the items in queue order.
    let queue: Vec<Option<usize>> = (0..roadmaps.len())
        .map(|_| None)
        .chain(birrts.iter().map(|&i| Some(i)))
        .chain((0..specs.len()).filter(|&i| matches!(specs[i], RunSpec::Prm(..))).map(Some))
        .collect();
    let slots: Vec<OnceLock<RunResult>> = specs.iter().map(|_| OnceLock::new()).collect();
    let next = AtomicUsize::new(0);
    // Offers the seed paths once the finished BiRRT runs determine them (or none, `give_up`: a
    // run panicked and the batch fails, but no run may wait for them forever). Under a lock, so
    // that the last BiRRT run to finish sees every other one's result.
    let offering = Mutex::new(());
    let offer_seeds = |give_up: bool| {
        let _guard = offering.lock().unwrap_or_else(|e| e.into_inner());
        if roadmaps.iter().all(|(_, m)| m.has_seed_paths()) {
            return;
        }
        let mut paths = Vec::new();
        if !give_up {
            for &i in &birrts {
                let Some(r) = slots[i].get() else { return };
                if r.outcome.status == PlanStatus::Solved {
                    let o = &r.outcome;
                    paths.push(if o.unsmoothed.is_empty() { &o.path } else { &o.unsmoothed }.clone());
                    if paths.len() == prm::MAX_SEED_PATHS {
                        break;
                    }
                }
            }
        }
        for (_, map) in &roadmaps {
            map.offer_seed_paths(paths.clone());
        }
    };
    // The first panic of a run (raised again once every thread has stopped).
    let panicked: Mutex<Option<Box<dyn std::any::Any + Send>>> = Mutex::new(None);
    let work = |stop: Stop| loop {
        let k = next.fetch_add(1, AtomicOrdering::Relaxed);
        let Some(&item) = queue.get(k) else { break };
        let done = std::panic::catch_unwind(AssertUnwindSafe(|| match item {
            None => {
                let (s, map) = &roadmaps[k];
                v.forget(); // the level is the same whichever thread builds it, after whatever ran there
                let _ = map.level(v, 0, &stop.with_limit(s.time_limit));
                v.forget();
            }
            Some(i) => {
                let _ = slots[i].set(run_one((i, &specs[i]), &roadmaps, stop));
                if matches!(specs[i], RunSpec::BiRrt(_)) {
                    offer_seeds(false);
                }
            }
        }));
        if let Err(payload) = done {
            panicked.lock().unwrap_or_else(|e| e.into_inner()).get_or_insert(payload);
            offer_seeds(true);
        }
    };
    // Fresh threads each batch: on Linux a sleeping pool worker woken by the thread that queued
    // work tends to be woken on that busy CPU and only migrates milliseconds later (measured here:
    // the second of two workers of a kept pool started 2 ms late, i.e. after the first had
    // finished), while a new thread starts on an idle CPU in ~30 µs. This thread only waits (and
    // makes the poll): working on it too, the new threads shared its CPU (2.6 -> 3.7 ms for 50 PRM
    // runs on 2). And no thread sleeps within a batch: with one queue for all its items none waits
    // for a phase to end (with rayon, a worker that ran out of BiRRT runs slept until the PRM runs
    // began, and waking it took ~1 ms in one batch of ten on this VM). A thread the system will
    // not start is done without (fewer threads give the same results); with none, or with one
    // thread asked for or one item to run, this one works (no thread is started for it: starting
    // and ending one cost ~0.2 ms on this VM, a tenth of a navigation batch).
    let started = if threads.min(queue.len()) <= 1 {
        0
    } else {
        let running = Mutex::new(0usize);
        let finished = Condvar::new();
        let count = |delta: isize| {
            let mut n = running.lock().unwrap_or_else(|e| e.into_inner());
            *n = n.wrapping_add_signed(delta);
            if *n == 0 {
                finished.notify_all();
            }
        };
        std::thread::scope(|scope| {
            let mut started = 0;
            for t in 0..threads.min(queue.len()) {
                count(1);
                let job = || {
                    // counted out however the worker ends (the wait below must not outlive it)
                    let _out = OnDrop(|| count(-1));
                    work(stop);
                };
                match std::thread::Builder::new().name(format!("vlmplan-{t}")).spawn_scoped(scope, job) {
                    Ok(_) => started += 1,
                    Err(_) => {
                        count(-1);
                        break;
                    }
                }
            }
            // Wait for the workers, making the poll meanwhile (the scope joins them after).
            if let Some(p) = &poll {
                let mut n = running.lock().unwrap_or_else(|e| e.into_inner());
                while *n > 0 {
                    let (guard, waited) = finished.wait_timeout(n, Poll::EVERY).unwrap_or_else(|e| e.into_inner());
                    n = guard;
                    if waited.timed_out() && *n > 0 {
                        drop(n);
                        p.fire_now();
                        n = running.lock().unwrap_or_else(|e| e.into_inner());
                    }
                }
            }
            started
        })
    };
    if started == 0 {
        work(here);
    }
    if let Some(payload) = panicked.into_inner().unwrap_or_else(|e| e.into_inner()) {
        std::panic::resume_unwind(payload);
    }
    let mut results = Vec::with_capacity(specs.len());
    for (i, slot) in slots.into_iter().enumerate() {
        results.push(
            slot.into_inner().ok_or_else(|| PlanError::Internal(format!("run {i} of the batch gave no result")))?,
        );
    }
    results.sort_by_key(|r| r.index);
    Ok(results)
}

/// Runs its closure when dropped.
struct OnDrop<F: Fn()>(F);

impl<F: Fn()> Drop for OnDrop<F> {
    fn drop(&mut self) {
        (self.0)()
    }
}

/// `true` when every run of the batch was cancelled or stopped by the batch's deadline.
pub fn all_failed(results: &[RunResult]) -> bool {
    results.iter().all(|r| r.outcome.status != PlanStatus::Solved)
}
