//! Trail features measured in the core: length and turning, sides, crossings.

use numpy::PyArray2;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use vlmplan_core::{features, path};

use crate::conversions::{check_dense_len, contiguous_f64, path_from_any, to_array2, trail_from_any};
use crate::errors::settings_error;

/// `path` (m, d), m >= 1, d >= 1, with every segment cut into `max(1, ceil(|b - a| / step))`
/// equal pieces (the original points kept): the core's one densify rule.
#[pyfunction]
pub(crate) fn densify<'py>(
    py: Python<'py>,
    path: &Bound<'py, PyAny>,
    step: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    if !(step.is_finite() && step > 0.0) {
        return Err(settings_error(format!("densify step must be a positive finite number, got {step}")));
    }
    let array = contiguous_f64(path)?;
    let shape: Vec<usize> = array.getattr("shape").and_then(|s| s.extract()).unwrap_or_default();
    let dim = match shape.as_slice() {
        [_, d] if *d >= 1 => *d,
        _ => return Err(settings_error(format!("densify needs an array of shape (m, d), got shape {shape:?}"))),
    };
    let flat = path_from_any(&array, dim, "path")?;
    check_dense_len(&flat, dim, step)?;
    to_array2(py, path::densify(&flat, dim, step), dim)
}

/// Length, chord, turning and turn-direction changes of a trail (m, 2) or (m, 3).
#[pyfunction]
pub(crate) fn trail_features<'py>(py: Python<'py>, trail: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
    let (flat, dim) = trail_from_any(trail)?;
    let f = features::trail_features(&flat, dim);
    let d = PyDict::new(py);
    d.set_item("length", f.length)?;
    d.set_item("chord", f.chord)?;
    d.set_item("total_turning", f.total_turning)?;
    d.set_item("net_turning", f.net_turning)?;
    d.set_item("max_turn", f.max_turn)?;
    d.set_item("turn_sign_changes", f.turn_sign_changes)?;
    Ok(d)
}

/// +1 if `point` (x, y) is on the left of the motion at the trail's closest approach, −1 right.
#[pyfunction]
pub(crate) fn side_of(trail: &Bound<'_, PyAny>, point: [f64; 2]) -> PyResult<f64> {
    let (flat, dim) = trail_from_any(trail)?;
    Ok(features::side_of(&flat, dim, point))
}

/// How many times the trail (xy) crosses the segment a–b.
#[pyfunction]
pub(crate) fn segment_crossings(trail: &Bound<'_, PyAny>, a: [f64; 2], b: [f64; 2]) -> PyResult<usize> {
    let (flat, dim) = trail_from_any(trail)?;
    Ok(features::segment_crossings(&flat, dim, a, b))
}
