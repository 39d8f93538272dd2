//! GCPs and per-pixel geolocation from a physical camera model (a
//! [`Camera`] fitted to the matches) instead of a grid mapped through a
//! fitted image transform.
//!
//! Why: a thin-plate spline through a few hundred GCPs cannot follow the
//! strongly non-linear far field of an oblique frame (ground resolution
//! changes by an order of magnitude towards the limb); measured on oblique
//! synthetic frames with perfect GCPs, 150 random GCPs leave hundreds of
//! metres median and kilometres at p95. A camera model gives the ground
//! position of *any* pixel, so the GCPs can be made dense (≥ 1,000) and
//! spread to the edge of the usable far field, and the whole mapping can be
//! handed to GDAL as geolocation arrays (`gdalwarp -geoloc`).
//!
//! [`dense_gcps`] samples, for a photo of `W × H` pixels:
//! - a regular grid of about [`DenseOptions::grid_points`] pixel positions
//!   (cell centres), plus a ring on the image border at the same spacing;
//! - the **edge of the usable area**: between every pair of neighbouring
//!   grid samples of which one is usable and the other not (its ray misses
//!   the Earth, or the viewing angle is too large), the boundary is found by
//!   bisection along that segment and a point is put just inside it, so the
//!   spline is pinned down to the far-field limit instead of extrapolating.
//!
//! A sample is **kept** when (a) its ray hits the Earth with a viewing
//! angle — the angle at the ground point between the local vertical
//! (ellipsoid normal) and the direction to the camera — below
//! [`DenseOptions::max_view_angle_rad`].
//!
//! A kept sample is **enabled** when (b) the matches support the model
//! there. The rule: take the inlier matches (photo position and the model's
//! residual at it, pixels) within [`DenseOptions::support_radius_frac`] ×
//! the image diagonal of the sample — the support of the matches dilated by
//! that radius; the sample is enabled when there are at least
//! [`DenseOptions::min_support_matches`] of them and their **median**
//! residual (the local residual) is at most
//! [`DenseOptions::max_local_residual_px`]. The median makes one bad match
//! harmless; the radius keeps the model from being trusted far from any
//! evidence (in practice: dark sea, cloud, or the far field past the last
//! matched city) — unless [`DenseOptions::extrapolate`] is set, which
//! enables samples without nearby matches (but never those whose nearby
//! matches contradict the model). Disabled samples are returned too (with `enabled =
//! false`), so a `.points` file can list them with `enable` 0.
//!
//! [`geolocation_arrays`] samples the lon/lat of every `step`-th pixel
//! position and [`write_geolocation`] writes them as a 2-band GeoTIFF plus
//! a VRT over the photo with the `GEOLOCATION` metadata domain.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::camera::Camera;
use crate::earth::{EarthModel, Geodetic};
use crate::raycast::{Terrain, pixel_to_ground};
use crate::warp::Gcp;
use crate::{Error, Result};

/// How to sample dense GCPs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DenseOptions {
    /// Approximate number of regular grid samples over the frame (before
    /// the border ring and the usable-area edge are added).
    pub grid_points: usize,
    /// Largest viewing angle from the vertical at the ground point, radians.
    pub max_view_angle_rad: f64,
    /// Radius of the match support, as a fraction of the image diagonal.
    pub support_radius_frac: f64,
    /// Fewest matches within the radius.
    pub min_support_matches: usize,
    /// Largest median residual of those matches, photo pixels.
    pub max_local_residual_px: f64,
    /// Add the points along the edge of the usable area.
    pub edge_points: bool,
    /// Refine the grid where the viewing angle exceeds this, radians: each
    /// grid cell with a corner beyond it and all four corners usable gets
    /// its centre and edge midpoints too (twice the density along each
    /// axis in the far field, where the spline needs it most). At or above
    /// `max_view_angle_rad`: no refinement.
    pub far_field_refine_above_rad: f64,
    /// Also enable samples with fewer than `min_support_matches` matches
    /// nearby (dark sea, cloud): the camera is a rigid model of a handful of
    /// parameters fitted to the whole frame's matches, and its prediction
    /// there is far better than the spline's extrapolation from the GCPs
    /// around. Samples where nearby matches contradict the model (median
    /// residual over the limit) stay disabled either way.
    pub extrapolate: bool,
}

impl Default for DenseOptions {
    fn default() -> Self {
        DenseOptions {
            grid_points: 1200,
            max_view_angle_rad: 75f64.to_radians(),
            support_radius_frac: 0.08,
            min_support_matches: 3,
            max_local_residual_px: 2.0,
            edge_points: true,
            far_field_refine_above_rad: 60f64.to_radians(),
            extrapolate: false,
        }
    }
}

/// An inlier match as the support rule sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SupportMatch {
    /// Photo position, pixels (crate convention).
    pub photo_xy: (f64, f64),
    /// The fitted model's residual at this match, photo pixels.
    pub residual_px: f64,
}

/// Where a dense sample comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleKind {
    Grid,
    /// Centre or edge midpoint of a far-field grid cell.
    FarField,
    Border,
    /// Just inside the edge of the usable area (limb / viewing-angle limit).
    UsableEdge,
}

/// One dense GCP.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DenseGcp {
    pub gcp: Gcp,
    pub kind: SampleKind,
    /// Viewing angle from the vertical at the ground point, radians.
    pub view_angle_rad: f64,
    /// Matches within the support radius.
    pub support_matches: usize,
    /// Their median residual, pixels (NaN without matches).
    pub local_residual_px: f64,
    /// Rule (b) of the module docs holds.
    pub enabled: bool,
}

/// The dense GCPs of a frame and what happened to the samples.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseGcps {
    /// Every sample that passed rule (a), enabled or not.
    pub points: Vec<DenseGcp>,
    /// Samples tried (grid, border ring and edge points).
    pub sampled: usize,
    /// Rays that missed the Earth.
    pub missed_earth: usize,
    /// Rays that hit with a viewing angle over the limit.
    pub too_oblique: usize,
}

impl DenseGcps {
    /// The enabled GCPs, ready for a warp.
    pub fn enabled(&self) -> Vec<Gcp> {
        self.points
            .iter()
            .filter(|p| p.enabled)
            .map(|p| p.gcp)
            .collect()
    }
}

/// The ground point and viewing angle (radians) at a photo position.
fn ground_and_angle(
    camera: &Camera,
    earth: &EarthModel,
    terrain: Option<&Terrain>,
    px: f64,
    py: f64,
) -> Option<(Geodetic, f64)> {
    let g = pixel_to_ground(camera, earth, terrain, px, py)?;
    let d = camera.ray_dir_ecef(px, py);
    let up = earth.up(g.lat_rad, g.lon_rad);
    let angle = (-d.dot(up)).clamp(-1.0, 1.0).acos();
    Some((g, angle))
}

/// Viewing angle (radians) at a photo position, or `None` when the ray
/// misses the Earth.
pub fn view_angle_rad(
    camera: &Camera,
    earth: &EarthModel,
    terrain: Option<&Terrain>,
    px: f64,
    py: f64,
) -> Option<f64> {
    ground_and_angle(camera, earth, terrain, px, py).map(|(_, a)| a)
}

/// Outcome of one sample under rule (a).
#[derive(Clone, Copy, Debug)]
enum Sample {
    Usable(Geodetic, f64),
    Missed,
    TooOblique,
}

fn sample(
    camera: &Camera,
    earth: &EarthModel,
    terrain: Option<&Terrain>,
    max_angle: f64,
    p: (f64, f64),
) -> Sample {
    match ground_and_angle(camera, earth, terrain, p.0, p.1) {
        None => Sample::Missed,
        Some((_, a)) if a >= max_angle => Sample::TooOblique,
        Some((g, a)) => Sample::Usable(g, a),
    }
}

/// Matches bucketed on a square grid of cell = support radius.
struct MatchIndex<'a> {
    matches: &'a [SupportMatch],
    cell: f64,
    cols: usize,
    rows: usize,
    buckets: Vec<Vec<u32>>,
}

impl<'a> MatchIndex<'a> {
    fn new(matches: &'a [SupportMatch], w: f64, h: f64, cell: f64) -> Self {
        let cols = ((w / cell).ceil() as usize).max(1);
        let rows = ((h / cell).ceil() as usize).max(1);
        let mut buckets = vec![Vec::new(); cols * rows];
        for (i, m) in matches.iter().enumerate() {
            let (x, y) = m.photo_xy;
            if !(x.is_finite() && y.is_finite() && m.residual_px.is_finite()) {
                continue;
            }
            let c = ((x / cell).floor().max(0.0) as usize).min(cols - 1);
            let r = ((y / cell).floor().max(0.0) as usize).min(rows - 1);
            buckets[r * cols + c].push(i as u32);
        }
        MatchIndex {
            matches,
            cell,
            cols,
            rows,
            buckets,
        }
    }

    /// Count and median residual of the matches within `cell` of (x, y).
    fn support(&self, x: f64, y: f64) -> (usize, f64) {
        let r2 = self.cell * self.cell;
        let c = (x / self.cell).floor() as i64;
        let r = (y / self.cell).floor() as i64;
        let mut res = Vec::new();
        for rr in (r - 1)..=(r + 1) {
            for cc in (c - 1)..=(c + 1) {
                if rr < 0 || cc < 0 || rr as usize >= self.rows || cc as usize >= self.cols {
                    continue;
                }
                for &i in &self.buckets[rr as usize * self.cols + cc as usize] {
                    let m = &self.matches[i as usize];
                    let (dx, dy) = (m.photo_xy.0 - x, m.photo_xy.1 - y);
                    if dx * dx + dy * dy <= r2 {
                        res.push(m.residual_px);
                    }
                }
            }
        }
        if res.is_empty() {
            return (0, f64::NAN);
        }
        res.sort_by(f64::total_cmp);
        let n = res.len();
        let median = if n % 2 == 1 {
            res[n / 2]
        } else {
            0.5 * (res[n / 2 - 1] + res[n / 2])
        };
        (n, median)
    }
}

fn validate(opts: &DenseOptions) -> Result<()> {
    if opts.grid_points < 4 || opts.grid_points > 1_000_000 {
        return Err(Error::param(
            "grid_points",
            format!("{} is outside 4..=1000000", opts.grid_points),
        ));
    }
    let a = opts.max_view_angle_rad;
    if !(a.is_finite() && a > 0.0 && a <= std::f64::consts::FRAC_PI_2) {
        return Err(Error::param(
            "max_view_angle_rad",
            format!("{a} is outside (0, π/2]"),
        ));
    }
    if !(opts.support_radius_frac.is_finite() && opts.support_radius_frac > 0.0) {
        return Err(Error::param(
            "support_radius_frac",
            format!("{} is not > 0", opts.support_radius_frac),
        ));
    }
    if !(opts.max_local_residual_px.is_finite() && opts.max_local_residual_px >= 0.0) {
        return Err(Error::param(
            "max_local_residual_px",
            format!("{} is not ≥ 0", opts.max_local_residual_px),
        ));
    }
    Ok(())
}

/// Dense GCPs of `camera`'s photo (see the module docs for the sampling
/// and the two rules). `matches`: the inlier matches the camera was fitted
/// to, with the fitted model's residual at each, photo pixels.
pub fn dense_gcps(
    camera: &Camera,
    earth: &EarthModel,
    terrain: Option<&Terrain>,
    matches: &[SupportMatch],
    opts: &DenseOptions,
) -> Result<DenseGcps> {
    validate(opts)?;
    camera.intrinsics.validate()?;
    let (w, h) = (
        f64::from(camera.intrinsics.width_px),
        f64::from(camera.intrinsics.height_px),
    );
    let cols = ((opts.grid_points as f64 * w / h).sqrt().round() as usize).max(2);
    let rows = ((opts.grid_points as f64 / cols as f64).round() as usize).max(2);
    let (dx, dy) = (w / cols as f64, h / rows as f64);
    let max_a = opts.max_view_angle_rad;

    // The regular grid (cell centres), row-major, for the neighbour pairs.
    let grid_pos: Vec<(f64, f64)> = (0..rows)
        .flat_map(|j| (0..cols).map(move |i| ((i as f64 + 0.5) * dx, (j as f64 + 0.5) * dy)))
        .collect();
    let grid: Vec<Sample> = grid_pos
        .par_iter()
        .map(|&p| sample(camera, earth, terrain, max_a, p))
        .collect();
    let mut positions: Vec<((f64, f64), SampleKind)> = Vec::new();
    let mut samples: Vec<Sample> = Vec::new();
    positions.extend(grid_pos.iter().map(|&p| (p, SampleKind::Grid)));
    samples.extend(grid.iter().copied());

    // Far-field refinement: the centre and the four edge midpoints of each
    // cell with a corner beyond the threshold (all four corners usable), on
    // the half-spacing lattice (integer keys, so shared midpoints are
    // added once).
    let steep =
        |s: &Sample| matches!(*s, Sample::Usable(_, a) if a > opts.far_field_refine_above_rad);
    let usable = |s: &Sample| matches!(s, Sample::Usable(..));
    let mut half = std::collections::BTreeSet::new();
    if opts.far_field_refine_above_rad < max_a {
        for j in 0..rows - 1 {
            for i in 0..cols - 1 {
                let c = [
                    j * cols + i,
                    j * cols + i + 1,
                    (j + 1) * cols + i,
                    (j + 1) * cols + i + 1,
                ];
                if !c.iter().all(|&k| usable(&grid[k])) || !c.iter().any(|&k| steep(&grid[k])) {
                    continue;
                }
                let (a, b) = (2 * i, 2 * j);
                for key in [
                    (a + 1, b + 1),
                    (a + 1, b),
                    (a + 1, b + 2),
                    (a, b + 1),
                    (a + 2, b + 1),
                ] {
                    half.insert(key);
                }
            }
        }
    }
    let far: Vec<(f64, f64)> = half
        .iter()
        .map(|&(a, b)| ((a as f64 * 0.5 + 0.5) * dx, (b as f64 * 0.5 + 0.5) * dy))
        .collect();
    samples.extend(
        far.par_iter()
            .map(|&p| sample(camera, earth, terrain, max_a, p))
            .collect::<Vec<_>>(),
    );
    positions.extend(far.iter().map(|&p| (p, SampleKind::FarField)));

    // The border ring at the grid spacing (corners included once).
    let mut ring = Vec::new();
    for i in 0..=cols {
        let x = w * i as f64 / cols as f64;
        ring.push((x, 0.0));
        ring.push((x, h));
    }
    for j in 1..rows {
        let y = h * j as f64 / rows as f64;
        ring.push((0.0, y));
        ring.push((w, y));
    }
    samples.extend(
        ring.par_iter()
            .map(|&p| sample(camera, earth, terrain, max_a, p))
            .collect::<Vec<_>>(),
    );
    positions.extend(ring.iter().map(|&p| (p, SampleKind::Border)));

    // Edge of the usable area between neighbouring grid samples.
    if opts.edge_points {
        let mut pairs = Vec::new();
        for j in 0..rows {
            for i in 0..cols {
                let k = j * cols + i;
                for n in [
                    (i + 1 < cols).then(|| k + 1),
                    (j + 1 < rows).then(|| k + cols),
                ]
                .into_iter()
                .flatten()
                {
                    if usable(&grid[k]) != usable(&grid[n]) {
                        let (a, b) = if usable(&grid[k]) { (k, n) } else { (n, k) };
                        pairs.push((grid_pos[a], grid_pos[b]));
                    }
                }
            }
        }
        let edge: Vec<((f64, f64), Sample)> = pairs
            .par_iter()
            .map(|&(good, bad)| {
                // Bisection to 1/256 of the spacing; keep the usable end.
                let (mut g, mut b) = (good, bad);
                let mut s_g = sample(camera, earth, terrain, max_a, g);
                for _ in 0..8 {
                    let m = (0.5 * (g.0 + b.0), 0.5 * (g.1 + b.1));
                    match sample(camera, earth, terrain, max_a, m) {
                        s @ Sample::Usable(..) => {
                            g = m;
                            s_g = s;
                        }
                        _ => b = m,
                    }
                }
                (g, s_g)
            })
            .collect();
        for (p, s) in edge {
            positions.push((p, SampleKind::UsableEdge));
            samples.push(s);
        }
    }

    let diag = w.hypot(h);
    let index = MatchIndex::new(matches, w, h, opts.support_radius_frac * diag);
    let (mut missed_earth, mut too_oblique) = (0, 0);
    let mut points = Vec::new();
    for (&((px, py), kind), s) in positions.iter().zip(&samples) {
        match *s {
            Sample::Missed => missed_earth += 1,
            Sample::TooOblique => too_oblique += 1,
            Sample::Usable(g, angle) => {
                let (n, med) = index.support(px, py);
                let supported = n >= opts.min_support_matches.max(1);
                let enabled = if supported {
                    med <= opts.max_local_residual_px
                } else {
                    opts.extrapolate
                };
                points.push(DenseGcp {
                    gcp: Gcp {
                        pixel: px,
                        line: py,
                        lon_deg: g.lon_deg(),
                        lat_deg: g.lat_deg(),
                    },
                    kind,
                    view_angle_rad: angle,
                    support_matches: n,
                    local_residual_px: med,
                    enabled,
                });
            }
        }
    }
    Ok(DenseGcps {
        points,
        sampled: positions.len(),
        missed_earth,
        too_oblique,
    })
}

/// Per-pixel geolocation of a photo, sampled every `step_px` pixels:
/// sample `(i, j)` is the lon/lat (degrees, NaN = no usable ground) of the
/// continuous photo position `(i·step, j·step)` (GDAL's `TOP_LEFT_CORNER`
/// convention with zero offsets); the samples cover `[0, W] × [0, H]`.
#[derive(Clone, Debug, PartialEq)]
pub struct GeolocArrays {
    pub photo_width: u32,
    pub photo_height: u32,
    pub step_px: u32,
    /// Samples per row and rows.
    pub width: usize,
    pub height: usize,
    pub lon_deg: Vec<f64>,
    pub lat_deg: Vec<f64>,
}

/// The geolocation arrays of `camera`'s photo every `step_px` pixels;
/// positions whose ray misses the Earth or whose viewing angle is at least
/// `max_view_angle_rad` are NaN (the far field past it is too stretched
/// for GDAL's interpolation between samples to be meaningful).
pub fn geolocation_arrays(
    camera: &Camera,
    earth: &EarthModel,
    terrain: Option<&Terrain>,
    step_px: u32,
    max_view_angle_rad: f64,
) -> Result<GeolocArrays> {
    camera.intrinsics.validate()?;
    if step_px == 0 {
        return Err(Error::param("geolocation step", "must be ≥ 1 pixel"));
    }
    let (pw, ph) = (camera.intrinsics.width_px, camera.intrinsics.height_px);
    let width = pw.div_ceil(step_px) as usize + 1;
    let height = ph.div_ceil(step_px) as usize + 1;
    let step = f64::from(step_px);
    let rows: Vec<(Vec<f64>, Vec<f64>)> = (0..height)
        .into_par_iter()
        .map(|j| {
            let y = j as f64 * step;
            (0..width)
                .map(
                    |i| match ground_and_angle(camera, earth, terrain, i as f64 * step, y) {
                        Some((g, a)) if a < max_view_angle_rad => (g.lon_deg(), g.lat_deg()),
                        _ => (f64::NAN, f64::NAN),
                    },
                )
                .unzip()
        })
        .collect();
    let mut lon_deg = Vec::with_capacity(width * height);
    let mut lat_deg = Vec::with_capacity(width * height);
    for (lo, la) in rows {
        lon_deg.extend(lo);
        lat_deg.extend(la);
    }
    Ok(GeolocArrays {
        photo_width: pw,
        photo_height: ph,
        step_px,
        width,
        height,
        lon_deg,
        lat_deg,
    })
}

/// Paths of `<id>_geoloc.tif` (the arrays) and `<id>_geoloc.vrt` (the photo
/// with the GEOLOCATION metadata) in `dir`.
pub fn geolocation_paths(dir: &Path, id: &str) -> (PathBuf, PathBuf) {
    (
        dir.join(format!("{id}_geoloc.tif")),
        dir.join(format!("{id}_geoloc.vrt")),
    )
}

/// Writes the arrays and the VRT over `photo_path` (which must have the
/// size the arrays were made for) into `dir`, so that
/// `gdalwarp -geoloc <id>_geoloc.vrt out.tif` rectifies the photo. Returns
/// `(arrays, vrt)` paths. The VRT names the arrays by absolute path (GDAL
/// resolves them against the current directory).
pub fn write_geolocation(
    dir: &Path,
    id: &str,
    photo_path: &Path,
    arrays: &GeolocArrays,
) -> Result<(PathBuf, PathBuf)> {
    let (tif, vrt) = geolocation_paths(dir, id);
    let step = f64::from(arrays.step_px);
    crate::io::write_geolocation(
        &tif,
        &vrt,
        photo_path,
        Some((arrays.photo_width, arrays.photo_height)),
        arrays.width,
        arrays.height,
        &arrays.lon_deg,
        &arrays.lat_deg,
        crate::io::GeolocLayout {
            pixel_offset: 0.0,
            line_offset: 0.0,
            pixel_step: step,
            line_step: step,
        },
    )?;
    Ok((tif, vrt))
}

#[cfg(test)]
mod tests;
