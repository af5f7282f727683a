//! Utilities every stage shares and none owns: the atomic file and folder writers, the
//! output lock, the checks that keep an output off the inputs, bounded input reads, the
//! memory check, phase timings, seed derivation and the sha256 helper. Everything here sits upstream of every other module.

pub mod atomic;
pub mod choice;
pub mod dylib;
pub mod folder;
pub mod hash;
pub mod inputs;
pub mod laps;
pub mod lock;
pub mod memory;
pub mod paths;
pub mod seeds;
