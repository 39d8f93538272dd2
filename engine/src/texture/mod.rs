//! The night-lights reference: linear luminance on longitude/latitude
//! (plate carrée) grids with mip pyramids for filtered sampling.
//!
//! - [`Texture`] is what the renderer samples: one grid in memory (a global
//!   2:1 texture loaded whole, as the bundled one), or a stack of regional
//!   windows over a coarse global grid ([`Texture::stacked`]).
//! - [`Reference`] is a raster of any size and extent read through GDAL
//!   (GeoTIFF, COG, VRT of fine regional rasters over a coarse global one,
//!   or a plain 2:1 JPEG/PNG): it keeps a coarse level of the whole raster
//!   in memory and reads, per frame, only the windows the frame sees, at
//!   the overview levels its footprints need ([`Reference::texture_for_camera`]).
//! - [`build`] turns downloaded products into a tiled luminance COG with
//!   overviews, or a VRT over several (`issgeo reference build`).
//!
//! Conventions:
//! - A global grid is 2:1 (width = 2 × height). Texel (i, j) covers
//!   longitudes [−180 + i·360/W, −180 + (i+1)·360/W) degrees and latitudes
//!   from 90 − j·180/H down to 90 − (j+1)·180/H; its centre is at
//!   (i + 0.5, j + 0.5). Column 0 starts at the antimeridian, row 0 at the
//!   North Pole (GDAL's north-up geotransform `[−180, 360/W, 0, 90, 0, −180/H]`).
//!   A regional grid is the same over its own rectangle ([`GridExtent`]).
//! - Values are **linear** luminance, Y = 0.2126 R + 0.7152 G + 0.0722 B of
//!   linear (decoded) sRGB. For 8-bit images 1.0 is a white pixel, so values
//!   are in 0..1; floating-point sources (EXR, GeoTIFF) keep their own scale
//!   (e.g. radiance).
//! - An optional *black level* (the colour products' dark ocean and land
//!   floor) is subtracted at load and the result clamped at 0, so that only
//!   lights remain. It is in the same linear luminance units.
//! - Level 0 is the full grid; level k+1 halves each side (rounding up) by
//!   area averaging, down to 1×1 (a window of a [`Reference`] stops at the
//!   level of the coarse grid beneath it).

pub mod build;
pub(crate) mod decode;
mod grid;
mod reference;
mod resample;
pub mod srgb;

use std::f64::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use grid::Grid;
pub use grid::GridExtent;
#[cfg(test)]
use grid::{fast_log2, fract_floor};
pub use reference::{
    LinearWindow, Reference, ReferenceOptions, WindowReport, grid_region, visible_disc_bounds,
};

use crate::{Error, Result};

/// How to find the floor subtracted from every texel at load.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BlackLevel {
    /// Estimate it from the data: the [`BlackLevel::AUTO_PERCENTILE`]-th
    /// percentile of all texels. Lights cover a few per cent of the globe and
    /// the dark ocean most of it, so this lands on the ocean floor; a product
    /// whose background is already 0 gets 0.
    Auto,
    /// Subtract this linear luminance.
    Fixed(f32),
    /// Keep the values as they are.
    None,
}

impl BlackLevel {
    /// The percentile used by [`BlackLevel::Auto`].
    ///
    /// Measured on the shared textures (linear luminance, 1 = white): the
    /// VIIRS Black Marble colour mosaic has a uniform ocean of 0.00175
    /// (≈ sRGB (5, 5, 15)) over the 5th–60th percentiles of its non-zero
    /// texels, a land background of 0.003 (Amazon) – 0.019 (Sahara), ice at
    /// 0.032–0.035, and lit cities at 0.7–1.0 (Paris 0.98); the 25th
    /// percentile is the ocean value. The DMSP-era textures give 0.0002 and
    /// 0 (their oceans are black).
    pub const AUTO_PERCENTILE: f64 = 25.0;
}

/// Options of [`Texture::load_with`] and [`Texture::from_luminance_with`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TextureOptions {
    /// Floor to subtract (default [`BlackLevel::Auto`]).
    pub black_level: BlackLevel,
    /// Downsample at load (area averaging) to at most this width, keeping
    /// 2:1; the width used is `max_width` rounded down to an even number.
    /// `None` keeps the full resolution (16384×8192 takes 512 MB + 170 MB of mips).
    pub max_width: Option<usize>,
}

impl Default for TextureOptions {
    fn default() -> Self {
        TextureOptions {
            black_level: BlackLevel::Auto,
            max_width: None,
        }
    }
}

/// cos φ for a latitude in [−π/2, π/2], as sin(π/2 − |φ|) by its Taylor
/// series to the 13th power (error < 1e-9; relative accuracy is kept near the
/// poles, and the pole itself gives exactly 0), evaluated in Estrin's scheme
/// for a short dependency chain. Footprint arithmetic only.
#[inline(always)]
pub(crate) fn cos_lat(lat_rad: f64) -> f64 {
    let c = FRAC_PI_2 - lat_rad.abs();
    let c2 = c * c;
    let c4 = c2 * c2;
    let c8 = c4 * c4;
    let lo = (1.0 - c2 * (1.0 / 6.0)) + c4 * (1.0 / 120.0 - c2 * (1.0 / 5040.0));
    let hi = (1.0 / 362_880.0 - c2 * (1.0 / 39_916_800.0)) + c4 * (1.0 / 6_227_020_800.0);
    c * (lo + c8 * hi)
}

/// A night-lights texture: one grid or a stack of grids, each with its mip
/// pyramid.
///
/// A texture loaded from a file ([`Texture::load`]) or built from a global
/// 2:1 buffer ([`Texture::from_luminance`]) is one global grid. A
/// [`Reference`] builds, per frame, a *stack*: regional windows at the
/// resolutions the frame needs, finest first, over its coarse global level.
/// A stack samples each point from the first grid that holds the whole
/// filter of that sample (see [`Texture::sample`]), so it gives what one
/// grid at the finest resolution would give wherever the windows reach.
/// Grids are shared (`Arc`): cloning a texture or stacking windows over
/// the coarse level copies no texel.
#[derive(Clone)]
pub struct Texture {
    /// Never empty; the last grid serves what the others do not.
    grids: Vec<Arc<Grid>>,
    source: PathBuf,
    black_level: f32,
}

impl std::fmt::Debug for Texture {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Texture")
            .field("source", &self.source)
            .field("grids", &self.grids.len())
            .field("width", &self.width())
            .field("height", &self.height())
            .field("levels", &self.level_count())
            .field("black_level", &self.black_level)
            .finish()
    }
}

impl Texture {
    /// Load a texture with the default options (automatic black level, full
    /// resolution).
    pub fn load(path: &Path) -> Result<Texture> {
        Texture::load_with(path, &TextureOptions::default())
    }

    /// Load a texture: JPEG or PNG (8- or 16-bit sRGB, grey or colour; alpha
    /// multiplies the light), OpenEXR (first layer, a `Y` channel or
    /// `R`,`G`,`B`, linear), or GeoTIFF / any GDAL raster on a global lon/lat
    /// grid (1 band = linear luminance, 3–4 bands = 8-bit sRGB + alpha;
    /// nodata → 0). The format is taken from the file's first bytes, not its
    /// name. The whole file is decoded: for large or regional rasters use a
    /// [`Reference`], which reads windows.
    ///
    /// # Errors
    /// [`Error::Io`], [`Error::Decode`] naming the file (unknown format,
    /// corrupt or truncated data, a grid that is not 2:1 or not global),
    /// [`Error::Gdal`], [`Error::Limits`].
    pub fn load_with(path: &Path, opts: &TextureOptions) -> Result<Texture> {
        let (width, height, data) = decode::read_luminance(path)?;
        Texture::from_luminance_with(width, height, data, path, opts)
    }

    /// A texture from linear luminance already in memory, taken as it is (no
    /// black level, full resolution). `source` names it in messages.
    pub fn from_luminance(
        width: usize,
        height: usize,
        data: Vec<f32>,
        source: &Path,
    ) -> Result<Texture> {
        let opts = TextureOptions {
            black_level: BlackLevel::None,
            max_width: None,
        };
        Texture::from_luminance_with(width, height, data, source, &opts)
    }

    /// [`Texture::from_luminance`] with downsampling and black level.
    pub fn from_luminance_with(
        width: usize,
        height: usize,
        data: Vec<f32>,
        source: &Path,
        opts: &TextureOptions,
    ) -> Result<Texture> {
        check_grid(width, height, data.len(), source)?;
        check_finite(&data, width, source)?;
        let (mut width, mut height, mut data) = (width, height, data);
        if let Some(max_w) = opts.max_width {
            let target = max_w & !1;
            if target < 2 {
                return Err(Error::param(
                    "max_width",
                    format!("{max_w} leaves no 2:1 grid (need ≥ 2)"),
                ));
            }
            if target < width {
                data = resample::resample_area(&data, width, height, target, target / 2);
                (width, height) = (target, target / 2);
            }
        }
        let black_level = resolve_black_level(opts.black_level, &data)?;
        subtract_black_level(&mut data, black_level);
        Ok(Texture {
            grids: vec![Arc::new(Grid::new(
                GridExtent::global(width, height),
                data,
                None,
                [true; 4],
            ))],
            source: source.to_path_buf(),
            black_level,
        })
    }

    /// A one-grid texture over any lon/lat rectangle `extent` (regional or
    /// global) from its level-0 linear luminance (row-major from the north
    /// edge, finite, taken as it is), with mip levels down to 1×1 or to
    /// `max_level`. `black_level` is only recorded (it says what was
    /// subtracted before). Outside the extent it samples 0.
    ///
    /// # Errors
    /// [`Error::Decode`] naming `source`: an extent off the globe or empty,
    /// a buffer of the wrong length, a value that is not finite.
    pub fn from_grid(
        extent: GridExtent,
        data: Vec<f32>,
        source: &Path,
        max_level: Option<usize>,
        black_level: f32,
    ) -> Result<Texture> {
        Texture::window(extent, data, source, max_level, black_level, [true; 4])
    }

    /// [`Texture::from_grid`] for a window of a larger raster, to be
    /// stacked over coarser grids: `data_edges` (north, south, west, east)
    /// say which of its edges are the raster's own. On the others a sample
    /// whose filter would reach past the edge is left to the next grid of
    /// the stack ([`Texture::sample`]).
    pub(crate) fn window(
        extent: GridExtent,
        data: Vec<f32>,
        source: &Path,
        max_level: Option<usize>,
        black_level: f32,
        data_edges: [bool; 4],
    ) -> Result<Texture> {
        extent.validate(source)?;
        if extent.width.checked_mul(extent.height) != Some(data.len()) {
            return Err(Error::decode(
                source,
                format!(
                    "{}×{} grid with {} values",
                    extent.width,
                    extent.height,
                    data.len()
                ),
            ));
        }
        check_finite(&data, extent.width, source)?;
        Ok(Texture {
            grids: vec![Arc::new(Grid::new(extent, data, max_level, data_edges))],
            source: source.to_path_buf(),
            black_level,
        })
    }

    /// The stack of `windows` (finest first) over `base`: every grid of
    /// each window, then `base`'s. Source and black level are `base`'s.
    pub fn stacked(windows: &[Texture], base: &Texture) -> Texture {
        let grids = windows
            .iter()
            .flat_map(|w| w.grids.iter().cloned())
            .chain(base.grids.iter().cloned())
            .collect();
        Texture {
            grids,
            source: base.source.clone(),
            black_level: base.black_level,
        }
    }

    /// The same texture under another name (messages, [`Texture::source`]).
    pub fn with_source(mut self, source: &Path) -> Texture {
        self.source = source.to_path_buf();
        self
    }

    /// Width of level 0 of the first (finest) grid, texels.
    pub fn width(&self) -> usize {
        self.grids[0].levels[0].width
    }

    /// Height of level 0 of the first grid (width / 2 for a global 2:1
    /// texture).
    pub fn height(&self) -> usize {
        self.grids[0].levels[0].height
    }

    /// The file (or name) the texture came from.
    pub fn source(&self) -> &Path {
        &self.source
    }

    /// The floor that was subtracted at load, linear luminance (0 if none).
    pub fn black_level(&self) -> f32 {
        self.black_level
    }

    /// Number of mip levels of the first grid (level 0 … its last).
    pub fn level_count(&self) -> usize {
        self.grids[0].levels.len()
    }

    /// Level `k` of the first grid as (width, height, row-major texels from
    /// the north edge).
    pub fn level(&self, k: usize) -> Option<(usize, usize, &[f32])> {
        self.grids[0]
            .levels
            .get(k)
            .map(|l| (l.width, l.height, l.texels.as_slice()))
    }

    /// Number of grids (1 unless stacked).
    pub fn grid_count(&self) -> usize {
        self.grids.len()
    }

    /// Where grid `i` lies (0 = the finest, the last = the base).
    pub fn grid_extent(&self, i: usize) -> Option<GridExtent> {
        self.grids.get(i).map(|g| g.extent)
    }

    /// Texels held by every grid's pyramid (memory ≈ 4 bytes each).
    pub fn texel_count(&self) -> usize {
        self.grids
            .iter()
            .flat_map(|g| g.levels.iter())
            .map(|l| l.texels.len())
            .sum()
    }

    /// Angular size of a level-0 texel of the first grid north–south,
    /// radians (π/H for a global 2:1 texture, which has square texels: the
    /// same 2π/W of longitude, cos φ times that on the ground east–west).
    pub fn texel_rad(&self) -> f64 {
        self.grids[0].dlat_rad()
    }

    /// Filtered luminance at (`lat_rad`, `lon_rad`) for an output pixel that
    /// covers `footprint_rad` on the globe (great-circle angle, the side of
    /// a square footprint).
    ///
    /// Trilinear, with anisotropy along longitude: on the texture the
    /// footprint spans `footprint` north–south but `footprint / cos φ`
    /// east–west. The mip level is chosen so that one texel ≈ the footprint
    /// north–south (two nearest levels blended, each sampled bilinearly);
    /// where the east–west extent is more than 1.5 texels wider, that many
    /// taps (up to [`Texture::MAX_ANISOTROPY`]) are spread along the parallel
    /// and averaged, so nothing aliases and nothing blurs north–south.
    /// Beyond the maximum (within ~3.6° of a pole) the level gets coarser.
    /// Longitude wraps at the antimeridian; latitude is clamped to ±90°
    /// and rows clamp at the poles. A footprint at or below one texel (or
    /// not positive) samples level 0. Non-finite coordinates give 0.
    ///
    /// In a stack, the sample comes from the first grid that holds all the
    /// texels this filter reads at a level it has; the last grid serves the
    /// rest (clamping at its edges). Outside every grid it is 0.
    #[inline]
    pub fn sample(&self, lat_rad: f64, lon_rad: f64, footprint_rad: f64) -> f32 {
        if !(lat_rad.is_finite() && lon_rad.is_finite()) {
            return 0.0;
        }
        let lat = lat_rad.clamp(-FRAC_PI_2, FRAC_PI_2);
        let fp = if footprint_rad > 0.0 {
            footprint_rad
        } else {
            0.0
        };
        self.sample_clamped(lat, lon_rad, cos_lat(lat), fp * fp)
    }

    /// [`Texture::sample`] for a finite latitude already within ±π/2, a
    /// finite longitude, `cos_lat` = [`cos_lat`]`(lat_rad)` and the *square*
    /// of the footprint (radians², ≥ 0): the renderer has both at hand, and
    /// this way the common magnified case needs no square root or division.
    #[inline]
    pub(crate) fn sample_clamped(
        &self,
        lat_rad: f64,
        lon_rad: f64,
        cos_lat: f64,
        footprint2_rad2: f64,
    ) -> f32 {
        let Some((base, windows)) = self.grids.split_last() else {
            return 0.0;
        };
        for g in windows {
            if let Some(v) = g.sample::<true>(lat_rad, lon_rad, cos_lat, footprint2_rad2) {
                return v;
            }
        }
        base.sample::<false>(lat_rad, lon_rad, cos_lat, footprint2_rad2)
            .unwrap_or(0.0)
    }

    /// Most taps [`Texture::sample`] spreads along a parallel.
    pub const MAX_ANISOTROPY: usize = grid::MAX_ANISOTROPY;
}

/// Every value finite, or a decode error naming the first bad texel.
fn check_finite(data: &[f32], width: usize, source: &Path) -> Result<()> {
    if let Some(bad) = data.iter().position(|v| !v.is_finite()) {
        return Err(Error::decode_at(
            source,
            format!("texel ({}, {})", bad % width.max(1), bad / width.max(1)),
            format!("value {} is not finite", data[bad]),
        ));
    }
    Ok(())
}

/// The floor a [`BlackLevel`] asks for over `data` (finite values only).
pub(crate) fn resolve_black_level(b: BlackLevel, data: &[f32]) -> Result<f32> {
    match b {
        BlackLevel::None => Ok(0.0),
        BlackLevel::Fixed(b) if b.is_finite() => Ok(b),
        BlackLevel::Fixed(b) => Err(Error::param("black level", format!("{b} is not finite"))),
        BlackLevel::Auto => Ok(estimate_black_level(data, BlackLevel::AUTO_PERCENTILE)),
    }
}

/// Subtract the floor and clamp at 0 (NaN stays NaN).
pub(crate) fn subtract_black_level(data: &mut [f32], black_level: f32) {
    if black_level != 0.0 {
        for v in data.iter_mut() {
            *v = (*v - black_level).max(0.0);
        }
    }
}

/// A global grid must be non-empty, 2:1 and hold width × height values.
fn check_grid(width: usize, height: usize, len: usize, source: &Path) -> Result<()> {
    if width == 0 || height == 0 || width != 2 * height {
        return Err(Error::decode(
            source,
            format!(
                "a global equirectangular texture must be 2:1 (width = 2 × height), this one is {width}×{height}"
            ),
        ));
    }
    if width.checked_mul(height) != Some(len) {
        return Err(Error::decode(
            source,
            format!("{width}×{height} texture with {len} values"),
        ));
    }
    Ok(())
}

/// The `percentile`-th percentile (0–100) of the values, from a regular
/// subsample of at most ~4 M values (deterministic), clamped at 0.
fn estimate_black_level(data: &[f32], percentile: f64) -> f32 {
    let stride = (data.len() / 4_000_000).max(1);
    let mut v: Vec<f32> = data
        .iter()
        .step_by(stride)
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    if v.is_empty() {
        return 0.0;
    }
    let k = (((percentile / 100.0) * (v.len() - 1) as f64).round() as usize).min(v.len() - 1);
    let (_, x, _) = v.select_nth_unstable_by(k, f32::total_cmp);
    x.max(0.0)
}

#[cfg(test)]
mod tests;
