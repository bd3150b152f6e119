//! Robot models. The navigation robot is a disc (see [`crate::world::NavWorld`]); arms are
//! serial chains read from URDF ([`arm::ArmModel`]), with one convex collision shape per link.

pub mod arm;
pub mod urdf;

pub use arm::{ArmModel, CollisionLink};
