//! `plan`: a batch of planner runs on the core's batch threads with the GIL released, Ctrl-C
//! checked every 50 ms; its results as frozen `RunResult`s with a `PlanStatus`.

use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

use numpy::{PyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use vlmplan_core::batch::{check_configuration, run_batch_with, PollFn, RunResult, RunSpec, TrailFn};
use vlmplan_core::planner::birrt::BiRrtSettings;
use vlmplan_core::planner::prm::{PrmCost, PrmSettings};
use vlmplan_core::planner::{PlanStatus, Poll};
use vlmplan_core::validity::Validator;
use vlmplan_core::{path, PlanError};

use crate::conversions::{check_step, to_array2, BatchTimeLimit, Seed, Threads};
use crate::errors::{plan_error, settings_error, PyPlanError};
use crate::settings::{PyBiRrtSettings, PyPrmSettings};
use crate::worlds::{AnyWorld, World};

/// The run names `plan` accepts ("prm" alone is "prm:shortest").
pub(crate) fn planner_names() -> Vec<String> {
    let mut names = vec!["birrt".to_string(), "prm".to_string()];
    names.extend(PrmCost::ALL.iter().map(|c| format!("prm:{}", c.as_str())));
    names
}

/// The PRM edge costs, in the order "prm" runs cycle through them.
pub(crate) fn prm_cost_names() -> Vec<&'static str> {
    PrmCost::ALL.iter().map(|c| c.as_str()).collect()
}

// ------------------------------------------------------------------------------ results

/// How a run ended.
#[pyclass(name = "PlanStatus", module = "vlmplan._core", frozen, eq, hash)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) enum PyPlanStatus {
    /// A path was found.
    #[pyo3(name = "SOLVED")]
    Solved,
    /// The time limit (the run's or the batch's) was reached first.
    #[pyo3(name = "TIMEOUT")]
    Timeout,
    /// The iteration (BiRRT) or sample (PRM) limit was reached first.
    #[pyo3(name = "LIMIT_REACHED")]
    LimitReached,
    /// Cancelled from outside (Ctrl-C).
    #[pyo3(name = "CANCELLED")]
    Cancelled,
}

impl From<PlanStatus> for PyPlanStatus {
    fn from(s: PlanStatus) -> Self {
        match s {
            PlanStatus::Solved => PyPlanStatus::Solved,
            PlanStatus::Timeout => PyPlanStatus::Timeout,
            PlanStatus::LimitReached => PyPlanStatus::LimitReached,
            PlanStatus::Cancelled => PyPlanStatus::Cancelled,
        }
    }
}

impl From<PyPlanStatus> for PlanStatus {
    fn from(s: PyPlanStatus) -> Self {
        match s {
            PyPlanStatus::Solved => PlanStatus::Solved,
            PyPlanStatus::Timeout => PlanStatus::Timeout,
            PyPlanStatus::LimitReached => PlanStatus::LimitReached,
            PyPlanStatus::Cancelled => PlanStatus::Cancelled,
        }
    }
}

impl PyPlanStatus {
    fn member_name(self) -> &'static str {
        match self {
            PyPlanStatus::Solved => "SOLVED",
            PyPlanStatus::Timeout => "TIMEOUT",
            PyPlanStatus::LimitReached => "LIMIT_REACHED",
            PyPlanStatus::Cancelled => "CANCELLED",
        }
    }
    /// The class attribute itself (`PlanStatus.SOLVED`), so `is` comparisons hold.
    fn member<'py>(self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.get_type::<PyPlanStatus>().getattr(self.member_name())
    }
}

#[pymethods]
impl PyPlanStatus {
    /// "SOLVED", "TIMEOUT", "LIMIT_REACHED" or "CANCELLED".
    #[getter]
    fn name(&self) -> &'static str {
        self.member_name()
    }
    /// "solved", "timeout", "limit_reached" or "cancelled" (the status in records).
    #[getter]
    fn value(&self) -> &'static str {
        PlanStatus::from(*self).as_str()
    }
    fn __str__(&self) -> &'static str {
        self.value()
    }
    /// Pickles as `getattr(PlanStatus, name)`: the same member comes back.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let getattr = py.import("builtins")?.getattr("getattr")?;
        (getattr, (py.get_type::<PyPlanStatus>(), self.member_name())).into_pyobject(py)
    }
}

/// One planner run of a batch: how it was made, how it ended and its path.
#[pyclass(name = "RunResult", module = "vlmplan._core", frozen)]
pub(crate) struct PyRunResult {
    /// Position of the run in the batch (results come back in run order).
    #[pyo3(get)]
    index: usize,
    /// The run name as given ("birrt", "prm:circular", ...).
    #[pyo3(get)]
    run: String,
    /// "birrt" or "prm".
    #[pyo3(get)]
    planner: &'static str,
    /// The cost the planner minimised: "length" (BiRRT) or the PRM cost.
    #[pyo3(get)]
    cost_name: &'static str,
    /// The run's own seed, derived from the batch seed and the index.
    #[pyo3(get)]
    seed: u64,
    status: PyPlanStatus,
    /// float64 (m, dof), from the start to the goal; empty (0, dof) unless solved.
    #[pyo3(get)]
    path: Py<PyArray2<f64>>,
    /// Length of the path in configuration space (0 unless solved).
    #[pyo3(get)]
    length: f64,
    /// The planner's cost of the path (NaN unless solved).
    #[pyo3(get)]
    cost: f64,
    #[pyo3(get)]
    seconds: f64,
    /// BiRRT iterations, or PRM roadmap samples.
    #[pyo3(get)]
    iterations: usize,
    /// float64 (m', 3): the tool point along the path densified to `trail_step` (`plan` with
    /// `trail_step` on an ArmWorld, solved runs); else None.
    #[pyo3(get)]
    trail: Option<Py<PyArray2<f64>>>,
}

#[pymethods]
impl PyRunResult {
    #[getter]
    fn status<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.status.member(py)
    }
    fn __repr__(&self, py: Python<'_>) -> String {
        format!(
            "RunResult(index={}, run='{}', seed={}, status=PlanStatus.{}, waypoints={}, length={}, seconds={})",
            self.index,
            self.run,
            self.seed,
            self.status.member_name(),
            self.path.bind(py).shape()[0],
            self.length,
            self.seconds,
        )
    }
}

fn run_result(
    py: Python<'_>,
    r: RunResult,
    run: String,
    planner: &'static str,
    cost_name: &'static str,
    dim: usize,
) -> PyResult<PyRunResult> {
    let o = r.outcome;
    let trail = match r.trail {
        Some(t) => Some(to_array2(py, t, 3)?.unbind()),
        None => None,
    };
    Ok(PyRunResult {
        trail,
        index: r.index,
        run,
        planner,
        cost_name,
        seed: r.seed,
        status: o.status.into(),
        length: path::length(&o.path, dim),
        cost: o.cost,
        seconds: o.seconds,
        iterations: o.iterations,
        path: to_array2(py, o.path, dim)?.unbind(),
    })
}

// ------------------------------------------------------------------------------ plan

/// Parses run names: "birrt", "prm" (= "prm:shortest"), "prm:sinusoidal", "prm:circular".
fn run_specs(runs: &[String], birrt: &BiRrtSettings, prm: &PrmSettings) -> PyResult<Vec<RunSpec>> {
    runs.iter()
        .map(|name| {
            let (planner, cost) = name.split_once(':').unwrap_or((name.as_str(), ""));
            match planner {
                "birrt" if cost.is_empty() => Ok(RunSpec::BiRrt(birrt.clone())),
                "prm" => {
                    let cost = if cost.is_empty() { "shortest" } else { cost };
                    let c = PrmCost::parse(cost).ok_or_else(|| {
                        let costs: Vec<String> = prm_cost_names().iter().map(|c| c.to_string()).collect();
                        settings_error(format!("unknown PRM cost '{cost}'; use {}", one_of(&costs)))
                    })?;
                    Ok(RunSpec::Prm(prm.clone(), c))
                }
                _ => {
                    let names: Vec<String> = planner_names().iter().map(|n| format!("'{n}'")).collect();
                    Err(settings_error(format!("unknown planner '{name}'; use {}", one_of(&names))))
                }
            }
        })
        .collect()
}

/// "a, b or c".
fn one_of(names: &[String]) -> String {
    match names.split_last() {
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
        None => String::new(),
    }
}

/// The checked inputs of one batch, whatever the world.
struct Batch {
    start: Vec<f64>,
    goal: Vec<f64>,
    specs: Vec<RunSpec>,
    seed: u64,
    threads: Option<usize>,
    time_limit: Option<Duration>,
    /// Compute each solved path's trail at this step ([`World::trail`]).
    trail_step: Option<f64>,
}

impl Batch {
    /// Checks the endpoints, then runs the batch with the GIL released. Ctrl-C reaches Python
    /// on its main thread only, so only there is it checked (about every 50 ms; if pressed, the
    /// runs are cancelled and KeyboardInterrupt is raised):
    /// - on the main thread with no other Python thread alive (a script, a dataset worker), the
    ///   batch runs here (with one thread; with more, this thread waits for the workers) and
    ///   this thread takes the GIL for each check: nobody else wants it;
    /// - on the main thread beside other Python threads, a planning thread runs the batch while
    ///   this one waits and checks, so the planners never wait for the GIL;
    /// - on another thread there is nothing to check: the batch runs here.
    fn run<W: World>(self, py: Python<'_>, world: Arc<W>) -> PyResult<Vec<RunResult>> {
        validate_endpoints(&*world, &self.start, &self.goal)?;
        let threading = py.import("threading")?;
        let on_main = threading.call_method0("current_thread")?.is(&threading.call_method0("main_thread")?);
        if on_main && threading.call_method0("active_count")?.extract::<usize>()? > 1 {
            return self.run_beside(py, world);
        }
        let interrupted: Mutex<Option<PyErr>> = Mutex::new(None);
        // `try_attach`: none once the interpreter is finalizing, and then the runs stop
        let poll = || match Python::try_attach(|py| py.check_signals()) {
            Some(Ok(())) => false,
            Some(Err(e)) => {
                *interrupted.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
                true
            }
            None => true,
        };
        let result = py.detach(|| self.plan_on(&*world, None, on_main.then_some(&poll as PollFn<'_>)));
        if let Some(e) = interrupted.into_inner().unwrap_or_else(|e| e.into_inner()) {
            return Err(e);
        }
        Ok(result.map_err(PyPlanError::from)?)
    }

    /// The batch on this thread (and its workers), each solved path's trail computed by the
    /// thread that planned it; a planner panic becomes an `Internal` error.
    fn plan_on<W: World>(
        &self,
        w: &W,
        cancel: Option<&AtomicBool>,
        poll: Option<PollFn<'_>>,
    ) -> Result<Vec<RunResult>, PlanError> {
        let trail = self.trail_step.map(|step| move |p: &[f64]| w.trail(p, step).unwrap_or_default());
        let hook = trail.as_ref().map(|f| f as TrailFn<'_>);
        std::panic::catch_unwind(AssertUnwindSafe(|| {
            run_batch_with(
                w,
                &self.start,
                &self.goal,
                &self.specs,
                self.seed,
                self.threads,
                self.time_limit,
                cancel,
                hook,
                poll,
            )
        }))
        .unwrap_or_else(|payload| Err(panicked(&*payload)))
    }

    /// [`Self::run`] on a planning thread while this (main) thread waits and checks for Ctrl-C.
    fn run_beside<W: World>(self, py: Python<'_>, world: Arc<W>) -> PyResult<Vec<RunResult>> {
        let cancel = Arc::new(AtomicBool::new(false));
        let (result, interrupted) = py.detach(|| {
            let (tx, rx) = mpsc::channel();
            let flag = cancel.clone();
            let worker = std::thread::Builder::new().name("vlmplan-batch".into()).spawn(move || {
                let _ = tx.send(self.plan_on(&*world, Some(&flag), None));
            });
            let worker = match worker {
                Ok(w) => w,
                Err(e) => return (Err(PlanError::Internal(format!("cannot start the planning thread: {e}"))), None),
            };
            let mut interrupted: Option<PyErr> = None;
            let result = loop {
                match rx.recv_timeout(Poll::EVERY) {
                    Ok(r) => break r,
                    Err(mpsc::RecvTimeoutError::Timeout) => {
                        if interrupted.is_none() {
                            if let Some(Err(e)) = Python::try_attach(|py| py.check_signals()) {
                                cancel.store(true, Ordering::Relaxed);
                                interrupted = Some(e);
                            }
                        }
                    }
                    Err(mpsc::RecvTimeoutError::Disconnected) => {
                        break Err(PlanError::Internal("the planning job stopped without a result".into()))
                    }
                }
            };
            let _ = worker.join();
            (result, interrupted)
        });
        if let Some(e) = interrupted {
            return Err(e);
        }
        Ok(result.map_err(PyPlanError::from)?)
    }
}

/// The error of a batch whose planner panicked (its message kept).
fn panicked(payload: &(dyn std::any::Any + Send)) -> PlanError {
    let why = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a planner panicked".into());
    PlanError::Internal(format!("the planning job stopped without a result: {why}"))
}

/// Start and goal: dimension, finiteness, bounds, and free (else a `CollisionError` naming
/// what they touch), and clear of the margin motions keep (else a `CollisionError` naming what
/// is too close and how far it is).
fn validate_endpoints<W: World>(w: &W, start: &[f64], goal: &[f64]) -> PyResult<()> {
    let hint = w.bounds_hint();
    for (what, q) in [("start", start), ("goal", goal)] {
        check_configuration(w, what, q, &hint).map_err(PyPlanError::from)?;
        if !w.is_free(q) {
            let names = w.collisions(q);
            let object = if names.is_empty() { "an obstacle".to_string() } else { names.join(", ") };
            return Err(plan_error(PlanError::InCollision { what: what.into(), object }));
        }
        if let Some((object, distance, margin)) = w.margin_violation(q) {
            // Touching within the distance tolerance is contact; closer than a margin is its own error.
            return Err(plan_error(if margin > 0.0 {
                PlanError::WithinMargin { what: what.into(), object, distance, margin }
            } else {
                PlanError::InCollision { what: what.into(), object }
            }));
        }
    }
    Ok(())
}

/// Plans `runs` (run names) from start to goal in `world` (a NavWorld or ArmWorld); one
/// `RunResult` per run, in run order. Settings default to `BiRrtSettings()` / `PrmSettings()`.
/// `trail_step` (ArmWorld only): also compute each solved path's trail, `ArmWorld.trail(path,
/// trail_step)`, on the thread that planned it.
#[pyfunction]
#[pyo3(
    signature = (world, start, goal, runs, *, seed=Seed(0), threads=None, time_limit=None, birrt=None, prm=None, trail_step=None),
    text_signature = "(world, start, goal, runs, *, seed=0, threads=None, time_limit=None, birrt=None, prm=None, trail_step=None)"
)]
#[allow(clippy::too_many_arguments)] // the Python signature: keyword arguments of one call
pub(crate) fn plan(
    py: Python<'_>,
    world: &Bound<'_, PyAny>,
    start: Vec<f64>,
    goal: Vec<f64>,
    runs: Vec<String>,
    seed: Seed,
    threads: Option<Threads>,
    time_limit: Option<BatchTimeLimit>,
    birrt: Option<PyRef<'_, PyBiRrtSettings>>,
    prm: Option<PyRef<'_, PyPrmSettings>>,
    trail_step: Option<f64>,
) -> PyResult<Vec<PyRunResult>> {
    if let Some(step) = trail_step {
        check_step(step)?;
    }
    let birrt = birrt.map_or_else(BiRrtSettings::default, |s| s.inner.clone());
    let prm = prm.map_or_else(PrmSettings::default, |s| s.inner.clone());
    let specs = run_specs(&runs, &birrt, &prm)?;
    let made_by: Vec<_> = specs.iter().map(|s| (s.planner_name(), s.cost_name())).collect();
    let batch = Batch {
        start,
        goal,
        specs,
        seed: seed.0,
        threads: threads.map(|t| t.0),
        time_limit: time_limit.and_then(|t| t.0),
        trail_step,
    };
    let (dim, results) = match AnyWorld::from_py(world)? {
        AnyWorld::Nav(_) if trail_step.is_some() => {
            return Err(settings_error("trail_step applies to an ArmWorld (a navigation path is its own trail)"))
        }
        AnyWorld::Nav(w) => (w.dim(), batch.run(py, w)?),
        AnyWorld::Arm(w) => (w.dim(), batch.run(py, w)?),
    };
    results
        .into_iter()
        .zip(runs)
        .zip(made_by)
        .map(|((r, run), (planner, cost_name))| run_result(py, r, run, planner, cost_name, dim))
        .collect()
}
