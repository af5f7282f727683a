//! The one integration-test binary: a module per area, shared helpers in `common`.

mod amx;
mod architecture;
mod cli;
mod common;
mod embed;
mod evaluate;
#[cfg(feature = "gpu")]
mod gpu;
mod import;
#[cfg(feature = "label")]
mod label;
mod online;
mod pipeline;
mod planners;
mod reliability;
mod rewards;
mod scale;
mod scoring;
mod sites;
mod survey;
