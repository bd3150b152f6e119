//! Conversions between Python values and the core's inputs and outputs: scene objects, paths and
//! trails as numpy arrays, and the checked arguments of `plan` (seed, threads, time limit).

use std::time::Duration;

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict};

use vlmplan_core::batch::MAX_THREADS;
use vlmplan_core::features::ObjectClearance;
use vlmplan_core::scene::{ObjectSpec, ShapeSpec};
use vlmplan_core::validity::Validator;
use vlmplan_core::PlanError;

use crate::errors::{invalid_problem, plan_error, settings_error};

// ------------------------------------------------------------------------------ scene objects

/// One scene object as `Scene.core_objects()` gives it:
/// (id, label, kind, center, yaw, params, vertices, obstacle).
pub(crate) type ObjectTuple = (String, String, String, [f64; 3], f64, Vec<f64>, Option<Vec<[f64; 3]>>, bool);

pub(crate) fn object_specs(objects: Vec<ObjectTuple>) -> PyResult<Vec<ObjectSpec>> {
    objects
        .into_iter()
        .map(|(id, label, kind, center, yaw, params, vertices, obstacle)| {
            let need = |n: usize| -> PyResult<()> {
                if params.len() == n {
                    Ok(())
                } else {
                    Err(plan_error(PlanError::InvalidScene(format!(
                        "object '{id}': a {kind} takes {n} shape parameters, got {}",
                        params.len()
                    ))))
                }
            };
            let shape = match kind.as_str() {
                "box" => {
                    need(3)?;
                    ShapeSpec::Box { size: [params[0], params[1], params[2]] }
                }
                "cylinder" => {
                    need(2)?;
                    ShapeSpec::Cylinder { radius: params[0], height: params[1] }
                }
                "sphere" => {
                    need(1)?;
                    ShapeSpec::Sphere { radius: params[0] }
                }
                "mesh" => ShapeSpec::ConvexMesh {
                    vertices: vertices.ok_or_else(|| {
                        plan_error(PlanError::InvalidScene(format!("object '{id}': a mesh needs vertices")))
                    })?,
                },
                other => {
                    return Err(plan_error(PlanError::InvalidScene(format!(
                        "object '{id}': unknown kind '{other}' (use box, cylinder, sphere or mesh)"
                    ))))
                }
            };
            Ok(ObjectSpec { id, label, shape, center, yaw, obstacle })
        })
        .collect()
}

// ------------------------------------------------------------------------------ paths and trails

/// A path as an owned flat vector, from anything numpy can read as a 2-D float64 array.
pub(crate) fn path_from_any(obj: &Bound<'_, PyAny>, dim: usize, what: &str) -> PyResult<Vec<f64>> {
    let array = contiguous_f64(obj)
        .map_err(|_| invalid_problem(format!("{what} must be an array of numbers, shape (m, {dim})")))?;
    let ndim: usize = array.getattr("ndim")?.extract()?;
    if ndim != 2 {
        return Err(invalid_problem(format!(
            "{what} must be a 2-D array of shape (m, {dim}), got {ndim} dimension(s)"
        )));
    }
    let array: PyReadonlyArray2<'_, f64> = array.extract()?;
    path_from_array(&array, dim, what)
}

/// A trail (m, 2) or (m, 3) as (flat, dim).
pub(crate) fn trail_from_any(obj: &Bound<'_, PyAny>) -> PyResult<(Vec<f64>, usize)> {
    let array = contiguous_f64(obj)
        .map_err(|_| invalid_problem("trail must be an array of numbers, shape (m, 2) or (m, 3)"))?;
    let shape: Vec<usize> = array.getattr("shape")?.extract()?;
    match shape.as_slice() {
        [_, d] if *d == 2 || *d == 3 => Ok((path_from_any(&array, *d, "trail")?, *d)),
        _ => Err(invalid_problem(format!("trail must have shape (m, 2) or (m, 3), got {shape:?}"))),
    }
}

pub(crate) fn contiguous_f64<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    obj.py().import("numpy")?.call_method1("ascontiguousarray", (obj, "float64"))
}

fn path_from_array(array: &PyReadonlyArray2<'_, f64>, dim: usize, what: &str) -> PyResult<Vec<f64>> {
    let view = array.as_array();
    if view.ncols() != dim {
        return Err(plan_error(PlanError::WrongDimension {
            what: format!("{what} (its columns)"),
            expected: dim,
            got: view.ncols(),
        }));
    }
    if view.nrows() == 0 {
        return Err(invalid_problem(format!("{what} has no waypoints")));
    }
    let flat: Vec<f64> = view.iter().copied().collect();
    if let Some(index) = flat.iter().position(|v| !v.is_finite()) {
        return Err(plan_error(PlanError::NonFinite { what: what.into(), index }));
    }
    Ok(flat)
}

/// A flat vector as a float64 array (len / dim, dim).
pub(crate) fn to_array2(py: Python<'_>, flat: Vec<f64>, dim: usize) -> PyResult<Bound<'_, PyArray2<f64>>> {
    let rows = flat.len() / dim;
    let a = Array2::from_shape_vec((rows, dim), flat).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py))
}

/// Checks a configuration's dimension and finiteness.
pub(crate) fn check_q<V: Validator>(v: &V, q: &[f64], what: &str) -> PyResult<()> {
    if q.len() != v.dim() {
        return Err(plan_error(PlanError::WrongDimension { what: what.into(), expected: v.dim(), got: q.len() }));
    }
    if let Some(index) = q.iter().position(|x| !x.is_finite()) {
        return Err(plan_error(PlanError::NonFinite { what: what.into(), index }));
    }
    Ok(())
}

pub(crate) fn check_resolution(resolution: f64) -> PyResult<()> {
    if resolution.is_finite() && resolution > 0.0 {
        Ok(())
    } else {
        Err(settings_error(format!("resolution must be positive, got {resolution}")))
    }
}

/// Smallest trail step (rad) accepted: finer trails would only cost memory.
pub(crate) const MIN_TRAIL_STEP: f64 = 1e-4;

pub(crate) fn check_step(step: f64) -> PyResult<()> {
    if step.is_finite() && step >= MIN_TRAIL_STEP {
        Ok(())
    } else {
        Err(settings_error(format!("trail step must be a finite number >= {MIN_TRAIL_STEP} rad, got {step}")))
    }
}

/// Most points a densified path (`densify`, `ArmWorld.trail`) may have: a smaller step is an
/// error, not an allocation of gigabytes.
const MAX_DENSE_POINTS: usize = 20_000_000;

/// A `SettingsError` when densifying `flat` (`dim` per point) at `step` would make more than
/// [`MAX_DENSE_POINTS`] points.
pub(crate) fn check_dense_len(flat: &[f64], dim: usize, step: f64) -> PyResult<()> {
    let n = vlmplan_core::path::densified_len(flat, dim, step);
    if n > MAX_DENSE_POINTS as f64 {
        return Err(settings_error(format!(
            "densifying at step {step} would make {n:.3e} points (more than {MAX_DENSE_POINTS}): use a larger step"
        )));
    }
    Ok(())
}

/// {object id: {"min", "mean", "over"}}.
pub(crate) fn clearances_to_py(py: Python<'_>, items: Vec<ObjectClearance>) -> PyResult<Bound<'_, PyDict>> {
    let out = PyDict::new(py);
    for c in items {
        let d = PyDict::new(py);
        d.set_item("min", c.min)?;
        d.set_item("mean", c.mean)?;
        d.set_item("over", c.over)?;
        out.set_item(c.id, d)?;
    }
    Ok(out)
}

// ------------------------------------------------------------------------------ plan arguments

/// Seconds as a Duration; limits beyond what a Duration holds (centuries) mean "no limit".
pub(crate) fn seconds(v: f64) -> Option<Duration> {
    Duration::try_from_secs_f64(v).ok()
}

/// `repr(obj)` for messages (falls back to the type's name).
pub(crate) fn show(obj: &Bound<'_, PyAny>) -> String {
    match obj.repr() {
        Ok(r) => r.to_string(),
        Err(_) => obj.get_type().name().map_or_else(|_| "?".into(), |n| n.to_string()),
    }
}

/// A batch seed: an integer in [0, 2**64) (not a bool).
pub(crate) struct Seed(pub(crate) u64);

impl<'a, 'py> FromPyObject<'a, 'py> for Seed {
    type Error = PyErr;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let fail = || settings_error(format!("seed must be an integer in [0, 2**64), got {}", show(&obj)));
        if obj.is_instance_of::<PyBool>() {
            return Err(fail());
        }
        obj.extract::<u64>().map(Seed).map_err(|_| fail())
    }
}

/// Worker threads: an integer in [1, MAX_THREADS] (not a bool).
pub(crate) struct Threads(pub(crate) usize);

impl<'a, 'py> FromPyObject<'a, 'py> for Threads {
    type Error = PyErr;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let fail =
            || settings_error(format!("threads must be a positive integer (1 to {MAX_THREADS}), got {}", show(&obj)));
        if obj.is_instance_of::<PyBool>() {
            return Err(fail());
        }
        match obj.extract::<i64>() {
            Ok(t) if t >= 1 && t as u64 <= MAX_THREADS as u64 => Ok(Threads(t as usize)),
            _ => Err(fail()),
        }
    }
}

/// The time limit of a whole batch: a positive, finite number of seconds.
pub(crate) struct BatchTimeLimit(pub(crate) Option<Duration>);

impl<'a, 'py> FromPyObject<'a, 'py> for BatchTimeLimit {
    type Error = PyErr;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let fail = || settings_error(format!("time_limit must be a positive number of seconds, got {}", show(&obj)));
        if obj.is_instance_of::<PyBool>() {
            return Err(fail());
        }
        match obj.extract::<f64>() {
            Ok(t) if t.is_finite() && t > 0.0 => Ok(BatchTimeLimit(seconds(t))),
            _ => Err(fail()),
        }
    }
}
