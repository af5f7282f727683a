//! A JPEG's size and its EXIF focal length, read from the file's first bytes, because
//! Metashape's "Export Reference" CSV carries poses but no intrinsics, and a footprint needs
//! a focal length in pixels.
//!
//! The focal length, in pixels along the image's width and height:
//! - from `FocalLengthIn35mmFilm` (0xA405) where the file has it: the 35 mm equivalent
//!   relates the image's diagonal to the 43.27 mm diagonal of a 36 × 24 mm frame, so
//!   `f_px = f35 · hypot(W, H) / hypot(36, 24)`;
//! - else from `FocalLength` (0x920A, mm) and `FocalPlaneXResolution` /
//!   `FocalPlaneYResolution` (0xA20E/0xA20F, pixels per `FocalPlaneResolutionUnit`,
//!   0xA210: inch, cm, mm or µm), scaled by `W / PixelXDimension` (0xA002) where the image
//!   was resized after capture.
//!
//! The principal point is the image centre and the lens a pinhole: EXIF says nothing more.
//! Only the JPEG header is read (up to [`MAX_HEADER_BYTES`]), never the pixels.

use crate::import::metashape::Intrinsics;
use crate::{Error, Result};
use std::io::Read;
use std::path::Path;

/// The most bytes read from the start of a JPEG to find its EXIF block and frame header.
pub const MAX_HEADER_BYTES: u64 = 1 << 20;
/// What is read first.
const FIRST_READ_BYTES: u64 = 64 << 10;

/// The pinhole intrinsics of a JPEG from its EXIF focal length; one line naming the file
/// where it is not a JPEG or has no usable focal length.
pub fn jpeg_intrinsics(path: &Path) -> Result<Intrinsics> {
    crate::util::inputs::check_regular_file(path, "image", u64::MAX)?;
    let file = std::fs::File::open(path).map_err(|e| Error::io("open image", path, e))?;
    let bad = |why: &str| Error::format(path, why.to_string());
    // The first 64 KiB hold both in most files; the rest up to the limit only if not.
    let mut reader = file.take(MAX_HEADER_BYTES);
    let mut head = Vec::new();
    (&mut reader)
        .take(FIRST_READ_BYTES)
        .read_to_end(&mut head)
        .map_err(|e| Error::io("read image", path, e))?;
    let (mut size, mut exif) = scan_jpeg(&head).map_err(|w| bad(&w))?;
    if (size.is_none() || exif.is_none()) && head.len() as u64 == FIRST_READ_BYTES {
        reader
            .read_to_end(&mut head)
            .map_err(|e| Error::io("read image", path, e))?;
        (size, exif) = scan_jpeg(&head).map_err(|w| bad(&w))?;
    }
    let (w, h) = size.ok_or_else(|| {
        bad("no JPEG frame header in its first MiB (an Export Reference CSV needs JPEG images with EXIF focal lengths; or export the cameras as XML)")
    })?;
    let exif = exif.ok_or_else(|| {
        bad("has no EXIF block, so no focal length (export the cameras as XML: File → Export → Cameras)")
    })?;
    let tags = ExifFocal::parse(&exif).ok_or_else(|| bad("EXIF block is unreadable"))?;
    let (fx, fy) = tags.focal_px(w, h).ok_or_else(|| {
        bad("EXIF has neither FocalLengthIn35mmFilm nor FocalLength with FocalPlaneXResolution (export the cameras as XML: File → Export → Cameras)")
    })?;
    Ok(Intrinsics {
        width: w,
        height: h,
        fx,
        fy,
        skew: 0.0,
        cx: w as f64 / 2.0,
        cy: h as f64 / 2.0,
        k: [0.0; 4],
        p: [0.0; 2],
    })
}

/// The frame size (from the first SOF marker) and the EXIF payload (APP1 `Exif\0\0`, from
/// its TIFF header on) of a JPEG's leading bytes.
/// What a JPEG's leading bytes gave: the frame size and the EXIF payload.
type JpegHead = (Option<(u32, u32)>, Option<Vec<u8>>);

fn scan_jpeg(b: &[u8]) -> std::result::Result<JpegHead, String> {
    if b.len() < 4 || b[0] != 0xFF || b[1] != 0xD8 {
        return Err("is not a JPEG (an Export Reference CSV needs JPEG images with EXIF focal lengths; or export the cameras as XML)".into());
    }
    let (mut size, mut exif) = (None, None);
    let mut i = 2;
    while i + 4 <= b.len() {
        if b[i] != 0xFF {
            i += 1;
            continue;
        }
        let m = b[i + 1];
        if m == 0xFF {
            i += 1;
            continue;
        }
        if m == 0x01 || (0xD0..=0xD8).contains(&m) {
            i += 2;
            continue;
        }
        if m == 0xDA || m == 0xD9 {
            break;
        }
        let len = u16::from_be_bytes([b[i + 2], b[i + 3]]) as usize;
        if len < 2 {
            return Err(format!("JPEG segment 0x{m:02X} has length {len}"));
        }
        let end = (i + 2 + len).min(b.len());
        let payload = &b[i + 4..end];
        if m == 0xE1 && exif.is_none() && payload.starts_with(b"Exif\0\0") {
            exif = Some(payload[6..].to_vec());
        }
        let sof = (0xC0..=0xCF).contains(&m) && !matches!(m, 0xC4 | 0xC8 | 0xCC);
        if sof && size.is_none() && payload.len() >= 5 {
            let h = u16::from_be_bytes([payload[1], payload[2]]) as u32;
            let w = u16::from_be_bytes([payload[3], payload[4]]) as u32;
            if w > 0 && h > 0 {
                size = Some((w, h));
            }
        }
        if size.is_some() && exif.is_some() {
            break;
        }
        i += 2 + len;
    }
    Ok((size, exif))
}

/// The EXIF tags that give a focal length.
#[derive(Debug, Default, Clone, PartialEq)]
struct ExifFocal {
    f35: Option<f64>,
    focal_mm: Option<f64>,
    plane_x: Option<f64>,
    plane_y: Option<f64>,
    /// Millimetres per `FocalPlaneResolutionUnit`.
    unit_mm: f64,
    pixel_x: Option<f64>,
}

impl ExifFocal {
    /// Reads IFD0's EXIF sub-IFD out of a TIFF-structured EXIF block.
    fn parse(t: &[u8]) -> Option<ExifFocal> {
        let le = match t.get(..4)? {
            [0x49, 0x49, 42, 0] => true,
            [0x4D, 0x4D, 0, 42] => false,
            _ => return None,
        };
        let u16_at = |o: usize| -> Option<u32> {
            let s = t.get(o..o + 2)?;
            Some(if le {
                u16::from_le_bytes([s[0], s[1]])
            } else {
                u16::from_be_bytes([s[0], s[1]])
            } as u32)
        };
        let u32_at = |o: usize| -> Option<u32> {
            let s: [u8; 4] = t.get(o..o + 4)?.try_into().ok()?;
            Some(if le {
                u32::from_le_bytes(s)
            } else {
                u32::from_be_bytes(s)
            })
        };
        // (tag, type, count, value-field offset) of each entry of the IFD at `at`.
        let entries = |at: usize| -> Vec<(u32, u32, u32, usize)> {
            let Some(n) = u16_at(at) else {
                return Vec::new();
            };
            (0..n as usize)
                .map_while(|k| {
                    let e = at + 2 + 12 * k;
                    Some((u16_at(e)?, u16_at(e + 2)?, u32_at(e + 4)?, e + 8))
                })
                .collect()
        };
        // A SHORT or LONG value, or a RATIONAL's quotient.
        let value = |ty: u32, field: usize| -> Option<f64> {
            match ty {
                3 => u16_at(field).map(f64::from),
                4 => u32_at(field).map(f64::from),
                5 => {
                    let o = u32_at(field)? as usize;
                    let (n, d) = (u32_at(o)?, u32_at(o + 4)?);
                    (d != 0).then(|| n as f64 / d as f64)
                }
                _ => None,
            }
        };
        let ifd0 = u32_at(4)? as usize;
        let sub = entries(ifd0)
            .into_iter()
            .find(|e| e.0 == 0x8769)
            .and_then(|e| u32_at(e.3))? as usize;
        let mut out = ExifFocal {
            unit_mm: 25.4,
            ..ExifFocal::default()
        };
        for (tag, ty, _, field) in entries(sub) {
            let v = value(ty, field).filter(|v| v.is_finite() && *v > 0.0);
            match tag {
                0xA405 => out.f35 = v,
                0x920A => out.focal_mm = v,
                0xA20E => out.plane_x = v,
                0xA20F => out.plane_y = v,
                0xA002 => out.pixel_x = v,
                0xA210 => {
                    out.unit_mm = match v.map(|u| u as u32) {
                        Some(3) => 10.0,
                        Some(4) => 1.0,
                        Some(5) => 0.001,
                        _ => 25.4,
                    }
                }
                _ => {}
            }
        }
        Some(out)
    }

    /// The focal length in pixels along x and y of a `w` × `h` image.
    fn focal_px(&self, w: u32, h: u32) -> Option<(f64, f64)> {
        if let Some(f35) = self.f35 {
            let f = f35 * (w as f64).hypot(h as f64) / 36f64.hypot(24.0);
            return Some((f, f));
        }
        let f = self.focal_mm?;
        let px = self.plane_x?;
        let py = self.plane_y.unwrap_or(px);
        let resized = self.pixel_x.map_or(1.0, |p| w as f64 / p);
        Some((
            f * px / self.unit_mm * resized,
            f * py / self.unit_mm * resized,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A little-endian EXIF block with the given sub-IFD entries (tag, type, value); a
    /// RATIONAL's value is stored after the IFDs.
    fn exif(entries: &[(u16, u16, (u32, u32))]) -> Vec<u8> {
        let mut t = b"II*\0".to_vec();
        t.extend(8u32.to_le_bytes());
        // IFD0: one entry, the EXIF pointer.
        t.extend(1u16.to_le_bytes());
        t.extend(0x8769u16.to_le_bytes());
        t.extend(4u16.to_le_bytes());
        t.extend(1u32.to_le_bytes());
        t.extend(26u32.to_le_bytes());
        t.extend(0u32.to_le_bytes());
        assert_eq!(t.len(), 26);
        let data_at = 26 + 2 + 12 * entries.len() + 4;
        let mut data = Vec::new();
        t.extend((entries.len() as u16).to_le_bytes());
        for &(tag, ty, (a, b)) in entries {
            t.extend(tag.to_le_bytes());
            t.extend(ty.to_le_bytes());
            t.extend(1u32.to_le_bytes());
            if ty == 5 {
                t.extend(((data_at + data.len()) as u32).to_le_bytes());
                data.extend(a.to_le_bytes());
                data.extend(b.to_le_bytes());
            } else if ty == 3 {
                t.extend((a as u16).to_le_bytes());
                t.extend(0u16.to_le_bytes());
            } else {
                t.extend(a.to_le_bytes());
            }
        }
        t.extend(0u32.to_le_bytes());
        t.extend(data);
        t
    }

    fn jpeg(w: u16, h: u16, exif_block: Option<&[u8]>) -> Vec<u8> {
        let mut j = vec![0xFF, 0xD8];
        if let Some(e) = exif_block {
            j.extend([0xFF, 0xE1]);
            j.extend(((e.len() + 8) as u16).to_be_bytes());
            j.extend(b"Exif\0\0");
            j.extend(e);
        }
        j.extend([0xFF, 0xC0, 0, 11, 8]);
        j.extend(h.to_be_bytes());
        j.extend(w.to_be_bytes());
        j.extend([1, 1, 0x11, 0]);
        j.extend([0xFF, 0xDA, 0, 2, 0xFF, 0xD9]);
        j
    }

    #[test]
    fn focal_lengths_from_the_35mm_equivalent_or_the_focal_plane() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.jpg");
        // 24 mm equivalent on 4000 × 3000: 24 · 5000 / 43.2666 = 2773.5 px.
        std::fs::write(&p, jpeg(4000, 3000, Some(&exif(&[(0xA405, 3, (24, 0))])))).unwrap();
        let k = jpeg_intrinsics(&p).unwrap();
        assert_eq!((k.width, k.height), (4000, 3000));
        assert!((k.fx - 24.0 * 5000.0 / 36f64.hypot(24.0)).abs() < 1e-9);
        assert_eq!((k.cx, k.cy), (2000.0, 1500.0));
        // 12.29 mm at 297.77 px/mm (pixel 3.3582 µm), unit mm, captured at 5280 px wide,
        // stored at 2640: half the pixels per mm.
        let e = exif(&[
            (0x920A, 5, (1229, 100)),
            (0xA20E, 5, (297_774, 1000)),
            (0xA210, 3, (4, 0)),
            (0xA002, 4, (5280, 0)),
        ]);
        std::fs::write(&p, jpeg(2640, 1978, Some(&e))).unwrap();
        let k = jpeg_intrinsics(&p).unwrap();
        assert!((k.fx - 12.29 * 297.774 / 2.0).abs() < 1e-6, "{}", k.fx);
        assert_eq!(k.fx, k.fy);
        std::fs::write(&p, jpeg(64, 48, None)).unwrap();
        let e = jpeg_intrinsics(&p).unwrap_err().to_string();
        assert!(e.contains("a.jpg: has no EXIF block"), "{e}");
        std::fs::write(&p, jpeg(64, 48, Some(&exif(&[(0x920A, 5, (5, 1))])))).unwrap();
        let e = jpeg_intrinsics(&p).unwrap_err().to_string();
        assert!(e.contains("EXIF has neither"), "{e}");
        std::fs::write(&p, b"\x89PNG\r\n\x1a\n....").unwrap();
        let e = jpeg_intrinsics(&p).unwrap_err().to_string();
        assert!(e.contains("is not a JPEG"), "{e}");
    }
}
