//! Image decoding and the DINOv2 preprocessing, defined exactly here so that embeddings,
//! clicks and tests all agree on which original pixels land in which patch.
//!
//! The steps, in order:
//! 1. decode JPEG, PNG or TIFF (8- or 16-bit, greyscale, RGB, with or without alpha); a
//!    JPEG that stops before its end-of-image marker is refused, not filled in;
//! 2. apply the EXIF orientation the file carries;
//! 3. convert to f32 RGB in [0, 1]: 8-bit values are divided by 255, 16-bit by 65535 (float
//!    images are taken as they are); greyscale is repeated into 3 channels, alpha is dropped;
//! 4. resize so that the shorter side is `size` ([`resized_dims`]: the longer side becomes
//!    `floor(long · size / short)`), with a separable Catmull-Rom (bicubic, a = −0.5) filter
//!    computed in f32. As in Pillow, the filter is widened by the scale factor when
//!    shrinking (antialiasing), output pixel `i` is centred on source coordinate
//!    `(i + 0.5) · in / out`, and taps outside the image are dropped with the remaining
//!    weights renormalised to sum 1. Horizontal pass first, then vertical; the result is
//!    **clamped to [0, 1]** (bicubic overshoots at edges);
//! 5. centre-crop `size`×`size`, at offset `floor((resized − size) / 2)` on each axis (only
//!    the cropped pixels are ever computed);
//! 6. normalise each channel with the ImageNet mean (0.485, 0.456, 0.406) and std
//!    (0.229, 0.224, 0.225): `(v − mean) / std`;
//! 7. lay out as planar CHW f32, which is one image of the NCHW batch.

use crate::util::inputs::{decoder_limits, MAX_DECODED_BYTES, MAX_IMAGE_SIDE};
use crate::util::memory::human_bytes;
use crate::{Error, Result};
use image::{DynamicImage, ImageDecoder, ImageFormat, ImageReader};
use std::fs::File;
use std::io::{BufReader, Cursor, Read, Seek, SeekFrom};
use std::path::Path;

/// DINOv2's patch side in pixels.
pub const PATCH_SIZE: u32 = 14;
/// ImageNet channel means (RGB), applied after scaling to [0, 1].
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations (RGB).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];
/// The largest image file read, 1 GiB: a compressed file is smaller than its pixels, so a
/// bigger one is refused before it is read.
pub const MAX_FILE_BYTES: u64 = 1 << 30;

/// The limits while a header is read: the metadata is bounded, the image size is not yet,
/// so that the size a header claims can be reported before [`decoder_limits`] apply.
fn header_limits() -> image::Limits {
    let mut limits = image::Limits::no_limits();
    limits.max_alloc = Some(MAX_DECODED_BYTES);
    limits
}

/// Refuses a header whose claimed size would need more than [`MAX_DECODED_BYTES`] once
/// decoded, or a side over [`MAX_IMAGE_SIDE`], naming the file and the size claimed.
fn check_claimed_size(path: &Path, w: u32, h: u32, bytes: u64) -> Result<()> {
    if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE || bytes > MAX_DECODED_BYTES {
        return Err(Error::format(
            path,
            format!(
                "header claims {w}×{h} px ({} decoded); the limit is {MAX_IMAGE_SIDE} px a side and {}",
                human_bytes(bytes as u128),
                human_bytes(MAX_DECODED_BYTES as u128)
            ),
        ));
    }
    Ok(())
}

/// The size of the resized image, before cropping, for an `orig_w`×`orig_h` image whose
/// shorter side becomes `size`: the longer side is `floor(long · size / short)`, computed in
/// integers (as torchvision and Hugging Face do). Both the resize and [`pixel_to_patch`] use
/// this, so the two can never disagree. A zero side gives (0, 0).
pub fn resized_dims(orig_w: u32, orig_h: u32, size: u32) -> (u32, u32) {
    if orig_w == 0 || orig_h == 0 {
        return (0, 0);
    }
    let scaled = |long: u32, short: u32| (long as u64 * size as u64 / short as u64) as u32;
    if orig_w <= orig_h {
        (size, scaled(orig_h, orig_w))
    } else {
        (scaled(orig_w, orig_h), size)
    }
}

/// The left and top offsets of the centre crop inside the resized image:
/// `floor((resized − size) / 2)` on each axis.
pub fn crop_offsets(orig_w: u32, orig_h: u32, size: u32) -> (u32, u32) {
    let (rw, rh) = resized_dims(orig_w, orig_h, size);
    (rw.saturating_sub(size) / 2, rh.saturating_sub(size) / 2)
}

/// Maps a point in the original image to the index of the patch it falls in, after the same
/// resize and centre crop as the preprocessing.
///
/// - `orig_w`, `orig_h`: the image's size **after** EXIF orientation (as displayed).
/// - `x`, `y`: continuous pixel coordinates from the top-left corner of the image; pixel
///   column `i` covers `[i, i + 1)`, so pass `i as f64 + 0.5` for the centre of pixel `i`.
/// - `size`: the crop side (`--size`), `patch`: the patch side (14 for DINOv2).
///
/// The resize maps original coordinate `u` to `u · resized / orig` on each axis (the filter
/// centres output pixel `j` on `(j + 0.5) · orig / resized`), then the crop subtracts
/// [`crop_offsets`]. The result is the row-major index `row · (size / patch) + col`, or
/// `None` where the point falls outside the crop (or outside the image, or is not finite,
/// or where `size` is not a positive multiple of `patch`).
pub fn pixel_to_patch(
    orig_w: u32,
    orig_h: u32,
    size: u32,
    patch: u32,
    x: f64,
    y: f64,
) -> Option<usize> {
    if orig_w == 0 || orig_h == 0 || patch == 0 || size == 0 || !size.is_multiple_of(patch) {
        return None;
    }
    if !(x.is_finite() && y.is_finite())
        || x < 0.0
        || y < 0.0
        || x >= orig_w as f64
        || y >= orig_h as f64
    {
        return None;
    }
    let (rw, rh) = resized_dims(orig_w, orig_h, size);
    let (left, top) = crop_offsets(orig_w, orig_h, size);
    let cx = x * rw as f64 / orig_w as f64 - left as f64;
    let cy = y * rh as f64 / orig_h as f64 - top as f64;
    if cx < 0.0 || cy < 0.0 || cx >= size as f64 || cy >= size as f64 {
        return None;
    }
    let side = (size / patch) as usize;
    let col = ((cx / patch as f64).floor() as usize).min(side - 1);
    let row = ((cy / patch as f64).floor() as usize).min(side - 1);
    Some(row * side + col)
}

/// Reads an image's size from its header (before EXIF orientation) without decoding the
/// pixels, refusing an unreadable file, a JPEG cut short, or an image whose shorter side is
/// under [`PATCH_SIZE`]. Cheap enough to run on every image before any work starts: a JPEG
/// whose last two bytes are its end-of-image marker is not read further (the decode checks
/// it fully); any other JPEG is walked whole.
pub fn check_header(path: &Path) -> Result<(u32, u32)> {
    crate::util::inputs::check_regular_file(path, "image", MAX_FILE_BYTES)?;
    let file = File::open(path).map_err(|e| Error::io("open image", path, e))?;
    let mut reader = ImageReader::new(BufReader::new(file))
        .with_guessed_format()
        .map_err(|e| Error::io("read image", path, e))?;
    if reader.format() == Some(ImageFormat::Jpeg)
        && !ends_with_eoi(path)?
        && !jpeg_is_complete(&read_image_bytes(path)?)
    {
        return Err(truncated_jpeg(path));
    }
    reader.limits(header_limits());
    let decoder = reader
        .into_decoder()
        .map_err(|e| Error::format(path, format!("cannot decode image: {e}")))?;
    let (w, h) = decoder.dimensions();
    check_claimed_size(path, w, h, decoder.total_bytes())?;
    check_min_side(path, w, h)?;
    Ok((w, h))
}

/// Whether the file's last two bytes are FF D9.
fn ends_with_eoi(path: &Path) -> Result<bool> {
    let mut file = File::open(path).map_err(|e| Error::io("open image", path, e))?;
    let mut tail = [0u8; 2];
    let io = |e| Error::io("read image", path, e);
    if file.metadata().map_err(io)?.len() < 4 {
        return Ok(false);
    }
    file.seek(SeekFrom::End(-2)).map_err(io)?;
    file.read_exact(&mut tail).map_err(io)?;
    Ok(tail == [0xFF, 0xD9])
}

fn truncated_jpeg(path: &Path) -> Error {
    Error::format(
        path,
        "JPEG data ends before its end-of-image marker (a truncated file?)",
    )
}

/// Reads a whole image file, refusing a non-regular file or one over [`MAX_FILE_BYTES`].
pub fn read_image_bytes(path: &Path) -> Result<Vec<u8>> {
    crate::util::inputs::check_regular_file(path, "image", MAX_FILE_BYTES)?;
    let file = File::open(path).map_err(|e| Error::io("open image", path, e))?;
    let mut bytes = Vec::new();
    // The file may grow after the check; never read past the limit.
    file.take(MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io("read image", path, e))?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(Error::format(
            path,
            format!(
                "image grew past the {} limit while being read",
                human_bytes(MAX_FILE_BYTES as u128)
            ),
        ));
    }
    Ok(bytes)
}

/// A reader over the file's bytes with the format guessed from its content. A JPEG must
/// reach its end-of-image marker: the decoder would otherwise fill a cut-off file with grey.
fn reader<'a>(path: &Path, bytes: &'a [u8]) -> Result<ImageReader<Cursor<&'a [u8]>>> {
    let mut reader = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| Error::io("read image", path, e))?;
    if reader.format() == Some(ImageFormat::Jpeg) && !jpeg_is_complete(bytes) {
        return Err(truncated_jpeg(path));
    }
    reader.limits(header_limits());
    Ok(reader)
}

/// Walks a JPEG's marker segments and entropy-coded scans and reports whether the
/// end-of-image marker (FF D9) of the main image is reached. Segments with a length (APPn,
/// including an EXIF thumbnail, DQT, SOF, DHT, SOS headers…) are skipped whole; inside scan
/// data, FF 00 (a stuffed byte), FF D0–D7 (restart markers) and fill bytes do not end it.
pub fn jpeg_is_complete(b: &[u8]) -> bool {
    if b.len() < 4 || b[0] != 0xFF || b[1] != 0xD8 {
        return false;
    }
    let mut i = 2;
    loop {
        // Next marker: FF, optional FF fill bytes, then the marker code.
        if i >= b.len() || b[i] != 0xFF {
            return false;
        }
        while i < b.len() && b[i] == 0xFF {
            i += 1;
        }
        let Some(&code) = b.get(i) else {
            return false;
        };
        i += 1;
        match code {
            0xD9 => return true,
            0x01 | 0xD0..=0xD7 => continue,
            _ => {}
        }
        let Some(len) = b
            .get(i..i + 2)
            .map(|l| u16::from_be_bytes([l[0], l[1]]) as usize)
        else {
            return false;
        };
        if len < 2 {
            return false;
        }
        i += len;
        if code == 0xDA {
            // Entropy-coded data runs until a marker other than stuffing or a restart.
            loop {
                match (b.get(i), b.get(i + 1)) {
                    (Some(0xFF), Some(0x00 | 0xD0..=0xD7)) => i += 2,
                    (Some(0xFF), Some(0xFF)) => i += 1,
                    (Some(0xFF), Some(_)) => break,
                    (Some(_), _) => i += 1,
                    (None, _) => return false,
                }
            }
        }
    }
}

fn check_min_side(path: &Path, w: u32, h: u32) -> Result<()> {
    if w.min(h) < PATCH_SIZE {
        return Err(Error::format(
            path,
            format!(
                "image is {w}×{h} px; its shorter side must be at least the patch size, {PATCH_SIZE} px"
            ),
        ));
    }
    Ok(())
}

/// Decodes an image and applies its EXIF orientation, refusing a JPEG cut short and an
/// image whose shorter side is under [`PATCH_SIZE`]. Errors name the file.
pub fn load_image(path: &Path) -> Result<DynamicImage> {
    let bytes = read_image_bytes(path)?;
    decode_bytes(path, &bytes)
}

/// [`load_image`] on bytes already read; `path` only names them in errors. Pure, so the
/// fuzz targets can call it.
pub fn decode_bytes(path: &Path, bytes: &[u8]) -> Result<DynamicImage> {
    let decode_err =
        |e: image::ImageError| Error::format(path, format!("cannot decode image: {e}"));
    let reader = reader(path, bytes)?;
    // The size the header claims is checked before the decoder allocates.
    let mut decoder = reader.into_decoder().map_err(decode_err)?;
    let (w, h) = decoder.dimensions();
    check_claimed_size(path, w, h, decoder.total_bytes())?;
    decoder.set_limits(decoder_limits()).map_err(decode_err)?;
    let orientation = decoder.orientation().map_err(decode_err)?;
    let mut img = DynamicImage::from_decoder(decoder).map_err(decode_err)?;
    img.apply_orientation(orientation);
    check_min_side(path, img.width(), img.height())?;
    Ok(img)
}

/// Decodes `path` and writes its preprocessed `[3, size, size]` tensor into `out`.
pub fn preprocess_file(path: &Path, size: u32, out: &mut [f32]) -> Result<()> {
    let img = load_image(path)?;
    preprocess_image(&img, size, out).map_err(|why| Error::format(path, why))
}

/// Writes the preprocessed `[3, size, size]` CHW tensor of a decoded (and oriented) image
/// into `out`, which must hold exactly `3 · size²` values. Steps 3–7 of the module docs.
pub fn preprocess_image(
    img: &DynamicImage,
    size: u32,
    out: &mut [f32],
) -> std::result::Result<(), String> {
    let need = 3 * size as usize * size as usize;
    if size == 0 || out.len() != need {
        return Err(format!(
            "output holds {} values; size {size} needs {need}",
            out.len()
        ));
    }
    let (w, h) = (img.width(), img.height());
    if w == 0 || h == 0 {
        return Err(format!("image is {w}×{h} px"));
    }
    match img {
        DynamicImage::ImageLuma8(b) => resample(&Source::new(b.as_raw(), w, h, 1), size, out),
        DynamicImage::ImageLumaA8(b) => resample(&Source::new(b.as_raw(), w, h, 2), size, out),
        DynamicImage::ImageRgb8(b) => resample(&Source::new(b.as_raw(), w, h, 3), size, out),
        DynamicImage::ImageRgba8(b) => resample(&Source::new(b.as_raw(), w, h, 4), size, out),
        DynamicImage::ImageLuma16(b) => resample(&Source::new(b.as_raw(), w, h, 1), size, out),
        DynamicImage::ImageLumaA16(b) => resample(&Source::new(b.as_raw(), w, h, 2), size, out),
        DynamicImage::ImageRgb16(b) => resample(&Source::new(b.as_raw(), w, h, 3), size, out),
        DynamicImage::ImageRgba16(b) => resample(&Source::new(b.as_raw(), w, h, 4), size, out),
        DynamicImage::ImageRgb32F(b) => resample(&Source::new(b.as_raw(), w, h, 3), size, out),
        DynamicImage::ImageRgba32F(b) => resample(&Source::new(b.as_raw(), w, h, 4), size, out),
        other => {
            let rgb = other.to_rgb32f();
            resample(&Source::new(rgb.as_raw(), w, h, 3), size, out)
        }
    }
    Ok(())
}

/// A stored sample value, scaled to [0, 1]: 8-bit / 255, 16-bit / 65535, float as is.
trait Sample: Copy {
    fn unit(self) -> f32;
}

/// `v / 255` for every 8-bit value, computed once at compile time.
const U8_UNIT: [f32; 256] = {
    let mut t = [0f32; 256];
    let mut i = 0;
    while i < 256 {
        t[i] = i as f32 / 255.0;
        i += 1;
    }
    t
};

impl Sample for u8 {
    #[inline]
    fn unit(self) -> f32 {
        U8_UNIT[self as usize]
    }
}
impl Sample for u16 {
    #[inline]
    fn unit(self) -> f32 {
        self as f32 / 65535.0
    }
}
impl Sample for f32 {
    #[inline]
    fn unit(self) -> f32 {
        self
    }
}

/// Interleaved samples of one decoded image, read as RGB in [0, 1]: `channels` is 1 or 2
/// for greyscale (the grey value is repeated, alpha ignored) and 3 or 4 for RGB(A).
struct Source<'a, T> {
    data: &'a [T],
    width: usize,
    height: usize,
    channels: usize,
}

impl<'a, T: Sample> Source<'a, T> {
    fn new(data: &'a [T], width: u32, height: u32, channels: usize) -> Self {
        Self {
            data,
            width: width as usize,
            height: height as usize,
            channels,
        }
    }

    /// Row `y` as interleaved RGB in [0, 1] into `row` (`3 · width` values).
    fn load_row(&self, y: usize, row: &mut [f32]) {
        let line = &self.data[y * self.width * self.channels..(y + 1) * self.width * self.channels];
        match self.channels {
            1 | 2 => {
                for (px, rgb) in line
                    .chunks_exact(self.channels)
                    .zip(row.chunks_exact_mut(3))
                {
                    rgb.fill(px[0].unit());
                }
            }
            _ => {
                for (px, rgb) in line
                    .chunks_exact(self.channels)
                    .zip(row.chunks_exact_mut(3))
                {
                    rgb[0] = px[0].unit();
                    rgb[1] = px[1].unit();
                    rgb[2] = px[2].unit();
                }
            }
        }
    }
}

/// The Catmull-Rom cubic (a = −0.5), support [−2, 2].
pub fn catmull_rom(x: f64) -> f64 {
    let x = x.abs();
    if x < 1.0 {
        (1.5 * x - 2.5) * x * x + 1.0
    } else if x < 2.0 {
        ((-0.5 * x + 2.5) * x - 4.0) * x + 2.0
    } else {
        0.0
    }
}

/// The source taps of one output pixel: first source index and normalised weights.
struct Taps {
    first: usize,
    weights: Vec<f32>,
}

/// Filter taps for output pixels `out_first..out_first + count` of an `in_len` → `out_len`
/// resize along one axis (see the module docs for the convention).
fn axis_taps(in_len: usize, out_len: usize, out_first: usize, count: usize) -> Vec<Taps> {
    let scale = in_len as f64 / out_len as f64;
    let widen = scale.max(1.0);
    let support = 2.0 * widen;
    (out_first..out_first + count)
        .map(|i| {
            let centre = (i as f64 + 0.5) * scale;
            // Source pixel j sits at j + 0.5; keep those strictly inside the support.
            let lo = ((centre - 0.5 - support).floor() as i64 + 1).max(0) as usize;
            let hi = ((centre - 0.5 + support).ceil() as i64).min(in_len as i64) as usize;
            let raw: Vec<f64> = (lo..hi.max(lo))
                .map(|j| catmull_rom((j as f64 + 0.5 - centre) / widen))
                .collect();
            let sum: f64 = raw.iter().sum();
            let weights = if sum != 0.0 {
                raw.iter().map(|w| (w / sum) as f32).collect()
            } else {
                // Cannot happen for a support of at least 2 pixels; keep the nearest pixel.
                let nearest = (centre.floor() as usize).min(in_len - 1);
                return Taps {
                    first: nearest,
                    weights: vec![1.0],
                };
            };
            Taps { first: lo, weights }
        })
        .collect()
}

/// Resizes, crops, clamps and normalises `src` into the CHW tensor `out`. Each output
/// value sums its taps in order, first along x then along y.
fn resample<T: Sample>(src: &Source<'_, T>, size: u32, out: &mut [f32]) {
    let (rw, rh) = resized_dims(src.width as u32, src.height as u32, size);
    let (left, top) = crop_offsets(src.width as u32, src.height as u32, size);
    let s = size as usize;
    let cols = axis_taps(src.width, rw as usize, left as usize, s);
    let rows = axis_taps(src.height, rh as usize, top as usize, s);

    // The horizontal pass over just the source rows the vertical pass reads, and just the
    // cropped columns: `horiz[(row - row_lo) * 3s + 3x + c]`.
    let row_lo = rows.iter().map(|t| t.first).min().unwrap_or(0);
    let row_hi = rows
        .iter()
        .map(|t| t.first + t.weights.len())
        .max()
        .unwrap_or(0);
    let line = 3 * s;
    let mut horiz = vec![0f32; (row_hi - row_lo) * line];
    let mut rgb = vec![0f32; 3 * src.width];
    for (r, dst) in horiz.chunks_exact_mut(line).enumerate() {
        src.load_row(row_lo + r, &mut rgb);
        for (tap, px) in cols.iter().zip(dst.chunks_exact_mut(3)) {
            let taps = &rgb[3 * tap.first..3 * (tap.first + tap.weights.len())];
            let mut acc = [0f32; 3];
            for (&w, v) in tap.weights.iter().zip(taps.chunks_exact(3)) {
                acc[0] += w * v[0];
                acc[1] += w * v[1];
                acc[2] += w * v[2];
            }
            px.copy_from_slice(&acc);
        }
    }

    let plane = s * s;
    let mut acc = vec![0f32; line];
    for (y, tap) in rows.iter().enumerate() {
        acc.fill(0.0);
        for (k, &w) in tap.weights.iter().enumerate() {
            let r = tap.first + k - row_lo;
            for (a, &v) in acc.iter_mut().zip(&horiz[r * line..(r + 1) * line]) {
                *a += w * v;
            }
        }
        for (x, px) in acc.chunks_exact(3).enumerate() {
            for c in 0..3 {
                let v = px[c].clamp(0.0, 1.0);
                out[c * plane + y * s + x] = (v - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
            }
        }
    }
}
