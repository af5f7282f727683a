//! The experiment layer: what the commands run. One typed description of a run (`spec`)
//! names its sites, species, policies and sweep; one loader (`source`) makes or opens each
//! site; one runner (`runner`) replays every unit through the simulator. The embedded
//! default (`demo`) and a directory site's single species (`simulate`) are presets of it
//! with a flat layout, `evaluate` writes a folder per unit, and every `summary.json` comes
//! from one module (`summary`). The vehicle's session (`online`) drives the same survey
//! core from JSON lines.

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
