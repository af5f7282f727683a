//! Preprocessing against independent computations: the identity case at 518 px, a direct
//! 2-D Catmull-Rom sum in f64 on other sizes and aspect ratios, constant and gradient
//! images (which pin the crop offsets), `pixel_to_patch` against where a bright spot
//! actually lands, and every decoder path: 16-bit, greyscale, RGBA, TIFF and EXIF rotation.

use super::{image_to_rgb_f32, normalise, preprocess_path, random_rgb8, save};
use crate::common::{rng, tempdir};
use image::{DynamicImage, ImageBuffer, Luma, LumaA, Rgb, Rgba};
use rand::Rng;
use reefscout::embed::preprocess::{
    crop_offsets, load_image, pixel_to_patch, preprocess_image, resized_dims, IMAGENET_MEAN,
    IMAGENET_STD, PATCH_SIZE,
};

/// The Catmull-Rom cubic written as the general Keys kernel with a = −0.5.
fn keys(x: f64) -> f64 {
    let a = -0.5;
    let x = x.abs();
    if x <= 1.0 {
        (a + 2.0) * x.powi(3) - (a + 3.0) * x.powi(2) + 1.0
    } else if x < 2.0 {
        a * x.powi(3) - 5.0 * a * x.powi(2) + 8.0 * a * x - 4.0 * a
    } else {
        0.0
    }
}

/// The weight of every source pixel for output pixel `i` of an `n_in` → `n_out` resize:
/// the kernel widened by the shrink factor, centred on `(i + 0.5)·n_in/n_out`, normalised.
fn weights(n_in: usize, n_out: usize, i: usize) -> Vec<f64> {
    let scale = n_in as f64 / n_out as f64;
    let widen = scale.max(1.0);
    let centre = (i as f64 + 0.5) * scale;
    let w: Vec<f64> = (0..n_in)
        .map(|j| keys((j as f64 + 0.5 - centre) / widen))
        .collect();
    let sum: f64 = w.iter().sum();
    w.into_iter().map(|v| v / sum).collect()
}

/// Resize (shorter side → size), centre crop, clamp and normalise, as one direct 2-D sum
/// per output pixel in f64 over `rgb` (HWC, [0, 1]).
fn reference(rgb: &[f32], w: usize, h: usize, size: usize) -> Vec<f32> {
    let (rw, rh) = if w <= h {
        (size, h * size / w)
    } else {
        (w * size / h, size)
    };
    let (left, top) = ((rw - size) / 2, (rh - size) / 2);
    let wx: Vec<Vec<f64>> = (0..size).map(|x| weights(w, rw, x + left)).collect();
    let wy: Vec<Vec<f64>> = (0..size).map(|y| weights(h, rh, y + top)).collect();
    let mut out = vec![0f32; 3 * size * size];
    for y in 0..size {
        let rows: Vec<usize> = (0..h).filter(|&j| wy[y][j] != 0.0).collect();
        for x in 0..size {
            let cols: Vec<usize> = (0..w).filter(|&i| wx[x][i] != 0.0).collect();
            for c in 0..3 {
                let mut acc = 0f64;
                for &j in &rows {
                    for &i in &cols {
                        acc += wy[y][j] * wx[x][i] * rgb[(j * w + i) * 3 + c] as f64;
                    }
                }
                let v = acc.clamp(0.0, 1.0) as f32;
                out[c * size * size + y * size + x] = (v - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
            }
        }
    }
    out
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn run(img: &DynamicImage, size: u32) -> Vec<f32> {
    let mut out = vec![0f32; 3 * (size * size) as usize];
    preprocess_image(img, size, &mut out).unwrap();
    out
}

#[test]
fn a_518_px_image_is_scaled_and_normalised_exactly() {
    let dir = tempdir();
    let img = random_rgb8(&mut rng(1), 518, 518);
    let path = dir.path().join("square.png");
    save(&img, &path);
    let got = preprocess_path(&path, 518);
    // At 518 px the resize is the identity: each value is (v/255 − mean)/std, planar.
    let raw = img.to_rgb8();
    let plane = 518 * 518;
    let mut want = vec![0f32; 3 * plane];
    for (x, y, p) in raw.enumerate_pixels() {
        for c in 0..3 {
            want[c * plane + (y * 518 + x) as usize] = normalise(p[c] as f32 / 255.0, c);
        }
    }
    let diff = max_abs_diff(&got, &want);
    assert!(diff <= 1e-6, "max |diff| = {diff}");
}

#[test]
fn resize_and_crop_match_a_direct_catmull_rom_on_other_sizes() {
    let mut r = rng(2);
    // (w, h, size): landscape, portrait, upscaling, a tall shrink, an odd remainder.
    for (w, h, size) in [
        (70, 40, 28),
        (40, 70, 28),
        (20, 17, 42),
        (150, 333, 56),
        (101, 100, 14),
    ] {
        let img = random_rgb8(&mut r, w, h);
        let want = reference(&image_to_rgb_f32(&img), w as usize, h as usize, size);
        let got = run(&img, size as u32);
        let diff = max_abs_diff(&got, &want);
        assert!(diff <= 1e-5, "{w}×{h} → {size}: max |diff| = {diff}");
    }
}

#[test]
fn constant_images_stay_constant() {
    for (w, h) in [(700, 400), (31, 90)] {
        let img = DynamicImage::ImageRgb8(ImageBuffer::from_pixel(w, h, Rgb([200u8, 30, 255])));
        let out = run(&img, 56);
        let plane = 56 * 56;
        for (c, v) in [200u8, 30, 255].iter().enumerate() {
            let want = normalise(*v as f32 / 255.0, c);
            let plane_vals = &out[c * plane..(c + 1) * plane];
            let diff = plane_vals
                .iter()
                .map(|x| (x - want).abs())
                .fold(0.0, f32::max);
            assert!(diff <= 2e-6, "{w}×{h} channel {c}: {diff}");
        }
    }
}

/// A horizontal ramp `v = (i + 0.5)/w` and a vertical one: Catmull-Rom reproduces linear
/// functions, so away from the borders output pixel `x` of the crop must hold
/// `(x + left + 0.5)/resized_w`, which pins both the scale and the crop offset.
#[test]
fn linear_ramps_pin_the_scale_and_the_crop_offset() {
    // Resized widths 196, 197 (an odd margin of 85), 168; heights likewise.
    for (w, h, size) in [
        (700u32, 400u32, 112u32),
        (705, 400, 112),
        (400, 705, 112),
        (90, 30, 56),
    ] {
        let img = DynamicImage::ImageRgb32F(ImageBuffer::from_fn(w, h, |i, j| {
            Rgb([
                (i as f32 + 0.5) / w as f32,
                (j as f32 + 0.5) / h as f32,
                0.5,
            ])
        }));
        let out = run(&img, size);
        // Worked out here, not taken from the crate: shorter side → size, longer side
        // floored, offsets floor((resized − size)/2).
        let (rw, rh) = if w <= h {
            (size, h * size / w)
        } else {
            (w * size / h, size)
        };
        let (left, top) = ((rw - size) / 2, (rh - size) / 2);
        let s = size as usize;
        // Keep clear of the image border, where taps are cut and renormalised.
        let margin = 4 + 2 * (w.max(h) / rw.min(rh).max(1)) as usize;
        for y in 0..s {
            for x in 0..s {
                let gx = x + left as usize;
                let gy = y + top as usize;
                let inside_x = gx >= margin && gx + margin < rw as usize;
                let inside_y = gy >= margin && gy + margin < rh as usize;
                let r = out[y * s + x];
                let g = out[s * s + y * s + x];
                if inside_x {
                    let want = normalise((gx as f32 + 0.5) / rw as f32, 0);
                    assert!(
                        (r - want).abs() < 1e-4,
                        "{w}×{h} red at ({x},{y}): {r} vs {want}"
                    );
                }
                if inside_y {
                    let want = normalise((gy as f32 + 0.5) / rh as f32, 1);
                    assert!(
                        (g - want).abs() < 1e-4,
                        "{w}×{h} green at ({x},{y}): {g} vs {want}"
                    );
                }
            }
        }
    }
}

#[test]
fn resized_dims_keep_the_shorter_side_and_floor_the_longer() {
    assert_eq!(resized_dims(700, 400, 518), (906, 518)); // 700·518/400 = 906.5
    assert_eq!(resized_dims(400, 700, 518), (518, 906));
    assert_eq!(resized_dims(1024, 1024, 518), (518, 518));
    assert_eq!(resized_dims(20, 10, 14), (28, 14));
    assert_eq!(crop_offsets(700, 400, 518), (194, 0));
    assert_eq!(crop_offsets(400, 700, 518), (0, 194));
    assert_eq!(crop_offsets(1000, 333, 518), ((1555 - 518) / 2, 0));
}

#[test]
fn pixel_to_patch_on_a_landscape_image() {
    // 700×400 at 518: resized 906×518, the crop starts at x = 194 of the resized image,
    // i.e. at x = 194·700/906 ≈ 149.9 of the original.
    let f = |x: f64, y: f64| pixel_to_patch(700, 400, 518, 14, x, y);
    assert_eq!(f(0.0, 0.0), None, "the left edge is cropped away");
    assert_eq!(f(149.0, 200.0), None);
    assert_eq!(f(151.0, 0.0), Some(0));
    assert_eq!(f(151.0, 399.9), Some(36 * 37));
    assert_eq!(f(549.0, 0.5), Some(36));
    assert_eq!(f(551.0, 0.5), None, "the right edge is cropped away");
    assert_eq!(f(350.0, 200.0), Some(18 * 37 + 18), "the centre");
    assert_eq!(f(-1.0, 5.0), None);
    assert_eq!(f(350.0, 400.0), None, "y = h is outside the image");
    assert_eq!(f(f64::NAN, 5.0), None);
    assert_eq!(pixel_to_patch(700, 400, 520, 14, 350.0, 200.0), None);
}

#[test]
fn pixel_to_patch_on_a_portrait_image_and_a_square_one() {
    let f = |x: f64, y: f64| pixel_to_patch(400, 700, 518, 14, x, y);
    assert_eq!(f(0.0, 0.0), None);
    assert_eq!(f(0.0, 151.0), Some(0));
    assert_eq!(f(399.9, 151.0), Some(36));
    assert_eq!(f(200.0, 350.0), Some(18 * 37 + 18));
    let g = |x: f64, y: f64| pixel_to_patch(1024, 1024, 518, 14, x, y);
    assert_eq!(g(0.0, 0.0), Some(0));
    assert_eq!(g(1023.9, 1023.9), Some(1368));
    // Pixel column 27 of a 1024 image maps to 27.5·518/1024 ≈ 13.9: still patch 0.
    assert_eq!(g(27.5, 0.5), Some(0));
    assert_eq!(g(28.5, 0.5), Some(1));
}

/// Draws a bright spot at an original-image point chosen to land mid-patch, preprocesses,
/// and checks that the patch with the brightest mean is the one `pixel_to_patch` names.
#[test]
fn pixel_to_patch_names_the_patch_a_bright_spot_lands_in() {
    let size = 112u32;
    let side = (size / PATCH_SIZE) as usize;
    for (w, h) in [(700u32, 400u32), (400, 700), (1000, 333), (300, 300)] {
        let (rw, rh) = resized_dims(w, h, size);
        let (left, top) = crop_offsets(w, h, size);
        for (row, col) in [(0usize, 0usize), (3, 5), (7, 7), (6, 1)] {
            // The centre of patch (row, col), mapped back to the original image.
            let cx = (col as f64 * 14.0 + 7.0 + left as f64) * w as f64 / rw as f64;
            let cy = (row as f64 * 14.0 + 7.0 + top as f64) * h as f64 / rh as f64;
            let img = DynamicImage::ImageRgb8(ImageBuffer::from_fn(w, h, |i, j| {
                let near = (i as f64 + 0.5 - cx).abs() < 2.0 && (j as f64 + 0.5 - cy).abs() < 2.0;
                Rgb(if near { [255, 255, 255] } else { [0, 0, 0] })
            }));
            let out = run(&img, size);
            let s = size as usize;
            let brightest = (0..side * side)
                .max_by(|&a, &b| {
                    let mean = |p: usize| {
                        let (pr, pc) = (p / side, p % side);
                        let mut sum = 0f32;
                        for y in pr * 14..pr * 14 + 14 {
                            for x in pc * 14..pc * 14 + 14 {
                                sum += out[y * s + x];
                            }
                        }
                        sum
                    };
                    mean(a).total_cmp(&mean(b))
                })
                .unwrap();
            assert_eq!(brightest, row * side + col, "{w}×{h}, patch ({row},{col})");
            assert_eq!(
                pixel_to_patch(w, h, size, PATCH_SIZE, cx, cy),
                Some(brightest),
                "{w}×{h}, spot at ({cx:.1},{cy:.1})"
            );
        }
    }
}

#[test]
fn sixteen_bit_png_is_divided_by_65535() {
    let dir = tempdir();
    let mut r = rng(3);
    let img = ImageBuffer::from_fn(28, 28, |_, _| {
        Rgb([r.random::<u16>(), r.random::<u16>(), r.random::<u16>()])
    });
    let path = dir.path().join("deep.png");
    DynamicImage::ImageRgb16(img.clone()).save(&path).unwrap();
    let got = preprocess_path(&path, 28);
    let plane = 28 * 28;
    for (x, y, p) in img.enumerate_pixels() {
        for c in 0..3 {
            let want = normalise(p[c] as f32 / 65535.0, c);
            let v = got[c * plane + (y * 28 + x) as usize];
            assert!((v - want).abs() <= 1e-6, "({x},{y},{c}): {v} vs {want}");
        }
    }
}

#[test]
fn greyscale_is_repeated_and_alpha_is_dropped() {
    let dir = tempdir();
    let mut r = rng(4);
    let grey = ImageBuffer::from_fn(28, 28, |_, _| Luma([r.random::<u8>()]));
    let grey_alpha = ImageBuffer::from_fn(28, 28, |x, y| {
        LumaA([grey.get_pixel(x, y)[0], r.random::<u8>()])
    });
    let rgba = ImageBuffer::from_fn(28, 28, |x, y| {
        let g = grey.get_pixel(x, y)[0];
        Rgba([g, 255 - g, g / 2, r.random::<u8>()])
    });
    let grey16 = ImageBuffer::from_fn(28, 28, |x, y| Luma([grey.get_pixel(x, y)[0] as u16 * 257]));
    let cases: [(&str, DynamicImage); 4] = [
        ("grey.png", DynamicImage::ImageLuma8(grey.clone())),
        ("grey_alpha.png", DynamicImage::ImageLumaA8(grey_alpha)),
        ("rgba.png", DynamicImage::ImageRgba8(rgba.clone())),
        ("grey16.png", DynamicImage::ImageLuma16(grey16)),
    ];
    let plane = 28 * 28;
    for (name, img) in cases {
        let path = dir.path().join(name);
        img.save(&path).unwrap();
        let got = preprocess_path(&path, 28);
        for (x, y, g) in grey.enumerate_pixels() {
            let g = g[0];
            let rgb = if name == "rgba.png" {
                [g, 255 - g, g / 2]
            } else {
                [g; 3]
            };
            for c in 0..3 {
                let want = normalise(rgb[c] as f32 / 255.0, c);
                let v = got[c * plane + (y * 28 + x) as usize];
                assert!(
                    (v - want).abs() <= 1e-6,
                    "{name} ({x},{y},{c}): {v} vs {want}"
                );
            }
        }
    }
}

#[test]
fn tiff_8_and_16_bit_decode() {
    let dir = tempdir();
    let mut r = rng(5);
    let rgb = random_rgb8(&mut r, 30, 28);
    let rgb16 = DynamicImage::ImageRgb16(ImageBuffer::from_fn(28, 30, |_, _| {
        Rgb([r.random::<u16>(), r.random::<u16>(), r.random::<u16>()])
    }));
    for (name, img) in [("a.tif", rgb), ("b.tiff", rgb16)] {
        let path = dir.path().join(name);
        img.save(&path).unwrap();
        let got = preprocess_path(&path, 28);
        let want = reference(
            &image_to_rgb_f32(&img),
            img.width() as usize,
            img.height() as usize,
            28,
        );
        let diff = max_abs_diff(&got, &want);
        assert!(diff <= 1e-5, "{name}: {diff}");
    }
}

/// A JPEG with an APP1 Exif segment holding one Orientation tag, spliced in after SOI.
fn jpeg_with_orientation(img: &DynamicImage, orientation: u16) -> Vec<u8> {
    let mut jpeg = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut jpeg),
        image::ImageFormat::Jpeg,
    )
    .unwrap();
    assert_eq!(&jpeg[..2], &[0xFF, 0xD8]);
    let mut tiff = Vec::new();
    tiff.extend_from_slice(b"MM\x00\x2A\x00\x00\x00\x08"); // big-endian, IFD at 8
    tiff.extend_from_slice(&1u16.to_be_bytes()); // one entry
    tiff.extend_from_slice(&0x0112u16.to_be_bytes()); // Orientation
    tiff.extend_from_slice(&3u16.to_be_bytes()); // SHORT
    tiff.extend_from_slice(&1u32.to_be_bytes()); // count
    tiff.extend_from_slice(&orientation.to_be_bytes());
    tiff.extend_from_slice(&[0, 0]); // value padding
    tiff.extend_from_slice(&0u32.to_be_bytes()); // no next IFD
    let mut payload = b"Exif\x00\x00".to_vec();
    payload.extend_from_slice(&tiff);
    let mut out = jpeg[..2].to_vec();
    out.extend_from_slice(&[0xFF, 0xE1]);
    out.extend_from_slice(&((payload.len() + 2) as u16).to_be_bytes());
    out.extend_from_slice(&payload);
    out.extend_from_slice(&jpeg[2..]);
    out
}

#[test]
fn exif_orientation_is_applied() {
    let dir = tempdir();
    // 64 wide × 32 tall: the left half red, the right half blue.
    let img = DynamicImage::ImageRgb8(ImageBuffer::from_fn(64, 32, |x, _| {
        Rgb(if x < 32 { [255, 0, 0] } else { [0, 0, 255] })
    }));
    let red_at = |img: &DynamicImage, x: u32, y: u32| {
        let p = img.to_rgb8().get_pixel(x, y).0;
        assert!(
            (p[0] > 200 && p[2] < 60) || (p[2] > 200 && p[0] < 60),
            "({x},{y}) {p:?} is neither red nor blue"
        );
        p[0] > 200
    };
    // 1: as stored. 6: rotate 90° clockwise, so the left (red) half goes to the top.
    // 3: rotate 180°, red goes right. 8: rotate 270° clockwise, red goes to the bottom.
    for (orientation, dims, red_probe, blue_probe) in [
        (1u16, (64, 32), (8, 16), (56, 16)),
        (6, (32, 64), (16, 8), (16, 56)),
        (3, (64, 32), (56, 16), (8, 16)),
        (8, (32, 64), (16, 56), (16, 8)),
    ] {
        let path = dir.path().join(format!("o{orientation}.jpg"));
        std::fs::write(&path, jpeg_with_orientation(&img, orientation)).unwrap();
        let loaded = load_image(&path).unwrap();
        assert_eq!(
            (loaded.width(), loaded.height()),
            dims,
            "orientation {orientation}"
        );
        assert!(
            red_at(&loaded, red_probe.0, red_probe.1),
            "orientation {orientation}"
        );
        assert!(
            !red_at(&loaded, blue_probe.0, blue_probe.1),
            "orientation {orientation}"
        );
    }
    // The preprocessed tensor follows: with orientation 6 at size 28 (crop of the 32×64
    // rotated image, resized to 28×56), the top rows are red and the bottom rows blue.
    let path = dir.path().join("o6.jpg");
    let t = preprocess_path(&path, 28);
    let plane = 28 * 28;
    assert!(
        t[2 * 28 + 14] > 1.5 && t[2 * plane + 2 * 28 + 14] < -1.0,
        "top is red"
    );
    assert!(
        t[25 * 28 + 14] < -1.0 && t[2 * plane + 25 * 28 + 14] > 1.5,
        "bottom is blue"
    );
}

#[test]
fn a_jpeg_is_complete_only_up_to_its_end_marker() {
    use reefscout::embed::preprocess::{check_header, jpeg_is_complete};
    let img = random_rgb8(&mut rng(6), 40, 30);
    // With an APP1 segment in front, as a camera writes one.
    let jpeg = jpeg_with_orientation(&img, 1);
    assert!(jpeg_is_complete(&jpeg));
    let mut trailing = jpeg.clone();
    trailing.extend_from_slice(b"trailing bytes after EOI");
    assert!(jpeg_is_complete(&trailing));
    for cut in (4..jpeg.len())
        .step_by(7)
        .chain([jpeg.len() - 1, jpeg.len() - 2])
    {
        assert!(
            !jpeg_is_complete(&jpeg[..cut]),
            "a prefix of {cut} bytes passed"
        );
    }
    let dir = tempdir();
    let path = dir.path().join("cut.jpg");
    std::fs::write(&path, &jpeg[..jpeg.len() / 2]).unwrap();
    let err = load_image(&path).unwrap_err().to_string();
    assert!(
        err.contains("cut.jpg") && err.contains("end-of-image"),
        "{err}"
    );
    // The up-front check finds it too, and passes a whole file with bytes after its end.
    let err = check_header(&path).unwrap_err().to_string();
    assert!(
        err.contains("cut.jpg") && err.contains("end-of-image"),
        "{err}"
    );
    let path = dir.path().join("trailing.jpg");
    std::fs::write(&path, &trailing).unwrap();
    assert_eq!(check_header(&path).unwrap(), (40, 30));
    assert_eq!(load_image(&path).unwrap().width(), 40);
}
