//! The site's images in forms a browser shows. A site may hold any format the decoder reads
//! (JPEG, PNG, TIFF), but browsers show only some: JPEG and PNG files are sent as they are,
//! anything else is decoded (with its EXIF orientation, as `embed` decodes it) and sent as
//! PNG, at its own size, so the page's crop geometry holds. The image browser gets
//! thumbnails, downsampled once and kept in memory: the page writes nothing into the site.
//!
//! Both caches are bounded in bytes and drop their least recently used entries; the decodes
//! themselves run at most [`DECODES`] at a time, since each may take up to
//! [`crate::util::inputs::MAX_DECODED_BYTES`].

use crate::embed::preprocess::{decode_bytes, read_image_bytes};
use crate::{Error, Result};
use axum::body::Bytes;
use image::{DynamicImage, ImageFormat};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Mutex;

/// The longest side of a thumbnail, in pixels.
pub const THUMB_PX: u32 = 160;
/// The JPEG quality of thumbnails.
pub const THUMB_QUALITY: u8 = 80;
/// The bytes of thumbnails kept (64 MiB: some 8 000 thumbnails).
pub const THUMB_CACHE_BYTES: usize = 64 << 20;
/// The bytes of transcoded full images kept (256 MiB: a few dozen large TIFFs as PNG).
pub const FULL_CACHE_BYTES: usize = 256 << 20;
/// Images decoded at once.
pub const DECODES: usize = 2;

/// An image ready to send: its bytes and content type.
#[derive(Debug, Clone)]
pub struct Served {
    pub bytes: Bytes,
    pub mime: &'static str,
}

/// A byte-bounded cache, least recently used out first.
struct Lru {
    cap: usize,
    used: usize,
    tick: u64,
    entries: HashMap<usize, (u64, Served)>,
}

impl Lru {
    fn new(cap: usize) -> Self {
        Self {
            cap,
            used: 0,
            tick: 0,
            entries: HashMap::new(),
        }
    }

    fn get(&mut self, key: usize) -> Option<Served> {
        self.tick += 1;
        let tick = self.tick;
        self.entries.get_mut(&key).map(|(t, s)| {
            *t = tick;
            s.clone()
        })
    }

    fn put(&mut self, key: usize, served: Served) {
        let len = served.bytes.len();
        if len > self.cap {
            return;
        }
        self.tick += 1;
        if let Some((_, old)) = self.entries.insert(key, (self.tick, served)) {
            self.used -= old.bytes.len();
        }
        self.used += len;
        while self.used > self.cap {
            let Some((&oldest, _)) = self.entries.iter().min_by_key(|(_, (t, _))| *t) else {
                break;
            };
            if let Some((_, s)) = self.entries.remove(&oldest) {
                self.used -= s.bytes.len();
            }
        }
    }
}

/// The page's image caches and the gate on decoding.
pub struct BrowserImages {
    thumbs: Mutex<Lru>,
    full: Mutex<Lru>,
    /// The key the orthomosaic thumbnail is cached under in `full`.
    ortho_key: usize,
    gate: tokio::sync::Semaphore,
}

/// Which form of a file is asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Form {
    /// The image at its own size, in a format a browser shows.
    Full,
    /// A JPEG at most [`THUMB_PX`] on its longer side.
    Thumb,
}

impl BrowserImages {
    /// Caches for a site of `images` images.
    pub fn new(images: usize) -> Self {
        Self {
            thumbs: Mutex::new(Lru::new(THUMB_CACHE_BYTES)),
            full: Mutex::new(Lru::new(FULL_CACHE_BYTES)),
            ortho_key: images,
            gate: tokio::sync::Semaphore::new(DECODES),
        }
    }

    /// Image `i` (at `path`) in `form`, from the cache or made now on a blocking thread.
    pub async fn image(&self, i: usize, path: &Path, form: Form) -> Result<Served> {
        self.get(i, path, form).await
    }

    /// The orthomosaic thumbnail (at `path`) in a form a browser shows.
    pub async fn ortho(&self, path: &Path) -> Result<Served> {
        self.get(self.ortho_key, path, Form::Full).await
    }

    async fn get(&self, key: usize, path: &Path, form: Form) -> Result<Served> {
        let cache = match form {
            Form::Full => &self.full,
            Form::Thumb => &self.thumbs,
        };
        if let Some(hit) = lock(cache).get(key) {
            return Ok(hit);
        }
        let _permit = self
            .gate
            .acquire()
            .await
            .map_err(|e| Error::input("the image decoder gate", e.to_string()))?;
        if let Some(hit) = lock(cache).get(key) {
            return Ok(hit);
        }
        let owned = path.to_path_buf();
        let (served, keep) = tokio::task::spawn_blocking(move || make(&owned, form))
            .await
            .map_err(|e| Error::input("the image worker", e.to_string()))??;
        if keep {
            lock(cache).put(key, served.clone());
        }
        Ok(served)
    }
}

fn lock(m: &Mutex<Lru>) -> std::sync::MutexGuard<'_, Lru> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Reads the file at `path` and makes `form` of it; the flag says whether it is worth
/// caching (a JPEG or PNG sent as it is is not: the file is read again).
fn make(path: &Path, form: Form) -> Result<(Served, bool)> {
    let bytes = read_image_bytes(path)?;
    match form {
        Form::Full => browser_form(path, bytes),
        Form::Thumb => {
            let img = decode_bytes(path, &bytes)?;
            Ok((thumbnail(path, &img)?, true))
        }
    }
}

/// The file's bytes as they are where a browser shows its format, else the decoded image
/// as PNG; the flag is true for a transcode.
pub fn browser_form(path: &Path, bytes: Vec<u8>) -> Result<(Served, bool)> {
    let mime = match image::guess_format(&bytes) {
        Ok(ImageFormat::Jpeg) => Some("image/jpeg"),
        Ok(ImageFormat::Png) => Some("image/png"),
        _ => None,
    };
    if let Some(mime) = mime {
        let bytes = Bytes::from(bytes);
        return Ok((Served { bytes, mime }, false));
    }
    let img = decode_bytes(path, &bytes)?;
    drop(bytes);
    Ok((png(path, &img)?, true))
}

/// `img` as a PNG, 8 bits per sample (16 where the image has them), fast compression.
fn png(path: &Path, img: &DynamicImage) -> Result<Served> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    let img = match img {
        DynamicImage::ImageLuma8(_)
        | DynamicImage::ImageLumaA8(_)
        | DynamicImage::ImageRgb8(_)
        | DynamicImage::ImageRgba8(_)
        | DynamicImage::ImageLuma16(_)
        | DynamicImage::ImageLumaA16(_)
        | DynamicImage::ImageRgb16(_)
        | DynamicImage::ImageRgba16(_) => std::borrow::Cow::Borrowed(img),
        other if other.color().has_alpha() => {
            std::borrow::Cow::Owned(DynamicImage::ImageRgba8(other.to_rgba8()))
        }
        other => std::borrow::Cow::Owned(DynamicImage::ImageRgb8(other.to_rgb8())),
    };
    let mut out = Vec::new();
    let encoder = PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Sub);
    img.write_with_encoder(encoder)
        .map_err(|e| Error::format(path, format!("cannot encode the image as PNG: {e}")))?;
    Ok(Served {
        bytes: Bytes::from(out),
        mime: "image/png",
    })
}

/// `img` downsampled to at most [`THUMB_PX`] on its longer side (a smaller one kept at its
/// size), as JPEG.
fn thumbnail(path: &Path, img: &DynamicImage) -> Result<Served> {
    let small = if img.width().max(img.height()) > THUMB_PX {
        img.thumbnail(THUMB_PX, THUMB_PX).to_rgb8()
    } else {
        img.to_rgb8()
    };
    let mut out = Vec::new();
    let encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, THUMB_QUALITY);
    small
        .write_with_encoder(encoder)
        .map_err(|e| Error::format(path, format!("cannot encode its thumbnail: {e}")))?;
    Ok(Served {
        bytes: Bytes::from(out),
        mime: "image/jpeg",
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn served(n: usize) -> Served {
        Served {
            bytes: Bytes::from(vec![0u8; n]),
            mime: "image/png",
        }
    }

    fn encoded(img: &DynamicImage, format: ImageFormat) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, format).unwrap();
        out.into_inner()
    }

    #[test]
    fn thumbnails_are_downsampled_never_enlarged() {
        let p = Path::new("a.tif");
        let big = DynamicImage::ImageRgb8(image::RgbImage::from_fn(640, 480, |x, y| {
            image::Rgb([x as u8, y as u8, 7])
        }));
        let t = image::load_from_memory(&thumbnail(p, &big).unwrap().bytes).unwrap();
        assert_eq!((t.width(), t.height()), (THUMB_PX, THUMB_PX * 3 / 4));
        let small = big.crop_imm(0, 0, 100, 60);
        let t = image::load_from_memory(&thumbnail(p, &small).unwrap().bytes).unwrap();
        assert_eq!((t.width(), t.height()), (100, 60));
    }

    #[test]
    fn jpeg_and_png_go_as_they_are_and_tiff_as_png() {
        let p = Path::new("a.tif");
        let img = DynamicImage::ImageRgb8(image::RgbImage::from_fn(40, 30, |x, y| {
            image::Rgb([x as u8 * 5, y as u8 * 7, 200])
        }));
        for (format, mime) in [
            (ImageFormat::Jpeg, "image/jpeg"),
            (ImageFormat::Png, "image/png"),
        ] {
            let bytes = encoded(&img, format);
            let (s, transcoded) = browser_form(p, bytes.clone()).unwrap();
            assert_eq!((s.mime, transcoded), (mime, false));
            assert_eq!(&s.bytes[..], &bytes[..]);
        }
        let (s, transcoded) = browser_form(p, encoded(&img, ImageFormat::Tiff)).unwrap();
        assert_eq!((s.mime, transcoded), ("image/png", true));
        let back = image::load_from_memory_with_format(&s.bytes, ImageFormat::Png).unwrap();
        assert_eq!(back.to_rgb8(), img.to_rgb8());
        let e = browser_form(p, b"II*\0 not a tiff".to_vec())
            .unwrap_err()
            .to_string();
        assert!(e.contains("a.tif"), "{e}");
    }

    #[test]
    fn the_cache_keeps_to_its_bytes_and_drops_the_least_recently_used() {
        let mut c = Lru::new(100);
        c.put(1, served(40));
        c.put(2, served(40));
        assert!(c.get(1).is_some());
        c.put(3, served(40));
        assert!(c.get(2).is_none(), "the least recently used is dropped");
        assert!(c.get(1).is_some() && c.get(3).is_some());
        assert_eq!(c.used, 80);
        c.put(4, served(101));
        assert!(c.get(4).is_none(), "an entry over the cap is not kept");
        c.put(1, served(10));
        assert_eq!(c.used, 50);
    }
}
