//! One grid of a [`super::Texture`]: a north-up longitude/latitude
//! rectangle of texels (global or regional) with its mip pyramid, and the
//! footprint-filtered sampler over it.
//!
//! Conventions of a grid (the global 2:1 texture is the special case
//! `lon_west = −π`, `lat_north = π/2`, spans 2π × π):
//! - level 0 has `width` × `height` texels over longitudes
//!   `[lon_west, lon_west + lon_span)` and latitudes
//!   `(lat_north − lat_span, lat_north]`; texel (i, j) has its centre at
//!   (i + 0.5, j + 0.5) from the north-west corner;
//! - a grid whose longitude span is the whole circle wraps east–west; any
//!   other clamps at its edges (and, as a member of a stack, serves only the
//!   samples whose filter fits inside it, see [`Grid::sample`]);
//! - level k + 1 halves each side of level k (rounding up) by area
//!   averaging, down to 1×1 or to the grid's last level.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use super::resample;

/// Placement of level 0 of a grid on the globe (geodetic latitude and
/// longitude, radians).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridExtent {
    /// Western edge of column 0 (any value: longitudes wrap).
    pub lon_west_rad: f64,
    /// Northern edge of row 0.
    pub lat_north_rad: f64,
    /// East–west extent of the `width` columns (2π for a global grid).
    pub lon_span_rad: f64,
    /// North–south extent of the `height` rows.
    pub lat_span_rad: f64,
    pub width: usize,
    pub height: usize,
}

impl GridExtent {
    /// The global plate carrée grid of `width` × `height` texels from
    /// (−180°, 90°).
    pub fn global(width: usize, height: usize) -> GridExtent {
        GridExtent {
            lon_west_rad: -PI,
            lat_north_rad: FRAC_PI_2,
            lon_span_rad: TAU,
            lat_span_rad: PI,
            width,
            height,
        }
    }

    /// The extent of a north-up GDAL geotransform in degrees
    /// (`[lon0, dlon, 0, lat0, 0, −dlat]`) over `width` × `height` pixels.
    pub fn from_geotransform_deg(gt: [f64; 6], width: usize, height: usize) -> GridExtent {
        GridExtent {
            lon_west_rad: gt[0].to_radians(),
            lat_north_rad: gt[3].to_radians(),
            lon_span_rad: (gt[1] * width as f64).to_radians(),
            lat_span_rad: (-gt[5] * height as f64).to_radians(),
            width,
            height,
        }
    }

    /// Texel size east–west, radians of longitude.
    pub fn dlon_rad(&self) -> f64 {
        self.lon_span_rad / self.width as f64
    }

    /// Texel size north–south, radians of latitude.
    pub fn dlat_rad(&self) -> f64 {
        self.lat_span_rad / self.height as f64
    }

    /// Southern edge of the last row.
    pub fn lat_south_rad(&self) -> f64 {
        self.lat_north_rad - self.lat_span_rad
    }

    /// Whether the columns span the whole circle of longitude (to a
    /// millionth of a texel), so that the grid wraps east–west.
    pub fn wraps(&self) -> bool {
        (self.lon_span_rad - TAU).abs() <= 1e-6 * self.dlon_rad()
    }

    /// Whether (`lat_rad`, `lon_rad`) lies inside the extent (longitude
    /// taken modulo 2π).
    pub fn contains(&self, lat_rad: f64, lon_rad: f64) -> bool {
        if !(lat_rad <= self.lat_north_rad && lat_rad >= self.lat_south_rad()) {
            return false;
        }
        self.wraps() || east_of(lon_rad, self.lon_west_rad) <= self.lon_span_rad
    }

    /// Checks that the extent is a usable grid; `what` names it in the
    /// message.
    pub fn validate(&self, what: &std::path::Path) -> crate::Result<()> {
        let ok = self.width > 0
            && self.height > 0
            && self.lon_west_rad.is_finite()
            && self.lat_north_rad.is_finite()
            && self.lon_span_rad.is_finite()
            && self.lat_span_rad.is_finite()
            && self.lon_span_rad > 0.0
            && self.lat_span_rad > 0.0
            && self.lon_span_rad <= TAU * (1.0 + 1e-9)
            && self.lat_north_rad <= FRAC_PI_2 + 1e-9
            && self.lat_south_rad() >= -FRAC_PI_2 - 1e-9;
        if ok {
            Ok(())
        } else {
            Err(crate::Error::decode(
                what,
                format!(
                    "not a lon/lat grid on the globe: {}×{} texels from lon {:.6}°, lat {:.6}° \
                     spanning {:.6}° × {:.6}°",
                    self.width,
                    self.height,
                    self.lon_west_rad.to_degrees(),
                    self.lat_north_rad.to_degrees(),
                    self.lon_span_rad.to_degrees(),
                    self.lat_span_rad.to_degrees()
                ),
            ))
        }
    }
}

/// Radians east of `west` to `lon`, in [0, 2π).
#[inline(always)]
pub(crate) fn east_of(lon_rad: f64, west_rad: f64) -> f64 {
    fract_floor((lon_rad - west_rad) * (1.0 / TAU)) * TAU
}

/// One level of the pyramid, row-major from the north edge.
#[derive(Clone)]
pub(super) struct Level {
    pub(super) width: usize,
    pub(super) height: usize,
    pub(super) texels: Vec<f32>,
    /// `width`, `height`, `width − 1` and `height − 1` as f64 (conversions
    /// kept out of the sampler).
    width_f: f64,
    height_f: f64,
    x_max: f64,
    y_max: f64,
}

impl Level {
    pub(super) fn new(width: usize, height: usize, texels: Vec<f32>) -> Level {
        Level {
            width,
            height,
            texels,
            width_f: width as f64,
            height_f: height as f64,
            x_max: width.saturating_sub(1) as f64,
            y_max: height.saturating_sub(1) as f64,
        }
    }

    /// The two texel rows around the normalised latitude `v` ∈ [0, 1]
    /// (south from the north edge), for bilinear taps along a parallel.
    /// Rows clamp at the edges.
    #[inline]
    fn rows(&self, v: f64, wrap: bool) -> Rows<'_> {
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
            x_max: self.x_max,
            wrap,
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
    x_max: f64,
    wrap: bool,
}

impl Rows<'_> {
    /// Bilinear interpolation between the four nearest texel centres at the
    /// normalised longitude `u` (east from the west edge; in [0, 1] and
    /// already wrapped on a wrapping grid); a wrapping grid wraps across its
    /// edge, another clamps at its edges.
    #[inline]
    fn at(&self, u: f64) -> f32 {
        let (r0, r1) = (self.r0, self.r1);
        let w = r0.len();
        let (i0, i1, fx) = if self.wrap {
            // x = u·w − 0.5 ≥ −0.5 is the position between texel centres;
            // with x1 = x + 1 ≥ 0 truncation is floor, and column i − 1 of
            // x1 is column floor(x) of x, where −1 is the last column. The
            // `min` only guards against u outside [0, 1]; with it the
            // compiler sees that i0, i1 < w and drops the bounds checks.
            let x1 = u * self.width_f + 0.5;
            let i = (x1 as i32 as usize).min(w);
            let fx = (x1 - i as i32 as f64) as f32;
            let i0 = if i == 0 { w - 1 } else { i - 1 };
            let i1 = if i == w { 0 } else { i };
            (i0, i1, fx)
        } else {
            let x = u * self.width_f - 0.5;
            let x = if x < 0.0 { 0.0 } else { x };
            let x = if x > self.x_max { self.x_max } else { x };
            let i0 = (x as i32 as usize).min(w - 1);
            let i1 = (i0 + 1).min(w - 1);
            (i0, i1, (x - i0 as i32 as f64) as f32)
        };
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
pub(super) fn fract_floor(x: f64) -> f64 {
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
pub(super) fn fast_log2(x: f32) -> f32 {
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xff) as i32 - 127;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000) - 1.0;
    let p = m
        * (1.441_879_9
            + m * (-0.708_865_2 + m * (0.415_245_56 + m * (-0.193_516_53 + m * 0.045_268_293))));
    e as f32 + p
}

/// Most taps the sampler spreads along a parallel.
pub(super) const MAX_ANISOTROPY: usize = 16;

/// 1 / n for every tap count n (index 0 unused).
const INV_TAPS: [f64; MAX_ANISOTROPY + 1] = {
    let mut t = [0.0; MAX_ANISOTROPY + 1];
    let mut n = 1;
    while n <= MAX_ANISOTROPY {
        t[n] = 1.0 / n as f64;
        n += 1;
    }
    t
};

/// 1.5 · 2^k for the mip levels k a grid can have: how far (in level-0
/// texels) a bilinear lookup at level k reaches from its position.
const REACH: [f64; 40] = {
    let mut t = [0.0; 40];
    let mut k = 0;
    let mut p = 1.5;
    while k < 40 {
        t[k] = p;
        p *= 2.0;
        k += 1;
    }
    t
};

/// A grid with its pyramid and the constants of its sampler.
pub(super) struct Grid {
    pub(super) levels: Vec<Level>,
    pub(super) extent: GridExtent,
    wrap: bool,
    /// The extent reaches the pole: no northern (southern) edge to keep a
    /// filter inside, rows clamp at the pole as on a global grid.
    open_north: bool,
    open_south: bool,
    /// Which edges (north, south, west, east) are where the data itself
    /// ends: a filter clamps there as on the whole raster, so a strict
    /// lookup need not stay inside on that side.
    data_edges: [bool; 4],
    lon_west: f64,
    lat_north: f64,
    /// 1 / the spans (normalised coordinates).
    inv_span_lon: f64,
    inv_span_lat: f64,
    /// Level-0 texel sizes, radians, and their inverses.
    dlon: f64,
    dlat: f64,
    inv_dlon: f64,
    inv_dlat: f64,
    /// Level-0 size as f64 (containment tests).
    width_f: f64,
    height_f: f64,
}

impl Grid {
    /// A grid over `extent` (validated by the caller) from its level-0
    /// texels, with mip levels down to 1×1 or `max_level` (level 0 only
    /// when 0); `data_edges` (north, south, west, east) say where the data
    /// ends at the grid's edge (see [`Grid::sample`]).
    pub(super) fn new(
        extent: GridExtent,
        texels: Vec<f32>,
        max_level: Option<usize>,
        data_edges: [bool; 4],
    ) -> Grid {
        let (width, height) = (extent.width, extent.height);
        let mut levels = vec![Level::new(width, height, texels)];
        while let Some(last) = levels.last().filter(|l| l.width > 1 || l.height > 1) {
            if max_level.is_some_and(|m| levels.len() > m) {
                break;
            }
            let (w, h) = (last.width.div_ceil(2), last.height.div_ceil(2));
            let texels = resample::resample_area(&last.texels, last.width, last.height, w, h);
            levels.push(Level::new(w, h, texels));
        }
        let wrap = extent.wraps();
        // The global grid keeps the exact constants of the 2:1 texture
        // (1/π, 1/2π, H/π), so that its samples do not depend on how the
        // extent was written down.
        let (span_lon, span_lat) = (extent.lon_span_rad, extent.lat_span_rad);
        let tol = 1e-9;
        Grid {
            levels,
            wrap,
            open_north: extent.lat_north_rad >= FRAC_PI_2 - tol,
            open_south: extent.lat_south_rad() <= -FRAC_PI_2 + tol,
            data_edges,
            lon_west: extent.lon_west_rad,
            lat_north: extent.lat_north_rad,
            inv_span_lon: 1.0 / span_lon,
            inv_span_lat: 1.0 / span_lat,
            dlon: span_lon / width as f64,
            dlat: span_lat / height as f64,
            inv_dlon: width as f64 / span_lon,
            inv_dlat: height as f64 / span_lat,
            width_f: width as f64,
            height_f: height as f64,
            extent,
        }
    }

    /// Angular size of a level-0 texel north–south, radians.
    pub(super) fn dlat_rad(&self) -> f64 {
        self.dlat
    }

    /// Filtered luminance at a finite latitude within ±π/2 (`cos_lat` its
    /// cosine, [`super::cos_lat`]) and a finite longitude for a squared
    /// footprint `footprint2_rad2` ≥ 0 (see [`super::Texture::sample`] for
    /// the filter).
    ///
    /// With `STRICT`, `None` unless the grid holds everything the filter
    /// reads: the bilinear lookups of every tap inside its texels (no edge
    /// clamping, on any side that is not a pole, a seam of a wrapping grid
    /// or where the data ends) and a mip level within its pyramid. That is the test by which a
    /// stack hands a sample to the next (coarser) grid. Without `STRICT`
    /// the grid serves anything inside its extent (edges clamp, levels
    /// beyond the last use the last) and `None` means outside.
    #[inline(always)]
    pub(super) fn sample<const STRICT: bool>(
        &self,
        lat_rad: f64,
        lon_rad: f64,
        cos_lat: f64,
        footprint2_rad2: f64,
    ) -> Option<f32> {
        // Normalised coordinates: u east from the west edge (wrapped per
        // tap below), v south from the north edge.
        let v = (self.lat_north - lat_rad) * self.inv_span_lat;
        let turns = fract_floor((lon_rad - self.lon_west) * (1.0 / TAU));
        let u = if self.wrap {
            turns
        } else {
            turns * TAU * self.inv_span_lon
        };
        // Outside the extent (longitudes beyond it appear as u > 1).
        if !self.wrap && u > 1.0 {
            return None;
        }
        if !(self.open_north || v >= 0.0) || !(self.open_south || v <= 1.0) {
            return None;
        }
        // The east–west extent fp / cos φ is at least fp·(dlat/dlon) of
        // the north–south one; fp ≤ cos φ·dlon and fp ≤ dlat is
        // magnification both ways: one tap, level 0. That is most pixels
        // of a render at or above the texture's resolution; the test is
        // squared to avoid the root and the division.
        let ct = cos_lat * self.dlon;
        let ct = if ct < self.dlat { ct } else { self.dlat };
        if footprint2_rad2 <= ct * ct {
            if STRICT && !self.holds(u, v, REACH[0], REACH[0]) {
                return None;
            }
            return Some(self.levels[0].rows(v, self.wrap).at(u));
        }
        let fp = footprint2_rad2.sqrt();
        // Extents in level-0 texels. cos φ is 0 at the pole: the whole
        // parallel. Divisions are kept off this path where a multiplication
        // does (they sit on the chain that leads to the texel loads).
        let ew_rad = (fp / cos_lat.max(1e-300)).min(TAU);
        let ew = ew_rad * self.inv_dlon;
        let ns = fp * self.inv_dlat;
        let ratio = if ns > 1.0 { ew / ns } else { ew };
        let taps = if ratio > 1.5 {
            // ⌈ratio − 0.5⌉, capped (positive, so truncation + 1 unless exact).
            let r = (ratio - 0.5).min(MAX_ANISOTROPY as f64);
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
            if STRICT && lod > last as f32 {
                return None;
            }
            (last, 0.0)
        } else {
            let k = lod as i32 as usize;
            (k, lod - k as f32)
        };
        if STRICT {
            let reach = REACH[if t != 0.0 { k + 1 } else { k }];
            let half_ew = if taps == 1 { 0.0 } else { 0.5 * ew };
            if !self.holds(u, v, reach + half_ew, reach) {
                return None;
            }
        }
        let fine = self.levels[k].rows(v, self.wrap);
        let coarse = (t != 0.0).then(|| self.levels[k + 1].rows(v, self.wrap));
        let trilinear = |u: f64| -> f32 {
            let a = fine.at(u);
            match &coarse {
                Some(c) => a + t * (c.at(u) - a),
                None => a,
            }
        };
        if taps == 1 {
            return Some(trilinear(u));
        }
        // Taps at the centres of `taps` equal parts of the east–west extent.
        let (step, first) = if self.wrap {
            let step = ew_rad * (1.0 / TAU) * inv_taps;
            (step, u - 0.5 * ew_rad * (1.0 / TAU) + 0.5 * step)
        } else {
            let step = ew_rad * self.inv_span_lon * inv_taps;
            (step, u - 0.5 * ew_rad * self.inv_span_lon + 0.5 * step)
        };
        let sum: f32 = if self.wrap {
            (0..taps)
                .map(|m| trilinear(fract_floor(first + m as f64 * step)))
                .sum()
        } else {
            (0..taps).map(|m| trilinear(first + m as f64 * step)).sum()
        };
        Some(sum * inv_taps as f32)
    }

    /// Whether a lookup at normalised (u, v) that reaches `reach_x`
    /// level-0 texels east and west and `reach_y` north and south stays
    /// inside the texels (sides that wrap or end at a pole always do).
    #[inline(always)]
    fn holds(&self, u: f64, v: f64, reach_x: f64, reach_y: f64) -> bool {
        let [n, s, w, e] = self.data_edges;
        let y = v * self.height_f;
        let ns_ok = (self.open_north || n || y >= reach_y)
            && (self.open_south || s || y + reach_y <= self.height_f);
        if self.wrap {
            return ns_ok;
        }
        let x = u * self.width_f;
        ns_ok && (w || x >= reach_x) && (e || x + reach_x <= self.width_f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extents_of_geotransforms_and_containment() {
        let e = GridExtent::from_geotransform_deg([0.0, 0.005, 0.0, 48.0, 0.0, -0.005], 4000, 2600);
        assert!((e.lon_span_rad.to_degrees() - 20.0).abs() < 1e-9);
        assert!((e.lat_south_rad().to_degrees() - 35.0).abs() < 1e-9);
        assert!(!e.wraps());
        assert!(e.contains(40f64.to_radians(), 10f64.to_radians()));
        // Longitudes are taken modulo 2π.
        assert!(e.contains(40f64.to_radians(), 370f64.to_radians()));
        assert!(!e.contains(40f64.to_radians(), (-1f64).to_radians()));
        assert!(!e.contains(49f64.to_radians(), 10f64.to_radians()));
        assert!(GridExtent::global(8, 4).wraps());
        // A window across the antimeridian: 170° E to 170° W.
        let d = GridExtent::from_geotransform_deg([170.0, 0.1, 0.0, 10.0, 0.0, -0.1], 200, 100);
        assert!(d.contains(0.0, (-175f64).to_radians()) && d.contains(0.0, 175f64.to_radians()));
        assert!(!d.contains(0.0, 0.0));
        let bad = GridExtent {
            lat_north_rad: 2.0,
            ..d
        };
        let msg = bad
            .validate(std::path::Path::new("w.tif"))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("w.tif") && msg.contains("not a lon/lat grid"),
            "{msg}"
        );
    }
}
