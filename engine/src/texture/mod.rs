//! The global night-lights texture: linear luminance on an equirectangular
//! (plate carrée) grid, with a mip pyramid for filtered sampling.
//!
//! Conventions:
//! - The grid is global and 2:1 (width = 2 × height). Texel (i, j) covers
//!   longitudes [−180 + i·360/W, −180 + (i+1)·360/W) degrees and latitudes
//!   from 90 − j·180/H down to 90 − (j+1)·180/H; its centre is at
//!   (i + 0.5, j + 0.5). Column 0 starts at the antimeridian, row 0 at the
//!   North Pole (GDAL's north-up geotransform `[−180, 360/W, 0, 90, 0, −180/H]`).
//! - Values are **linear** luminance, Y = 0.2126 R + 0.7152 G + 0.0722 B of
//!   linear (decoded) sRGB. For 8-bit images 1.0 is a white pixel, so values
//!   are in 0..1; floating-point sources (EXR, GeoTIFF) keep their own scale
//!   (e.g. radiance).
//! - An optional *black level* (the colour products' dark ocean and land
//!   floor) is subtracted at load and the result clamped at 0, so that only
//!   lights remain. It is in the same linear luminance units.
//! - Level 0 is the full grid; level k+1 halves each side (rounding up) by
//!   area averaging, down to 1×1.

pub(crate) mod decode;
mod resample;
pub mod srgb;

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::path::{Path, PathBuf};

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

/// One level of the pyramid, row-major from the North Pole.
#[derive(Clone)]
struct Level {
    width: usize,
    height: usize,
    texels: Vec<f32>,
    /// `width`, `height` and `height − 1` as f64 (conversions kept out of
    /// the sampler).
    width_f: f64,
    height_f: f64,
    y_max: f64,
}

impl Level {
    fn new(width: usize, height: usize, texels: Vec<f32>) -> Level {
        Level {
            width,
            height,
            texels,
            width_f: width as f64,
            height_f: height as f64,
            y_max: height.saturating_sub(1) as f64,
        }
    }

    /// The two texel rows around the normalised latitude `v` ∈ [0, 1]
    /// (south from the North Pole), for bilinear taps along a parallel.
    /// Rows clamp at the poles.
    #[inline]
    fn rows(&self, v: f64) -> Rows<'_> {
        let (w, h) = (self.width, self.height);
        // Texel centres sit at +0.5; `y` ∈ [0, h − 1], so truncation is
        // floor. Compare-and-select clamps (a NaN would stay NaN and cast to
        // row 0) are cheaper than `f64::clamp`'s NaN rules, and the casts go
        // through i32 (a level is far below 2³¹ texels on a side) because
        // f64 → usize takes three times the instructions on x86-64.
        let y = v * self.height_f - 0.5;
        let y = if y < 0.0 { 0.0 } else { y };
        let y = if y > self.y_max { self.y_max } else { y };
        let j0 = (y as i32 as usize).min(h - 1);
        let j1 = (j0 + 1).min(h - 1);
        Rows {
            r0: &self.texels[j0 * w..(j0 + 1) * w],
            r1: &self.texels[j1 * w..(j1 + 1) * w],
            fy: (y - j0 as i32 as f64) as f32,
            width_f: self.width_f,
        }
    }
}

/// Two adjacent texel rows of a level and the weight of the lower one: the
/// latitude half of a bilinear lookup, shared by all taps of a sample.
struct Rows<'a> {
    r0: &'a [f32],
    r1: &'a [f32],
    fy: f32,
    width_f: f64,
}

impl Rows<'_> {
    /// Bilinear interpolation between the four nearest texel centres at the
    /// normalised longitude `u` ∈ [0, 1] (east from the antimeridian, already
    /// wrapped); longitude wraps.
    #[inline]
    fn at(&self, u: f64) -> f32 {
        let (r0, r1) = (self.r0, self.r1);
        let w = r0.len();
        // x = u·w − 0.5 ≥ −0.5 is the position between texel centres; with
        // x1 = x + 1 ≥ 0 truncation is floor, and column i − 1 of x1 is
        // column floor(x) of x, where −1 is the last column. The `min` only
        // guards against u outside [0, 1]; with it the compiler sees that
        // i0, i1 < w and drops the bounds checks.
        let x1 = u * self.width_f + 0.5;
        let i = (x1 as i32 as usize).min(w);
        let fx = (x1 - i as i32 as f64) as f32;
        let i0 = if i == 0 { w - 1 } else { i - 1 };
        let i1 = if i == w { 0 } else { i };
        let top = r0[i0] + fx * (r0[i1] - r0[i0]);
        let bottom = r1[i0] + fx * (r1[i1] - r1[i0]);
        top + self.fy * (bottom - top)
    }
}

/// `x − ⌊x⌋` ∈ [0, 1] without a libm call (`f64::floor` is a function call
/// on baseline x86-64). Values already in [0, 1) — every longitude a
/// lat/lon map holds — return at once; others are truncated through i64
/// and corrected for negatives.
#[inline(always)]
fn fract_floor(x: f64) -> f64 {
    if (0.0..1.0).contains(&x) {
        x
    } else if x.abs() < 4.0e15 {
        let t = x as i64 as f64;
        let f = if t > x { t - 1.0 } else { t };
        x - f
    } else {
        // Beyond 2^52 every f64 is an integer (and infinities/NaN are not
        // passed here): position 0.
        0.0
    }
}

/// log2 of a positive, finite `x` from its exponent bits and a degree-5
/// polynomial of the mantissa (least squares on [1, 2), max error 1.7e-5,
/// exact at powers of two), in place of a libm call. Only the mip level
/// comes from it, where 2e-5 of a level is invisible.
#[inline(always)]
fn fast_log2(x: f32) -> f32 {
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xff) as i32 - 127;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000) - 1.0;
    let p = m
        * (1.441_879_9
            + m * (-0.708_865_2 + m * (0.415_245_56 + m * (-0.193_516_53 + m * 0.045_268_293))));
    e as f32 + p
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

/// A global equirectangular luminance texture with its mip pyramid.
#[derive(Clone)]
pub struct Texture {
    levels: Vec<Level>,
    /// [`Texture::texel_rad`], and its inverse (level-0 texels per radian).
    texel_rad: f64,
    inv_texel_rad: f64,
    source: PathBuf,
    black_level: f32,
}

impl std::fmt::Debug for Texture {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Texture")
            .field("source", &self.source)
            .field("width", &self.width())
            .field("height", &self.height())
            .field("levels", &self.levels.len())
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
    /// name.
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
        if let Some(bad) = data.iter().position(|v| !v.is_finite()) {
            return Err(Error::decode_at(
                source,
                format!("texel ({}, {})", bad % width, bad / width),
                format!("value {} is not finite", data[bad]),
            ));
        }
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
        let black_level = match opts.black_level {
            BlackLevel::None => 0.0,
            BlackLevel::Fixed(b) if b.is_finite() => b,
            BlackLevel::Fixed(b) => {
                return Err(Error::param("black level", format!("{b} is not finite")));
            }
            BlackLevel::Auto => estimate_black_level(&data, BlackLevel::AUTO_PERCENTILE),
        };
        if black_level != 0.0 {
            for v in &mut data {
                *v = (*v - black_level).max(0.0);
            }
        }
        let mut levels = vec![Level::new(width, height, data)];
        while let Some(last) = levels.last().filter(|l| l.width > 1 || l.height > 1) {
            let (w, h) = (last.width.div_ceil(2), last.height.div_ceil(2));
            let texels = resample::resample_area(&last.texels, last.width, last.height, w, h);
            levels.push(Level::new(w, h, texels));
        }
        Ok(Texture {
            texel_rad: PI / height as f64,
            inv_texel_rad: height as f64 / PI,
            levels,
            source: source.to_path_buf(),
            black_level,
        })
    }

    /// Width of level 0 in texels.
    pub fn width(&self) -> usize {
        self.levels[0].width
    }

    /// Height of level 0 in texels (width / 2).
    pub fn height(&self) -> usize {
        self.levels[0].height
    }

    /// The file (or name) the texture came from.
    pub fn source(&self) -> &Path {
        &self.source
    }

    /// The floor that was subtracted at load, linear luminance (0 if none).
    pub fn black_level(&self) -> f32 {
        self.black_level
    }

    /// Number of mip levels (level 0 … 1×1).
    pub fn level_count(&self) -> usize {
        self.levels.len()
    }

    /// Level `k` as (width, height, row-major texels from the North Pole).
    pub fn level(&self, k: usize) -> Option<(usize, usize, &[f32])> {
        self.levels
            .get(k)
            .map(|l| (l.width, l.height, l.texels.as_slice()))
    }

    /// Angular size of a level-0 texel, radians: π/H of latitude, the same
    /// 2π/W of longitude (cos φ times that on the ground east–west).
    pub fn texel_rad(&self) -> f64 {
        self.texel_rad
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
        // Normalised coordinates: u east from the antimeridian (wrapped per
        // tap below), v south from the North Pole.
        let v = (FRAC_PI_2 - lat_rad) * (1.0 / PI);
        let u = fract_floor((lon_rad + PI) * (1.0 / TAU));
        // The east–west extent fp / cos φ is at least the north–south one
        // (and when clamped to the whole parallel it is 2H texels), so
        // fp / cos φ ≤ 1 texel is magnification both ways: one tap, level 0.
        // That is most pixels of a render at or above the texture's
        // resolution; the test is squared to avoid the root and the division.
        let ct = cos_lat * self.texel_rad;
        if footprint2_rad2 <= ct * ct {
            return self.levels[0].rows(v).at(u);
        }
        let fp = footprint2_rad2.sqrt();
        // Extents in level-0 texels (a texel is π/H = 2π/W radians both ways).
        // cos φ is 0 at the pole: the whole parallel. Divisions are kept off
        // this path where a multiplication does (they sit on the chain that
        // leads to the texel loads).
        let ew_rad = (fp / cos_lat.max(1e-300)).min(TAU);
        let ew = ew_rad * self.inv_texel_rad;
        let ns = fp * self.inv_texel_rad;
        let ratio = if ns > 1.0 { ew / ns } else { ew };
        let taps = if ratio > 1.5 {
            // ⌈ratio − 0.5⌉, capped (positive, so truncation + 1 unless exact).
            let r = (ratio - 0.5).min(Self::MAX_ANISOTROPY as f64);
            let c = r as i32 as usize;
            if (c as f64) < r { c + 1 } else { c }
        } else {
            1
        };
        let inv_taps = INV_TAPS[taps];
        let lod = fast_log2(ns.max(ew * inv_taps) as f32);
        // The two levels around `lod` (log2 of the wanted texel size in
        // level-0 texels; ≤ 0 is level 0) and the weight of the coarser.
        let last = self.levels.len() - 1;
        let (k, t) = if !(lod > 0.0) {
            (0, 0.0)
        } else if lod >= last as f32 {
            (last, 0.0)
        } else {
            let k = lod as i32 as usize;
            (k, lod - k as f32)
        };
        let fine = self.levels[k].rows(v);
        let coarse = (t != 0.0).then(|| self.levels[k + 1].rows(v));
        let trilinear = |u: f64| -> f32 {
            let a = fine.at(u);
            match &coarse {
                Some(c) => a + t * (c.at(u) - a),
                None => a,
            }
        };
        if taps == 1 {
            return trilinear(u);
        }
        // Taps at the centres of `taps` equal parts of the east–west extent.
        let step = ew_rad * (1.0 / TAU) * inv_taps;
        let first = u - 0.5 * ew_rad * (1.0 / TAU) + 0.5 * step;
        let sum: f32 = (0..taps)
            .map(|m| trilinear(fract_floor(first + m as f64 * step)))
            .sum();
        sum * inv_taps as f32
    }

    /// Most taps [`Texture::sample`] spreads along a parallel.
    pub const MAX_ANISOTROPY: usize = 16;
}

/// 1 / n for every tap count n of [`Texture::sample`] (index 0 unused).
const INV_TAPS: [f64; Texture::MAX_ANISOTROPY + 1] = {
    let mut t = [0.0; Texture::MAX_ANISOTROPY + 1];
    let mut n = 1;
    while n <= Texture::MAX_ANISOTROPY {
        t[n] = 1.0 / n as f64;
        n += 1;
    }
    t
};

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
    let mut v: Vec<f32> = data.iter().step_by(stride).copied().collect();
    if v.is_empty() {
        return 0.0;
    }
    let k = (((percentile / 100.0) * (v.len() - 1) as f64).round() as usize).min(v.len() - 1);
    let (_, x, _) = v.select_nth_unstable_by(k, f32::total_cmp);
    x.max(0.0)
}

#[cfg(test)]
mod tests;
