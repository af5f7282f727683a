//! The Metashape reader against a real Metashape 2.0 export (kept outside the repository).

use glam::DVec3;
use reefscout::import::crs::{ecef_to_geodetic, enu_rotation};
use reefscout::import::footprint::{footprint, Seafloor};
use reefscout::import::metashape::{read_cameras, WorldFrame};
use reefscout::import::reference::Angles;
use std::path::Path;

const REAL: &str = "/work/shared/data/metashape/cameras-2.0-drone.xml";

/// The drone camera's centre, composed from its camera and component transforms and
/// converted ECEF → WGS 84, lies where the camera's own measured `<reference>` says.
///
/// The tolerance: the file's digits fix the estimated centre far below a millimetre (8
/// decimals of chunk units × scale 12.35, a 6-decimal ECEF translation, a 10-decimal
/// rotation acting on ~120 m: ≲ 1e-6 m, checked below by perturbing every number by half
/// its last digit), and the reference is written to 1e-9° in longitude, 1e-8° (1.1 mm) in
/// latitude and 1 mm in height. What remains is the adjustment's residual between the
/// measured (RTK) and the estimated position, which a drone survey puts at a few
/// centimetres: 5 cm horizontally and 5 cm vertically. Any error of frame — a dropped
/// scale or rotation (metres to ~100 m), a geoid/ellipsoid mix-up (~25 m here), a
/// transposed matrix or swapped axes — is orders of magnitude beyond that.
#[test]
fn real_drone_camera_matches_its_measured_reference() {
    let path = Path::new(REAL);
    if !path.exists() {
        eprintln!("skipped: {REAL} is absent (the shared data folder is not on this machine)");
        return;
    }
    let set = read_cameras(path).unwrap();
    assert_eq!(set.version, "2.0.0");
    // No <reference> CRS in the chunk: the component's transform itself maps to ECEF.
    assert_eq!(set.frame, WorldFrame::Unknown);
    assert_eq!(set.cameras.len(), 1);
    assert_eq!(set.skipped_count(), 0);
    let cam = &set.cameras[0];
    assert!(cam.label.ends_with("000001-01_00001.JPG"));
    let k = &cam.intrinsics;
    assert_eq!((k.width, k.height), (5280, 3956));
    assert!((k.fy - 3705.4728792737214).abs() < 1e-9);
    assert!((k.fx - (3705.4728792737214 + 0.5262024073)).abs() < 1e-9);
    assert!((k.cx - (2640.0 + 11.6738523909)).abs() < 1e-9);
    assert!((k.cy - (1978.0 - 27.7497969199)).abs() < 1e-9);
    assert_eq!(
        k.k,
        [-0.0919367147, -0.0762807468, 0.1162639394, -0.0761413904]
    );

    let g = ecef_to_geodetic(cam.centre);
    let reference = DVec3::new(-120.417985477, 39.41191747, 2420.109);
    // Metres east and north between the two, on the local tangent plane.
    let r_ecef = reefscout::import::crs::geodetic_to_ecef(reference);
    let d = enu_rotation(reference.x, reference.y) * (cam.centre - r_ecef);
    eprintln!(
        "estimated {:.9} {:.9} {:.4}; measured − estimated: east {:.4} m, north {:.4} m, up {:.4} m",
        g.x, g.y, g.z, -d.x, -d.y, -d.z
    );
    let horizontal = (d.x * d.x + d.y * d.y).sqrt();
    assert!(horizontal < 0.05, "{horizontal} m apart horizontally");
    assert!(d.z.abs() < 0.05, "{} m apart vertically", d.z);

    // A nadir camera: its optical axis (camera z) points down to within the few degrees a
    // drone gimbal's reference pitch of 0.1° and the adjustment allow.
    let down = enu_rotation(g.x, g.y) * cam.rotation * DVec3::Z;
    let off_nadir = down.angle_between(-DVec3::Z).to_degrees();
    eprintln!("optical axis {off_nadir:.3}° off nadir");
    assert!(off_nadir < 3.0, "{off_nadir}°");

    // Its heading, from the estimated rotation in the local east-north-up frame, agrees with
    // the drone's own measured yaw (179.9°; not used by the adjustment, rotation_enabled
    // "false", and a drone's compass and gimbal are good to a few degrees): a nadir image's
    // top edge points along the vehicle's yaw.
    let enu = enu_rotation(g.x, g.y) * cam.rotation;
    let f = footprint(
        &cam.label,
        DVec3::new(0.0, 0.0, g.z),
        &enu,
        k,
        Seafloor::Altitude(100.0),
    )
    .unwrap();
    eprintln!(
        "heading {:.3}° against the measured yaw 179.9°",
        f.heading_deg
    );
    assert!((f.heading_deg - 179.9).abs() < 3.0, "{}", f.heading_deg);
    // The whole rotation agrees with the reference's yaw, pitch and roll through the `ypr`
    // rule of the reference CSV reader (about 1.8° apart: the compass and gimbal's error).
    let ypr = Angles::Ypr.rotation([179.9, 0.1, 0.0]);
    let d = ypr.transpose() * enu;
    let apart = ((d.x_axis.x + d.y_axis.y + d.z_axis.z - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees();
    eprintln!("estimated rotation {apart:.3}° from the measured yaw, pitch and roll");
    assert!(apart < 3.0, "{apart}°");
    // At 100 m, 3956 px over f ≈ 3705 px: a side of about 107 m.
    assert!(
        (f.side_m - 3956.0 * 100.0 / 3705.7).abs() < 1.0,
        "{}",
        f.side_m
    );

    // The digits' own effect: perturb every number of the camera and component transforms by
    // half its last written digit, with alternating signs, and the centre moves < 1e-6 m.
    let text = std::fs::read_to_string(path).unwrap();
    let perturbed = perturb_numbers(&text);
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("perturbed.xml");
    std::fs::write(&p, perturbed).unwrap();
    let moved = read_cameras(&p).unwrap().cameras[0].centre - cam.centre;
    assert!(moved.length() < 1e-6, "{moved}");
    assert!(moved.length() > 0.0, "perturbation changed nothing");
}

/// Every decimal number inside `<transform>`…`</transform>` nudged by ± half a unit of its
/// last digit.
fn perturb_numbers(text: &str) -> String {
    let mut out = String::new();
    let mut rest = text;
    let mut sign = 1.0;
    while let Some(start) = rest.find("<transform>") {
        let end = rest[start..].find("</transform>").unwrap() + start;
        out.push_str(&rest[..start]);
        let block = &rest[start..end];
        let mut b = String::new();
        for piece in block.split_inclusive([' ', '>', '<']) {
            let (tok, sep) = piece.split_at(piece.len() - 1);
            match tok.parse::<f64>() {
                Ok(v) if tok.contains('.') => {
                    let decimals = tok.len() - tok.find('.').unwrap() - 1;
                    let nudged = v + sign * 0.5 * 10f64.powi(-(decimals as i32));
                    sign = -sign;
                    b.push_str(&format!("{nudged:.*}", decimals + 1));
                }
                _ => b.push_str(tok),
            }
            b.push_str(sep);
        }
        out.push_str(&b);
        rest = &rest[end..];
    }
    out.push_str(rest);
    out
}
