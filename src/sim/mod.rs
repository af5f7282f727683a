//! Trials in lockstep, rewards and reward curves.

pub mod curves;
