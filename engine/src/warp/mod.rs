//! Georeferencing warp (paper §2.7): a native thin-plate spline through the
//! ground control points, evaluated exactly on an adaptive triangle mesh of
//! the output grid and affinely inside each triangle, then resampling.
//!
//! - [`tps`]: the spline (fit with regularisation and duplicate handling,
//!   evaluation).
//! - [`mesh`]: the adaptive Delaunay mesh (spade) that makes evaluation at
//!   every output pixel cheap, refined until the interpolation error at the
//!   test points is under `max_err_px` (0.125 px, GDAL's default).
//! - [`resample`]: scan conversion of the mesh and nearest / bilinear
//!   resampling of RGB(A) u8 and f32 bands, with an alpha / NaN mask.
//! - [`synthetic`]: a known smooth pixel ↔ lon/lat mapping for tests and
//!   benchmarks.
//!
//! Conventions: source pixels follow GDAL's pixel/line convention, which is
//! the crate's ((0, 0) = top-left corner of the top-left pixel, centres at
//! +0.5). Ground coordinates are longitude/latitude **in degrees** here, not
//! radians as elsewhere in the crate, because GCP lists are an edge format
//! (QGIS `.points`, GDAL VRT) and the spline is fitted in the same
//! (lon, lat) degree plane as GDAL's `-tps` in EPSG:4326 does, so that both
//! produce the same transform. GCPs must not straddle the antimeridian
//! (unwrap longitudes first).
//!
//! Typical use:
//! ```no_run
//! # fn demo(photo: &image::RgbImage, gcps: &[issgeo::warp::Gcp]) -> issgeo::Result<()> {
//! use issgeo::warp::{self, Resampling};
//! let grid = warp::suggest_output_grid(gcps, photo.width(), photo.height())?;
//! let inverse = warp::fit_ground_to_image(gcps, 0.0)?.tps;
//! let out = warp::warp_rgb(photo, &inverse, &grid, Resampling::Bilinear, 0.125)?;
//! # let _ = out; Ok(()) }
//! ```

pub mod mesh;
pub mod resample;
pub mod synthetic;
pub mod tps;

#[cfg(test)]
mod gdal_check;

pub use mesh::{Mesh, MeshOptions, MeshStats};
pub use resample::{Resampling, WarpF32, WarpResult, WarpStats};
pub use tps::{Tps, TpsFit};

use crate::{Error, Result};

/// Largest output side the warp accepts, pixels (the reference pipeline's
/// limit: anything larger means a broken set of GCPs).
pub const MAX_OUTPUT_SIDE_PX: u32 = 50_000;

/// A ground control point: a source pixel position and where it is on the
/// ground. Degrees because GCP files are an edge format (see module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gcp {
    /// Column, continuous, pixel centres at +0.5.
    pub pixel: f64,
    /// Row, continuous, pixel centres at +0.5, growing downwards.
    pub line: f64,
    pub lon_deg: f64,
    pub lat_deg: f64,
}

/// A north-up longitude/latitude grid (EPSG:4326), the output of a warp.
/// Pixel `(i, j)` covers longitudes `lon0 + [i, i+1)·dlon` and latitudes
/// `lat0 + [j, j+1)·dlat`; its GDAL geotransform is
/// `[lon0, dlon, 0, lat0, 0, dlat]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeoGrid {
    /// Longitude of the top-left corner, degrees.
    pub lon0_deg: f64,
    /// Latitude of the top-left corner, degrees.
    pub lat0_deg: f64,
    /// Pixel width, degrees of longitude (> 0).
    pub dlon_deg: f64,
    /// Pixel height, degrees of latitude (< 0: rows go south).
    pub dlat_deg: f64,
    pub width: u32,
    pub height: u32,
}

impl GeoGrid {
    /// Checks sizes, signs and the [`MAX_OUTPUT_SIDE_PX`] limit.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(Error::param(
                "output grid",
                format!("empty grid {}x{}", self.width, self.height),
            ));
        }
        if self.width > MAX_OUTPUT_SIDE_PX || self.height > MAX_OUTPUT_SIDE_PX {
            return Err(Error::Limits {
                message: format!(
                    "output grid {}x{} px exceeds {MAX_OUTPUT_SIDE_PX} px a side",
                    self.width, self.height
                ),
            });
        }
        let finite = [self.lon0_deg, self.lat0_deg, self.dlon_deg, self.dlat_deg]
            .iter()
            .all(|v| v.is_finite());
        if !finite || self.dlon_deg <= 0.0 || self.dlat_deg >= 0.0 {
            return Err(Error::param(
                "output grid",
                format!(
                    "need finite values, dlon > 0 and dlat < 0 (north-up); got dlon {} dlat {}",
                    self.dlon_deg, self.dlat_deg
                ),
            ));
        }
        Ok(())
    }

    /// (lon, lat) in degrees of the continuous output position `(x, y)`.
    #[inline]
    pub fn pixel_to_lonlat(&self, x: f64, y: f64) -> (f64, f64) {
        (
            self.lon0_deg + x * self.dlon_deg,
            self.lat0_deg + y * self.dlat_deg,
        )
    }

    /// The continuous output position of (lon, lat) in degrees.
    #[inline]
    pub fn lonlat_to_pixel(&self, lon_deg: f64, lat_deg: f64) -> (f64, f64) {
        (
            (lon_deg - self.lon0_deg) / self.dlon_deg,
            (lat_deg - self.lat0_deg) / self.dlat_deg,
        )
    }

    /// GDAL geotransform `[lon0, dlon, 0, lat0, 0, dlat]`.
    pub fn geotransform(&self) -> [f64; 6] {
        [
            self.lon0_deg,
            self.dlon_deg,
            0.0,
            self.lat0_deg,
            0.0,
            self.dlat_deg,
        ]
    }

    /// `(lon_min, lat_min, lon_max, lat_max)` in degrees (gdalwarp's `-te`).
    pub fn extent(&self) -> (f64, f64, f64, f64) {
        (
            self.lon0_deg,
            self.lat0_deg + f64::from(self.height) * self.dlat_deg,
            self.lon0_deg + f64::from(self.width) * self.dlon_deg,
            self.lat0_deg,
        )
    }
}

fn ground_and_image(gcps: &[Gcp]) -> (Vec<(f64, f64)>, Vec<(f64, f64)>) {
    (
        gcps.iter().map(|g| (g.lon_deg, g.lat_deg)).collect(),
        gcps.iter().map(|g| (g.pixel, g.line)).collect(),
    )
}

/// The inverse spline the warp needs: ground (lon, lat degrees) → source
/// pixel (pixel, line). `merged` indexes `gcps`.
pub fn fit_ground_to_image(gcps: &[Gcp], lambda: f64) -> Result<TpsFit> {
    let (ground, image) = ground_and_image(gcps);
    Tps::fit(&ground, &image, lambda)
}

/// The forward spline: source pixel (pixel, line) → ground (lon, lat
/// degrees). `merged` indexes `gcps`.
pub fn fit_image_to_ground(gcps: &[Gcp], lambda: f64) -> Result<TpsFit> {
    let (ground, image) = ground_and_image(gcps);
    Tps::fit(&image, &ground, lambda)
}

/// An output grid for warping a `image_w × image_h` photo with these GCPs:
/// the extent of the forward spline (λ = 0) along the photo's border, at
/// the photo's median ground resolution (equal metres in both directions at
/// the grid's central latitude). Errors: the spline cannot be fitted, the
/// footprint crosses the antimeridian, or the grid would exceed
/// [`MAX_OUTPUT_SIDE_PX`].
pub fn suggest_output_grid(gcps: &[Gcp], image_w: u32, image_h: u32) -> Result<GeoGrid> {
    let forward = fit_image_to_ground(gcps, 0.0)?.tps;
    suggest_output_grid_from(&forward, image_w, image_h)
}

/// [`suggest_output_grid`] with an already fitted forward spline
/// (source pixel → lon/lat degrees).
pub fn suggest_output_grid_from(forward: &Tps, image_w: u32, image_h: u32) -> Result<GeoGrid> {
    if image_w == 0 || image_h == 0 {
        return Err(Error::param(
            "image size",
            format!("empty image {image_w}x{image_h}"),
        ));
    }
    let (w, h) = (f64::from(image_w), f64::from(image_h));
    // Border of the photo (pixel corners), a point every ~8 px.
    let per_side = |len: f64| ((len / 8.0).ceil() as usize).clamp(16, 1024);
    let mut border = Vec::new();
    let (nw, nh) = (per_side(w), per_side(h));
    for i in 0..=nw {
        let x = w * i as f64 / nw as f64;
        border.push((x, 0.0));
        border.push((x, h));
    }
    for j in 0..=nh {
        let y = h * j as f64 / nh as f64;
        border.push((0.0, y));
        border.push((w, y));
    }
    let (mut lon_min, mut lon_max, mut lat_min, mut lat_max) =
        (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in &border {
        let (lon, lat) = forward.eval(x, y);
        if !(lon.is_finite() && lat.is_finite()) {
            return Err(Error::no_data(format!(
                "the forward spline is not finite at image position ({x}, {y})"
            )));
        }
        lon_min = lon_min.min(lon);
        lon_max = lon_max.max(lon);
        lat_min = lat_min.min(lat);
        lat_max = lat_max.max(lat);
    }
    if lon_max - lon_min > 180.0 {
        return Err(Error::param(
            "gcps",
            format!(
                "the footprint spans {:.1}° of longitude (crosses the antimeridian?); unwrap the GCP longitudes first",
                lon_max - lon_min
            ),
        ));
    }
    if lat_min < -90.0 || lat_max > 90.0 {
        return Err(Error::no_data(format!(
            "the footprint reaches latitude {:.2}..{:.2}°, beyond a pole",
            lat_min, lat_max
        )));
    }
    let gsd_m = median_ground_resolution_m(forward, w, h)?;
    let m_per_deg = crate::earth::SPHERE_RADIUS_M * std::f64::consts::PI / 180.0;
    let lat_c = 0.5 * (lat_min + lat_max);
    let dlat = gsd_m / m_per_deg;
    let dlon = dlat / lat_c.to_radians().cos().max(1e-6);
    let lon0 = (lon_min / dlon).floor() * dlon;
    let lat0 = (lat_max / dlat).ceil() * dlat;
    let nx = ((lon_max - lon0) / dlon).ceil().max(1.0);
    let ny = ((lat0 - lat_min) / dlat).ceil().max(1.0);
    let limit = f64::from(MAX_OUTPUT_SIDE_PX);
    if nx > limit || ny > limit {
        return Err(Error::Limits {
            message: format!(
                "the output grid would be {nx:.0}x{ny:.0} px at {gsd_m:.1} m/px, over {MAX_OUTPUT_SIDE_PX} px a side (bad GCPs?)"
            ),
        });
    }
    let grid = GeoGrid {
        lon0_deg: lon0,
        lat0_deg: lat0,
        dlon_deg: dlon,
        dlat_deg: -dlat,
        width: nx as u32,
        height: ny as u32,
    };
    grid.validate()?;
    Ok(grid)
}

/// Median over a 32×32 grid of interior points of √(ground area of one
/// pixel), metres, from the forward spline's Jacobian.
fn median_ground_resolution_m(forward: &Tps, w: f64, h: f64) -> Result<f64> {
    let m_per_deg = crate::earth::SPHERE_RADIUS_M * std::f64::consts::PI / 180.0;
    let mut g = Vec::with_capacity(32 * 32);
    for j in 0..32 {
        for i in 0..32 {
            let (x, y) = (w * (i as f64 + 0.5) / 32.0, h * (j as f64 + 0.5) / 32.0);
            let (lon, lat) = forward.eval(x, y);
            let (lx1, ly1) = forward.eval(x + 0.5, y);
            let (lx0, ly0) = forward.eval(x - 0.5, y);
            let (ux1, uy1) = forward.eval(x, y + 0.5);
            let (ux0, uy0) = forward.eval(x, y - 0.5);
            let k = lat.to_radians().cos() * m_per_deg;
            let (ax, ay) = ((lx1 - lx0) * k, (ly1 - ly0) * m_per_deg);
            let (bx, by) = ((ux1 - ux0) * k, (uy1 - uy0) * m_per_deg);
            let area = (ax * by - ay * bx).abs();
            if area.is_finite() && area > 0.0 && lon.is_finite() {
                g.push(area.sqrt());
            }
        }
    }
    if g.is_empty() {
        return Err(Error::no_data(
            "the forward spline gives no finite, non-degenerate pixel footprint",
        ));
    }
    g.sort_by(f64::total_cmp);
    Ok(g[g.len() / 2])
}

/// The mesh of the map output pixel → source pixel through the inverse
/// spline (ground → image) over `grid`, for a `src_w × src_h` source.
pub fn build_warp_mesh(
    inverse_tps: &Tps,
    grid: &GeoGrid,
    src_w: u32,
    src_h: u32,
    max_err_px: f64,
) -> Result<Mesh> {
    grid.validate()?;
    let opts = MeshOptions {
        max_err_px,
        src_extent: Some((f64::from(src_w), f64::from(src_h))),
        ..MeshOptions::default()
    };
    mesh::build_mesh(
        |x, y| {
            let (lon, lat) = grid.pixel_to_lonlat(x, y);
            let (p, l) = inverse_tps.eval(lon, lat);
            [p, l]
        },
        grid.width,
        grid.height,
        &opts,
    )
}

/// Warps an RGB photo onto `grid` through the inverse spline (ground →
/// image); `max_err_px` bounds the mesh interpolation error in source
/// pixels (0.125 as GDAL). Output alpha is 255 where the photo covers the
/// pixel and 0 elsewhere.
pub fn warp_rgb(
    src: &image::RgbImage,
    inverse_tps: &Tps,
    grid: &GeoGrid,
    resampling: Resampling,
    max_err_px: f64,
) -> Result<WarpResult> {
    let mesh = build_warp_mesh(inverse_tps, grid, src.width(), src.height(), max_err_px)?;
    resample::resample_rgb(src, &mesh, resampling)
}

/// [`warp_rgb`] for an RGBA source (its alpha is resampled too).
pub fn warp_rgba(
    src: &image::RgbaImage,
    inverse_tps: &Tps,
    grid: &GeoGrid,
    resampling: Resampling,
    max_err_px: f64,
) -> Result<WarpResult> {
    let mesh = build_warp_mesh(inverse_tps, grid, src.width(), src.height(), max_err_px)?;
    resample::resample_rgba(src, &mesh, resampling)
}

/// [`warp_rgb`] for one f32 band (`src_w × src_h`, row-major); NaN marks
/// output pixels without data.
pub fn warp_f32(
    src: &[f32],
    src_w: u32,
    src_h: u32,
    inverse_tps: &Tps,
    grid: &GeoGrid,
    resampling: Resampling,
    max_err_px: f64,
) -> Result<WarpF32> {
    let mesh = build_warp_mesh(inverse_tps, grid, src_w, src_h, max_err_px)?;
    resample::resample_f32(src, src_w, src_h, &mesh, resampling)
}

#[cfg(test)]
mod tests {
    use super::synthetic::SyntheticCamera;
    use super::*;

    #[test]
    fn suggested_grid_covers_the_footprint_at_the_photo_resolution() {
        let cam = SyntheticCamera::peer();
        let mut gcps = cam.gcps(500, 7);
        // GCPs on the border too, so that the footprint is not extrapolated.
        for (p, l) in [
            (0.0, 0.0),
            (2128.0, 0.0),
            (4256.0, 0.0),
            (4256.0, 1416.0),
            (4256.0, 2832.0),
            (2128.0, 2832.0),
            (0.0, 2832.0),
            (0.0, 1416.0),
        ] {
            let (lon_deg, lat_deg) = cam.pixel_to_lonlat(p, l).unwrap();
            gcps.push(Gcp {
                pixel: p,
                line: l,
                lon_deg,
                lat_deg,
            });
        }
        let grid = suggest_output_grid(&gcps, cam.width, cam.height).unwrap();
        // The peer script's grid for this camera: 5248x4811 px of ~137.1 m
        // (0.0019094 x 0.0012332 deg); R = 6371.0 vs 6371.0088 km and the
        // TPS between the GCPs allow a little slack.
        let gsd_m = -grid.dlat_deg * crate::earth::SPHERE_RADIUS_M.to_radians();
        assert!((gsd_m - 137.1).abs() < 2.0, "{gsd_m} m");
        assert!((f64::from(grid.width) - 5248.0).abs() < 60.0, "{grid:?}");
        assert!((f64::from(grid.height) - 4811.0).abs() < 60.0, "{grid:?}");
        // Every image corner lands inside the grid.
        for (p, l) in [(0.0, 0.0), (4256.0, 0.0), (0.0, 2832.0), (4256.0, 2832.0)] {
            let (lon, lat) = cam.pixel_to_lonlat(p, l).unwrap();
            let (x, y) = grid.lonlat_to_pixel(lon, lat);
            assert!(x > -1.0 && x < f64::from(grid.width) + 1.0, "{x}");
            assert!(y > -1.0 && y < f64::from(grid.height) + 1.0, "{y}");
        }
        let gt = grid.geotransform();
        assert_eq!((gt[2], gt[4]), (0.0, 0.0));
        assert!(gt[5] < 0.0);
    }

    #[test]
    fn absurd_grids_are_refused() {
        // An affine footprint of 1.1 cm x 55.6 km per pixel: median ground
        // resolution 24.8 m, but 50° of latitude tall (> 200,000 px).
        let gcps = [
            Gcp {
                pixel: 0.0,
                line: 0.0,
                lon_deg: 0.0,
                lat_deg: 10.0,
            },
            Gcp {
                pixel: 100.0,
                line: 0.0,
                lon_deg: 1e-5,
                lat_deg: 10.0,
            },
            Gcp {
                pixel: 0.0,
                line: 100.0,
                lon_deg: 0.0,
                lat_deg: -40.0,
            },
        ];
        let e = suggest_output_grid(&gcps, 100, 100).unwrap_err();
        assert!(matches!(e, Error::Limits { .. }), "{e}");
        let g = GeoGrid {
            lon0_deg: 0.0,
            lat0_deg: 0.0,
            dlon_deg: 1.0,
            dlat_deg: 1.0,
            width: 10,
            height: 10,
        };
        assert!(g.validate().is_err());
        let g = GeoGrid {
            dlat_deg: -1.0,
            width: 60_000,
            ..g
        };
        assert!(matches!(g.validate(), Err(Error::Limits { .. })));
    }

    /// End to end on the synthetic camera: the rectified position of every
    /// output pixel agrees with the true camera mapping inside the GCP cover.
    #[test]
    fn warp_follows_the_true_mapping() {
        let cam = SyntheticCamera::peer().scaled(0.25);
        let gcps = cam.gcps(800, 11);
        let grid = suggest_output_grid(&gcps, cam.width, cam.height).unwrap();
        let inverse = fit_ground_to_image(&gcps, 0.0).unwrap().tps;
        let mesh = build_warp_mesh(&inverse, &grid, cam.width, cam.height, 0.125).unwrap();
        assert_eq!(mesh.stats.unconverged_triangles, 0);
        let pos = resample::source_positions(&mesh);
        let (mut sum2, mut n) = (0.0, 0usize);
        for j in 0..grid.height as usize {
            for i in 0..grid.width as usize {
                let (lon, lat) = grid.pixel_to_lonlat(i as f64 + 0.5, j as f64 + 0.5);
                let (tp, tl) = cam.lonlat_to_pixel(lon, lat);
                // Inside the image, away from the border where the TPS extrapolates.
                let m = 20.0;
                if tp > m
                    && tp < f64::from(cam.width) - m
                    && tl > m
                    && tl < f64::from(cam.height) - m
                {
                    let k = 2 * (j * grid.width as usize + i);
                    sum2 += (pos[k] - tp).powi(2) + (pos[k + 1] - tl).powi(2);
                    n += 1;
                }
            }
        }
        let rms = (sum2 / n as f64).sqrt();
        // 800 GCPs on a 1064x708 frame: the TPS itself is good to ~0.05 px;
        // the mesh adds at most 0.125 px.
        assert!(n > 300_000, "{n} pixels compared");
        assert!(rms < 0.15, "RMS {rms} source px against the true camera");
        let photo = synthetic::night_lights_rgb(cam.width, cam.height, 3);
        let out = resample::resample_rgb(&photo, &mesh, Resampling::Bilinear).unwrap();
        assert_eq!(out.rgba.dimensions(), (grid.width, grid.height));
        assert!(out.stats.valid_pixels > n);
    }
}
