//! Planners: [`birrt`] (RRT-Connect) and [`prm`] (lazy PRM + Dijkstra with shaped edge costs),
//! and [`smooth`] (seeded shortcut smoothing). Each has a plain settings struct; "no path within
//! the limits" is a [`PlanStatus`], not an error.

pub mod birrt;
pub mod nn;
pub mod prm;
pub mod smooth;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanStatus {
    /// A path was found.
    Solved,
    /// The time limit (the run's or the batch's) was reached first.
    Timeout,
    /// The iteration (BiRRT) or sample (PRM) limit was reached first.
    LimitReached,
    /// Cancelled from outside (Ctrl-C).
    Cancelled,
}

impl PlanStatus {
    pub fn as_str(&self) -> &'static str {
        match self {
            PlanStatus::Solved => "solved",
            PlanStatus::Timeout => "timeout",
            PlanStatus::LimitReached => "limit_reached",
            PlanStatus::Cancelled => "cancelled",
        }
    }
}

/// The result of one planner run.
#[derive(Debug, Clone)]
pub struct PlanOutcome {
    pub status: PlanStatus,
    /// Flat waypoints (`dim` per waypoint); empty unless solved. Starts exactly at the start and
    /// ends exactly at the goal.
    pub path: Vec<f64>,
    /// BiRRT iterations, or PRM roadmap samples.
    pub iterations: usize,
    /// The planner's cost of the path (its length for BiRRT and PRM `shortest`).
    pub cost: f64,
    pub seconds: f64,
    /// BiRRT with smoothing: the path as the trees found it, before smoothing (the batch seeds
    /// its PRM roadmaps with these: they keep the trees' waypoints). Empty otherwise.
    pub unsmoothed: Vec<f64>,
}

impl PlanOutcome {
    pub fn failed(status: PlanStatus, iterations: usize, started: Instant) -> Self {
        PlanOutcome {
            status,
            path: Vec::new(),
            iterations,
            cost: f64::NAN,
            seconds: started.elapsed().as_secs_f64(),
            unsmoothed: Vec::new(),
        }
    }
}

/// A check that only one thread can make (the binding's Ctrl-C check: Python reads its signals on
/// the main thread alone), made by that thread about every [`Poll::EVERY`] while it plans or
/// waits for a batch. Once it has returned true, every run that shares the poll stops as
/// cancelled, on whichever thread.
pub struct Poll<'a> {
    check: &'a (dyn Fn() -> bool + Sync),
    started: Instant,
    /// Nanoseconds after `started` when the owner checks next.
    next: AtomicU64,
    fired: AtomicBool,
}

impl<'a> Poll<'a> {
    /// How often the owning thread makes the check.
    pub const EVERY: Duration = Duration::from_millis(50);

    /// A poll whose check `check` is made by the thread whose [`Stop`] says it `polls`.
    pub fn new(check: &'a (dyn Fn() -> bool + Sync)) -> Self {
        Poll {
            check,
            started: Instant::now(),
            next: AtomicU64::new(Self::EVERY.as_nanos() as u64),
            fired: AtomicBool::new(false),
        }
    }
    /// Has the check returned true? Makes it when it is due at `now`.
    fn fired_at(&self, now: Instant) -> bool {
        if self.fired.load(Ordering::Relaxed) {
            return true;
        }
        let t = now.saturating_duration_since(self.started).as_nanos() as u64;
        if t < self.next.load(Ordering::Relaxed) {
            return false;
        }
        self.next.store(t + Self::EVERY.as_nanos() as u64, Ordering::Relaxed);
        self.fire_now()
    }
    /// Makes the check now (the owning thread, waiting for others).
    pub fn fire_now(&self) -> bool {
        if !self.fired.load(Ordering::Relaxed) && (self.check)() {
            self.fired.store(true, Ordering::Relaxed);
        }
        self.fired.load(Ordering::Relaxed)
    }
    /// Has the check returned true?
    pub fn fired(&self) -> bool {
        self.fired.load(Ordering::Relaxed)
    }
}

/// When a run must stop: a deadline, a shared cancel flag and a shared poll.
#[derive(Clone, Copy)]
pub struct Stop<'a> {
    pub deadline: Option<Instant>,
    pub cancel: Option<&'a AtomicBool>,
    pub poll: Option<&'a Poll<'a>>,
    /// This thread makes the poll's check when it is due (one thread only: the one that can);
    /// the others only see whether it has returned true.
    pub polls: bool,
}

impl<'a> Stop<'a> {
    pub fn never() -> Self {
        Stop { deadline: None, cancel: None, poll: None, polls: false }
    }
    /// The tighter of this stop and a time limit from now.
    pub fn with_limit(self, limit: Option<Duration>) -> Self {
        self.with_deadline(limit.map(|l| Instant::now() + l))
    }
    /// The tighter of this stop and a deadline of its own.
    pub fn with_deadline(self, own: Option<Instant>) -> Self {
        let deadline = match (self.deadline, own) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        Stop { deadline, ..self }
    }
    /// `Some(status)` when the run must stop now.
    pub fn check(&self) -> Option<PlanStatus> {
        if self.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return Some(PlanStatus::Cancelled);
        }
        if self.deadline.is_none() && !self.polls {
            return self.poll.is_some_and(|p| p.fired()).then_some(PlanStatus::Cancelled);
        }
        let now = Instant::now();
        if self.poll.is_some_and(|p| if self.polls { p.fired_at(now) } else { p.fired() }) {
            return Some(PlanStatus::Cancelled);
        }
        if self.deadline.is_some_and(|d| now >= d) {
            return Some(PlanStatus::Timeout);
        }
        None
    }
}

/// Squared Euclidean distance.
#[inline]
pub(crate) fn dist2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}
