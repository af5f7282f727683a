//! Decisions: the online survey core ([`Survey`]) that the vehicle, the simulator and the
//! label page all drive, the context buffer (Eq. 9–11), the scorer seam, the policies and
//! their planners. Nothing here reads ground truth.

pub mod blocks;
pub mod clicks;
pub mod context;
pub mod core;
pub mod planner;
pub mod policy;
pub mod scorer;

pub use self::core::{Seen, Step, Survey, SurveyParams};
