//! `issgeo reference build`: what a user downloads → one tiled luminance
//! COG with overviews, or a VRT over several (fine over coarse).
//!
//! Inputs, each read strip by strip (never whole):
//! - GeoTIFF / any raster GDAL reads with its own georeferencing, in
//!   EPSG:4326 or any CRS GDAL can warp (projected ones are reprojected to
//!   lon/lat, bilinear);
//! - a plain image (JPEG, PNG) with the bounds it covers
//!   (`PATH@lon0,lat0,lon1,lat1` or `--bounds`), or none if it is a 2:1
//!   global plate carrée;
//! - HDF5 products (NASA Black Marble VNP46A1–A4 h/v tiles, read by GDAL's
//!   HDF5 driver): the first radiance layer of
//!   [`crate::io::refbuild::RADIANCE_LAYERS`] (or `--layer`), its fill
//!   value as no data, its scale factor applied; placed by the file's
//!   bounding-coordinate attributes or, failing them, by the `hHHvVV` tile
//!   number in its name (10° tiles from 180° W, 90° N).
//!
//! Every output is one band of Float32 **linear luminance** (colour inputs
//! decoded from sRGB first, so that overviews average light, not codes),
//! nodata NaN, EPSG:4326, 512-px tiles, DEFLATE, overviews by area
//! averaging: what [`super::Reference`] reads at any level without
//! decoding. Several inputs become one COG each beside a VRT that draws
//! them coarse first, so the finest lies on top. Files are written under
//! temporary names and renamed into place when complete.
//!
//! The products are not rescaled to each other: combine inputs of one
//! product (e.g. the Black Marble colour mosaics, or VNP46 radiance tiles),
//! or the seams between them show their difference of scale.

use std::path::{Path, PathBuf};

use super::decode;
use crate::io::reference::BandLayout;
use crate::io::refbuild::{self, BuildInput, LuminanceTiff};
use crate::{Error, Result};

/// One input of a build: a file and, for one without georeferencing, the
/// lon/lat box it covers (degrees: west, south, east, north).
#[derive(Clone, Debug, PartialEq)]
pub struct BuildSource {
    pub path: PathBuf,
    pub bounds_deg: Option<[f64; 4]>,
}

impl BuildSource {
    /// `PATH` or `PATH@lon0,lat0,lon1,lat1` (degrees).
    pub fn parse(spec: &str) -> Result<BuildSource> {
        if let Some((p, b)) = spec.rsplit_once('@') {
            if let Ok(bounds) = parse_bounds(b) {
                return Ok(BuildSource {
                    path: PathBuf::from(p),
                    bounds_deg: Some(bounds),
                });
            }
        }
        Ok(BuildSource {
            path: PathBuf::from(spec),
            bounds_deg: None,
        })
    }
}

/// `lon0,lat0,lon1,lat1` in degrees, checked (west < east ≤ west + 360,
/// south < north within ±90).
pub fn parse_bounds(text: &str) -> Result<[f64; 4]> {
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| Error::param("bounds", format!("'{text}': {e}")))?;
    let [w, s, e, n] = <[f64; 4]>::try_from(v).map_err(|v: Vec<f64>| {
        Error::param(
            "bounds",
            format!("'{text}' has {} numbers, need lon0,lat0,lon1,lat1", v.len()),
        )
    })?;
    let ok = [w, s, e, n].iter().all(|x| x.is_finite())
        && (-180.0..360.0).contains(&w)
        && e > w
        && e - w <= 360.0 + 1e-9
        && e <= 540.0
        && (-90.0..90.0).contains(&s)
        && n > s
        && n <= 90.0;
    if !ok {
        return Err(Error::param(
            "bounds",
            format!(
                "'{text}': need west < east (≤ 360° apart, from −180°) and −90 ≤ south < north ≤ 90"
            ),
        ));
    }
    Ok([w, s, e, n])
}

/// What a build wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct BuildReport {
    /// The reference to give to `[paths] texture` (the COG, or the VRT).
    pub reference: PathBuf,
    /// One COG per input: (input, COG, width, height, pixel size in degrees).
    pub cogs: Vec<(PathBuf, PathBuf, usize, usize, f64)>,
}

/// The progress callback: fraction done in [0, 1] and what is being done;
/// return false to cancel.
pub type Progress<'a> = dyn FnMut(f64, &str) -> bool + 'a;

/// Build the reference `out` from `sources` (see the module docs): `out`
/// ending in `.vrt` gets the COGs in `<out stem>_cogs/` beside it; a single
/// input may be written straight to a `.tif` `out`.
///
/// # Errors
/// Inputs that cannot be read, placed or converted (each message names the
/// file), several inputs without a `.vrt` output, a cancel from
/// `progress`, or a write that fails. What was written completely stays;
/// scratch files are removed.
pub fn build_reference(
    sources: &[BuildSource],
    out: &Path,
    layer: Option<&str>,
    progress: &mut Progress<'_>,
) -> Result<BuildReport> {
    if sources.is_empty() {
        return Err(Error::param("inputs", "no input to build a reference from"));
    }
    let is_vrt = out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("vrt"));
    if sources.len() > 1 && !is_vrt {
        return Err(Error::param(
            "output",
            format!(
                "{}: several inputs make one COG each and a VRT over them: give an output \
                 ending in .vrt",
                out.display()
            ),
        ));
    }
    let cog_dir = if is_vrt {
        let stem = out
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "reference".into());
        out.with_file_name(format!("{stem}_cogs"))
    } else {
        out.parent().map(Path::to_path_buf).unwrap_or_default()
    };
    if !cog_dir.as_os_str().is_empty() {
        std::fs::create_dir_all(&cog_dir).map_err(|e| Error::io(&cog_dir, e))?;
    }
    let n = sources.len() as f64;
    let mut cogs = Vec::new();
    for (i, src) in sources.iter().enumerate() {
        let cog = if is_vrt {
            let stem = src
                .path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| format!("input{i}"));
            cog_dir.join(format!("{i:02}_{stem}.tif"))
        } else {
            out.to_path_buf()
        };
        let base = i as f64 / n;
        let mut sub = |f: f64, what: &str| progress(base + f / n, what);
        let (w, h, d) = build_one(src, &cog, layer, &mut sub)?;
        cogs.push((src.path.clone(), cog, w, h, d));
    }
    if is_vrt {
        if !progress(0.99, "writing the VRT") {
            return Err(Error::cancelled(format!("building {}", out.display())));
        }
        // Coarse first: later sources are drawn over earlier ones.
        let mut order: Vec<&(PathBuf, PathBuf, usize, usize, f64)> = cogs.iter().collect();
        order.sort_by(|a, b| b.4.total_cmp(&a.4));
        let paths: Vec<PathBuf> = order.iter().map(|c| c.1.clone()).collect();
        refbuild::write_reference_vrt(out, &paths)?;
    }
    progress(1.0, "done");
    Ok(BuildReport {
        reference: out.to_path_buf(),
        cogs,
    })
}

/// Scratch files of one conversion, removed when dropped.
struct Scratch(Vec<PathBuf>);
impl Drop for Scratch {
    fn drop(&mut self) {
        for p in &self.0 {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// One input → the COG `cog`; returns its width, height and pixel size
/// (degrees of latitude).
fn build_one(
    src: &BuildSource,
    cog: &Path,
    layer: Option<&str>,
    progress: &mut Progress<'_>,
) -> Result<(usize, usize, f64)> {
    let file = &src.path;
    if !progress(0.0, &format!("reading {}", file.display())) {
        return Err(Error::cancelled(format!("building from {}", file.display())));
    }
    let input = BuildInput::open(file, layer)?;
    let (gt, wkt) = placement(&input, src)?;
    let layout = input_layout(&input)?;
    let reproject = refbuild::crs_needs_reprojection(&wkt, file)?.is_some()
        || gt[2] != 0.0
        || gt[4] != 0.0
        || gt[5] > 0.0;
    let scratch_name = |tag: &str| {
        let mut p = cog.as_os_str().to_owned();
        p.push(format!(".{tag}-{}.tif", std::process::id()));
        PathBuf::from(p)
    };
    let mut scratch = Scratch(vec![scratch_name("lum")]);
    let (w, h) = (input.width, input.height);
    {
        let mut tiff = LuminanceTiff::create(&scratch.0[0], w, h, gt, if reproject { &wkt } else { "" })?;
        let rows = ((8usize << 20) / w.max(1)).clamp(1, h);
        let mut y = 0;
        while y < h {
            let n = rows.min(h - y);
            let bands = input.read_rows(y, n, layout.band_count())?;
            let mut lum = decode::luminance_of_bands(&bands, layout, input.nodata, file)?;
            if let BandLayout::Luminance { .. } = layout {
                let (s, o) = (input.scale.unwrap_or(1.0), input.offset.unwrap_or(0.0));
                if s != 1.0 || o != 0.0 {
                    for v in &mut lum {
                        if v.is_finite() {
                            *v = (*v * s as f32 + o as f32).max(0.0);
                        }
                    }
                }
            }
            tiff.write_rows(y, lum)?;
            y += n;
            let what = format!("converting {} ({} of {h} rows)", file.display(), y);
            if !progress(0.7 * y as f64 / h as f64, &what) {
                return Err(Error::cancelled(format!("building from {}", file.display())));
            }
        }
        tiff.close()?;
    }
    let (mut lum_path, mut size, mut d) = (scratch.0[0].clone(), (w, h), -gt[5]);
    if reproject {
        if !progress(0.72, &format!("reprojecting {} to EPSG:4326", file.display())) {
            return Err(Error::cancelled(format!("building from {}", file.display())));
        }
        let warped = scratch_name("4326");
        scratch.0.push(warped.clone());
        let (ogt, ow, oh) = refbuild::reproject_to_lonlat(&lum_path, &warped)?;
        (lum_path, size, d) = (warped, (ow, oh), -ogt[5]);
    }
    if !progress(0.8, &format!("writing {} (tiles, overviews)", cog.display())) {
        return Err(Error::cancelled(format!("building from {}", file.display())));
    }
    refbuild::write_luminance_cog(&lum_path, cog)?;
    drop(scratch);
    Ok((size.0, size.1, d))
}

/// The bands of an input as a reference layout.
fn input_layout(input: &BuildInput) -> Result<BandLayout> {
    let bits = match input.data_type.as_str() {
        "Byte" => Some(8),
        "UInt16" => Some(16),
        _ => None,
    };
    match (input.band_count, bits) {
        (1 | 2, _) => Ok(BandLayout::Luminance {
            alpha: input.band_count == 2,
        }),
        (3 | 4, Some(bits)) => Ok(BandLayout::Srgb {
            bits,
            alpha: input.band_count == 4,
        }),
        (n, _) => Err(Error::decode(
            &input.file,
            format!(
                "{n} bands of {}: need 1 band (luminance or radiance, + alpha) or 3–4 bands of \
                 8- or 16-bit sRGB",
                input.data_type
            ),
        )),
    }
}

/// Geotransform (degrees) and CRS of an input (see the module docs).
fn placement(input: &BuildInput, src: &BuildSource) -> Result<([f64; 6], String)> {
    let (w, h) = (input.width as f64, input.height as f64);
    let from_bounds = |[lon0, lat0, lon1, lat1]: [f64; 4]| {
        [lon0, (lon1 - lon0) / w, 0.0, lat1, 0.0, -(lat1 - lat0) / h]
    };
    if let Some(b) = src.bounds_deg {
        if input.geotransform.is_some() {
            return Err(Error::param(
                "bounds",
                format!(
                    "{} has its own georeferencing: give bounds only to rasters without it",
                    src.path.display()
                ),
            ));
        }
        return Ok((from_bounds(b), String::new()));
    }
    if let Some(gt) = input.geotransform {
        return Ok((gt, input.crs_wkt.clone()));
    }
    if input.layer.is_some() {
        let coords = [
            "WestBoundingCoord",
            "SouthBoundingCoord",
            "EastBoundingCoord",
            "NorthBoundingCoord",
        ]
        .map(|k| input.metadata_number(k));
        if let [Some(a), Some(b), Some(c), Some(d)] = coords {
            let text = format!("{a},{b},{c},{d}");
            let bounds = parse_bounds(&text).map_err(|e| {
                Error::decode(&src.path, format!("bounding coordinates of the file: {e}"))
            })?;
            return Ok((from_bounds(bounds), String::new()));
        }
        if let Some((hh, vv)) = tile_numbers(&src.path) {
            let lon0 = -180.0 + 10.0 * hh as f64;
            let lat1 = 90.0 - 10.0 * vv as f64;
            return Ok((from_bounds([lon0, lat1 - 10.0, lon0 + 10.0, lat1]), String::new()));
        }
        return Err(Error::decode(
            &src.path,
            "the HDF5 layer has no georeferencing, no West/South/East/NorthBoundingCoord \
             attributes and no hHHvVV tile number in its name: give its bounds \
             (PATH@lon0,lat0,lon1,lat1)",
        ));
    }
    if input.width == 2 * input.height {
        return Ok((from_bounds([-180.0, -90.0, 180.0, 90.0]), String::new()));
    }
    Err(Error::decode(
        &src.path,
        format!(
            "no georeferencing, and at {}×{} px it is not a 2:1 global plate carrée: give its \
             bounds (PATH@lon0,lat0,lon1,lat1 or --bounds)",
            input.width, input.height
        ),
    ))
}

/// The Black Marble tile numbers `hHHvVV` in a file name (h 0–35, v 0–17).
fn tile_numbers(path: &Path) -> Option<(u32, u32)> {
    let name = path.file_name()?.to_string_lossy().into_owned();
    let b = name.as_bytes();
    (0..b.len().saturating_sub(5)).find_map(|i| {
        let s = &b[i..i + 6];
        let digits = |x: &[u8]| -> Option<u32> {
            (x.iter().all(u8::is_ascii_digit)).then(|| u32::from(x[0] - b'0') * 10 + u32::from(x[1] - b'0'))
        };
        if s[0] == b'h' && s[3] == b'v' {
            let (h, v) = (digits(&s[1..3])?, digits(&s[4..6])?);
            (h < 36 && v < 18).then_some((h, v))
        } else {
            None
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_and_tile_numbers_parse() {
        assert_eq!(parse_bounds("0,35,20,48").unwrap(), [0.0, 35.0, 20.0, 48.0]);
        for bad in ["0,35,20", "20,35,0,48", "0,48,20,35", "a,b,c,d", "0,-95,20,48"] {
            let e = parse_bounds(bad).unwrap_err().to_string();
            assert!(e.contains("bounds"), "{bad}: {e}");
        }
        let s = BuildSource::parse("crops/italy.jpg@0,35,20,48").unwrap();
        assert_eq!(s.path, PathBuf::from("crops/italy.jpg"));
        assert_eq!(s.bounds_deg, Some([0.0, 35.0, 20.0, 48.0]));
        assert_eq!(BuildSource::parse("a@b.tif").unwrap().path, PathBuf::from("a@b.tif"));
        assert_eq!(
            tile_numbers(Path::new("VNP46A4.A2016001.h18v04.001.2021125141007.h5")),
            Some((18, 4))
        );
        assert_eq!(tile_numbers(Path::new("h40v04.h5")), None);
        assert_eq!(tile_numbers(Path::new("lights.tif")), None);
    }
}
