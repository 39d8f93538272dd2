//! The reference (VIIRS DNB) subset of a frame: the part of a geographic
//! raster under the frame's rectified grid, resampled to it and normalised
//! to 8 bits (`viirs/<id>_viirs.tif`).
//!
//! **Input.** A [`Reference`] — the same object, read the same way, as the
//! renders use ([`crate::texture`]): any north-up raster GDAL reads in a
//! geographic CRS (a VIIRS DNB GeoTIFF, a COG, a VRT of regional rasters
//! over a global one), or a 2:1 image without geotransform, taken as a
//! global plate carrée grid (the Black Marble JPEGs;
//! [`ReferenceSubset::assumed_global`] says so). One band is linear
//! radiance (nodata and non-finite values are no data, negative values 0);
//! three or four bands are an 8-bit sRGB colour product, decoded to linear
//! luminance (BT.709); a fourth band is alpha (0 = no data). The window
//! under the grid is read at the finest overview level no finer than the
//! grid's pixel, with the reference's black level subtracted (as in the
//! renders). Grids that cross the antimeridian are not supported.
//!
//! **Resampling.** Separable, per axis: where an output pixel is wider
//! than a source pixel, the area average of the source pixels it overlaps
//! (weights = overlap lengths); where it is narrower, bilinear between the
//! two nearest source centres. No-data source pixels are left out and the
//! weights renormalised; an output pixel whose valid weight is below half of
//! its total is no data (NaN).
//!
//! **Normalisation** ([`Normalisation`]): with `p_hi` the `high_percentile`
//! of the covered values and `ε = epsilon · p_hi`, `ℓ = ln(ε + v)`; `ℓ_lo`
//! is the `low_percentile` of `ℓ`, `ℓ_hi = ln(ε + p_hi)`, and the byte is
//! `round(255 · clamp((ℓ − ℓ_lo) / (ℓ_hi − ℓ_lo), 0, 1))`. The logarithm
//! compresses the dynamic range of city lights (as in the log-luminance NCC
//! of [`crate::eval`]), the percentiles make it robust to a few saturated
//! pixels and to the dark background. Uncovered pixels are 0 in the byte
//! image and NaN in [`ReferenceSubset::linear`].

use std::path::{Path, PathBuf};

use crate::texture::Reference;
use crate::warp::GeoGrid;
use crate::{Error, Result};

/// How the subset is brought to [0, 255] (see the module docs).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Normalisation {
    /// Percentile of the log values mapped to 0, in [0, 100).
    pub low_percentile: f64,
    /// Percentile of the linear values mapped to 255, in (0, 100].
    pub high_percentile: f64,
    /// ε of the logarithm, as a fraction of the high-percentile value (> 0).
    pub epsilon: f64,
}

impl Default for Normalisation {
    fn default() -> Self {
        Normalisation {
            low_percentile: 1.0,
            high_percentile: 99.5,
            epsilon: 0.01,
        }
    }
}

impl Normalisation {
    /// Checks the ranges; the error names the key.
    pub fn validate(&self) -> Result<()> {
        let (lo, hi) = (self.low_percentile, self.high_percentile);
        if !(lo.is_finite()
            && hi.is_finite()
            && (0.0..100.0).contains(&lo)
            && hi > lo
            && hi <= 100.0)
        {
            return Err(Error::param(
                "viirs.low_percentile",
                format!("need 0 ≤ low_percentile < high_percentile ≤ 100, got {lo} and {hi}"),
            ));
        }
        if !(self.epsilon.is_finite() && self.epsilon > 0.0) {
            return Err(Error::param(
                "viirs.epsilon",
                format!("{} must be > 0", self.epsilon),
            ));
        }
        Ok(())
    }
}

/// A reference raster cut to a frame's grid.
#[derive(Clone, Debug)]
pub struct ReferenceSubset {
    /// The raster it came from.
    pub source: PathBuf,
    /// Linear values on the grid (row-major), NaN where not covered.
    pub linear: Vec<f32>,
    /// The normalised bytes (0 where not covered).
    pub byte: Vec<u8>,
    /// Fraction of the grid's pixels covered.
    pub covered_fraction: f64,
    /// The raster had no geotransform and was taken as global.
    pub assumed_global: bool,
    /// `ℓ_lo`, `ℓ_hi` of the normalisation (natural log of linear units).
    pub log_range: (f64, f64),
}

impl ReferenceSubset {
    /// Whether pixel `k` is covered.
    pub fn covered(&self, k: usize) -> bool {
        self.linear.get(k).is_some_and(|v| v.is_finite())
    }
}

/// Source taps `(index, weight)` of each output cell along one axis.
/// Output cell `i` covers source coordinates `[a_i, b_i]` (continuous,
/// pixel-is-area); taps outside the source are dropped by the caller.
fn axis_taps(n_out: usize, cell: impl Fn(usize) -> (f64, f64)) -> Vec<Vec<(i64, f64)>> {
    (0..n_out)
        .map(|i| {
            let (a, b) = cell(i);
            let mut taps = Vec::new();
            if b - a > 1.0 {
                // Area average: overlap of [a, b] with each source cell.
                let (k0, k1) = (a.floor() as i64, b.ceil() as i64);
                for k in k0..k1 {
                    let o = b.min(k as f64 + 1.0) - a.max(k as f64);
                    if o > 0.0 {
                        taps.push((k, o));
                    }
                }
            } else {
                // Bilinear between the two nearest source centres.
                let c = 0.5 * (a + b) - 0.5;
                let k = c.floor();
                let t = c - k;
                taps.push((k as i64, 1.0 - t));
                taps.push((k as i64 + 1, t));
            }
            taps
        })
        .collect()
}

/// Resample `src` (row-major `sw`×`sh`, NaN = no data, geotransform `sgt`
/// in degrees, north-up) onto `grid` (see the module docs).
pub fn resample_to_grid(
    src: &[f32],
    sw: usize,
    sh: usize,
    sgt: crate::io::GeoTransform,
    grid: &GeoGrid,
) -> Vec<f32> {
    use rayon::prelude::*;
    let cols = axis_taps(grid.width as usize, |i| {
        let lon_a = grid.lon0_deg + i as f64 * grid.dlon_deg;
        let lon_b = lon_a + grid.dlon_deg;
        ((lon_a - sgt[0]) / sgt[1], (lon_b - sgt[0]) / sgt[1])
    });
    let rows = axis_taps(grid.height as usize, |j| {
        let lat_a = grid.lat0_deg + j as f64 * grid.dlat_deg;
        let lat_b = lat_a + grid.dlat_deg;
        ((lat_a - sgt[3]) / sgt[5], (lat_b - sgt[3]) / sgt[5])
    });
    let w = grid.width as usize;
    let mut out = vec![f32::NAN; w * grid.height as usize];
    out.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
        for (i, o) in row.iter_mut().enumerate() {
            let (mut sum, mut wsum, mut total) = (0.0f64, 0.0f64, 0.0f64);
            for &(r, wr) in &rows[j] {
                for &(c, wc) in &cols[i] {
                    let wt = wr * wc;
                    total += wt;
                    if r < 0 || c < 0 || r as usize >= sh || c as usize >= sw {
                        continue;
                    }
                    let v = src[r as usize * sw + c as usize];
                    if v.is_finite() {
                        sum += wt * f64::from(v);
                        wsum += wt;
                    }
                }
            }
            if total > 0.0 && wsum >= 0.5 * total {
                *o = (sum / wsum) as f32;
            }
        }
    });
    out
}

/// Nearest-rank percentile `p` (0–100) of a non-empty slice (reordered).
fn percentile(v: &mut [f64], p: f64) -> f64 {
    let k = (((p / 100.0) * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    v.select_nth_unstable_by(k, f64::total_cmp);
    v[k]
}

/// Normalise linear values to bytes (see the module docs); NaN → 0.
/// Returns the bytes and `(ℓ_lo, ℓ_hi)`.
///
/// # Errors
/// No covered value, or a flat subset (every covered value the same, e.g.
/// all black): there is nothing to align to.
pub fn normalise(linear: &[f32], n: &Normalisation) -> Result<(Vec<u8>, (f64, f64))> {
    n.validate()?;
    let mut vals: Vec<f64> = linear
        .iter()
        .filter(|v| v.is_finite())
        .map(|&v| f64::from(v))
        .collect();
    if vals.is_empty() {
        return Err(Error::no_data("the reference covers no pixel of the grid"));
    }
    let p_hi = percentile(&mut vals, n.high_percentile);
    let max = vals.iter().copied().fold(f64::MIN, f64::max);
    let min = vals.iter().copied().fold(f64::MAX, f64::min);
    if !(p_hi > 0.0) || max - min <= 1e-12 * max.abs().max(1e-30) {
        return Err(Error::no_data(format!(
            "the reference subset is flat (every covered value in [{min}, {max}], \
             {}th percentile {p_hi}): nothing to align to",
            n.high_percentile
        )));
    }
    let eps = n.epsilon * p_hi;
    let mut logs: Vec<f64> = vals.iter().map(|v| (eps + v).ln()).collect();
    let lo = percentile(&mut logs, n.low_percentile);
    let hi = (eps + p_hi).ln();
    if !(hi - lo > 1e-9) {
        return Err(Error::no_data(format!(
            "the reference subset is flat between its {}th and {}th percentiles \
             ({} pixels): nothing to align to",
            n.low_percentile,
            n.high_percentile,
            vals.len()
        )));
    }
    let bytes = linear
        .iter()
        .map(|&v| {
            if v.is_finite() {
                let l = (eps + f64::from(v)).ln();
                (255.0 * ((l - lo) / (hi - lo)).clamp(0.0, 1.0)).round() as u8
            } else {
                0
            }
        })
        .collect();
    Ok((bytes, (lo, hi)))
}

/// The subset of `reference` on `grid`: its window under the grid read at
/// the finest level no finer than the grid's pixel (through the same
/// windows-and-overviews machinery as the renders,
/// [`Reference::linear_window`]), resampled, normalised.
///
/// # Errors
/// The reference does not overlap the grid; it covers less than
/// `min_covered` of the pixels where `needed` is true (e.g. the photo's
/// footprint; `None` = every pixel); the subset is flat; GDAL errors. Each
/// message names the file.
pub fn reference_subset(
    reference: &Reference,
    grid: &GeoGrid,
    needed: Option<&[bool]>,
    min_covered: f64,
    norm: &Normalisation,
) -> Result<ReferenceSubset> {
    grid.validate()?;
    let path = reference.path();
    let (bounds, texel) = crate::texture::grid_region(grid);
    let win = reference.linear_window(bounds, texel)?;
    let linear = resample_to_grid(&win.values, win.width, win.height, win.geotransform, grid);
    let n = linear.len();
    let (mut need, mut have) = (0usize, 0usize);
    for (k, v) in linear.iter().enumerate() {
        if needed.is_none_or(|m| m.get(k).copied().unwrap_or(false)) {
            need += 1;
            if v.is_finite() {
                have += 1;
            }
        }
    }
    let frac = if need == 0 {
        0.0
    } else {
        have as f64 / need as f64
    };
    if frac < min_covered {
        return Err(Error::no_data(format!(
            "{} covers {:.1}% of the frame's pixels ({have} of {need}), less than the {:.0}% needed",
            path.display(),
            100.0 * frac,
            100.0 * min_covered
        )));
    }
    let (byte, log_range) =
        normalise(&linear, norm).map_err(|e| Error::no_data(format!("{}: {e}", path.display())))?;
    let covered = linear.iter().filter(|v| v.is_finite()).count();
    Ok(ReferenceSubset {
        source: path.to_path_buf(),
        covered_fraction: covered as f64 / n.max(1) as f64,
        linear,
        byte,
        assumed_global: reference.assumed_global(),
        log_range,
    })
}

/// Write the normalised subset as `viirs/<id>_viirs.tif`: one Byte band on
/// `grid` (EPSG:4326, the grid's geotransform), atomically.
pub fn write_viirs_tif(path: &Path, grid: &GeoGrid, subset: &ReferenceSubset) -> Result<()> {
    crate::io::write_geotiff_u8(
        path,
        grid.width as usize,
        grid.height as usize,
        &subset.byte,
        "viirs_log_normalised",
        None,
        Some(grid.geotransform()),
        Some(4326),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 0.1° source grid over lon 0..10, lat 40..50, value = lon + 10·lat
    /// at the pixel centre: a plane, which bilinear interpolation reproduces
    /// exactly and area averaging of the constant source cells to within a
    /// fraction of one source cell's step (1.1 per cell here).
    fn plane_source() -> (Vec<f32>, usize, usize, crate::io::GeoTransform) {
        let (w, h) = (100, 100);
        let gt = [0.0, 0.1, 0.0, 50.0, 0.0, -0.1];
        let v = (0..w * h)
            .map(|k| {
                let (i, j) = (k % w, k / w);
                let lon = gt[0] + (i as f64 + 0.5) * gt[1];
                let lat = gt[3] + (j as f64 + 0.5) * gt[5];
                (lon + 10.0 * lat) as f32
            })
            .collect();
        (v, w, h, gt)
    }

    #[test]
    fn resampling_reproduces_a_plane_when_up_and_downsampling() {
        let (src, w, h, gt) = plane_source();
        for (d, n, tol) in [(0.03, 150u32, 1e-3), (0.37, 20, 0.15)] {
            let grid = GeoGrid {
                lon0_deg: 1.0,
                lat0_deg: 48.0,
                dlon_deg: d,
                dlat_deg: -d,
                width: n,
                height: n / 2,
            };
            let out = resample_to_grid(&src, w, h, gt, &grid);
            for j in 0..grid.height {
                for i in 0..grid.width {
                    let (lon, lat) = grid.pixel_to_lonlat(i as f64 + 0.5, j as f64 + 0.5);
                    let v = out[(j * grid.width + i) as usize] as f64;
                    assert!(
                        (v - (lon + 10.0 * lat)).abs() < tol,
                        "step {d}: ({i}, {j}) {v} vs {}",
                        lon + 10.0 * lat
                    );
                }
            }
        }
    }

    #[test]
    fn downsampling_averages_areas_and_no_data_is_left_out() {
        // 4×4 source of 1° cells, one cell = 8, the rest 0, one NaN.
        let mut src = vec![0.0f32; 16];
        src[5] = 8.0;
        src[0] = f32::NAN;
        let gt = [0.0, 1.0, 0.0, 4.0, 0.0, -1.0];
        let grid = GeoGrid {
            lon0_deg: 0.0,
            lat0_deg: 4.0,
            dlon_deg: 2.0,
            dlat_deg: -2.0,
            width: 2,
            height: 2,
        };
        let out = resample_to_grid(&src, 4, 4, gt, &grid);
        // Top-left output: cells 0 (NaN), 1, 4, 5 → (0 + 0 + 8) / 3.
        assert!((out[0] - 8.0 / 3.0).abs() < 1e-6, "{out:?}");
        assert_eq!(&out[1..], &[0.0, 0.0, 0.0]);
        // Outside the source: no data.
        let away = GeoGrid {
            lon0_deg: 10.0,
            ..grid
        };
        assert!(
            resample_to_grid(&src, 4, 4, gt, &away)
                .iter()
                .all(|v| v.is_nan())
        );
    }

    #[test]
    fn normalisation_is_log_and_robust_and_flat_is_an_error() {
        // Dark background 0, a few lights 1..100, one saturated outlier.
        let mut v = vec![0.0f32; 1000];
        for k in 0..100 {
            v[k] = (k + 1) as f32;
        }
        v[999] = 1e6;
        v[998] = f32::NAN;
        let (b, (lo, hi)) = normalise(&v, &Normalisation::default()).unwrap();
        assert!(lo < hi);
        assert_eq!(b[500], 0, "background");
        assert_eq!(b[998], 0, "no data");
        assert_eq!(b[999], 255, "saturated");
        // Log: a light 10× fainter than the bright end is well above half-way
        // down in bytes, not at 10 %.
        assert!(
            b[99] > 240 && b[9] > 100 && b[9] < 200,
            "{} {}",
            b[99],
            b[9]
        );
        assert!(b[..100].windows(2).all(|w| w[0] <= w[1]));
        for flat in [vec![0.0f32; 100], vec![5.0f32; 100]] {
            let e = normalise(&flat, &Normalisation::default())
                .unwrap_err()
                .to_string();
            assert!(e.contains("flat"), "{e}");
        }
        assert!(normalise(&[f32::NAN; 4], &Normalisation::default()).is_err());
        let bad = Normalisation {
            low_percentile: 99.0,
            high_percentile: 50.0,
            ..Normalisation::default()
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn subset_of_a_geotiff_and_of_the_bundled_plate_carree() {
        let dir = tempfile::tempdir().unwrap();
        let (src, w, h, gt) = plane_source();
        let exp: Vec<f32> = src.iter().map(|v| (v - 400.0).max(0.0)).collect();
        let p = dir.path().join("dnb.tif");
        crate::io::write_geotiff_f32(&p, w, h, &[&exp], &["radiance"], Some(gt), Some(4326))
            .unwrap();
        let grid = GeoGrid {
            lon0_deg: 2.0,
            lat0_deg: 47.0,
            dlon_deg: 0.05,
            dlat_deg: -0.05,
            width: 60,
            height: 40,
        };
        let dnb = Reference::open(&p).unwrap();
        let s = reference_subset(&dnb, &grid, None, 0.9, &Normalisation::default()).unwrap();
        assert!(!s.assumed_global);
        assert!((s.covered_fraction - 1.0).abs() < 1e-12);
        let out = dir.path().join("viirs/x_viirs.tif");
        std::fs::create_dir_all(out.parent().unwrap()).unwrap();
        write_viirs_tif(&out, &grid, &s).unwrap();
        let r = crate::io::read_raster(&out).unwrap();
        assert_eq!((r.width, r.height), (60, 40));
        assert_eq!(r.geotransform, grid.geotransform());
        // Brighter to the north-east (value grows with lon and lat).
        assert!(r.bands[0][59] > r.bands[0][60 * 39]);
        // Half off the raster's eastern edge: refused at 90 %, accepted at 40 %.
        let half = GeoGrid {
            lon0_deg: 8.5,
            ..grid
        };
        let e = reference_subset(&dnb, &half, None, 0.9, &Normalisation::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("dnb.tif") && e.contains("covers"), "{e}");
        assert!(reference_subset(&dnb, &half, None, 0.4, &Normalisation::default()).is_ok());
        // Entirely off it.
        let away = GeoGrid {
            lon0_deg: 40.0,
            ..grid
        };
        let e = reference_subset(&dnb, &away, None, 0.5, &Normalisation::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("dnb.tif") && e.contains("does not cover"), "{e}");
        // The bundled Black Marble JPEG has no geotransform: global, said so.
        let bm = crate::testing::repo_data("textures/BlackMarble_VIIRS_4096x2048.jpg");
        let italy = GeoGrid {
            lon0_deg: 7.0,
            lat0_deg: 46.5,
            dlon_deg: 0.02,
            dlat_deg: -0.02,
            width: 300,
            height: 200,
        };
        let rbm = Reference::open(&bm).unwrap();
        let s = reference_subset(&rbm, &italy, None, 0.9, &Normalisation::default()).unwrap();
        assert!(s.assumed_global);
        // Milan (9.19 E, 45.46 N) is brighter than the Alps at (8.0 E, 46.3 N).
        let at = |lon: f64, lat: f64| {
            let (x, y) = italy.lonlat_to_pixel(lon, lat);
            s.byte[y as usize * 300 + x as usize]
        };
        assert!(
            at(9.19, 45.46) > at(8.0, 46.3) + 50,
            "{} {}",
            at(9.19, 45.46),
            at(8.0, 46.3)
        );
        // The same grid against the eval module's texture sampling: the two
        // linear references agree in shape.
        let tex = crate::texture::Texture::load(&bm).unwrap();
        let t = crate::eval::reference_on_grid(&tex, &italy);
        let ncc = pearson(&s.linear, &t);
        assert!(ncc > 0.9, "correlation with reference_on_grid {ncc}");
        // An all-black GeoTIFF is flat.
        let black = dir.path().join("black.tif");
        crate::io::write_geotiff_f32(
            &black,
            w,
            h,
            &[&vec![0.0; w * h]],
            &[],
            Some(gt),
            Some(4326),
        )
        .unwrap();
        let rb = Reference::open(&black).unwrap();
        let e = reference_subset(&rb, &grid, None, 0.5, &Normalisation::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("black.tif") && e.contains("flat"), "{e}");
    }

    fn pearson(a: &[f32], b: &[f32]) -> f64 {
        let pairs: Vec<(f64, f64)> = a
            .iter()
            .zip(b)
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .map(|(&x, &y)| (f64::from(x), f64::from(y)))
            .collect();
        let n = pairs.len() as f64;
        let (ma, mb) = (
            pairs.iter().map(|p| p.0).sum::<f64>() / n,
            pairs.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let (mut ab, mut aa, mut bb) = (0.0, 0.0, 0.0);
        for (x, y) in pairs {
            ab += (x - ma) * (y - mb);
            aa += (x - ma) * (x - ma);
            bb += (y - mb) * (y - mb);
        }
        ab / (aa * bb).sqrt()
    }
}
