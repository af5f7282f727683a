//! CoralNet's annotation export and the two small CSVs that go with a label raster and
//! with CoralNet's short label codes, because point annotations are what most coral surveys
//! already have.
//!
//! - annotations: CoralNet's export, one row per point, with columns `Name` (the image),
//!   `Row` (y) and `Column` (x) in the image's pixels, and `Label` or, in newer exports,
//!   `Label code`; other columns are ignored, and header names are matched trimmed and
//!   case-blind;
//! - `LEGEND.csv`: `class,r,g,b`, one colour per class of a colour-coded label map;
//! - a label map: `code,species`, from CoralNet's codes to species names.

use crate::{Error, Result};
use std::collections::BTreeMap;
use std::path::Path;

/// The largest CSV read (512 MiB).
pub const MAX_CSV_BYTES: u64 = 512 << 20;

/// One annotated point.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// The image's `Name`, as written.
    pub image: String,
    /// `Column`, in pixels from the left.
    pub x: f64,
    /// `Row`, in pixels from the top.
    pub y: f64,
    /// The label code.
    pub label: String,
}

/// A class of a colour-coded label map.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LegendEntry {
    pub class: String,
    pub rgb: [u8; 3],
}

fn reader(path: &Path, what: &str) -> Result<csv::Reader<std::fs::File>> {
    crate::util::inputs::check_regular_file(path, what, MAX_CSV_BYTES)?;
    let f = std::fs::File::open(path).map_err(|e| Error::io("open", path, e))?;
    Ok(csv::ReaderBuilder::new().flexible(true).from_reader(f))
}

fn header(path: &Path, r: &mut csv::Reader<std::fs::File>) -> Result<Vec<String>> {
    let h = r
        .headers()
        .map_err(|e| Error::format(path, format!("header: {e}")))?;
    Ok(h.iter()
        .map(|s| s.trim().trim_start_matches('\u{feff}').to_ascii_lowercase())
        .collect())
}

fn line_of(rec: &csv::StringRecord) -> u64 {
    rec.position().map(|p| p.line()).unwrap_or(0)
}

fn field<'a>(path: &Path, rec: &'a csv::StringRecord, col: usize, name: &str) -> Result<&'a str> {
    match rec.get(col).map(str::trim) {
        Some(v) if !v.is_empty() => Ok(v),
        _ => Err(Error::format(
            path,
            format!("line {}: no {name}", line_of(rec)),
        )),
    }
}

/// Reads CoralNet's annotation export.
pub fn read_annotations(path: &Path) -> Result<Vec<Point>> {
    let mut r = reader(path, "CoralNet annotations")?;
    let h = header(path, &mut r)?;
    let find = |n: &str| h.iter().position(|c| c == n);
    let need = |n: &str| {
        find(&n.to_ascii_lowercase()).ok_or_else(|| {
            Error::format(
                path,
                format!("no {n} column (CoralNet's export has Name, Row, Column and Label or Label code)"),
            )
        })
    };
    let (name, row, col) = (need("Name")?, need("Row")?, need("Column")?);
    let label = find("label code")
        .or_else(|| find("label"))
        .ok_or_else(|| Error::format(path, "no Label or Label code column"))?;
    let mut out = Vec::new();
    for rec in r.records() {
        let rec = rec.map_err(|e| Error::format(path, e.to_string()))?;
        let pixel = |c: usize, what: &str| -> Result<f64> {
            let v = field(path, &rec, c, what)?;
            match v.parse::<f64>() {
                Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
                _ => Err(Error::format(
                    path,
                    format!(
                        "line {}: {what} {v:?} is not a pixel index (want a number ≥ 0)",
                        line_of(&rec)
                    ),
                )),
            }
        };
        out.push(Point {
            image: field(path, &rec, name, "Name")?.to_string(),
            y: pixel(row, "Row")?,
            x: pixel(col, "Column")?,
            label: field(path, &rec, label, "label")?.to_string(),
        });
    }
    Ok(out)
}

/// Reads `LEGEND.csv` (`class,r,g,b`); a class or a colour given twice is refused.
pub fn read_legend(path: &Path) -> Result<Vec<LegendEntry>> {
    let mut r = reader(path, "legend")?;
    let h = header(path, &mut r)?;
    if h != ["class", "r", "g", "b"] {
        return Err(Error::format(
            path,
            format!("header is {:?}, want class,r,g,b", h.join(",")),
        ));
    }
    let mut out: Vec<LegendEntry> = Vec::new();
    for rec in r.records() {
        let rec = rec.map_err(|e| Error::format(path, e.to_string()))?;
        let line = line_of(&rec);
        let class = field(path, &rec, 0, "class")?.to_string();
        let mut rgb = [0u8; 3];
        for (k, c) in ["r", "g", "b"].iter().enumerate() {
            let v = field(path, &rec, k + 1, c)?;
            rgb[k] = v.parse().map_err(|_| {
                Error::format(path, format!("line {line}: {c} {v:?} is not 0 to 255"))
            })?;
        }
        if let Some(prev) = out.iter().find(|e| e.class == class || e.rgb == rgb) {
            return Err(Error::format(
                path,
                if prev.class == class {
                    format!("line {line}: class {class:?} given twice")
                } else {
                    format!(
                        "line {line}: colour {rgb:?} of {class:?} is already {:?}'s",
                        prev.class
                    )
                },
            ));
        }
        out.push(LegendEntry { class, rgb });
    }
    if out.is_empty() {
        return Err(Error::format(path, "no classes"));
    }
    Ok(out)
}

/// Reads a label map (`code,species`); a code given twice is refused.
pub fn read_label_map(path: &Path) -> Result<BTreeMap<String, String>> {
    let mut r = reader(path, "label map")?;
    let h = header(path, &mut r)?;
    if h.len() < 2 || h[0] != "code" || h[1] != "species" {
        return Err(Error::format(
            path,
            format!("header is {:?}, want code,species", h.join(",")),
        ));
    }
    let mut out = BTreeMap::new();
    for rec in r.records() {
        let rec = rec.map_err(|e| Error::format(path, e.to_string()))?;
        let code = field(path, &rec, 0, "code")?.to_string();
        let species = field(path, &rec, 1, "species")?.to_string();
        if out.insert(code.clone(), species).is_some() {
            return Err(Error::format(
                path,
                format!("line {}: code {code:?} given twice", line_of(&rec)),
            ));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(dir: &tempfile::TempDir, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn annotations_old_and_new_headers() {
        let d = tempfile::tempdir().unwrap();
        let old = file(&d, "a.csv", "Name,Date,Aux1,Row,Column,Label\nIMG_1.JPG,2020-01-01,x,1528,426,Porit\nIMG_1.JPG,2020-01-01,x,786,1104,CCA\n");
        let pts = read_annotations(&old).unwrap();
        assert_eq!(pts.len(), 2);
        assert_eq!(
            pts[0],
            Point {
                image: "IMG_1.JPG".into(),
                x: 426.0,
                y: 1528.0,
                label: "Porit".into()
            }
        );
        let new = file(
            &d,
            "b.csv",
            "\u{feff}Name, Row ,Column,Label code,Label ID\nDSC_0162.png,2108,960,Favia,7\n",
        );
        let pts = read_annotations(&new).unwrap();
        assert_eq!(
            (pts[0].x, pts[0].y, pts[0].label.as_str()),
            (960.0, 2108.0, "Favia")
        );
        let bad = file(&d, "c.csv", "Name,Row,Column,Label\nI.jpg,12,-3,CCA\n");
        let e = read_annotations(&bad).unwrap_err().to_string();
        assert!(
            e.ends_with("c.csv: line 2: Column \"-3\" is not a pixel index (want a number ≥ 0)"),
            "{e}"
        );
        let none = file(&d, "d.csv", "Name,Row,Label\n");
        assert!(read_annotations(&none)
            .unwrap_err()
            .to_string()
            .contains("no Column column"));
    }

    #[test]
    fn legend_and_label_map() {
        let d = tempfile::tempdir().unwrap();
        let l = file(
            &d,
            "LEGEND.csv",
            "class,r,g,b\nSea Star,255,0,0\nsand,10,20,30\n",
        );
        assert_eq!(
            read_legend(&l).unwrap()[1],
            LegendEntry {
                class: "sand".into(),
                rgb: [10, 20, 30]
            }
        );
        let l = file(&d, "L2.csv", "class,r,g,b\na,1,2,3\nb,1,2,3\n");
        let e = read_legend(&l).unwrap_err().to_string();
        assert!(
            e.ends_with("line 3: colour [1, 2, 3] of \"b\" is already \"a\"'s"),
            "{e}"
        );
        let l = file(&d, "L3.csv", "class,r,g,b\na,1,2,256\n");
        assert!(read_legend(&l)
            .unwrap_err()
            .to_string()
            .ends_with("line 2: b \"256\" is not 0 to 255"));
        let m = file(
            &d,
            "codes.csv",
            "code,species\nPorit,Porites\nCCA,crustose coralline algae\n",
        );
        assert_eq!(read_label_map(&m).unwrap()["Porit"], "Porites");
        let m = file(
            &d,
            "codes2.csv",
            "code,species\nPorit,Porites\nPorit,Other\n",
        );
        assert!(read_label_map(&m)
            .unwrap_err()
            .to_string()
            .ends_with("line 3: code \"Porit\" given twice"));
    }
}
