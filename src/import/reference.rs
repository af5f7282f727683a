//! Metashape's "Export Reference" CSV (the Reference pane's cameras, `File → Export →
//! Export Reference`), read into camera positions and rotations, because it is the other way
//! a survey's estimated poses leave Metashape: already in the chunk's CRS (the
//! orthomosaic's), without the XML's frames.
//!
//! The layout, as Metashape writes it: `#` comment lines first (`# Cameras (n)`,
//! `# CoordinateSystem: <WKT>` in scripted exports), then a header, itself often commented
//! (`#Label,X/Easting,Y/Northing,Z/Altitude,…,Yaw,Pitch,Roll,…,X_est,Y_est,Z_est,Yaw_est,
//! Pitch_est,Roll_est,…`), then one row per camera. The delimiter is the header's comma,
//! tab or semicolon (else blanks). Columns are found by name, trimmed and case-blind:
//! - the label: `Label` (or `Name`); an optional `Enable`/`Enabled` (0 or false skips);
//! - the position: the estimated `X_est, Y_est, Z_est` where the file has them, else the
//!   measured `X`/`X/Easting`/`X/Longitude`/`Easting`, and likewise y and z;
//! - the angles, `ypr` (`Yaw`, `Pitch`, `Roll`) or `opk` (`Omega`, `Phi`, `Kappa`), as the
//!   export chose, estimated (`…_est`) before measured, in degrees.
//!
//! Rows whose estimated values are empty (cameras not aligned) or that are disabled are
//! skipped and counted with their labels.
//!
//! Rotations, camera → grid (x east, y north, z up), in OpenCV's camera frame:
//! - `opk`: Rx(ω)·Ry(φ)·Rz(κ) maps the photogrammetric camera (x right, y up, z back) to the
//!   grid; at zero the camera looks down with its image's top to grid north, and κ turns it
//!   counter-clockwise (heading −κ);
//! - `ypr`: Rz(−yaw)·Rx(pitch)·Ry(roll) of that same nadir, north-up camera: yaw is the
//!   bearing of the image's top (as the real drone export in the tests confirms), a positive
//!   pitch tilts the view towards the image's top; the sign of roll (a positive roll turns
//!   the view towards the image's left) is taken from this rule, not checked against
//!   Metashape.

use crate::import::metashape::SkipReason;
use crate::{Error, Result};
use glam::{DMat3, DVec3};
use std::collections::BTreeMap;
use std::path::Path;

/// The largest reference CSV read (256 MiB).
pub const MAX_REFERENCE_BYTES: u64 = 256 << 20;

/// Which angles the export holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Angles {
    /// Yaw, pitch, roll.
    Ypr,
    /// Omega, phi, kappa.
    Opk,
}

impl Angles {
    pub const ALL: [Angles; 2] = [Angles::Ypr, Angles::Opk];

    /// `ypr` or `opk`, as `--angles` takes them.
    pub fn parse(s: &str) -> Result<Angles> {
        match s {
            "ypr" => Ok(Angles::Ypr),
            "opk" => Ok(Angles::Opk),
            _ => Err(Error::config("--angles", s, "want ypr or opk")),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Angles::Ypr => "ypr",
            Angles::Opk => "opk",
        }
    }

    fn names(self) -> [&'static str; 3] {
        match self {
            Angles::Ypr => ["yaw", "pitch", "roll"],
            Angles::Opk => ["omega", "phi", "kappa"],
        }
    }

    /// Camera → grid rotation (OpenCV camera frame) of three angles in degrees.
    pub fn rotation(self, a: [f64; 3]) -> DMat3 {
        let [a0, a1, a2] = a.map(f64::to_radians);
        let flip = DMat3::from_diagonal(DVec3::new(1.0, -1.0, -1.0));
        match self {
            Angles::Opk => {
                DMat3::from_rotation_x(a0)
                    * DMat3::from_rotation_y(a1)
                    * DMat3::from_rotation_z(a2)
                    * flip
            }
            Angles::Ypr => {
                DMat3::from_rotation_z(-a0)
                    * DMat3::from_rotation_x(a1)
                    * DMat3::from_rotation_y(a2)
                    * flip
            }
        }
    }
}

crate::util::choice::named_choice!(Angles, {
    Angles::Ypr => "yaw, pitch, roll",
    Angles::Opk => "omega, phi, kappa",
});

/// One camera of the export.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceCamera {
    pub label: String,
    /// Position in the export's CRS.
    pub position: DVec3,
    /// The three angles as written, in degrees.
    pub angles: [f64; 3],
    /// Camera → grid rotation, OpenCV camera frame.
    pub rotation: DMat3,
    /// The file's line.
    pub line: usize,
}

/// A whole export.
#[derive(Debug, Clone)]
pub struct ReferenceSet {
    pub cameras: Vec<ReferenceCamera>,
    /// Whether positions and angles are the estimated (`_est`) columns.
    pub estimated: bool,
    /// The `# CoordinateSystem:` WKT, where the file gives it.
    pub crs_wkt: Option<String>,
    pub skipped: BTreeMap<SkipReason, Vec<String>>,
}

/// Reads an "Export Reference" CSV with the given angles.
pub fn read_reference(path: &Path, angles: Angles) -> Result<ReferenceSet> {
    crate::util::inputs::check_regular_file(path, "reference CSV", MAX_REFERENCE_BYTES)?;
    let text = std::fs::read_to_string(path).map_err(|e| Error::io("read", path, e))?;
    parse_reference(path, &text, angles)
}

/// Splits a line by the delimiter (`None`: runs of blanks).
fn split(line: &str, delim: Option<char>) -> Vec<&str> {
    match delim {
        Some(d) => line.split(d).map(str::trim).collect(),
        None => line.split_whitespace().collect(),
    }
}

/// Parses export text; `path` names the file in errors.
pub fn parse_reference(path: &Path, text: &str, angles: Angles) -> Result<ReferenceSet> {
    let bad = |why: String| Error::format(path, why);
    let mut crs_wkt = None;
    let mut header: Option<(Vec<String>, Option<char>)> = None;
    let mut cameras = Vec::new();
    let mut skipped: BTreeMap<SkipReason, Vec<String>> = BTreeMap::new();
    let mut cols: Option<Columns> = None;
    for (n, raw) in text.lines().enumerate() {
        let line_no = n + 1;
        let line = raw.trim_start_matches('\u{feff}').trim_end_matches('\r');
        if line.trim().is_empty() {
            continue;
        }
        let comment = line.trim_start().strip_prefix('#');
        if header.is_none() {
            let body = comment.unwrap_or(line).trim();
            if let Some(wkt) = body.strip_prefix("CoordinateSystem:") {
                crs_wkt = Some(wkt.trim().to_string());
                continue;
            }
            let first = body
                .split([',', '\t', ';', ' '])
                .next()
                .unwrap_or("")
                .trim()
                .to_ascii_lowercase();
            if first == "label" || first == "name" {
                let delim = [',', '\t', ';']
                    .into_iter()
                    .map(|d| (body.matches(d).count(), d))
                    .max()
                    .filter(|(c, _)| *c > 0)
                    .map(|(_, d)| d);
                let names: Vec<String> = split(body, delim)
                    .iter()
                    .map(|s| s.to_ascii_lowercase())
                    .collect();
                let c = Columns::find(&names, angles)
                    .map_err(|why| bad(format!("line {line_no}: header: {why}")))?;
                cols = Some(c);
                header = Some((names, delim));
                continue;
            }
            if comment.is_some() {
                continue;
            }
            return Err(bad(format!(
                "line {line_no}: a row before any header (want a header such as #Label,X/Easting,Y/Northing,Z/Altitude,…)"
            )));
        }
        if comment.is_some() {
            continue;
        }
        let (_, delim) = header.as_ref().expect("set above");
        let c = cols.as_ref().expect("set with the header");
        let fields = split(line, *delim);
        let get = |i: usize| fields.get(i).copied().unwrap_or("");
        let label = get(c.label).to_string();
        if label.is_empty() {
            return Err(bad(format!("line {line_no}: no label")));
        }
        if let Some(e) = c.enable {
            if matches!(get(e).to_ascii_lowercase().as_str(), "0" | "false") {
                skipped.entry(SkipReason::Disabled).or_default().push(label);
                continue;
            }
        }
        let wanted: Vec<usize> = c.position.iter().chain(&c.angles).copied().collect();
        if wanted.iter().any(|&i| get(i).is_empty()) {
            skipped
                .entry(SkipReason::NotAligned)
                .or_default()
                .push(label);
            continue;
        }
        let mut v = [0f64; 6];
        for (k, &i) in wanted.iter().enumerate() {
            let s = get(i);
            v[k] = match s.parse::<f64>() {
                Ok(x) if x.is_finite() => x,
                _ => {
                    let (names, _) = header.as_ref().expect("set above");
                    return Err(bad(format!(
                        "line {line_no}: camera {label:?}: {} {s:?} is not a finite number",
                        names[i]
                    )));
                }
            };
        }
        let a = [v[3], v[4], v[5]];
        cameras.push(ReferenceCamera {
            label,
            position: DVec3::new(v[0], v[1], v[2]),
            angles: a,
            rotation: angles.rotation(a),
            line: line_no,
        });
    }
    let Some(c) = cols else {
        return Err(bad(
            "no header line (want one such as #Label,X/Easting,Y/Northing,Z/Altitude,…)".into(),
        ));
    };
    Ok(ReferenceSet {
        cameras,
        estimated: c.estimated,
        crs_wkt,
        skipped,
    })
}

struct Columns {
    label: usize,
    enable: Option<usize>,
    position: [usize; 3],
    angles: [usize; 3],
    estimated: bool,
}

impl Columns {
    fn find(names: &[String], angles: Angles) -> std::result::Result<Columns, String> {
        let name = |n: &String| n.trim_start_matches('#').trim().to_string();
        let names: Vec<String> = names.iter().map(name).collect();
        let at = |want: &dyn Fn(&str) -> bool| names.iter().position(|n| want(n));
        let label = at(&|n| n == "label" || n == "name").ok_or("no Label column")?;
        let enable = at(&|n| n == "enable" || n == "enabled");
        let est = |a: &str| at(&|n| n == format!("{a}_est"));
        let axis = |a: &'static str, words: &'static [&'static str]| {
            at(&move |n: &str| n == a || n.starts_with(&format!("{a}/")) || words.contains(&n))
        };
        let est_pos = [est("x"), est("y"), est("z")];
        let [n0, n1, n2] = angles.names();
        let est_ang = [est(n0), est(n1), est(n2)];
        if let ([Some(x), Some(y), Some(z)], [Some(a), Some(b), Some(c)]) = (est_pos, est_ang) {
            return Ok(Columns {
                label,
                enable,
                position: [x, y, z],
                angles: [a, b, c],
                estimated: true,
            });
        }
        let pos = [
            axis("x", &["easting", "longitude"]),
            axis("y", &["northing", "latitude"]),
            axis("z", &["altitude", "height"]),
        ];
        let heading: &'static [&'static str] = if angles == Angles::Ypr {
            &["heading"]
        } else {
            &[]
        };
        let ang = [
            at(&|n| n == n0 || heading.contains(&n)),
            at(&|n| n == n1),
            at(&|n| n == n2),
        ];
        match (pos, ang) {
            ([Some(x), Some(y), Some(z)], [Some(a), Some(b), Some(c)]) => Ok(Columns {
                label,
                enable,
                position: [x, y, z],
                angles: [a, b, c],
                estimated: false,
            }),
            ([Some(_), Some(_), Some(_)], _) => Err(format!(
                "no {}, {} and {} columns (the export's angles are not {}?)",
                n0,
                n1,
                n2,
                if angles == Angles::Ypr {
                    "ypr; try --angles opk"
                } else {
                    "opk; try --angles ypr"
                }
            )),
            _ => Err("no X, Y and Z (or X_est, Y_est, Z_est) columns".into()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::import::footprint::{footprint, Seafloor};
    use crate::import::metashape::Intrinsics;

    const GUI: &str = "# Cameras (3)\n\
#Label,X/Easting,Y/Northing,Z/Altitude,Accuracy_X/Y/Z_(m),Yaw,Pitch,Roll,Accuracy_Yaw/Pitch/Roll_(deg),Error_(m),X_error,Y_error,Z_error,Error_(deg),Yaw_error,Pitch_error,Roll_error,X_est,Y_est,Z_est,Yaw_est,Pitch_est,Roll_est\n\
IMG_1.JPG,500001,8200001,-10,10,0,0,0,10,0.1,0,0,0,0,0,0,0,500000.5,8200000.25,-12.5,90,0,0\n\
IMG_2.JPG,500002,8200002,-10,10,0,0,0,10,,,,,,,,,,,,,,\n\
IMG_3.JPG,500003,8200003,-10,10,0,0,0,10,0.1,0,0,0,0,0,0,0,500003.5,8200003.5,-12,180,10,0\n";

    #[test]
    fn gui_export_prefers_estimated_values_and_skips_unaligned() {
        let set = parse_reference(Path::new("ref.csv"), GUI, Angles::Ypr).unwrap();
        assert!(set.estimated);
        assert_eq!(set.cameras.len(), 2);
        assert_eq!(
            set.cameras[0].position,
            DVec3::new(500000.5, 8200000.25, -12.5)
        );
        assert_eq!(set.cameras[0].angles, [90.0, 0.0, 0.0]);
        assert_eq!(set.cameras[1].line, 5);
        assert_eq!(set.skipped[&SkipReason::NotAligned], vec!["IMG_2.JPG"]);
        let e = parse_reference(Path::new("ref.csv"), GUI, Angles::Opk)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 2: header: no omega, phi and kappa columns"),
            "{e}"
        );
    }

    #[test]
    fn scripted_export_with_crs_tabs_and_measured_only() {
        let text =
            "# CoordinateSystem: PROJCS[\"WGS 84 / UTM zone 55S\",AUTHORITY[\"EPSG\",\"32755\"]]\n\
Label\tEnable\tX\tY\tZ\tOmega\tPhi\tKappa\n\
a.jpg\t1\t1\t2\t3\t0\t0\t45\n\
b.jpg\t0\t1\t2\t3\t0\t0\t45\n\
c.jpg\t1\t1\tx\t3\t0\t0\t45\n";
        let e = parse_reference(Path::new("ref.txt"), text, Angles::Opk)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "ref.txt: line 5: camera \"c.jpg\": y \"x\" is not a finite number"
        );
        let text = text.lines().take(4).collect::<Vec<_>>().join("\n");
        let set = parse_reference(Path::new("ref.txt"), &text, Angles::Opk).unwrap();
        assert!(!set.estimated);
        assert_eq!(
            set.crs_wkt
                .as_deref()
                .map(crate::import::metashape::outer_epsg),
            Some(Some(32755))
        );
        assert_eq!(set.cameras.len(), 1);
        assert_eq!(set.skipped[&SkipReason::Disabled], vec!["b.jpg"]);
        let e = parse_reference(Path::new("r"), "IMG,1,2,3\n", Angles::Ypr)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("r: line 1: a row before any header"), "{e}");
    }

    fn k() -> Intrinsics {
        Intrinsics {
            width: 400,
            height: 300,
            fx: 250.0,
            fy: 250.0,
            skew: 0.0,
            cx: 200.0,
            cy: 150.0,
            k: [0.0; 4],
            p: [0.0; 2],
        }
    }

    #[test]
    fn angle_conventions_give_the_documented_headings_and_tilts() {
        let head = |a: Angles, v: [f64; 3]| {
            footprint(
                "x",
                DVec3::ZERO,
                &a.rotation(v),
                &k(),
                Seafloor::Altitude(1.0),
            )
            .unwrap()
        };
        for (yaw, want) in [(0.0, 0.0), (90.0, 90.0), (200.0, 200.0)] {
            assert!((head(Angles::Ypr, [yaw, 0.0, 0.0]).heading_deg - want).abs() < 1e-9);
        }
        for (kappa, want) in [(0.0, 0.0), (90.0, 270.0), (-30.0, 30.0)] {
            assert!((head(Angles::Opk, [0.0, 0.0, kappa]).heading_deg - want).abs() < 1e-9);
        }
        // Pitch 20° at yaw 90°: the view leans east, the image's top still east.
        let f = head(Angles::Ypr, [90.0, 20.0, 0.0]);
        assert!(
            (f.ground.x - 20f64.to_radians().tan()).abs() < 1e-12 && f.ground.y.abs() < 1e-12,
            "{}",
            f.ground
        );
        assert!((f.heading_deg - 90.0).abs() < 1e-9);
        // Roll 10° at yaw 0: the view leans towards the image's left (west).
        let f = head(Angles::Ypr, [0.0, 0.0, 10.0]);
        assert!(
            f.ground.x < -0.1 && f.ground.y.abs() < 1e-12,
            "{}",
            f.ground
        );
        for a in [Angles::Ypr, Angles::Opk] {
            let r = a.rotation([12.0, -7.0, 33.0]);
            assert!((r.determinant() - 1.0).abs() < 1e-12);
        }
    }
}
