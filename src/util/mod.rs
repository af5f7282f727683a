//! Utilities every stage shares and none owns: the atomic file writer, seed derivation and
//! the sha256 helper. Everything here sits upstream of every other module.

pub mod atomic;
pub mod dylib;
pub mod hash;
pub mod seeds;
