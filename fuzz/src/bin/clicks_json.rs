//! Fuzz target `clicks_json`: see [`reefscout_fuzz::clicks_json`].

#[cfg(feature = "afl")]
fn main() {
    afl::fuzz!(|data: &[u8]| reefscout_fuzz::clicks_json(data));
}

#[cfg(not(feature = "afl"))]
fn main() {
    reefscout_fuzz::replay_args(reefscout_fuzz::clicks_json);
}
