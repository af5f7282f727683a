//! reefscout: one-shot target and environment-context scoring of reef imagery, and a greedy
//! survey planner that follows the scores.
//!
//! The modules follow the data flow, images → embeddings → scores → decisions → rewards →
//! reports:
//! - [`site`]: the survey grid, its images, ground truth, and the synthetic reef default;
//! - [`store`]: patch embeddings of a set of images, validated once;
//! - [`score`]: cosine-max, thresholds, argmax and counts (Eq. 4–8), behind one engine trait;
//! - [`survey`]: exemplars from clicks, the context buffer (Eq. 9–11), the planners;
//! - [`sim`]: trials in lockstep and reward curves;
//! - [`report`]: CSV, JSON, tables and plots.

pub mod cli;
pub mod error;
pub mod report;
pub mod score;
pub mod sim;
pub mod site;
pub mod store;
pub mod survey;

pub use error::{Error, Result};
