//! The coordinate conversions an import needs, and no more: Metashape places geo-referenced
//! cameras in ECEF (WGS 84), orthomosaics come in UTM or a local metric frame, and a site
//! works in metres on a grid.
//!
//! - ECEF ↔ WGS 84 geodetic (longitude, latitude in degrees, ellipsoidal height in metres):
//!   exact forward, and an iteration of the exact latitude equation backward (to 1e-12 rad,
//!   sub-micrometre);
//! - WGS 84 ↔ UTM (EPSG 326zz north, 327zz south) through `proj4rs`'s `utm`, which is PROJ's
//!   extended transverse Mercator (Poder/Engsager 6th-order Krüger series, nanometre-exact
//!   within a zone);
//! - local frames: `LOCAL_CS` (metric, no geodesy: nothing to convert) and the local tangent
//!   plane (east, north, up) at a point;
//! - the grid frame at a point: the rotation from ECEF into the CRS's (grid east, grid north,
//!   up) axes, so a camera's rotation can be told in the map's terms (UTM's grid north differs
//!   from true north by the meridian convergence).
//!
//! Heights stay ellipsoidal throughout; no geoid is applied.

use crate::{Error, Result};
use glam::{DMat3, DVec3};

/// WGS 84 semi-major axis (m).
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS 84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
const E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// A CRS this importer can convert.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Crs {
    /// A local metric frame (`LOCAL_CS`, or a raster with a user-defined metric CRS).
    Local,
    /// WGS 84 geographic: x = longitude, y = latitude (degrees), z = ellipsoidal height
    /// (EPSG 4326, or 4979 in 3D).
    Geographic,
    /// WGS 84 geocentric (EPSG 4978).
    Ecef,
    /// WGS 84 / UTM zone `zone` (1..=60), north or south (EPSG 326zz, 327zz).
    Utm { zone: u8, north: bool },
}

impl Crs {
    /// The CRS of an EPSG code; one line naming the code when it is not one of these.
    pub fn from_epsg(code: u32) -> Result<Crs> {
        match code {
            4326 | 4979 => Ok(Crs::Geographic),
            4978 => Ok(Crs::Ecef),
            32601..=32660 => Ok(Crs::Utm {
                zone: (code - 32600) as u8,
                north: true,
            }),
            32701..=32760 => Ok(Crs::Utm {
                zone: (code - 32700) as u8,
                north: false,
            }),
            _ => Err(Error::input(
                format!("CRS EPSG:{code}"),
                "unsupported (this importer converts WGS 84 geographic 4326/4979, geocentric 4978 and UTM 326zz/327zz; reproject with gdalwarp)",
            )),
        }
    }

    /// The EPSG code, where there is one.
    pub fn epsg(&self) -> Option<u32> {
        match *self {
            Crs::Local => None,
            Crs::Geographic => Some(4326),
            Crs::Ecef => Some(4978),
            Crs::Utm { zone, north } => Some(if north { 32600 } else { 32700 } + zone as u32),
        }
    }

    /// Whether x and y are metres on a plane (a site can be laid on it).
    pub fn is_planar_metric(&self) -> bool {
        matches!(self, Crs::Local | Crs::Utm { .. })
    }

    /// A point of this CRS in ECEF.
    pub fn to_ecef(&self, p: DVec3) -> Result<DVec3> {
        match *self {
            Crs::Local => Err(no_geodesy()),
            Crs::Ecef => Ok(p),
            Crs::Geographic => Ok(geodetic_to_ecef(p)),
            Crs::Utm { zone, north } => {
                let (lon, lat) = utm_inverse(zone, north, p.x, p.y)?;
                Ok(geodetic_to_ecef(DVec3::new(lon, lat, p.z)))
            }
        }
    }

    /// An ECEF point in this CRS (height kept ellipsoidal).
    pub fn from_ecef(&self, p: DVec3) -> Result<DVec3> {
        match *self {
            Crs::Local => Err(no_geodesy()),
            Crs::Ecef => Ok(p),
            Crs::Geographic => Ok(ecef_to_geodetic(p)),
            Crs::Utm { zone, north } => {
                let g = ecef_to_geodetic(p);
                let (e, n) = utm_forward(zone, north, g.x, g.y)?;
                Ok(DVec3::new(e, n, g.z))
            }
        }
    }

    /// The rotation from ECEF into this CRS's local axes at the ECEF point `p`: grid east
    /// (the CRS's +x), grid north (+y), up. For UTM, grid north is true north turned by the
    /// meridian convergence, found from the projection itself. Geographic gives east, north,
    /// up; ECEF the identity.
    pub fn grid_frame_at(&self, p: DVec3) -> Result<DMat3> {
        match *self {
            Crs::Local => Err(no_geodesy()),
            Crs::Ecef => Ok(DMat3::IDENTITY),
            Crs::Geographic => {
                let g = ecef_to_geodetic(p);
                Ok(enu_rotation(g.x, g.y))
            }
            Crs::Utm { .. } => {
                let g = ecef_to_geodetic(p);
                let enu = enu_rotation(g.x, g.y);
                // Grid north on the ground: the ENU direction along which the projected y
                // grows with x held, from the projection's derivatives over ±1 m.
                let at = |de: f64, dn: f64| -> Result<DVec3> {
                    let q = p + enu.transpose() * DVec3::new(de, dn, 0.0);
                    self.from_ecef(q)
                };
                let (pn, mn) = (at(0.0, 1.0)?, at(0.0, -1.0)?);
                // Conformal: the Jacobian of (x, y) by (east, north) is k·Rot(γ), so the
                // derivative along true north is k·(−sin γ, cos γ), and grid north lies at
                // the bearing γ from true north: (sin γ, cos γ) in (east, north).
                let dn = (pn - mn).truncate() / 2.0;
                let gamma = (-dn.x).atan2(dn.y);
                let (s, c) = gamma.sin_cos();
                // Rows: grid east (cos γ, −sin γ, 0) and grid north (sin γ, cos γ, 0) in ENU.
                let turn =
                    DMat3::from_cols(DVec3::new(c, s, 0.0), DVec3::new(-s, c, 0.0), DVec3::Z);
                Ok(turn * enu)
            }
        }
    }
}

fn no_geodesy() -> Error {
    Error::input(
        "CRS local",
        "a local frame has no geodetic conversion; give cameras and rasters in one frame",
    )
}

/// WGS 84 geodetic (longitude, latitude in degrees, ellipsoidal height) → ECEF.
pub fn geodetic_to_ecef(g: DVec3) -> DVec3 {
    let (lon, lat) = (g.x.to_radians(), g.y.to_radians());
    let (sl, cl) = lon.sin_cos();
    let (sp, cp) = lat.sin_cos();
    let n = WGS84_A / (1.0 - E2 * sp * sp).sqrt();
    DVec3::new(
        (n + g.z) * cp * cl,
        (n + g.z) * cp * sl,
        (n * (1.0 - E2) + g.z) * sp,
    )
}

/// ECEF → WGS 84 geodetic (longitude, latitude in degrees, ellipsoidal height). Bowring's
/// start, then the exact fixed point `tan φ = (z + e² N sin φ) / p`, to 1e-12 rad; the height
/// from the form that stays exact near the poles.
pub fn ecef_to_geodetic(p: DVec3) -> DVec3 {
    let r = (p.x * p.x + p.y * p.y).sqrt();
    let lon = p.y.atan2(p.x);
    let b = WGS84_A * (1.0 - WGS84_F);
    let ep2 = (WGS84_A * WGS84_A - b * b) / (b * b);
    // Bowring's initial latitude.
    let theta = (p.z * WGS84_A).atan2(r * b);
    let (st, ct) = theta.sin_cos();
    let mut lat = (p.z + ep2 * b * st * st * st).atan2(r - E2 * WGS84_A * ct * ct * ct);
    for _ in 0..10 {
        let s = lat.sin();
        let n = WGS84_A / (1.0 - E2 * s * s).sqrt();
        let next = (p.z + E2 * n * s).atan2(r);
        let done = (next - lat).abs() < 1e-12;
        lat = next;
        if done {
            break;
        }
    }
    let (s, c) = lat.sin_cos();
    let h = r * c + p.z * s - WGS84_A * (1.0 - E2 * s * s).sqrt();
    DVec3::new(lon.to_degrees(), lat.to_degrees(), h)
}

/// The rotation from ECEF into the local tangent frame (east, north, up) at a geodetic
/// longitude and latitude (degrees): its rows are the east, north and up unit vectors.
pub fn enu_rotation(lon_deg: f64, lat_deg: f64) -> DMat3 {
    let (sl, cl) = lon_deg.to_radians().sin_cos();
    let (sp, cp) = lat_deg.to_radians().sin_cos();
    let east = DVec3::new(-sl, cl, 0.0);
    let north = DVec3::new(-sp * cl, -sp * sl, cp);
    let up = DVec3::new(cp * cl, cp * sl, sp);
    DMat3::from_cols(east, north, up).transpose()
}

/// A local tangent plane (east, north, up metres) at an ECEF origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Enu {
    pub origin: DVec3,
    /// ECEF → ENU.
    pub rotation: DMat3,
}

impl Enu {
    pub fn at(origin_ecef: DVec3) -> Enu {
        let g = ecef_to_geodetic(origin_ecef);
        Enu {
            origin: origin_ecef,
            rotation: enu_rotation(g.x, g.y),
        }
    }
    pub fn from_ecef(&self, p: DVec3) -> DVec3 {
        self.rotation * (p - self.origin)
    }
    pub fn to_ecef(&self, local: DVec3) -> DVec3 {
        self.origin + self.rotation.transpose() * local
    }
}

/// The standard UTM zone (1..=60) of a longitude (degrees), without the Norway and Svalbard
/// exceptions.
pub fn utm_zone(lon_deg: f64) -> u8 {
    let l = (lon_deg + 180.0).rem_euclid(360.0);
    ((l / 6.0).floor() as u8 % 60) + 1
}

/// The EPSG code of the UTM zone of a geographic point.
pub fn utm_epsg_for(lon_deg: f64, lat_deg: f64) -> u32 {
    (if lat_deg >= 0.0 { 32600 } else { 32700 }) + utm_zone(lon_deg) as u32
}

fn utm_proj(zone: u8, north: bool) -> Result<proj4rs::Proj> {
    let s = format!(
        "+proj=utm +zone={zone}{} +datum=WGS84 +units=m +no_defs",
        if north { "" } else { " +south" }
    );
    proj4rs::Proj::from_proj_string(&s)
        .map_err(|e| Error::input(format!("UTM zone {zone}"), e.to_string()))
}

fn wgs84() -> Result<proj4rs::Proj> {
    proj4rs::Proj::from_proj_string("+proj=longlat +datum=WGS84 +no_defs")
        .map_err(|e| Error::input("WGS 84", e.to_string()))
}

/// WGS 84 (longitude, latitude in degrees) → UTM (easting, northing in metres).
pub fn utm_forward(zone: u8, north: bool, lon_deg: f64, lat_deg: f64) -> Result<(f64, f64)> {
    check_zone(zone)?;
    if !(lon_deg.is_finite() && lat_deg.is_finite() && lat_deg.abs() <= 90.0) {
        return Err(Error::input(
            format!("point ({lon_deg}, {lat_deg})"),
            "not a geographic position",
        ));
    }
    let mut pt = (lon_deg.to_radians(), lat_deg.to_radians(), 0.0);
    proj4rs::transform::transform(&wgs84()?, &utm_proj(zone, north)?, &mut pt).map_err(|e| {
        Error::input(
            format!("point ({lon_deg}, {lat_deg}) to UTM zone {zone}"),
            e.to_string(),
        )
    })?;
    Ok((pt.0, pt.1))
}

/// UTM (easting, northing in metres) → WGS 84 (longitude, latitude in degrees).
pub fn utm_inverse(zone: u8, north: bool, e: f64, n: f64) -> Result<(f64, f64)> {
    check_zone(zone)?;
    let mut pt = (e, n, 0.0);
    proj4rs::transform::transform(&utm_proj(zone, north)?, &wgs84()?, &mut pt).map_err(|err| {
        Error::input(
            format!("point ({e}, {n}) from UTM zone {zone}"),
            err.to_string(),
        )
    })?;
    Ok((pt.0.to_degrees(), pt.1.to_degrees()))
}

fn check_zone(zone: u8) -> Result<()> {
    if (1..=60).contains(&zone) {
        Ok(())
    } else {
        Err(Error::input(format!("UTM zone {zone}"), "want 1 to 60"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geodetic_round_trip_is_sub_micrometre_everywhere() {
        for &(lon, lat, h) in &[
            (0.0, 0.0, 0.0),
            (-120.4, 39.4, 2420.0),
            (151.2, -33.9, -50.0),
            (10.0, 89.9999, 100.0),
            (-70.0, -90.0, 0.0),
            (179.9, 45.0, 10_000.0),
        ] {
            let g = DVec3::new(lon, lat, h);
            let back = ecef_to_geodetic(geodetic_to_ecef(g));
            let d = geodetic_to_ecef(back) - geodetic_to_ecef(g);
            assert!(d.length() < 1e-6, "{g} → {back}: {d}");
            assert!((back.z - h).abs() < 1e-6);
        }
    }

    #[test]
    fn zones_and_codes() {
        assert_eq!(utm_zone(-120.42), 10);
        assert_eq!(utm_zone(-180.0), 1);
        assert_eq!(utm_zone(179.99), 60);
        assert_eq!(utm_zone(180.0), 1);
        assert_eq!(utm_epsg_for(151.2, -33.9), 32756);
        assert_eq!(
            Crs::from_epsg(32756).unwrap(),
            Crs::Utm {
                zone: 56,
                north: false
            }
        );
        assert_eq!(Crs::from_epsg(32756).unwrap().epsg(), Some(32756));
        let e = Crs::from_epsg(3857).unwrap_err().to_string();
        assert!(
            e.starts_with("invalid input CRS EPSG:3857: unsupported"),
            "{e}"
        );
    }

    #[test]
    fn grid_frame_is_a_rotation_with_up_up_and_convergence_of_the_right_sign() {
        // East of the central meridian in the north, meridians lean towards the central
        // meridian as they go north, so grid north lies east (clockwise) of true north.
        let crs = Crs::Utm {
            zone: 10,
            north: true,
        };
        let p = geodetic_to_ecef(DVec3::new(-120.0, 45.0, 0.0)); // 3° east of −123
        let m = crs.grid_frame_at(p).unwrap();
        assert!((m * m.transpose() - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .all(|v| v.abs() < 1e-12));
        let enu = enu_rotation(-120.0, 45.0);
        // Grid north in ENU.
        let gn = enu * m.transpose() * DVec3::Y;
        assert!(gn.z.abs() < 1e-12);
        let gamma = gn.x.atan2(gn.y).to_degrees(); // bearing of grid north from true north
                                                   // γ ≈ Δλ · sin φ = 3° · sin 45° ≈ 2.12°.
        assert!((gamma - 2.1215).abs() < 0.01, "{gamma}");
        // Moving 1 m along grid north moves y by k ≈ 1 and x by ~0.
        let q = p + m.transpose() * DVec3::Y;
        let (a, b) = (crs.from_ecef(p).unwrap(), crs.from_ecef(q).unwrap());
        assert!((b.x - a.x).abs() < 1e-6, "{}", b.x - a.x);
    }

    #[test]
    fn enu_round_trip() {
        let o = geodetic_to_ecef(DVec3::new(145.0, -16.0, -10.0));
        let enu = Enu::at(o);
        let up = enu.to_ecef(DVec3::new(0.0, 0.0, 5.0));
        let g = ecef_to_geodetic(up);
        assert!((g.z + 5.0).abs() < 1e-6, "{g}");
        assert!((enu.from_ecef(up) - DVec3::new(0.0, 0.0, 5.0)).length() < 1e-9);
    }
}
