//! GeoTIFF orthomosaics and DEMs, read with the pure-Rust `tiff` crate one tile or strip at
//! a time, because a survey's mosaic (40 000 × 40 000 px and more) must never be decoded
//! whole, and the site needs only its georeferencing, a downsampled overview and, from a
//! DEM, a height here and there.
//!
//! What is read, as GDAL reads it:
//! - the geotransform (GDAL's six numbers: x₀, x per column, x per row, y₀, y per column,
//!   y per row) from ModelTiepoint + ModelPixelScale or from ModelTransformation; with
//!   `GTRasterTypeGeoKey = PixelIsPoint` the origin moves half a pixel up and left, so the
//!   geotransform always addresses pixel corners (GDAL's default, `GTIFF_POINT_GEO_IGNORE`
//!   unset);
//! - the CRS from the GeoKey directory (tags 34735–34737): the EPSG code of a projected or
//!   geographic CRS, or a user-defined one with its citation;
//! - the nodata value from GDAL's `GDAL_NODATA` tag (42113).
//!
//! Chunky (pixel-interleaved) layouts are read, any band count, integer or float samples,
//! tiled or stripped, plain or BigTIFF, uncompressed, LZW, Deflate, PackBits or JPEG as
//! the `tiff` crate decodes them.

use crate::import::crs::{self, Crs};
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use tiff::decoder::{ChunkType, Decoder, DecodingResult, Limits};
use tiff::tags::Tag;

/// Pixels a side from which a raster is refused (2³¹).
pub const MAX_SIDE: u64 = 1 << 31;
/// The largest decoded tile or strip (256 MiB): a mosaic stored as one huge strip is refused
/// with the command that re-tiles it.
pub const MAX_CHUNK_BYTES: usize = 256 << 20;
/// The largest overview side.
pub const MAX_OVERVIEW_SIDE: u32 = 8192;

/// The raster's CRS, from its GeoKeys.
#[derive(Debug, Clone, PartialEq)]
pub enum RasterCrs {
    /// `ProjectedCSTypeGeoKey` (3072).
    Projected { epsg: u32 },
    /// `GeographicTypeGeoKey` (2048) with a geographic model.
    Geographic { epsg: u32 },
    /// A user-defined CRS (code 32767, or none given), with its citation.
    UserDefined { citation: String, projected: bool },
}

impl RasterCrs {
    pub fn epsg(&self) -> Option<u32> {
        match *self {
            RasterCrs::Projected { epsg } | RasterCrs::Geographic { epsg } => Some(epsg),
            RasterCrs::UserDefined { .. } => None,
        }
    }
}

/// What a GeoTIFF's header says.
#[derive(Debug, Clone, PartialEq)]
pub struct RasterInfo {
    pub width: u32,
    pub height: u32,
    pub bands: u16,
    /// GDAL's geotransform: x = g0 + col·g1 + row·g2, y = g3 + col·g4 + row·g5, for pixel
    /// corners (col, row).
    pub geotransform: [f64; 6],
    pub crs: RasterCrs,
    pub nodata: Option<f64>,
    /// Whether the file declared PixelIsPoint (already folded into `geotransform`).
    pub pixel_is_point: bool,
    pub tiled: bool,
    /// Tile size, or (width, rows per strip).
    pub chunk: (u32, u32),
    /// Whether the samples are YCbCr (JPEG-compressed mosaics usually are); they are
    /// converted to RGB as they are read.
    pub ycbcr: bool,
}

impl RasterInfo {
    /// The CRS as a convertible [`Crs`]: EPSG codes through [`Crs::from_epsg`], a
    /// user-defined projected CRS as a local metric frame.
    pub fn crs(&self) -> Result<Crs> {
        match &self.crs {
            RasterCrs::Projected { epsg } | RasterCrs::Geographic { epsg } => Crs::from_epsg(*epsg),
            RasterCrs::UserDefined {
                projected: true, ..
            } => Ok(Crs::Local),
            RasterCrs::UserDefined { citation, .. } => Err(Error::input(
                format!("user-defined CRS {citation:?}"),
                "not projected; give a raster in a projected or local metric CRS",
            )),
        }
    }

    /// CRS coordinates of a (fractional) pixel position.
    pub fn pixel_to_crs(&self, col: f64, row: f64) -> (f64, f64) {
        let g = &self.geotransform;
        (
            g[0] + col * g[1] + row * g[2],
            g[3] + col * g[4] + row * g[5],
        )
    }

    /// The (fractional) pixel position of CRS coordinates; None for a singular geotransform.
    pub fn crs_to_pixel(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let g = &self.geotransform;
        let det = g[1] * g[5] - g[2] * g[4];
        if det == 0.0 || !det.is_finite() {
            return None;
        }
        let (dx, dy) = (x - g[0], y - g[3]);
        Some(((g[5] * dx - g[2] * dy) / det, (g[1] * dy - g[4] * dx) / det))
    }
}

/// A downsampled overview: per pixel and band, the mean of the source pixels it covers
/// (nodata and NaN left out; NaN where none is left).
#[derive(Debug, Clone, PartialEq)]
pub struct Overview {
    pub width: u32,
    pub height: u32,
    pub bands: u16,
    /// Row-major, bands interleaved.
    pub values: Vec<f32>,
}

/// An open GeoTIFF.
pub struct GeoTiff {
    path: PathBuf,
    decoder: Decoder<BufReader<File>>,
    info: RasterInfo,
    /// Chunks decoded for windowed reads, most recent last, within [`CACHE_BYTES`].
    /// Decoded chunks: index, samples, row stride in pixels.
    cache: Vec<(u32, DecodingResult, u32)>,
}

/// The decoded chunks kept for windowed reads (64 MiB; always at least the last one).
pub const CACHE_BYTES: usize = 64 << 20;

impl std::fmt::Debug for GeoTiff {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GeoTiff")
            .field("path", &self.path)
            .field("info", &self.info)
            .finish()
    }
}

impl GeoTiff {
    /// Opens a GeoTIFF and reads its header; refuses a side of 2³¹ pixels or more and a
    /// raster without georeferencing.
    pub fn open(path: &Path) -> Result<GeoTiff> {
        crate::util::inputs::check_regular_file(path, "GeoTIFF", u64::MAX)?;
        let bad = |why: String| Error::format(path, why);
        let file = File::open(path).map_err(|e| Error::io("open", path, e))?;
        let mut limits = Limits::default();
        limits.decoding_buffer_size = MAX_CHUNK_BYTES;
        limits.intermediate_buffer_size = MAX_CHUNK_BYTES;
        limits.ifd_value_size = 64 << 20;
        let mut decoder = Decoder::new(BufReader::new(file))
            .map_err(|e| bad(format!("not a readable TIFF: {e}")))?
            .with_limits(limits);
        let (width, height) = decoder
            .dimensions()
            .map_err(|e| bad(format!("TIFF header: {e}")))?;
        if u64::from(width) >= MAX_SIDE
            || u64::from(height) >= MAX_SIDE
            || width == 0
            || height == 0
        {
            return Err(bad(format!(
                "header claims {width} × {height} pixels; a side must be 1 to 2^31 − 1"
            )));
        }
        let tag = |d: &mut Decoder<BufReader<File>>, t: Tag| {
            d.find_tag(t)
                .map_err(|e| bad(format!("tag {}: {e}", t.to_u16())))
        };
        let bands: u16 = match tag(&mut decoder, Tag::SamplesPerPixel)? {
            Some(v) => v
                .into_u16()
                .map_err(|e| bad(format!("SamplesPerPixel: {e}")))?,
            None => 1,
        };
        if bands == 0 {
            return Err(bad("SamplesPerPixel is 0".into()));
        }
        let planar = match tag(&mut decoder, Tag::PlanarConfiguration)? {
            Some(v) => v.into_u16().unwrap_or(1),
            None => 1,
        };
        if planar == 2 && bands > 1 {
            return Err(bad(format!(
                "{bands} bands stored band by band (PlanarConfiguration 2); convert with gdal_translate -co INTERLEAVE=PIXEL -co TILED=YES"
            )));
        }
        let f64s =
            |d: &mut Decoder<BufReader<File>>, t: Tag, name: &str| -> Result<Option<Vec<f64>>> {
                match tag(d, t)? {
                    None => Ok(None),
                    Some(v) => {
                        let v = v.into_f64_vec().map_err(|e| bad(format!("{name}: {e}")))?;
                        if v.iter().any(|x| !x.is_finite()) {
                            return Err(bad(format!("{name} holds a non-finite number")));
                        }
                        Ok(Some(v))
                    }
                }
            };
        let scale = f64s(&mut decoder, Tag::ModelPixelScaleTag, "ModelPixelScale")?;
        let tie = f64s(&mut decoder, Tag::ModelTiepointTag, "ModelTiepoint")?;
        let matrix = f64s(
            &mut decoder,
            Tag::ModelTransformationTag,
            "ModelTransformation",
        )?;
        let keys = match tag(&mut decoder, Tag::GeoKeyDirectoryTag)? {
            Some(v) => v
                .into_u16_vec()
                .map_err(|e| bad(format!("GeoKeyDirectory: {e}")))?,
            None => Vec::new(),
        };
        let doubles =
            f64s(&mut decoder, Tag::GeoDoubleParamsTag, "GeoDoubleParams")?.unwrap_or_default();
        let ascii = match tag(&mut decoder, Tag::GeoAsciiParamsTag)? {
            Some(v) => v.into_string().unwrap_or_default(),
            None => String::new(),
        };
        let nodata = match tag(&mut decoder, Tag::GdalNodata)? {
            Some(v) => {
                let s = v.into_string().unwrap_or_default();
                let s = s.trim_matches(|c: char| c == '\0' || c.is_whitespace());
                match s.to_ascii_lowercase().as_str() {
                    "nan" => Some(f64::NAN),
                    t => Some(
                        t.parse::<f64>()
                            .map_err(|_| bad(format!("GDAL_NODATA {s:?} is not a number")))?,
                    ),
                }
            }
            None => None,
        };
        let mut gt = if let Some(m) = matrix {
            if m.len() != 16 {
                return Err(bad(format!(
                    "ModelTransformation has {} numbers, want 16",
                    m.len()
                )));
            }
            [m[3], m[0], m[1], m[7], m[4], m[5]]
        } else {
            match (tie, scale) {
                (Some(t), Some(s)) if t.len() >= 6 && s.len() >= 2 => {
                    if t.len() > 6 {
                        return Err(bad(format!(
                            "{} tiepoints (ground control points) and no single geotransform; warp it first: gdalwarp -r bilinear {} out.tif",
                            t.len() / 6,
                            path.display()
                        )));
                    }
                    if s[0] <= 0.0 || s[1] <= 0.0 {
                        return Err(bad(format!("ModelPixelScale {:?}: want positive scales", &s[..2])));
                    }
                    [t[3] - t[0] * s[0], s[0], 0.0, t[4] + t[1] * s[1], 0.0, -s[1]]
                }
                _ => {
                    return Err(bad(
                        "no georeferencing (neither ModelTiepoint + ModelPixelScale nor ModelTransformation)".into(),
                    ))
                }
            }
        };
        if gt[1] * gt[5] - gt[2] * gt[4] == 0.0 {
            return Err(bad(format!("geotransform {gt:?} is singular")));
        }
        let geokeys = parse_geokeys(&keys, &doubles, &ascii)
            .map_err(|why| bad(format!("GeoKeyDirectory: {why}")))?;
        let pixel_is_point = matches!(geokeys.get(&1025), Some(GeoValue::Short(2)));

        if pixel_is_point {
            gt[0] -= 0.5 * gt[1] + 0.5 * gt[2];
            gt[3] -= 0.5 * gt[4] + 0.5 * gt[5];
        }
        let crs = raster_crs(&geokeys).map_err(|why| bad(format!("GeoKeyDirectory: {why}")))?;
        let photometric = match tag(&mut decoder, Tag::PhotometricInterpretation)? {
            Some(v) => v.into_u16().unwrap_or(1),
            None => 1,
        };
        let ycbcr = photometric == 6;
        if ycbcr && bands < 3 {
            return Err(bad(format!("YCbCr with {bands} bands, want 3 or more")));
        }
        let tiled = decoder.get_chunk_type() == ChunkType::Tile;
        let chunk = decoder.chunk_dimensions();
        let info = RasterInfo {
            width,
            height,
            bands,
            geotransform: gt,
            crs,
            nodata,
            pixel_is_point,
            tiled,
            chunk,
            ycbcr,
        };
        Ok(GeoTiff {
            path: path.to_path_buf(),
            decoder,
            info,
            cache: Vec::new(),
        })
    }

    /// Opens an orthomosaic: as [`GeoTiff::open`], and refuses one in geographic degrees
    /// with the `gdalwarp` command that reprojects it to its UTM zone, or one in a CRS this
    /// importer cannot convert.
    pub fn open_mosaic(path: &Path) -> Result<GeoTiff> {
        let t = GeoTiff::open(path)?;
        if let RasterCrs::Geographic { epsg } = t.info.crs {
            let (lon, lat) = t
                .info
                .pixel_to_crs(t.info.width as f64 / 2.0, t.info.height as f64 / 2.0);
            let utm = crs::utm_epsg_for(lon, lat);
            let stem = path
                .file_stem()
                .map(|s| s.to_string_lossy())
                .unwrap_or_default();
            return Err(Error::format(
                path,
                format!(
                    "the mosaic is in geographic degrees (EPSG:{epsg}); reproject it to its UTM zone first: gdalwarp -t_srs EPSG:{utm} -r bilinear {} {stem}-utm.tif",
                    path.display()
                ),
            ));
        }
        let c = t
            .info
            .crs()
            .map_err(|e| Error::format(path, e.to_string()))?;
        if !c.is_planar_metric() {
            return Err(Error::format(
                path,
                format!("CRS {c:?} is not planar metres"),
            ));
        }
        Ok(t)
    }

    pub fn info(&self) -> &RasterInfo {
        &self.info
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn chunks_across(&self) -> u32 {
        if self.info.tiled {
            self.info.width.div_ceil(self.info.chunk.0)
        } else {
            1
        }
    }

    fn chunk_count(&self) -> u32 {
        self.chunks_across() * self.info.height.div_ceil(self.info.chunk.1)
    }

    /// The chunk's top-left pixel.
    fn chunk_origin(&self, index: u32) -> (u32, u32) {
        let across = self.chunks_across();
        (
            (index % across) * self.info.chunk.0,
            (index / across) * self.info.chunk.1,
        )
    }

    /// The row stride, in pixels, a partial 8-bit chunk is decoded at: a tile's full width
    /// (also for the partial tiles at the right edge), a strip's data width.
    fn stride(&self, index: u32) -> u32 {
        if self.info.tiled {
            self.info.chunk.0
        } else {
            self.decoder.chunk_data_dimensions(index).0
        }
    }

    /// Decodes a chunk: its row stride ([`Self::stride`]), its rows, its samples.
    fn decode(&mut self, index: u32) -> Result<(u32, u32, DecodingResult)> {
        let (w, h) = self.decoder.chunk_data_dimensions(index);
        let stride = self.stride(index);
        // A partial tile is read whole-width: the tiff crate's row-by-row read of one stops
        // short on LZW tiles whose codes expand far (flat areas, a mosaic's nodata border),
        // with "no lzw end code found".
        let bits = self
            .decoder
            .colortype()
            .map(|c| c.bit_depth() as usize)
            .unwrap_or(8);
        // Only 8-bit chunks go through the byte buffer; wider samples keep their type.
        let stride = if bits == 8 { stride } else { w };
        let read = if stride == w {
            self.decoder.read_chunk(index)
        } else {
            let row_bytes = stride as usize * self.info.bands as usize;
            let mut data = DecodingResult::U8(Vec::new());
            self.decoder
                .read_chunk_to_buffer(&mut data, index, row_bytes)
                .map(|()| data)
        };
        let data = read.map_err(|e| {
            let hint = if self.info.tiled {
                String::new()
            } else {
                " (re-tile it: gdal_translate -co TILED=YES -co COMPRESS=LZW in.tif out.tif)".into()
            };
            Error::format(
                &self.path,
                format!(
                    "{} {index} ({w} × {h} px): {e}{hint}",
                    if self.info.tiled { "tile" } else { "strip" }
                ),
            )
        })?;
        let want = stride as usize * h as usize * self.info.bands as usize;
        if result_len(&data) < want {
            return Err(Error::format(
                &self.path,
                format!(
                    "chunk {index} decoded to {} samples, want {want}",
                    result_len(&data)
                ),
            ));
        }
        let mut data = data;
        if self.info.ycbcr {
            ycbcr_to_rgb(&mut data, self.info.bands as usize)
                .map_err(|why| Error::format(&self.path, format!("chunk {index}: {why}")))?;
        }
        Ok((stride, h, data))
    }

    /// A downsampled overview whose longer side is at most `max_side` (1 to
    /// [`MAX_OVERVIEW_SIDE`]) pixels, each the box mean of the source pixels that fall in it,
    /// computed one tile or strip at a time: memory is the overview plus one chunk.
    pub fn overview(&mut self, max_side: u32) -> Result<Overview> {
        if !(1..=MAX_OVERVIEW_SIDE).contains(&max_side) {
            return Err(Error::config(
                "overview side",
                max_side,
                format!("want 1 to {MAX_OVERVIEW_SIDE}"),
            ));
        }
        let (w, h) = (self.info.width as u64, self.info.height as u64);
        let long = w.max(h);
        let (ow, oh) = if long <= max_side as u64 {
            (w, h)
        } else {
            (
                ((w * max_side as u64 + long / 2) / long).max(1),
                ((h * max_side as u64 + long / 2) / long).max(1),
            )
        };
        let bands = self.info.bands as usize;
        let n = (ow * oh) as usize * bands;
        let mut sums = vec![0f64; n];
        let mut counts = vec![0u32; n];
        let nodata = self.info.nodata;
        // Output column of each source column, computed once.
        let col_map: Vec<u32> = (0..w).map(|x| (x * ow / w) as u32).collect();
        for index in 0..self.chunk_count() {
            let (x0, y0) = self.chunk_origin(index);
            let (cw, ch, data) = self.decode(index)?;
            for r in 0..ch as usize {
                let y = y0 as u64 + r as u64;
                if y >= h {
                    break;
                }
                let oy = (y * oh / h) as usize;
                for c in 0..cw as usize {
                    let x = x0 as usize + c;
                    if x as u64 >= w {
                        break;
                    }
                    let o = (oy * ow as usize + col_map[x] as usize) * bands;
                    let s = (r * cw as usize + c) * bands;
                    for b in 0..bands {
                        let v = sample(&data, s + b);
                        if v.is_nan() || nodata == Some(v) {
                            continue;
                        }
                        sums[o + b] += v;
                        counts[o + b] += 1;
                    }
                }
            }
        }
        let values = sums
            .iter()
            .zip(&counts)
            .map(|(s, &c)| {
                if c == 0 {
                    f32::NAN
                } else {
                    (s / c as f64) as f32
                }
            })
            .collect();
        Ok(Overview {
            width: ow as u32,
            height: oh as u32,
            bands: self.info.bands,
            values,
        })
    }

    /// One band's value at a pixel; None outside the raster, for nodata and NaN. Reads only
    /// the tile or strip that holds it; the chunks read last are kept, up to [`CACHE_BYTES`].
    pub fn value_at_pixel(&mut self, col: u32, row: u32, band: u16) -> Result<Option<f64>> {
        if col >= self.info.width || row >= self.info.height || band >= self.info.bands {
            return Ok(None);
        }
        let (tw, th) = self.info.chunk;
        let index = if self.info.tiled {
            (row / th) * self.chunks_across() + col / tw
        } else {
            row / th
        };
        match self.cache.iter().position(|c| c.0 == index) {
            Some(at) => {
                let hit = self.cache.remove(at);
                self.cache.push(hit);
            }
            None => {
                let (stride, _, data) = self.decode(index)?;
                let bytes = result_bytes;
                let mut total =
                    bytes(&data) + self.cache.iter().map(|c| bytes(&c.1)).sum::<usize>();
                while total > CACHE_BYTES && !self.cache.is_empty() {
                    total -= bytes(&self.cache.remove(0).1);
                }
                self.cache.push((index, data, stride));
            }
        }
        let (x0, y0) = self.chunk_origin(index);
        let data = &self.cache.last().expect("pushed above");
        let (cw, data) = (data.2, &data.1);
        let i =
            (((row - y0) * cw + (col - x0)) as usize) * self.info.bands as usize + band as usize;
        let v = sample(data, i);
        Ok(if v.is_nan() || self.info.nodata == Some(v) {
            None
        } else {
            Some(v)
        })
    }

    /// The first band's value at CRS coordinates (x, y): the pixel that contains the point,
    /// as `gdallocationinfo -geoloc` reads it; None outside, for nodata and NaN.
    pub fn height_at(&mut self, x: f64, y: f64) -> Result<Option<f64>> {
        let Some((c, r)) = self.info.crs_to_pixel(x, y) else {
            return Ok(None);
        };
        if !(c >= 0.0 && r >= 0.0 && c < self.info.width as f64 && r < self.info.height as f64) {
            return Ok(None);
        }
        self.value_at_pixel(c.floor() as u32, r.floor() as u32, 0)
    }
}

/// JPEG's full-range YCbCr (JFIF, as libjpeg converts it for GDAL) to RGB, in place, on
/// 8-bit samples; the `tiff` crate hands JPEG tiles over unconverted.
fn ycbcr_to_rgb(d: &mut DecodingResult, bands: usize) -> std::result::Result<(), String> {
    let DecodingResult::U8(v) = d else {
        return Err("YCbCr samples deeper than 8 bits are not supported".into());
    };
    for px in v.chunks_exact_mut(bands) {
        let (y, cb, cr) = (px[0] as f32, px[1] as f32 - 128.0, px[2] as f32 - 128.0);
        let q = |x: f32| x.round().clamp(0.0, 255.0) as u8;
        px[0] = q(y + 1.402 * cr);
        px[1] = q(y - 0.344_136 * cb - 0.714_136 * cr);
        px[2] = q(y + 1.772 * cb);
    }
    Ok(())
}

fn result_bytes(d: &DecodingResult) -> usize {
    let each = match d {
        DecodingResult::U8(_) | DecodingResult::I8(_) => 1,
        DecodingResult::U16(_) | DecodingResult::I16(_) | DecodingResult::F16(_) => 2,
        DecodingResult::U32(_) | DecodingResult::I32(_) | DecodingResult::F32(_) => 4,
        DecodingResult::U64(_) | DecodingResult::I64(_) | DecodingResult::F64(_) => 8,
    };
    result_len(d) * each
}

fn result_len(d: &DecodingResult) -> usize {
    match d {
        DecodingResult::U8(v) => v.len(),
        DecodingResult::U16(v) => v.len(),
        DecodingResult::U32(v) => v.len(),
        DecodingResult::U64(v) => v.len(),
        DecodingResult::F16(v) => v.len(),
        DecodingResult::F32(v) => v.len(),
        DecodingResult::F64(v) => v.len(),
        DecodingResult::I8(v) => v.len(),
        DecodingResult::I16(v) => v.len(),
        DecodingResult::I32(v) => v.len(),
        DecodingResult::I64(v) => v.len(),
    }
}

fn sample(d: &DecodingResult, i: usize) -> f64 {
    match d {
        DecodingResult::U8(v) => v[i] as f64,
        DecodingResult::U16(v) => v[i] as f64,
        DecodingResult::U32(v) => v[i] as f64,
        DecodingResult::U64(v) => v[i] as f64,
        DecodingResult::F16(v) => f64::from(v[i]),
        DecodingResult::F32(v) => v[i] as f64,
        DecodingResult::F64(v) => v[i],
        DecodingResult::I8(v) => v[i] as f64,
        DecodingResult::I16(v) => v[i] as f64,
        DecodingResult::I32(v) => v[i] as f64,
        DecodingResult::I64(v) => v[i] as f64,
    }
}

#[derive(Debug, Clone, PartialEq)]
enum GeoValue {
    Short(u16),
    Doubles(Vec<f64>),
    Ascii(String),
}

/// The GeoKey directory: a header (version, revision, minor, count) and count entries of
/// (key, location, count, value-or-offset); location 0 keeps the value inline, 34736 and
/// 34737 point into the double and ASCII parameters.
fn parse_geokeys(
    keys: &[u16],
    doubles: &[f64],
    ascii: &str,
) -> std::result::Result<BTreeMap<u16, GeoValue>, String> {
    let mut out = BTreeMap::new();
    if keys.is_empty() {
        return Ok(out);
    }
    if keys.len() < 4 {
        return Err(format!("{} numbers, want at least 4", keys.len()));
    }
    let count = keys[3] as usize;
    if keys.len() < 4 + 4 * count {
        return Err(format!(
            "declares {count} keys in {} numbers, want {}",
            keys.len(),
            4 + 4 * count
        ));
    }
    for e in keys[4..4 + 4 * count].chunks_exact(4) {
        let (key, loc, n, v) = (e[0], e[1], e[2] as usize, e[3] as usize);
        let value = match loc {
            0 => GeoValue::Short(e[3]),
            34736 => GeoValue::Doubles(
                doubles
                    .get(v..v + n)
                    .ok_or_else(|| format!("key {key}: doubles {v}..{} out of range", v + n))?
                    .to_vec(),
            ),
            34737 => {
                let s = ascii
                    .get(v..(v + n).min(ascii.len()))
                    .ok_or_else(|| format!("key {key}: ASCII {v}..{} out of range", v + n))?;
                GeoValue::Ascii(s.trim_end_matches(['|', '\0']).to_string())
            }
            other => return Err(format!("key {key}: unknown location {other}")),
        };
        out.insert(key, value);
    }
    Ok(out)
}

const USER_DEFINED: u16 = 32767;

fn raster_crs(keys: &BTreeMap<u16, GeoValue>) -> std::result::Result<RasterCrs, String> {
    let short = |k: u16| match keys.get(&k) {
        Some(GeoValue::Short(v)) => Some(*v),
        _ => None,
    };
    let text = |k: u16| match keys.get(&k) {
        Some(GeoValue::Ascii(s)) => Some(s.clone()),
        _ => None,
    };
    let citation = text(3073)
        .or_else(|| text(1026))
        .or_else(|| text(2049))
        .unwrap_or_default();
    let model = short(1024);
    if let Some(units) = short(3076) {
        if units != 9001 && units != USER_DEFINED {
            return Err(format!(
                "ProjLinearUnitsGeoKey {units}: want metres (9001); reproject with gdalwarp -t_srs to a metric CRS"
            ));
        }
    }
    match (model, short(3072), short(2048)) {
        (_, Some(p), _) if p != USER_DEFINED && p != 0 => {
            Ok(RasterCrs::Projected { epsg: p as u32 })
        }
        (Some(2), _, Some(g)) if g != USER_DEFINED && g != 0 => {
            Ok(RasterCrs::Geographic { epsg: g as u32 })
        }
        (Some(1), _, _) => Ok(RasterCrs::UserDefined {
            citation,
            projected: true,
        }),
        (Some(2), _, _) => Ok(RasterCrs::UserDefined {
            citation,
            projected: false,
        }),
        (Some(3), _, _) => Err("a geocentric model (GTModelTypeGeoKey 3) is not a map".into()),
        // No model or a user-defined one (GDAL writes LOCAL_CS so): a local frame.
        (None, _, _) if keys.is_empty() => Err("no GeoKeys: the CRS is unknown".into()),
        _ => Ok(RasterCrs::UserDefined {
            citation,
            projected: true,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geokeys_with_inline_double_and_ascii_values() {
        let keys = [
            1, 1, 0, 4, 1024, 0, 1, 1, 1025, 0, 1, 2, 3072, 0, 1, 32610, 1026, 34737, 6, 0,
        ];
        let map = parse_geokeys(&keys, &[], "UTM10|").unwrap();
        assert_eq!(map[&1025], GeoValue::Short(2));
        assert_eq!(map[&1026], GeoValue::Ascii("UTM10".into()));
        assert_eq!(
            raster_crs(&map).unwrap(),
            RasterCrs::Projected { epsg: 32610 }
        );
        let e = parse_geokeys(&[1, 1, 0, 3, 1024, 0, 1, 1], &[], "").unwrap_err();
        assert!(e.starts_with("declares 3 keys"), "{e}");
        let e = parse_geokeys(&[1, 1, 0, 1, 2057, 34736, 1, 5], &[1.0], "").unwrap_err();
        assert!(e.contains("out of range"), "{e}");
        let geo = parse_geokeys(&[1, 1, 0, 2, 1024, 0, 1, 2, 2048, 0, 1, 4326], &[], "").unwrap();
        assert_eq!(
            raster_crs(&geo).unwrap(),
            RasterCrs::Geographic { epsg: 4326 }
        );
        let feet = parse_geokeys(&[1, 1, 0, 2, 1024, 0, 1, 1, 3076, 0, 1, 9002], &[], "").unwrap();
        assert!(raster_crs(&feet).unwrap_err().contains("want metres"));
    }
}
