//! The WGSL sources of the GPU engine, one file per kernel in `shaders/`, compiled into the
//! binary with `include_str!` and looked up by [`Kernel`], so the engine and the naga test
//! of the GPU tests see exactly the same text. The score kernels share one prelude,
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
