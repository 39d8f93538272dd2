//! Single-pixel mapping in both directions: pixel → ground point and ground
//! point → pixel with an occlusion test, plus the frame's ground footprint.

use glam::DVec3;

use super::analytic::intersect;
use super::terrain::{LatLonBounds, Terrain};
use crate::camera::Camera;
use crate::earth::{EarthModel, Geodetic, wrap_pi};

/// How much closer than a ground point the first surface along its line of
/// sight must be for the point to count as hidden, metres. It absorbs the
/// rounding of a geodetic round trip (well below 1 mm) and of the root of a
/// grazing ray near the limb (centimetres), and is far below any relief that
/// can hide a point.
pub const OCCLUSION_TOLERANCE_M: f64 = 1.0;

/// First surface point along the ray (unit or not), ECEF metres.
fn first_surface_point(
    earth: &EarthModel,
    terrain: Option<&Terrain>,
    origin: DVec3,
    dir: DVec3,
) -> Option<DVec3> {
    match terrain {
        Some(t) => t.first_hit(origin, dir).map(|h| h.ecef_m),
        None => intersect(earth, origin, dir),
    }
}

/// The ground point seen at the continuous pixel position (`px`, `py`)
/// (pixel centres at +0.5), or `None` when that ray misses the Earth.
///
/// Without terrain the height is 0 and latitude/longitude come from the
/// surface normal (exact on the surface); with terrain the height is the
/// terrain's (0 where the ray misses the DEM patch).
pub fn pixel_to_ground(
    camera: &Camera,
    earth: &EarthModel,
    terrain: Option<&Terrain>,
    px: f64,
    py: f64,
) -> Option<Geodetic> {
    let d = camera.ray_dir_ecef(px, py);
    match terrain {
        Some(t) => t.first_hit(camera.position_ecef_m, d).map(|h| h.geodetic),
        None => {
            let p = intersect(earth, camera.position_ecef_m, d)?;
            let (lat_rad, lon_rad) = earth.surface_lat_lon(p);
            Some(Geodetic {
                lat_rad,
                lon_rad,
                height_m: 0.0,
            })
        }
    }
}

/// The continuous pixel position where the ground point `g` (at its own
/// height, `earth.to_ecef(g)`) appears, or `None` when it is behind the
/// camera or hidden: the first surface along the line of sight (terrain,
/// else the model's surface) is more than [`OCCLUSION_TOLERANCE_M`] closer
/// than the point. The position may lie outside the image.
///
/// With terrain, give the point the mesh height ([`Terrain::height_at`]) —
/// a point below the mesh is hidden by it. [`pixel_to_ground`]'s output
/// already has it.
pub fn ground_to_pixel(
    camera: &Camera,
    earth: &EarthModel,
    terrain: Option<&Terrain>,
    g: Geodetic,
) -> Option<(f64, f64)> {
    let p = earth.to_ecef(g);
    let pixel = camera.project_ecef(p)?;
    let o = camera.position_ecef_m;
    let range = (p - o).length();
    if let Some(first) = first_surface_point(earth, terrain, o, p - o)
        && (first - o).length() < range - OCCLUSION_TOLERANCE_M
    {
        return None;
    }
    Some(pixel)
}

/// Latitude/longitude bounds (radians) of the ground seen by the frame,
/// from the rays of a 33 × 33 grid of pixel positions (image corners and
/// edges included), widened by `margin_rad`; `None` when no ray hits the
/// Earth. Longitudes are continuous across the antimeridian (lon_max may
/// exceed π); a footprint around a pole spans all longitudes.
///
/// Use it to crop a DEM for [`Terrain::from_dem`] (the surface at height 0
/// is used; relief moves the footprint by at most a few kilometres, which
/// the margin should cover).
pub fn footprint_bounds(
    camera: &Camera,
    earth: &EarthModel,
    margin_rad: f64,
) -> Option<LatLonBounds> {
    const N: usize = 33;
    let (w, h) = (
        camera.intrinsics.width_px as f64,
        camera.intrinsics.height_px as f64,
    );
    let mut lats = Vec::new();
    let mut lons = Vec::new();
    for i in 0..N {
        for j in 0..N {
            let px = w * i as f64 / (N - 1) as f64;
            let py = h * j as f64 / (N - 1) as f64;
            if let Some(g) = pixel_to_ground(camera, earth, None, px, py) {
                lats.push(g.lat_rad);
                lons.push(g.lon_rad);
            }
        }
    }
    let lon_ref = *lons.first()?;
    let lat_min = lats.iter().copied().fold(f64::INFINITY, f64::min) - margin_rad;
    let lat_max = lats.iter().copied().fold(f64::NEG_INFINITY, f64::max) + margin_rad;
    let half_pi = std::f64::consts::FRAC_PI_2;
    // Does a pole lie inside the footprint? Then every longitude is seen.
    let pole_seen = [half_pi, -half_pi].into_iter().any(|lat| {
        ground_to_pixel(
            camera,
            earth,
            None,
            Geodetic {
                lat_rad: lat,
                lon_rad: 0.0,
                height_m: 0.0,
            },
        )
        .is_some_and(|(x, y)| (0.0..=w).contains(&x) && (0.0..=h).contains(&y))
    });
    if pole_seen || lat_max >= half_pi || lat_min <= -half_pi {
        return Some((
            lat_min.max(-half_pi),
            lat_max.min(half_pi),
            -std::f64::consts::PI,
            std::f64::consts::PI,
        ));
    }
    // Longitudes relative to the first sample, continuous across ±π.
    let rel = lons.iter().map(|&l| wrap_pi(l - lon_ref));
    let (lo, hi) = rel.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    let lon_min = wrap_pi(lon_ref + lo - margin_rad);
    let lon_max = lon_min + (hi - lo) + 2.0 * margin_rad;
    Some((lat_min, lat_max, lon_min, lon_max))
}
