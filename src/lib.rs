//! reefscout: one-shot target and environment-context scoring of reef imagery, and a greedy
//! survey planner that follows the scores.
//!
//! The modules follow the data flow, images → embeddings → scores → decisions → rewards →
//! reports:
//! - [`embed`]: images → DINOv2 patch embeddings through ONNX Runtime, with the exact
//!   preprocessing, into a resumable store;
//! - [`site`]: the survey grid, its images, ground truth and site directories, and the
//!   synthetic reef default, as embeddings or rendered as imagery;
//! - [`store`]: patch embeddings of a set of images, validated once, and the on-disk,
//!   memory-mapped store file;
//! - [`score`]: cosine-max, thresholds, argmax and counts (Eq. 4–8), behind one engine trait;
//! - [`survey`]: exemplars from clicks, the context buffer (Eq. 9–11), the planners;
//! - [`sim`]: trials in lockstep and reward curves;
//! - [`import`]: readers of a real survey's files (Metashape cameras, GeoTIFFs, TagLab,
//!   CoralNet) and the geometry between them;
//! - [`report`]: CSV, JSON, tables, reward plots, per-cell heatmaps and scatters;
//! - `label`: the operator's label page, served over HTTP (the `label` feature);
//! - [`cli`]: the subcommands.

#[cfg(feature = "cli")]
pub mod cli;
pub mod embed;
pub mod error;
pub mod experiment;
pub mod import;
#[cfg(feature = "label")]
pub mod label;
pub mod report;
pub mod score;
pub mod sim;
pub mod site;
pub mod store;
pub mod survey;
pub mod util;

pub use error::{Error, GpuError, Result};
