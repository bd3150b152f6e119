//! Robot models. The navigation robot is a disc (see [`crate::world::NavWorld`]); arms are
//! serial chains read from URDF ([`arm::ArmModel`]), with one convex collision shape per link,
//! prepared for fast queries once per process ([`shared::ArmRobot`]).

pub mod arm;
pub mod geometry;
pub mod shared;
pub mod urdf;

pub use arm::{ArmModel, CollisionLink};
pub use shared::ArmRobot;
