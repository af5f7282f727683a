//! Which way an image faces: its heading, and the turn between its axes (u right, v down)
//! and the site's (east, south), which footprints, candidates and patch truth share.

/// A heading in [0, 360).
pub fn normalise_heading(h: f64) -> f64 {
    let h = h.rem_euclid(360.0);
    if h >= 360.0 {
        0.0
    } else {
        h
    }
}

/// A heading as `cameras.csv` writes it: in [0, 360), to the micro-degree.
pub fn written_heading(h: f64) -> f64 {
    normalise_heading((normalise_heading(h) * 1e6).round() / 1e6)
}

/// The offset of image point (u right, v down) in site axes (east, south), for an image
/// whose top edge points along `heading_deg`.
pub fn image_to_site(heading_deg: f64, u: f64, v: f64) -> (f64, f64) {
    let (sin, cos) = heading_deg.to_radians().sin_cos();
    (u * cos - v * sin, u * sin + v * cos)
}

/// The inverse of [`image_to_site`]: a site offset (east, south) in image axes (u, v).
pub fn site_to_image(heading_deg: f64, east: f64, south: f64) -> (f64, f64) {
    let (sin, cos) = heading_deg.to_radians().sin_cos();
    (east * cos + south * sin, -east * sin + south * cos)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_two_frames_invert() {
        for h in [0.0, 17.0, 90.0, 233.5] {
            let (e, s) = image_to_site(h, 0.3, -1.2);
            let (u, v) = site_to_image(h, e, s);
            assert!((u - 0.3).abs() < 1e-12 && (v + 1.2).abs() < 1e-12);
        }
        assert_eq!(normalise_heading(-90.0), 270.0);
        assert_eq!(normalise_heading(720.0), 0.0);
        assert_eq!(written_heading(-1e-9), 0.0);
        assert_eq!(written_heading(359.9999999), 0.0);
        assert_eq!(written_heading(12.34567891), 12.345679);
    }
}
