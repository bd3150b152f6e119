//! Scene objects as the core receives them: plain data, declared once in Python
//! (`vlmplan.Scene`) and converted field by field by the binding.
//!
//! Conventions (the same as the Python declaration and PyBullet): `center` is the geometric
//! centre in metres, `size` full extents, cylinders stand upright along z, `yaw` turns about z
//! (radians). A mesh is the convex hull of its vertices, given relative to `center`.

use crate::error::{PlanError, Result};

#[derive(Debug, Clone, PartialEq)]
pub enum ShapeSpec {
    Box {
        size: [f64; 3],
    },
    Cylinder {
        radius: f64,
        height: f64,
    },
    Sphere {
        radius: f64,
    },
    /// Convex hull of these vertices (relative to the object's centre, before yaw).
    ConvexMesh {
        vertices: Vec<[f64; 3]>,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub struct ObjectSpec {
    /// Unique id ("chair_2"); used in messages and distance queries.
    pub id: String,
    /// The word users say ("chair").
    pub label: String,
    pub shape: ShapeSpec,
    pub center: [f64; 3],
    pub yaw: f64,
    /// `false` for things the robot may pass over or that never block it (a rug, a painting).
    pub obstacle: bool,
}

impl ObjectSpec {
    /// Checks sizes and finiteness; the error names the object and the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, why: &str| Err(PlanError::InvalidScene(format!("object '{}': {field} {why}", self.id)));
        if self.id.is_empty() {
            return Err(PlanError::InvalidScene("an object has an empty id".into()));
        }
        if !self.center.iter().all(|v| v.is_finite()) {
            return bad("center", "must be finite");
        }
        if !self.yaw.is_finite() {
            return bad("yaw", "must be finite");
        }
        match &self.shape {
            ShapeSpec::Box { size } => {
                if !size.iter().all(|v| v.is_finite() && *v > 0.0) {
                    return bad("size", "must be three positive finite extents");
                }
            }
            ShapeSpec::Cylinder { radius, height } => {
                if !(radius.is_finite() && *radius > 0.0) {
                    return bad("radius", "must be positive and finite");
                }
                if !(height.is_finite() && *height > 0.0) {
                    return bad("height", "must be positive and finite");
                }
            }
            ShapeSpec::Sphere { radius } => {
                if !(radius.is_finite() && *radius > 0.0) {
                    return bad("radius", "must be positive and finite");
                }
            }
            ShapeSpec::ConvexMesh { vertices } => {
                if vertices.len() < 4 {
                    return bad("vertices", "must hold at least 4 points spanning a volume");
                }
                if !vertices.iter().flatten().all(|v| v.is_finite()) {
                    return bad("vertices", "must be finite");
                }
            }
        }
        Ok(())
    }
}

/// Validates a list of objects: each object, and ids unique.
pub fn validate_objects(objects: &[ObjectSpec]) -> Result<()> {
    let mut ids = std::collections::HashSet::new();
    for o in objects {
        o.validate()?;
        if !ids.insert(o.id.as_str()) {
            return Err(PlanError::InvalidScene(format!("object id '{}' appears twice; ids must be unique", o.id)));
        }
    }
    Ok(())
}
