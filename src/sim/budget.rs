//! What a run will hold in memory, estimated from its settings before it starts: a trial
//! count, grid, synthetic store or cache cap that cannot fit is refused up front, naming
//! the flags or keys that set it, instead of aborting mid-run when an allocation fails.

use crate::site::{Cell, Grid};
use crate::survey::policy::Policy;
use crate::util::memory::{check_estimate, total_bytes};
use crate::{Error, Result};
use std::mem::size_of;

/// The default cache cap in MiB where the machine has room: with a d=768 site's 3.8 GB
/// store (and its 1.9 GB bf16 copy on AMX) it keeps one run under 10 GB, so it fits a
/// 2-core, 24 GiB machine with room.
pub const DEFAULT_CACHE_MIB: usize = 4096;

/// The cache cap used when none is given: [`DEFAULT_CACHE_MIB`], or half the machine's
/// memory where that is less (a cap only bounds the cache, so no result changes).
pub fn default_cache_mib() -> usize {
    let half_mib = total_bytes().map_or(u64::MAX, |b| (b / 2) >> 20);
    DEFAULT_CACHE_MIB.min(half_mib.max(1) as usize)
}

/// The cache cap in bytes for `mib` MiB, as `flag` gives it: at least 1 MiB, and no more
/// than the machine's memory.
pub fn cache_bytes(flag: &str, mib: usize) -> Result<usize> {
    let bytes = mib
        .checked_mul(1 << 20)
        .filter(|_| mib >= 1)
        .ok_or_else(|| Error::config(flag, mib, "must be a size in MiB, ≥ 1"))?;
    check_estimate(
        &format!("{flag} {mib}"),
        "a pair-score cache filled to that cap",
        bytes as u128,
    )?;
    Ok(bytes)
}

/// Bytes of one trial on `grid` besides its planner: the visited map, the cumulative
/// reward, the path, and the set of images sampled (at most one entry per cell).
fn trial_bytes(grid: &Grid) -> u128 {
    let per_cell = 1 + size_of::<f64>() + size_of::<Cell>() + 2 * size_of::<usize>();
    grid.cells() as u128 * per_cell as u128 + size_of::<f64>() as u128
}

/// An estimate of the state every trial of `policies` holds at once on `grid`, with
/// `trials` trials per randomly started policy (the simulator runs them in lockstep).
pub fn trial_state_bytes(grid: &Grid, policies: &[Policy], trials: usize) -> u128 {
    policies
        .iter()
        .map(|p| {
            let runs = match p.planner.fixed_start(grid) {
                Some(_) => 1,
                None => trials as u128,
            };
            runs * (trial_bytes(grid) + p.planner.state_bytes(grid))
        })
        .sum()
}

/// Refuses `trials` trials of `policies` on `grid` when their state would not fit in
/// memory; `setting` names the trial count (and what else set the size) as the user
/// wrote it.
pub fn check_trials_fit(
    setting: &str,
    grid: &Grid,
    policies: &[Policy],
    trials: usize,
) -> Result<()> {
    check_estimate(
        setting,
        &format!(
            "the trials' state ({} policies on a {}×{} grid)",
            policies.len(),
            grid.rows,
            grid.cols
        ),
        trial_state_bytes(grid, policies, trials),
    )
}

/// Refuses a synthetic site whose f32 embedding store (`grid`² images of `patch_side`²
/// patches of `dim` floats) would not fit in memory; `setting` names the three as the user
/// wrote them.
pub fn check_synthetic_store_fits(
    setting: &str,
    grid: usize,
    patch_side: usize,
    dim: usize,
) -> Result<()> {
    let patches = patch_side as u128 * patch_side as u128;
    let bytes = grid as u128 * grid as u128 * patches * dim as u128 * 4;
    check_estimate(setting, "one synthetic site's f32 embedding store", bytes)
}

/// The square grid of a synthetic site `side` cells a side, for the trials' estimate (the
/// cell size enters no estimate).
pub fn synthetic_grid(side: usize) -> Grid {
    Grid {
        rows: side,
        cols: side,
        cell_m: 1.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::survey::policy::parse_policies;

    #[test]
    fn trial_state_grows_with_trials_and_the_gp_factor_with_the_grid_squared() {
        let grid = synthetic_grid;
        // The lawnmower comes first in every list, and runs once whatever the trial count.
        let [lawn, greedy, gp] = ["lawnmower", "target", "gp-ucb:target"]
            .map(|p| parse_policies(&[p.to_string()]).unwrap());
        let once = trial_state_bytes(&grid(30), &lawn, 1000);
        assert_eq!(lawn.len(), 1);
        assert_eq!(trial_state_bytes(&grid(30), &lawn, 1), once);
        let one = trial_state_bytes(&grid(30), &greedy, 1) - once;
        assert_eq!(trial_state_bytes(&grid(30), &greedy, 100), once + 100 * one);
        // 3600 cells: the packed factor alone is 3600·3601/2 doubles.
        assert!(trial_state_bytes(&grid(60), &gp, 1) > 3600 * 3601 / 2 * 8);
        // A trial's cumulative reward and path alone are 24 bytes a cell.
        assert!(trial_state_bytes(&grid(4096), &greedy, 100) > 100 * 4096 * 4096 * 24);
    }

    #[test]
    fn a_cache_cap_over_the_memory_is_refused_and_the_default_fits() {
        assert_eq!(cache_bytes("--cache-mib", 4).unwrap(), 4 << 20);
        assert!(cache_bytes("--cache-mib", 0).is_err());
        assert!(cache_bytes("--cache-mib", default_cache_mib()).is_ok());
        if total_bytes().is_some() {
            let e = cache_bytes("--cache-mib", 1 << 40).unwrap_err().to_string();
            assert!(e.starts_with("invalid input --cache-mib 1099511627776: a pair-score cache"));
        }
    }
}
