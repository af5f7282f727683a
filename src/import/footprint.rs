//! Where a camera's image lies on the seafloor, because a site keeps, per image, a centre,
//! a heading and a footprint side in its grid's metres, and a real survey gives a camera pose
//! and intrinsics instead.
//!
//! Frames: the world is the site's grid (x east, y north, z up, metres; a UTM or local
//! frame); the camera is OpenCV's (x right, y down, z forward), its rotation camera → world.
//! The lens is taken as a pinhole (distortion is ignored: a few per cent at the crop's
//! corners for a typical wide lens).
//! - the ground point is where the principal ray (the camera's +z) meets the seafloor;
//! - `heading_deg` is the bearing, clockwise from grid north (+y), of the image's top-edge
//!   direction, the camera's −y axis projected on the horizontal; a north-up image has 0;
//! - the footprint is the centred square of min(W, H) pixels (what the model sees after the
//!   resize and centre crop), its corners cast onto the seafloor plane at the ground
//!   point's height, and its side the square root of that quadrilateral's area.

use crate::import::metashape::Intrinsics;
use crate::{Error, Result};
use glam::{DMat3, DVec2, DVec3};

/// Where the seafloor is below a camera.
pub enum Seafloor<'a> {
    /// A given height above the seafloor (metres): the floor is at `centre.z − altitude`.
    Altitude(f64),
    /// The floor's height in the world frame.
    Height(f64),
    /// A DEM: height at grid (x, y), None where it has no data. The principal ray's hit is
    /// refined against it, starting below the camera.
    Dem(&'a mut dyn FnMut(f64, f64) -> Result<Option<f64>>),
}

/// An image's place on the seafloor.
#[derive(Debug, Clone, PartialEq)]
pub struct Footprint {
    /// Where the principal ray meets the seafloor.
    pub ground: DVec3,
    /// Bearing of the image's top edge direction, clockwise from grid north, in [0, 360).
    pub heading_deg: f64,
    /// Side of the square of equal area to the cast crop square, in metres.
    pub side_m: f64,
    /// The crop square's corners on the floor plane: top-left, top-right, bottom-right,
    /// bottom-left as the image shows them.
    pub corners: [DVec2; 4],
    /// Distance from the camera centre to the ground point along the principal ray.
    pub range_m: f64,
}

/// A camera's footprint; `label` names it in errors.
pub fn footprint(
    label: &str,
    centre: DVec3,
    rotation: &DMat3,
    k: &Intrinsics,
    floor: Seafloor,
) -> Result<Footprint> {
    let bad = |why: String| Error::input(format!("camera {label:?}"), why);
    if !centre.is_finite() || !rotation.is_finite() {
        return Err(bad("non-finite pose".into()));
    }
    if !(k.fx > 0.0 && k.fy > 0.0 && k.width > 0 && k.height > 0) {
        return Err(bad(format!(
            "intrinsics fx {} fy {} size {} × {}: want positive",
            k.fx, k.fy, k.width, k.height
        )));
    }
    let axis = *rotation * DVec3::Z;
    if axis.z > -1e-6 {
        return Err(bad(format!(
            "the optical axis points {:.1}° above the horizontal; it must look down",
            axis.z.asin().to_degrees()
        )));
    }
    let hit = |z: f64| -> Result<(DVec3, f64)> {
        let t = (z - centre.z) / axis.z;
        if t.is_nan() || t <= 0.0 {
            return Err(bad(format!(
                "the seafloor (z = {z:.3}) is not below the camera (z = {:.3})",
                centre.z
            )));
        }
        Ok((centre + axis * t, t))
    };
    let (ground, range) = match floor {
        Seafloor::Altitude(a) => hit(centre.z - a)?,
        Seafloor::Height(z) => hit(z)?,
        Seafloor::Dem(dem) => {
            let below = dem(centre.x, centre.y)?.ok_or_else(|| {
                bad(format!(
                    "the DEM has no height below the camera at ({:.3}, {:.3})",
                    centre.x, centre.y
                ))
            })?;
            let (mut p, mut t) = hit(below)?;
            // Fixed point: the hit's height is the DEM's there; 20 steps or 1 mm.
            for _ in 0..20 {
                let Some(z) = dem(p.x, p.y)? else { break };
                let (q, s) = hit(z)?;
                let moved = (q - p).length();
                (p, t) = (q, s);
                if moved < 1e-3 {
                    break;
                }
            }
            (p, t)
        }
    };
    let up = *rotation * -DVec3::Y;
    let flat = DVec2::new(up.x, up.y);
    if flat.length() < 1e-9 {
        return Err(bad("the image's top edge points straight up or down".into()));
    }
    let heading_deg = flat.x.atan2(flat.y).to_degrees().rem_euclid(360.0);
    // The centred square's corners as rays, cast onto the plane z = ground.z.
    let s = k.width.min(k.height) as f64;
    let (u0, v0) = (k.width as f64 / 2.0, k.height as f64 / 2.0);
    let mut corners = [DVec2::ZERO; 4];
    for (i, (du, dv)) in [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)]
        .iter()
        .enumerate()
    {
        let (u, v) = (u0 + du * s, v0 + dv * s);
        let y = (v - k.cy) / k.fy;
        let x = (u - k.cx - k.skew * y) / k.fx;
        let ray = *rotation * DVec3::new(x, y, 1.0);
        if ray.z > -1e-9 {
            return Err(bad(format!(
                "corner {i} of the crop square looks at or above the horizon; the footprint is unbounded"
            )));
        }
        let t = (ground.z - centre.z) / ray.z;
        let p = centre + ray * t;
        corners[i] = DVec2::new(p.x, p.y);
    }
    // The shoelace sum about the ground point: map coordinates (UTM northings of 10⁷ m)
    // would cancel away the area's digits.
    let mut twice_area = 0.0;
    let o = DVec2::new(ground.x, ground.y);
    for i in 0..4 {
        twice_area += (corners[i] - o).perp_dot(corners[(i + 1) % 4] - o);
    }
    Ok(Footprint {
        ground,
        heading_deg,
        side_m: (twice_area.abs() / 2.0).sqrt(),
        corners,
        range_m: range,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> Intrinsics {
        Intrinsics {
            width: 4000,
            height: 3000,
            fx: 2500.0,
            fy: 2500.0,
            skew: 0.0,
            cx: 2000.0,
            cy: 1500.0,
            k: [0.0; 4],
            p: [0.0; 2],
        }
    }

    /// Camera → world for a camera looking down whose image top points along the bearing
    /// `heading` (degrees clockwise from north), then tilted by `tilt` degrees towards its
    /// image top.
    fn looking_down(heading: f64, tilt: f64) -> DMat3 {
        let north_up = DMat3::from_cols(DVec3::X, -DVec3::Y, -DVec3::Z);
        let tilt = DMat3::from_rotation_x(tilt.to_radians()); // about the camera's x axis
        DMat3::from_rotation_z(-heading.to_radians()) * north_up * tilt
    }

    #[test]
    fn north_up_nadir() {
        let c = DVec3::new(100.0, 200.0, -5.0);
        let f = footprint(
            "a",
            c,
            &looking_down(0.0, 0.0),
            &k(),
            Seafloor::Altitude(2.0),
        )
        .unwrap();
        assert!((f.ground - DVec3::new(100.0, 200.0, -7.0)).length() < 1e-12);
        assert!(f.heading_deg.abs() < 1e-9, "{}", f.heading_deg);
        // 3000 px at 2 m over f = 2500 px: 2.4 m.
        assert!((f.side_m - 2.4).abs() < 1e-12, "{}", f.side_m);
        // The top-left corner is north-west of the centre.
        assert!(
            (f.corners[0] - DVec2::new(98.8, 201.2)).length() < 1e-12,
            "{:?}",
            f.corners
        );
        assert!((f.range_m - 2.0).abs() < 1e-12);
    }

    #[test]
    fn the_side_keeps_its_digits_at_utm_coordinates() {
        let c = DVec3::new(500_002.5, 8_199_997.5, -10.0);
        for h in [0.0, 67.25, 247.25, 307.25] {
            let f =
                footprint("a", c, &looking_down(h, 0.0), &k(), Seafloor::Altitude(2.0)).unwrap();
            assert!((f.side_m - 2.4).abs() < 1e-9, "{h}: {}", f.side_m);
        }
    }

    #[test]
    fn rotated_images_turn_their_heading_and_corners() {
        for h in [90.0, 180.0, 270.0, 33.0] {
            let f = footprint(
                "a",
                DVec3::ZERO,
                &looking_down(h, 0.0),
                &k(),
                Seafloor::Height(-3.0),
            )
            .unwrap();
            assert!((f.heading_deg - h).abs() < 1e-9, "{h}: {}", f.heading_deg);
            assert!((f.side_m - 3.6).abs() < 1e-9);
            // The top edge's midpoint lies along the heading.
            let mid = (f.corners[0] + f.corners[1]) / 2.0;
            let bearing = mid.x.atan2(mid.y).to_degrees().rem_euclid(360.0);
            assert!((bearing - h).abs() < 1e-9, "{h}: {bearing}");
        }
        // Rotated 90°: the image's top points east, so its top-left corner is north-east.
        let f = footprint(
            "a",
            DVec3::ZERO,
            &looking_down(90.0, 0.0),
            &k(),
            Seafloor::Altitude(1.0),
        )
        .unwrap();
        assert!(
            f.corners[0].x > 0.0 && f.corners[0].y > 0.0,
            "{:?}",
            f.corners[0]
        );
    }

    #[test]
    fn tilted_towards_the_top_moves_the_ground_point_ahead_and_grows_the_footprint() {
        let f = footprint(
            "a",
            DVec3::ZERO,
            &looking_down(90.0, 30.0),
            &k(),
            Seafloor::Altitude(2.0),
        )
        .unwrap();
        // Ahead (east) by 2 tan 30°.
        assert!(
            (f.ground - DVec3::new(2.0 * 30f64.to_radians().tan(), 0.0, -2.0)).length() < 1e-12,
            "{}",
            f.ground
        );
        assert!((f.heading_deg - 90.0).abs() < 1e-9);
        assert!(f.side_m > 2.4 * 1.1, "{}", f.side_m);
        assert!((f.range_m - 2.0 / 30f64.to_radians().cos()).abs() < 1e-12);
        // Tilted so far that the crop's top corners see the horizon: refused.
        let e = footprint(
            "IMG_9",
            DVec3::ZERO,
            &looking_down(0.0, 80.0),
            &k(),
            Seafloor::Altitude(2.0),
        )
        .unwrap_err();
        assert!(
            e.to_string().contains(
                "camera \"IMG_9\": corner 0 of the crop square looks at or above the horizon"
            ),
            "{e}"
        );
        let up = DMat3::from_cols(DVec3::X, DVec3::Y, DVec3::Z);
        let e = footprint("b", DVec3::ZERO, &up, &k(), Seafloor::Altitude(2.0))
            .unwrap_err()
            .to_string();
        assert!(e.contains("must look down"), "{e}");
        let e = footprint(
            "b",
            DVec3::ZERO,
            &looking_down(0.0, 0.0),
            &k(),
            Seafloor::Height(1.0),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("is not below the camera"), "{e}");
    }

    #[test]
    fn a_sloping_dem_is_followed_to_the_hit() {
        // Floor z = 0.2 x − 10, camera at 0 looking 20° ahead (east).
        let mut dem = |x: f64, _y: f64| -> Result<Option<f64>> { Ok(Some(0.2 * x - 10.0)) };
        let f = footprint(
            "a",
            DVec3::ZERO,
            &looking_down(90.0, 20.0),
            &k(),
            Seafloor::Dem(&mut dem),
        )
        .unwrap();
        assert!(
            (f.ground.z - (0.2 * f.ground.x - 10.0)).abs() < 2e-3,
            "{}",
            f.ground
        );
        assert!((f.ground.x / -f.ground.z - 20f64.to_radians().tan()).abs() < 1e-9);
        let mut none = |_: f64, _: f64| -> Result<Option<f64>> { Ok(None) };
        let e = footprint(
            "a",
            DVec3::ZERO,
            &looking_down(0.0, 0.0),
            &k(),
            Seafloor::Dem(&mut none),
        )
        .unwrap_err();
        assert!(
            e.to_string()
                .contains("the DEM has no height below the camera"),
            "{e}"
        );
    }
}
