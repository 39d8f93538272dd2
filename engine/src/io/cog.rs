//! Cloud-Optimised GeoTIFFs of rectified frames: GDAL's COG driver (tiled,
//! internal overviews, IFDs before the image data, DEFLATE) over an
//! in-memory RGBA dataset that carries the frame's georeferencing and its
//! metadata tags.
//!
//! The file is made in GDAL's in-memory file system and written to disk by
//! [`crate::io::write_bytes_atomic`] (temporary name, then rename), for the
//! reason given at [`super::raster`]'s `write_gtiff_atomic`: GDAL reports
//! failed writes only as log messages.

use std::path::{Path, PathBuf};

use gdal::raster::{Buffer, ColorInterpretation, RasterCreationOptions};
use gdal::spatial_ref::SpatialRef;
use gdal::{DriverManager, Metadata};

use super::raster::{GeoTransform, gdal_err, open_dataset};
use crate::{Error, Result};

/// Creation options of every frame COG before the user's
/// (`[georef] creation_options`, which override them key by key).
pub const DEFAULT_COG_OPTIONS: [(&str, &str); 4] = [
    ("COMPRESS", "DEFLATE"),
    ("PREDICTOR", "YES"),
    ("BIGTIFF", "IF_SAFER"),
    // Night photos are mostly dark with point lights: averaging keeps a
    // light's energy in the overviews, where cubic would ring around it.
    ("OVERVIEW_RESAMPLING", "AVERAGE"),
];

/// A frame to write as a COG.
pub struct CogFrame<'a> {
    pub width: usize,
    pub height: usize,
    /// Row-major RGBA, alpha 0 = no data.
    pub rgba: &'a [u8],
    pub geotransform: GeoTransform,
    /// The CRS of `geotransform`: WKT or any definition OSR accepts.
    pub crs: &'a str,
    /// Metadata items of the default domain, `KEY` → value (written in the
    /// GDAL_METADATA TIFF tag; `TIFFTAG_*` keys become TIFF tags).
    pub metadata: &'a [(String, String)],
    /// `KEY=VALUE` creation options of the COG driver, over
    /// [`DEFAULT_COG_OPTIONS`].
    pub options: &'a [String],
}

/// Split `KEY=VALUE`; the key upper-cased.
fn split_option(o: &str) -> Option<(String, &str)> {
    let (k, v) = o.split_once('=')?;
    let k = k.trim();
    (!k.is_empty()
        && !v.trim().is_empty()
        && k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'))
    .then(|| (k.to_ascii_uppercase(), v.trim()))
}

/// The option names GDAL's COG driver declares.
fn cog_option_names() -> Result<Vec<String>> {
    let driver = DriverManager::get_driver_by_name("COG")
        .map_err(|e| Error::param("creation_options", format!("GDAL has no COG driver: {e}")))?;
    let xml = driver
        .metadata_item("DMD_CREATIONOPTIONLIST", "")
        .unwrap_or_default();
    Ok(xml
        .split("name='")
        .skip(1)
        .chain(xml.split("name=\"").skip(1))
        .filter_map(|s| s.split(['\'', '"']).next())
        .map(|s| s.to_ascii_uppercase())
        .collect())
}

/// Check creation options: each `KEY=VALUE`, the key one the COG driver
/// declares. The error names the option.
pub fn check_cog_options(options: &[String]) -> Result<()> {
    let names = cog_option_names()?;
    for o in options {
        let Some((k, _)) = split_option(o) else {
            return Err(Error::param(
                "creation_options",
                format!("'{o}' is not KEY=VALUE"),
            ));
        };
        if !names.contains(&k) {
            return Err(Error::param(
                "creation_options",
                format!("'{o}': GDAL's COG driver has no option {k}"),
            ));
        }
    }
    Ok(())
}

fn merged_options(user: &[String]) -> Result<RasterCreationOptions> {
    check_cog_options(user)?;
    let mut o = RasterCreationOptions::new();
    let mut set = |k: &str, v: &str| {
        o.set_name_value(k, v)
            .map_err(|e| Error::param("creation_options", e.to_string()))
    };
    for (k, v) in DEFAULT_COG_OPTIONS {
        set(k, v)?;
    }
    for u in user {
        if let Some((k, v)) = split_option(u) {
            set(&k, v)?;
        }
    }
    Ok(o)
}

/// Write `frame` to `path` as a Cloud-Optimised GeoTIFF, atomically.
pub fn write_cog_rgba(path: &Path, frame: &CogFrame) -> Result<()> {
    let (w, h) = (frame.width, frame.height);
    if frame.rgba.len() != w * h * 4 || w == 0 || h == 0 {
        return Err(Error::param(
            "RGBA buffer",
            format!("{} bytes, expected {}×{}×4", frame.rgba.len(), w, h),
        ));
    }
    let opts = merged_options(frame.options)?;
    let mem = PathBuf::from(format!(
        "/vsimem/issgeo-cog-{}-{}.tif",
        std::process::id(),
        next_id()
    ));
    let bytes = (|| -> Result<Vec<u8>> {
        let mem_driver = DriverManager::get_driver_by_name("MEM").map_err(|e| gdal_err(path, e))?;
        let mut ds = mem_driver
            .create_with_band_type::<u8, _>("", w, h, 4)
            .map_err(|e| gdal_err(path, e))?;
        ds.set_geo_transform(&frame.geotransform)
            .map_err(|e| gdal_err(path, e))?;
        let srs = SpatialRef::from_definition(frame.crs).map_err(|e| gdal_err(path, e))?;
        ds.set_spatial_ref(&srs).map_err(|e| gdal_err(path, e))?;
        for (k, v) in frame.metadata {
            ds.set_metadata_item(k, v, "")
                .map_err(|e| gdal_err(path, e))?;
        }
        let interp = [
            ColorInterpretation::RedBand,
            ColorInterpretation::GreenBand,
            ColorInterpretation::BlueBand,
            ColorInterpretation::AlphaBand,
        ];
        let mut plane = vec![0u8; w * h];
        for (c, ci) in interp.into_iter().enumerate() {
            for (dst, px) in plane.iter_mut().zip(frame.rgba.chunks_exact(4)) {
                *dst = px[c];
            }
            let mut band = ds.rasterband(c + 1).map_err(|e| gdal_err(path, e))?;
            band.set_color_interpretation(ci)
                .map_err(|e| gdal_err(path, e))?;
            let mut buf = Buffer::new((w, h), plane.clone());
            band.write((0, 0), (w, h), &mut buf)
                .map_err(|e| gdal_err(path, e))?;
        }
        let cog = DriverManager::get_driver_by_name("COG").map_err(|e| gdal_err(path, e))?;
        let copy = ds
            .create_copy(&cog, &mem, &opts)
            .map_err(|e| gdal_err(path, e))?;
        copy.close().map_err(|e| gdal_err(path, e))?;
        gdal::vsi::get_vsi_mem_file_bytes_owned(&mem).map_err(|e| gdal_err(path, e))
    })();
    let bytes = match bytes {
        Ok(b) => b,
        Err(e) => {
            let _ = gdal::vsi::unlink_mem_file(&mem);
            return Err(e);
        }
    };
    crate::io::write_bytes_atomic(path, &bytes)
}

fn next_id() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

/// What GDAL says about a GeoTIFF's layout (for checks and tests).
#[derive(Clone, Debug, PartialEq)]
pub struct CogInfo {
    pub width: usize,
    pub height: usize,
    pub bands: usize,
    /// `IMAGE_STRUCTURE` LAYOUT: "COG" for a file with the COG ghost header.
    pub layout: Option<String>,
    pub compression: Option<String>,
    /// Block size of band 1.
    pub block: (usize, usize),
    /// Overviews of band 1.
    pub overviews: usize,
    pub geotransform: GeoTransform,
    pub crs_wkt: String,
    /// The default-domain metadata items, `KEY=VALUE`.
    pub metadata: Vec<String>,
}

/// Read [`CogInfo`] of the raster at `path`.
pub fn cog_info(path: &Path) -> Result<CogInfo> {
    let ds = open_dataset(path)?;
    let (width, height) = ds.raster_size();
    let band = ds.rasterband(1).map_err(|e| gdal_err(path, e))?;
    Ok(CogInfo {
        width,
        height,
        bands: ds.raster_count(),
        layout: ds.metadata_item("LAYOUT", "IMAGE_STRUCTURE"),
        compression: ds.metadata_item("COMPRESSION", "IMAGE_STRUCTURE"),
        block: band.block_size(),
        overviews: band.overview_count().map_err(|e| gdal_err(path, e))?.max(0) as usize,
        geotransform: ds.geo_transform().map_err(|e| gdal_err(path, e))?,
        crs_wkt: ds.projection(),
        metadata: ds.metadata_domain("").unwrap_or_default(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Offsets of every IFD of a little-endian classic TIFF and the
    /// smallest tile offset of each: a COG has all IFDs before all data.
    fn ifd_layout(bytes: &[u8]) -> (Vec<u64>, u64) {
        let u16_at = |o: usize| u16::from_le_bytes([bytes[o], bytes[o + 1]]) as u64;
        let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap()) as u64;
        assert_eq!(&bytes[..4], b"II*\0", "little-endian classic TIFF");
        let mut ifds = Vec::new();
        let mut min_data = u64::MAX;
        let mut at = u32_at(4);
        while at != 0 {
            ifds.push(at);
            let n = u16_at(at as usize);
            for e in 0..n {
                let base = at as usize + 2 + 12 * e as usize;
                let (tag, typ, count) = (u16_at(base), u16_at(base + 2), u32_at(base + 4));
                if tag == 324 {
                    // TileOffsets, LONG.
                    assert_eq!(typ, 4);
                    let vals = if count == 1 {
                        vec![u32_at(base + 8)]
                    } else {
                        let p = u32_at(base + 8) as usize;
                        (0..count as usize).map(|i| u32_at(p + 4 * i)).collect()
                    };
                    min_data = min_data.min(vals.into_iter().filter(|&v| v > 0).min().unwrap());
                }
            }
            at = u32_at(at as usize + 2 + 12 * n as usize);
        }
        (ifds, min_data)
    }

    #[test]
    fn frame_cog_is_tiled_with_overviews_ifds_first_and_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f_rect.tif");
        let (w, h) = (1300, 700);
        let rgba: Vec<u8> = (0..w * h)
            .flat_map(|i| {
                let v = ((i % w) * 255 / w) as u8;
                [v, v / 2, 255 - v, if i % 97 == 0 { 0 } else { 255 }]
            })
            .collect();
        let md = vec![
            ("ISSGEO_VERSION".to_string(), "9.9.9".to_string()),
            ("TIFFTAG_SOFTWARE".to_string(), "issgeo 9.9.9".to_string()),
        ];
        let frame = CogFrame {
            width: w,
            height: h,
            rgba: &rgba,
            geotransform: [10.0, 0.001, 0.0, 50.0, 0.0, -0.001],
            crs: "EPSG:4326",
            metadata: &md,
            options: &["BLOCKSIZE=256".to_string()],
        };
        write_cog_rgba(&p, &frame).unwrap();
        let i = cog_info(&p).unwrap();
        assert_eq!((i.width, i.height, i.bands), (w, h, 4));
        assert_eq!(i.layout.as_deref(), Some("COG"));
        assert_eq!(i.compression.as_deref(), Some("DEFLATE"));
        assert_eq!(i.block, (256, 256));
        // 1300 → 650 → 325 → 163 (< 256): three overview levels.
        assert_eq!(i.overviews, 3);
        assert!(
            i.metadata.contains(&"ISSGEO_VERSION=9.9.9".to_string()),
            "{:?}",
            i.metadata
        );
        let (ifds, data) = ifd_layout(&std::fs::read(&p).unwrap());
        assert_eq!(
            ifds.len(),
            4,
            "full resolution + 3 overviews (alpha is a band)"
        );
        assert!(
            ifds.iter().all(|&o| o < data),
            "IFDs {ifds:?} before data at {data}"
        );
        // Pixels unchanged.
        let r = crate::io::read_raster(&p).unwrap();
        for c in 0..4 {
            assert!((0..w * h).all(|k| r.bands[c][k] == f32::from(rgba[4 * k + c])));
        }
        // The TIFF tag is a real tag: libtiff's Software.
        let ds = gdal::Dataset::open(&p).unwrap();
        assert_eq!(
            ds.metadata_item("TIFFTAG_SOFTWARE", "").as_deref(),
            Some("issgeo 9.9.9")
        );
        // No temporary left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn creation_options_are_checked_by_name() {
        assert!(check_cog_options(&["COMPRESS=LZW".into(), "BLOCKSIZE=1024".into()]).is_ok());
        for bad in ["COMPRESS", "=LZW", "NOPE=1", "TILED=YES"] {
            let e = check_cog_options(&[bad.to_string()])
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("creation_options") && e.contains(bad),
                "{bad}: {e}"
            );
        }
    }
}
