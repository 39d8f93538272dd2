//! Reading digital elevation models through GDAL into a [`DemGrid`].
//!
//! Any GDAL-readable raster on a geographic (latitude/longitude, degrees)
//! grid works: GeoTIFF tiles (SRTM, Copernicus GLO-30/90), netCDF-3 relief
//! models (ETOPO), … Both row orders (north-up and south-up) and both
//! longitude conventions (−180…180 and 0…360, or any start such as ETOPO's
//! 20°E…380°E) are handled; a raster covering all longitudes is read across
//! its seam. Band 1 is read, with the band's scale and offset applied.

use std::path::Path;

use gdal::Dataset;

use crate::raycast::terrain::{DemGrid, LatLonBounds};
use crate::{Error, Result};

/// Largest number of cells read in one call (400 MB of f32).
pub const MAX_DEM_CELLS: usize = 100_000_000;

/// Read band 1 of the DEM at `path`, cropped to `bounds` (radians; every
/// cell centre inside them or less than one cell outside them is kept, so a
/// mesh over the result covers the bounds) or whole when `None`.
///
/// Longitudes of the result follow the bounds' convention when bounds are
/// given (e.g. 255° requested as −105° comes back as −105°), else the file's.
///
/// # Errors
/// `Gdal` when GDAL cannot open or read the file; `Decode` for a rotated,
/// projected or non-metre raster; `NoData` when the bounds miss the raster;
/// `Limits` over [`MAX_DEM_CELLS`]. Every message names the file.
pub fn read_dem(path: &Path, bounds: Option<LatLonBounds>) -> Result<DemGrid> {
    let gdal_err = |e: gdal::errors::GdalError| Error::Gdal {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let ds = Dataset::open(path).map_err(gdal_err)?;
    if ds.raster_count() < 1 {
        return Err(Error::decode(path, "the dataset has no raster band"));
    }
    let gt = ds
        .geo_transform()
        .map_err(|e| Error::decode(path, format!("no geotransform ({e})")))?;
    if gt[2] != 0.0 || gt[4] != 0.0 {
        return Err(Error::decode(
            path,
            "rotated or sheared geotransforms are not supported",
        ));
    }
    let (x0, dx, y0, dy) = (gt[0], gt[1], gt[3], gt[5]);
    if !(dx > 0.0 && dy != 0.0 && x0.is_finite() && y0.is_finite() && dy.is_finite()) {
        return Err(Error::decode(
            path,
            format!("unsupported pixel size ({dx}, {dy}): columns must run eastwards"),
        ));
    }
    check_geographic(path, &ds, x0, y0, dy)?;
    let (cols, rows) = ds.raster_size();
    let band = ds.rasterband(1).map_err(gdal_err)?;
    check_metres(path, &band.unit())?;

    let window = Window::new(cols, rows, x0, dx, y0, dy, bounds).ok_or_else(|| {
        Error::no_data(format!(
            "{}: the DEM does not cover the requested area",
            path.display()
        ))
    })?;
    let (nr, nc) = (window.row_hi - window.row_lo + 1, window.cols.len());
    if nr * nc > MAX_DEM_CELLS {
        return Err(Error::Limits {
            message: format!(
                "{}: {nr} × {nc} cells requested (at most {MAX_DEM_CELLS})",
                path.display()
            ),
        });
    }

    // One GDAL read per contiguous run of file columns (two when the window
    // crosses the seam of a global raster).
    let mut heights_m = vec![0.0f32; nr * nc];
    for (out_c0, file_c0, len) in window.runs() {
        let buf = band
            .read_as::<f32>(
                (file_c0 as isize, window.row_lo as isize),
                (len, nr),
                (len, nr),
                None,
            )
            .map_err(gdal_err)?;
        let data = buf.data();
        for r in 0..nr {
            heights_m[r * nc + out_c0..r * nc + out_c0 + len]
                .copy_from_slice(&data[r * len..(r + 1) * len]);
        }
    }
    // South-up files: reverse the rows.
    if dy > 0.0 {
        for r in 0..nr / 2 {
            let (top, bottom) = heights_m.split_at_mut((nr - 1 - r) * nc);
            top[r * nc..(r + 1) * nc].swap_with_slice(&mut bottom[..nc]);
        }
    }
    let nodata = band.no_data_value().map(|v| v as f32);
    let scale = band.scale().unwrap_or(1.0);
    let offset = band.offset().unwrap_or(0.0);
    if scale != 1.0 || offset != 0.0 {
        for h in &mut heights_m {
            if h.is_finite() && Some(*h) != nodata {
                *h = (*h as f64 * scale + offset) as f32;
            }
        }
    }
    // Latitude of the northernmost row read.
    let north_row = if dy < 0.0 {
        window.row_lo
    } else {
        window.row_hi
    };
    let lat0_deg = y0 + (north_row as f64 + 0.5) * dy;
    let grid = DemGrid {
        lat0_rad: lat0_deg.to_radians(),
        lon0_rad: window.lon0_deg.to_radians(),
        dlat_rad: dy.abs().to_radians(),
        dlon_rad: dx.to_radians(),
        rows: nr,
        cols: nc,
        heights_m,
        nodata,
    };
    grid.validate()
        .map_err(|e| Error::decode(path, e.to_string()))?;
    Ok(grid)
}

/// Refuse projected rasters; accept geographic ones and, without a CRS,
/// rasters whose extent can only be degrees (netCDF relief models often
/// carry no CRS).
fn check_geographic(path: &Path, ds: &Dataset, x0: f64, y0: f64, dy: f64) -> Result<()> {
    match ds.spatial_ref() {
        Ok(srs) if srs.is_projected() || srs.is_geocentric() => Err(Error::decode(
            path,
            "projected CRS; reproject to geographic coordinates first (gdalwarp -t_srs EPSG:4326)",
        )),
        Ok(srs) if srs.is_geographic() => {
            let unit = srs.angular_units();
            if (unit - 1f64.to_radians()).abs() > 1e-9 {
                return Err(Error::decode(
                    path,
                    format!("angular unit {} rad is not the degree", unit),
                ));
            }
            Ok(())
        }
        _ => {
            let (_, rows) = ds.raster_size();
            let y1 = y0 + rows as f64 * dy;
            if x0.abs() <= 540.0 && y0.abs() <= 90.0 + 1e-6 && y1.abs() <= 90.0 + 1e-6 {
                Ok(())
            } else {
                Err(Error::decode(
                    path,
                    "no CRS and the extent is not in degrees",
                ))
            }
        }
    }
}

/// Heights must be metres (an empty unit is taken as metres).
fn check_metres(path: &Path, unit: &str) -> Result<()> {
    let u = unit.trim().to_ascii_lowercase();
    if ["", "m", "metre", "metres", "meter", "meters"].contains(&u.as_str()) {
        Ok(())
    } else {
        Err(Error::decode_at(
            path,
            "band 1 unit",
            format!("'{unit}' is not metres"),
        ))
    }
}

/// The rows and columns of the file to read.
struct Window {
    row_lo: usize,
    row_hi: usize,
    /// File column of each output column, west to east.
    cols: Vec<usize>,
    /// Longitude (degrees) of the first output column's centres.
    lon0_deg: f64,
}

impl Window {
    fn new(
        cols: usize,
        rows: usize,
        x0: f64,
        dx: f64,
        y0: f64,
        dy: f64,
        bounds: Option<LatLonBounds>,
    ) -> Option<Window> {
        if cols == 0 || rows == 0 {
            return None;
        }
        let Some((lat_min, lat_max, lon_min, lon_max)) = bounds else {
            return Some(Window {
                row_lo: 0,
                row_hi: rows - 1,
                cols: (0..cols).collect(),
                lon0_deg: x0 + 0.5 * dx,
            });
        };
        let (lat_min, lat_max) = (lat_min.to_degrees(), lat_max.to_degrees());
        let (lon_min, lon_max) = (lon_min.to_degrees(), lon_max.to_degrees());
        // Rows whose centre y0 + (i + ½)·dy lies within one cell of the bounds.
        let ady = dy.abs();
        let (f0, f1) = (
            (lat_min - ady - y0) / dy - 0.5,
            (lat_max + ady - y0) / dy - 0.5,
        );
        let (lo, hi) = (
            f0.min(f1).ceil().max(0.0),
            f0.max(f1).floor().min(rows as f64 - 1.0),
        );
        if !(hi >= lo) {
            return None;
        }
        let (row_lo, row_hi) = (lo as usize, hi as usize);
        // Columns: a raster that covers 360° repeats with a period of
        // round(360/dx) columns; any other one is shifted by a multiple of
        // 360° to face the bounds, then clipped.
        let period = (360.0 / dx).round();
        let global = cols as f64 >= period - 1e-6;
        let (w0, w1) = (lon_min - dx, lon_max + dx);
        let shift = if global {
            0.0
        } else {
            let raster_mid = x0 + 0.5 * cols as f64 * dx;
            360.0 * ((raster_mid - 0.5 * (w0 + w1)) / 360.0).round()
        };
        let mut j_lo = ((w0 + shift - x0) / dx - 0.5).ceil();
        let mut j_hi = ((w1 + shift - x0) / dx - 0.5).floor();
        if global {
            j_hi = j_hi.min(j_lo + period - 1.0);
        } else {
            j_lo = j_lo.max(0.0);
            j_hi = j_hi.min(cols as f64 - 1.0);
        }
        if !(j_hi >= j_lo) {
            return None;
        }
        let p = period as i64;
        let file_cols = (j_lo as i64..=j_hi as i64)
            .map(|j| {
                if global {
                    j.rem_euclid(p) as usize
                } else {
                    j as usize
                }
            })
            .collect();
        Some(Window {
            row_lo,
            row_hi,
            cols: file_cols,
            lon0_deg: x0 + (j_lo + 0.5) * dx - shift,
        })
    }

    /// Contiguous runs (output column, file column, length).
    fn runs(&self) -> Vec<(usize, usize, usize)> {
        let mut runs: Vec<(usize, usize, usize)> = Vec::new();
        for (i, &c) in self.cols.iter().enumerate() {
            match runs.last_mut() {
                Some((_, c0, len)) if *c0 + *len == c => *len += 1,
                _ => runs.push((i, c, 1)),
            }
        }
        runs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{repo_data, shared_data};

    fn deg(lat0: f64, lat1: f64, lon0: f64, lon1: f64) -> LatLonBounds {
        (
            lat0.to_radians(),
            lat1.to_radians(),
            lon0.to_radians(),
            lon1.to_radians(),
        )
    }

    /// Height of the cell whose centre is nearest to (lat, lon) degrees.
    fn nearest(g: &DemGrid, lat: f64, lon: f64) -> f32 {
        let r = ((g.lat0_rad - lat.to_radians()) / g.dlat_rad).round() as usize;
        let c = ((lon.to_radians() - g.lon0_rad) / g.dlon_rad).round() as usize;
        g.heights_m[r * g.cols + c]
    }

    #[test]
    fn reads_the_alps_fixture_whole_and_cropped() {
        let path = repo_data("dem/alps_italy_etopo20.tif");
        let g = read_dem(&path, None).unwrap();
        assert_eq!((g.rows, g.cols), (36, 45));
        assert!((g.lat0_rad.to_degrees() - (48.0 - 1.0 / 6.0)).abs() < 1e-9);
        assert!((g.lon0_rad.to_degrees() - (5.0 + 1.0 / 6.0)).abs() < 1e-9);
        assert!((g.dlat_rad.to_degrees() - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(g.nodata, Some(-1e34f32));
        // gdallocationinfo -wgs84 alps_italy_etopo20.tif 7.86 45.92 → 2244.4375
        assert_eq!(nearest(&g, 45.92, 7.86), 2244.4375);
        let c = read_dem(&path, Some(deg(45.0, 46.0, 7.0, 8.0))).unwrap();
        // 45°…46° holds 3 centres, plus one on each side: 5 × 5.
        assert_eq!((c.rows, c.cols), (5, 5));
        assert_eq!(nearest(&c, 45.92, 7.86), 2244.4375);
        let sea = read_dem(&path, Some(deg(37.0, 38.0, 17.0, 18.0))).unwrap();
        assert!(
            sea.heights_m.iter().any(|&h| h < -1000.0),
            "Ionian Sea floor"
        );
        assert!(read_dem(&path, Some(deg(-10.0, -9.0, 7.0, 8.0))).is_err());
    }

    #[test]
    fn missing_and_non_dem_files_name_the_file() {
        let missing = Path::new("/nonexistent/dem_xyz.tif");
        let e = read_dem(missing, None).unwrap_err();
        assert!(e.to_string().contains("dem_xyz.tif"), "{e}");
        let readme = repo_data("dem/README.md");
        let e = read_dem(&readme, None).unwrap_err();
        assert!(e.to_string().contains("README.md"), "{e}");
    }

    #[test]
    fn south_up_and_0_360_rasters_read_like_north_up_ones() {
        // Write the Mexico fixture south-up with longitudes 242°…274°.
        let src = repo_data("dem/mexico_etopo20.tif");
        let north = read_dem(&src, None).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let dst = dir.path().join("mexico_south_up.tif");
        {
            let drv = gdal::DriverManager::get_driver_by_name("GTiff").unwrap();
            let mut ds = drv
                .create_with_band_type::<f32, _>(&dst, north.cols, north.rows, 1)
                .unwrap();
            let dd = north.dlat_rad.to_degrees();
            let south_edge = north.lat_of_row(north.rows - 1).to_degrees() - 0.5 * dd;
            ds.set_geo_transform(&[242.0, north.dlon_rad.to_degrees(), 0.0, south_edge, 0.0, dd])
                .unwrap();
            ds.set_spatial_ref(&gdal::spatial_ref::SpatialRef::from_epsg(4326).unwrap())
                .unwrap();
            let mut flipped = Vec::with_capacity(north.heights_m.len());
            for r in (0..north.rows).rev() {
                flipped.extend_from_slice(&north.heights_m[r * north.cols..(r + 1) * north.cols]);
            }
            let mut buf = gdal::raster::Buffer::new((north.cols, north.rows), flipped);
            let mut band = ds.rasterband(1).unwrap();
            band.write((0, 0), (north.cols, north.rows), &mut buf)
                .unwrap();
        }
        let b = deg(18.0, 21.0, -100.0, -97.0);
        let a = read_dem(&src, Some(b)).unwrap();
        let s = read_dem(&dst, Some(b)).unwrap();
        assert_eq!((a.rows, a.cols), (s.rows, s.cols));
        assert_eq!(a.heights_m, s.heights_m);
        assert!((a.lat0_rad - s.lat0_rad).abs() < 1e-12);
        // Longitudes in the bounds' convention for both.
        assert!(
            (a.lon0_rad - s.lon0_rad).abs() < 1e-12,
            "{} {}",
            a.lon0_rad,
            s.lon0_rad
        );
        assert!(a.lon0_rad.to_degrees() < -99.0);
        // Mexico City plateau (gdallocationinfo: 1862.875 m at 98.6°W 19.0°N).
        assert_eq!(nearest(&s, 19.0, -98.6), 1862.875);
    }

    #[test]
    fn reads_etopo_netcdf_across_its_20e_seam_and_in_mexico() {
        let Some(path) = shared_data("dem/etopo20.cdf") else {
            return;
        };
        // 15°E…25°E straddles the file's first column (20°E).
        let g = read_dem(&path, Some(deg(40.0, 42.0, 15.0, 25.0))).unwrap();
        assert_eq!(g.cols, 32, "10° at 1/3° is 30 centres, plus one each side");
        assert!((g.lon0_rad.to_degrees() - (15.0 - 1.0 / 6.0)).abs() < 1e-4);
        let fixture = read_dem(
            &repo_data("dem/alps_italy_etopo20.tif"),
            Some(deg(40.0, 42.0, 15.0, 20.0)),
        )
        .unwrap();
        for r in 0..fixture.rows {
            for c in 0..fixture.cols {
                assert_eq!(
                    fixture.heights_m[r * fixture.cols + c],
                    g.heights_m[r * g.cols + c]
                );
            }
        }
        // Mexico: 98.6°W = 261.4°E in the file.
        // gdallocationinfo -wgs84 mexico_etopo20.tif -98.6 19.1 → 2417.875
        let m = read_dem(&path, Some(deg(18.5, 19.5, -99.0, -98.0))).unwrap();
        assert_eq!(nearest(&m, 19.1, -98.6), 2417.875);
        // Whole file: 1081 × 540, row 0 at the north.
        let all = read_dem(&path, None).unwrap();
        assert_eq!((all.rows, all.cols), (540, 1081));
        assert!(all.lat0_rad > 1.5);
    }

    #[test]
    fn seam_runs_split_in_two() {
        // A global 1° raster starting at 20°E, read over 15°E…25°E.
        let w = Window::new(
            361,
            180,
            20.0,
            1.0,
            90.0,
            -1.0,
            Some(deg(0.0, 1.0, 15.0, 25.0)),
        )
        .unwrap();
        assert_eq!(w.runs(), vec![(0, 354, 6), (6, 0, 6)]);
        assert!((w.lon0_deg - 14.5).abs() < 1e-12);
    }
}
