//! Fuzz target `onnx_slice`: see [`reefscout_fuzz::onnx_slice`].

#[cfg(feature = "afl")]
fn main() {
    afl::fuzz!(|data: &[u8]| reefscout_fuzz::onnx_slice(data));
}

#[cfg(not(feature = "afl"))]
fn main() {
    reefscout_fuzz::replay_args(reefscout_fuzz::onnx_slice);
}
