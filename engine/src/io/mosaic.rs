//! Mosaics of georeferenced rasters through GDAL: a VRT built by
//! `GDALBuildVRT` (gdalbuildvrt) and its Cloud-Optimised GeoTIFF copy.

use std::path::{Path, PathBuf};

use gdal::programs::raster::{BuildVRTOptions, build_vrt};
use gdal::raster::RasterCreationOptions;
use gdal::{Dataset, DriverManager};

use super::raster::{GeoTransform, gdal_err, open_dataset};
use crate::{Error, Result};

/// Size and placement of a raster.
#[derive(Clone, Debug, PartialEq)]
pub struct RasterExtent {
    pub width: usize,
    pub height: usize,
    pub geotransform: GeoTransform,
}

impl RasterExtent {
    /// (west, south, east, north) of a north-up raster, CRS units.
    pub fn bounds(&self) -> (f64, f64, f64, f64) {
        let g = &self.geotransform;
        let x1 = g[0] + self.width as f64 * g[1];
        let y1 = g[3] + self.height as f64 * g[5];
        (g[0].min(x1), g[3].min(y1), g[0].max(x1), g[3].max(y1))
    }
}

/// Size and geotransform of any GDAL raster (no pixels read).
pub fn raster_extent(path: &Path) -> Result<RasterExtent> {
    let ds = open_dataset(path)?;
    let (width, height) = ds.raster_size();
    let geotransform = ds.geo_transform().map_err(|e| gdal_err(path, e))?;
    Ok(RasterExtent {
        width,
        height,
        geotransform,
    })
}

/// Build `out` (a VRT) over `sources` (rasters in one CRS, e.g. the RGBA
/// rectified frames), atomically. Later sources are drawn over earlier
/// ones where they overlap; the sources' alpha bands are kept (pixels
/// outside every frame are transparent). Source paths are written relative
/// to the VRT when GDAL can (sources in the VRT's folder tree).
pub fn write_mosaic_vrt(out: &Path, sources: &[PathBuf]) -> Result<RasterExtent> {
    if sources.is_empty() {
        return Err(Error::no_data(format!(
            "{}: no raster to put in the mosaic",
            out.display()
        )));
    }
    let datasets = sources
        .iter()
        .map(|p| open_dataset(p))
        .collect::<Result<Vec<Dataset>>>()?;
    crate::io::write_atomic(out, |tmp| {
        // -resolution highest: keep the finest frame's detail.
        let opts =
            BuildVRTOptions::new(["-resolution", "highest"]).map_err(|e| gdal_err(out, e))?;
        let ds = build_vrt(Some(tmp), &datasets, Some(opts)).map_err(|e| gdal_err(out, e))?;
        let (width, height) = ds.raster_size();
        let geotransform = ds.geo_transform().map_err(|e| gdal_err(out, e))?;
        // Closing writes the XML.
        ds.close().map_err(|e| gdal_err(out, e))?;
        Ok(RasterExtent {
            width,
            height,
            geotransform,
        })
    })
}

/// Copy any raster (e.g. the mosaic VRT) to a Cloud-Optimised GeoTIFF
/// (GDAL's COG driver: tiled, overviews, DEFLATE), atomically.
pub fn write_cog(src: &Path, out: &Path) -> Result<()> {
    let ds = open_dataset(src)?;
    let driver = DriverManager::get_driver_by_name("COG").map_err(|e| gdal_err(out, e))?;
    let mut o = RasterCreationOptions::new();
    for (k, v) in [("COMPRESS", "DEFLATE"), ("BIGTIFF", "IF_SAFER")] {
        o.set_name_value(k, v)
            .map_err(|e| Error::param("COG option", e.to_string()))?;
    }
    crate::io::write_atomic(out, |tmp| {
        let copy = ds
            .create_copy(&driver, tmp, &o)
            .map_err(|e| gdal_err(out, e))?;
        copy.close().map_err(|e| gdal_err(out, e))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 20 × 10 px RGBA frame whose top-left corner is at (lon0, lat0),
    /// 0.1° pixels, opaque grey level `v`.
    fn frame(path: &Path, lon0: f64, lat0: f64, v: u8) {
        let rgba: Vec<u8> = (0..200).flat_map(|_| [v, v, v, 255]).collect();
        crate::io::write_geotiff_rgba(
            path,
            20,
            10,
            &rgba,
            Some([lon0, 0.1, 0.0, lat0, 0.0, -0.1]),
            Some(4326),
        )
        .unwrap();
    }

    #[test]
    fn vrt_spans_its_sources_and_cog_matches() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a_rect.tif");
        let b = dir.path().join("b_rect.tif");
        frame(&a, 10.0, 50.0, 100);
        frame(&b, 11.0, 49.5, 200);
        let vrt = dir.path().join("mosaic.vrt");
        let e = write_mosaic_vrt(&vrt, &[a.clone(), b.clone()]).unwrap();
        let (w, s, east, n) = e.bounds();
        // a: lon 10..12, lat 49..50; b: lon 11..13, lat 48.5..49.5.
        for (got, want) in [(w, 10.0), (s, 48.5), (east, 13.0), (n, 50.0)] {
            assert!((got - want).abs() < 1e-9, "{:?}", e.bounds());
        }
        // GDAL reopens it, with the alpha band, and reads b over a.
        let r = crate::io::read_raster(&vrt).unwrap();
        assert_eq!((r.width, r.height, r.bands.len()), (30, 15, 4));
        let at = |lon: f64, lat: f64, band: usize| {
            let c = ((lon - 10.0) / 0.1) as usize;
            let row = ((50.0 - lat) / 0.1) as usize;
            r.bands[band][row * r.width + c]
        };
        assert_eq!(at(10.5, 49.8, 0), 100.0);
        assert_eq!(at(11.5, 49.2, 0), 200.0, "overlap: the later frame on top");
        assert_eq!(at(10.5, 48.7, 3), 0.0, "outside every frame: transparent");
        // Sources relative to the VRT (the folder can move).
        let xml = std::fs::read_to_string(&vrt).unwrap();
        assert!(xml.contains("relativeToVRT=\"1\">a_rect.tif"), "{xml}");
        // No temporary left behind.
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 3);

        let cog = dir.path().join("mosaic_cog.tif");
        write_cog(&vrt, &cog).unwrap();
        let c = raster_extent(&cog).unwrap();
        assert_eq!(c, e);
        assert!(write_mosaic_vrt(&vrt, &[]).is_err());
    }
}
