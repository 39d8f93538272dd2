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
