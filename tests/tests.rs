//! The one integration-test binary: a module per area, shared helpers in `common`.

mod cli;
mod common;
mod embed;
mod gpu;
mod pipeline;
mod reliability;
mod rewards;
mod scoring;
mod sites;
mod survey;
