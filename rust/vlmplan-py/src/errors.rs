//! Errors: the one conversion of a core [`PlanError`] into a Python exception, and the classes
//! of `vlmplan.errors` the binding raises, each imported once and cached.
//!
//! `From<PlanError> for PyErr` cannot be written here (both types are foreign to this crate), so
//! the conversion goes through the newtype [`PyPlanError`], as polars' `PyPolarsErr` does:
//! `result.map_err(PyPlanError::from)?`.

use pyo3::exceptions::{PyKeyboardInterrupt, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;

use vlmplan_core::PlanError;

/// The classes of `vlmplan.errors` the binding raises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ErrorClass {
    Vlmplan,
    Scene,
    RobotModel,
    InvalidProblem,
    Collision,
    Settings,
}

const MODULE: &str = "vlmplan.errors";
const COUNT: usize = 6;

/// One cached class per [`ErrorClass`] (index = discriminant), imported at its first raise.
static CLASSES: [PyOnceLock<Py<PyType>>; COUNT] = [const { PyOnceLock::new() }; COUNT];

impl ErrorClass {
    fn name(self) -> &'static str {
        match self {
            ErrorClass::Vlmplan => "VlmplanError",
            ErrorClass::Scene => "SceneError",
            ErrorClass::RobotModel => "RobotModelError",
            ErrorClass::InvalidProblem => "InvalidProblemError",
            ErrorClass::Collision => "CollisionError",
            ErrorClass::Settings => "SettingsError",
        }
    }

    /// A new exception of this class with `message`. Should `vlmplan.errors` not import (a
    /// broken install), a `ValueError` with the same message, caused by the import error.
    pub(crate) fn err(self, message: impl Into<String>) -> PyErr {
        let message = message.into();
        Python::attach(|py| match CLASSES[self as usize].import(py, MODULE, self.name()) {
            Ok(class) => PyErr::from_type(class.clone(), message),
            Err(import_error) => {
                let err = PyValueError::new_err(message);
                err.set_cause(py, Some(import_error));
                err
            }
        })
    }
}

/// A core error on its way to Python.
#[derive(Debug)]
pub(crate) struct PyPlanError(pub(crate) PlanError);

impl From<PlanError> for PyPlanError {
    fn from(e: PlanError) -> Self {
        PyPlanError(e)
    }
}

impl From<PyPlanError> for PyErr {
    /// Maps each core error to its class of `vlmplan.errors` (Ctrl-C to `KeyboardInterrupt`).
    fn from(PyPlanError(e): PyPlanError) -> PyErr {
        let class = match &e {
            PlanError::WrongDimension { .. } | PlanError::NonFinite { .. } | PlanError::OutOfBounds { .. } => {
                ErrorClass::InvalidProblem
            }
            PlanError::InCollision { .. } | PlanError::WithinMargin { .. } => ErrorClass::Collision,
            PlanError::InvalidScene(_) => ErrorClass::Scene,
            PlanError::InvalidRobot(_) => ErrorClass::RobotModel,
            PlanError::InvalidSettings(_) => ErrorClass::Settings,
            PlanError::Internal(_) => ErrorClass::Vlmplan,
            PlanError::Cancelled => return PyKeyboardInterrupt::new_err("planning was interrupted"),
        };
        class.err(e.to_string())
    }
}

/// Shorthand for the common core errors the binding itself detects.
pub(crate) fn plan_error(e: PlanError) -> PyErr {
    PyPlanError(e).into()
}

/// A `SettingsError` ("invalid settings: {message}").
pub(crate) fn settings_error(message: impl Into<String>) -> PyErr {
    plan_error(PlanError::InvalidSettings(message.into()))
}

/// An `InvalidProblemError` with exactly `message`.
pub(crate) fn invalid_problem(message: impl Into<String>) -> PyErr {
    ErrorClass::InvalidProblem.err(message)
}
