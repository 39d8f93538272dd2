//! Per-pixel latitude/longitude of a whole frame: one ray through every
//! pixel centre (col + 0.5, row + 0.5).
//!
//! The analytic pinhole path (k1 = 0, camera outside the surface) is written
//! for speed: the camera-frame ray of pixel (col, row) is
//! d = x_col·X + y_row·Y − Z with the camera axes X, Y, Z in ECEF, so the
//! quadratic's coefficients are polynomials in x_col evaluated with a few
//! multiply-adds, the direction is never normalised (t is in units of |d|,
//! and the hit point o + t·d does not care), and the constant c of the
//! quadratic is computed once per frame. Rows are processed in bands, one
//! rayon task per band, writing into preallocated arrays.

use glam::DVec3;
use rayon::prelude::*;

use super::analytic::Quadric;
use super::terrain::Terrain;
use crate::camera::Camera;
use crate::earth::EarthModel;

/// Rows per rayon task: large enough to amortise the scheduling, small
/// enough to balance two threads when the limb crosses the frame.
const ROWS_PER_BAND: usize = 8;
/// Square pixel tiles traced together on the terrain path, so that
/// consecutive rays visit the same BVH nodes (cache coherence).
const TERRAIN_TILE_PX: usize = 8;

/// Latitude and longitude (radians) of every pixel of a frame, row-major
/// (index = row · width + col), NaN where the pixel's ray misses the Earth.
#[derive(Clone, Debug, PartialEq)]
pub struct LatLonMap {
    pub width: u32,
    pub height: u32,
    pub lat_rad: Vec<f64>,
    pub lon_rad: Vec<f64>,
}

impl LatLonMap {
    /// An all-NaN map of the given size.
    pub fn new(width: u32, height: u32) -> LatLonMap {
        let n = width as usize * height as usize;
        LatLonMap {
            width,
            height,
            lat_rad: vec![f64::NAN; n],
            lon_rad: vec![f64::NAN; n],
        }
    }

    /// (lat, lon) in radians of pixel (col, row), or `None` off the Earth or
    /// outside the map.
    #[inline]
    pub fn get(&self, col: u32, row: u32) -> Option<(f64, f64)> {
        if col >= self.width || row >= self.height {
            return None;
        }
        let i = row as usize * self.width as usize + col as usize;
        let lat = self.lat_rad[i];
        if lat.is_nan() {
            None
        } else {
            Some((lat, self.lon_rad[i]))
        }
    }

    /// Fraction of the pixels whose ray hits the Earth, in [0, 1].
    pub fn hit_fraction(&self) -> f64 {
        if self.lat_rad.is_empty() {
            return 0.0;
        }
        let hits = self.lat_rad.par_iter().filter(|v| !v.is_nan()).count();
        hits as f64 / self.lat_rad.len() as f64
    }
}

/// Latitude/longitude of every pixel centre of `camera`'s image on `earth`,
/// or on `terrain` when given (which must have been built on the same
/// `earth`; rays that miss the terrain patch fall back to the surface at
/// height 0, see [`Terrain`]).
pub fn latlon_map(camera: &Camera, earth: &EarthModel, terrain: Option<&Terrain>) -> LatLonMap {
    let k = &camera.intrinsics;
    let n = k.width_px as usize * k.height_px as usize;
    // Zeroed allocation is lazily mapped by the OS, so the first writes
    // happen in parallel inside the bands instead of in a serial fill.
    let mut map = LatLonMap {
        width: k.width_px,
        height: k.height_px,
        lat_rad: vec![0.0; n],
        lon_rad: vec![0.0; n],
    };
    latlon_map_into(camera, earth, terrain, &mut map);
    map
}

/// As [`latlon_map`], reusing `out`'s buffers (resized to the camera's image).
pub fn latlon_map_into(
    camera: &Camera,
    earth: &EarthModel,
    terrain: Option<&Terrain>,
    out: &mut LatLonMap,
) {
    let k = &camera.intrinsics;
    let (w, h) = (k.width_px as usize, k.height_px as usize);
    out.width = k.width_px;
    out.height = k.height_px;
    out.lat_rad.resize(w * h, f64::NAN);
    out.lon_rad.resize(w * h, f64::NAN);
    if w == 0 || h == 0 {
        return;
    }
    debug_assert!(
        terrain.is_none_or(|t| t.earth() == earth),
        "terrain built on another model"
    );
    let band = ROWS_PER_BAND * w;
    let bands = out
        .lat_rad
        .par_chunks_mut(band)
        .zip(out.lon_rad.par_chunks_mut(band));
    match terrain {
        Some(t) => bands
            .enumerate()
            .for_each(|(b, (lat, lon))| terrain_band(camera, t, b * ROWS_PER_BAND, lat, lon)),
        None => {
            let fast = PinholeSetup::new(camera, earth);
            bands.enumerate().for_each(|(b, (lat, lon))| match &fast {
                Some(f) => f.band(earth, b * ROWS_PER_BAND, lat, lon),
                None => generic_band(camera, earth, b * ROWS_PER_BAND, lat, lon),
            })
        }
    }
}

/// Frame constants of the fast analytic path.
struct PinholeSetup {
    width: usize,
    /// Camera position, ECEF metres.
    origin: DVec3,
    /// Camera axes in ECEF (unscaled), for the hit point.
    axis_x: DVec3,
    axis_y: DVec3,
    axis_z: DVec3,
    /// The same axes and origin in the scaled (spherical) space.
    sx: DVec3,
    sy: DVec3,
    sz: DVec3,
    so: DVec3,
    /// c = |o'|² − r² (> 0: the camera is outside).
    c: f64,
    /// Normalised image coordinates: x = x0 + col·step, y = y0 − row·step.
    x0: f64,
    y0: f64,
    step: f64,
}

impl PinholeSetup {
    /// `None` when the fast path does not apply (distortion, or a camera on
    /// or inside the surface).
    fn new(camera: &Camera, earth: &EarthModel) -> Option<PinholeSetup> {
        let k = &camera.intrinsics;
        if k.k1 != 0.0 {
            return None;
        }
        let q = Quadric::raised(earth, 0.0);
        let so = q.scale(camera.position_ecef_m);
        let c = q.c_term(so);
        if !(c > 0.0) {
            return None;
        }
        let f = k.focal_px();
        if !(f.is_finite() && f > 0.0) {
            return None;
        }
        let m = camera.rot_cam_to_ecef;
        Some(PinholeSetup {
            width: k.width_px as usize,
            origin: camera.position_ecef_m,
            axis_x: m.x_axis,
            axis_y: m.y_axis,
            axis_z: m.z_axis,
            sx: q.scale(m.x_axis),
            sy: q.scale(m.y_axis),
            sz: q.scale(m.z_axis),
            so,
            c,
            x0: (0.5 - 0.5 * k.width_px as f64) / f,
            y0: (0.5 * k.height_px as f64 - 0.5) / f,
            step: 1.0 / f,
        })
    }

    fn band(&self, earth: &EarthModel, row0: usize, lat: &mut [f64], lon: &mut [f64]) {
        let w = self.width;
        for (r, (lat_row, lon_row)) in lat.chunks_mut(w).zip(lon.chunks_mut(w)).enumerate() {
            let y = self.y0 - (row0 + r) as f64 * self.step;
            // d(x) = base + x·X, in both spaces.
            let base = y * self.axis_y - self.axis_z;
            let sbase = y * self.sy - self.sz;
            // a(x) = |sbase|² + 2x sbase·sX + x²|sX|²;  bh(x) = so·sbase + x so·sX.
            let a0 = sbase.length_squared();
            let a1 = 2.0 * sbase.dot(self.sx);
            let a2 = self.sx.length_squared();
            let b0 = self.so.dot(sbase);
            let b1 = self.so.dot(self.sx);
            for (col, (la, lo)) in lat_row.iter_mut().zip(lon_row.iter_mut()).enumerate() {
                let x = self.x0 + col as f64 * self.step;
                let a = a0 + x * (a1 + x * a2);
                let bh = b0 + x * b1;
                let disc = bh * bh - a * self.c;
                // Camera outside (c > 0): the near root is c / q with
                // q = −bh + √disc > 0, in front of the camera iff bh < 0.
                if disc >= 0.0 && bh < 0.0 {
                    let t = self.c / (disc.sqrt() - bh);
                    let p = self.origin + t * (base + x * self.axis_x);
                    let (phi, lam) = earth.surface_lat_lon(p);
                    *la = phi;
                    *lo = lam;
                } else {
                    *la = f64::NAN;
                    *lo = f64::NAN;
                }
            }
        }
    }
}

/// Any camera (distortion, camera below the surface): one full ray per pixel.
fn generic_band(
    camera: &Camera,
    earth: &EarthModel,
    row0: usize,
    lat: &mut [f64],
    lon: &mut [f64],
) {
    let w = camera.intrinsics.width_px as usize;
    for (i, (la, lo)) in lat.iter_mut().zip(lon.iter_mut()).enumerate() {
        let (col, row) = (i % w, row0 + i / w);
        let d = camera.ray_dir_pixel_centre(col as u32, row as u32);
        match super::analytic::intersect(earth, camera.position_ecef_m, d) {
            Some(p) => (*la, *lo) = earth.surface_lat_lon(p),
            None => (*la, *lo) = (f64::NAN, f64::NAN),
        }
    }
}

/// Terrain path: square tiles of pixels for ray coherence.
fn terrain_band(camera: &Camera, terrain: &Terrain, row0: usize, lat: &mut [f64], lon: &mut [f64]) {
    let w = camera.intrinsics.width_px as usize;
    let rows = lat.len() / w;
    for r_tile in (0..rows).step_by(TERRAIN_TILE_PX) {
        for c_tile in (0..w).step_by(TERRAIN_TILE_PX) {
            for r in r_tile..(r_tile + TERRAIN_TILE_PX).min(rows) {
                for c in c_tile..(c_tile + TERRAIN_TILE_PX).min(w) {
                    let d = camera.ray_dir_pixel_centre(c as u32, (row0 + r) as u32);
                    let i = r * w + c;
                    match terrain.first_hit(camera.position_ecef_m, d) {
                        Some(hit) => {
                            (lat[i], lon[i]) = (hit.geodetic.lat_rad, hit.geodetic.lon_rad)
                        }
                        None => (lat[i], lon[i]) = (f64::NAN, f64::NAN),
                    }
                }
            }
        }
    }
}
