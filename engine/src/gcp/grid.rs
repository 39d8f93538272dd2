//! The fixed grid of photo pixels that becomes the frame's GCPs (DESIGN §3):
//! each grid pixel is mapped through the fitted [`PixelModel`] into the
//! render and ray-cast onto the Earth with the render's camera. A GCP's
//! track id is its (column, row) in the grid, so the same id names the same
//! photo pixel in every frame of a timelapse.
//!
//! **Support rule.** The polynomial is only trusted where matches constrain
//! it: a grid pixel is kept when it lies inside the convex hull of the photo
//! positions of the matches the model used, or within
//! [`GridConfig::support_margin_px`] of that hull. Grid pixels outside it,
//! those that map outside the render, those whose render ray misses the
//! Earth and those seen more obliquely than
//! [`GridConfig::max_view_angle_deg`] are dropped (counted in
//! [`GridStats`]).

use serde::{Deserialize, Serialize};

use super::model::PixelModel;
use crate::camera::Camera;
use crate::earth::EarthModel;
use crate::raycast::{Terrain, pixel_to_ground};
use crate::warp::Gcp;
use crate::{Error, Result};

/// Layout of the photo grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridConfig {
    /// Grid columns and rows (used when `step_px` is 0).
    pub n_cols: u32,
    pub n_rows: u32,
    /// Grid spacing, photo px; 0 = use `n_cols × n_rows`.
    pub step_px: f64,
    /// Distance kept free along the photo border, photo px.
    pub margin_px: f64,
    /// How far outside the convex hull of the used matches a grid pixel may
    /// be and still count as supported, photo px.
    pub support_margin_px: f64,
    /// Largest viewing angle of a GCP: the angle at the ground point between
    /// the local vertical and the direction to the camera, degrees (90 =
    /// no limit). Near the limb a pixel covers tens of km and the ground
    /// position is poorly defined.
    pub max_view_angle_deg: f64,
}

impl Default for GridConfig {
    fn default() -> Self {
        GridConfig {
            n_cols: 40,
            n_rows: 27,
            step_px: 0.0,
            margin_px: 16.0,
            support_margin_px: 50.0,
            max_view_angle_deg: 75.0,
        }
    }
}

/// Why a GCP was disabled by a later filter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Rejection {
    /// Its position is an outlier of its track's fit in time.
    TemporalOutlier,
    /// Too few other GCPs within the spatial filter's radius.
    Isolated,
    /// A triangle of the mesh through it flips between image and ground.
    Fold,
}

impl Rejection {
    pub fn as_str(self) -> &'static str {
        match self {
            Rejection::TemporalOutlier => "temporal outlier",
            Rejection::Isolated => "isolated",
            Rejection::Fold => "fold",
        }
    }
}

/// A GCP of the grid with its track id and filter state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackedGcp {
    /// (column, row) of the grid.
    pub track: (u32, u32),
    /// Photo pixel and lon/lat degrees.
    pub gcp: Gcp,
    pub enabled: bool,
    /// Set when a filter disabled it.
    pub reason: Option<Rejection>,
    /// Its ground position was filled in from its track's fit in time.
    pub imputed: bool,
}

/// What happened to the grid pixels of a frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GridStats {
    pub grid_points: usize,
    /// Outside the (dilated) hull of the used matches.
    pub unsupported: usize,
    /// Mapped outside the render.
    pub outside_render: usize,
    /// Their render ray misses the Earth.
    pub off_earth: usize,
    /// Seen more obliquely than `max_view_angle_deg`.
    pub too_oblique: usize,
    /// Kept as GCPs.
    pub kept: usize,
}

/// The grid pixel centres with their track ids, row by row.
/// Spacing `step_px` > 0: as many points as fit between the margins,
/// centred; otherwise `n_cols × n_rows` spread evenly between the margins
/// (cell centres).
pub fn grid_pixels(
    width: u32,
    height: u32,
    cfg: &GridConfig,
) -> Result<Vec<((u32, u32), (f64, f64))>> {
    let (w, h) = (f64::from(width), f64::from(height));
    let m = cfg.margin_px;
    if !(m >= 0.0) || 2.0 * m >= w.min(h) {
        return Err(Error::param(
            "grid.margin_px",
            format!("{m} px leaves nothing of a {width}x{height} photo"),
        ));
    }
    let (iw, ih) = (w - 2.0 * m, h - 2.0 * m);
    let (nc, nr, dx, dy, x0, y0) = if cfg.step_px > 0.0 {
        let s = cfg.step_px;
        let nc = (iw / s).floor() as u32 + 1;
        let nr = (ih / s).floor() as u32 + 1;
        let x0 = m + 0.5 * (iw - s * f64::from(nc - 1));
        let y0 = m + 0.5 * (ih - s * f64::from(nr - 1));
        (nc, nr, s, s, x0, y0)
    } else {
        if cfg.n_cols == 0 || cfg.n_rows == 0 {
            return Err(Error::param(
                "grid.n_cols / n_rows",
                format!("{}x{} is empty", cfg.n_cols, cfg.n_rows),
            ));
        }
        let (dx, dy) = (iw / f64::from(cfg.n_cols), ih / f64::from(cfg.n_rows));
        (cfg.n_cols, cfg.n_rows, dx, dy, m + 0.5 * dx, m + 0.5 * dy)
    };
    if u64::from(nc) * u64::from(nr) > 4_000_000 {
        return Err(Error::Limits {
            message: format!("a GCP grid of {nc}x{nr} points"),
        });
    }
    let mut out = Vec::with_capacity((nc * nr) as usize);
    for r in 0..nr {
        for c in 0..nc {
            out.push(((c, r), (x0 + dx * f64::from(c), y0 + dy * f64::from(r))));
        }
    }
    Ok(out)
}

/// Convex hull (counter-clockwise in a y-up sense, no repeated first point)
/// by Andrew's monotone chain. Fewer than three distinct points give the
/// points themselves.
pub fn convex_hull(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut p: Vec<(f64, f64)> = points.to_vec();
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop(); // the last point starts the other chain
    }
    hull
}

/// Distance from `q` to the convex polygon `hull` (0 inside), same units.
pub fn distance_to_hull(hull: &[(f64, f64)], q: (f64, f64)) -> f64 {
    match hull.len() {
        0 => f64::INFINITY,
        1 => (q.0 - hull[0].0).hypot(q.1 - hull[0].1),
        _ => {
            let mut inside = hull.len() >= 3;
            let mut best = f64::INFINITY;
            for i in 0..hull.len() {
                let a = hull[i];
                let b = hull[(i + 1) % hull.len()];
                let (ex, ey) = (b.0 - a.0, b.1 - a.1);
                let (qx, qy) = (q.0 - a.0, q.1 - a.1);
                if ex * qy - ey * qx < 0.0 {
                    inside = false; // right of a counter-clockwise edge
                }
                let len2 = ex * ex + ey * ey;
                let t = if len2 > 0.0 {
                    ((qx * ex + qy * ey) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                best = best.min((qx - t * ex).hypot(qy - t * ey));
            }
            if inside { 0.0 } else { best }
        }
    }
}

/// Angle at the ground point `g` between the local vertical and the
/// direction to the camera, radians.
pub fn view_angle_rad(cam: &Camera, earth: &EarthModel, g: crate::earth::Geodetic) -> f64 {
    let p = earth.to_ecef(g);
    let to_cam = (cam.position_ecef_m - p).normalize();
    earth
        .up(g.lat_rad, g.lon_rad)
        .dot(to_cam)
        .clamp(-1.0, 1.0)
        .acos()
}

/// Maps the grid of a `photo_w × photo_h` photo through `model` into the
/// render of `render_cam` (whose intrinsics give the render size) and
/// ray-casts each render pixel to lon/lat. `support` are the photo positions
/// of the matches the model used (see the module docs for the rule).
#[allow(clippy::too_many_arguments)]
pub fn grid_gcps(
    model: &PixelModel,
    support: &[(f64, f64)],
    photo_w: u32,
    photo_h: u32,
    render_cam: &Camera,
    earth: &EarthModel,
    terrain: Option<&Terrain>,
    cfg: &GridConfig,
) -> Result<(Vec<TrackedGcp>, GridStats)> {
    let grid = grid_pixels(photo_w, photo_h, cfg)?;
    let hull = convex_hull(support);
    let (rw, rh) = (
        f64::from(render_cam.intrinsics.width_px),
        f64::from(render_cam.intrinsics.height_px),
    );
    let max_angle = cfg.max_view_angle_deg.to_radians();
    let mut stats = GridStats {
        grid_points: grid.len(),
        ..GridStats::default()
    };
    let mut out = Vec::new();
    for (track, (x, y)) in grid {
        if distance_to_hull(&hull, (x, y)) > cfg.support_margin_px {
            stats.unsupported += 1;
            continue;
        }
        let (rx, ry) = model.eval(x, y);
        if !(rx >= 0.0 && rx <= rw && ry >= 0.0 && ry <= rh) {
            stats.outside_render += 1;
            continue;
        }
        let Some(g) = pixel_to_ground(render_cam, earth, terrain, rx, ry) else {
            stats.off_earth += 1;
            continue;
        };
        if view_angle_rad(render_cam, earth, g) > max_angle {
            stats.too_oblique += 1;
            continue;
        }
        out.push(TrackedGcp {
            track,
            gcp: Gcp {
                pixel: x,
                line: y,
                lon_deg: g.lon_deg(),
                lat_deg: g.lat_deg(),
            },
            enabled: true,
            reason: None,
            imputed: false,
        });
    }
    stats.kept = out.len();
    Ok((out, stats))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::camera::{Intrinsics, OrientationMode, Pointing};
    use crate::earth::{Enu, Geodetic};
    use crate::gcp::model::{ModelConfig, fit_pixel_model};
    use crate::raycast::ground_to_pixel;

    /// A 28 mm D3S-like camera 420 km above (lat, lon), pitched off nadir.
    pub(crate) fn camera(
        w: u32,
        h: u32,
        lat: f64,
        lon: f64,
        pitch_deg: f64,
        yaw_deg: f64,
    ) -> Camera {
        let earth = EarthModel::PAPER_SPHERE;
        let k = Intrinsics {
            width_px: w,
            height_px: h,
            focal_m: 0.028,
            sensor_width_m: 0.036,
            sensor_height_m: 0.0239,
            k1: 0.0,
        };
        let g = Geodetic::from_degrees(lat, lon, 420_000.0);
        let enu = Enu::at(g.lat_rad, g.lon_rad);
        let p = Pointing::from_degrees(yaw_deg, pitch_deg, 0.0, OrientationMode::North);
        Camera::place(
            k,
            &earth,
            earth.to_ecef(g),
            (enu.north + enu.east) * 5_400.0,
            &p,
        )
    }

    #[test]
    fn grid_layouts() {
        let cfg = GridConfig {
            n_cols: 4,
            n_rows: 2,
            margin_px: 10.0,
            ..GridConfig::default()
        };
        let g = grid_pixels(420, 220, &cfg).unwrap();
        assert_eq!(g.len(), 8);
        assert_eq!(g[0], ((0, 0), (60.0, 60.0)));
        assert_eq!(g[7], ((3, 1), (360.0, 160.0)));
        let s = GridConfig {
            step_px: 100.0,
            margin_px: 10.0,
            ..GridConfig::default()
        };
        let g = grid_pixels(420, 220, &s).unwrap();
        // 400 px inside the margins: 5 columns 100 px apart; 200 px: 3 rows.
        assert_eq!(g.len(), 15);
        assert_eq!(g[0].1, (10.0, 10.0));
        assert_eq!(g[14], ((4, 2), (410.0, 210.0)));
        assert!(
            grid_pixels(
                100,
                100,
                &GridConfig {
                    margin_px: 50.0,
                    ..s
                }
            )
            .is_err()
        );
    }

    #[test]
    fn hull_and_distance() {
        let pts = [
            (0.0, 0.0),
            (10.0, 0.0),
            (10.0, 10.0),
            (0.0, 10.0),
            (5.0, 5.0),
            (2.0, 8.0),
        ];
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 4);
        assert_eq!(distance_to_hull(&h, (5.0, 5.0)), 0.0);
        assert!((distance_to_hull(&h, (13.0, 5.0)) - 3.0).abs() < 1e-12);
        assert!((distance_to_hull(&h, (13.0, 14.0)) - 5.0).abs() < 1e-12);
        assert!((distance_to_hull(&h, (-1.0, 5.0)) - 1.0).abs() < 1e-12);
    }

    /// Photo = render displaced by a known smooth warp; the GCPs ray-cast
    /// from the model's render pixels are where the true photo pixels see.
    #[test]
    fn grid_gcps_land_where_the_photo_pixels_look() {
        let earth = EarthModel::PAPER_SPHERE;
        let cam = camera(1064, 708, 45.0, 10.0, 30.0, 40.0);
        // Photo px → render px: a small affine + quadratic drift (what a few
        // tenths of a degree of pointing error look like).
        let warp = |p: (f64, f64)| {
            let u = p.0 / 1064.0 - 0.5;
            (
                p.0 * 0.995 + 7.0 + 4.0 * u * u,
                p.1 * 1.003 - 5.0 + 0.01 * p.0,
            )
        };
        // Matches only in the left 70 % of the photo.
        let r = crate::testing::uniform_f64(600, 9);
        let photo: Vec<_> = (0..300)
            .map(|i| (r[2 * i] * 745.0, r[2 * i + 1] * 708.0))
            .collect();
        let render: Vec<_> = photo.iter().map(|&p| warp(p)).collect();
        let model = fit_pixel_model(&photo, &render, &ModelConfig::default()).unwrap();
        let cfg = GridConfig {
            n_cols: 20,
            n_rows: 12,
            support_margin_px: 30.0,
            ..GridConfig::default()
        };
        let (gcps, stats) = grid_gcps(&model, &photo, 1064, 708, &cam, &earth, None, &cfg).unwrap();
        assert_eq!(stats.grid_points, 240);
        // Columns at 16 + 51.6·(c + 0.5): up to c = 14 (x ≈ 764) lie within
        // 30 px of the supported region x ≤ ~745.
        assert!(
            stats.unsupported >= 5 * 12 && stats.unsupported <= 6 * 12,
            "{stats:?}"
        );
        assert_eq!(
            stats.kept
                + stats.unsupported
                + stats.outside_render
                + stats.off_earth
                + stats.too_oblique,
            240
        );
        assert_eq!(
            stats.too_oblique, 0,
            "30° pitch with a 65° lens stays under 75°"
        );
        // A 40° limit removes the far (top) rows, and only GCPs seen at > 40°.
        let strict = GridConfig {
            max_view_angle_deg: 40.0,
            ..cfg.clone()
        };
        let (g40, s40) = grid_gcps(&model, &photo, 1064, 708, &cam, &earth, None, &strict).unwrap();
        assert!(
            s40.too_oblique > 20 && s40.kept + s40.too_oblique == stats.kept,
            "{s40:?}"
        );
        for g in &g40 {
            let ground = Geodetic::from_degrees(g.gcp.lat_deg, g.gcp.lon_deg, 0.0);
            assert!(view_angle_rad(&cam, &earth, ground).to_degrees() <= 40.0);
        }
        for g in &gcps {
            let truth = warp((g.gcp.pixel, g.gcp.line));
            let ground = Geodetic::from_degrees(g.gcp.lat_deg, g.gcp.lon_deg, 0.0);
            let (px, py) = ground_to_pixel(&cam, &earth, None, ground).unwrap();
            assert!(
                (px - truth.0).hypot(py - truth.1) < 1e-3,
                "track {:?}: render ({px}, {py}) vs true ({}, {})",
                g.track,
                truth.0,
                truth.1
            );
        }
    }
}
