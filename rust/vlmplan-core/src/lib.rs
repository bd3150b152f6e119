//! vlmplan-core: the pure-Rust planning core of vlmplan.
//!
//! Stage 1 of the pipeline (diverse candidate paths): a scene of labelled shapes becomes a
//! collision world on parry ([`world::NavWorld`] for a disc robot on the floor plane,
//! [`world::ArmWorld`] for a serial arm such as the Franka Panda); the planners
//! ([`planner::birrt`], [`planner::prm`]) run against any [`validity::Validator`], and
//! [`batch`] runs many seeded planner runs in parallel, deterministically.
//!
//! Nothing here knows about Python: the `vlmplan-py` crate converts and releases the GIL.

pub mod batch;
pub mod error;
pub mod features;
pub mod path;
pub mod planner;
pub mod rng;
pub mod robot;
pub mod scene;
pub mod validity;
pub mod world;

pub use error::PlanError;
