//! The machine's memory, so that a buffer that flags size (or a file read whole, see
//! [`crate::util::inputs`]) is refused up front when it cannot fit, with a message naming
//! what asked for it.

use crate::{Error, Result};

/// Physical memory in bytes (`MemTotal` of `/proc/meminfo`), or `None` where it cannot be
/// read (not Linux): callers then apply only their own fixed limits.
pub fn total_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    parse_mem_total(&text)
}

fn parse_mem_total(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// Refuses settings whose largest buffer, an estimate of `bytes` (computed wide, so no
/// product of sizes overflows), would not fit in this machine's memory, before anything
/// is allocated. `flags` names the settings as the user typed them, with their values.
pub fn check_estimate(flags: &str, what: &str, bytes: u128) -> Result<()> {
    let Some(total) = total_bytes() else {
        return Ok(());
    };
    if bytes > total as u128 {
        return Err(Error::input(
            flags,
            format!(
                "{what} would need about {}, more than this machine's {} of memory",
                human_bytes(bytes),
                human_bytes(total as u128)
            ),
        ));
    }
    Ok(())
}

/// A byte count in the largest binary unit that keeps it at 1 or more: `512 B`, `3.8 GiB`,
/// and in exponent form past 10⁴ TiB, `1.25e6 TiB`.
pub fn human_bytes(bytes: u128) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = bytes as f64;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < UNITS.len() {
        v /= 1024.0;
        unit += 1;
    }
    match (unit, v) {
        (0, _) => format!("{bytes} B"),
        (_, v) if v >= 1e4 => format!("{v:.2e} {}", UNITS[unit]),
        (_, v) => format!("{v:.1} {}", UNITS[unit]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mem_total_is_read_in_bytes() {
        let text = "MemFree:  100 kB\nMemTotal:       24683520 kB\n";
        assert_eq!(parse_mem_total(text), Some(24683520 * 1024));
        assert_eq!(parse_mem_total("MemFree: 1 kB\n"), None);
        assert_eq!(parse_mem_total("MemTotal: lots kB\n"), None);
    }

    #[test]
    fn byte_counts_print_compactly() {
        assert_eq!(human_bytes(512), "512 B");
        assert_eq!(human_bytes(1536), "1.5 KiB");
        assert_eq!(human_bytes(3_800_000_000), "3.5 GiB");
        assert_eq!(human_bytes(40 << 30), "40.0 GiB");
        assert_eq!(human_bytes(300 << 40), "300.0 TiB");
        assert_eq!(human_bytes(u128::MAX), "3.09e26 TiB");
    }

    #[test]
    fn an_estimate_over_the_memory_is_refused_naming_the_flags() {
        let Some(total) = total_bytes() else {
            return;
        };
        assert!(check_estimate("--grid 3", "a store", total as u128 / 2).is_ok());
        let e = check_estimate("--grid 9000 --dim 768", "a store", total as u128 + 1)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("invalid input --grid 9000 --dim 768: a store would need about"));
        assert!(e.ends_with("of memory"), "{e}");
    }

    #[test]
    fn this_machine_reports_its_memory() {
        if cfg!(target_os = "linux") {
            assert!(total_bytes().is_some_and(|b| b > 1 << 20));
        }
    }
}
