//! Fuzz target `store`: see [`reefscout_fuzz::store`].

#[cfg(feature = "afl")]
fn main() {
    afl::fuzz!(|data: &[u8]| reefscout_fuzz::store(data));
}

#[cfg(not(feature = "afl"))]
fn main() {
    reefscout_fuzz::replay_args(reefscout_fuzz::store);
}
