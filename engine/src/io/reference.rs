//! Night-lights references through GDAL: what a raster is (size, placement,
//! bands, CRS) and its pixels by window and overview level.
//!
//! A reference must be north-up in a geographic CRS of the Earth (EPSG:4326
//! or any lon/lat CRS; datums differ by at most ~200 m, below a texel of
//! any night-lights product), or a 2:1 image without georeferencing, taken
//! as global plate carrée (the Black Marble JPEGs). Anything else — a
//! projected CRS, an unknown or non-Earth one — is refused with the file
//! and the CRS named; `issgeo reference build` reprojects projected
//! rasters.

use std::path::{Path, PathBuf};

use gdal::Dataset;
use gdal::raster::{GdalDataType, ResampleAlg};
use gdal::spatial_ref::SpatialRef;

use super::raster::{GeoTransform, gdal_err, open_dataset};
use crate::{Error, Result};

/// What the bands of a reference hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BandLayout {
    /// Band 1 is linear luminance or radiance, taken as it is; a second band
    /// is alpha (0 = no data).
    Luminance { alpha: bool },
    /// Bands 1–3 are sRGB codes of `bits` bits (8 or 16); a fourth band is
    /// alpha.
    Srgb { bits: u32, alpha: bool },
}

impl BandLayout {
    /// Number of bands this layout reads.
    pub fn band_count(&self) -> usize {
        match *self {
            BandLayout::Luminance { alpha } => 1 + usize::from(alpha),
            BandLayout::Srgb { alpha, .. } => 3 + usize::from(alpha),
        }
    }
}

/// A reference raster as GDAL sees it (no pixels read).
#[derive(Clone, Debug, PartialEq)]
pub struct RasterInfo {
    pub path: PathBuf,
    /// GDAL's driver (e.g. "GTiff", "VRT", "JPEG").
    pub driver: String,
    pub width: usize,
    pub height: usize,
    /// North-up, degrees, pixel-is-area.
    pub geotransform: GeoTransform,
    /// No georeferencing and 2:1: taken as global from (−180°, 90°).
    pub assumed_global: bool,
    pub layout: BandLayout,
    /// Nodata value of band 1, if any.
    pub nodata: Option<f64>,
    /// Overview levels of band 1 (0 for a plain GeoTIFF or a VRT).
    pub overviews: usize,
    /// GDAL's data type of band 1 ("Byte", "Float32", …).
    pub data_type: String,
    /// A VRT whose every source says how it is resampled (`resampling=`,
    /// as `issgeo reference build` and `gdalbuildvrt -r` write): reduced
    /// reads let the sources reduce themselves from their overviews.
    /// Without it GDAL averages a reduced VRT read from full resolution —
    /// right, but slow for a large VRT.
    pub vrt_sources_resample: bool,
}

impl RasterInfo {
    /// Whether the columns span the whole circle of longitude.
    pub fn wraps(&self) -> bool {
        let span = self.geotransform[1] * self.width as f64;
        (span - 360.0).abs() <= 1e-6 * self.geotransform[1]
    }
}

/// The layout of `ds`'s bands, or a decode error naming the file.
fn band_layout(ds: &Dataset, path: &Path) -> Result<BandLayout> {
    let count = ds.raster_count();
    let band_type = |b: usize| -> Result<GdalDataType> {
        Ok(ds.rasterband(b).map_err(|e| gdal_err(path, e))?.band_type())
    };
    match count {
        0 => Err(Error::decode(path, "the raster has no band")),
        1 | 2 => Ok(BandLayout::Luminance { alpha: count == 2 }),
        3 | 4 => {
            let bits = match band_type(1)? {
                GdalDataType::UInt8 => 8,
                GdalDataType::UInt16 => 16,
                other => {
                    return Err(Error::decode(
                        path,
                        format!(
                            "{count} bands of {other:?}: a colour reference must be 8- or 16-bit \
                             sRGB (or give one band of linear luminance)"
                        ),
                    ));
                }
            };
            Ok(BandLayout::Srgb {
                bits,
                alpha: count == 4,
            })
        }
        n => Err(Error::decode(
            path,
            format!(
                "{n} bands: a reference needs 1 (linear luminance, + alpha) or 3–4 (sRGB + alpha)"
            ),
        )),
    }
}

/// The geotransform of a reference (degrees, north-up), checking its CRS;
/// a 2:1 raster without georeferencing is taken as global (second value
/// true).
///
/// # Errors
/// No geotransform and not 2:1; not north-up; a CRS that is projected,
/// local, unknown to GDAL or not the Earth's — each message names the file
/// and the CRS.
pub(crate) fn reference_geotransform(ds: &Dataset, path: &Path) -> Result<(GeoTransform, bool)> {
    let (w, h) = ds.raster_size();
    let wkt = ds.projection();
    let gt = match ds.geo_transform() {
        Ok(gt) if gt != [0.0, 1.0, 0.0, 0.0, 0.0, 1.0] => Some(gt),
        _ => None,
    };
    if !wkt.trim().is_empty() {
        check_crs(&wkt, path)?;
    }
    let Some(gt) = gt else {
        if w == 2 * h && h > 0 {
            let gt = [-180.0, 360.0 / w as f64, 0.0, 90.0, 0.0, -180.0 / h as f64];
            return Ok((gt, true));
        }
        return Err(Error::decode(
            path,
            format!(
                "no georeferencing, and at {w}×{h} px it is not a 2:1 global plate carrée grid: \
                 give a GeoTIFF in EPSG:4326, or the bounds to `issgeo reference build --bounds`"
            ),
        ));
    };
    if !(gt[1] > 0.0 && gt[5] < 0.0 && gt[2] == 0.0 && gt[4] == 0.0) {
        return Err(Error::decode(
            path,
            format!(
                "geotransform {gt:?} is not north-up (need [x0, dx > 0, 0, y0, 0, dy < 0]): \
                 warp it with `issgeo reference build`"
            ),
        ));
    }
    Ok((gt, false))
}

/// A CRS usable as lon/lat degrees on the Earth, or an error naming it.
fn check_crs(wkt: &str, path: &Path) -> Result<()> {
    let short = |s: &str| -> String {
        let s = s.split_whitespace().collect::<Vec<_>>().join(" ");
        if s.chars().count() > 120 {
            format!("{}…", s.chars().take(120).collect::<String>())
        } else {
            s
        }
    };
    let srs = SpatialRef::from_wkt(wkt).map_err(|e| {
        Error::decode(
            path,
            format!(
                "unknown CRS ({e}): \"{}\"; a reference must be in EPSG:4326",
                short(wkt)
            ),
        )
    })?;
    let name = srs.name().unwrap_or_else(|| short(wkt));
    if srs.is_projected() {
        return Err(Error::decode(
            path,
            format!(
                "the CRS \"{name}\" is projected; a reference must be in EPSG:4326 (lon/lat): \
                 `issgeo reference build` reprojects it (or gdalwarp -t_srs EPSG:4326)"
            ),
        ));
    }
    if !srs.is_geographic() {
        return Err(Error::decode(
            path,
            format!(
                "the CRS \"{name}\" is not a geographic (lon/lat) CRS GDAL can place on the \
                 Earth; a reference must be in EPSG:4326"
            ),
        ));
    }
    // A lon/lat CRS of another body (the Moon, Mars) is not the Earth's.
    if let Ok(a) = srs.semi_major() {
        if !(6.3e6..6.4e6).contains(&a) {
            return Err(Error::decode(
                path,
                format!(
                    "the CRS \"{name}\" has a semi-major axis of {a:.0} m: not the Earth; a \
                     reference must be in EPSG:4326"
                ),
            ));
        }
    }
    Ok(())
}

/// What GDAL says about a reference raster (see [`RasterInfo`]).
///
/// # Errors
/// The file is missing or not a raster GDAL reads; its bands, CRS or
/// geotransform are not a reference's (see [`BandLayout`]).
pub fn reference_info(path: &Path) -> Result<RasterInfo> {
    WindowReader::open(path).map(|r| r.info)
}

/// An open reference raster, reading windows at any resolution. Not
/// shared between threads (a GDAL dataset is not); open one per task.
pub struct WindowReader {
    ds: Dataset,
    info: RasterInfo,
}

impl WindowReader {
    /// Open `path` and check it is a reference ([`reference_info`]).
    pub fn open(path: &Path) -> Result<WindowReader> {
        let ds = open_dataset(path)?;
        let (width, height) = ds.raster_size();
        let (geotransform, assumed_global) = reference_geotransform(&ds, path)?;
        let layout = band_layout(&ds, path)?;
        let band = ds.rasterband(1).map_err(|e| gdal_err(path, e))?;
        let info = RasterInfo {
            path: path.to_path_buf(),
            driver: ds.driver().short_name(),
            width,
            height,
            geotransform,
            assumed_global,
            layout,
            nodata: band.no_data_value(),
            overviews: band.overview_count().map_or(0, |n| n.max(0) as usize),
            data_type: band.band_type().name(),
            vrt_sources_resample: false,
        };
        let mut info = info;
        if info.driver == "VRT" {
            info.vrt_sources_resample = vrt_sources_resample(path);
        }
        Ok(WindowReader { ds, info })
    }

    pub fn info(&self) -> &RasterInfo {
        &self.info
    }

    /// The level-0 pixels `[x, x + w) × [y, y + h)` (inside the raster)
    /// of every band of the layout, resampled to `out_w` × `out_h` by area
    /// averaging (GDAL uses the overviews that fit; nodata is left out of
    /// the averages), row-major f32; at full resolution, bilinear.
    ///
    /// # Errors
    /// A window outside the raster or an empty one; GDAL failing to read
    /// (a corrupt or missing tile: the message names the file GDAL names,
    /// and for a VRT the source that fails).
    pub fn read(
        &self,
        x: usize,
        y: usize,
        w: usize,
        h: usize,
        out_w: usize,
        out_h: usize,
    ) -> Result<Vec<Vec<f32>>> {
        let path = &self.info.path;
        if w == 0
            || h == 0
            || out_w == 0
            || out_h == 0
            || x + w > self.info.width
            || y + h > self.info.height
        {
            return Err(Error::param(
                "reference window",
                format!(
                    "{}: pixels {x}..{} × {y}..{} to {out_w}×{out_h} of a {}×{} raster",
                    path.display(),
                    x + w,
                    y + h,
                    self.info.width,
                    self.info.height
                ),
            ));
        }
        // Reduced: area averages (a VRT whose sources carry their own
        // resampling passes the request down to them, where nearest lets
        // each source's alg choose). At full resolution a plain raster is
        // copied as it is; bilinear only matters for the sources of a VRT
        // that are coarser than it and carry no alg of their own.
        let alg = if out_w < w || out_h < h {
            if self.info.vrt_sources_resample {
                ResampleAlg::NearestNeighbour
            } else {
                ResampleAlg::Average
            }
        } else {
            ResampleAlg::Bilinear
        };
        let mut bands = Vec::with_capacity(self.info.layout.band_count());
        for b in 1..=self.info.layout.band_count() {
            let band = self.ds.rasterband(b).map_err(|e| gdal_err(path, e))?;
            let buf = band
                .read_as::<f32>((x as isize, y as isize), (w, h), (out_w, out_h), Some(alg))
                .map_err(|e| self.read_error(e, (x, y, w, h)))?;
            bands.push(buf.into_shape_and_vec().1);
        }
        Ok(bands)
    }

    /// A failed read, with the failing source of a VRT named when one of
    /// its files cannot be opened or read where the window overlaps it.
    fn read_error(
        &self,
        e: gdal::errors::GdalError,
        window: (usize, usize, usize, usize),
    ) -> Error {
        let path = &self.info.path;
        let mut message = e.to_string();
        if self.info.driver == "VRT" {
            if let Some(bad) = failing_vrt_source(path, &self.info, window) {
                message = format!("source {bad}; {message}");
            }
        }
        Error::Gdal {
            path: path.to_path_buf(),
            message: format!(
                "reading pixels {}..{} × {}..{}: {message}",
                window.0,
                window.0 + window.2,
                window.1,
                window.1 + window.3
            ),
        }
    }
}

/// Whether every source of the VRT at `path` declares its resampling.
fn vrt_sources_resample(path: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(path) else {
        return false;
    };
    let mut n = 0;
    for tag in [
        "<SimpleSource",
        "<ComplexSource",
        "<AveragedSource",
        "<KernelFilteredSource",
    ] {
        for (i, _) in text.match_indices(tag) {
            n += 1;
            let end = text[i..].find('>').map_or(text.len(), |e| i + e);
            if !text[i..end].contains("resampling=") {
                return false;
            }
        }
    }
    n > 0
}

/// The source files named in a VRT (`<SourceFilename>`), resolved against
/// the VRT's folder when marked relative.
pub fn vrt_sources(vrt: &Path) -> Vec<PathBuf> {
    let Ok(text) = std::fs::read_to_string(vrt) else {
        return Vec::new();
    };
    let dir = vrt.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    let mut rest = text.as_str();
    while let Some(start) = rest.find("<SourceFilename") {
        rest = &rest[start..];
        let Some(close) = rest.find('>') else { break };
        let tag = &rest[..close];
        let relative = tag.contains("relativeToVRT=\"1\"");
        let Some(end) = rest.find("</SourceFilename>") else {
            break;
        };
        let name = rest[close + 1..end].trim();
        let p = if relative {
            dir.join(name)
        } else {
            PathBuf::from(name)
        };
        if !out.contains(&p) {
            out.push(p);
        }
        rest = &rest[end..];
    }
    out
}

/// The first source of a VRT that cannot be opened, or whose part under
/// the level-0 `window` of the VRT cannot be read (as text for a message).
fn failing_vrt_source(
    vrt: &Path,
    info: &RasterInfo,
    window: (usize, usize, usize, usize),
) -> Option<String> {
    let g = info.geotransform;
    let (lon0, lat1) = (g[0] + window.0 as f64 * g[1], g[3] + window.1 as f64 * g[5]);
    let (lon1, lat0) = (lon0 + window.2 as f64 * g[1], lat1 + window.3 as f64 * g[5]);
    for src in vrt_sources(vrt) {
        let ds = match open_dataset(&src) {
            Ok(ds) => ds,
            Err(e) => return Some(format!("{} ({e})", src.display())),
        };
        let Ok(sg) = ds.geo_transform() else { continue };
        let (sw, sh) = ds.raster_size();
        let col = |lon: f64| (lon - sg[0]) / sg[1];
        let row = |lat: f64| (lat - sg[3]) / sg[5];
        let c0 = col(lon0).floor().max(0.0);
        let c1 = col(lon1).ceil().min(sw as f64);
        let r0 = row(lat1).floor().max(0.0);
        let r1 = row(lat0).ceil().min(sh as f64);
        if !(c1 > c0 && r1 > r0) {
            continue;
        }
        let (cw, rh) = ((c1 - c0) as usize, (r1 - r0) as usize);
        for b in 1..=ds.raster_count() {
            let read = ds.rasterband(b).and_then(|band| {
                band.read_as::<f32>((c0 as isize, r0 as isize), (cw, rh), (cw, rh), None)
            });
            if let Err(e) = read {
                return Some(format!("{} ({e})", src.display()));
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn info_of_a_geotiff_and_of_a_plain_image() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.tif");
        let gt = [10.0, 0.5, 0.0, 50.0, 0.0, -0.5];
        let v: Vec<f32> = (0..40 * 20).map(|k| k as f32).collect();
        crate::io::write_geotiff_f32(&p, 40, 20, &[&v], &["l"], Some(gt), Some(4326)).unwrap();
        let i = reference_info(&p).unwrap();
        assert_eq!((i.width, i.height, i.geotransform), (40, 20, gt));
        assert_eq!(i.layout, BandLayout::Luminance { alpha: false });
        assert!(!i.assumed_global && !i.wraps());
        let r = WindowReader::open(&p).unwrap();
        // A 2× reduction is the 2×2 mean.
        let b = r.read(2, 4, 4, 2, 2, 1).unwrap();
        let m = |c: usize, row: usize| v[row * 40 + c];
        let want = 0.25 * (m(2, 4) + m(3, 4) + m(2, 5) + m(3, 5));
        assert!((b[0][0] - want).abs() < 1e-4, "{} vs {want}", b[0][0]);
        assert!(r.read(38, 0, 4, 1, 4, 1).is_err());
        let png = dir.path().join("g.png");
        image::RgbImage::new(64, 32).save(&png).unwrap();
        let g = reference_info(&png).unwrap();
        assert!(g.assumed_global && g.wraps());
        assert_eq!(
            g.layout,
            BandLayout::Srgb {
                bits: 8,
                alpha: false
            }
        );
    }

    #[test]
    fn projected_local_and_unknown_crs_are_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let v = vec![1.0f32; 16];
        let gt = [0.0, 1000.0, 0.0, 0.0, 0.0, -1000.0];
        let p = dir.path().join("merc.tif");
        crate::io::write_geotiff_f32(&p, 4, 4, &[&v], &[], Some(gt), Some(3857)).unwrap();
        let e = reference_info(&p).unwrap_err().to_string();
        assert!(
            e.contains("merc.tif") && e.contains("projected") && e.contains("Mercator"),
            "{e}"
        );
        // An engineering (local) CRS.
        let local = dir.path().join("local.tif");
        write_with_wkt(&local, r#"LOCAL_CS["bench frame",UNIT["metre",1]]"#);
        let e = reference_info(&local).unwrap_err().to_string();
        assert!(e.contains("local.tif") && e.contains("bench frame"), "{e}");
    }

    fn write_with_wkt(path: &Path, wkt: &str) {
        let driver = gdal::DriverManager::get_driver_by_name("GTiff").unwrap();
        let mut ds = driver
            .create_with_band_type::<f32, _>(path, 4, 4, 1)
            .unwrap();
        ds.set_geo_transform(&[0.0, 1.0, 0.0, 4.0, 0.0, -1.0])
            .unwrap();
        ds.set_projection(wkt).unwrap();
        ds.close().unwrap();
    }
}
