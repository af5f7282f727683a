//! Runs every target over every file of its corpus folder (`fuzz/corpus/<target>/`, or the
//! folder given as `replay DIR`, holding one folder per target), and says how many ran.

fn main() {
    let root = std::env::args_os()
        .nth(1)
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus"));
    for (name, target) in reefscout_fuzz::TARGETS {
        let dir = root.join(name);
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            if entry.path().is_file() {
                target(&std::fs::read(entry.path()).unwrap());
                n += 1;
            }
        }
        println!("{name}: {n} inputs from {}", dir.display());
    }
}
