//! Collision worlds: a disc robot on the floor ([`NavWorld`]) and an arm on a support ([`ArmWorld`]).

pub mod arm;
pub mod nav;
pub mod obstacle;

pub use arm::ArmWorld;
pub use nav::NavWorld;
