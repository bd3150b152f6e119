//! `vlmplan._core`: the Python face of vlmplan-core. Conversions, GIL release and errors only;
//! every algorithm lives in the core crate.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray2};
use pyo3::exceptions::{PyKeyboardInterrupt, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use vlmplan_core::batch::{check_configuration, run_batch, RunResult, RunSpec};
use vlmplan_core::planner::birrt::BiRrtSettings;
use vlmplan_core::planner::prm::{PrmCost, PrmSettings};
use vlmplan_core::robot::ArmModel;
use vlmplan_core::scene::{ObjectSpec, ShapeSpec};
use vlmplan_core::validity::Validator;
use vlmplan_core::world::{ArmWorld, NavWorld};
use vlmplan_core::{path, PlanError};

// ---------------------------------------------------------------------------------- errors

/// Maps a core error to the matching class of `vlmplan.errors`.
fn to_pyerr(e: PlanError) -> PyErr {
    let class = match &e {
        PlanError::WrongDimension { .. } | PlanError::NonFinite { .. } | PlanError::OutOfBounds { .. } => {
            "InvalidProblemError"
        }
        PlanError::InCollision { .. } => "CollisionError",
        PlanError::InvalidScene(_) => "SceneError",
        PlanError::InvalidRobot(_) => "RobotModelError",
        PlanError::InvalidSettings(_) => "SettingsError",
        PlanError::Internal(_) => "VlmplanError",
        PlanError::Cancelled => return PyKeyboardInterrupt::new_err("planning was interrupted"),
    };
    let message = e.to_string();
    Python::attach(|py| match py.import("vlmplan.errors").and_then(|m| m.getattr(class)) {
        Ok(cls) => match cls.call1((message.clone(),)) {
            Ok(instance) => PyErr::from_value(instance),
            Err(err) => err,
        },
        Err(_) => PyValueError::new_err(message),
    })
}

fn settings_error(message: String) -> PyErr {
    to_pyerr(PlanError::InvalidSettings(message))
}

// ---------------------------------------------------------------------------------- inputs

/// One scene object as `Scene.core_objects()` gives it:
/// (id, label, kind, center, yaw, params, vertices, obstacle).
type ObjectTuple = (String, String, String, [f64; 3], f64, Vec<f64>, Option<Vec<[f64; 3]>>, bool);

fn object_specs(objects: Vec<ObjectTuple>) -> PyResult<Vec<ObjectSpec>> {
    objects
        .into_iter()
        .map(|(id, label, kind, center, yaw, params, vertices, obstacle)| {
            let need = |n: usize| -> PyResult<()> {
                if params.len() == n {
                    Ok(())
                } else {
                    Err(to_pyerr(PlanError::InvalidScene(format!(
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
                        to_pyerr(PlanError::InvalidScene(format!("object '{id}': a mesh needs vertices")))
                    })?,
                },
                other => {
                    return Err(to_pyerr(PlanError::InvalidScene(format!(
                        "object '{id}': unknown kind '{other}' (use box, cylinder, sphere or mesh)"
                    ))))
                }
            };
            Ok(ObjectSpec { id, label, shape, center, yaw, obstacle })
        })
        .collect()
}

/// A path as an owned flat vector, from anything numpy can read as a 2-D float64 array.
fn path_from_any(obj: &Bound<'_, PyAny>, dim: usize, what: &str) -> PyResult<Vec<f64>> {
    let py = obj.py();
    let array = py
        .import("numpy")?
        .call_method1("ascontiguousarray", (obj, "float64"))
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

fn invalid_problem(message: String) -> PyErr {
    Python::attach(|py| match py.import("vlmplan.errors").and_then(|m| m.getattr("InvalidProblemError")) {
        Ok(cls) => match cls.call1((message.clone(),)) {
            Ok(instance) => PyErr::from_value(instance),
            Err(err) => err,
        },
        Err(_) => PyValueError::new_err(message),
    })
}

fn path_from_array(array: &PyReadonlyArray2<'_, f64>, dim: usize, what: &str) -> PyResult<Vec<f64>> {
    let view = array.as_array();
    if view.ncols() != dim {
        return Err(to_pyerr(PlanError::WrongDimension {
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
        return Err(to_pyerr(PlanError::NonFinite { what: what.into(), index }));
    }
    Ok(flat)
}

fn to_array2<'py>(py: Python<'py>, flat: Vec<f64>, dim: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let rows = flat.len() / dim;
    let a = Array2::from_shape_vec((rows, dim), flat).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py))
}

fn check_q<V: Validator>(v: &V, q: &[f64], what: &str) -> PyResult<()> {
    if q.len() != v.dim() {
        return Err(to_pyerr(PlanError::WrongDimension { what: what.into(), expected: v.dim(), got: q.len() }));
    }
    if let Some(index) = q.iter().position(|x| !x.is_finite()) {
        return Err(to_pyerr(PlanError::NonFinite { what: what.into(), index }));
    }
    Ok(())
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
    Ok(w.is_free(a) && w.is_free_motion(a, b))
}

/// Most shortcut attempts a run may ask for.
const MAX_SHORTCUT_ITERATIONS: i64 = 1_000_000;

/// Most points a path re-check may densify to.
const MAX_CHECK_POINTS: f64 = 5.0e7;

/// Indices of the points of `path`, densified to `resolution`, that are not free.
fn colliding_points<V: Validator>(v: &V, flat: &[f64], resolution: f64) -> PyResult<(usize, Vec<usize>)> {
    if !(resolution.is_finite() && resolution > 0.0) {
        return Err(settings_error(format!("resolution must be positive, got {resolution}")));
    }
    let points = path::length(flat, v.dim()) / resolution + (flat.len() / v.dim()) as f64;
    if points > MAX_CHECK_POINTS {
        return Err(settings_error(format!(
            "re-checking this path at resolution {resolution:e} needs {points:.3e} checks (at most {MAX_CHECK_POINTS:e}); use a coarser resolution"
        )));
    }
    let dense = path::densify(flat, v.dim(), resolution);
    let bad = dense.chunks_exact(v.dim()).enumerate().filter(|(_, q)| !v.is_free(q)).map(|(i, _)| i).collect();
    Ok((dense.len() / v.dim(), bad))
}

/// A trail (m, 2) or (m, 3) as (flat, dim).
fn trail_from_any(obj: &Bound<'_, PyAny>) -> PyResult<(Vec<f64>, usize)> {
    let py = obj.py();
    let array = py
        .import("numpy")?
        .call_method1("ascontiguousarray", (obj, "float64"))
        .map_err(|_| invalid_problem("trail must be an array of numbers, shape (m, 2) or (m, 3)".into()))?;
    let shape: Vec<usize> = array.getattr("shape")?.extract()?;
    match shape.as_slice() {
        [_, d] if *d == 2 || *d == 3 => Ok((path_from_any(&array, *d, "trail")?, *d)),
        _ => Err(invalid_problem(format!("trail must have shape (m, 2) or (m, 3), got {shape:?}"))),
    }
}

fn clearances_to_py<'py>(
    py: Python<'py>,
    items: Vec<vlmplan_core::features::ObjectClearance>,
) -> PyResult<Bound<'py, PyDict>> {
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

fn check_resolution(resolution: f64) -> PyResult<()> {
    if resolution.is_finite() && resolution > 0.0 {
        Ok(())
    } else {
        Err(settings_error(format!("resolution must be positive, got {resolution}")))
    }
}

/// Length, chord, turning and turn-direction changes of a trail (m, 2) or (m, 3).
#[pyfunction]
fn trail_features<'py>(py: Python<'py>, trail: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
    let (flat, dim) = trail_from_any(trail)?;
    let f = vlmplan_core::features::trail_features(&flat, dim);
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
fn side_of(trail: &Bound<'_, PyAny>, point: [f64; 2]) -> PyResult<f64> {
    let (flat, dim) = trail_from_any(trail)?;
    Ok(vlmplan_core::features::side_of(&flat, dim, point))
}

/// How many times the trail (xy) crosses the segment a–b.
#[pyfunction]
fn segment_crossings(trail: &Bound<'_, PyAny>, a: [f64; 2], b: [f64; 2]) -> PyResult<usize> {
    let (flat, dim) = trail_from_any(trail)?;
    Ok(vlmplan_core::features::segment_crossings(&flat, dim, a, b))
}

// ---------------------------------------------------------------------------------- worlds

/// Collision world of a disc robot among object footprints (navigation).
#[pyclass(name = "NavWorld", module = "vlmplan._core", frozen)]
struct PyNavWorld {
    inner: Arc<NavWorld>,
}

#[pymethods]
impl PyNavWorld {
    #[new]
    fn new(objects: Vec<ObjectTuple>, bounds: ([f64; 2], [f64; 2]), robot_radius: f64) -> PyResult<Self> {
        let specs = object_specs(objects)?;
        Ok(PyNavWorld { inner: Arc::new(NavWorld::new(&specs, bounds, robot_radius).map_err(to_pyerr)?) })
    }
    #[getter]
    fn dof(&self) -> usize {
        2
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
        let flat = path_from_any(path, 2, "path")?;
        let w = self.inner.clone();
        py.detach(move || colliding_points(&*w, &flat, resolution))
    }
}

/// Collision world of a serial arm (the Franka Panda) on a support among objects.
#[pyclass(name = "ArmWorld", module = "vlmplan._core", frozen)]
struct PyArmWorld {
    inner: Arc<ArmWorld>,
}

#[pymethods]
impl PyArmWorld {
    #[new]
    #[pyo3(signature = (objects, urdf_path, base, base_yaw=0.0, finger_opening=0.0, resolution=0.02, margin=0.005))]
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
        let model = ArmModel::panda(&urdf_path, finger_opening).map_err(to_pyerr)?;
        let world = ArmWorld::new(model, &specs, base, base_yaw, resolution, margin).map_err(to_pyerr)?;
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
            return Err(to_pyerr(PlanError::NonFinite { what: "point".into(), index }));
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
            let m = pose.to_mat4();
            // glam matrices are column-major
            let cols = m.to_cols_array();
            let rows: Vec<f64> = (0..4).flat_map(|r| (0..4).map(move |c| cols[c * 4 + r])).collect();
            out.set_item(name, to_array2(py, rows, 4)?)?;
        }
        Ok(out)
    }
    fn check_path(&self, py: Python<'_>, path: &Bound<'_, PyAny>, resolution: f64) -> PyResult<(usize, Vec<usize>)> {
        let flat = path_from_any(path, self.inner.dim(), "path")?;
        let w = self.inner.clone();
        py.detach(move || colliding_points(&*w, &flat, resolution))
    }
}

// ---------------------------------------------------------------------------------- planning

fn take_f64(d: &Bound<'_, PyDict>, key: &str, what: &str) -> PyResult<Option<f64>> {
    match d.get_item(key)? {
        None => Ok(None),
        Some(v) if v.is_none() => Ok(None),
        Some(v) => {
            let x: f64 = v.extract().map_err(|_| settings_error(format!("{what}.{key} must be a number")))?;
            if !x.is_finite() {
                return Err(settings_error(format!("{what}.{key} must be finite, got {x}")));
            }
            Ok(Some(x))
        }
    }
}

fn take_count(d: &Bound<'_, PyDict>, key: &str, what: &str) -> PyResult<Option<usize>> {
    match d.get_item(key)? {
        None => Ok(None),
        Some(v) => {
            let x: i64 = v
                .extract()
                .map_err(|_| settings_error(format!("{what}.{key} must be an integer between 1 and 2**63")))?;
            if x < 1 {
                return Err(settings_error(format!("{what}.{key} must be at least 1, got {x}")));
            }
            Ok(Some(x as usize))
        }
    }
}

fn reject_unknown(d: &Bound<'_, PyDict>, allowed: &[&str], what: &str) -> PyResult<()> {
    for k in d.keys() {
        let key: String = k.extract()?;
        if !allowed.contains(&key.as_str()) {
            return Err(settings_error(format!("{what} has no setting '{key}'; known: {}", allowed.join(", "))));
        }
    }
    Ok(())
}

/// Seconds as a Duration; limits beyond what a Duration holds (centuries) mean "no limit".
fn seconds(v: f64) -> Option<Duration> {
    Duration::try_from_secs_f64(v).ok()
}

fn positive(x: Option<f64>, key: &str, what: &str) -> PyResult<Option<f64>> {
    match x {
        Some(v) if v <= 0.0 => Err(settings_error(format!("{what}.{key} must be positive, got {v}"))),
        other => Ok(other),
    }
}

fn birrt_settings(d: &Bound<'_, PyDict>) -> PyResult<BiRrtSettings> {
    const W: &str = "birrt";
    reject_unknown(d, &["step_size", "goal_bias", "max_iterations", "time_limit", "smooth", "shortcut_iterations"], W)?;
    let mut s = BiRrtSettings::default();
    if let Some(v) = positive(take_f64(d, "step_size", W)?, "step_size", W)? {
        s.step_size = v;
    }
    if let Some(v) = take_f64(d, "goal_bias", W)? {
        if !(0.0..=1.0).contains(&v) {
            return Err(settings_error(format!("birrt.goal_bias must be in [0, 1], got {v}")));
        }
        s.goal_bias = v;
    }
    if let Some(v) = take_count(d, "max_iterations", W)? {
        s.max_iterations = v;
    }
    if let Some(v) = positive(take_f64(d, "time_limit", W)?, "time_limit", W)? {
        s.time_limit = seconds(v);
    }
    if let Some(v) = d.get_item("smooth")? {
        s.smooth = v.extract().map_err(|_| settings_error("birrt.smooth must be True or False".into()))?;
    }
    if let Some(v) = d.get_item("shortcut_iterations")? {
        let n: i64 = v.extract().map_err(|_| settings_error("birrt.shortcut_iterations must be an integer".into()))?;
        if !(0..=MAX_SHORTCUT_ITERATIONS).contains(&n) {
            return Err(settings_error(format!(
                "birrt.shortcut_iterations must be between 0 and {MAX_SHORTCUT_ITERATIONS}, got {n}"
            )));
        }
        s.shortcut_iterations = n as usize;
    }
    Ok(s)
}

fn prm_settings(d: &Bound<'_, PyDict>) -> PyResult<PrmSettings> {
    const W: &str = "prm";
    reject_unknown(d, &["samples", "k_neighbors", "max_samples", "time_limit", "shortcut_iterations"], W)?;
    let mut s = PrmSettings::default();
    if let Some(v) = take_count(d, "samples", W)? {
        s.samples = v;
    }
    if let Some(v) = take_count(d, "k_neighbors", W)? {
        s.k_neighbors = v;
    }
    if let Some(v) = take_count(d, "max_samples", W)? {
        s.max_samples = v;
    }
    if let Some(v) = positive(take_f64(d, "time_limit", W)?, "time_limit", W)? {
        s.time_limit = seconds(v);
    }
    if let Some(v) = d.get_item("shortcut_iterations")? {
        let n: i64 = v.extract().map_err(|_| settings_error("prm.shortcut_iterations must be an integer".into()))?;
        if !(0..=MAX_SHORTCUT_ITERATIONS).contains(&n) {
            return Err(settings_error(format!(
                "prm.shortcut_iterations must be between 0 and {MAX_SHORTCUT_ITERATIONS}, got {n}"
            )));
        }
        s.shortcut_iterations = n as usize;
    }
    if s.max_samples < s.samples {
        s.max_samples = s.samples;
    }
    Ok(s)
}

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
                        settings_error(format!("unknown PRM cost '{cost}'; use shortest, sinusoidal or circular"))
                    })?;
                    Ok(RunSpec::Prm(prm.clone(), c))
                }
                _ => Err(settings_error(format!(
                    "unknown planner '{name}'; use 'birrt', 'prm', 'prm:shortest', 'prm:sinusoidal' or 'prm:circular'"
                ))),
            }
        })
        .collect()
}

/// Runs the batch on rayon with the GIL released; every 50 ms the waiting thread checks for
/// Ctrl-C and, if pressed, cancels the runs and raises KeyboardInterrupt.
fn run_interruptible<V: Validator + Send + 'static>(
    py: Python<'_>,
    world: Arc<V>,
    start: Vec<f64>,
    goal: Vec<f64>,
    specs: Vec<RunSpec>,
    seed: u64,
    threads: Option<usize>,
    time_limit: Option<Duration>,
) -> PyResult<Vec<RunResult>> {
    let cancel = Arc::new(AtomicBool::new(false));
    py.detach(|| {
        let (tx, rx) = mpsc::channel();
        let flag = cancel.clone();
        // A panic in the planners ends this thread without sending: reported as Internal below.
        let worker = std::thread::Builder::new()
            .name("vlmplan-batch".into())
            .spawn(move || {
                let r = run_batch(&*world, &start, &goal, &specs, seed, threads, time_limit, Some(&flag));
                let _ = tx.send(r);
            })
            .map_err(|e| to_pyerr(PlanError::Internal(format!("cannot start the planning thread: {e}"))))?;
        let mut interrupted: Option<PyErr> = None;
        let result = loop {
            match rx.recv_timeout(Duration::from_millis(50)) {
                Ok(r) => break r,
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if interrupted.is_none() {
                        if let Err(e) = Python::attach(|py| py.check_signals()) {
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
        if let Some(e) = interrupted {
            return Err(e);
        }
        result.map_err(to_pyerr)
    })
}

fn validate_endpoints<V: Validator>(
    v: &V,
    start: &[f64],
    goal: &[f64],
    hint: &str,
    blockers: impl Fn(&[f64]) -> Vec<String>,
) -> PyResult<()> {
    for (what, q) in [("start", start), ("goal", goal)] {
        check_configuration(v, what, q, hint).map_err(to_pyerr)?;
        if !v.is_free(q) {
            let names = blockers(q);
            let object = if names.is_empty() { "an obstacle".to_string() } else { names.join(", ") };
            return Err(to_pyerr(PlanError::InCollision { what: what.into(), object }));
        }
    }
    Ok(())
}

/// Plans `runs` (planner names) from start to goal in `world` (a NavWorld or ArmWorld).
/// Returns one dict per run, in run order.
#[pyfunction]
#[pyo3(signature = (world, start, goal, runs, *, seed=0, threads=None, time_limit=None, birrt=None, prm=None))]
#[allow(clippy::too_many_arguments)]
fn plan<'py>(
    py: Python<'py>,
    world: &Bound<'py, PyAny>,
    start: Vec<f64>,
    goal: Vec<f64>,
    runs: Vec<String>,
    seed: u64,
    threads: Option<usize>,
    time_limit: Option<f64>,
    birrt: Option<Bound<'py, PyDict>>,
    prm: Option<Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyList>> {
    let birrt = match &birrt {
        Some(d) => birrt_settings(d)?,
        None => BiRrtSettings::default(),
    };
    let prm = match &prm {
        Some(d) => prm_settings(d)?,
        None => PrmSettings::default(),
    };
    let specs = run_specs(&runs, &birrt, &prm)?;
    if let Some(t) = threads {
        vlmplan_core::batch::resolve_threads(Some(t)).map_err(to_pyerr)?;
    }
    let time_limit = match time_limit {
        Some(t) if !(t.is_finite() && t > 0.0) => {
            return Err(settings_error(format!("time_limit must be positive, got {t}")))
        }
        Some(t) => seconds(t),
        None => None,
    };
    let (dim, results) = if let Ok(w) = world.cast::<PyNavWorld>() {
        let w = w.get().inner.clone();
        let hint = format!(" (the robot's disc of radius {} m must stay inside the floor bounds)", w.radius());
        validate_endpoints(&*w, &start, &goal, &hint, |q| w.collisions(q))?;
        (2, run_interruptible(py, w, start, goal, specs, seed, threads, time_limit)?)
    } else if let Ok(w) = world.cast::<PyArmWorld>() {
        let w = w.get().inner.clone();
        validate_endpoints(&*w, &start, &goal, " (joint limits from the URDF)", |q| w.collisions(q))?;
        (w.dim(), run_interruptible(py, w, start, goal, specs, seed, threads, time_limit)?)
    } else {
        return Err(settings_error("world must be a vlmplan._core.NavWorld or ArmWorld".into()));
    };
    let out = PyList::empty(py);
    for (r, spec) in results.into_iter().zip(runs.iter()) {
        let d = PyDict::new(py);
        d.set_item("index", r.index)?;
        d.set_item("run", spec)?;
        d.set_item("seed", r.seed)?;
        d.set_item("status", r.outcome.status.as_str())?;
        d.set_item("iterations", r.outcome.iterations)?;
        d.set_item("cost", r.outcome.cost)?;
        d.set_item("seconds", r.outcome.seconds)?;
        d.set_item("length", path::length(&r.outcome.path, dim))?;
        d.set_item("path", to_array2(py, r.outcome.path, dim)?)?;
        out.append(d)?;
    }
    Ok(out)
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyNavWorld>()?;
    m.add_class::<PyArmWorld>()?;
    m.add_function(wrap_pyfunction!(plan, m)?)?;
    m.add_function(wrap_pyfunction!(trail_features, m)?)?;
    m.add_function(wrap_pyfunction!(side_of, m)?)?;
    m.add_function(wrap_pyfunction!(segment_crossings, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
