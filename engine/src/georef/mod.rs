//! First georeferencing (paper §2.7, DESIGN §3): the checks on a GCP list,
//! the warp of the photo onto a north-up EPSG:4326 grid at its own ground
//! resolution through the native thin-plate spline, and the files GIS users
//! open:
//!
//! - `<id>_rect.tif`: RGB + alpha Cloud-Optimised GeoTIFF (tiled, internal
//!   overviews, DEFLATE), EPSG:4326, north-up geotransform, with the
//!   caller's metadata tags ([`write_rectified_geotiff`]);
//! - `<id>_map.tif`: the same photo in another CRS and/or at another pixel
//!   size, warped from the photo ([`map`], [`write_map_geotiff`]);
//! - `<id>.vrt`: a VRT over the source photo with the GCPs, so that
//!   `gdalwarp -tps` or QGIS can redo the warp ([`write_gcp_vrt`]);
//! - `<id>_pixel_mapping.csv`: `sourceX,sourceY,mapX,mapY,geoX,geoY`
//!   ([`write_pixel_mapping_csv`]);
//! - a side-by-side PNG, photo with its GCPs | rectified image with the
//!   mapped points ([`write_comparison_png`], every N frames:
//!   [`comparison_due`]).
//!
//! [`dense`] makes GCPs and GDAL geolocation arrays from a fitted physical
//! camera instead of from a grid through a fitted image transform.
//!
//! Conventions: as [`crate::warp`] (GCP longitudes/latitudes in degrees,
//! pixel/line with (0, 0) the top-left corner of the top-left pixel).
//!
//! ```no_run
//! # fn demo(photo: &image::RgbImage, gcps: &[issgeo::warp::Gcp]) -> issgeo::Result<()> {
//! use issgeo::georef::{self, GeorefOptions};
//! let g = georef::georeference(photo, gcps, &GeorefOptions::default())?;
//! let dir = std::path::Path::new("geo");
//! georef::write_outputs(dir, "ISS067-E-364481", std::path::Path::new("raw/ISS067-E-364481.JPG"), &g, gcps)?;
//! # Ok(()) }
//! ```

pub mod checks;
pub mod dense;
pub mod map;

pub use checks::{CheckOptions, CheckSummary, GcpCheckError, check_gcps, check_output_grid};

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::warp::{self, Gcp, GeoGrid, MeshStats, Resampling, Tps};
use crate::{Error, Result};

/// How to georeference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeorefOptions {
    pub resampling: Resampling,
    /// TPS regularisation λ ≥ 0 (0 = the spline passes through every GCP,
    /// as `gdalwarp -tps`; see [`crate::warp::tps`] for its scale).
    pub lambda: f64,
    /// Largest mesh interpolation error, source pixels (GDAL's 0.125).
    pub max_err_px: f64,
    pub checks: CheckOptions,
    /// Output grid to use instead of the suggested one (e.g. to put several
    /// frames on one grid); `None` = [`warp::suggest_output_grid_from`].
    pub grid: Option<GeoGrid>,
    /// GCP count and output size limits (`[limits]`).
    pub limits: crate::limits::Limits,
}

impl Default for GeorefOptions {
    fn default() -> Self {
        GeorefOptions {
            resampling: Resampling::Bilinear,
            lambda: 0.0,
            max_err_px: 0.125,
            checks: CheckOptions::default(),
            grid: None,
            limits: crate::limits::Limits::default(),
        }
    }
}

/// What a georeferencing did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeorefStats {
    pub checks: CheckSummary,
    /// GCPs given.
    pub gcps: usize,
    /// GCPs folded into another one with the same source position.
    pub merged: usize,
    /// Ground size of an output pixel (north–south), metres.
    pub gsd_m: f64,
    /// Output pixels with data (alpha > 0).
    pub valid_pixels: usize,
    /// RMS distance, source pixels, between each GCP's pixel and the
    /// inverse spline at its ground position (0 up to rounding for λ = 0).
    pub gcp_rms_px: f64,
    pub mesh: MeshStats,
}

/// A georeferenced photo.
#[derive(Clone, Debug)]
pub struct Georef {
    /// The output grid (EPSG:4326, north-up).
    pub grid: GeoGrid,
    /// The rectified photo on `grid`; alpha 0 where the photo does not
    /// cover the pixel.
    pub rgba: image::RgbaImage,
    /// The inverse spline (lon/lat degrees → source pixel) used for the warp.
    pub inverse: Tps,
    /// `(kept, merged)` GCP indices folded together (same source position).
    pub merged: Vec<(usize, usize)>,
    /// Width and height of the photo that was warped, pixels.
    pub photo_size: (u32, u32),
    pub stats: GeorefStats,
}

/// Checks `gcps` ([`checks`]), fits the splines with `opts.lambda`, picks
/// the output grid (EPSG:4326 at the photo's median ground resolution) and
/// warps `photo` on it through the adaptive mesh. Check failures come back
/// as `Error::Parameter` (name "gcps") or `Error::Limits` with the
/// [`GcpCheckError::status`] code at the start of the message; call
/// [`check_gcps`] / [`check_output_grid`] first to get the typed status.
pub fn georeference(photo: &image::RgbImage, gcps: &[Gcp], opts: &GeorefOptions) -> Result<Georef> {
    if !(opts.lambda.is_finite() && opts.lambda >= 0.0) {
        return Err(Error::param(
            "lambda",
            format!("{} is not a finite value ≥ 0", opts.lambda),
        ));
    }
    opts.limits.check_gcps("the GCP set", gcps.len())?;
    let summary = check_gcps(gcps, &opts.checks)?;
    let (w, h) = photo.dimensions();
    let grid = match opts.grid {
        Some(g) => {
            g.validate()?;
            g
        }
        None => check_output_grid(gcps, w, h, opts.lambda)?.0,
    };
    opts.limits
        .check_output("the rectified frame", grid.width as u64, grid.height as u64)?;
    let fit = warp::fit_ground_to_image(gcps, opts.lambda)?;
    let inverse = fit.tps;
    let mesh = warp::build_warp_mesh(&inverse, &grid, w, h, opts.max_err_px)?;
    let out = warp::resample::resample_rgb(photo, &mesh, opts.resampling)?;
    let sum2: f64 = gcps
        .iter()
        .map(|g| {
            let (p, l) = inverse.eval(g.lon_deg, g.lat_deg);
            (p - g.pixel).powi(2) + (l - g.line).powi(2)
        })
        .sum();
    let gsd_m = -grid.dlat_deg * crate::earth::SPHERE_RADIUS_M.to_radians();
    Ok(Georef {
        grid,
        stats: GeorefStats {
            checks: summary,
            gcps: gcps.len(),
            merged: fit.merged.len(),
            gsd_m,
            valid_pixels: out.stats.valid_pixels,
            gcp_rms_px: (sum2 / gcps.len() as f64).sqrt(),
            mesh: mesh.stats,
        },
        rgba: out.rgba,
        inverse,
        merged: fit.merged,
        photo_size: (w, h),
    })
}

/// What goes into a frame's GeoTIFFs beyond the pixels: metadata tags
/// (`KEY`, value; GDAL metadata of the default domain) and creation
/// options of GDAL's COG driver (`KEY=VALUE`, over
/// [`crate::io::cog::DEFAULT_COG_OPTIONS`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CogOptions {
    pub tags: Vec<(String, String)>,
    pub creation_options: Vec<String>,
}

/// Paths of the files [`write_outputs`] wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GeorefPaths {
    pub rect_tif: PathBuf,
    pub vrt: PathBuf,
    pub pixel_mapping_csv: PathBuf,
}

/// The output file names of frame `id` in `dir`.
pub fn output_paths(dir: &Path, id: &str) -> GeorefPaths {
    GeorefPaths {
        rect_tif: dir.join(format!("{id}_rect.tif")),
        vrt: dir.join(format!("{id}.vrt")),
        pixel_mapping_csv: dir.join(format!("{id}_pixel_mapping.csv")),
    }
}

/// Writes `<id>_rect.tif`, `<id>.vrt` (over `photo_path`, which must be the
/// photo that was georeferenced: its size is checked) and
/// `<id>_pixel_mapping.csv` into `dir`, each atomically; the GeoTIFF has no
/// metadata tags and the default creation options ([`write_outputs_with`]).
pub fn write_outputs(
    dir: &Path,
    id: &str,
    photo_path: &Path,
    georef: &Georef,
    gcps: &[Gcp],
) -> Result<GeorefPaths> {
    write_outputs_with(dir, id, photo_path, georef, gcps, &CogOptions::default())
}

/// [`write_outputs`] with the GeoTIFF's tags and creation options.
pub fn write_outputs_with(
    dir: &Path,
    id: &str,
    photo_path: &Path,
    georef: &Georef,
    gcps: &[Gcp],
    cog: &CogOptions,
) -> Result<GeorefPaths> {
    let paths = output_paths(dir, id);
    // The VRT first: it checks the photo, before the large GeoTIFF is made.
    write_gcp_vrt(&paths.vrt, photo_path, gcps, Some(georef.photo_size))?;
    write_rectified_geotiff(&paths.rect_tif, georef, cog)?;
    write_pixel_mapping_csv(&paths.pixel_mapping_csv, &georef.grid, gcps)?;
    Ok(paths)
}

/// The path of frame `id`'s map product in `dir` (`<id>_map.tif`).
pub fn map_path(dir: &Path, id: &str) -> PathBuf {
    dir.join(format!("{id}_map.tif"))
}

/// The rectified photo as an RGB + alpha Cloud-Optimised GeoTIFF
/// (EPSG:4326, the grid's north-up geotransform, pixel-is-area, tiled,
/// internal overviews), atomically.
pub fn write_rectified_geotiff(path: &Path, georef: &Georef, cog: &CogOptions) -> Result<()> {
    let (w, h) = georef.rgba.dimensions();
    crate::io::cog::write_cog_rgba(
        path,
        &crate::io::cog::CogFrame {
            width: w as usize,
            height: h as usize,
            rgba: georef.rgba.as_raw(),
            geotransform: georef.grid.geotransform(),
            crs: "EPSG:4326",
            metadata: &cog.tags,
            options: &cog.creation_options,
        },
    )
}

/// The map product ([`map::warp_map`]) as a Cloud-Optimised GeoTIFF in its
/// CRS, atomically.
pub fn write_map_geotiff(
    path: &Path,
    product: &map::MapProduct,
    spec: &map::MapSpec,
    cog: &CogOptions,
) -> Result<()> {
    let (w, h) = product.rgba.dimensions();
    crate::io::cog::write_cog_rgba(
        path,
        &crate::io::cog::CogFrame {
            width: w as usize,
            height: h as usize,
            rgba: product.rgba.as_raw(),
            geotransform: product.grid.geotransform(),
            crs: &spec.crs.wkt,
            metadata: &cog.tags,
            options: &cog.creation_options,
        },
    )
}

/// A GDAL VRT over `photo_path` with `gcps` (EPSG:4326); `expect_size` is
/// checked against the photo GDAL reads. See [`crate::io::vrt::write_gcp_vrt`].
pub fn write_gcp_vrt(
    path: &Path,
    photo_path: &Path,
    gcps: &[Gcp],
    expect_size: Option<(u32, u32)>,
) -> Result<()> {
    crate::io::write_gcp_vrt(path, photo_path, gcps, expect_size)
}

/// The rows of `<id>_pixel_mapping.csv`: header
/// `sourceX,sourceY,mapX,mapY,geoX,geoY`, one row per GCP: its source
/// column and row (pixel/line, the row **downward-positive**, unlike the
/// `−row` of QGIS `.points`), its longitude and latitude (degrees), and its
/// continuous position in the rectified image (column, row) from the grid's
/// geotransform.
pub fn pixel_mapping_csv(grid: &GeoGrid, gcps: &[Gcp]) -> String {
    let mut s = String::from("sourceX,sourceY,mapX,mapY,geoX,geoY\n");
    for g in gcps {
        let (gx, gy) = grid.lonlat_to_pixel(g.lon_deg, g.lat_deg);
        let _ = writeln!(
            s,
            "{:.4},{:.4},{:.10},{:.10},{:.4},{:.4}",
            g.pixel, g.line, g.lon_deg, g.lat_deg, gx, gy
        );
    }
    s
}

/// Writes [`pixel_mapping_csv`] to `path`, atomically.
pub fn write_pixel_mapping_csv(path: &Path, grid: &GeoGrid, gcps: &[Gcp]) -> Result<()> {
    crate::io::write_bytes_atomic(path, pixel_mapping_csv(grid, gcps).as_bytes())
}

/// Whether frame `frame_index` (0-based) gets a comparison PNG when one is
/// written every `every` frames (0 = never); the first frame always does.
pub fn comparison_due(frame_index: usize, every: usize) -> bool {
    every != 0 && frame_index.is_multiple_of(every)
}

/// Background of the rectified half where it has no data.
const NO_DATA_GREY: [u8; 3] = [48, 48, 56];

fn draw_cross(img: &mut image::RgbImage, x: f64, y: f64, r: i64, colour: [u8; 3]) {
    if !(x.is_finite() && y.is_finite()) {
        return;
    }
    let (cx, cy) = (x.floor() as i64, y.floor() as i64);
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    for d in -r..=r {
        for (px, py) in [(cx + d, cy), (cx, cy + d)] {
            if (0..w).contains(&px) && (0..h).contains(&py) {
                img.put_pixel(px as u32, py as u32, image::Rgb(colour));
            }
        }
    }
}

/// The side-by-side quick look as an image: left the photo with every GCP
/// as a green cross, right the rectified image (no-data grey) with each
/// GCP's mapped position (from its lon/lat through the geotransform) as a
/// red cross; both halves scaled to `height_px` rows (at most the photo's).
pub fn comparison_image(
    photo: &image::RgbImage,
    georef: &Georef,
    gcps: &[Gcp],
    height_px: u32,
) -> Result<image::RgbImage> {
    let (pw, ph) = photo.dimensions();
    let (rw, rh) = georef.rgba.dimensions();
    if pw == 0 || ph == 0 || rw == 0 || rh == 0 || height_px == 0 {
        return Err(Error::param(
            "comparison image",
            format!("empty input: photo {pw}x{ph}, rectified {rw}x{rh}, height {height_px}"),
        ));
    }
    let h = height_px.min(ph);
    let scale_p = f64::from(h) / f64::from(ph);
    let scale_r = f64::from(h) / f64::from(rh);
    let wl = ((f64::from(pw) * scale_p).round() as u32).max(1);
    let wr = ((f64::from(rw) * scale_r).round() as u32).max(1);
    let filter = image::imageops::FilterType::Triangle;
    let mut left = image::imageops::resize(photo, wl, h, filter);
    let flat = image::RgbImage::from_fn(rw, rh, |x, y| {
        let p = georef.rgba.get_pixel(x, y).0;
        let a = u32::from(p[3]);
        let mix =
            |c: usize| ((u32::from(p[c]) * a + u32::from(NO_DATA_GREY[c]) * (255 - a)) / 255) as u8;
        image::Rgb([mix(0), mix(1), mix(2)])
    });
    let mut right = image::imageops::resize(&flat, wr, h, filter);
    let r = i64::from((h / 120).max(2));
    for g in gcps {
        draw_cross(
            &mut left,
            g.pixel * scale_p,
            g.line * scale_p,
            r,
            [0, 255, 0],
        );
        let (gx, gy) = georef.grid.lonlat_to_pixel(g.lon_deg, g.lat_deg);
        draw_cross(&mut right, gx * scale_r, gy * scale_r, r, [255, 40, 40]);
    }
    let gap = 4;
    let mut out = image::RgbImage::from_pixel(wl + gap + wr, h, image::Rgb([255, 255, 255]));
    image::imageops::replace(&mut out, &left, 0, 0);
    image::imageops::replace(&mut out, &right, i64::from(wl + gap), 0);
    Ok(out)
}

/// Writes [`comparison_image`] as a PNG, atomically.
pub fn write_comparison_png(
    path: &Path,
    photo: &image::RgbImage,
    georef: &Georef,
    gcps: &[Gcp],
    height_px: u32,
) -> Result<()> {
    let img = comparison_image(photo, georef, gcps, height_px)?;
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| Error::param("comparison PNG", format!("{}: {e}", path.display())))?;
    crate::io::write_bytes_atomic(path, &bytes)
}

#[cfg(test)]
mod tests;
