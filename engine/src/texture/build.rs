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
//! and grey pictures — JPEG, PNG — decoded from sRGB first, so that
//! overviews average light, not codes; one band of other rasters taken as
//! linear luminance or radiance), nodata NaN, EPSG:4326, 512-px tiles,
//! DEFLATE (or LERC within a given error), overviews by area averaging: what [`super::Reference`] reads at any level without
//! decoding. Several inputs become one COG each beside a VRT that draws
//! them coarse first, so the finest lies on top. Files are written under
//! temporary names and renamed into place when complete.
//!
//! The products are not rescaled to each other: combine inputs of one
//! product (e.g. the Black Marble colour mosaics, or VNP46 radiance tiles),
//! or the seams between them show their difference of scale.

use std::path::{Path, PathBuf};

use super::decode;
use crate::io::refbuild::{self, BuildInput, LuminanceTiff};
use crate::io::reference::BandLayout;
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

/// How a build converts and writes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BuildOptions {
    /// The HDF5 layer to read (default: the first radiance layer found).
    pub layer: Option<String>,
    /// Lossy compression (LERC): the largest error allowed per texel, in
    /// the output's linear luminance (radiance) units. None: lossless
    /// DEFLATE.
    pub max_error: Option<f64>,
    /// Keep the colour: 8-bit sRGB JPEG tiles of this quality (1–100)
    /// instead of Float32 luminance — a small file to bundle or share. One
    /// colour input (3 bands of 8-bit sRGB) in lon/lat to one `.tif`;
    /// overviews average sRGB codes, not light.
    pub jpeg_quality: Option<u8>,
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
    opts: &BuildOptions,
    progress: &mut Progress<'_>,
) -> Result<BuildReport> {
    if sources.is_empty() {
        return Err(Error::param("inputs", "no input to build a reference from"));
    }
    if let Some(z) = opts.max_error {
        if !(z.is_finite() && z > 0.0) {
            return Err(Error::param("max error", format!("{z} must be > 0")));
        }
    }
    let is_vrt = out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("vrt"));
    if let Some(q) = opts.jpeg_quality {
        if !(1..=100).contains(&q) {
            return Err(Error::param("JPEG quality", format!("{q} must be 1…100")));
        }
        if opts.max_error.is_some() {
            return Err(Error::param(
                "JPEG quality",
                "give either a JPEG quality or a max error",
            ));
        }
        if is_vrt || sources.len() != 1 {
            return Err(Error::param(
                "JPEG quality",
                format!(
                    "{}: a JPEG reference is one colour input to one .tif (a VRT combines \
                     luminance COGs)",
                    out.display()
                ),
            ));
        }
    }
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
        let (w, h, d) = build_one(src, &cog, opts, &mut sub)?;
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
    opts: &BuildOptions,
    progress: &mut Progress<'_>,
) -> Result<(usize, usize, f64)> {
    let file = &src.path;
    if !progress(0.0, &format!("reading {}", file.display())) {
        return Err(Error::cancelled(format!(
            "building from {}",
            file.display()
        )));
    }
    let input = BuildInput::open(file, opts.layer.as_deref())?;
    let (gt, wkt) = placement(&input, src)?;
    let (layout, grey_picture) = input_layout(&input)?;
    let reproject = refbuild::crs_needs_reprojection(&wkt, file)?.is_some()
        || gt[2] != 0.0
        || gt[4] != 0.0
        || gt[5] > 0.0;
    if let Some(q) = opts.jpeg_quality {
        if layout
            != (BandLayout::Srgb {
                bits: 8,
                alpha: false,
            })
            || grey_picture
            || reproject
        {
            return Err(Error::decode(
                file,
                format!(
                    "a JPEG reference needs 3 bands of 8-bit sRGB in lon/lat (this input has {} \
                     bands of {}{})",
                    input.band_count,
                    input.data_type,
                    if reproject { " in a projected CRS" } else { "" }
                ),
            ));
        }
        if !progress(
            0.1,
            &format!("writing {} (JPEG tiles, overviews)", cog.display()),
        ) {
            return Err(Error::cancelled(format!(
                "building from {}",
                file.display()
            )));
        }
        refbuild::write_srgb_jpeg_cog(&input, gt, cog, q)?;
        return Ok((input.width, input.height, -gt[5]));
    }
    let scratch_name = |tag: &str| {
        let mut p = cog.as_os_str().to_owned();
        p.push(format!(".{tag}-{}.tif", std::process::id()));
        PathBuf::from(p)
    };
    let mut scratch = Scratch(vec![scratch_name("lum")]);
    let (w, h) = (input.width, input.height);
    {
        let mut tiff =
            LuminanceTiff::create(&scratch.0[0], w, h, gt, if reproject { &wkt } else { "" })?;
        let rows = ((8usize << 20) / w.max(1)).clamp(1, h);
        let mut y = 0;
        while y < h {
            let n = rows.min(h - y);
            let bands = if grey_picture {
                // One sRGB grey band (+ alpha) decoded as r = g = b.
                let mut b = input.read_rows(y, n, input.band_count)?;
                let alpha = (b.len() == 2).then(|| b.pop()).flatten();
                let g = b.pop().unwrap_or_default();
                let mut v = vec![g.clone(), g.clone(), g];
                v.extend(alpha);
                v
            } else {
                input.read_rows(y, n, layout.band_count())?
            };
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
                return Err(Error::cancelled(format!(
                    "building from {}",
                    file.display()
                )));
            }
        }
        tiff.close()?;
    }
    let (mut lum_path, mut size, mut d) = (scratch.0[0].clone(), (w, h), -gt[5]);
    if reproject {
        if !progress(
            0.72,
            &format!("reprojecting {} to EPSG:4326", file.display()),
        ) {
            return Err(Error::cancelled(format!(
                "building from {}",
                file.display()
            )));
        }
        let warped = scratch_name("4326");
        scratch.0.push(warped.clone());
        let (ogt, ow, oh) = refbuild::reproject_to_lonlat(&lum_path, &warped)?;
        (lum_path, size, d) = (warped, (ow, oh), -ogt[5]);
    }
    if !progress(
        0.8,
        &format!("writing {} (tiles, overviews)", cog.display()),
    ) {
        return Err(Error::cancelled(format!(
            "building from {}",
            file.display()
        )));
    }
    refbuild::write_luminance_cog(&lum_path, cog, opts.max_error)?;
    drop(scratch);
    Ok((size.0, size.1, d))
}

/// Drivers of plain pictures: their grey bands are sRGB codes (as
/// [`super::Texture::load`] reads them), not linear values.
const PICTURE_DRIVERS: [&str; 5] = ["JPEG", "PNG", "GIF", "BMP", "WEBP"];

/// The bands of an input as a reference layout, and whether it is a grey
/// picture (1 band + alpha of sRGB codes, read as r = g = b).
fn input_layout(input: &BuildInput) -> Result<(BandLayout, bool)> {
    let bits = match input.data_type.as_str() {
        "Byte" => Some(8),
        "UInt16" => Some(16),
        _ => None,
    };
    let picture = PICTURE_DRIVERS.contains(&input.driver.as_str());
    match (input.band_count, bits) {
        (1 | 2, Some(bits)) if picture => Ok((
            BandLayout::Srgb {
                bits,
                alpha: input.band_count == 2,
            },
            true,
        )),
        (1 | 2, _) => Ok((
            BandLayout::Luminance {
                alpha: input.band_count == 2,
            },
            false,
        )),
        (3 | 4, Some(bits)) => Ok((
            BandLayout::Srgb {
                bits,
                alpha: input.band_count == 4,
            },
            false,
        )),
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
            return Ok((
                from_bounds([lon0, lat1 - 10.0, lon0 + 10.0, lat1]),
                String::new(),
            ));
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
            (x.iter().all(u8::is_ascii_digit))
                .then(|| u32::from(x[0] - b'0') * 10 + u32::from(x[1] - b'0'))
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
        for bad in [
            "0,35,20",
            "20,35,0,48",
            "0,48,20,35",
            "a,b,c,d",
            "0,-95,20,48",
        ] {
            let e = parse_bounds(bad).unwrap_err().to_string();
            assert!(e.contains("bounds"), "{bad}: {e}");
        }
        let s = BuildSource::parse("crops/italy.jpg@0,35,20,48").unwrap();
        assert_eq!(s.path, PathBuf::from("crops/italy.jpg"));
        assert_eq!(s.bounds_deg, Some([0.0, 35.0, 20.0, 48.0]));
        assert_eq!(
            BuildSource::parse("a@b.tif").unwrap().path,
            PathBuf::from("a@b.tif")
        );
        assert_eq!(
            tile_numbers(Path::new("VNP46A4.A2016001.h18v04.001.2021125141007.h5")),
            Some((18, 4))
        );
        assert_eq!(tile_numbers(Path::new("h40v04.h5")), None);
        assert_eq!(tile_numbers(Path::new("lights.tif")), None);
    }
}

#[cfg(test)]
mod gdal_tests {
    use super::*;
    use crate::io::reference::reference_info;
    use crate::texture::{Reference, ReferenceOptions};

    fn no_progress() -> impl FnMut(f64, &str) -> bool {
        |_, _| true
    }

    #[test]
    fn a_plain_image_with_bounds_becomes_a_luminance_cog_with_overviews() {
        let dir = tempfile::tempdir().unwrap();
        let jpg = dir.path().join("crop.png");
        // 800×600 sRGB: a lit square on a dark floor.
        let img = image::RgbImage::from_fn(800, 600, |x, y| {
            if (300..340).contains(&x) && (200..240).contains(&y) {
                image::Rgb([255, 255, 255])
            } else {
                image::Rgb([5, 5, 15])
            }
        });
        img.save(&jpg).unwrap();
        let out = dir.path().join("crop.tif");
        let spec = format!("{}@0,35,20,50", jpg.display());
        let mut steps = Vec::new();
        let r = build_reference(
            &[BuildSource::parse(&spec).unwrap()],
            &out,
            &BuildOptions::default(),
            &mut |f, m| {
                steps.push((f, m.to_string()));
                true
            },
        )
        .unwrap();
        assert_eq!(r.reference, out);
        assert!(
            steps.windows(2).all(|w| w[0].0 <= w[1].0),
            "progress goes forward"
        );
        assert_eq!(steps.last().map(|s| s.0), Some(1.0));
        let i = reference_info(&out).unwrap();
        assert_eq!((i.width, i.height), (800, 600));
        assert_eq!(i.geotransform, [0.0, 0.025, 0.0, 50.0, 0.0, -0.025]);
        assert_eq!(
            i.layout,
            crate::io::reference::BandLayout::Luminance { alpha: false }
        );
        assert_eq!(i.data_type, "Float32");
        assert!(i.overviews >= 1, "{i:?}");
        // The values are linear luminance: white 1, the floor its sRGB decode.
        let r = Reference::open_with(
            &out,
            &ReferenceOptions {
                black_level: crate::texture::BlackLevel::None,
                ..Default::default()
            },
        )
        .unwrap();
        let lw = r
            .linear_window(
                (
                    44.4f64.to_radians(),
                    44.6f64.to_radians(),
                    7.6f64.to_radians(),
                    7.9f64.to_radians(),
                ),
                0.025f64.to_radians(),
            )
            .unwrap();
        assert!(
            lw.values.iter().any(|&v| (v - 1.0).abs() < 1e-6),
            "{:?}",
            &lw.values[..8]
        );
        let lut = crate::texture::srgb::decode_lut(8);
        let floor = crate::texture::srgb::luminance(lut[5], lut[5], lut[15]);
        let far = r
            .linear_window(
                (
                    36f64.to_radians(),
                    36.1f64.to_radians(),
                    1f64.to_radians(),
                    1.1f64.to_radians(),
                ),
                0.025f64.to_radians(),
            )
            .unwrap();
        assert!(
            (far.values[0] - floor).abs() < 1e-6,
            "{} vs {floor}",
            far.values[0]
        );
        // No scratch file is left beside the output.
        let names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(
            names
                .iter()
                .all(|n| !n.contains(".lum-") && !n.contains(".tmp")),
            "{names:?}"
        );
        // Without bounds a 4:3 image cannot be placed.
        let e = build_reference(
            &[BuildSource::parse(&jpg.to_string_lossy()).unwrap()],
            &dir.path().join("x.tif"),
            &BuildOptions::default(),
            &mut no_progress(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("crop.png") && e.contains("bounds"), "{e}");
    }

    #[test]
    fn a_colour_picture_becomes_a_jpeg_cog_read_as_srgb() {
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("world.png");
        // 2:1 global, 1200×600: lit in the north-west quarter.
        image::RgbImage::from_fn(1200, 600, |x, y| {
            if x < 600 && y < 300 {
                image::Rgb([250, 200, 120])
            } else {
                image::Rgb([5, 5, 15])
            }
        })
        .save(&png)
        .unwrap();
        let out = dir.path().join("world.tif");
        let opts = BuildOptions {
            jpeg_quality: Some(90),
            ..Default::default()
        };
        let src = [BuildSource::parse(&png.to_string_lossy()).unwrap()];
        build_reference(&src, &out, &opts, &mut no_progress()).unwrap();
        let i = reference_info(&out).unwrap();
        assert_eq!((i.width, i.height), (1200, 600));
        assert_eq!(i.geotransform, [-180.0, 0.3, 0.0, 90.0, 0.0, -0.3]);
        assert_eq!(
            i.layout,
            crate::io::reference::BandLayout::Srgb {
                bits: 8,
                alpha: false
            }
        );
        assert!(i.overviews >= 1, "{i:?}");
        let r = Reference::open_with(
            &out,
            &ReferenceOptions {
                black_level: crate::texture::BlackLevel::None,
                ..Default::default()
            },
        )
        .unwrap();
        let lut = crate::texture::srgb::decode_lut(8);
        let lit = crate::texture::srgb::luminance(lut[250], lut[200], lut[120]);
        let d = 0.3f64.to_radians();
        let w = r
            .linear_window(
                (
                    40f64.to_radians(),
                    41f64.to_radians(),
                    -100f64.to_radians(),
                    -99f64.to_radians(),
                ),
                d,
            )
            .unwrap();
        assert!(
            w.values.iter().all(|v| (v - lit).abs() < 0.02 * lit),
            "{} vs {lit}",
            w.values[0]
        );
        let w = r
            .linear_window(
                (
                    -41f64.to_radians(),
                    -40f64.to_radians(),
                    99f64.to_radians(),
                    100f64.to_radians(),
                ),
                d,
            )
            .unwrap();
        assert!(w.values.iter().all(|v| *v < 0.01), "{}", w.values[0]);
        // Its coarse level is its own overview (opening stays cheap), the
        // same light where the picture is uniform.
        let small = Reference::open_with(
            &out,
            &ReferenceOptions {
                coarse_max_width: 300,
                black_level: crate::texture::BlackLevel::None,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(small.coarse_level(), 2);
        let (cw, _, coarse) = small.coarse_global().level(0).unwrap();
        assert_eq!(cw, 300);
        assert!(
            (coarse[40 * 300 + 40] - lit).abs() < 0.02 * lit,
            "{} vs {lit}",
            coarse[40 * 300 + 40]
        );
        // Not for a grey picture, a VRT, or with a max error.
        let grey = dir.path().join("grey.png");
        image::GrayImage::from_fn(200, 100, |_, _| image::Luma([9]))
            .save(&grey)
            .unwrap();
        let e = build_reference(
            &[BuildSource::parse(&grey.to_string_lossy()).unwrap()],
            &dir.path().join("g.tif"),
            &opts,
            &mut no_progress(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("grey.png") && e.contains("8-bit sRGB"), "{e}");
        let e = build_reference(&src, &dir.path().join("w.vrt"), &opts, &mut no_progress())
            .unwrap_err()
            .to_string();
        assert!(e.contains(".tif"), "{e}");
        let both = BuildOptions {
            max_error: Some(0.01),
            ..opts.clone()
        };
        assert!(
            build_reference(&src, &dir.path().join("b.tif"), &both, &mut no_progress()).is_err()
        );
    }

    #[test]
    fn several_inputs_make_a_vrt_fine_over_coarse_and_cancel_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let global = dir.path().join("global.png");
        image::GrayImage::from_fn(360, 180, |_, _| image::Luma([20]))
            .save(&global)
            .unwrap();
        let fine = dir.path().join("fine.png");
        image::GrayImage::from_fn(100, 80, |_, _| image::Luma([200]))
            .save(&fine)
            .unwrap();
        let srcs = vec![
            BuildSource::parse(&format!("{}@10,40,20,48", fine.display())).unwrap(),
            BuildSource::parse(&global.to_string_lossy()).unwrap(),
        ];
        let e = build_reference(
            &srcs,
            &dir.path().join("r.tif"),
            &BuildOptions::default(),
            &mut no_progress(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains(".vrt"), "{e}");
        let vrt = dir.path().join("r.vrt");
        let rep =
            build_reference(&srcs, &vrt, &BuildOptions::default(), &mut no_progress()).unwrap();
        assert_eq!(rep.cogs.len(), 2);
        assert!(dir.path().join("r_cogs").is_dir());
        let i = reference_info(&vrt).unwrap();
        // At the finest resolution (0.1°), global.
        assert_eq!((i.width, i.height), (3600, 1800));
        assert!(i.vrt_sources_resample);
        let r = Reference::open_with(
            &vrt,
            &ReferenceOptions {
                black_level: crate::texture::BlackLevel::None,
                ..Default::default()
            },
        )
        .unwrap();
        let d = 0.1f64.to_radians();
        let at = |lat: f64, lon: f64| {
            let w = r
                .linear_window(
                    (
                        lat.to_radians(),
                        (lat + 0.2).to_radians(),
                        lon.to_radians(),
                        (lon + 0.2).to_radians(),
                    ),
                    d,
                )
                .unwrap();
            w.values[w.values.len() / 2]
        };
        let lut = crate::texture::srgb::decode_lut(8);
        // The fine raster lies on top where it is, the global elsewhere.
        assert!((at(44.0, 15.0) - lut[200]).abs() < 1e-6);
        assert!((at(30.0, 15.0) - lut[20]).abs() < 1e-6);
        // A cancel: an error, and no output.
        let out = dir.path().join("c.vrt");
        let e = build_reference(&srcs, &out, &BuildOptions::default(), &mut |f, _| f < 0.3)
            .unwrap_err();
        assert!(matches!(e, Error::Cancelled { .. }), "{e:?}");
        assert!(!out.exists());
    }

    #[test]
    fn projected_rasters_are_warped_to_lon_lat_and_unknown_crs_refused() {
        let dir = tempfile::tempdir().unwrap();
        // Web Mercator, 10 km pixels around (0, 0): a constant 0.25.
        let p = dir.path().join("merc.tif");
        let (w, h) = (60, 40);
        let gt = [-300_000.0, 10_000.0, 0.0, 200_000.0, 0.0, -10_000.0];
        crate::io::write_geotiff_f32(&p, w, h, &[&vec![0.25; w * h]], &[], Some(gt), Some(3857))
            .unwrap();
        let out = dir.path().join("ll.tif");
        build_reference(
            &[BuildSource::parse(&p.to_string_lossy()).unwrap()],
            &out,
            &BuildOptions::default(),
            &mut no_progress(),
        )
        .unwrap();
        let i = reference_info(&out).unwrap();
        // ±300 km east–west is ±2.695°; ±200 km north–south ≈ ±1.79°.
        let (lon0, lat1) = (i.geotransform[0], i.geotransform[3]);
        assert!(
            (lon0 + 2.695).abs() < 0.01 && (lat1 - 1.795).abs() < 0.01,
            "{:?}",
            i.geotransform
        );
        let r = Reference::open_with(
            &out,
            &ReferenceOptions {
                black_level: crate::texture::BlackLevel::None,
                ..Default::default()
            },
        )
        .unwrap();
        let lw = r
            .linear_window(
                (
                    -0.5f64.to_radians(),
                    0.5f64.to_radians(),
                    -0.5f64.to_radians(),
                    0.5f64.to_radians(),
                ),
                0.09f64.to_radians(),
            )
            .unwrap();
        assert!(
            lw.values.iter().all(|v| (v - 0.25).abs() < 1e-6),
            "{:?}",
            lw.values
        );
        // An engineering CRS cannot be warped: named.
        let local = dir.path().join("local.tif");
        {
            let driver = gdal::DriverManager::get_driver_by_name("GTiff").unwrap();
            let mut ds = driver
                .create_with_band_type::<f32, _>(&local, 4, 4, 1)
                .unwrap();
            ds.set_geo_transform(&[0.0, 1.0, 0.0, 4.0, 0.0, -1.0])
                .unwrap();
            ds.set_projection(r#"LOCAL_CS["lab bench",UNIT["metre",1]]"#)
                .unwrap();
            ds.close().unwrap();
        }
        let e = build_reference(
            &[BuildSource::parse(&local.to_string_lossy()).unwrap()],
            &dir.path().join("l.tif"),
            &BuildOptions::default(),
            &mut no_progress(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("local.tif") && e.contains("lab bench"), "{e}");
    }

    #[test]
    fn black_marble_hdf5_tiles_are_read_by_their_radiance_layer() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (48, 48);
        // Radiance 0.1 nW·cm⁻²·sr⁻¹ per count, fill 65535 in one corner.
        let mut counts: Vec<u16> = (0..w * h).map(|k| (k % 500) as u16).collect();
        counts[0] = 65535;
        // Placed by its bounding-coordinate attributes.
        let a = dir.path().join("VNP46A4.A2016001.h18v04.001.2021.h5");
        crate::io::refbuild::write_hdf5_fixture(
            &a,
            w,
            h,
            "AllAngle_Composite_Snow_Free",
            &counts,
            65535,
            0.1,
            &[
                ("WestBoundingCoord", "0"),
                ("EastBoundingCoord", "10"),
                ("NorthBoundingCoord", "50"),
                ("SouthBoundingCoord", "40"),
            ],
        );
        let out = dir.path().join("a.tif");
        build_reference(
            &[BuildSource::parse(&a.to_string_lossy()).unwrap()],
            &out,
            &BuildOptions::default(),
            &mut no_progress(),
        )
        .unwrap();
        let i = reference_info(&out).unwrap();
        let d = 10.0 / w as f64;
        assert_eq!(i.geotransform, [0.0, d, 0.0, 50.0, 0.0, -d]);
        let r = Reference::open_with(
            &out,
            &ReferenceOptions {
                black_level: crate::texture::BlackLevel::None,
                ..Default::default()
            },
        )
        .unwrap();
        let lw = r
            .linear_window(
                (
                    40f64.to_radians(),
                    50f64.to_radians(),
                    0.0,
                    10f64.to_radians(),
                ),
                d.to_radians(),
            )
            .unwrap();
        assert_eq!((lw.width, lw.height), (w, h));
        let inp = crate::io::refbuild::BuildInput::open(&a, None).unwrap();
        assert!(inp.driver.starts_with("HDF5"), "{}", inp.driver);
        assert_eq!(inp.layer.as_deref(), Some("AllAngle_Composite_Snow_Free"));
        assert!(lw.values[0].is_nan(), "fill is no data");
        assert!(
            (lw.values[7] - 0.7).abs() < 1e-5,
            "scaled radiance {}",
            lw.values[7]
        );
        // Without bounding attributes: placed by the h18v04 tile number
        // (0…10° E, 40…50° N).
        let b = dir.path().join("VNP46A4.A2016001.h19v05.001.2021.h5");
        crate::io::refbuild::write_hdf5_fixture(
            &b,
            w,
            h,
            "NearNadir_Composite_Snow_Free",
            &counts,
            65535,
            0.1,
            &[],
        );
        let out = dir.path().join("b.tif");
        build_reference(
            &[BuildSource::parse(&b.to_string_lossy()).unwrap()],
            &out,
            &BuildOptions::default(),
            &mut no_progress(),
        )
        .unwrap();
        assert_eq!(
            reference_info(&out).unwrap().geotransform,
            [10.0, d, 0.0, 40.0, 0.0, -d]
        );
        // A product without a radiance layer: named, with what it has.
        let c = dir.path().join("VNP46A4.h18v04.mask.h5");
        crate::io::refbuild::write_hdf5_fixture(
            &c,
            w,
            h,
            "Land_Water_Mask",
            &counts,
            65535,
            1.0,
            &[],
        );
        let e = build_reference(
            &[BuildSource::parse(&c.to_string_lossy()).unwrap()],
            &dir.path().join("c.tif"),
            &BuildOptions::default(),
            &mut no_progress(),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("VNP46A4.h18v04.mask.h5")
                && e.contains("no radiance layer")
                && e.contains("Land_Water_Mask"),
            "{e}"
        );
        // … unless the layer is named.
        let opts = BuildOptions {
            layer: Some("Land_Water_Mask".into()),
            ..Default::default()
        };
        build_reference(
            &[BuildSource::parse(&c.to_string_lossy()).unwrap()],
            &dir.path().join("c.tif"),
            &opts,
            &mut no_progress(),
        )
        .unwrap();
    }
}
