//! Fuzz target `cameras_csv`: see [`reefscout_fuzz::cameras_csv`].

#[cfg(feature = "afl")]
fn main() {
    afl::fuzz!(|data: &[u8]| reefscout_fuzz::cameras_csv(data));
}

#[cfg(not(feature = "afl"))]
fn main() {
    reefscout_fuzz::replay_args(reefscout_fuzz::cameras_csv);
}
