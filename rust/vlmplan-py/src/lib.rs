//! `vlmplan._core`: the Python face of vlmplan-core. Conversions, GIL release and errors only;
//! every algorithm lives in the core crate.
//!
//! - [`errors`]: the one conversion of core errors to `vlmplan.errors` classes (cached).
//! - [`conversions`]: scene objects, paths and trails, and the checked arguments of `plan`.
//! - [`worlds`]: `NavWorld` and `ArmWorld`.
//! - [`settings`]: `BiRrtSettings` and `PrmSettings`, validated once.
//! - [`planning`]: `plan`, `RunResult` and `PlanStatus`.
//! - [`features`]: trail features.
//! - [`images`]: PNG encoding of rendered images.

mod conversions;
mod errors;
mod features;
mod images;
mod planning;
mod settings;
mod worlds;

use pyo3::prelude::*;
use pyo3::types::PyTuple;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<worlds::PyNavWorld>()?;
    m.add_class::<worlds::PyArmWorld>()?;
    m.add_class::<settings::PyBiRrtSettings>()?;
    m.add_class::<settings::PyPrmSettings>()?;
    m.add_class::<planning::PyPlanStatus>()?;
    m.add_class::<planning::PyRunResult>()?;
    m.add_function(wrap_pyfunction!(planning::plan, m)?)?;
    m.add_function(wrap_pyfunction!(features::trail_features, m)?)?;
    m.add_function(wrap_pyfunction!(features::densify, m)?)?;
    m.add_function(wrap_pyfunction!(features::side_of, m)?)?;
    m.add_function(wrap_pyfunction!(features::segment_crossings, m)?)?;
    m.add_function(wrap_pyfunction!(images::png_encode, m)?)?;
    m.add("PLANNERS", PyTuple::new(py, planning::planner_names())?)?;
    m.add("PRM_COSTS", PyTuple::new(py, planning::prm_cost_names())?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
