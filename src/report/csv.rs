//! `curves.csv`: every reward curve in long format, one row per (curve, time point), so
//! spreadsheets, pandas or R can reload the results and redraw or compare them without
//! running the simulator again.

use std::fmt::Write;

use crate::sim::curves::{RewardCurve, TIME_POINTS};
use crate::sim::TrialPath;

/// The header line of `curves.csv`, without the newline.
pub const HEADER: &str = "site,species,policy,context,time_pct,mean_pct,std_pct,trials";

/// Renders `curves` as CSV: [`HEADER`], then 101 rows per curve (time_pct 0..=100), with
/// mean and standard deviation to 4 decimals. Lines end with `\n`; nothing is quoted.
///
/// # Panics
/// If a text field holds a comma, quote, or line break (which would need quoting), or a curve
/// does not hold exactly [`TIME_POINTS`] means and standard deviations. Curves built by the
/// simulator satisfy both.
pub fn curves_csv(curves: &[RewardCurve]) -> String {
    let mut out = String::with_capacity(64 + curves.len() * TIME_POINTS * 48);
    out.push_str(HEADER);
    out.push('\n');
    for c in curves {
        let (policy, context) = (c.policy.policy_name(), c.policy.context_name());
        for (name, value) in [
            ("site", c.site.as_str()),
            ("species", c.species.as_str()),
            ("policy", policy.as_str()),
            ("context", context),
        ] {
            assert!(
                !value.contains([',', '"', '\n', '\r']),
                "curves_csv: {name} {value:?} holds a character that would need CSV quoting"
            );
        }
        assert!(
            c.mean_pct.len() == TIME_POINTS && c.std_pct.len() == TIME_POINTS,
            "curves_csv: curve {}/{}/{}/{} has {} means and {} stds, expected {TIME_POINTS}",
            c.site,
            c.species,
            policy,
            context,
            c.mean_pct.len(),
            c.std_pct.len()
        );
        for (t, (mean, std)) in c.mean_pct.iter().zip(&c.std_pct).enumerate() {
            // Writing into a String cannot fail.
            let _ = writeln!(
                out,
                "{},{},{},{},{t},{mean:.4},{std:.4},{}",
                c.site, c.species, policy, context, c.trials
            );
        }
    }
    out
}

/// The header line of a trajectories file, without the newline.
pub const TRAJECTORIES_HEADER: &str = "policy,context,trial,step,row,col";

/// Renders every trial's path: [`TRAJECTORIES_HEADER`], then one row per step, step 0 the
/// start cell.
pub fn trajectories_csv(paths: &[TrialPath]) -> String {
    let steps: usize = paths.iter().map(|p| p.cells.len()).sum();
    let mut out = String::with_capacity(64 + steps * 32);
    out.push_str(TRAJECTORIES_HEADER);
    out.push('\n');
    for path in paths {
        let (policy, context) = (path.policy.policy_name(), path.policy.context_name());
        for (step, cell) in path.cells.iter().enumerate() {
            let _ = writeln!(
                out,
                "{policy},{context},{},{step},{},{}",
                path.trial, cell.row, cell.col
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(policy: &str, context: &str, slope: f64) -> RewardCurve {
        RewardCurve {
            site: "palau".into(),
            species: "acropora".into(),
            policy: crate::survey::policy::PolicyId::from_columns(policy, context).unwrap(),
            mean_pct: (0..TIME_POINTS).map(|t| t as f64 * slope).collect(),
            std_pct: (0..TIME_POINTS).map(|t| t as f64 / 300.0).collect(),
            trials: 20,
        }
    }

    #[test]
    fn header_rows_and_values() {
        let csv = curves_csv(&[
            curve("lawnmower", "none", 1.0),
            curve("target+ec", "running", 0.5),
        ]);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], HEADER);
        assert_eq!(lines.len(), 1 + 2 * TIME_POINTS);
        assert!(csv.ends_with('\n'));

        // Row for the second curve at time_pct 25: mean 12.5, std 25/300.
        let row: Vec<&str> = lines[1 + TIME_POINTS + 25].split(',').collect();
        assert_eq!(row.len(), 8);
        assert_eq!(
            &row[..5],
            ["palau", "acropora", "target+ec", "running", "25"]
        );
        assert_eq!(row[5].parse::<f64>().unwrap(), 12.5);
        assert_eq!(row[6], "0.0833");
        assert_eq!(row[7], "20");

        let last: Vec<&str> = lines[TIME_POINTS].split(',').collect();
        assert_eq!(last[4], "100");
        assert_eq!(last[5], "100.0000");
    }

    #[test]
    fn empty_input_is_header_only() {
        assert_eq!(curves_csv(&[]), format!("{HEADER}\n"));
    }

    #[test]
    #[should_panic(expected = "CSV quoting")]
    fn comma_in_field_is_refused() {
        let mut c = curve("target", "none", 1.0);
        c.site = "palau, north".into();
        curves_csv(&[c]);
    }
}
