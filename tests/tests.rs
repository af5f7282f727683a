//! The one integration-test binary: a module per area, shared helpers in `common`.

mod amx;
mod architecture;
mod cli;
mod common;
mod embed;
mod evaluate;
mod gpu;
mod import;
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
