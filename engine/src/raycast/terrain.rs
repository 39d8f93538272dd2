//! Terrain: a DEM grid over a frame's footprint, triangulated in a local
//! East–North–Up frame and traced with an `obvhs` compressed wide BVH.
//!
//! Precision: the mesh is stored in f32 relative to the ENU frame at the
//! patch centre (height 0), so vertex coordinates are at most a few thousand
//! kilometres and f32 rounds them by at most half an ulp: 1.6 cm at 500 km,
//! 6 cm at 2 000 km. [`Terrain::vertex_rounding_m`] reports the worst case
//! measured while building. The f32 traversal only *finds* the triangle; the
//! hit point is then recomputed in f64 on that triangle's plane from the f64
//! ray, so the only f32 error left is the vertex rounding itself.
//!
//! Tracing a ray: the analytic surfaces at the highest and the lowest DEM
//! height (with the chord sag of the triangles) bracket the segment where
//! the ray can meet the mesh; only that segment, typically a few kilometres
//! long, is sent into the BVH. The primitive test is the watertight
//! ray/triangle test of Woop, Benthin and Wald (JCGT 2013): a shared edge is
//! evaluated from the same f32 numbers in both triangles (exactly negated),
//! with an exact f64 fallback when an edge function is 0, so a ray cannot
//! slip between two triangles.
//!
//! Rays that miss the mesh (outside the DEM patch, or through a hole of it)
//! fall back to the analytic surface at height 0.
//!
//! Heights are used as heights above the model's surface (ellipsoidal on
//! WGS84). DEMs usually give heights above the geoid; the difference (up to
//! ±100 m) is not applied.

use glam::{DMat3, DVec3, Vec3A};
use obvhs::{
    BvhBuildParams,
    aabb::Aabb,
    cwbvh::{CwBvh, builder::build_cwbvh},
    ray::{Ray, RayHit},
};
use rayon::prelude::*;

use super::analytic::Quadric;
use crate::earth::{EarthModel, Enu, Geodetic, WGS84_A_M, WGS84_B_M, WGS84_F, wrap_pi};
use crate::{Error, Result};

/// Largest mesh [`Terrain::from_dem`] builds (about 1.3 GiB of triangles and
/// BVH): a 1 000 km patch at 15″ spacing.
pub const MAX_TRIANGLES: usize = 24_000_000;
/// Largest distance of a vertex from the patch centre. Beyond it f32 rounds
/// vertices by more than 12 cm and the terrain is pointless anyway (such
/// points are seen within a few degrees of the horizon).
pub const MAX_PATCH_RADIUS_M: f64 = 4_000_000.0;

/// Enlargement of every triangle's box in the BVH, metres. The slab test's
/// f32 rounding is a few ulp of the distance from the ray origin to the box:
/// under 20 cm for origins up to 1 000 km away (the bracketed segments start
/// within tens of kilometres of the mesh, except near the limb).
const BOX_MARGIN_M: f32 = 0.25;

/// Smallest magnitude of a component of a unit ray direction sent into the
/// BVH (see `Terrain::trace_local`): twice f32 ε.
const MIN_DIR_COMPONENT: f32 = 2.0 * f32::EPSILON;

/// Bounds in radians: (lat_min, lat_max, lon_min, lon_max). The longitude
/// interval runs eastwards from lon_min to lon_max and may extend beyond ±π
/// (e.g. 170°…190° crosses the antimeridian).
pub type LatLonBounds = (f64, f64, f64, f64);

/// A north-up grid of heights at cell centres.
///
/// Cell (row, col) is centred at latitude `lat0_rad − row·dlat_rad` and
/// longitude `lon0_rad + col·dlon_rad` (rows go south, columns east;
/// longitudes need not be wrapped to ±π). Heights in metres, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct DemGrid {
    /// Latitude of the first (northernmost) row of cell centres, radians.
    pub lat0_rad: f64,
    /// Longitude of the first (westernmost) column of cell centres, radians.
    pub lon0_rad: f64,
    /// Row spacing, radians, > 0.
    pub dlat_rad: f64,
    /// Column spacing, radians, > 0.
    pub dlon_rad: f64,
    pub rows: usize,
    pub cols: usize,
    /// `rows · cols` heights in metres, row-major.
    pub heights_m: Vec<f32>,
    /// The value that marks a missing height (NaN and infinities are always
    /// treated as missing).
    pub nodata: Option<f32>,
}

impl DemGrid {
    /// Latitude of row `row`'s cell centres, radians.
    #[inline]
    pub fn lat_of_row(&self, row: usize) -> f64 {
        self.lat0_rad - row as f64 * self.dlat_rad
    }

    /// Longitude of column `col`'s cell centres, radians (not wrapped).
    #[inline]
    pub fn lon_of_col(&self, col: usize) -> f64 {
        self.lon0_rad + col as f64 * self.dlon_rad
    }

    /// Whether `h` is a missing height.
    #[inline]
    pub fn is_missing(&self, h: f32) -> bool {
        !h.is_finite() || self.nodata == Some(h)
    }

    /// Check the shape and the spacing.
    pub fn validate(&self) -> Result<()> {
        if self.rows == 0 || self.cols == 0 {
            return Err(Error::param("DEM grid", "it has no cells"));
        }
        if self.heights_m.len() != self.rows * self.cols {
            return Err(Error::param(
                "DEM grid",
                format!(
                    "{} heights for {} rows × {} columns",
                    self.heights_m.len(),
                    self.rows,
                    self.cols
                ),
            ));
        }
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !ok(self.dlat_rad) || !ok(self.dlon_rad) {
            return Err(Error::param(
                "DEM grid spacing",
                format!("({}, {}) rad must be > 0", self.dlat_rad, self.dlon_rad),
            ));
        }
        if !self.lat0_rad.is_finite() || !self.lon0_rad.is_finite() {
            return Err(Error::param(
                "DEM grid origin",
                "latitude/longitude must be finite",
            ));
        }
        let half_pi = std::f64::consts::FRAC_PI_2 + 1e-9;
        if self.lat0_rad > half_pi || self.lat_of_row(self.rows - 1) < -half_pi {
            return Err(Error::param("DEM grid", "latitudes outside ±90°"));
        }
        Ok(())
    }

    /// Set every height below `min_m` to `min_m`; returns how many changed.
    ///
    /// For relief models that include bathymetry (ETOPO): the surface an ISS
    /// camera sees over the sea is the water, `clamp_min_height(0.0)`.
    /// (This also lifts land below sea level, e.g. the Dead Sea shore, which
    /// such models cannot tell apart from the sea floor.)
    pub fn clamp_min_height(&mut self, min_m: f32) -> usize {
        let nodata = self.nodata;
        let mut n = 0;
        for h in &mut self.heights_m {
            if h.is_finite() && nodata != Some(*h) && *h < min_m {
                *h = min_m;
                n += 1;
            }
        }
        n
    }

    /// The sub-grid of the cell centres inside `bounds` or less than one
    /// spacing outside them (so that a mesh over it covers the bounds), or
    /// `None` when there is none.
    pub fn crop(&self, bounds: LatLonBounds) -> Option<DemGrid> {
        let (lat_min, lat_max, lon_min, lon_max) = bounds;
        // Rows: latitude decreases with the row index.
        // Rows: latitude decreases with the row index. Keep every centre
        // within one spacing outside the bounds, so the mesh covers them.
        let r0 = ((self.lat0_rad - lat_max) / self.dlat_rad).ceil() - 1.0;
        let r1 = ((self.lat0_rad - lat_min) / self.dlat_rad).floor() + 1.0;
        let r0 = r0.max(0.0) as usize;
        let r1 = r1.min(self.rows as f64 - 1.0);
        if !(r1 >= r0 as f64) {
            return None;
        }
        let r1 = r1 as usize;
        // Columns: longitudes compared relative to the bounds' centre so that
        // wrapped and unwrapped longitudes agree.
        let mid = 0.5 * (lon_min + lon_max);
        let half = 0.5 * (lon_max - lon_min) + self.dlon_rad;
        let inside = |c: usize| wrap_pi(self.lon_of_col(c) - mid).abs() <= half;
        let c0 = (0..self.cols).find(|&c| inside(c))?;
        let c1 = (0..self.cols).rev().find(|&c| inside(c))?;
        let (rows, cols) = (r1 - r0 + 1, c1 - c0 + 1);
        let mut heights_m = Vec::with_capacity(rows * cols);
        for r in r0..=r1 {
            heights_m.extend_from_slice(&self.heights_m[r * self.cols + c0..=r * self.cols + c1]);
        }
        Some(DemGrid {
            lat0_rad: self.lat_of_row(r0),
            lon0_rad: self.lon_of_col(c0),
            rows,
            cols,
            heights_m,
            ..*self
        })
    }
}

/// Replace missing heights by the height of the nearest valid cell (grid
/// steps, 4-neighbourhood; a multi-source breadth-first search). Returns the
/// number of cells filled, or `None` when no cell is valid.
fn fill_holes(dem: &mut DemGrid) -> Option<usize> {
    let (rows, cols) = (dem.rows, dem.cols);
    let mut queue: Vec<usize> = Vec::new();
    let mut known: Vec<bool> = dem.heights_m.iter().map(|&h| !dem.is_missing(h)).collect();
    queue.extend((0..rows * cols).filter(|&i| known[i]));
    if queue.is_empty() {
        return None;
    }
    let filled = rows * cols - queue.len();
    let mut head = 0;
    while head < queue.len() {
        let i = queue[head];
        head += 1;
        let (r, c) = (i / cols, i % cols);
        let h = dem.heights_m[i];
        let mut visit = |j: usize| {
            if !known[j] {
                known[j] = true;
                dem.heights_m[j] = h;
                queue.push(j);
            }
        };
        if r > 0 {
            visit(i - cols);
        }
        if r + 1 < rows {
            visit(i + cols);
        }
        if c > 0 {
            visit(i - 1);
        }
        if c + 1 < cols {
            visit(i + 1);
        }
    }
    Some(filled)
}

/// One triangle of the mesh in the local ENU frame, metres.
#[derive(Clone, Copy, Debug)]
struct Tri {
    v: [[f32; 3]; 3],
}

/// Where a ray met the terrain (or the fallback surface).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TerrainHit {
    /// Hit point, ECEF metres.
    pub ecef_m: DVec3,
    /// Its latitude, longitude and height above the model's surface.
    pub geodetic: Geodetic,
    /// `false` when the ray missed the mesh and hit the surface at height 0.
    pub on_terrain: bool,
}

/// A triangulated DEM patch with its BVH; see the module documentation.
pub struct Terrain {
    earth: EarthModel,
    /// Origin of the local frame (patch centre at height 0), ECEF metres.
    centre_ecef_m: DVec3,
    /// ECEF → local rotation (rows east, north, up).
    ecef_to_local: DMat3,
    bvh: CwBvh,
    /// Triangles in BVH primitive order.
    tris: Vec<Tri>,
    height_range_m: (f32, f32),
    /// Bracketing surfaces: above every point of the mesh, below every point.
    top: Quadric,
    bottom: Quadric,
    holes_filled: usize,
    vertex_rounding_m: f64,
    max_edge_m: f64,
    bounds: LatLonBounds,
}

impl std::fmt::Debug for Terrain {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Terrain")
            .field("earth", &self.earth)
            .field("triangles", &self.tris.len())
            .field("height_range_m", &self.height_range_m)
            .field("holes_filled", &self.holes_filled)
            .field("vertex_rounding_m", &self.vertex_rounding_m)
            .finish_non_exhaustive()
    }
}

impl Terrain {
    /// Triangulate `dem` (optionally cropped to `bounds`, with one cell of
    /// margin) on `earth` and build its BVH.
    ///
    /// Missing heights are filled from the nearest valid cell
    /// ([`Terrain::holes_filled`] says how many). Each grid cell becomes two
    /// triangles between its four corner samples.
    ///
    /// # Errors
    /// `Parameter` for a malformed grid; `NoData` when the bounds select no
    /// cell, fewer than 2 × 2 cells remain, or every height is missing;
    /// `Limits` over [`MAX_TRIANGLES`] or [`MAX_PATCH_RADIUS_M`].
    pub fn from_dem(
        dem: &DemGrid,
        earth: &EarthModel,
        bounds: Option<LatLonBounds>,
    ) -> Result<Terrain> {
        dem.validate()?;
        let mut grid = match bounds {
            Some(b) => dem.crop(b).ok_or_else(|| {
                Error::no_data(format!(
                    "the DEM grid has no cell inside lat {:.4}…{:.4}°, lon {:.4}…{:.4}°",
                    b.0.to_degrees(),
                    b.1.to_degrees(),
                    b.2.to_degrees(),
                    b.3.to_degrees()
                ))
            })?,
            None => dem.clone(),
        };
        if grid.rows < 2 || grid.cols < 2 {
            return Err(Error::no_data(format!(
                "the DEM patch has {} × {} cells; a mesh needs at least 2 × 2",
                grid.rows, grid.cols
            )));
        }
        let triangles = 2 * (grid.rows - 1) * (grid.cols - 1);
        if triangles > MAX_TRIANGLES {
            return Err(Error::Limits {
                message: format!(
                    "a {} × {} DEM patch gives {triangles} triangles (at most {MAX_TRIANGLES}); crop it or use a coarser DEM",
                    grid.rows, grid.cols
                ),
            });
        }
        let holes_filled = fill_holes(&mut grid)
            .ok_or_else(|| Error::no_data("every height of the DEM patch is missing"))?;
        let (hmin, hmax) = grid
            .heights_m
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &h| {
                (lo.min(h), hi.max(h))
            });

        // Local frame at the patch centre, height 0.
        let lat_c = grid.lat_of_row(0) - 0.5 * (grid.rows - 1) as f64 * grid.dlat_rad;
        let lon_c = grid.lon_of_col(0) + 0.5 * (grid.cols - 1) as f64 * grid.dlon_rad;
        let centre = earth.to_ecef(Geodetic {
            lat_rad: lat_c,
            lon_rad: lon_c,
            height_m: 0.0,
        });
        let enu = Enu::at(lat_c, lon_c);
        let ecef_to_local = DMat3::from_cols(enu.east, enu.north, enu.up).transpose();

        // Vertices in f32, and the worst rounding (f64 → f32) and radius.
        let cols = grid.cols;
        let rows_out: Vec<(Vec<[f32; 3]>, f64, f64)> = (0..grid.rows)
            .into_par_iter()
            .map(|r| {
                let lat = grid.lat_of_row(r);
                let mut row = Vec::with_capacity(cols);
                let (mut err, mut radius) = (0.0f64, 0.0f64);
                for c in 0..cols {
                    let g = Geodetic {
                        lat_rad: lat,
                        lon_rad: grid.lon_of_col(c),
                        height_m: grid.heights_m[r * cols + c] as f64,
                    };
                    let local = ecef_to_local * (earth.to_ecef(g) - centre);
                    let v = [local.x as f32, local.y as f32, local.z as f32];
                    let back = DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64);
                    err = err.max((back - local).length());
                    radius = radius.max(local.length());
                    row.push(v);
                }
                (row, err, radius)
            })
            .collect();
        let vertex_rounding_m = rows_out.iter().map(|r| r.1).fold(0.0, f64::max);
        let radius = rows_out.iter().map(|r| r.2).fold(0.0, f64::max);
        if radius > MAX_PATCH_RADIUS_M {
            return Err(Error::Limits {
                message: format!(
                    "the DEM patch reaches {:.0} km from its centre (at most {:.0} km for an f32 mesh); crop it to the frame's footprint",
                    radius / 1e3,
                    MAX_PATCH_RADIUS_M / 1e3
                ),
            });
        }
        let vert = |r: usize, c: usize| rows_out[r].0[c];

        let mut tris = Vec::with_capacity(triangles);
        let mut max_edge2 = 0.0f64;
        for r in 0..grid.rows - 1 {
            for c in 0..grid.cols - 1 {
                let (nw, ne, sw, se) = (
                    vert(r, c),
                    vert(r, c + 1),
                    vert(r + 1, c),
                    vert(r + 1, c + 1),
                );
                // Both triangles share the diagonal ne–sw, the longest edge.
                tris.push(Tri { v: [nw, sw, ne] });
                tris.push(Tri { v: [ne, sw, se] });
                max_edge2 = max_edge2.max(dist2(ne, sw)).max(dist2(nw, se));
            }
        }
        let max_edge_m = max_edge2.sqrt();
        // Boxes enlarged by BOX_MARGIN_M: the f32 slab test rounds its
        // entry/exit distances, and a ray through a vertex or an edge on a
        // box face could otherwise be rejected by the box while the
        // watertight triangle test would accept it.
        let margin = Vec3A::splat(BOX_MARGIN_M);
        let boxes: Vec<Aabb> = tris
            .iter()
            .map(|t| {
                let b = Aabb::from_points(&t.v.map(Vec3A::from_array));
                Aabb::new(b.min - margin, b.max + margin)
            })
            .collect();
        let bvh = build_cwbvh(
            &boxes,
            BvhBuildParams::medium_build(),
            &mut std::time::Duration::default(),
        );
        drop(boxes);
        let tris: Vec<Tri> = bvh
            .primitive_indices
            .iter()
            .map(|&i| tris[i as usize])
            .collect();

        // A planar triangle lies inside the convex surface through its
        // highest vertex, and dips below its lowest vertex by at most the
        // sagitta L²/8R of its longest edge, R the smallest radius of
        // curvature of the model (b²/a on WGS84, at the equator, meridian).
        let (a, b) = earth.semi_axes_m();
        let r_min = b * b / a + hmin.min(0.0) as f64;
        let sag = max_edge_m * max_edge_m / (8.0 * r_min);
        let margin = 1.0 + 2.0 * vertex_rounding_m;
        let top = Quadric::raised(earth, hmax as f64 + margin);
        let bottom = Quadric::raised(earth, hmin as f64 - 1.1 * sag - margin);

        let lat_lo = grid.lat_of_row(grid.rows - 1);
        let bounds = (
            lat_lo,
            grid.lat0_rad,
            grid.lon0_rad,
            grid.lon_of_col(grid.cols - 1),
        );
        Ok(Terrain {
            earth: *earth,
            centre_ecef_m: centre,
            ecef_to_local,
            bvh,
            tris,
            height_range_m: (hmin, hmax),
            top,
            bottom,
            holes_filled,
            vertex_rounding_m,
            max_edge_m,
            bounds,
        })
    }

    /// The Earth model the terrain was built on.
    pub fn earth(&self) -> &EarthModel {
        &self.earth
    }

    /// Number of triangles of the mesh.
    pub fn triangle_count(&self) -> usize {
        self.tris.len()
    }

    /// Lowest and highest height of the mesh vertices, metres.
    pub fn height_range_m(&self) -> (f32, f32) {
        self.height_range_m
    }

    /// Cells whose height was missing and filled from a neighbour.
    pub fn holes_filled(&self) -> usize {
        self.holes_filled
    }

    /// Worst distance between a vertex and its f32 copy, metres (measured).
    pub fn vertex_rounding_m(&self) -> f64 {
        self.vertex_rounding_m
    }

    /// Longest triangle edge (the cell diagonal), metres.
    pub fn max_edge_m(&self) -> f64 {
        self.max_edge_m
    }

    /// Latitude/longitude span of the mesh vertices (radians; longitudes as
    /// in the DEM, possibly beyond ±π).
    pub fn bounds(&self) -> LatLonBounds {
        self.bounds
    }

    /// First point along the ray from `origin_ecef_m` in direction `dir_ecef`
    /// (any length) on the mesh, or on the surface at height 0 when it misses
    /// the mesh; `None` when it misses both.
    pub fn first_hit(&self, origin_ecef_m: DVec3, dir_ecef: DVec3) -> Option<TerrainHit> {
        let d = dir_ecef.try_normalize()?;
        if let Some(p) = self.trace_mesh(origin_ecef_m, d) {
            return Some(TerrainHit {
                ecef_m: p,
                geodetic: geodetic_of(&self.earth, p),
                on_terrain: true,
            });
        }
        let t = Quadric::raised(&self.earth, 0.0).nearest_positive(origin_ecef_m, d)?;
        let p = origin_ecef_m + t * d;
        let (lat_rad, lon_rad) = self.earth.surface_lat_lon(p);
        Some(TerrainHit {
            ecef_m: p,
            geodetic: Geodetic {
                lat_rad,
                lon_rad,
                height_m: 0.0,
            },
            on_terrain: false,
        })
    }

    /// Height of the mesh (metres above the model's surface) at a latitude/
    /// longitude, found by tracing down the surface normal; `None` outside the
    /// patch. Use it to give a ground point the height that
    /// [`super::ground_to_pixel`] will find the terrain at.
    pub fn height_at(&self, lat_rad: f64, lon_rad: f64) -> Option<f64> {
        let up = self.earth.up(lat_rad, lon_rad);
        let above = self.earth.to_ecef(Geodetic {
            lat_rad,
            lon_rad,
            height_m: self.height_range_m.1 as f64 + 1_000.0,
        });
        let p = self.trace_mesh(above, -up)?;
        Some(geodetic_of(&self.earth, p).height_m)
    }

    /// First hit on the mesh of the ray (unit `d`), ECEF metres.
    fn trace_mesh(&self, o: DVec3, d: DVec3) -> Option<DVec3> {
        // Bracket: from where the ray enters the top surface to where it
        // enters the bottom one (or leaves the top one when it passes
        // above the bottom).
        let (t0, t1) = self.top.roots(o, d)?;
        let t_start = t0.max(0.0);
        let t_end = match self.bottom.roots(o, d) {
            Some((b0, _)) if b0 > t_start => b0.min(t1),
            _ => t1,
        };
        if !(t_end > t_start) {
            return None;
        }
        let start = o + t_start * d;
        let start_local = self.ecef_to_local * (start - self.centre_ecef_m);
        let d_local = self.ecef_to_local * d;
        let len = t_end - t_start;
        let t_max = len as f32 * 1.000_001 + 1.0;
        let tri = self.trace_local(start_local.as_vec3a(), d_local.as_vec3a(), t_max)?;
        // f64 intersection with the plane of the triangle found in f32.
        let v = tri
            .v
            .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        let n = (v[1] - v[0]).cross(v[2] - v[0]);
        let denom = n.dot(d_local);
        if denom == 0.0 {
            return None;
        }
        let t = n.dot(v[0] - start_local) / denom;
        Some(start + t * d)
    }

    /// Nearest triangle hit by the f32 ray from `origin` along the unit
    /// vector `dir` in the local frame, with 0 ≤ t ≤ `t_max_m`.
    ///
    /// Direction components smaller than [`MIN_DIR_COMPONENT`] are raised to
    /// it (keeping their sign): `obvhs` replaces the inverse of a component
    /// below f32 ε by ±1/ε, which makes its box test reject a ray that runs
    /// along a box face; with every component above ε the slab test is the
    /// plain IEEE one. The same direction goes to the triangle test, so the
    /// two stay consistent; the tilt (≤ 3.5e-7 rad, ≤ 3.5 cm over 100 km)
    /// only affects which triangle is found, not the f64 hit point.
    fn trace_local(&self, origin: Vec3A, dir: Vec3A, t_max_m: f32) -> Option<Tri> {
        if !(dir.is_finite() && origin.is_finite()) {
            return None;
        }
        let dir = dir.map(|c| {
            if c.abs() < MIN_DIR_COMPONENT {
                MIN_DIR_COMPONENT.copysign(c)
            } else {
                c
            }
        });
        let wr = WatertightRay::new(origin, dir);
        let ray = Ray::new(origin, dir, 0.0, t_max_m);
        let mut hit = RayHit::none();
        let tris = &self.tris;
        if self.bvh.ray_traverse(ray, &mut hit, |r, id| {
            wr.intersect(&tris[id], r.tmin, r.tmax)
        }) {
            Some(tris[hit.primitive_id as usize])
        } else {
            None
        }
    }

    /// Test hook: a vertex of the f32 mesh in the local frame.
    #[cfg(test)]
    fn local_vertices(&self) -> impl Iterator<Item = Vec3A> + '_ {
        self.tris
            .iter()
            .flat_map(|t| t.v.iter().map(|&p| Vec3A::from_array(p)))
    }
}

#[inline]
fn dist2(p: [f32; 3], q: [f32; 3]) -> f64 {
    let d = DVec3::new(
        (p[0] - q[0]) as f64,
        (p[1] - q[1]) as f64,
        (p[2] - q[2]) as f64,
    );
    d.length_squared()
}

/// Per-ray constants of the watertight test (Woop, Benthin, Wald 2013):
/// the axis kz where the direction is largest, the other two axes in an
/// order that keeps the winding, and the shear that maps the ray onto +z.
struct WatertightRay {
    org: [f32; 3],
    kx: usize,
    ky: usize,
    kz: usize,
    sx: f32,
    sy: f32,
    sz: f32,
}

impl WatertightRay {
    fn new(org: Vec3A, dir: Vec3A) -> Self {
        let a = dir.abs();
        let kz = if a.x >= a.y && a.x >= a.z {
            0
        } else if a.y >= a.z {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        if dir[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        WatertightRay {
            org: org.to_array(),
            kx,
            ky,
            kz,
            sx: dir[kx] / dir[kz],
            sy: dir[ky] / dir[kz],
            sz: 1.0 / dir[kz],
        }
    }

    /// Ray parameter of the hit with `tri` in [t_min, t_max], or +∞.
    #[inline(always)]
    fn intersect(&self, tri: &Tri, t_min: f32, t_max: f32) -> f32 {
        let o = self.org;
        let (kx, ky, kz) = (self.kx, self.ky, self.kz);
        let rel = |p: &[f32; 3]| [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
        let (a, b, c) = (rel(&tri.v[0]), rel(&tri.v[1]), rel(&tri.v[2]));
        // Shear and scale: the ray becomes the +z axis through the origin.
        let ax = a[kx] - self.sx * a[kz];
        let ay = a[ky] - self.sy * a[kz];
        let bx = b[kx] - self.sx * b[kz];
        let by = b[ky] - self.sy * b[kz];
        let cx = c[kx] - self.sx * c[kz];
        let cy = c[ky] - self.sy * c[kz];
        // Edge functions; a shared edge gives exactly opposite values in the
        // two triangles (same products, operands swapped).
        let mut u = cx * by - cy * bx;
        let mut v = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        if u == 0.0 || v == 0.0 || w == 0.0 {
            // Products of f32 are exact in f64: the sign is then exact too.
            let e = |px: f32, py: f32, qx: f32, qy: f32| {
                (px as f64 * qy as f64 - py as f64 * qx as f64) as f32
            };
            u = e(cx, cy, bx, by);
            v = e(ax, ay, cx, cy);
            w = e(bx, by, ax, ay);
        }
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return f32::INFINITY;
        }
        let det = u + v + w;
        if det == 0.0 {
            return f32::INFINITY;
        }
        let az = self.sz * a[kz];
        let bz = self.sz * b[kz];
        let cz = self.sz * c[kz];
        let t = (u * az + v * bz + w * cz) / det;
        if t >= t_min && t <= t_max {
            t
        } else {
            f32::INFINITY
        }
    }
}

/// Geodetic coordinates of a point near the surface (terrain hits).
///
/// WGS84: the same Bowring iteration as [`EarthModel::to_geodetic`] (two
/// refinements), written with sines and cosines obtained from vectors
/// instead of trigonometric calls: it is exact to rounding with respect to
/// that function and about three times cheaper.
#[inline]
fn geodetic_of(earth: &EarthModel, p: DVec3) -> Geodetic {
    match *earth {
        EarthModel::Sphere { radius_m } => {
            let (lat_rad, lon_rad) = earth.surface_lat_lon(p);
            Geodetic {
                lat_rad,
                lon_rad,
                height_m: p.length() - radius_m,
            }
        }
        EarthModel::Wgs84 => {
            let rho = (p.x * p.x + p.y * p.y).sqrt();
            if rho < 1.0 {
                return earth.to_geodetic(p);
            }
            let (a, b, f) = (WGS84_A_M, WGS84_B_M, WGS84_F);
            let e2 = f * (2.0 - f);
            let ep2 = (a * a - b * b) / (b * b);
            // (sin, cos) of the angle of the vector (x, y): atan2(y, x).
            let unit = |y: f64, x: f64| {
                let n = (x * x + y * y).sqrt();
                (y / n, x / n)
            };
            let (mut sb, mut cb) = unit(a * p.z, b * rho);
            let (mut num, mut den) = (0.0, 1.0);
            for _ in 0..2 {
                num = p.z + ep2 * b * sb * sb * sb;
                den = rho - e2 * a * cb * cb * cb;
                let (sp, cp) = unit(num, den);
                (sb, cb) = unit((1.0 - f) * sp, cp);
            }
            let (sp, cp) = unit(num, den);
            let n = a / (1.0 - e2 * sp * sp).sqrt();
            let height_m = if cp.abs() > 0.1 {
                rho / cp - n
            } else {
                p.z / sp - n * (1.0 - e2)
            };
            Geodetic {
                lat_rad: num.atan2(den),
                lon_rad: p.y.atan2(p.x),
                height_m,
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A grid over `bounds` at `step_rad` with heights from `f(lat, lon)`.
    pub(crate) fn synthetic_dem(
        bounds: LatLonBounds,
        step_rad: f64,
        f: impl Fn(f64, f64) -> f32,
    ) -> DemGrid {
        let (lat_min, lat_max, lon_min, lon_max) = bounds;
        // Enough samples to cover the bounds (the 1e-9 absorbs the rounding
        // of spans that are whole multiples of the step).
        let rows = ((lat_max - lat_min) / step_rad - 1e-9).ceil() as usize + 1;
        let cols = ((lon_max - lon_min) / step_rad - 1e-9).ceil() as usize + 1;
        let mut heights_m = Vec::with_capacity(rows * cols);
        for r in 0..rows {
            for c in 0..cols {
                heights_m.push(f(
                    lat_max - r as f64 * step_rad,
                    lon_min + c as f64 * step_rad,
                ));
            }
        }
        DemGrid {
            lat0_rad: lat_max,
            lon0_rad: lon_min,
            dlat_rad: step_rad,
            dlon_rad: step_rad,
            rows,
            cols,
            heights_m,
            nodata: None,
        }
    }

    fn deg_bounds(lat0: f64, lat1: f64, lon0: f64, lon1: f64) -> LatLonBounds {
        (
            lat0.to_radians(),
            lat1.to_radians(),
            lon0.to_radians(),
            lon1.to_radians(),
        )
    }

    /// Deterministic pseudo-random numbers in [0, 1) (a 64-bit LCG).
    pub(crate) struct Lcg(pub u64);
    impl Lcg {
        pub fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn trig_free_geodetic_matches_the_earth_module() {
        let earth = EarthModel::Wgs84;
        for &lat in &[-89.5, -60.0, -5.0, 0.0, 19.4, 45.0, 46.5, 80.0, 89.9] {
            for &lon in &[-179.0, -99.1, 0.0, 8.0, 150.0] {
                for &h in &[-430.0, 0.0, 600.0, 4_810.0, 8_848.0] {
                    let g = Geodetic::from_degrees(lat, lon, h);
                    let p = earth.to_ecef(g);
                    let fast = geodetic_of(&earth, p);
                    let slow = earth.to_geodetic(p);
                    assert!(
                        (fast.lat_rad - slow.lat_rad).abs() < 1e-13,
                        "{lat} {lon} {h}"
                    );
                    assert!((fast.lon_rad - slow.lon_rad).abs() < 1e-15);
                    assert!((fast.height_m - slow.height_m).abs() < 1e-6);
                    assert!((fast.height_m - h).abs() < 1e-3);
                }
            }
        }
    }

    #[test]
    fn holes_are_filled_from_the_nearest_cell_and_counted() {
        let mut dem = synthetic_dem(
            deg_bounds(45.0, 45.3, 7.0, 7.3),
            0.1f64.to_radians(),
            |_, _| 100.0,
        );
        assert_eq!((dem.rows, dem.cols), (4, 4));
        dem.heights_m[0] = -32768.0;
        dem.heights_m[5] = f32::NAN;
        dem.heights_m[15] = 900.0;
        dem.heights_m[14] = -32768.0;
        dem.nodata = Some(-32768.0);
        let t = Terrain::from_dem(&dem, &EarthModel::Wgs84, None).unwrap();
        assert_eq!(t.holes_filled(), 3);
        assert_eq!(t.height_range_m(), (100.0, 900.0));
        let mut all_missing = dem.clone();
        all_missing.heights_m.iter_mut().for_each(|h| *h = -32768.0);
        assert!(matches!(
            Terrain::from_dem(&all_missing, &EarthModel::Wgs84, None),
            Err(Error::NoData { .. })
        ));
    }

    #[test]
    fn malformed_grids_are_rejected() {
        let dem = synthetic_dem(
            deg_bounds(45.0, 45.3, 7.0, 7.3),
            0.1f64.to_radians(),
            |_, _| 0.0,
        );
        let bad = DemGrid {
            rows: 5,
            ..dem.clone()
        };
        assert!(matches!(
            Terrain::from_dem(&bad, &EarthModel::Wgs84, None),
            Err(Error::Parameter { .. })
        ));
        let bad = DemGrid {
            dlat_rad: -0.01,
            ..dem.clone()
        };
        assert!(matches!(
            Terrain::from_dem(&bad, &EarthModel::Wgs84, None),
            Err(Error::Parameter { .. })
        ));
        let far = deg_bounds(-10.0, -9.0, 100.0, 101.0);
        assert!(matches!(
            Terrain::from_dem(&dem, &EarthModel::Wgs84, Some(far)),
            Err(Error::NoData { .. })
        ));
    }

    #[test]
    fn crop_keeps_one_cell_of_margin_and_handles_wrapped_longitudes() {
        // Grid with longitudes 170°…190° (unwrapped).
        let dem = synthetic_dem(
            deg_bounds(-1.0, 1.0, 170.0, 190.0),
            1f64.to_radians(),
            |_, lon| lon.to_degrees() as f32,
        );
        // Bounds given in wrapped form: −178°…−175° (= 182°…185°).
        // Centres inside: 183°, 184°; within one spacing outside: 182°, 185°.
        let sub = dem.crop(deg_bounds(-0.5, 0.5, -177.8, -175.2)).unwrap();
        assert_eq!(sub.heights_m[0], 182.0);
        assert_eq!(sub.heights_m[sub.cols - 1], 185.0);
        assert_eq!(sub.rows, 3, "rows at 1°, 0°, −1° (0.5° bounds plus margin)");
    }

    #[test]
    fn vertex_rounding_is_centimetric_for_a_1000_km_patch() {
        // ~1 100 km × 780 km at 0.05°.
        let dem = synthetic_dem(
            deg_bounds(40.0, 47.0, 3.0, 13.0),
            0.05f64.to_radians(),
            |lat, lon| (2000.0 * (lat * 40.0).sin() * (lon * 30.0).cos()) as f32,
        );
        let t = Terrain::from_dem(&dem, &EarthModel::Wgs84, None).unwrap();
        eprintln!(
            "vertex rounding {:.4} m over {} triangles",
            t.vertex_rounding_m(),
            t.triangle_count()
        );
        assert!(t.vertex_rounding_m() < 0.04, "{}", t.vertex_rounding_m());
        assert!(t.vertex_rounding_m() > 0.0, "f32 does round");
    }

    /// Cast rays that must meet the mesh and count those that do not.
    ///
    /// A ray that goes from above the height field to below it must cross
    /// it, whatever the relief: vertical rays through vertices and edge
    /// midpoints (exact f32 points, where a ray could slip between two
    /// triangles), and a dense grid of rays from four camera positions to
    /// points under the lowest vertex. When every slope is gentler than the
    /// cameras' elevation (≥ 30°), a ray aimed at a mesh point also meets
    /// the mesh at that point: `aim_at_mesh_points` adds those.
    fn watertight_case(heights: impl Fn(f64, f64) -> f32, aim_at_mesh_points: bool, label: &str) {
        let dem = synthetic_dem(
            deg_bounds(45.0, 45.5, 7.0, 7.5),
            0.01f64.to_radians(),
            heights,
        );
        let t = Terrain::from_dem(&dem, &EarthModel::Wgs84, None).unwrap();
        let (mut lo, mut hi) = (Vec3A::splat(f32::MAX), Vec3A::splat(f32::MIN));
        for v in t.local_vertices() {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        // 3 % inside the bounding box: the patch is a slightly curved
        // trapezoid in the local frame (meridians converge).
        let interior = |p: Vec3A| {
            let m = (hi - lo) * 0.03;
            p.x > lo.x + m.x && p.x < hi.x - m.x && p.y > lo.y + m.y && p.y < hi.y - m.y
        };
        let mut targets: Vec<Vec3A> = Vec::new();
        for tri in t.tris.iter().step_by(5) {
            let p = tri.v.map(Vec3A::from_array);
            targets.extend_from_slice(&p);
            targets.push((p[0] + p[1]) * 0.5);
            targets.push((p[1] + p[2]) * 0.5);
            targets.push((p[2] + p[0]) * 0.5);
        }
        targets.retain(|p| interior(*p));
        // Elevations 87°, 68°, 34° and 37°, from four azimuths.
        let origins = [
            Vec3A::new(0.0, 0.0, 420_000.0),
            Vec3A::new(150_000.0, -80_000.0, 420_000.0),
            Vec3A::new(-300_000.0, 10_000.0, 200_000.0),
            Vec3A::new(5_000.0, 200_000.0, 150_000.0),
        ];
        let (mut rays, mut leaks) = (0usize, 0usize);
        // Must the segment o → o + dir·len meet the mesh?
        let mut check = |o: Vec3A, target: Vec3A, slack_m: f32| {
            let d = target - o;
            let len = d.length();
            rays += 1;
            if t.trace_local(o, d / len, len + slack_m).is_none() {
                leaks += 1;
            }
        };
        for p in &targets {
            // Vertical (axis-aligned direction) from 10 km down to 1 m below.
            check(
                Vec3A::new(p.x, p.y, 10_000.0),
                *p - Vec3A::new(0.0, 0.0, 1.0),
                0.0,
            );
            if aim_at_mesh_points {
                for o in origins {
                    check(o, *p, 1.0);
                }
            }
        }
        let n = 400;
        for i in 0..n {
            for j in 0..n {
                let x = lo.x + (hi.x - lo.x) * (0.25 + 0.5 * i as f32 / (n - 1) as f32);
                let y = lo.y + (hi.y - lo.y) * (0.25 + 0.5 * j as f32 / (n - 1) as f32);
                check(
                    origins[(i + j) % origins.len()],
                    Vec3A::new(x, y, lo.z - 10.0),
                    0.0,
                );
            }
        }
        eprintln!("{label}: {leaks} of {rays} rays leaked");
        assert_eq!(
            leaks, 0,
            "{label}: {leaks} of {rays} rays leaked through the mesh"
        );
    }

    /// Deterministic noise in [0, 1) from a position.
    fn noise(lat: f64, lon: f64) -> f64 {
        Lcg(((lat * 1e7) as i64 as u64) ^ ((lon * 1e7) as i64 as u64).rotate_left(29)).next()
    }

    #[test]
    fn mesh_is_watertight_on_rough_terrain() {
        // 0…3 000 m noise on 1.1 km cells: slopes up to 70°, silhouettes.
        watertight_case(|lat, lon| (noise(lat, lon) * 3000.0) as f32, false, "steep");
        // 0…300 m: slopes under 15°, so aimed rays are valid too.
        watertight_case(|lat, lon| (noise(lat, lon) * 300.0) as f32, true, "gentle");
    }

    #[test]
    fn mesh_is_watertight_on_a_flat_plateau() {
        watertight_case(|_, _| 600.0, true, "flat");
    }

    #[test]
    fn rays_through_the_patch_hit_the_mesh_and_others_fall_back() {
        let earth = EarthModel::Wgs84;
        let dem = synthetic_dem(
            deg_bounds(45.0, 46.0, 7.0, 8.0),
            0.01f64.to_radians(),
            |_, _| 1_500.0,
        );
        let t = Terrain::from_dem(&dem, &earth, None).unwrap();
        let cam = earth.to_ecef(Geodetic::from_degrees(45.5, 7.5, 420_000.0));
        let target = earth.to_ecef(Geodetic::from_degrees(45.4, 7.6, 0.0));
        let hit = t.first_hit(cam, target - cam).unwrap();
        assert!(hit.on_terrain);
        assert!(
            (hit.geodetic.height_m - 1_500.0).abs() < 0.1,
            "{}",
            hit.geodetic.height_m
        );
        let outside = earth.to_ecef(Geodetic::from_degrees(44.0, 7.5, 0.0));
        let hit = t.first_hit(cam, outside - cam).unwrap();
        assert!(!hit.on_terrain);
        assert!((hit.ecef_m - outside).length() < 1e-3);
        assert!(t.first_hit(cam, cam).is_none(), "pointing away");
        let h = t
            .height_at(45.5f64.to_radians(), 7.5f64.to_radians())
            .unwrap();
        assert!((h - 1_500.0).abs() < 0.1);
        assert!(t.height_at(0.0, 0.0).is_none());
    }
}
