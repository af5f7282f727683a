//! The WGSL sources of the GPU engine, one file per kernel in `shaders/`, compiled into the
//! binary with `include_str!` and looked up by [`Kernel`], so the engine and the naga test
//! below see exactly the same text. The score kernels share one prelude,
//! `score_common.wgsl` (the bound layout and the per-patch decision), prepended to each.

/// The file of the prelude shared by the score kernels.
pub const SCORE_COMMON_FILE: &str = "score_common.wgsl";
/// The prelude shared by the score kernels: structs, bindings, `step` and `store_decision`.
pub const SCORE_COMMON: &str = include_str!("../../shaders/score_common.wgsl");

/// Every compute kernel of the GPU engine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// Fused score kernel for CPU adapters (lavapipe): 8×4 register tiles, no workgroup
    /// memory, no barriers.
    ScoreRegTile,
    /// Fused score kernel for real GPUs: 64×32 workgroup tiles in shared memory.
    ScoreTiled,
    /// As [`Kernel::ScoreTiled`], with the per-row reduction done by subgroup shuffles.
    ScoreTiledSubgroup,
    /// Class counts per image and per sub-block.
    Counts,
}

impl Kernel {
    pub const ALL: [Kernel; 4] = [
        Kernel::ScoreRegTile,
        Kernel::ScoreTiled,
        Kernel::ScoreTiledSubgroup,
        Kernel::Counts,
    ];

    /// The file name under `shaders/`.
    pub fn file(self) -> &'static str {
        match self {
            Kernel::ScoreRegTile => "score_regtile.wgsl",
            Kernel::ScoreTiled => "score_tiled.wgsl",
            Kernel::ScoreTiledSubgroup => "score_tiled_sg.wgsl",
            Kernel::Counts => "counts.wgsl",
        }
    }

    /// Whether [`SCORE_COMMON`] is prepended to the kernel's file.
    pub fn uses_common(self) -> bool {
        self != Kernel::Counts
    }

    /// The WGSL source: the kernel's file, after [`SCORE_COMMON`] for the score kernels.
    pub fn source(self) -> &'static str {
        macro_rules! with_common {
            ($file:literal) => {
                concat!(
                    include_str!("../../shaders/score_common.wgsl"),
                    "\n",
                    include_str!($file)
                )
            };
        }
        match self {
            Kernel::ScoreRegTile => with_common!("../../shaders/score_regtile.wgsl"),
            Kernel::ScoreTiled => with_common!("../../shaders/score_tiled.wgsl"),
            Kernel::ScoreTiledSubgroup => with_common!("../../shaders/score_tiled_sg.wgsl"),
            Kernel::Counts => include_str!("../../shaders/counts.wgsl"),
        }
    }

    /// The entry point every kernel uses.
    pub fn entry(self) -> &'static str {
        "main"
    }
}

#[cfg(test)]
mod tests {
    use super::Kernel;
    use naga::valid::{Capabilities, ValidationFlags, Validator};

    fn validate(name: &str, src: &str) {
        let module = naga::front::wgsl::parse_str(src)
            .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(src)));
        Validator::new(ValidationFlags::all(), Capabilities::all())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(src)));
    }

    #[test]
    fn every_kernel_validates_with_naga() {
        for k in Kernel::ALL {
            validate(k.file(), k.source());
        }
    }

    /// Every `.wgsl` file on disk is a kernel here (or the score kernels' prelude), and its
    /// kernel's source is exactly the file (after the prelude), so a new file cannot be left
    /// out of the enum (and so of the naga test).
    #[test]
    fn every_wgsl_file_is_a_kernel_and_validates() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
        let mut seen = 0;
        for entry in std::fs::read_dir(&dir).expect("read shaders/") {
            let path = entry.expect("dir entry").path();
            if path.extension().and_then(|e| e.to_str()) != Some("wgsl") {
                continue;
            }
            let name = path.file_name().unwrap().to_string_lossy().to_string();
            let src = std::fs::read_to_string(&path).expect("read shader");
            if name == super::SCORE_COMMON_FILE {
                assert_eq!(
                    super::SCORE_COMMON,
                    src,
                    "{name} differs from its include_str!"
                );
                validate(&name, &src);
                continue;
            }
            let kernel = Kernel::ALL
                .iter()
                .find(|k| k.file() == name)
                .unwrap_or_else(|| panic!("{name} has no Kernel entry"));
            let want = if kernel.uses_common() {
                format!("{}\n{src}", super::SCORE_COMMON)
            } else {
                src
            };
            assert_eq!(
                kernel.source(),
                want,
                "{name} differs from its include_str!"
            );
            validate(&name, &want);
            seen += 1;
        }
        assert_eq!(seen, Kernel::ALL.len());
    }
}
