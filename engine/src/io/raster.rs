//! Raster reading and GeoTIFF writing through GDAL.

use std::path::Path;

use gdal::raster::{Buffer, RasterCreationOptions};
use gdal::spatial_ref::SpatialRef;
use gdal::{Dataset, DriverManager, Metadata};

use crate::{Error, Result};

/// GDAL's affine geotransform: `x = gt[0] + col·gt[1] + row·gt[2]`,
/// `y = gt[3] + col·gt[4] + row·gt[5]`, with (col, row) continuous pixel
/// coordinates of the top-left corner convention (pixel-is-area).
pub type GeoTransform = [f64; 6];

/// A raster read into memory: every band as f32, row-major.
#[derive(Clone, Debug)]
pub struct Raster {
    pub width: usize,
    pub height: usize,
    pub bands: Vec<Vec<f32>>,
    pub geotransform: GeoTransform,
    /// Nodata value of band 1, if any.
    pub nodata: Option<f64>,
    /// The CRS as WKT ("" when the file has none).
    pub crs_wkt: String,
}

pub(crate) fn gdal_err(path: &Path, e: gdal::errors::GdalError) -> Error {
    Error::Gdal {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Open `path` with GDAL: a missing file is an I/O "not found" naming it
/// (GDAL's own message would not say so), anything else a GDAL error.
pub(crate) fn open_dataset(path: &Path) -> Result<Dataset> {
    if !path.exists() {
        return Err(Error::io(
            path,
            std::io::Error::from(std::io::ErrorKind::NotFound),
        ));
    }
    Dataset::open(path).map_err(|e| gdal_err(path, e))
}

/// Read every band of any GDAL-readable raster as f32.
///
/// A file without a geotransform gets the identity one (pixel coordinates).
pub fn read_raster(path: &Path) -> Result<Raster> {
    let ds = open_dataset(path)?;
    let (width, height) = ds.raster_size();
    let count = ds.raster_count();
    if count == 0 {
        return Err(Error::decode(path, "the raster has no band"));
    }
    let geotransform = ds.geo_transform().unwrap_or([0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    let mut bands = Vec::with_capacity(count);
    let mut nodata = None;
    for b in 1..=count {
        let band = ds.rasterband(b).map_err(|e| gdal_err(path, e))?;
        if b == 1 {
            nodata = band.no_data_value();
        }
        let buf = band.read_band_as::<f32>().map_err(|e| gdal_err(path, e))?;
        bands.push(buf.into_shape_and_vec().1);
    }
    Ok(Raster {
        width,
        height,
        bands,
        geotransform,
        nodata,
        crs_wkt: ds.projection(),
    })
}

fn creation_options(extra: &[(&str, &str)]) -> Result<RasterCreationOptions> {
    let mut o = RasterCreationOptions::new();
    for (k, v) in [
        ("TILED", "YES"),
        ("COMPRESS", "DEFLATE"),
        ("BIGTIFF", "IF_SAFER"),
    ]
    .iter()
    .chain(extra.iter())
    {
        o.set_name_value(k, v)
            .map_err(|e| Error::param("GeoTIFF option", e.to_string()))?;
    }
    Ok(o)
}

/// Write f32 bands (row-major, `width`×`height` each) to a tiled, DEFLATE
/// GeoTIFF, atomically. `geotransform`/`epsg` are optional (a per-pixel
/// lat/lon map lives in image coordinates and has neither). NaN is declared
/// as nodata. `descriptions` name the bands (e.g. "longitude_deg").
pub fn write_geotiff_f32(
    path: &Path,
    width: usize,
    height: usize,
    bands: &[&[f32]],
    descriptions: &[&str],
    geotransform: Option<GeoTransform>,
    epsg: Option<u32>,
) -> Result<()> {
    write_float_bands(path, width, height, bands, descriptions, geotransform, epsg)
}

/// As [`write_geotiff_f32`] with Float64 bands (geodetic coordinates).
pub fn write_geotiff_f64(
    path: &Path,
    width: usize,
    height: usize,
    bands: &[&[f64]],
    descriptions: &[&str],
    geotransform: Option<GeoTransform>,
    epsg: Option<u32>,
) -> Result<()> {
    write_float_bands(path, width, height, bands, descriptions, geotransform, epsg)
}

/// As [`write_geotiff_f64`] without georeferencing and with a finite
/// `nodata` value declared instead of NaN (non-finite samples must already
/// have been replaced by it): for readers that compare with nodata by `==`,
/// such as GDAL's geolocation-array transformer.
pub fn write_geotiff_f64_nodata(
    path: &Path,
    width: usize,
    height: usize,
    bands: &[&[f64]],
    descriptions: &[&str],
    nodata: f64,
) -> Result<()> {
    write_float_bands_with(path, width, height, bands, descriptions, None, None, nodata)
}

fn write_float_bands<T: gdal::raster::GdalType + Copy>(
    path: &Path,
    width: usize,
    height: usize,
    bands: &[&[T]],
    descriptions: &[&str],
    geotransform: Option<GeoTransform>,
    epsg: Option<u32>,
) -> Result<()> {
    write_float_bands_with(
        path,
        width,
        height,
        bands,
        descriptions,
        geotransform,
        epsg,
        f64::NAN,
    )
}

#[allow(clippy::too_many_arguments)]
fn write_float_bands_with<T: gdal::raster::GdalType + Copy>(
    path: &Path,
    width: usize,
    height: usize,
    bands: &[&[T]],
    descriptions: &[&str],
    geotransform: Option<GeoTransform>,
    epsg: Option<u32>,
    nodata: f64,
) -> Result<()> {
    for (i, b) in bands.iter().enumerate() {
        if b.len() != width * height {
            return Err(Error::param(
                "GeoTIFF band",
                format!(
                    "band {} has {} values, expected {}×{}",
                    i + 1,
                    b.len(),
                    width,
                    height
                ),
            ));
        }
    }
    write_gtiff_atomic(path, |tmp| {
        let driver = DriverManager::get_driver_by_name("GTiff").map_err(|e| gdal_err(path, e))?;
        let opts = creation_options(&[("PREDICTOR", "3")])?;
        let mut ds = driver
            .create_with_band_type_with_options::<T, _>(tmp, width, height, bands.len(), &opts)
            .map_err(|e| gdal_err(path, e))?;
        georeference(&mut ds, path, geotransform, epsg)?;
        for (i, data) in bands.iter().enumerate() {
            let mut band = ds.rasterband(i + 1).map_err(|e| gdal_err(path, e))?;
            band.set_no_data_value(Some(nodata))
                .map_err(|e| gdal_err(path, e))?;
            if let Some(d) = descriptions.get(i) {
                band.set_description(d).map_err(|e| gdal_err(path, e))?;
            }
            let mut buf = Buffer::new((width, height), data.to_vec());
            band.write((0, 0), (width, height), &mut buf)
                .map_err(|e| gdal_err(path, e))?;
        }
        ds.close().map_err(|e| gdal_err(path, e))
    })
}

/// Write an RGBA u8 image (row-major, 4 bytes a pixel, alpha 0 = no data) to a
/// tiled, DEFLATE GeoTIFF with an alpha band, atomically.
pub fn write_geotiff_rgba(
    path: &Path,
    width: usize,
    height: usize,
    rgba: &[u8],
    geotransform: Option<GeoTransform>,
    epsg: Option<u32>,
) -> Result<()> {
    if rgba.len() != width * height * 4 {
        return Err(Error::param(
            "RGBA buffer",
            format!("{} bytes, expected {}×{}×4", rgba.len(), width, height),
        ));
    }
    write_gtiff_atomic(path, |tmp| {
        let driver = DriverManager::get_driver_by_name("GTiff").map_err(|e| gdal_err(path, e))?;
        let opts =
            creation_options(&[("PHOTOMETRIC", "RGB"), ("ALPHA", "YES"), ("PREDICTOR", "2")])?;
        let mut ds = driver
            .create_with_band_type_with_options::<u8, _>(tmp, width, height, 4, &opts)
            .map_err(|e| gdal_err(path, e))?;
        georeference(&mut ds, path, geotransform, epsg)?;
        let mut plane = vec![0u8; width * height];
        for c in 0..4 {
            for (dst, px) in plane.iter_mut().zip(rgba.chunks_exact(4)) {
                *dst = px[c];
            }
            let mut band = ds.rasterband(c + 1).map_err(|e| gdal_err(path, e))?;
            let mut buf = Buffer::new((width, height), plane.clone());
            band.write((0, 0), (width, height), &mut buf)
                .map_err(|e| gdal_err(path, e))?;
        }
        ds.close().map_err(|e| gdal_err(path, e))
    })
}

/// Write the GeoTIFF that `build` makes (given a path to create it at) to
/// `path`, atomically. GDAL's GeoTIFF driver reports failed writes (a full
/// disk, a file-size limit) only as log messages and still closes without
/// an error, so a truncated temporary file would be renamed into place.
/// `build` therefore writes into GDAL's in-memory file system and the bytes
/// go to disk through [`crate::io::write_bytes_atomic`], whose errors are
/// those of the operating system (the file is compressed: its size is a
/// fraction of the raster's).
fn write_gtiff_atomic(path: &Path, build: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let mem = std::path::PathBuf::from(format!("/vsimem/issgeo-{}-{n}.tif", std::process::id()));
    let bytes = build(&mem).and_then(|()| {
        gdal::vsi::get_vsi_mem_file_bytes_owned(&mem).map_err(|e| gdal_err(path, e))
    });
    let bytes = match bytes {
        Ok(b) => b,
        Err(e) => {
            let _ = gdal::vsi::unlink_mem_file(&mem);
            return Err(e);
        }
    };
    crate::io::write_bytes_atomic(path, &bytes)
}

fn georeference(
    ds: &mut Dataset,
    path: &Path,
    gt: Option<GeoTransform>,
    epsg: Option<u32>,
) -> Result<()> {
    if let Some(gt) = gt {
        ds.set_geo_transform(&gt).map_err(|e| gdal_err(path, e))?;
    }
    if let Some(code) = epsg {
        let srs = SpatialRef::from_epsg(code).map_err(|e| gdal_err(path, e))?;
        ds.set_spatial_ref(&srs).map_err(|e| gdal_err(path, e))?;
    }
    Ok(())
}

/// A window of a raster in longitude/latitude degrees (EPSG:4326 or any
/// geographic CRS, north-up), band by band as f32.
#[derive(Clone, Debug)]
pub struct LonLatWindow {
    pub width: usize,
    pub height: usize,
    /// Every band of the window, row-major.
    pub bands: Vec<Vec<f32>>,
    /// The window's own geotransform (degrees, pixel-is-area).
    pub geotransform: GeoTransform,
    /// Nodata value of band 1, if any.
    pub nodata: Option<f64>,
    /// True when the file had no geotransform and, being 2:1, was taken as
    /// a global plate carrée grid from (−180°, 90°) to (180°, −90°).
    pub assumed_global: bool,
}

/// The geotransform of a raster, or the global plate carrée one for a 2:1
/// raster without any (see [`LonLatWindow::assumed_global`]).
fn lonlat_geotransform(ds: &Dataset, path: &Path) -> Result<(GeoTransform, bool)> {
    let (w, h) = ds.raster_size();
    let gt = match ds.geo_transform() {
        Ok(gt) if gt != [0.0, 1.0, 0.0, 0.0, 0.0, 1.0] => gt,
        _ => {
            if w == 2 * h && h > 0 {
                let gt = [-180.0, 360.0 / w as f64, 0.0, 90.0, 0.0, -180.0 / h as f64];
                return Ok((gt, true));
            }
            return Err(Error::decode(
                path,
                format!(
                    "no geotransform, and at {w}×{h} px it is not a 2:1 global plate carrée \
                     grid: give a GeoTIFF in EPSG:4326"
                ),
            ));
        }
    };
    if !(gt[1] > 0.0 && gt[5] < 0.0 && gt[2] == 0.0 && gt[4] == 0.0) {
        return Err(Error::decode(
            path,
            format!("geotransform {gt:?} is not north-up (need [x0, dx > 0, 0, y0, 0, dy < 0])"),
        ));
    }
    let wkt = ds.projection();
    if !wkt.trim().is_empty() {
        let srs = SpatialRef::from_wkt(&wkt).map_err(|e| gdal_err(path, e))?;
        if !srs.is_geographic() {
            return Err(Error::decode(
                path,
                format!(
                    "the CRS \"{}\" is not geographic: reproject the reference to EPSG:4326 \
                     (gdalwarp -t_srs EPSG:4326)",
                    srs.name().unwrap_or_default()
                ),
            ));
        }
    }
    Ok((gt, false))
}

/// Read the part of a geographic raster that covers longitudes
/// `[lon_min, lon_max]` and latitudes `[lat_min, lat_max]` (degrees), plus
/// one pixel of margin, clipped to the raster. A raster without a
/// geotransform is accepted when it is 2:1 and taken as global (see
/// [`LonLatWindow::assumed_global`]). The window does not wrap across the
/// antimeridian.
///
/// # Errors
/// The file cannot be read, is not north-up geographic, or does not overlap
/// the box at all (the message names the file, the box and its extent).
pub fn read_lonlat_window(
    path: &Path,
    lon_min: f64,
    lon_max: f64,
    lat_min: f64,
    lat_max: f64,
) -> Result<LonLatWindow> {
    let ds = open_dataset(path)?;
    let (w, h) = ds.raster_size();
    if ds.raster_count() == 0 {
        return Err(Error::decode(path, "the raster has no band"));
    }
    let (gt, assumed_global) = lonlat_geotransform(&ds, path)?;
    let col = |lon: f64| (lon - gt[0]) / gt[1];
    let row = |lat: f64| (lat - gt[3]) / gt[5];
    let c0 = (col(lon_min).floor() - 1.0).max(0.0);
    let c1 = (col(lon_max).ceil() + 1.0).min(w as f64);
    let r0 = (row(lat_max).floor() - 1.0).max(0.0);
    let r1 = (row(lat_min).ceil() + 1.0).min(h as f64);
    if !(c0.is_finite() && c1.is_finite() && r0.is_finite() && r1.is_finite())
        || c1 <= c0
        || r1 <= r0
    {
        let (e_lon0, e_lat0) = (gt[0], gt[3]);
        let (e_lon1, e_lat1) = (gt[0] + w as f64 * gt[1], gt[3] + h as f64 * gt[5]);
        return Err(Error::no_data(format!(
            "{} does not cover lon {lon_min:.4}..{lon_max:.4}°, lat {lat_min:.4}..{lat_max:.4}° \
             (its extent is lon {e_lon0:.4}..{e_lon1:.4}°, lat {e_lat1:.4}..{e_lat0:.4}°)",
            path.display()
        )));
    }
    let (x, y) = (c0 as usize, r0 as usize);
    let (ww, wh) = (c1 as usize - x, r1 as usize - y);
    let mut bands = Vec::with_capacity(ds.raster_count());
    let mut nodata = None;
    for b in 1..=ds.raster_count() {
        let band = ds.rasterband(b).map_err(|e| gdal_err(path, e))?;
        if b == 1 {
            nodata = band.no_data_value();
        }
        let buf = band
            .read_as::<f32>((x as isize, y as isize), (ww, wh), (ww, wh), None)
            .map_err(|e| gdal_err(path, e))?;
        bands.push(buf.into_shape_and_vec().1);
    }
    Ok(LonLatWindow {
        width: ww,
        height: wh,
        bands,
        geotransform: [
            gt[0] + x as f64 * gt[1],
            gt[1],
            0.0,
            gt[3] + y as f64 * gt[5],
            0.0,
            gt[5],
        ],
        nodata,
        assumed_global,
    })
}

/// Write one Byte band (row-major, `width`×`height`) to a tiled, DEFLATE
/// GeoTIFF, atomically, with an optional nodata value and band description.
#[allow(clippy::too_many_arguments)]
pub fn write_geotiff_u8(
    path: &Path,
    width: usize,
    height: usize,
    data: &[u8],
    description: &str,
    nodata: Option<u8>,
    geotransform: Option<GeoTransform>,
    epsg: Option<u32>,
) -> Result<()> {
    if data.len() != width * height {
        return Err(Error::param(
            "Byte band",
            format!("{} values, expected {}×{}", data.len(), width, height),
        ));
    }
    crate::io::write_atomic(path, |tmp| {
        let driver = DriverManager::get_driver_by_name("GTiff").map_err(|e| gdal_err(path, e))?;
        let opts = creation_options(&[("PREDICTOR", "2")])?;
        let mut ds = driver
            .create_with_band_type_with_options::<u8, _>(tmp, width, height, 1, &opts)
            .map_err(|e| gdal_err(path, e))?;
        georeference(&mut ds, path, geotransform, epsg)?;
        let mut band = ds.rasterband(1).map_err(|e| gdal_err(path, e))?;
        if let Some(v) = nodata {
            band.set_no_data_value(Some(f64::from(v)))
                .map_err(|e| gdal_err(path, e))?;
        }
        band.set_description(description)
            .map_err(|e| gdal_err(path, e))?;
        let mut buf = Buffer::new((width, height), data.to_vec());
        band.write((0, 0), (width, height), &mut buf)
            .map_err(|e| gdal_err(path, e))?;
        ds.close().map_err(|e| gdal_err(path, e))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f32_geotiff_round_trip_with_georeference() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("ll.tif");
        let (w, h) = (37, 21);
        let a: Vec<f32> = (0..w * h).map(|i| i as f32 * 0.5).collect();
        let mut b: Vec<f32> = (0..w * h).map(|i| -(i as f32)).collect();
        b[5] = f32::NAN;
        let gt = [10.0, 0.01, 0.0, 45.0, 0.0, -0.01];
        write_geotiff_f32(
            &p,
            w,
            h,
            &[&a, &b],
            &["longitude_deg", "latitude_deg"],
            Some(gt),
            Some(4326),
        )
        .unwrap();
        let r = read_raster(&p).unwrap();
        assert_eq!((r.width, r.height, r.bands.len()), (w, h, 2));
        assert_eq!(r.bands[0], a);
        assert!(r.bands[1][5].is_nan());
        assert_eq!(r.bands[1][6], b[6]);
        assert_eq!(r.geotransform, gt);
        assert!(r.crs_wkt.contains("4326"), "{}", r.crs_wkt);
    }

    #[test]
    fn rgba_geotiff_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("rgba.tif");
        let (w, h) = (16, 9);
        let px: Vec<u8> = (0..w * h * 4).map(|i| (i * 7 % 251) as u8).collect();
        write_geotiff_rgba(
            &p,
            w,
            h,
            &px,
            Some([0.0, 1.0, 0.0, 0.0, 0.0, -1.0]),
            Some(4326),
        )
        .unwrap();
        let r = read_raster(&p).unwrap();
        assert_eq!(r.bands.len(), 4);
        for c in 0..4 {
            for i in 0..w * h {
                assert_eq!(r.bands[c][i], px[i * 4 + c] as f32);
            }
        }
    }

    #[test]
    fn missing_and_garbage_files_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nope.tif");
        let e = read_raster(&missing).unwrap_err().to_string();
        assert!(e.contains("nope.tif"), "{e}");
        let junk = dir.path().join("junk.tif");
        std::fs::write(&junk, b"II*\0 this is not a tiff").unwrap();
        let e = read_raster(&junk).unwrap_err().to_string();
        assert!(e.contains("junk.tif"), "{e}");
    }

    #[test]
    fn wrong_band_size_is_an_error_and_writes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.tif");
        let a = vec![0f32; 10];
        assert!(write_geotiff_f32(&p, 4, 4, &[&a], &[], None, None).is_err());
        assert!(!p.exists());
    }

    #[test]
    fn lonlat_window_of_a_georeferenced_and_of_a_plain_2_to_1_raster() {
        let dir = tempfile::tempdir().unwrap();
        // A 0.1° grid over lon 10..20, lat 40..45: value = column + 1000·row.
        let p = dir.path().join("viirs.tif");
        let (w, h) = (100, 50);
        let a: Vec<f32> = (0..w * h)
            .map(|i| ((i % w) + 1000 * (i / w)) as f32)
            .collect();
        let gt = [10.0, 0.1, 0.0, 45.0, 0.0, -0.1];
        write_geotiff_f32(&p, w, h, &[&a], &["radiance"], Some(gt), Some(4326)).unwrap();
        let win = read_lonlat_window(&p, 12.05, 12.95, 43.05, 43.95).unwrap();
        assert!(!win.assumed_global);
        // Columns 20..30 and rows 10..20 (rounded out) plus one pixel of margin.
        assert_eq!((win.width, win.height), (12, 12));
        assert!((win.geotransform[0] - 11.9).abs() < 1e-9);
        assert!((win.geotransform[3] - 44.1).abs() < 1e-9);
        assert_eq!(win.bands[0][0], (19 + 1000 * 9) as f32);
        // Partly outside: clipped; entirely outside: an error naming the file.
        let edge = read_lonlat_window(&p, 19.5, 25.0, 40.0, 41.0).unwrap();
        assert_eq!(edge.width, 6);
        let e = read_lonlat_window(&p, 30.0, 31.0, 40.0, 41.0)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("viirs.tif") && e.contains("does not cover"),
            "{e}"
        );
        // A PNG without georeferencing: global when 2:1, refused otherwise.
        let png = dir.path().join("plate.png");
        image::GrayImage::from_fn(360, 180, |x, _| image::Luma([(x % 256) as u8]))
            .save(&png)
            .unwrap();
        let g = read_lonlat_window(&png, 0.2, 0.8, -0.5, 0.5).unwrap();
        assert!(g.assumed_global);
        assert_eq!(g.geotransform[0], -1.0);
        assert_eq!(g.bands[0][1], 180.0);
        let odd = dir.path().join("odd.png");
        image::GrayImage::new(300, 180).save(&odd).unwrap();
        let e = read_lonlat_window(&odd, 0.0, 1.0, 0.0, 1.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("odd.png") && e.contains("2:1"), "{e}");
    }

    #[test]
    fn byte_geotiff_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("v.tif");
        let px: Vec<u8> = (0..15 * 7).map(|i| (i * 3 % 256) as u8).collect();
        let gt = [1.0, 0.5, 0.0, 2.0, 0.0, -0.5];
        write_geotiff_u8(&p, 15, 7, &px, "viirs", None, Some(gt), Some(4326)).unwrap();
        let r = read_raster(&p).unwrap();
        assert_eq!((r.width, r.height, r.bands.len()), (15, 7, 1));
        assert_eq!(r.geotransform, gt);
        assert!(r.bands[0].iter().zip(&px).all(|(a, &b)| *a == f32::from(b)));
        assert!(write_geotiff_u8(&p, 15, 8, &px, "", None, None, None).is_err());
    }
}
