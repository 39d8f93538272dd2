//! GDAL virtual rasters (VRT) that point at a photo and carry what GDAL
//! needs to redo a georeferencing: a GCP list (`gdalwarp -tps`, QGIS'
//! georeferencer) or geolocation arrays (`gdalwarp -geoloc`).
//!
//! The VRTs are plain XML written by this module; GDAL is used only to read
//! the size and band layout of the source so that the VRT describes it
//! exactly (a VRT whose size differs from its source silently resamples).
//!
//! Paths: the photo is referenced relative to the VRT when both are in the
//! same folder tree (the experiment directory can then be moved), else by
//! its absolute path. GDAL resolves the geolocation datasets
//! (`X_DATASET`/`Y_DATASET`) relative to the current directory, not to the
//! VRT, so those are always absolute.

use std::fmt::Write as _;
use std::path::{Component, Path, PathBuf};

use gdal::Dataset;
use gdal::spatial_ref::SpatialRef;

use crate::warp::Gcp;
use crate::{Error, Result};

/// Size and band layout of a raster as GDAL sees it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RasterLayout {
    pub width: usize,
    pub height: usize,
    /// GDAL data type name of each band ("Byte", "Float32", …).
    pub band_types: Vec<String>,
    /// GDAL colour interpretation name of each band ("Red", "Gray", …).
    pub color_interps: Vec<String>,
}

use super::raster::{gdal_err, open_dataset};

/// Opens `path` with GDAL and reads its size and band layout.
pub fn raster_layout(path: &Path) -> Result<RasterLayout> {
    let ds = open_dataset(path)?;
    let (width, height) = ds.raster_size();
    let mut band_types = Vec::new();
    let mut color_interps = Vec::new();
    for b in 1..=ds.raster_count() {
        let band = ds.rasterband(b).map_err(|e| gdal_err(path, e))?;
        band_types.push(band.band_type().name());
        color_interps.push(band.color_interpretation().name());
    }
    if band_types.is_empty() {
        return Err(Error::decode(path, "the raster has no band"));
    }
    Ok(RasterLayout {
        width,
        height,
        band_types,
        color_interps,
    })
}

/// XML text escaping for attribute values and element text.
fn xml_escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            _ => o.push(c),
        }
    }
    o
}

fn absolute(path: &Path) -> Result<PathBuf> {
    std::fs::canonicalize(path).map_err(|e| Error::io(path, e))
}

/// `target` relative to the folder of `vrt` when possible (both made
/// absolute first), else `None`.
fn relative_to_vrt(vrt: &Path, target: &Path) -> Result<Option<PathBuf>> {
    let target = absolute(target)?;
    let vrt_dir = match vrt.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(p) => absolute(p)?,
        None => absolute(Path::new("."))?,
    };
    let t: Vec<Component> = target.components().collect();
    let d: Vec<Component> = vrt_dir.components().collect();
    let common = t.iter().zip(&d).take_while(|(a, b)| a == b).count();
    // Only the root in common: an absolute path is clearer.
    if common <= 1 {
        return Ok(None);
    }
    let mut rel = PathBuf::new();
    for _ in common..d.len() {
        rel.push("..");
    }
    for c in &t[common..] {
        rel.push(c.as_os_str());
    }
    Ok(Some(rel))
}

/// `<SourceFilename …>` element for `source` as seen from `vrt`.
fn source_filename(vrt: &Path, source: &Path) -> Result<String> {
    Ok(match relative_to_vrt(vrt, source)? {
        Some(rel) => format!(
            "<SourceFilename relativeToVRT=\"1\">{}</SourceFilename>",
            xml_escape(&rel.to_string_lossy())
        ),
        None => format!(
            "<SourceFilename relativeToVRT=\"0\">{}</SourceFilename>",
            xml_escape(&absolute(source)?.to_string_lossy())
        ),
    })
}

/// The `<VRTRasterBand>` elements that pass every band of `source` through.
fn passthrough_bands(vrt: &Path, source: &Path, layout: &RasterLayout) -> Result<String> {
    let src = source_filename(vrt, source)?;
    let mut s = String::new();
    for (i, (ty, ci)) in layout
        .band_types
        .iter()
        .zip(&layout.color_interps)
        .enumerate()
    {
        let b = i + 1;
        let _ = write!(
            s,
            "  <VRTRasterBand dataType=\"{ty}\" band=\"{b}\">\n    <ColorInterp>{ci}</ColorInterp>\n    <SimpleSource>\n      {src}\n      <SourceBand>{b}</SourceBand>\n      <SrcRect xOff=\"0\" yOff=\"0\" xSize=\"{w}\" ySize=\"{h}\"/>\n      <DstRect xOff=\"0\" yOff=\"0\" xSize=\"{w}\" ySize=\"{h}\"/>\n    </SimpleSource>\n  </VRTRasterBand>\n",
            ty = xml_escape(ty),
            ci = xml_escape(ci),
            w = layout.width,
            h = layout.height,
        );
    }
    Ok(s)
}

fn check_size(source: &Path, layout: &RasterLayout, expect: Option<(u32, u32)>) -> Result<()> {
    if let Some((w, h)) = expect
        && (layout.width, layout.height) != (w as usize, h as usize)
    {
        return Err(Error::decode(
            source,
            format!(
                "GDAL reads it as {}x{} px, but the georeferencing was made for {w}x{h} px",
                layout.width, layout.height
            ),
        ));
    }
    Ok(())
}

/// Writes `path`, a VRT over `source` (every band passed through) with
/// `gcps` as its `GCPList` in EPSG:4326 (X = longitude, Y = latitude,
/// degrees; Pixel/Line in GDAL's convention, which is the crate's), so that
/// `gdalwarp -tps` or QGIS can redo the warp. Coordinates are written with
/// Rust's shortest round-trip formatting: GDAL reads back the very same
/// f64 values. `expect_size` (the photo's size the GCPs refer to) is
/// checked against what GDAL reads from `source`. Atomic.
pub fn write_gcp_vrt(
    path: &Path,
    source: &Path,
    gcps: &[Gcp],
    expect_size: Option<(u32, u32)>,
) -> Result<()> {
    let layout = raster_layout(source)?;
    check_size(source, &layout, expect_size)?;
    if let Some(i) = gcps.iter().position(|g| {
        !(g.pixel.is_finite()
            && g.line.is_finite()
            && g.lon_deg.is_finite()
            && g.lat_deg.is_finite())
    }) {
        return Err(Error::param(
            "gcps",
            format!("GCP {} has a non-finite coordinate: {:?}", i + 1, gcps[i]),
        ));
    }
    let mut s = format!(
        "<VRTDataset rasterXSize=\"{}\" rasterYSize=\"{}\">\n",
        layout.width, layout.height
    );
    s.push_str("  <GCPList Projection=\"EPSG:4326\" dataAxisToSRSAxisMapping=\"2,1\">\n");
    for (i, g) in gcps.iter().enumerate() {
        let _ = writeln!(
            s,
            "    <GCP Id=\"{}\" Pixel=\"{}\" Line=\"{}\" X=\"{}\" Y=\"{}\" Z=\"0\"/>",
            i + 1,
            g.pixel,
            g.line,
            g.lon_deg,
            g.lat_deg
        );
    }
    s.push_str("  </GCPList>\n");
    s.push_str(&passthrough_bands(path, source, &layout)?);
    s.push_str("</VRTDataset>\n");
    super::write_bytes_atomic(path, s.as_bytes())
}

/// How the samples of a geolocation array sit on the photo: sample `(i, j)`
/// holds the longitude/latitude of the continuous photo position
/// `(pixel_offset + i·pixel_step, line_offset + j·line_step)` (GDAL's
/// `TOP_LEFT_CORNER` convention: a position of 0 is the top-left corner of
/// the top-left pixel, as in the rest of the crate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeolocLayout {
    pub pixel_offset: f64,
    pub line_offset: f64,
    pub pixel_step: f64,
    pub line_step: f64,
}

/// Nodata value of the geolocation arrays (a longitude/latitude no valid
/// sample can have). NaN is avoided: GDAL's geolocation transformer
/// compares samples with the nodata value by `==`.
pub const GEOLOC_NODATA: f64 = -9999.0;

/// Writes the geolocation arrays (`lon_deg`, `lat_deg`, `width × height`
/// samples each, row-major, NaN = no ground) as a 2-band Float64 GeoTIFF
/// `arrays_path` (band 1 longitude, band 2 latitude, nodata
/// [`GEOLOC_NODATA`]), then `vrt_path`, a VRT over `source` whose
/// `GEOLOCATION` metadata domain points at it (EPSG:4326) so that
/// `gdalwarp -geoloc <vrt> out.tif` rectifies the photo. `expect_size` is
/// checked against `source` as in [`write_gcp_vrt`]. Both files atomic.
#[allow(clippy::too_many_arguments)]
pub fn write_geolocation(
    arrays_path: &Path,
    vrt_path: &Path,
    source: &Path,
    expect_size: Option<(u32, u32)>,
    width: usize,
    height: usize,
    lon_deg: &[f64],
    lat_deg: &[f64],
    layout: GeolocLayout,
) -> Result<()> {
    let src_layout = raster_layout(source)?;
    check_size(source, &src_layout, expect_size)?;
    if lon_deg.len() != width * height || lat_deg.len() != width * height {
        return Err(Error::param(
            "geolocation arrays",
            format!(
                "{} / {} values for {width}x{height} samples",
                lon_deg.len(),
                lat_deg.len()
            ),
        ));
    }
    let steps = [layout.pixel_step, layout.line_step];
    let valid = steps.iter().all(|s| s.is_finite() && *s > 0.0)
        && layout.pixel_offset.is_finite()
        && layout.line_offset.is_finite();
    if !valid {
        return Err(Error::param(
            "geolocation layout",
            format!("need finite offsets and steps > 0: {layout:?}"),
        ));
    }
    let nodata = |v: &f64| if v.is_finite() { *v } else { GEOLOC_NODATA };
    let lon: Vec<f64> = lon_deg.iter().map(nodata).collect();
    let lat: Vec<f64> = lat_deg.iter().map(nodata).collect();
    super::raster::write_geotiff_f64_nodata(
        arrays_path,
        width,
        height,
        &[&lon, &lat],
        &["longitude_deg", "latitude_deg"],
        GEOLOC_NODATA,
    )?;
    let arrays_abs = absolute(arrays_path)?;
    let srs = SpatialRef::from_epsg(4326).map_err(|e| gdal_err(vrt_path, e))?;
    let wkt = srs.to_wkt().map_err(|e| gdal_err(vrt_path, e))?;
    let a = xml_escape(&arrays_abs.to_string_lossy());
    let mut s = format!(
        "<VRTDataset rasterXSize=\"{}\" rasterYSize=\"{}\">\n  <Metadata domain=\"GEOLOCATION\">\n",
        src_layout.width, src_layout.height
    );
    for (k, v) in [
        ("SRS", xml_escape(&wkt)),
        ("X_DATASET", a.clone()),
        ("X_BAND", "1".into()),
        ("Y_DATASET", a),
        ("Y_BAND", "2".into()),
        ("PIXEL_OFFSET", format!("{}", layout.pixel_offset)),
        ("LINE_OFFSET", format!("{}", layout.line_offset)),
        ("PIXEL_STEP", format!("{}", layout.pixel_step)),
        ("LINE_STEP", format!("{}", layout.line_step)),
        ("GEOREFERENCING_CONVENTION", "TOP_LEFT_CORNER".into()),
    ] {
        let _ = writeln!(s, "    <MDI key=\"{k}\">{v}</MDI>");
    }
    s.push_str("  </Metadata>\n");
    s.push_str(&passthrough_bands(vrt_path, source, &src_layout)?);
    s.push_str("</VRTDataset>\n");
    super::write_bytes_atomic(vrt_path, s.as_bytes())
}

/// The GCPs GDAL reads from a dataset (a VRT written by [`write_gcp_vrt`],
/// or any file with GCPs) and the WKT of their CRS.
pub fn read_gcps(path: &Path) -> Result<(Vec<Gcp>, String)> {
    if !path.exists() {
        return Err(Error::io(
            path,
            std::io::Error::from(std::io::ErrorKind::NotFound),
        ));
    }
    let ds = Dataset::open(path).map_err(|e| gdal_err(path, e))?;
    let gcps = ds
        .gcps()
        .iter()
        .map(|g| Gcp {
            pixel: g.pixel(),
            line: g.line(),
            lon_deg: g.x(),
            lat_deg: g.y(),
        })
        .collect();
    let wkt = ds
        .gcp_spatial_ref()
        .and_then(|s| s.to_wkt().ok())
        .unwrap_or_default();
    Ok((gcps, wkt))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_paths_walk_up_and_down() {
        let dir = tempfile::tempdir().unwrap();
        let raw = dir.path().join("raw");
        let geo = dir.path().join("geo");
        std::fs::create_dir_all(&raw).unwrap();
        std::fs::create_dir_all(&geo).unwrap();
        let photo = raw.join("a&b.jpg");
        std::fs::write(&photo, b"x").unwrap();
        let rel = relative_to_vrt(&geo.join("a.vrt"), &photo)
            .unwrap()
            .unwrap();
        assert_eq!(rel, Path::new("../raw/a&b.jpg"));
        let el = source_filename(&geo.join("a.vrt"), &photo).unwrap();
        assert!(el.contains("../raw/a&amp;b.jpg"), "{el}");
    }

    #[test]
    fn gcp_vrt_round_trips_through_gdal_and_checks_the_size() {
        let dir = tempfile::tempdir().unwrap();
        let photo = crate::testing::repo_data("photos/ISS053-E-13244.JPG");
        let gcps: Vec<Gcp> = (0..7)
            .map(|i| Gcp {
                pixel: 10.25 + 90.0 * f64::from(i),
                line: 400.125 - 50.0 * f64::from(i),
                lon_deg: 9.123_456_789_012_345 + 0.1 * f64::from(i),
                lat_deg: 43.1 - 0.07 * f64::from(i * i),
            })
            .collect();
        let vrt = dir.path().join("f.vrt");
        write_gcp_vrt(&vrt, &photo, &gcps, Some((640, 426))).unwrap();
        let (back, wkt) = read_gcps(&vrt).unwrap();
        assert_eq!(back, gcps, "bit-identical GCPs through GDAL");
        assert!(wkt.contains("4326") || wkt.contains("WGS 84"), "{wkt}");
        let l = raster_layout(&vrt).unwrap();
        assert_eq!((l.width, l.height, l.band_types.len()), (640, 426, 3));
        // The photo is not 1000x426: refused, nothing written.
        let other = dir.path().join("g.vrt");
        let e = write_gcp_vrt(&other, &photo, &gcps, Some((1000, 426))).unwrap_err();
        assert!(e.to_string().contains("ISS053-E-13244.JPG"), "{e}");
        assert!(!other.exists());
        let mut bad = gcps.clone();
        bad[3].lat_deg = f64::NAN;
        assert!(write_gcp_vrt(&other, &photo, &bad, None).is_err());
    }
}
