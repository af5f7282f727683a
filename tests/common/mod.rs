//! Helpers shared by the integration tests: seeded random inputs, temporary directories, and
//! the built binary with its `--help` texts.

#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Every (policy, context) configuration a species run reports, in `curves.csv`'s names:
/// the lawnmower and each greedy signal, with both buffers where it uses one.
pub const CONFIGS: [(&str, &str); 10] = [
    ("lawnmower", "none"),
    ("target", "fixed"),
    ("target", "running"),
    ("ec", "fixed"),
    ("ec", "running"),
    ("target+ec", "fixed"),
    ("target+ec", "running"),
    ("segmentation", "none"),
    ("segmentation+target", "fixed"),
    ("segmentation+target", "running"),
];

/// A seeded RNG for a test, so a failure reproduces.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// `n` values uniform in [-1, 1).
pub fn uniform(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
}

/// A fresh temporary directory, removed when dropped.
pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().expect("create a temporary directory")
}

/// Runs the built `reefscout` binary with `args`, with a backtrace requested so a panic
/// would show one, and returns its output.
pub fn reefscout(args: &[&str]) -> std::process::Output {
    // Mesa's Vulkan loader warns on stderr when XDG_RUNTIME_DIR is unset; give it one.
    let runtime = std::env::temp_dir().join("reefscout-test-xdg");
    std::fs::create_dir_all(&runtime).expect("create XDG_RUNTIME_DIR for tests");
    std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"))
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .env("XDG_RUNTIME_DIR", &runtime)
        .output()
        .expect("run the reefscout binary")
}

/// `n` values from a standard normal distribution (Box–Muller), for isotropic noise.
pub fn normal(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| {
            let u: f64 = rng.random_range(f64::EPSILON..1.0);
            let v: f64 = rng.random_range(0.0..1.0);
            ((-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()) as f32
        })
        .collect()
}

/// The subcommands `reefscout SUB --help` lists under `Commands:` (not `help`).
pub fn subcommands(prefix: &[&str]) -> Vec<String> {
    let mut args = prefix.to_vec();
    args.push("--help");
    let o = reefscout(&args);
    let help = String::from_utf8_lossy(&o.stdout).into_owned();
    help.lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|c| *c != "help")
        .map(String::from)
        .collect()
}

/// Each `--flag <V> … [default: D]` of a help text, as (flag, D).
pub fn shown_defaults(help: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut flag: Option<String> = None;
    for line in help.lines() {
        let t = line.trim_start();
        // A flag's line; "- name: help" lines list a flag's possible values.
        if t.starts_with('-') && !t.starts_with("- ") {
            flag = t
                .split([' ', ','])
                .find(|w| w.starts_with("--"))
                .filter(|_| t.contains('<'))
                .map(String::from);
        }
        if let (Some(f), Some(at)) = (&flag, t.find("[default: ")) {
            let rest = &t[at + "[default: ".len()..];
            out.push((f.clone(), rest[..rest.find(']').unwrap()].to_string()));
            flag = None;
        }
    }
    out
}

/// Every command path: each subcommand, then each of its nested ones (`["site", "check"]`).
pub fn every_command() -> Vec<Vec<String>> {
    let mut commands = Vec::new();
    for c in subcommands(&[]) {
        let nested = subcommands(&[&c]);
        commands.push(vec![c.clone()]);
        commands.extend(nested.into_iter().map(|n| vec![c.clone(), n]));
    }
    commands
}
