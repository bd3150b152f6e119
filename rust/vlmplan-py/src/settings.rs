//! Planner settings as frozen Python classes, `BiRrtSettings` and `PrmSettings`, validated here
//! once: keyword fields (unknown names and bad values are a `SettingsError` naming the field),
//! `replace(**changes)` for a changed copy, `to_dict()`, equality, hashing and pickling.

use std::fmt::Display;
use std::hash::{Hash, Hasher};
use std::time::Duration;

use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyTuple};

use vlmplan_core::planner::birrt::BiRrtSettings;
use vlmplan_core::planner::prm::PrmSettings;

use crate::conversions::{seconds, show};
use crate::errors::settings_error;

/// Most shortcut attempts a run may ask for.
const MAX_SHORTCUT_ITERATIONS: i64 = 1_000_000;

/// One keyword field being read: its errors name `owner.name`.
struct Field<'a, 'py> {
    owner: &'static str,
    name: &'a str,
    value: &'a Bound<'py, PyAny>,
}

impl Field<'_, '_> {
    fn err(&self, problem: impl Display) -> PyErr {
        settings_error(format!("{}.{} {problem}", self.owner, self.name))
    }
    /// A finite number (an int or float, not a bool).
    fn number(&self) -> PyResult<f64> {
        let fail = || self.err(format!("must be a number, got {}", show(self.value)));
        if self.value.is_instance_of::<PyBool>() {
            return Err(fail());
        }
        let x: f64 = self.value.extract().map_err(|_| fail())?;
        if !x.is_finite() {
            return Err(self.err(format!("must be finite, got {x}")));
        }
        Ok(x)
    }
    fn positive(&self) -> PyResult<f64> {
        let x = self.number()?;
        if x <= 0.0 {
            return Err(self.err(format!("must be positive, got {x}")));
        }
        Ok(x)
    }
    /// A positive number of seconds, or None for no limit.
    fn time_limit(&self) -> PyResult<Option<Duration>> {
        if self.value.is_none() {
            return Ok(None);
        }
        Ok(seconds(self.positive()?))
    }
    fn integer(&self, expected: &str) -> PyResult<i64> {
        let fail = || self.err(format!("must be {expected}, got {}", show(self.value)));
        if self.value.is_instance_of::<PyBool>() {
            return Err(fail());
        }
        self.value.extract().map_err(|_| fail())
    }
    /// An integer of at least 1.
    fn count(&self) -> PyResult<usize> {
        let n = self.integer("an integer between 1 and 2**63")?;
        if n < 1 {
            return Err(self.err(format!("must be at least 1, got {n}")));
        }
        Ok(n as usize)
    }
    fn shortcut_iterations(&self) -> PyResult<usize> {
        let n = self.integer("an integer")?;
        if !(0..=MAX_SHORTCUT_ITERATIONS).contains(&n) {
            return Err(self.err(format!("must be between 0 and {MAX_SHORTCUT_ITERATIONS}, got {n}")));
        }
        Ok(n as usize)
    }
    /// True or False (a Python or numpy bool).
    fn flag(&self) -> PyResult<bool> {
        self.value.extract().map_err(|_| self.err(format!("must be True or False, got {}", show(self.value))))
    }
}

/// The parts both settings classes share; each class's Python methods call these.
trait Settings: Clone + Sized {
    /// The planner's name, the prefix of every message ("birrt.step_size must be ...").
    const OWNER: &'static str;
    /// Field names in their order (constructor, `to_dict`, `repr`).
    const FIELDS: &'static [&'static str];
    /// Sets one (known) field from its Python value.
    fn set(&mut self, field: &Field<'_, '_>) -> PyResult<()>;
    /// Cross-field rules, applied after every field is set.
    fn finish(self) -> Self {
        self
    }
    /// The fields' values as Python objects, in [`Self::FIELDS`] order.
    fn values<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyAny>>>;
}

/// `base` with `changes` applied: unknown names first, then every value checked.
fn updated<S: Settings>(base: &S, changes: Option<&Bound<'_, PyDict>>) -> PyResult<S> {
    let Some(changes) = changes else { return Ok(base.clone()) };
    for key in changes.keys() {
        let name: String =
            key.extract().map_err(|_| settings_error(format!("{} setting names must be strings", S::OWNER)))?;
        if !S::FIELDS.contains(&name.as_str()) {
            return Err(unknown::<S>(&name));
        }
    }
    let mut s = base.clone();
    for (key, value) in changes.iter() {
        let name: String = key.extract()?;
        s.set(&Field { owner: S::OWNER, name: &name, value: &value })?;
    }
    Ok(s.finish())
}

fn unknown<S: Settings>(name: &str) -> PyErr {
    settings_error(format!("{} has no setting '{name}'; known: {}", S::OWNER, S::FIELDS.join(", ")))
}

fn to_dict<'py, S: Settings>(s: &S, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, value) in S::FIELDS.iter().zip(s.values(py)?) {
        d.set_item(name, value)?;
    }
    Ok(d)
}

fn repr<S: Settings>(s: &S, py: Python<'_>, class: &str) -> PyResult<String> {
    let mut parts = Vec::with_capacity(S::FIELDS.len());
    for (name, value) in S::FIELDS.iter().zip(s.values(py)?) {
        parts.push(format!("{name}={}", value.repr()?));
    }
    Ok(format!("{class}({})", parts.join(", ")))
}

/// `((), fields)`: pickle and copy rebuild the object as `cls(**fields)`.
fn newargs<'py, S: Settings>(s: &S, py: Python<'py>) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
    Ok((PyTuple::empty(py), to_dict(s, py)?))
}

fn time_limit_value(t: Option<Duration>) -> Option<f64> {
    t.map(|d| d.as_secs_f64())
}

/// Hash of an f64 consistent with `==` (0.0 and -0.0 hash alike; settings hold no NaN).
fn hash_f64<H: Hasher>(x: f64, state: &mut H) {
    (x + 0.0).to_bits().hash(state);
}

// ------------------------------------------------------------------------------ BiRRT

/// Settings of one BiRRT (RRT-Connect) run; every field keyword-only, validated on construction.
#[pyclass(name = "BiRrtSettings", module = "vlmplan._core", frozen, eq, hash)]
#[derive(Clone, PartialEq)]
pub(crate) struct PyBiRrtSettings {
    pub(crate) inner: BiRrtSettings,
}

impl Hash for PyBiRrtSettings {
    fn hash<H: Hasher>(&self, state: &mut H) {
        let s = &self.inner;
        hash_f64(s.step_size, state);
        hash_f64(s.goal_bias, state);
        s.max_iterations.hash(state);
        s.time_limit.hash(state);
        s.smooth.hash(state);
        s.shortcut_iterations.hash(state);
        s.reduce_vertices.hash(state);
    }
}

impl Settings for PyBiRrtSettings {
    const OWNER: &'static str = "birrt";
    const FIELDS: &'static [&'static str] =
        &["step_size", "goal_bias", "max_iterations", "time_limit", "smooth", "shortcut_iterations", "reduce_vertices"];
    fn set(&mut self, f: &Field<'_, '_>) -> PyResult<()> {
        let s = &mut self.inner;
        match f.name {
            "step_size" => s.step_size = f.positive()?,
            "goal_bias" => {
                let v = f.number()?;
                if !(0.0..=1.0).contains(&v) {
                    return Err(f.err(format!("must be in [0, 1], got {v}")));
                }
                s.goal_bias = v;
            }
            "max_iterations" => s.max_iterations = f.count()?,
            "time_limit" => s.time_limit = f.time_limit()?,
            "smooth" => s.smooth = f.flag()?,
            "shortcut_iterations" => s.shortcut_iterations = f.shortcut_iterations()?,
            "reduce_vertices" => s.reduce_vertices = f.flag()?,
            _ => return Err(unknown::<Self>(f.name)),
        }
        Ok(())
    }
    fn values<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyAny>>> {
        let s = &self.inner;
        Ok(vec![
            s.step_size.into_pyobject(py)?.into_any(),
            s.goal_bias.into_pyobject(py)?.into_any(),
            s.max_iterations.into_pyobject(py)?.into_any(),
            time_limit_value(s.time_limit).into_pyobject(py)?.into_any(),
            s.smooth.into_pyobject(py)?.to_owned().into_any(),
            s.shortcut_iterations.into_pyobject(py)?.into_any(),
            s.reduce_vertices.into_pyobject(py)?.to_owned().into_any(),
        ])
    }
}

#[pymethods]
impl PyBiRrtSettings {
    #[new]
    #[pyo3(
        signature = (**fields),
        text_signature = "(*, step_size=0.3, goal_bias=0.05, max_iterations=20000, time_limit=5.0, smooth=True, shortcut_iterations=60, reduce_vertices=False)"
    )]
    fn new(fields: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        updated(&PyBiRrtSettings { inner: BiRrtSettings::default() }, fields)
    }
    /// A copy with the given fields changed (validated like the constructor).
    #[pyo3(signature = (**changes))]
    fn replace(&self, changes: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        updated(self, changes)
    }
    /// {field: value}; `BiRrtSettings(**s.to_dict()) == s`.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        to_dict(self, py)
    }
    /// Longest edge added in one extension (configuration-space units).
    #[getter]
    fn step_size(&self) -> f64 {
        self.inner.step_size
    }
    /// Probability of extending towards the other tree's root instead of a random sample.
    #[getter]
    fn goal_bias(&self) -> f64 {
        self.inner.goal_bias
    }
    #[getter]
    fn max_iterations(&self) -> usize {
        self.inner.max_iterations
    }
    /// Seconds per run, or None for no limit.
    #[getter]
    fn time_limit(&self) -> Option<f64> {
        time_limit_value(self.inner.time_limit)
    }
    /// Smooth the found path (vertex reduction if `reduce_vertices`, then random shortcuts).
    #[getter]
    fn smooth(&self) -> bool {
        self.inner.smooth
    }
    /// Shortcut attempts when smoothing.
    #[getter]
    fn shortcut_iterations(&self) -> usize {
        self.inner.shortcut_iterations
    }
    /// When smoothing, first join each waypoint to the farthest of the next 32 a free motion reaches.
    #[getter]
    fn reduce_vertices(&self) -> bool {
        self.inner.reduce_vertices
    }
    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        repr(self, py, "BiRrtSettings")
    }
    fn __getnewargs_ex__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        newargs(self, py)
    }
}

// ------------------------------------------------------------------------------ PRM

/// Settings of one PRM run; every field keyword-only, validated on construction. A
/// `max_samples` below `samples` is raised to `samples`.
#[pyclass(name = "PrmSettings", module = "vlmplan._core", frozen, eq, hash)]
#[derive(Clone, PartialEq)]
pub(crate) struct PyPrmSettings {
    pub(crate) inner: PrmSettings,
}

impl Hash for PyPrmSettings {
    fn hash<H: Hasher>(&self, state: &mut H) {
        let s = &self.inner;
        s.samples.hash(state);
        s.k_neighbors.hash(state);
        s.max_samples.hash(state);
        s.time_limit.hash(state);
        s.shortcut_iterations.hash(state);
    }
}

impl Settings for PyPrmSettings {
    const OWNER: &'static str = "prm";
    const FIELDS: &'static [&'static str] =
        &["samples", "k_neighbors", "max_samples", "time_limit", "shortcut_iterations"];
    fn set(&mut self, f: &Field<'_, '_>) -> PyResult<()> {
        let s = &mut self.inner;
        match f.name {
            "samples" => s.samples = f.count()?,
            "k_neighbors" => s.k_neighbors = f.count()?,
            "max_samples" => s.max_samples = f.count()?,
            "time_limit" => s.time_limit = f.time_limit()?,
            "shortcut_iterations" => s.shortcut_iterations = f.shortcut_iterations()?,
            _ => return Err(unknown::<Self>(f.name)),
        }
        Ok(())
    }
    fn finish(mut self) -> Self {
        // The roadmap grows by `samples` up to `max_samples`: it holds at least one batch.
        self.inner.max_samples = self.inner.max_samples.max(self.inner.samples);
        self
    }
    fn values<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyAny>>> {
        let s = &self.inner;
        Ok(vec![
            s.samples.into_pyobject(py)?.into_any(),
            s.k_neighbors.into_pyobject(py)?.into_any(),
            s.max_samples.into_pyobject(py)?.into_any(),
            time_limit_value(s.time_limit).into_pyobject(py)?.into_any(),
            s.shortcut_iterations.into_pyobject(py)?.into_any(),
        ])
    }
}

#[pymethods]
impl PyPrmSettings {
    #[new]
    #[pyo3(
        signature = (**fields),
        text_signature = "(*, samples=300, k_neighbors=10, max_samples=2400, time_limit=5.0, shortcut_iterations=60)"
    )]
    fn new(fields: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        updated(&PyPrmSettings { inner: PrmSettings::default() }, fields)
    }
    /// A copy with the given fields changed (validated like the constructor).
    #[pyo3(signature = (**changes))]
    fn replace(&self, changes: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        updated(self, changes)
    }
    /// {field: value}; `PrmSettings(**s.to_dict()) == s`.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        to_dict(self, py)
    }
    /// Free samples in the first roadmap (start and goal come on top).
    #[getter]
    fn samples(&self) -> usize {
        self.inner.samples
    }
    /// Neighbours each node is connected to.
    #[getter]
    fn k_neighbors(&self) -> usize {
        self.inner.k_neighbors
    }
    /// The roadmap grows by `samples` at a time up to this many.
    #[getter]
    fn max_samples(&self) -> usize {
        self.inner.max_samples
    }
    /// Seconds per run, or None for no limit.
    #[getter]
    fn time_limit(&self) -> Option<f64> {
        time_limit_value(self.inner.time_limit)
    }
    /// Cost-aware shortcut attempts on the found path (0 = the raw roadmap path).
    #[getter]
    fn shortcut_iterations(&self) -> usize {
        self.inner.shortcut_iterations
    }
    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        repr(self, py, "PrmSettings")
    }
    fn __getnewargs_ex__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        newargs(self, py)
    }
}
