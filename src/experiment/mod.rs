//! The experiment layer: what the commands run, beneath the command line.
pub mod evaluate;
