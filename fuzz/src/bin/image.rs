//! Fuzz target `image`: see [`reefscout_fuzz::image`].

#[cfg(feature = "afl")]
fn main() {
    afl::fuzz!(|data: &[u8]| reefscout_fuzz::image(data));
}

#[cfg(not(feature = "afl"))]
fn main() {
    reefscout_fuzz::replay_args(reefscout_fuzz::image);
}
