//! Reading texture files into linear luminance.
//!
//! - JPEG / PNG through `image`: 8- and 16-bit channels are sRGB-encoded and
//!   decoded with the exact EOTF (a lookup table per bit depth); colour is
//!   reduced to Y; an alpha channel multiplies the light (transparent = dark).
//! - OpenEXR through `exr`: the first layer's `Y` channel, or `R`, `G`, `B`
//!   reduced to Y, or its only channel; values are already linear.
//! - GeoTIFF (and any other raster GDAL reads) through
//!   [`crate::io::read_raster`]: it must be a global lon/lat grid (north-up
//!   geotransform from (−180, 90), or from (0, 90) for 0…360° grids, which
//!   are rotated to start at the antimeridian). One band is linear luminance
//!   (e.g. VIIRS radiance) taken as it is; three or four bands are an 8-bit
//!   sRGB colour product (+ alpha). Nodata and non-finite values become 0.

use std::io::{Cursor, Read};
use std::path::Path;

use image::DynamicImage;
use rayon::prelude::*;

use super::srgb::{decode_lut, luminance};
use crate::{Error, Result};

/// Decoded images may take this much memory (16384×8192 RGBA16 is 1 GiB).
const MAX_DECODE_BYTES: u64 = 4 << 30;

/// (width, height, row-major linear luminance) of a texture file.
pub(super) fn read_luminance(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
    let mut magic = [0u8; 8];
    let n = std::fs::File::open(path)
        .and_then(|mut f| f.read(&mut magic))
        .map_err(|e| Error::io(path, e))?;
    let magic = &magic[..n];
    if magic.starts_with(&[0x76, 0x2F, 0x31, 0x01]) {
        read_exr(path)
    } else if magic.starts_with(&[0xFF, 0xD8, 0xFF]) || magic.starts_with(b"\x89PNG") {
        read_image(path)
    } else {
        // GeoTIFF, and whatever else GDAL recognises.
        match crate::io::read_raster(path) {
            Ok(r) => from_raster(path, r),
            Err(Error::Gdal { message, .. }) => Err(Error::decode(
                path,
                format!("not a JPEG, PNG, OpenEXR or GDAL-readable raster (GDAL: {message})"),
            )),
            Err(e) => Err(e),
        }
    }
}

/// A GDAL raster as a global luminance grid (see the module documentation).
fn from_raster(path: &Path, r: crate::io::Raster) -> Result<(usize, usize, Vec<f32>)> {
    let (w, h) = (r.width, r.height);
    super::check_grid(w, h, w * h, path)?;
    let wkt = r.crs_wkt.trim_start();
    if wkt.starts_with("PROJCS") || wkt.starts_with("PROJCRS") {
        return Err(Error::decode(
            path,
            "the raster is in a projected CRS; a texture must be a lon/lat grid (EPSG:4326)",
        ));
    }
    let gt = r.geotransform;
    let (dx, dy) = (360.0 / w as f64, 180.0 / h as f64);
    let near = |a: f64, b: f64, tol: f64| (a - b).abs() <= tol;
    let sizes_ok = near(gt[1], dx, 1e-6 * dx) && near(gt[5], -dy, 1e-6 * dy);
    let north_up = gt[2] == 0.0 && gt[4] == 0.0 && near(gt[3], 90.0, 1e-3 * dy);
    let from_antimeridian = near(gt[0], -180.0, 1e-3 * dx);
    let from_greenwich = near(gt[0], 0.0, 1e-3 * dx);
    if !(sizes_ok && north_up && (from_antimeridian || from_greenwich)) {
        return Err(Error::decode(
            path,
            format!(
                "not a global lon/lat grid: geotransform {gt:?}, a {w}×{h} texture needs \
                 [-180 (or 0), {dx}, 0, 90, 0, -{dy}]"
            ),
        ));
    }
    let nodata = r.nodata.map(|n| n as f32);
    let valid = |v: f32| v.is_finite() && Some(v) != nodata;
    let mut y = match r.bands.len() {
        1 => r.bands[0]
            .iter()
            .map(|&v| if valid(v) { v } else { 0.0 })
            .collect::<Vec<f32>>(),
        3 | 4 => {
            let lut = decode_lut(8);
            let code = |band: usize, k: usize| -> Result<f32> {
                let v = r.bands[band][k];
                if !(0.0..=255.0).contains(&v) {
                    return Err(Error::decode_at(
                        path,
                        format!("band {}, pixel ({}, {})", band + 1, k % w, k / w),
                        format!("value {v} outside 0…255: colour rasters must be 8-bit sRGB"),
                    ));
                }
                Ok(v)
            };
            let mut y = Vec::with_capacity(w * h);
            for k in 0..w * h {
                if !valid(r.bands[0][k]) {
                    y.push(0.0);
                    continue;
                }
                let c = |b: usize| code(b, k).map(|v| lut[v.round() as usize]);
                let mut l = luminance(c(0)?, c(1)?, c(2)?);
                if r.bands.len() == 4 {
                    l *= code(3, k)? / 255.0;
                }
                y.push(l);
            }
            y
        }
        n => {
            return Err(Error::decode(
                path,
                format!(
                    "{n} bands: a texture needs 1 (linear luminance) or 3–4 (8-bit sRGB + alpha)"
                ),
            ));
        }
    };
    if from_greenwich && !from_antimeridian {
        // Column 0 at 0°: rotate each row so that it starts at −180°.
        for row in y.chunks_exact_mut(w) {
            row.rotate_left(w / 2);
        }
    }
    Ok((w, h, y))
}

fn map_image_err(path: &Path, e: image::ImageError) -> Error {
    match e {
        image::ImageError::IoError(io) => Error::io(path, io),
        image::ImageError::Limits(l) => Error::Limits {
            message: format!("{}: {l}", path.display()),
        },
        other => Error::decode(path, other.to_string()),
    }
}

/// A reader of the image in `bytes` (from `path`, for the errors), its
/// format guessed from the content and its decoder's allocations capped at
/// `max_alloc_bytes`.
pub(crate) fn limited_reader<'a>(
    bytes: &'a [u8],
    path: &Path,
    max_alloc_bytes: u64,
) -> Result<image::ImageReader<Cursor<&'a [u8]>>> {
    let mut r = image::ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?;
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(max_alloc_bytes);
    r.limits(limits);
    Ok(r)
}

fn read_image(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let reader = || limited_reader(&bytes, path, MAX_DECODE_BYTES);
    // The size check first: a wrong file fails before a long decode.
    let (w, h) = reader()?
        .into_dimensions()
        .map_err(|e| map_image_err(path, e))?;
    let (w, h) = (w as usize, h as usize);
    super::check_grid(w, h, w * h, path)?;
    if reader()?.format() == Some(image::ImageFormat::Jpeg) {
        // The JPEG decoder pads a truncated file with grey instead of failing.
        crate::camera::exif::check_jpeg_structure(&bytes, path)?;
    }
    let img = reader()?.decode().map_err(|e| map_image_err(path, e))?;
    let mut out = vec![0f32; w * h];
    match img {
        DynamicImage::ImageLuma8(b) => convert(&mut out, b.as_raw(), 1, &decode_lut(8)),
        DynamicImage::ImageLumaA8(b) => convert(&mut out, b.as_raw(), 2, &decode_lut(8)),
        DynamicImage::ImageRgb8(b) => convert(&mut out, b.as_raw(), 3, &decode_lut(8)),
        DynamicImage::ImageRgba8(b) => convert(&mut out, b.as_raw(), 4, &decode_lut(8)),
        DynamicImage::ImageLuma16(b) => convert(&mut out, b.as_raw(), 1, &decode_lut(16)),
        DynamicImage::ImageLumaA16(b) => convert(&mut out, b.as_raw(), 2, &decode_lut(16)),
        DynamicImage::ImageRgb16(b) => convert(&mut out, b.as_raw(), 3, &decode_lut(16)),
        DynamicImage::ImageRgba16(b) => convert(&mut out, b.as_raw(), 4, &decode_lut(16)),
        // Float images are linear already (not produced by the JPEG/PNG
        // decoders, kept for completeness).
        other => {
            let rgba = other.into_rgba32f();
            out.par_iter_mut()
                .zip(rgba.as_raw().par_chunks(4))
                .for_each(|(o, p)| {
                    *o = luminance(p[0], p[1], p[2]) * p[3];
                });
        }
    }
    Ok((w, h, out))
}

/// One pixel of `channels` sRGB codes (grey, grey+alpha, RGB, RGBA) to linear Y.
fn convert<T: Copy + Into<usize> + Sync>(out: &mut [f32], raw: &[T], channels: usize, lut: &[f32]) {
    let max = (lut.len() - 1) as f32;
    out.par_chunks_mut(4096)
        .zip(raw.par_chunks(4096 * channels))
        .for_each(|(o, px)| {
            for (o, p) in o.iter_mut().zip(px.chunks_exact(channels)) {
                let c = |k: usize| lut[p[k].into()];
                // Alpha is linear coverage, not sRGB-encoded.
                let a = |k: usize| {
                    let code: usize = p[k].into();
                    code as f32 / max
                };
                *o = match channels {
                    1 => c(0),
                    2 => c(0) * a(1),
                    3 => luminance(c(0), c(1), c(2)),
                    _ => luminance(c(0), c(1), c(2)) * a(3),
                };
            }
        });
}

fn read_exr(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
    let image = exr::prelude::read_first_flat_layer_from_file(path)
        .map_err(|e| Error::decode(path, format!("OpenEXR: {e}")))?;
    let layer = &image.layer_data;
    let (w, h) = (layer.size.width(), layer.size.height());
    super::check_grid(w, h, w * h, path)?;
    let channels = &layer.channel_data.list;
    let find = |name: &str| channels.iter().find(|c| c.name.to_string() == name);
    let values = |c: &exr::image::AnyChannel<exr::image::FlatSamples>| -> Result<Vec<f32>> {
        let v: Vec<f32> = c.sample_data.values_as_f32().collect();
        if v.len() != w * h {
            return Err(Error::decode_at(
                path,
                format!("channel {}", c.name),
                format!(
                    "{} samples for a {w}×{h} layer (subsampled channels are not supported)",
                    v.len()
                ),
            ));
        }
        Ok(v)
    };
    let y = if let Some(y) = find("Y") {
        values(y)?
    } else if let (Some(r), Some(g), Some(b)) = (find("R"), find("G"), find("B")) {
        let (r, g, b) = (values(r)?, values(g)?, values(b)?);
        r.iter()
            .zip(&g)
            .zip(&b)
            .map(|((&r, &g), &b)| luminance(r, g, b))
            .collect()
    } else if channels.len() == 1 {
        values(&channels[0])?
    } else {
        let names: Vec<String> = channels.iter().map(|c| c.name.to_string()).collect();
        return Err(Error::decode(
            path,
            format!(
                "OpenEXR: no Y or R,G,B channel in the first layer (channels: {})",
                names.join(", ")
            ),
        ));
    };
    Ok((w, h, y))
}

/// Linear luminance of raster bands read from `path` (row-major, all of
/// one length) laid out as `layout`, NaN where there is no data.
///
/// - Luminance: band 1 as it is, negative values 0; no data where it is not
///   finite, equals `nodata`, or the alpha band (band 2) is 0.
/// - sRGB: bands 1–3 decoded (`bits`-bit codes, exact transfer function)
///   to Y (BT.709), times the alpha band (band 4) as a fraction of its
///   full scale; no data where alpha is 0 or all three codes equal
///   `nodata`.
///
/// # Errors
/// Too few bands, or an sRGB code outside `0 ..= 2^bits − 1` (naming the
/// file, the band and the pixel of the window).
pub(crate) fn luminance_of_bands(
    bands: &[Vec<f32>],
    layout: crate::io::reference::BandLayout,
    nodata: Option<f64>,
    path: &Path,
) -> Result<Vec<f32>> {
    use crate::io::reference::BandLayout;
    if bands.len() < layout.band_count() {
        return Err(Error::decode(
            path,
            format!(
                "{} bands read, the layout needs {}",
                bands.len(),
                layout.band_count()
            ),
        ));
    }
    let is_nodata = |v: f32| nodata.is_some_and(|nd| f64::from(v) == nd);
    match layout {
        BandLayout::Luminance { alpha } => Ok(bands[0]
            .par_iter()
            .enumerate()
            .map(|(k, &v)| {
                if !v.is_finite() || is_nodata(v) || (alpha && !(bands[1][k] > 0.0)) {
                    f32::NAN
                } else {
                    v.max(0.0)
                }
            })
            .collect()),
        BandLayout::Srgb { bits, alpha } => {
            let lut = decode_lut(bits);
            let max = (lut.len() - 1) as f32;
            let n = bands[0].len();
            let mut out = vec![0f32; n];
            const CHUNK: usize = 16_384;
            out.par_chunks_mut(CHUNK)
                .enumerate()
                .try_for_each(|(c, o)| -> Result<()> {
                    for (i, o) in o.iter_mut().enumerate() {
                        let k = c * CHUNK + i;
                        let a = if alpha { bands[3][k] / max } else { 1.0 };
                        let (r, g, b) = (bands[0][k], bands[1][k], bands[2][k]);
                        if !(a > 0.0) || (is_nodata(r) && is_nodata(g) && is_nodata(b)) {
                            *o = f32::NAN;
                            continue;
                        }
                        let mut idx = [0usize; 3];
                        for (j, v) in [r, g, b].into_iter().enumerate() {
                            if !(0.0..=max).contains(&v) {
                                return Err(Error::decode_at(
                                    path,
                                    format!("band {}, window pixel {k}", j + 1),
                                    format!(
                                        "value {v} outside 0…{max}: a colour reference is \
                                         {bits}-bit sRGB"
                                    ),
                                ));
                            }
                            idx[j] = (v + 0.5) as usize;
                        }
                        *o = luminance(lut[idx[0]], lut[idx[1]], lut[idx[2]]) * a.min(1.0);
                    }
                    Ok(())
                })?;
            Ok(out)
        }
    }
}
