//! The map product: the photo warped onto a north-up grid in any CRS
//! (`[georef] crs`) at any pixel size (`[georef] resolution_m`), straight
//! from the photo through issgeo's own transformer, so there is one
//! resampling only:
//!
//! output pixel → (x, y) in the CRS (the grid's geotransform) → (lon, lat)
//! (OSR, through [`crate::io::crs`]) → source pixel (the frame's inverse
//! thin-plate spline) → the kernel of `[georef] resampling`.
//!
//! OSR is evaluated once on a lattice every [`LATTICE_STEP_PX`] output
//! pixels and interpolated bilinearly in between (a map projection bends
//! on the scale of the Earth's radius, so over 16 pixels of 250 m the
//! interpolation is off by ~1 mm); the adaptive mesh of [`crate::warp`] then
//! bounds the error of the whole map to `max_err_px`, as for EPSG:4326.

use crate::io::crs::{Crs, crs_to_lonlat, lonlat_to_crs};
use crate::warp::{self, GeoGrid, Mesh, MeshOptions, Resampling, Tps};
use crate::{Error, Result};

/// Spacing of the OSR lattice, output pixels.
pub const LATTICE_STEP_PX: u32 = 16;

/// A north-up grid in a CRS's own units: pixel (i, j) covers
/// `x0 + [i, i+1)·dx`, `y0 + [j, j+1)·dy` (dy < 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapGrid {
    pub x0: f64,
    pub y0: f64,
    pub dx: f64,
    pub dy: f64,
    pub width: u32,
    pub height: u32,
}

impl MapGrid {
    /// GDAL geotransform `[x0, dx, 0, y0, 0, dy]`.
    pub fn geotransform(&self) -> [f64; 6] {
        [self.x0, self.dx, 0.0, self.y0, 0.0, self.dy]
    }

    /// The continuous pixel position of CRS coordinates (x, y).
    pub fn xy_to_pixel(&self, x: f64, y: f64) -> (f64, f64) {
        ((x - self.x0) / self.dx, (y - self.y0) / self.dy)
    }
}

/// What the user asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct MapSpec {
    pub crs: Crs,
    pub resolution_m: Option<f64>,
}

impl MapSpec {
    /// The map product of `[georef] crs` / `resolution_m`, or `None` when
    /// they are the defaults (EPSG:4326 at the photo's resolution: the
    /// rectified frame itself is the product).
    pub fn from_config(crs: &str, resolution_m: Option<f64>) -> Result<Option<MapSpec>> {
        let crs = Crs::parse(crs)?;
        if crs.is_wgs84_lonlat() && resolution_m.is_none() {
            return Ok(None);
        }
        if let Some(r) = resolution_m {
            if !(r.is_finite() && r > 0.0) {
                return Err(Error::param("resolution_m", format!("{r} is not > 0")));
            }
        }
        Ok(Some(MapSpec { crs, resolution_m }))
    }
}

/// Points along the border of a lon/lat grid, every ~`n` per side.
fn border_lonlat(g: &GeoGrid, n: usize) -> Vec<(f64, f64)> {
    let (w, h) = (f64::from(g.width), f64::from(g.height));
    let mut out = Vec::with_capacity(4 * (n + 1));
    for k in 0..=n {
        let t = k as f64 / n as f64;
        for (x, y) in [(t * w, 0.0), (t * w, h), (0.0, t * h), (w, t * h)] {
            out.push(g.pixel_to_lonlat(x, y));
        }
    }
    out
}

/// The grid of the map product for a frame rectified on `lonlat` (its
/// EPSG:4326 grid, which holds the whole footprint) whose median ground
/// resolution is `gsd_m`: the bounding box of that grid's border in the
/// CRS, at `spec.resolution_m` (or `gsd_m`), its origin a whole number of
/// pixels from the CRS's origin.
pub fn map_grid(lonlat: &GeoGrid, gsd_m: f64, spec: &MapSpec) -> Result<MapGrid> {
    lonlat.validate()?;
    let res_m = spec.resolution_m.unwrap_or(gsd_m);
    if !(res_m.is_finite() && res_m > 0.0) {
        return Err(Error::param("resolution_m", format!("{res_m} is not > 0")));
    }
    let xy = lonlat_to_crs(&spec.crs, &border_lonlat(lonlat, 64))?;
    let (mut x_min, mut x_max, mut y_min, mut y_max) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in &xy {
        x_min = x_min.min(x);
        x_max = x_max.max(x);
        y_min = y_min.min(y);
        y_max = y_max.max(y);
    }
    let (dx, dy) = if spec.crs.geographic {
        // Metres along a meridian → the CRS's angular unit; the longitude
        // step equal in metres at the frame's central latitude.
        let dlat = res_m / crate::earth::SPHERE_RADIUS_M / spec.crs.unit;
        let (_, lat0) = lonlat.pixel_to_lonlat(0.0, 0.0);
        let (_, lat1) = lonlat.pixel_to_lonlat(0.0, f64::from(lonlat.height));
        let c = (0.5 * (lat0 + lat1)).to_radians().cos().max(1e-6);
        (dlat / c, dlat)
    } else {
        let d = res_m / spec.crs.unit;
        (d, d)
    };
    let x0 = (x_min / dx).floor() * dx;
    let y0 = (y_max / dy).ceil() * dy;
    let nx = ((x_max - x0) / dx).ceil().max(1.0);
    let ny = ((y0 - y_min) / dy).ceil().max(1.0);
    let limit = f64::from(warp::MAX_OUTPUT_SIDE_PX);
    if nx > limit || ny > limit {
        return Err(Error::Limits {
            message: format!(
                "the map product would be {nx:.0}x{ny:.0} px at {res_m} m/px in {}, over {} px a side (resolution_m too small?)",
                spec.crs.definition,
                warp::MAX_OUTPUT_SIDE_PX
            ),
        });
    }
    Ok(MapGrid {
        x0,
        y0,
        dx,
        dy: -dy,
        width: nx as u32,
        height: ny as u32,
    })
}

/// (lon, lat) degrees at the lattice nodes of `grid`, row-major,
/// `(width/step + 1) × (height/step + 1)` nodes (the last one at the edge).
struct Lattice {
    nx: usize,
    ny: usize,
    sx: f64,
    sy: f64,
    lonlat: Vec<(f64, f64)>,
}

impl Lattice {
    fn new(grid: &MapGrid, crs: &Crs) -> Result<Lattice> {
        let nx = (grid.width.div_ceil(LATTICE_STEP_PX) as usize).max(1);
        let ny = (grid.height.div_ceil(LATTICE_STEP_PX) as usize).max(1);
        let (sx, sy) = (
            f64::from(grid.width) / nx as f64,
            f64::from(grid.height) / ny as f64,
        );
        let mut xy = Vec::with_capacity((nx + 1) * (ny + 1));
        for j in 0..=ny {
            for i in 0..=nx {
                xy.push((
                    grid.x0 + i as f64 * sx * grid.dx,
                    grid.y0 + j as f64 * sy * grid.dy,
                ));
            }
        }
        Ok(Lattice {
            nx,
            ny,
            sx,
            sy,
            lonlat: crs_to_lonlat(crs, &xy)?,
        })
    }

    /// Bilinear interpolation of (lon, lat) at output position (x, y).
    fn at(&self, x: f64, y: f64) -> (f64, f64) {
        let (u, v) = (x / self.sx, y / self.sy);
        let i = (u.floor().max(0.0) as usize).min(self.nx - 1);
        let j = (v.floor().max(0.0) as usize).min(self.ny - 1);
        let (fu, fv) = (u - i as f64, v - j as f64);
        let k = |i: usize, j: usize| self.lonlat[j * (self.nx + 1) + i];
        let (a, b, c, d) = (k(i, j), k(i + 1, j), k(i, j + 1), k(i + 1, j + 1));
        let lerp = |p: f64, q: f64, t: f64| p + (q - p) * t;
        (
            lerp(lerp(a.0, b.0, fu), lerp(c.0, d.0, fu), fv),
            lerp(lerp(a.1, b.1, fu), lerp(c.1, d.1, fu), fv),
        )
    }
}

/// The mesh of output pixel → source pixel of the map product.
pub fn map_mesh(
    inverse: &Tps,
    grid: &MapGrid,
    crs: &Crs,
    src_w: u32,
    src_h: u32,
    max_err_px: f64,
) -> Result<Mesh> {
    let lattice = Lattice::new(grid, crs)?;
    let opts = MeshOptions {
        max_err_px,
        src_extent: Some((f64::from(src_w), f64::from(src_h))),
        ..MeshOptions::default()
    };
    warp::mesh::build_mesh(
        |x, y| {
            let (lon, lat) = lattice.at(x, y);
            let (p, l) = inverse.eval(lon, lat);
            [p, l]
        },
        grid.width,
        grid.height,
        &opts,
    )
}

/// The photo warped onto the map product's grid.
pub struct MapProduct {
    pub grid: MapGrid,
    pub rgba: image::RgbaImage,
    pub valid_pixels: usize,
}

/// Warp `photo` (the one `georef` was made from) onto the grid of `spec`.
pub fn warp_map(
    photo: &image::RgbImage,
    georef: &super::Georef,
    spec: &MapSpec,
    resampling: Resampling,
    max_err_px: f64,
    limits: &crate::limits::Limits,
) -> Result<MapProduct> {
    let grid = map_grid(&georef.grid, georef.stats.gsd_m, spec)?;
    limits.check_output(
        "the map product",
        u64::from(grid.width),
        u64::from(grid.height),
    )?;
    let mesh = map_mesh(
        &georef.inverse,
        &grid,
        &spec.crs,
        photo.width(),
        photo.height(),
        max_err_px,
    )?;
    let out = warp::resample::resample_rgb(photo, &mesh, resampling)?;
    Ok(MapProduct {
        grid,
        rgba: out.rgba,
        valid_pixels: out.stats.valid_pixels,
    })
}
