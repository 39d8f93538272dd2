//! The GDAL side of `issgeo reference build`: opening what a user
//! downloads (GeoTIFFs, plain images, HDF5 products such as NASA Black
//! Marble VNP46A4 h/v tiles) and writing luminance COGs and VRTs.
//!
//! The conversion itself (which bands mean what, sRGB decoding, scale
//! factors) is [`crate::texture::build`]'s; this module moves pixels.

use std::path::{Path, PathBuf};

use gdal::raster::{Buffer, RasterCreationOptions};
use gdal::spatial_ref::{AxisMappingStrategy, CoordTransform, SpatialRef};
use gdal::{Dataset, DatasetOptions, DriverManager, GdalOpenFlags, Metadata};

use super::raster::{GeoTransform, gdal_err, open_dataset};
use crate::{Error, Result};

/// The HDF5 file signature.
const HDF5_MAGIC: &[u8] = b"\x89HDF\r\n\x1a\n";

/// Layers of the NASA Black Marble products that hold night-time radiance,
/// in order of preference (VNP46A3/A4 composites, VNP46A2 daily, VNP46A1
/// at-sensor).
pub const RADIANCE_LAYERS: &[&str] = &[
    "AllAngle_Composite_Snow_Free",
    "NearNadir_Composite_Snow_Free",
    "OffNadir_Composite_Snow_Free",
    "AllAngle_Composite_Snow_Covered",
    "NearNadir_Composite_Snow_Covered",
    "OffNadir_Composite_Snow_Covered",
    "Gap_Filled_DNB_BRDF-Corrected_NTL",
    "DNB_BRDF-Corrected_NTL",
    "DNB_At_Sensor_Radiance_500m",
    "DNB_At_Sensor_Radiance",
];

/// One input raster opened for conversion.
pub struct BuildInput {
    ds: Dataset,
    /// The file (for messages).
    pub file: PathBuf,
    /// The HDF5 layer read, if the file has layers.
    pub layer: Option<String>,
    /// GDAL's driver ("GTiff", "JPEG", "PNG", "HDF5", …).
    pub driver: String,
    pub width: usize,
    pub height: usize,
    pub band_count: usize,
    /// GDAL data type of band 1 ("Byte", "UInt16", "Float32", …).
    pub data_type: String,
    /// The file's own geotransform (None when it has none).
    pub geotransform: Option<GeoTransform>,
    /// The CRS as WKT ("" when none).
    pub crs_wkt: String,
    /// Band 1's nodata value, or a `_FillValue` attribute.
    pub nodata: Option<f64>,
    /// Band 1's scale and offset (GDAL's, or `scale_factor` / `add_offset`
    /// attributes): value = raw · scale + offset.
    pub scale: Option<f64>,
    pub offset: Option<f64>,
    /// Dataset and band-1 metadata as (key, value).
    pub metadata: Vec<(String, String)>,
}

fn split_items(items: Option<Vec<String>>) -> Vec<(String, String)> {
    items
        .unwrap_or_default()
        .into_iter()
        .filter_map(|kv| {
            kv.split_once('=')
                .map(|(k, v)| (k.to_string(), v.trim().to_string()))
        })
        .collect()
}

/// The last path component of an HDF5 layer name (`HDF5:"f"://a/b/NAME`).
fn layer_leaf(name: &str) -> &str {
    name.rsplit(['/', ':']).next().unwrap_or(name)
}

impl BuildInput {
    /// Open `path` (an HDF5 file: its radiance layer — `layer`, or the
    /// first of [`RADIANCE_LAYERS`] it has).
    ///
    /// # Errors
    /// The file is missing or GDAL cannot read it; an HDF5 file without the
    /// layer (the message lists the layers it has).
    pub fn open(path: &Path, layer: Option<&str>) -> Result<BuildInput> {
        let mut head = [0u8; 8];
        let n = {
            use std::io::Read;
            std::fs::File::open(path)
                .and_then(|mut f| f.read(&mut head))
                .map_err(|e| Error::io(path, e))?
        };
        if head[..n].starts_with(HDF5_MAGIC) {
            return BuildInput::open_hdf5(path, layer);
        }
        if let Some(l) = layer {
            return Err(Error::param(
                "--layer",
                format!(
                    "{}: '{l}' given, but the file is not HDF5 (it has no layers)",
                    path.display()
                ),
            ));
        }
        let ds = open_dataset(path)?;
        BuildInput::from_dataset(ds, path, None)
    }

    fn open_hdf5(path: &Path, layer: Option<&str>) -> Result<BuildInput> {
        let open = |name: &str| {
            Dataset::open_ex(
                name,
                DatasetOptions {
                    open_flags: GdalOpenFlags::GDAL_OF_RASTER | GdalOpenFlags::GDAL_OF_READONLY,
                    allowed_drivers: Some(&["HDF5", "HDF5Image"]),
                    ..Default::default()
                },
            )
            .map_err(|e| gdal_err(path, e))
        };
        let top = open(&path.to_string_lossy())?;
        let subs: Vec<(String, String)> = split_items(top.metadata_domain("SUBDATASETS"))
            .into_iter()
            .filter(|(k, _)| k.ends_with("_NAME"))
            .collect();
        // A file with one 2-D dataset opens as that dataset.
        let names: Vec<String> = if subs.is_empty() {
            vec![top.description().unwrap_or_default()]
        } else {
            subs.into_iter().map(|(_, v)| v).collect()
        };
        let leaves: Vec<&str> = names.iter().map(|n| layer_leaf(n)).collect();
        let wanted: Vec<&str> = match layer {
            Some(l) => vec![l],
            None => RADIANCE_LAYERS.to_vec(),
        };
        let pick = wanted.iter().find_map(|w| {
            leaves
                .iter()
                .position(|l| l.eq_ignore_ascii_case(w))
                .map(|i| (i, *w))
        });
        let Some((i, leaf)) = pick else {
            return Err(Error::decode(
                path,
                format!(
                    "no radiance layer: the HDF5 file has {} (looked for {}); name one with \
                     --layer",
                    if leaves.is_empty() {
                        "no raster layer".to_string()
                    } else {
                        leaves.join(", ")
                    },
                    wanted.join(", ")
                ),
            ));
        };
        let ds = if names.len() == 1 && top.raster_count() > 0 {
            top
        } else {
            open(&names[i])?
        };
        let parent = path.to_path_buf();
        BuildInput::from_dataset(ds, &parent, Some(leaf.to_string()))
    }

    fn from_dataset(ds: Dataset, file: &Path, layer: Option<String>) -> Result<BuildInput> {
        let (width, height) = ds.raster_size();
        let band_count = ds.raster_count();
        if band_count == 0 || width == 0 || height == 0 {
            return Err(Error::decode(file, "the raster has no band or no pixel"));
        }
        let band = ds.rasterband(1).map_err(|e| gdal_err(file, e))?;
        let mut metadata = split_items(ds.metadata_domain(""));
        metadata.extend(split_items(band.metadata_domain("")));
        let find = |suffix: &str| -> Option<f64> {
            metadata
                .iter()
                .find(|(k, _)| {
                    k.to_ascii_lowercase()
                        .ends_with(&suffix.to_ascii_lowercase())
                })
                .and_then(|(_, v)| v.split_whitespace().next()?.parse::<f64>().ok())
        };
        let nodata = band.no_data_value().or_else(|| find("_FillValue"));
        let scale = band
            .scale()
            .filter(|s| *s != 1.0)
            .or_else(|| find("scale_factor"));
        let offset = band
            .offset()
            .filter(|o| *o != 0.0)
            .or_else(|| find("add_offset"));
        let geotransform = ds
            .geo_transform()
            .ok()
            .filter(|gt| *gt != [0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        Ok(BuildInput {
            driver: ds.driver().short_name(),
            data_type: band.band_type().name(),
            crs_wkt: ds.projection(),
            file: file.to_path_buf(),
            layer,
            width,
            height,
            band_count,
            geotransform,
            nodata,
            scale,
            offset,
            metadata,
            ds,
        })
    }

    /// A metadata value (dataset or band 1) whose key ends with `suffix`
    /// (case-insensitive), as a number.
    pub fn metadata_number(&self, suffix: &str) -> Option<f64> {
        let s = suffix.to_ascii_lowercase();
        self.metadata
            .iter()
            .find(|(k, _)| k.to_ascii_lowercase().ends_with(&s))
            .and_then(|(_, v)| v.split_whitespace().next()?.parse::<f64>().ok())
    }

    /// Rows `[y, y + h)` of bands `1..=bands`, full width, f32.
    pub fn read_rows(&self, y: usize, h: usize, bands: usize) -> Result<Vec<Vec<f32>>> {
        (1..=bands)
            .map(|b| {
                let band = self.ds.rasterband(b).map_err(|e| gdal_err(&self.file, e))?;
                band.read_as::<f32>((0, y as isize), (self.width, h), (self.width, h), None)
                    .map(|buf| buf.into_shape_and_vec().1)
                    .map_err(|e| gdal_err(&self.file, e))
            })
            .collect()
    }
}

/// A tiled single-band Float32 GeoTIFF written strip by strip (nodata NaN):
/// the luminance of one input before it becomes a COG.
pub struct LuminanceTiff {
    ds: Dataset,
    path: PathBuf,
    width: usize,
}

impl LuminanceTiff {
    /// Create it at `path` (a scratch file) with the geotransform and CRS
    /// (`crs_wkt`, EPSG:4326 when empty).
    pub fn create(
        path: &Path,
        width: usize,
        height: usize,
        geotransform: GeoTransform,
        crs_wkt: &str,
    ) -> Result<LuminanceTiff> {
        let driver = DriverManager::get_driver_by_name("GTiff").map_err(|e| gdal_err(path, e))?;
        let mut o = RasterCreationOptions::new();
        for (k, v) in [
            ("TILED", "YES"),
            ("BLOCKXSIZE", "512"),
            ("BLOCKYSIZE", "512"),
            ("COMPRESS", "ZSTD"),
            ("BIGTIFF", "IF_SAFER"),
        ] {
            o.set_name_value(k, v)
                .map_err(|e| Error::param("GeoTIFF option", e.to_string()))?;
        }
        let mut ds = driver
            .create_with_band_type_with_options::<f32, _>(path, width, height, 1, &o)
            .map_err(|e| gdal_err(path, e))?;
        ds.set_geo_transform(&geotransform)
            .map_err(|e| gdal_err(path, e))?;
        let srs = if crs_wkt.trim().is_empty() {
            SpatialRef::from_epsg(4326)
        } else {
            SpatialRef::from_wkt(crs_wkt)
        }
        .map_err(|e| gdal_err(path, e))?;
        ds.set_spatial_ref(&srs).map_err(|e| gdal_err(path, e))?;
        let mut band = ds.rasterband(1).map_err(|e| gdal_err(path, e))?;
        band.set_no_data_value(Some(f64::NAN))
            .map_err(|e| gdal_err(path, e))?;
        band.set_description("luminance")
            .map_err(|e| gdal_err(path, e))?;
        Ok(LuminanceTiff {
            ds,
            path: path.to_path_buf(),
            width,
        })
    }

    /// Write full-width rows starting at `y`.
    pub fn write_rows(&mut self, y: usize, rows: Vec<f32>) -> Result<()> {
        let h = rows.len() / self.width.max(1);
        let mut band = self.ds.rasterband(1).map_err(|e| gdal_err(&self.path, e))?;
        let mut buf = Buffer::new((self.width, h), rows);
        band.write((0, y as isize), (self.width, h), &mut buf)
            .map_err(|e| gdal_err(&self.path, e))
    }

    /// Flush and close.
    pub fn close(self) -> Result<()> {
        let path = self.path.clone();
        self.ds.close().map_err(|e| gdal_err(&path, e))
    }
}

/// Copy `src` (a luminance GeoTIFF) to a Cloud-Optimised GeoTIFF at `out`,
/// atomically: 512-px tiles, overviews by area averaging down to < 512 px;
/// DEFLATE with the floating-point predictor, or LERC (+ DEFLATE) with
/// `max_error` per texel when given.
pub fn write_luminance_cog(src: &Path, out: &Path, max_error: Option<f64>) -> Result<()> {
    let ds = open_dataset(src)?;
    let driver = DriverManager::get_driver_by_name("COG").map_err(|e| gdal_err(out, e))?;
    let mut o = RasterCreationOptions::new();
    let z = max_error.map(|z| format!("{z}"));
    let compression: Vec<(&str, &str)> = match &z {
        Some(z) => vec![("COMPRESS", "LERC_DEFLATE"), ("MAX_Z_ERROR", z.as_str())],
        None => vec![("COMPRESS", "DEFLATE"), ("PREDICTOR", "YES")],
    };
    for (k, v) in compression.into_iter().chain([
        ("BLOCKSIZE", "512"),
        ("RESAMPLING", "AVERAGE"),
        ("OVERVIEWS", "IGNORE_EXISTING"),
        ("BIGTIFF", "IF_SAFER"),
        ("NUM_THREADS", "ALL_CPUS"),
    ]) {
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

/// Copy the colour raster `input` (3 bands of 8-bit sRGB, placed by `gt`
/// in EPSG:4326) to a Cloud-Optimised GeoTIFF at `out`, atomically, with
/// JPEG tiles of `quality` (YCbCr), 512 px, and overviews by area
/// averaging of the sRGB codes: a compact reference to bundle or share.
/// Streams through a VRT: the input is never held whole.
pub fn write_srgb_jpeg_cog(
    input: &BuildInput,
    gt: GeoTransform,
    out: &Path,
    quality: u8,
) -> Result<()> {
    let file = &input.file;
    let vrt_driver = DriverManager::get_driver_by_name("VRT").map_err(|e| gdal_err(out, e))?;
    let mut vrt = input
        .ds
        .create_copy(&vrt_driver, "", &RasterCreationOptions::new())
        .map_err(|e| gdal_err(file, e))?;
    vrt.set_geo_transform(&gt).map_err(|e| gdal_err(file, e))?;
    let wkt = SpatialRef::from_epsg(4326)
        .and_then(|s| s.to_wkt())
        .map_err(|e| gdal_err(out, e))?;
    vrt.set_projection(&wkt).map_err(|e| gdal_err(file, e))?;
    let driver = DriverManager::get_driver_by_name("COG").map_err(|e| gdal_err(out, e))?;
    let mut o = RasterCreationOptions::new();
    let q = quality.to_string();
    for (k, v) in [
        ("COMPRESS", "JPEG"),
        ("QUALITY", q.as_str()),
        ("BLOCKSIZE", "512"),
        ("RESAMPLING", "AVERAGE"),
        ("OVERVIEWS", "IGNORE_EXISTING"),
        ("BIGTIFF", "IF_SAFER"),
        ("NUM_THREADS", "ALL_CPUS"),
    ] {
        o.set_name_value(k, v)
            .map_err(|e| Error::param("COG option", e.to_string()))?;
    }
    crate::io::write_atomic(out, |tmp| {
        let copy = vrt
            .create_copy(&driver, tmp, &o)
            .map_err(|e| gdal_err(out, e))?;
        copy.close().map_err(|e| gdal_err(out, e))
    })
}

/// Reproject the GeoTIFF `src` (any CRS GDAL knows) to EPSG:4326 lon/lat
/// into a new luminance GeoTIFF at `dst` (bilinear), on a grid of square
/// degree pixels as fine as the source's finest pixel at its centre.
/// Returns the new geotransform and size.
pub fn reproject_to_lonlat(src: &Path, dst: &Path) -> Result<(GeoTransform, usize, usize)> {
    let ds = open_dataset(src)?;
    let (w, h) = ds.raster_size();
    let gt = ds.geo_transform().map_err(|e| gdal_err(src, e))?;
    let mut from = SpatialRef::from_wkt(&ds.projection()).map_err(|e| gdal_err(src, e))?;
    let mut to = SpatialRef::from_epsg(4326).map_err(|e| gdal_err(src, e))?;
    from.set_axis_mapping_strategy(AxisMappingStrategy::TraditionalGisOrder);
    to.set_axis_mapping_strategy(AxisMappingStrategy::TraditionalGisOrder);
    let ct = CoordTransform::new(&from, &to).map_err(|e| gdal_err(src, e))?;
    let xs = [gt[0], gt[0] + w as f64 * gt[1] + h as f64 * gt[2]];
    let ys = [gt[3], gt[3] + w as f64 * gt[4] + h as f64 * gt[5]];
    let b = ct
        .transform_bounds(
            &[
                xs[0].min(xs[1]),
                ys[0].min(ys[1]),
                xs[0].max(xs[1]),
                ys[0].max(ys[1]),
            ],
            21,
        )
        .map_err(|e| gdal_err(src, e))?;
    // The size of one source pixel at the centre, in degrees.
    let (cx, cy) = (
        gt[0] + 0.5 * w as f64 * gt[1] + 0.5 * h as f64 * gt[2],
        gt[3] + 0.5 * w as f64 * gt[4] + 0.5 * h as f64 * gt[5],
    );
    let mut px = [cx, cx + gt[1], cx + gt[2]];
    let mut py = [cy, cy + gt[4], cy + gt[5]];
    ct.transform_coords(&mut px, &mut py, &mut [])
        .map_err(|e| gdal_err(src, e))?;
    let step = |i: usize| ((px[i] - px[0]).powi(2) + (py[i] - py[0]).powi(2)).sqrt();
    let d = step(1).min(step(2));
    if !(d.is_finite() && d > 0.0) || !b.iter().all(|v| v.is_finite()) {
        return Err(Error::decode(
            src,
            "cannot place the raster in EPSG:4326 (its corners do not transform)",
        ));
    }
    let (ow, oh) = (
        (((b[2] - b[0]) / d).ceil() as usize).max(1),
        (((b[3] - b[1]) / d).ceil() as usize).max(1),
    );
    let ogt = [b[0], d, 0.0, b[3], 0.0, -d];
    let out = LuminanceTiff::create(dst, ow, oh, ogt, "")?;
    // Start from no data everywhere: GDAL writes only where the source maps.
    let nan_rows = 256usize;
    let mut out = out;
    let mut y = 0;
    while y < oh {
        let n = nan_rows.min(oh - y);
        out.write_rows(y, vec![f32::NAN; ow * n])?;
        y += n;
    }
    out.close()?;
    let target = Dataset::open_ex(
        dst,
        DatasetOptions {
            open_flags: GdalOpenFlags::GDAL_OF_RASTER | GdalOpenFlags::GDAL_OF_UPDATE,
            ..Default::default()
        },
    )
    .map_err(|e| gdal_err(dst, e))?;
    gdal::raster::reproject(&ds, &target).map_err(|e| gdal_err(src, e))?;
    target.close().map_err(|e| gdal_err(dst, e))?;
    Ok((ogt, ow, oh))
}

/// The CRS of `wkt`: None for EPSG:4326-like lon/lat degrees of the Earth,
/// Some(name) for one to reproject; an error for one GDAL cannot place.
pub fn crs_needs_reprojection(wkt: &str, file: &Path) -> Result<Option<String>> {
    if wkt.trim().is_empty() {
        return Ok(None);
    }
    let srs = SpatialRef::from_wkt(wkt).map_err(|e| {
        Error::decode(
            file,
            format!("unknown CRS ({e}); give the raster in EPSG:4326"),
        )
    })?;
    let name = srs.name().unwrap_or_default();
    if srs.is_projected() {
        return Ok(Some(name));
    }
    if !srs.is_geographic() {
        return Err(Error::decode(
            file,
            format!(
                "the CRS \"{name}\" is neither geographic nor projected: GDAL cannot warp it to EPSG:4326"
            ),
        ));
    }
    if let Ok(a) = srs.semi_major() {
        if !(6.3e6..6.4e6).contains(&a) {
            return Err(Error::decode(
                file,
                format!("the CRS \"{name}\" has a semi-major axis of {a:.0} m: not the Earth"),
            ));
        }
    }
    Ok(None)
}

/// Write the VRT `out` over `sources` (single-band lon/lat rasters, e.g.
/// the COGs of a build), atomically, at the finest source's resolution over
/// the union of their extents: later sources are drawn over earlier ones
/// (give them coarse to fine), their no-data (NaN) pixels let the ones
/// below show. Each source says how it is resampled (GDAL honours it on
/// every read): "average" for sources at the VRT's resolution, whose
/// overviews then give exact reductions; "bilinear" for coarser ones,
/// interpolated where the VRT is read finer than they are and filtered
/// (GDAL widens the kernel) where it is read coarser. Source paths are
/// relative to the VRT when they lie under its folder.
pub fn write_reference_vrt(out: &Path, sources: &[PathBuf]) -> Result<()> {
    if sources.is_empty() {
        return Err(Error::no_data(format!(
            "{}: no raster to put in the VRT",
            out.display()
        )));
    }
    struct Src {
        path: PathBuf,
        w: usize,
        h: usize,
        gt: GeoTransform,
    }
    let mut srcs = Vec::new();
    for p in sources {
        let ds = open_dataset(p)?;
        let (w, h) = ds.raster_size();
        let gt = ds.geo_transform().map_err(|e| gdal_err(p, e))?;
        if ds.raster_count() != 1 || !(gt[1] > 0.0 && gt[5] < 0.0 && gt[2] == 0.0 && gt[4] == 0.0) {
            return Err(Error::decode(
                p,
                "a VRT source must be one north-up band (a COG of `issgeo reference build`)",
            ));
        }
        srcs.push(Src {
            path: p.clone(),
            w,
            h,
            gt,
        });
    }
    let dx = srcs.iter().map(|s| s.gt[1]).fold(f64::INFINITY, f64::min);
    let dy = srcs.iter().map(|s| -s.gt[5]).fold(f64::INFINITY, f64::min);
    let x0 = srcs.iter().map(|s| s.gt[0]).fold(f64::INFINITY, f64::min);
    let x1 = srcs
        .iter()
        .map(|s| s.gt[0] + s.w as f64 * s.gt[1])
        .fold(f64::NEG_INFINITY, f64::max);
    let y1 = srcs
        .iter()
        .map(|s| s.gt[3])
        .fold(f64::NEG_INFINITY, f64::max);
    let y0 = srcs
        .iter()
        .map(|s| s.gt[3] + s.h as f64 * s.gt[5])
        .fold(f64::INFINITY, f64::min);
    let (w, h) = (
        ((x1 - x0) / dx).round().max(1.0) as usize,
        ((y1 - y0) / dy).round().max(1.0) as usize,
    );
    let wkt = SpatialRef::from_epsg(4326)
        .and_then(|s| s.to_wkt())
        .map_err(|e| gdal_err(out, e))?;
    let esc = |t: &str| {
        t.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;")
            .replace('"', "&quot;")
    };
    let dir = out.parent().unwrap_or(Path::new(""));
    let mut xml = format!(
        "<VRTDataset rasterXSize=\"{w}\" rasterYSize=\"{h}\">\n  <SRS dataAxisToSRSAxisMapping=\"2,1\">{}</SRS>\n  <GeoTransform>{x0:.17e}, {dx:.17e}, 0, {y1:.17e}, 0, {:.17e}</GeoTransform>\n  <VRTRasterBand dataType=\"Float32\" band=\"1\">\n    <NoDataValue>nan</NoDataValue>\n    <Description>luminance</Description>\n",
        esc(&wkt),
        -dy
    );
    for s in &srcs {
        let (name, relative) = match s.path.strip_prefix(dir) {
            Ok(r) if !dir.as_os_str().is_empty() => (r.to_path_buf(), 1),
            _ => (s.path.clone(), 0),
        };
        let same_res = (s.gt[1] / dx - 1.0).abs() < 0.01 && (-s.gt[5] / dy - 1.0).abs() < 0.01;
        xml.push_str(&format!(
            "    <ComplexSource resampling=\"{}\">\n      <SourceFilename relativeToVRT=\"{relative}\">{}</SourceFilename>\n      <SourceBand>1</SourceBand>\n      <SourceProperties RasterXSize=\"{}\" RasterYSize=\"{}\" DataType=\"Float32\" BlockXSize=\"512\" BlockYSize=\"512\" />\n      <SrcRect xOff=\"0\" yOff=\"0\" xSize=\"{}\" ySize=\"{}\" />\n      <DstRect xOff=\"{:.10}\" yOff=\"{:.10}\" xSize=\"{:.10}\" ySize=\"{:.10}\" />\n      <NODATA>nan</NODATA>\n    </ComplexSource>\n",
            if same_res { "average" } else { "bilinear" },
            esc(&name.to_string_lossy()),
            s.w,
            s.h,
            s.w,
            s.h,
            (s.gt[0] - x0) / dx,
            (y1 - s.gt[3]) / dy,
            s.w as f64 * s.gt[1] / dx,
            s.h as f64 * -s.gt[5] / dy,
        ));
    }
    xml.push_str("  </VRTRasterBand>\n</VRTDataset>\n");
    crate::io::write_bytes_atomic(out, xml.as_bytes())?;
    // GDAL must read what was written.
    open_dataset(out).map(|_| ())
}

/// Test fixtures: an HDF5 file (netCDF-4, which is HDF5 underneath, as
/// GDAL writes it) with one 2-D UInt16 variable `var`, its fill value and
/// scale factor, and global attributes `globals`.
#[cfg(test)]
pub(crate) fn write_hdf5_fixture(
    path: &Path,
    w: usize,
    h: usize,
    var: &str,
    data: &[u16],
    fill: u16,
    scale: f64,
    globals: &[(&str, &str)],
) {
    let mem = DriverManager::get_driver_by_name("MEM").unwrap();
    let mut ds = mem.create_with_band_type::<u16, _>("", w, h, 1).unwrap();
    for (k, v) in globals {
        ds.set_metadata_item(&format!("NC_GLOBAL#{k}"), v, "")
            .unwrap();
    }
    {
        let mut band = ds.rasterband(1).unwrap();
        let mut buf = Buffer::new((w, h), data.to_vec());
        band.write((0, 0), (w, h), &mut buf).unwrap();
        band.set_metadata_item("NETCDF_VARNAME", var, "").unwrap();
        band.set_no_data_value(Some(f64::from(fill))).unwrap();
        band.set_scale(scale).unwrap();
    }
    let nc = DriverManager::get_driver_by_name("netCDF").unwrap();
    let mut o = RasterCreationOptions::new();
    o.set_name_value("FORMAT", "NC4").unwrap();
    // Row 0 north, as the Black Marble products store it (the netCDF
    // writer's default is south first).
    o.set_name_value("WRITE_BOTTOMUP", "NO").unwrap();
    // Written as .nc (GDAL reopens what it wrote by its name), then named
    // as the product is.
    let tmp = path.with_extension("nc");
    ds.create_copy(&nc, &tmp, &o).unwrap().close().unwrap();
    std::fs::rename(&tmp, path).unwrap();
}
