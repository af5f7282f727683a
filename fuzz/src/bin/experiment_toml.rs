//! Fuzz target `experiment_toml`: see [`reefscout_fuzz::experiment_toml`].

#[cfg(feature = "afl")]
fn main() {
    afl::fuzz!(|data: &[u8]| reefscout_fuzz::experiment_toml(data));
}

#[cfg(not(feature = "afl"))]
fn main() {
    reefscout_fuzz::replay_args(reefscout_fuzz::experiment_toml);
}
