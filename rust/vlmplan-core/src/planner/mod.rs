//! Planners: [`birrt`] (RRT-Connect) and [`prm`] (lazy PRM + Dijkstra with shaped edge costs),
//! and [`smooth`] (seeded shortcut smoothing). Each has a plain settings struct; "no path within
//! the limits" is a [`PlanStatus`], not an error.

pub mod birrt;
pub mod nn;
pub mod prm;
pub mod smooth;

use std::sync::atomic::{AtomicBool, Ordering};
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

/// When a run must stop: a deadline and a shared cancel flag.
#[derive(Clone, Copy)]
pub struct Stop<'a> {
    pub deadline: Option<Instant>,
    pub cancel: Option<&'a AtomicBool>,
}

impl<'a> Stop<'a> {
    pub fn never() -> Self {
        Stop { deadline: None, cancel: None }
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
        Stop { deadline, cancel: self.cancel }
    }
    /// `Some(status)` when the run must stop now.
    pub fn check(&self) -> Option<PlanStatus> {
        if self.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return Some(PlanStatus::Cancelled);
        }
        if self.deadline.is_some_and(|d| Instant::now() >= d) {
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
