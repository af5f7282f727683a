//! The experiment layer: what the commands run. A site source (the synthetic reef or a site
//! directory) loads a site with its store; the embedded default experiment (`demo`) and a
//! directory site's single species (`simulate`) run the simulator over it; every command
//! writes the same outputs and one typed summary. The vehicle's session (`online`) drives
//! the same survey core from JSON lines.

pub mod clicks;
pub mod demo;
pub mod evaluate;
pub mod online;
pub mod outputs;
pub mod runner;
pub mod simulate;
pub mod source;
pub mod spec;
pub mod summary;
