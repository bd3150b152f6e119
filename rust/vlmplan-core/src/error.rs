//! The one error type of the core. Every variant says what is wrong and carries what a message
//! needs to say how to fix it; the Python binding maps each variant to an exception class.

use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlanError {
    /// A configuration has the wrong number of coordinates.
    #[error("{what} has {got} coordinates but the robot has {expected} degrees of freedom")]
    WrongDimension { what: String, expected: usize, got: usize },

    /// NaN or infinity in an input.
    #[error("{what} contains a non-finite value (NaN or infinity) at index {index}")]
    NonFinite { what: String, index: usize },

    /// A configuration lies outside the space's bounds or joint limits.
    #[error("{what} is outside the allowed range: coordinate {index} is {value}, allowed [{lower}, {upper}]{hint}")]
    OutOfBounds { what: String, index: usize, value: f64, lower: f64, upper: f64, hint: String },

    /// A start or goal configuration is in collision.
    #[error("{what} is in collision with {object}; move it clear of that object")]
    InCollision { what: String, object: String },

    /// A start or goal configuration is free but closer to an object than the margin motions
    /// keep (no motion could leave or reach it).
    #[error(
        "{what} is {:.2} mm from {object}, closer than the {:.1} mm margin motions keep; move it clear of that \
         object or lower the margin",
        distance * 1e3,
        margin * 1e3
    )]
    WithinMargin { what: String, object: String, distance: f64, margin: f64 },

    /// A scene or robot description that cannot be used.
    #[error("invalid scene: {0}")]
    InvalidScene(String),

    /// A robot description (URDF, mesh) that cannot be read or used.
    #[error("invalid robot model: {0}")]
    InvalidRobot(String),

    /// A planner or settings value that cannot be used.
    #[error("invalid settings: {0}")]
    InvalidSettings(String),

    /// A bug in vlmplan (a panic caught at the batch boundary).
    #[error("internal error in vlmplan (please report it): {0}")]
    Internal(String),

    /// The run was cancelled (Ctrl-C) before it finished.
    #[error("cancelled")]
    Cancelled,
}

pub type Result<T> = std::result::Result<T, PlanError>;
