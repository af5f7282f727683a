//! The GeoTIFF reader against GDAL: files written by GDAL's Python bindings (tiled and
//! stripped, LZW and Deflate, BigTIFF, PixelIsPoint, a rotated geotransform, a local CRS),
//! read back here and compared with `gdalinfo -json`, `gdallocationinfo` and GDAL's own
//! average resampling.

use super::gdal;
use reefscout::import::geotiff::{GeoTiff, RasterCrs};
use std::path::{Path, PathBuf};

/// Writes the test rasters into `dir`; each gets a `.ovr.f32` beside it with GDAL's box
/// average at a third of its size where the factor is whole (`ReadAsArray` with average
/// resampling, nodata left out by masking).
const MAKE: &str = r#"
import sys, numpy as np
from osgeo import gdal, osr
gdal.UseExceptions()
d = sys.argv[1]
def srs(code):
    s = osr.SpatialReference(); s.ImportFromEPSG(code); return s.ExportToWkt()
def make(name, w, h, bands, dtype, gt, proj, opts, nodata=None, point=False, holes=False):
    ds = gdal.GetDriverByName('GTiff').Create(d + '/' + name, w, h, bands, dtype, opts)
    if gt: ds.SetGeoTransform(gt)
    if proj: ds.SetProjection(proj)
    if point: ds.SetMetadataItem('AREA_OR_POINT', 'Point')
    yy, xx = np.mgrid[0:h, 0:w]
    for b in range(bands):
        a = ((xx * 7 + yy * 13 + b * 50) % 251).astype(np.float64)
        if dtype in (gdal.GDT_Float32, gdal.GDT_Float64):
            a = -20.0 + 0.01 * xx - 0.02 * yy + 0.001 * (xx * yy % 97)
        if holes:
            a[(xx // 5 + yy // 3) % 11 == 0] = nodata
        band = ds.GetRasterBand(b + 1)
        if nodata is not None: band.SetNoDataValue(nodata)
        band.WriteArray(a)
    ds = None
    if w % 3 == 0 and h % 3 == 0:
        ds = gdal.Open(d + '/' + name)
        out = []
        for b in range(bands):
            a = ds.GetRasterBand(b + 1).ReadAsArray().astype(np.float64)
            if nodata is not None: a[a == nodata] = np.nan
            blocks = a.reshape(h // 3, 3, w // 3, 3)
            out.append(np.nanmean(blocks, axis=(1, 3)))
        np.stack(out, axis=-1).astype('<f4').tofile(d + '/' + name + '.ovr.f32')
        if nodata is None and 'COMPRESS=JPEG' not in opts:
            # GDAL's own average resampling agrees with the block mean (it rounds averages
            # of integer samples, hence half a unit).
            g = ds.ReadAsArray(buf_xsize=w // 3, buf_ysize=h // 3, buf_type=gdal.GDT_Float64, resample_alg=gdal.GRIORA_Average)
            g = g.reshape(bands, h // 3, w // 3).astype(np.float64)
            assert np.allclose(np.moveaxis(g, 0, -1), np.stack(out, axis=-1), atol=0.5 + 1e-9), name
B, F, U16, I16 = gdal.GDT_Byte, gdal.GDT_Float32, gdal.GDT_UInt16, gdal.GDT_Int16
make('tiled-lzw.tif', 300, 210, 3, B, [500000.5, 0.05, 0, 8200000.25, 0, -0.05], srs(32755),
     ['TILED=YES', 'BLOCKXSIZE=64', 'BLOCKYSIZE=32', 'COMPRESS=LZW'])
make('strip-deflate-dem.tif', 303, 201, 1, F, [722000, 0.5, 0, 4366000, 0, -0.5], srs(32610),
     ['COMPRESS=DEFLATE', 'BLOCKYSIZE=7', 'PREDICTOR=3'], nodata=-9999, holes=True)
make('bigtiff.tif', 129, 96, 2, U16, [300000, 2, 0, 6000000, 0, -2], srs(32756),
     ['BIGTIFF=YES', 'TILED=YES', 'BLOCKXSIZE=32', 'BLOCKYSIZE=32', 'COMPRESS=DEFLATE'])
make('point.tif', 60, 45, 1, I16, [650000, 1.5, 0, 4400000, 0, -1.5], srs(32610), [], point=True)
make('rotated.tif', 30, 24, 1, B, [650000, 0.8, 0.6, 4400000, 0.6, -0.8], srs(32633), ['TILED=YES', 'BLOCKXSIZE=16', 'BLOCKYSIZE=16'])
make('local.tif', 33, 27, 1, B, [10, 0.25, 0, 50, 0, -0.25], 'LOCAL_CS["site",UNIT["metre",1]]', ['COMPRESS=LZW'])
make('geographic.tif', 40, 30, 3, B, [-120.42, 1e-6, 0, 39.412, 0, -1e-6], srs(4326), ['COMPRESS=LZW'])
make('jpeg-ycbcr.tif', 300, 210, 3, B, [500000, 0.05, 0, 8200000, 0, -0.05], srs(32755),
     ['TILED=YES', 'BLOCKXSIZE=64', 'BLOCKYSIZE=64', 'COMPRESS=JPEG', 'PHOTOMETRIC=YCBCR', 'JPEG_QUALITY=95'])
make('nogeo.tif', 8, 8, 1, B, None, None, [])
make('nocrs.tif', 8, 8, 1, B, [0, 1, 0, 0, 0, 1], None, [])
"#;

fn rasters() -> Option<(tempfile::TempDir, PathBuf)> {
    if !gdal::have(&["gdalinfo", "gdallocationinfo"], true) {
        return None;
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().to_path_buf();
    gdal::python(MAKE, &[&p]);
    Some((dir, p))
}

fn gdalinfo(path: &Path) -> serde_json::Value {
    let out = gdal::run("gdalinfo", &["-json", path.to_str().unwrap()], "");
    serde_json::from_str(&out).unwrap()
}

/// The outermost EPSG code of gdalinfo's WKT2 (its last `ID["EPSG",n]`).
fn epsg_of(info: &serde_json::Value) -> Option<u32> {
    let wkt = info["coordinateSystem"]["wkt"].as_str()?;
    let at = wkt.rfind("ID[\"EPSG\",")?;
    let rest = &wkt[at + 10..];
    let end = rest.find(']')?;
    // Only the CRS's own ID closes the whole text; a unit's or datum's is nested deeper.
    if rest[end..].trim() != "]]" {
        return None;
    }
    rest[..end].parse().ok()
}

#[test]
fn header_georeferencing_and_crs_match_gdalinfo() {
    let Some((_keep, dir)) = rasters() else {
        return;
    };
    for name in [
        "tiled-lzw.tif",
        "strip-deflate-dem.tif",
        "bigtiff.tif",
        "point.tif",
        "rotated.tif",
        "local.tif",
        "jpeg-ycbcr.tif",
        "geographic.tif",
    ] {
        let path = dir.join(name);
        let theirs = gdalinfo(&path);
        let t = GeoTiff::open(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
        let info = t.info();
        let size: Vec<u64> = serde_json::from_value(theirs["size"].clone()).unwrap();
        assert_eq!(vec![info.width as u64, info.height as u64], size, "{name}");
        assert_eq!(
            info.bands as usize,
            theirs["bands"].as_array().unwrap().len(),
            "{name}"
        );
        let gt: Vec<f64> = serde_json::from_value(theirs["geoTransform"].clone()).unwrap();
        for (a, b) in info.geotransform.iter().zip(&gt) {
            assert!(
                (a - b).abs() <= 1e-9 * b.abs().max(1.0),
                "{name}: {:?} vs {gt:?}",
                info.geotransform
            );
        }
        let nodata = theirs["bands"][0]["noDataValue"].as_f64();
        assert_eq!(info.nodata, nodata, "{name}");
        match (&info.crs, epsg_of(&theirs)) {
            (RasterCrs::Projected { epsg } | RasterCrs::Geographic { epsg }, Some(code)) => {
                assert_eq!(*epsg, code, "{name}")
            }
            (
                RasterCrs::UserDefined {
                    projected: true, ..
                },
                None,
            ) => {
                assert_eq!(name, "local.tif")
            }
            (mine, code) => panic!("{name}: {mine:?} vs gdalinfo's EPSG {code:?}"),
        }
        assert_eq!(info.pixel_is_point, name == "point.tif", "{name}");
    }
    // The PixelIsPoint file keeps the corner geotransform GDAL was given.
    let t = GeoTiff::open(&dir.join("point.tif")).unwrap();
    assert_eq!(
        t.info().geotransform,
        [650000.0, 1.5, 0.0, 4400000.0, 0.0, -1.5]
    );
}

#[test]
fn dem_values_match_gdallocationinfo_and_nodata_is_none() {
    let Some((_keep, dir)) = rasters() else {
        return;
    };
    for (name, gt) in [
        (
            "strip-deflate-dem.tif",
            [722000.0, 0.5, 0.0, 4366000.0, 0.0, -0.5],
        ),
        ("point.tif", [650000.0, 1.5, 0.0, 4400000.0, 0.0, -1.5]),
        ("bigtiff.tif", [300000.0, 2.0, 0.0, 6000000.0, 0.0, -2.0]),
        ("rotated.tif", [650000.0, 0.8, 0.6, 4400000.0, 0.6, -0.8]),
    ] {
        let path = dir.join(name);
        let mut t = GeoTiff::open(&path).unwrap();
        let (w, h) = (t.info().width as f64, t.info().height as f64);
        // Points inside (never on a pixel edge) and some outside, in a scattered order so
        // the chunk cache is exercised both ways.
        let mut pts = Vec::new();
        for k in 0..400u32 {
            let c = ((k * 37) % 1000) as f64 / 1000.0 * (w + 4.0) - 2.0 + 0.013;
            let r = ((k * 91) % 997) as f64 / 997.0 * (h + 4.0) - 2.0 + 0.029;
            pts.push((gt[0] + c * gt[1] + r * gt[2], gt[3] + c * gt[4] + r * gt[5]));
        }
        let input: String = pts
            .iter()
            .map(|(x, y)| format!("{x:.6} {y:.6}\n"))
            .collect();
        let out = gdal::run(
            "gdallocationinfo",
            &["-valonly", "-b", "1", "-geoloc", path.to_str().unwrap()],
            &input,
        );
        let theirs: Vec<&str> = out.lines().collect();
        assert_eq!(theirs.len(), pts.len(), "{name}");
        let (mut inside, mut holes) = (0, 0);
        for ((x, y), s) in pts.iter().zip(&theirs) {
            let x = format!("{x:.6}").parse::<f64>().unwrap();
            let y = format!("{y:.6}").parse::<f64>().unwrap();
            let mine = t.height_at(x, y).unwrap();
            let want = match s.trim() {
                "" => None,
                v => {
                    inside += 1;
                    let v: f64 = v.parse().unwrap();
                    if t.info().nodata == Some(v) {
                        holes += 1;
                        None
                    } else {
                        Some(v)
                    }
                }
            };
            // gdallocationinfo prints 15 significant digits.
            match (mine, want) {
                (Some(a), Some(b)) => {
                    assert!(
                        (a - b).abs() <= 1e-13 * b.abs().max(1.0),
                        "{name} at ({x}, {y}): {a} vs {b}"
                    )
                }
                _ => assert_eq!(mine, want, "{name} at ({x}, {y})"),
            }
        }
        assert!(inside > 300, "{name}: {inside}");
        if name.starts_with("strip") {
            assert!(holes > 10, "{holes} nodata pixels hit");
        }
    }
}

#[test]
fn overview_is_the_box_mean_and_reads_every_layout() {
    let Some((_keep, dir)) = rasters() else {
        return;
    };
    for (name, side) in [
        ("tiled-lzw.tif", 100),
        ("strip-deflate-dem.tif", 101),
        ("bigtiff.tif", 43),
    ] {
        let path = dir.join(name);
        let mut t = GeoTiff::open(&path).unwrap();
        let ov = t.overview(side).unwrap();
        let (w, h) = (t.info().width, t.info().height);
        assert_eq!((ov.width, ov.height), (w / 3, h / 3), "{name}");
        let bytes = std::fs::read(dir.join(format!("{name}.ovr.f32"))).unwrap();
        let want: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        assert_eq!(want.len(), ov.values.len(), "{name}");
        for (i, (a, b)) in ov.values.iter().zip(&want).enumerate() {
            assert!(
                (a.is_nan() && b.is_nan()) || (a - b).abs() <= 1e-4 * b.abs().max(1.0),
                "{name} value {i}: {a} vs {b}"
            );
        }
    }
    // JPEG in YCbCr, decoded by another JPEG decoder than GDAL's libjpeg: the box means
    // agree to within a grey level or two (rounding in the colour conversion and chroma
    // upsampling), not exactly.
    let path = dir.join("jpeg-ycbcr.tif");
    let mut t = GeoTiff::open(&path).unwrap();
    let ov = t.overview(100).unwrap();
    let bytes = std::fs::read(dir.join("jpeg-ycbcr.tif.ovr.f32")).unwrap();
    let want: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    assert_eq!(want.len(), ov.values.len());
    let worst = ov
        .values
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    eprintln!("JPEG YCbCr overview: worst difference from GDAL's decode {worst:.3} grey levels");
    assert!(worst < 2.5, "{worst}");
    // A raster smaller than the side comes back whole.
    let mut t = GeoTiff::open(&dir.join("local.tif")).unwrap();
    let ov = t.overview(1000).unwrap();
    assert_eq!((ov.width, ov.height), (33, 27));
    assert_eq!(
        ov.values[1] as f64,
        t.value_at_pixel(1, 0, 0).unwrap().unwrap()
    );
}

#[test]
fn refusals_are_one_line_naming_the_file() {
    let Some((_keep, dir)) = rasters() else {
        return;
    };
    let geo = dir.join("geographic.tif");
    let e = GeoTiff::open_mosaic(&geo).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!(
            "{}: the mosaic is in geographic degrees (EPSG:4326)",
            geo.display()
        )),
        "{e}"
    );
    assert!(
        e.contains(&format!(
            "gdalwarp -t_srs EPSG:32610 -r bilinear {}",
            geo.display()
        )),
        "{e}"
    );
    let nogeo = dir.join("nogeo.tif");
    let e = GeoTiff::open(&nogeo).unwrap_err().to_string();
    assert_eq!(
        e,
        format!("{}: no georeferencing (neither ModelTiepoint + ModelPixelScale nor ModelTransformation)", nogeo.display())
    );
    let nocrs = dir.join("nocrs.tif");
    let e = GeoTiff::open(&nocrs).unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "{}: GeoKeyDirectory: no GeoKeys: the CRS is unknown",
            nocrs.display()
        )
    );
    assert!(GeoTiff::open_mosaic(&dir.join("tiled-lzw.tif")).is_ok());
    assert!(GeoTiff::open_mosaic(&dir.join("local.tif")).is_ok());
    assert!(!e.contains('\n'));
}

/// A hand-made little-endian TIFF whose header claims 2³¹ × 1 pixels: refused from the
/// header, before any pixel is read. Needs no GDAL.
#[test]
fn a_header_claiming_two_to_the_31_pixels_a_side_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("huge.tif");
    let entries: [(u16, u16, u32, u32); 8] = [
        (256, 4, 1, 1 << 31), // ImageWidth, LONG
        (257, 4, 1, 1),       // ImageLength
        (258, 3, 1, 8),       // BitsPerSample
        (259, 3, 1, 1),       // Compression: none
        (262, 3, 1, 1),       // Photometric: black is zero
        (273, 4, 1, 8),       // StripOffsets
        (278, 4, 1, 1),       // RowsPerStrip
        (279, 4, 1, 1 << 31), // StripByteCounts
    ];
    let mut b = vec![b'I', b'I', 42, 0];
    b.extend(8u32.to_le_bytes());
    b.extend((entries.len() as u16).to_le_bytes());
    for (tag, ty, n, v) in entries {
        b.extend(tag.to_le_bytes());
        b.extend(ty.to_le_bytes());
        b.extend(n.to_le_bytes());
        if ty == 3 {
            b.extend((v as u16).to_le_bytes());
            b.extend([0, 0]);
        } else {
            b.extend(v.to_le_bytes());
        }
    }
    b.extend(0u32.to_le_bytes());
    std::fs::write(&path, &b).unwrap();
    let e = GeoTiff::open(&path).unwrap_err().to_string();
    assert!(e.starts_with(&path.display().to_string()), "{e}");
    assert!(e.contains("2147483648 × 1"), "{e}");
    assert!(!e.contains('\n'));
}
