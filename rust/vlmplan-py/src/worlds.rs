//! The collision worlds as Python classes: `NavWorld` (a disc robot on the floor) and `ArmWorld`
//! (the Franka Panda). Queries check their inputs and call the core; nothing is computed here.

use std::path::PathBuf;
use std::sync::Arc;

use numpy::PyArray2;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use vlmplan_core::path;
use vlmplan_core::robot::ArmRobot;
use vlmplan_core::validity::Validator;
use vlmplan_core::world::{ArmWorld, NavWorld};
use vlmplan_core::PlanError;

use crate::conversions::{
    check_dense_len, check_q, check_resolution, check_step, clearances_to_py, object_specs, path_from_any, to_array2,
    ObjectTuple,
};
use crate::errors::{invalid_problem, plan_error, settings_error, PyPlanError};

/// What the binding needs of a world besides [`Validator`]: the names in collision at a
/// configuration (for endpoint errors) and a hint on the bounds (for out-of-bounds errors).
pub(crate) trait World: Validator + Send + Sync + 'static {
    fn collisions(&self, q: &[f64]) -> Vec<String>;
    fn bounds_hint(&self) -> String;
    /// For a free `q` that motions cannot leave (closer to something than the clearance they
    /// keep): what is too close, how far it is, and that clearance (m).
    fn margin_violation(&self, _q: &[f64]) -> Option<(String, f64, f64)> {
        None
    }
    /// The workspace trail of a path (flat), `None` when the world has none but the path itself.
    fn trail(&self, _path: &[f64], _step: f64) -> Option<Vec<f64>> {
        None
    }
}

impl World for NavWorld {
    fn collisions(&self, q: &[f64]) -> Vec<String> {
        NavWorld::collisions(self, q)
    }
    fn bounds_hint(&self) -> String {
        format!(" (the robot's disc of radius {} m must stay inside the floor bounds)", self.radius())
    }
}

impl World for ArmWorld {
    fn collisions(&self, q: &[f64]) -> Vec<String> {
        ArmWorld::collisions(self, q)
    }
    fn bounds_hint(&self) -> String {
        " (joint limits from the URDF)".into()
    }
    fn margin_violation(&self, q: &[f64]) -> Option<(String, f64, f64)> {
        ArmWorld::margin_violation(self, q).map(|(name, d)| (name, d, self.margin()))
    }
    fn trail(&self, path: &[f64], step: f64) -> Option<Vec<f64>> {
        Some(ArmWorld::trail(self, path, step))
    }
}

/// Checks `q` (dimension, finiteness) and runs a world query on it: the shared body of the
/// per-configuration methods of both worlds.
fn query_q<V: Validator, T>(w: &V, q: &[f64], f: impl FnOnce(&[f64]) -> T) -> PyResult<T> {
    check_q(w, q, "q")?;
    Ok(f(q))
}

/// Is the motion a→b free (both ends checked)? Shared by both worlds.
fn free_motion<V: Validator>(w: &V, a: &[f64], b: &[f64]) -> PyResult<bool> {
    check_q(w, a, "a")?;
    check_q(w, b, "b")?;
    w.forget(); // an answer of its own, whatever this thread checked before
    Ok(w.is_free(a) && w.is_free_motion(a, b))
}

/// Most points a path re-check may densify to.
const MAX_CHECK_POINTS: f64 = 5.0e7;

/// (number of points checked, indices of colliding points) of `path` densified to `resolution`;
/// runs with the GIL released.
fn check_path_in<V: Validator + Send + Sync + 'static>(
    py: Python<'_>,
    w: &Arc<V>,
    path: &Bound<'_, PyAny>,
    resolution: f64,
) -> PyResult<(usize, Vec<usize>)> {
    let dim = w.dim();
    let flat = path_from_any(path, dim, "path")?;
    check_resolution(resolution)?;
    let points = path::length(&flat, dim) / resolution + (flat.len() / dim) as f64;
    if points > MAX_CHECK_POINTS {
        return Err(settings_error(format!(
            "re-checking this path at resolution {resolution:e} needs {points:.3e} checks (at most {MAX_CHECK_POINTS:e}); use a coarser resolution"
        )));
    }
    let w = w.clone();
    Ok(py.detach(move || {
        let dense = path::densify(&flat, dim, resolution);
        let bad = dense.chunks_exact(dim).enumerate().filter(|(_, q)| !w.is_free(q)).map(|(i, _)| i).collect();
        (dense.len() / dim, bad)
    }))
}

/// Collision world of a disc robot among object footprints (navigation).
#[pyclass(name = "NavWorld", module = "vlmplan._core", frozen)]
pub(crate) struct PyNavWorld {
    pub(crate) inner: Arc<NavWorld>,
}

#[pymethods]
impl PyNavWorld {
    #[new]
    fn new(objects: Vec<ObjectTuple>, bounds: ([f64; 2], [f64; 2]), robot_radius: f64) -> PyResult<Self> {
        let specs = object_specs(objects)?;
        let world = NavWorld::new(&specs, bounds, robot_radius).map_err(PyPlanError::from)?;
        Ok(PyNavWorld { inner: Arc::new(world) })
    }
    #[getter]
    fn dof(&self) -> usize {
        self.inner.dim()
    }
    #[getter]
    fn robot_radius(&self) -> f64 {
        self.inner.radius()
    }
    /// (lower, upper) of the disc centre: the floor shrunk by the radius.
    #[getter]
    fn limits(&self) -> (Vec<f64>, Vec<f64>) {
        (self.inner.lower().to_vec(), self.inner.upper().to_vec())
    }
    fn is_free(&self, q: Vec<f64>) -> PyResult<bool> {
        query_q(&*self.inner, &q, |q| self.inner.is_free(q))
    }
    fn is_free_motion(&self, a: Vec<f64>, b: Vec<f64>) -> PyResult<bool> {
        free_motion(&*self.inner, &a, &b)
    }
    /// Ids of the obstacles the disc at q touches (empty when free).
    fn collisions(&self, q: Vec<f64>) -> PyResult<Vec<String>> {
        query_q(&*self.inner, &q, |q| self.inner.collisions(q))
    }
    fn distances(&self, q: Vec<f64>) -> PyResult<Vec<(String, f64)>> {
        query_q(&*self.inner, &q, |q| self.inner.distances(q))
    }
    fn clearance(&self, q: Vec<f64>) -> PyResult<f64> {
        query_q(&*self.inner, &q, |q| self.inner.clearance(q))
    }
    /// {object id: {"min", "mean", "over"}} for a base trail (m, 2) densified to `resolution` m.
    #[pyo3(signature = (trail, resolution=0.05))]
    fn trail_clearances<'py>(
        &self,
        py: Python<'py>,
        trail: &Bound<'py, PyAny>,
        resolution: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        check_resolution(resolution)?;
        let flat = path_from_any(trail, 2, "trail")?;
        clearances_to_py(py, self.inner.trail_clearances(&flat, resolution))
    }
    /// (number of points checked, indices of colliding points) of the path densified to `resolution`.
    fn check_path(&self, py: Python<'_>, path: &Bound<'_, PyAny>, resolution: f64) -> PyResult<(usize, Vec<usize>)> {
        check_path_in(py, &self.inner, path, resolution)
    }
}

/// Collision world of a serial arm (the Franka Panda) on a support among objects.
#[pyclass(name = "ArmWorld", module = "vlmplan._core", frozen)]
pub(crate) struct PyArmWorld {
    pub(crate) inner: Arc<ArmWorld>,
}

#[pymethods]
impl PyArmWorld {
    #[new]
    #[pyo3(signature = (objects, urdf_path, base, base_yaw=0.0, finger_opening=0.0, resolution=0.02, margin=0.0))]
    fn new(
        objects: Vec<ObjectTuple>,
        urdf_path: PathBuf,
        base: [f64; 3],
        base_yaw: f64,
        finger_opening: f64,
        resolution: f64,
        margin: f64,
    ) -> PyResult<Self> {
        let specs = object_specs(objects)?;
        let robot = ArmRobot::panda_shared(&urdf_path, finger_opening).map_err(PyPlanError::from)?;
        let world = ArmWorld::new(robot, &specs, base, base_yaw, resolution, margin).map_err(PyPlanError::from)?;
        Ok(PyArmWorld { inner: Arc::new(world) })
    }
    #[getter]
    fn dof(&self) -> usize {
        self.inner.dim()
    }
    #[getter]
    fn limits(&self) -> (Vec<f64>, Vec<f64>) {
        (self.inner.lower().to_vec(), self.inner.upper().to_vec())
    }
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.inner.model().joint_names().to_vec()
    }
    #[getter]
    fn resolution(&self) -> f64 {
        self.inner.resolution()
    }
    #[getter]
    fn margin(&self) -> f64 {
        self.inner.margin()
    }
    #[getter]
    fn support_ids(&self) -> Vec<String> {
        self.inner.support_ids()
    }
    /// Names of the link pairs checked for self-collision.
    #[getter]
    fn self_collision_pairs(&self) -> Vec<(String, String)> {
        let links = self.inner.model().collision_links();
        self.inner
            .model()
            .self_collision_pairs()
            .iter()
            .map(|&(i, j)| (links[i].name.clone(), links[j].name.clone()))
            .collect()
    }
    fn is_free(&self, q: Vec<f64>) -> PyResult<bool> {
        query_q(&*self.inner, &q, |q| self.inner.is_free(q))
    }
    fn is_free_motion(&self, a: Vec<f64>, b: Vec<f64>) -> PyResult<bool> {
        free_motion(&*self.inner, &a, &b)
    }
    /// Everything in collision at q: object ids and "self:<link>|<link>".
    fn collisions(&self, q: Vec<f64>) -> PyResult<Vec<String>> {
        query_q(&*self.inner, &q, |q| self.inner.collisions(q))
    }
    fn distances(&self, q: Vec<f64>) -> PyResult<Vec<(String, f64)>> {
        query_q(&*self.inner, &q, |q| self.inner.distances(q))
    }
    fn point_distances(&self, p: Vec<f64>) -> PyResult<Vec<(String, f64)>> {
        if p.len() != 3 {
            return Err(invalid_problem(format!("point must have 3 coordinates (x, y, z), got {}", p.len())));
        }
        if let Some(index) = p.iter().position(|x| !x.is_finite()) {
            return Err(plan_error(PlanError::NonFinite { what: "point".into(), index }));
        }
        Ok(self.inner.point_distances([p[0], p[1], p[2]]))
    }
    /// {object id: {"min", "mean", "over"}} for an end-effector trail (m, 3) densified to `resolution` m.
    #[pyo3(signature = (trail, resolution=0.01))]
    fn trail_clearances<'py>(
        &self,
        py: Python<'py>,
        trail: &Bound<'py, PyAny>,
        resolution: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        check_resolution(resolution)?;
        let flat = path_from_any(trail, 3, "trail")?;
        clearances_to_py(py, self.inner.trail_clearances(&flat, resolution))
    }
    fn end_effector(&self, q: Vec<f64>) -> PyResult<[f64; 3]> {
        query_q(&*self.inner, &q, |q| self.inner.end_effector(q))
    }
    /// The tool point (m', 3) along the joint path `path` (m, 7) densified so consecutive
    /// configurations are at most `step` rad apart (the candidates' trail).
    fn trail<'py>(&self, py: Python<'py>, path: &Bound<'py, PyAny>, step: f64) -> PyResult<Bound<'py, PyArray2<f64>>> {
        check_step(step)?;
        let flat = path_from_any(path, self.inner.dim(), "path")?;
        check_dense_len(&flat, self.inner.dim(), step)?;
        to_array2(py, self.inner.trail(&flat, step), 3)
    }
    /// End-effector positions (m, 3) along a joint path (m, 7).
    fn end_effector_path<'py>(&self, py: Python<'py>, path: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let dof = self.inner.dim();
        let flat = path_from_any(path, dof, "path")?;
        let ee: Vec<f64> = flat.chunks_exact(dof).flat_map(|q| self.inner.end_effector(q)).collect();
        to_array2(py, ee, 3)
    }
    /// World frame (4×4 homogeneous matrix) of every URDF link at q, as {name: matrix}.
    fn link_frames<'py>(&self, py: Python<'py>, q: Vec<f64>) -> PyResult<Bound<'py, PyDict>> {
        check_q(&*self.inner, &q, "q")?;
        let out = PyDict::new(py);
        for (name, pose) in self.inner.model().link_frames(self.inner.base(), &q) {
            // glam matrices are column-major
            let cols = pose.to_mat4().to_cols_array();
            let rows: Vec<f64> = (0..4).flat_map(|r| (0..4).map(move |c| cols[c * 4 + r])).collect();
            out.set_item(name, to_array2(py, rows, 4)?)?;
        }
        Ok(out)
    }
    /// (number of points checked, indices of colliding points) of the path densified to `resolution`.
    fn check_path(&self, py: Python<'_>, path: &Bound<'_, PyAny>, resolution: f64) -> PyResult<(usize, Vec<usize>)> {
        check_path_in(py, &self.inner, path, resolution)
    }
}

/// A world passed to `plan`, whichever kind it is.
pub(crate) enum AnyWorld {
    Nav(Arc<NavWorld>),
    Arm(Arc<ArmWorld>),
}

impl AnyWorld {
    pub(crate) fn from_py(obj: &Bound<'_, PyAny>) -> PyResult<Self> {
        if let Ok(w) = obj.cast::<PyNavWorld>() {
            Ok(AnyWorld::Nav(w.get().inner.clone()))
        } else if let Ok(w) = obj.cast::<PyArmWorld>() {
            Ok(AnyWorld::Arm(w.get().inner.clone()))
        } else {
            Err(settings_error("world must be a vlmplan._core.NavWorld or ArmWorld"))
        }
    }
}
