//! `curves.csv`: every reward curve in long format, one row per (curve, time point), so
//! spreadsheets, pandas or R can reload the results and redraw or compare them without
//! running the simulator again. Fields are written by the `csv` crate, quoted per RFC 4180
//! where they need it, so a site or species name with a comma, quote or line break reads
//! back as it was.

use crate::sim::curves::{RewardCurve, TIME_POINTS};
use crate::sim::TrialPath;

/// A CSV writer into memory, `\n`-terminated.
pub fn writer(capacity: usize) -> csv::Writer<Vec<u8>> {
    csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::with_capacity(capacity))
}

/// Writes one record; writing into a Vec cannot fail.
pub fn record(w: &mut csv::Writer<Vec<u8>>, fields: &[&str]) {
    w.write_record(fields).expect("writing CSV into memory");
}

/// The text of a finished writer.
pub fn finish(w: csv::Writer<Vec<u8>>) -> String {
    let bytes = w.into_inner().expect("flushing CSV into memory");
    String::from_utf8(bytes).expect("CSV of UTF-8 fields is UTF-8")
}

/// The header line of `curves.csv`, without the newline.
pub const HEADER: &str = "site,species,policy,context,time_pct,mean_pct,std_pct,trials";

/// Renders `curves` as CSV: [`HEADER`], then 101 rows per curve (time_pct 0..=100), with
/// mean and standard deviation to 4 decimals. Lines end with `\n`; a text field is quoted
/// (RFC 4180: in double quotes, inner quotes doubled) only where it holds a comma, a quote
/// or a line break.
///
/// # Panics
/// If a curve does not hold exactly [`TIME_POINTS`] means and standard deviations. Curves
/// built by the simulator always do.
pub fn curves_csv(curves: &[RewardCurve]) -> String {
    let mut w = writer(64 + curves.len() * TIME_POINTS * 48);
    record(&mut w, &HEADER.split(',').collect::<Vec<_>>());
    for c in curves {
        let (policy, context) = (c.policy.policy_name(), c.policy.context_name());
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
        let trials = c.trials.to_string();
        for (t, (mean, std)) in c.mean_pct.iter().zip(&c.std_pct).enumerate() {
            let (t, mean, std) = (t.to_string(), format!("{mean:.4}"), format!("{std:.4}"));
            record(
                &mut w,
                &[
                    &c.site, &c.species, &policy, context, &t, &mean, &std, &trials,
                ],
            );
        }
    }
    finish(w)
}

/// The header line of a trajectories file, without the newline.
pub const TRAJECTORIES_HEADER: &str = "policy,context,trial,step,row,col";

/// Renders every trial's path: [`TRAJECTORIES_HEADER`], then one row per step, step 0 the
/// start cell.
pub fn trajectories_csv(paths: &[TrialPath]) -> String {
    let steps: usize = paths.iter().map(|p| p.cells.len()).sum();
    let mut w = writer(64 + steps * 32);
    record(&mut w, &TRAJECTORIES_HEADER.split(',').collect::<Vec<_>>());
    for path in paths {
        let (policy, context) = (path.policy.policy_name(), path.policy.context_name());
        let trial = path.trial.to_string();
        for (step, cell) in path.cells.iter().enumerate() {
            let (step, row, col) = (step.to_string(), cell.row.to_string(), cell.col.to_string());
            record(&mut w, &[&policy, context, &trial, &step, &row, &col]);
        }
    }
    finish(w)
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
    fn names_with_commas_quotes_and_newlines_round_trip() {
        let mut c = curve("target", "fixed", 1.0);
        c.site = "palau, \"north\"\nreef".into();
        c.species = "a,b\r\n".into();
        let text = curves_csv(&[c.clone()]);
        let mut r = csv::Reader::from_reader(text.as_bytes());
        assert_eq!(
            r.headers().unwrap().iter().collect::<Vec<_>>().join(","),
            HEADER
        );
        let rows: Vec<csv::StringRecord> = r.records().map(|r| r.unwrap()).collect();
        assert_eq!(rows.len(), TIME_POINTS);
        assert_eq!(&rows[3][0], c.site);
        assert_eq!(&rows[3][1], c.species);
        assert_eq!(&rows[3][4], "3");
        assert!(text.contains("\"palau, \"\"north\"\"\nreef\""), "{text}");
    }
}
