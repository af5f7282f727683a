//! Decisions: the operator's exemplars, the environment-context buffer, the substrate head
//! of the Segmentation baseline, and the planners that turn counts into moves.
//!
//! The same code serves the simulator and, later, the vehicle: each piece takes one
//! observation at a time and a seeded RNG.

pub mod clicks;
pub mod context;
pub mod planner;
pub mod policy;
pub mod segmentation;
