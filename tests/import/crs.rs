//! The CRS conversions against GDAL's `gdaltransform` (PROJ underneath), to 1 mm.

use super::gdal;
use glam::DVec3;
use reefscout::import::crs::{ecef_to_geodetic, geodetic_to_ecef, Crs};

/// A few dozen geographic points over both hemispheres, many UTM zones, a zone's edges,
/// the high latitudes UTM still covers and heights from the deep sea to the air.
fn points() -> Vec<DVec3> {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut v: Vec<DVec3> = (0..36)
        .map(|_| {
            DVec3::new(
                -180.0 + 360.0 * next(),
                -80.0 + 164.0 * next(),
                -6000.0 + 12000.0 * next(),
            )
        })
        .collect();
    // A zone's edges (3° from its central meridian), the equator, and the real camera.
    v.extend([
        DVec3::new(-126.0 + 1e-9, 45.0, 0.0),
        DVec3::new(-120.0 - 1e-9, -45.0, 10.0),
        DVec3::new(145.77, 0.0, -20.0),
        DVec3::new(-120.417985477, 39.41191747, 2420.109),
    ]);
    v
}

fn lines(ps: &[DVec3]) -> String {
    ps.iter()
        .map(|p| format!("{:.12} {:.12} {:.6}\n", p.x, p.y, p.z))
        .collect()
}

#[test]
fn ecef_and_geodetic_agree_with_gdaltransform_to_a_millimetre() {
    if !gdal::have(&["gdaltransform"], false) {
        return;
    }
    let geo = points();
    let ecef: Vec<DVec3> = geo.iter().map(|g| geodetic_to_ecef(*g)).collect();
    let theirs = gdal::rows(&gdal::run(
        "gdaltransform",
        &["-s_srs", "EPSG:4979", "-t_srs", "EPSG:4978"],
        &lines(&geo),
    ));
    assert_eq!(theirs.len(), geo.len());
    for (mine, t) in ecef.iter().zip(&theirs) {
        let d = (*mine - DVec3::new(t[0], t[1], t[2])).length();
        assert!(d < 1e-3, "{mine} vs {t:?}: {d} m");
    }
    // Backward, from GDAL's own ECEF: compare positions in metres (through the exact
    // forward formula, checked above) and heights.
    let back = gdal::rows(&gdal::run(
        "gdaltransform",
        &["-s_srs", "EPSG:4978", "-t_srs", "EPSG:4979"],
        &lines(&ecef),
    ));
    for (p, t) in ecef.iter().zip(&back) {
        let mine = ecef_to_geodetic(*p);
        let d = (geodetic_to_ecef(mine) - geodetic_to_ecef(DVec3::new(t[0], t[1], t[2]))).length();
        assert!(d < 1e-3, "{mine} vs {t:?}: {d} m");
        assert!((mine.z - t[2]).abs() < 1e-3);
    }
}

#[test]
fn utm_agrees_with_gdaltransform_to_a_millimetre_both_ways() {
    if !gdal::have(&["gdaltransform"], false) {
        return;
    }
    let mut worst = 0.0f64;
    for g in points() {
        let epsg = reefscout::import::crs::utm_epsg_for(g.x, g.y);
        let crs = Crs::from_epsg(epsg).unwrap();
        let target = format!("EPSG:{epsg}");
        let line = format!("{:.12} {:.12} 0\n", g.x, g.y);
        let t = &gdal::rows(&gdal::run(
            "gdaltransform",
            &["-s_srs", "EPSG:4326", "-t_srs", &target],
            &line,
        ))[0];
        let mine = crs
            .from_ecef(geodetic_to_ecef(DVec3::new(g.x, g.y, 0.0)))
            .unwrap();
        let d = ((mine.x - t[0]).powi(2) + (mine.y - t[1]).powi(2)).sqrt();
        worst = worst.max(d);
        assert!(d < 1e-3, "{g} in {target}: {mine} vs {t:?}: {d} m");
        // Back from GDAL's easting and northing.
        let p = crs.to_ecef(DVec3::new(t[0], t[1], 0.0)).unwrap();
        let d = (p - geodetic_to_ecef(DVec3::new(g.x, g.y, 0.0))).length();
        worst = worst.max(d);
        assert!(d < 1e-3, "{g} back from {target}: {d} m");
    }
    eprintln!("worst UTM disagreement with gdaltransform: {worst:.2e} m");
}
