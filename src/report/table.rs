//! A plain-text summary of reward curves for the terminal: the percent of target sampled at a
//! few chosen times, one row per curve, so a run's outcome can be read at a glance without
//! opening the CSV or the plots.

use crate::sim::curves::RewardCurve;

/// Renders an aligned table with columns site, species, policy, context, then the mean percent
/// of target sampled at each of `times` (headed `t=25`, `t=50`, ...), to one decimal.
///
/// Rows are grouped by (site, species), groups in order of first appearance and separated by
/// a blank line; within a group, curves keep their input order. A time past the end of a
/// curve shows as `-`. The result ends with a newline.
pub fn reward_table(curves: &[RewardCurve], times: &[usize]) -> String {
    let mut header: Vec<String> = ["site", "species", "policy", "context"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    header.extend(times.iter().map(|t| format!("t={t}")));
    let text_cols = 4;

    // Group while keeping first-appearance order of (site, species).
    let mut groups: Vec<(&str, &str, Vec<&RewardCurve>)> = Vec::new();
    for c in curves {
        match groups
            .iter_mut()
            .find(|(site, species, _)| *site == c.site && *species == c.species)
        {
            Some((_, _, members)) => members.push(c),
            None => groups.push((&c.site, &c.species, vec![c])),
        }
    }

    let rows: Vec<Vec<Vec<String>>> = groups
        .iter()
        .map(|(_, _, members)| {
            members
                .iter()
                .map(|c| {
                    let mut row = vec![
                        c.site.clone(),
                        c.species.clone(),
                        c.policy.policy_name(),
                        c.policy.context_name().to_string(),
                    ];
                    row.extend(times.iter().map(|&t| match c.mean_pct.get(t) {
                        Some(v) => format!("{v:.1}"),
                        None => "-".to_string(),
                    }));
                    row
                })
                .collect()
        })
        .collect();

    let mut widths: Vec<usize> = header.iter().map(|h| h.chars().count()).collect();
    for row in rows.iter().flatten() {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }

    let render = |cells: &[String]| -> String {
        let mut line = String::new();
        for (i, (cell, &w)) in cells.iter().zip(&widths).enumerate() {
            if i > 0 {
                line.push_str("  ");
            }
            if i < text_cols {
                line.push_str(&format!("{cell:<w$}"));
            } else {
                line.push_str(&format!("{cell:>w$}"));
            }
        }
        line.truncate(line.trim_end().len());
        line.push('\n');
        line
    };

    let mut out = render(&header);
    let rule: Vec<String> = widths.iter().map(|&w| "-".repeat(w)).collect();
    out.push_str(&render(&rule));
    for (g, group) in rows.iter().enumerate() {
        if g > 0 {
            out.push('\n');
        }
        for row in group {
            out.push_str(&render(row));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::curves::TIME_POINTS;

    fn curve(site: &str, species: &str, policy: &str, context: &str, slope: f64) -> RewardCurve {
        RewardCurve {
            site: site.into(),
            species: species.into(),
            policy: crate::survey::policy::PolicyId::from_columns(policy, context).unwrap(),
            mean_pct: (0..TIME_POINTS)
                .map(|t| (t as f64 * slope).min(100.0))
                .collect(),
            std_pct: vec![1.0; TIME_POINTS],
            trials: 10,
        }
    }

    #[test]
    fn table_holds_values_grouped_and_aligned() {
        let curves = [
            curve("palau", "acropora", "lawnmower", "none", 1.0),
            curve("hawaii", "porites", "target", "fixed", 2.0),
            curve("palau", "acropora", "target+ec", "running", 1.5),
        ];
        let table = reward_table(&curves, &[25, 40, 50, 100, 150]);
        println!("{table}");
        let lines: Vec<&str> = table.lines().collect();

        assert!(lines[0].starts_with("site"));
        for h in ["t=25", "t=40", "t=50", "t=100", "t=150"] {
            assert!(lines[0].contains(h), "{}", lines[0]);
        }
        // Both palau rows come before the hawaii group, which follows a blank line.
        assert!(lines[2].contains("lawnmower"));
        assert!(lines[3].contains("target+ec") && lines[3].contains("running"));
        assert_eq!(lines[4], "");
        assert!(lines[5].starts_with("hawaii"));

        let cells: Vec<&str> = lines[3].split_whitespace().collect();
        assert_eq!(cells[4..], ["37.5", "60.0", "75.0", "100.0", "-"]);
        let cells: Vec<&str> = lines[5].split_whitespace().collect();
        assert_eq!(cells[4..], ["50.0", "80.0", "100.0", "100.0", "-"]);

        // Right-aligned number columns end at the same character position on every row.
        let end_of = |l: &str, s: &str| l.rfind(s).unwrap() + s.len();
        assert_eq!(end_of(lines[0], "t=25"), end_of(lines[2], "25.0"));
        assert_eq!(end_of(lines[0], "t=25"), end_of(lines[5], "50.0"));
    }

    #[test]
    fn empty_table_has_header_and_rule() {
        let table = reward_table(&[], &[50]);
        assert_eq!(table.lines().count(), 2);
        assert!(table.contains("t=50"));
    }
}
