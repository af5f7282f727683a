//! placeholder

pub mod bench;
pub mod score;
