//! Ray casting from the camera onto the Earth (paper §2.2.4, eqs. 13–16):
//! analytic sphere/ellipsoid intersection, a per-pixel latitude/longitude
//! map of a whole frame, the inverse mapping with occlusion, and terrain
//! (a DEM mesh traced with an `obvhs` BVH).
//!
//! Everything geodetic is f64: an f32 ray from 420 km is 0.2–1 100 m wrong on
//! oblique and limb rays (DESIGN.md §8). Only the terrain mesh is f32, in a
//! local frame where that is exact to centimetres (see [`terrain`]).
//!
//! Conventions: ECEF metres, radians, pixel centres at +0.5 (see the crate
//! documentation). Off-Earth pixels are NaN in a [`LatLonMap`] and `None`
//! elsewhere.

pub mod analytic;
pub mod inverse;
pub mod latlon_map;
pub mod terrain;

pub use analytic::{intersect, intersect_height};
pub use inverse::{OCCLUSION_TOLERANCE_M, footprint_bounds, ground_to_pixel, pixel_to_ground};
pub use latlon_map::{LatLonMap, latlon_map, latlon_map_into};
pub use terrain::{DemGrid, LatLonBounds, Terrain, TerrainHit};

#[cfg(test)]
mod tests {
    use super::terrain::tests::synthetic_dem;
    use super::*;
    use crate::camera::{Camera, Intrinsics, OrientationMode, Pointing};
    use crate::earth::{EarthModel, Enu, Geodetic, haversine_m};
    use rayon::prelude::*;

    const ISS_ALT_M: f64 = 420_000.0;

    /// Nikon D3S with a 28 mm lens, resampled to `w` × `h`.
    fn d3s(w: u32, h: u32) -> Intrinsics {
        Intrinsics {
            width_px: w,
            height_px: h,
            focal_m: 0.028,
            sensor_width_m: 0.036,
            sensor_height_m: 0.0239,
            k1: 0.0,
        }
    }

    /// A camera 420 km above (lat, lon) moving north-east, pitched
    /// `pitch_deg` off nadir towards `yaw_deg` (North mode).
    fn camera(
        earth: &EarthModel,
        k: Intrinsics,
        lat: f64,
        lon: f64,
        pitch_deg: f64,
        yaw_deg: f64,
    ) -> Camera {
        let g = Geodetic::from_degrees(lat, lon, ISS_ALT_M);
        let pos = earth.to_ecef(g);
        let enu = Enu::at(g.lat_rad, g.lon_rad);
        let vel = (enu.north + enu.east) * 5_400.0;
        let p = Pointing::from_degrees(yaw_deg, pitch_deg, 3.0, OrientationMode::North);
        Camera::place(k, earth, pos, vel, &p)
    }

    /// Hilly synthetic terrain 0…2 500 m over the camera's footprint.
    fn hills(cam: &Camera, earth: &EarthModel, step_deg: f64) -> Terrain {
        let b = footprint_bounds(cam, earth, 0.5f64.to_radians()).unwrap();
        let dem = synthetic_dem(b, step_deg.to_radians(), |lat, lon| {
            (1_250.0 + 1_250.0 * (lat * 90.0).sin() * (lon * 70.0).cos()) as f32
        });
        Terrain::from_dem(&dem, earth, None).unwrap()
    }

    /// Every pixel (stride 1) of the frame: pixel → ground → pixel.
    fn assert_round_trip(cam: &Camera, earth: &EarthModel, terrain: Option<&Terrain>, label: &str) {
        let (w, h) = (cam.intrinsics.width_px, cam.intrinsics.height_px);
        let (worst, hits, lost) = (0..h)
            .into_par_iter()
            .map(|row| {
                let (mut worst, mut hits, mut lost) = (0.0f64, 0usize, 0usize);
                for col in 0..w {
                    let (px, py) = (col as f64 + 0.5, row as f64 + 0.5);
                    let Some(g) = pixel_to_ground(cam, earth, terrain, px, py) else {
                        continue;
                    };
                    hits += 1;
                    match ground_to_pixel(cam, earth, terrain, g) {
                        Some((qx, qy)) => worst = worst.max((qx - px).hypot(qy - py)),
                        None => lost += 1,
                    }
                }
                (worst, hits, lost)
            })
            .reduce(|| (0.0, 0, 0), |a, b| (a.0.max(b.0), a.1 + b.1, a.2 + b.2));
        eprintln!("{label}: {hits} pixels hit, worst round trip {worst:.2e} px, {lost} lost");
        assert!(hits > 0, "{label}: no pixel hits the Earth");
        assert_eq!(lost, 0, "{label}: visible ground points reported hidden");
        assert!(worst < 0.01, "{label}: worst round trip {worst} px");
    }

    #[test]
    fn round_trip_is_within_a_hundredth_of_a_pixel_on_sphere_and_ellipsoid() {
        // 50° off nadir with a 65° wide lens: the top of the frame is off the
        // Earth, so grazing rays next to the limb are included.
        for earth in [EarthModel::PAPER_SPHERE, EarthModel::Wgs84] {
            for (pitch, yaw) in [(30.0, 20.0), (50.0, -140.0)] {
                let cam = camera(&earth, d3s(1024, 683), 46.0, 9.0, pitch, yaw);
                assert_round_trip(&cam, &earth, None, &format!("{earth:?} pitch {pitch}"));
            }
        }
    }

    #[test]
    fn round_trip_is_within_a_hundredth_of_a_pixel_on_terrain() {
        for earth in [EarthModel::PAPER_SPHERE, EarthModel::Wgs84] {
            let cam = camera(&earth, d3s(1024, 683), 19.4, -99.1, 30.0, 60.0);
            let terrain = hills(&cam, &earth, 0.05);
            assert_round_trip(&cam, &earth, Some(&terrain), &format!("{earth:?} terrain"));
        }
    }

    #[test]
    fn terrain_hides_the_ground_behind_a_ridge() {
        // A point on the ellipsoid under 2.5 km hills, seen obliquely, is
        // generally inside the mesh, hence hidden; the terrain's own point
        // above it is visible.
        let earth = EarthModel::Wgs84;
        let cam = camera(&earth, d3s(1024, 683), 19.4, -99.1, 30.0, 60.0);
        let terrain = hills(&cam, &earth, 0.05);
        let g = pixel_to_ground(&cam, &earth, Some(&terrain), 500.5, 400.5).unwrap();
        assert!(
            g.height_m > 10.0,
            "the test point is on a hill ({} m)",
            g.height_m
        );
        assert!(
            ground_to_pixel(
                &cam,
                &earth,
                Some(&terrain),
                Geodetic { height_m: 0.0, ..g }
            )
            .is_none()
        );
        let h = terrain.height_at(g.lat_rad, g.lon_rad).unwrap();
        assert!(
            (h - g.height_m).abs() < 1e-3,
            "height_at {h} vs hit {}",
            g.height_m
        );
        assert!(ground_to_pixel(&cam, &earth, Some(&terrain), g).is_some());
    }

    #[test]
    fn hidden_and_behind_points_have_no_pixel() {
        let earth = EarthModel::Wgs84;
        let cam = camera(&earth, d3s(1024, 683), 46.0, 9.0, 30.0, 0.0);
        // The antipode is behind the Earth; the point above the camera is behind it.
        let far_side = Geodetic::from_degrees(-46.0, 9.0 - 180.0, 0.0);
        assert!(ground_to_pixel(&cam, &earth, None, far_side).is_none());
        let behind = Geodetic::from_degrees(46.0, 9.0, ISS_ALT_M + 1_000.0);
        assert!(ground_to_pixel(&cam, &earth, None, behind).is_none());
        // A ground point outside the view but facing the camera projects
        // outside the image.
        let (x, _) =
            ground_to_pixel(&cam, &earth, None, Geodetic::from_degrees(46.0, 15.0, 0.0)).unwrap();
        assert!(!(0.0..1024.0).contains(&x), "{x}");
    }

    #[test]
    fn latlon_map_is_nan_off_the_earth_in_a_limb_view() {
        for earth in [EarthModel::PAPER_SPHERE, EarthModel::Wgs84] {
            let cam = camera(&earth, d3s(320, 213), 46.0, 9.0, 65.0, 0.0);
            let map = latlon_map(&cam, &earth, None);
            // The top row looks above the horizon (65° + 23° > 70° limb
            // angle), the bottom row at 42° off nadir hits.
            assert!(map.get(160, 0).is_none());
            assert!(map.lat_rad[160].is_nan() && map.lon_rad[160].is_nan());
            assert!(map.get(160, 212).is_some());
            let f = map.hit_fraction();
            assert!(f > 0.2 && f < 0.95, "hit fraction {f}");
            assert!(map.get(320, 0).is_none(), "outside the map");
            // Each column is sky above and Earth below: one transition.
            for col in [0, 100, 319] {
                let flips = (1..213)
                    .filter(|&r| map.get(col, r).is_some() != map.get(col, r - 1).is_some())
                    .count();
                assert_eq!(flips, 1, "column {col}");
            }
        }
    }

    #[test]
    fn latlon_map_agrees_with_pixel_to_ground() {
        // Fast pinhole path, generic path (distortion) and terrain path
        // against the single-pixel function.
        let earth = EarthModel::Wgs84;
        let mut cases: Vec<(Camera, Option<Terrain>)> = Vec::new();
        for pitch in [0.0, 40.0, 60.0] {
            cases.push((
                camera(&earth, d3s(400, 266), 35.0, 139.0, pitch, 33.0),
                None,
            ));
        }
        let distorted = Intrinsics {
            k1: -0.05,
            ..d3s(400, 266)
        };
        cases.push((camera(&earth, distorted, 35.0, 139.0, 45.0, 10.0), None));
        let cam = camera(&earth, d3s(400, 266), 35.0, 139.0, 30.0, 10.0);
        let t = hills(&cam, &earth, 0.1);
        cases.push((cam, Some(t)));
        for (cam, terrain) in &cases {
            let map = latlon_map(cam, &earth, terrain.as_ref());
            let mut worst_m: f64 = 0.0;
            for row in (0..266).step_by(5) {
                for col in (0..400).step_by(3) {
                    let g = pixel_to_ground(
                        cam,
                        &earth,
                        terrain.as_ref(),
                        col as f64 + 0.5,
                        row as f64 + 0.5,
                    );
                    match (map.get(col, row), g) {
                        (Some((lat, lon)), Some(g)) => {
                            worst_m = worst_m.max(haversine_m(lat, lon, g.lat_rad, g.lon_rad))
                        }
                        (None, None) => {}
                        (m, g) => panic!("pixel {col},{row}: map {m:?} vs {g:?}"),
                    }
                }
            }
            assert!(
                worst_m < 1e-3,
                "map and pixel_to_ground differ by {worst_m} m"
            );
        }
    }

    #[test]
    fn nadir_pixel_maps_to_the_subpoint() {
        for earth in [EarthModel::PAPER_SPHERE, EarthModel::Wgs84] {
            // An even-sized image has no centre pixel: use the continuous centre.
            let cam = camera(&earth, d3s(1024, 683), -33.9, 151.2, 0.0, 0.0);
            let g = pixel_to_ground(&cam, &earth, None, 512.0, 341.5).unwrap();
            let d = haversine_m(
                g.lat_rad,
                g.lon_rad,
                (-33.9f64).to_radians(),
                151.2f64.to_radians(),
            );
            assert!(d < 1e-3, "{earth:?}: {d} m");
        }
    }

    #[test]
    fn a_600_m_plateau_moves_a_40_degree_ray_by_h_tan_incidence() {
        for earth in [EarthModel::PAPER_SPHERE, EarthModel::Wgs84] {
            let sub = Geodetic::from_degrees(46.0, 9.0, ISS_ALT_M);
            let o = earth.to_ecef(sub);
            let enu = Enu::at(sub.lat_rad, sub.lon_rad);
            let off = 40f64.to_radians();
            let d = -enu.up * off.cos() + enu.east * off.sin();
            let ground = intersect(&earth, o, d).unwrap();
            let gg = earth.to_geodetic(ground);
            // 600 m plateau 1° × 1° around the ellipsoid hit, 0 m around it.
            let (lat_c, lon_c) = (gg.lat_rad, gg.lon_rad);
            let b = (lat_c - 0.02, lat_c + 0.02, lon_c - 0.03, lon_c + 0.03);
            let half = 0.5f64.to_radians();
            let dem = synthetic_dem(b, 0.01f64.to_radians(), |lat, lon| {
                if (lat - lat_c).abs() < half && (lon - lon_c).abs() < half {
                    600.0
                } else {
                    0.0
                }
            });
            let terrain = Terrain::from_dem(&dem, &earth, None).unwrap();
            let hit = terrain.first_hit(o, d).unwrap();
            assert!(hit.on_terrain);
            assert!(
                (hit.geodetic.height_m - 600.0).abs() < 0.1,
                "{}",
                hit.geodetic.height_m
            );
            // Flat-Earth expectation h·tan θi, θi the incidence angle at the
            // ground (the angle between the ray and the surface normal there;
            // ≈ 43.3°, not 40°: the Earth curves away under an oblique view).
            let cos_i = -d.normalize().dot(earth.up(gg.lat_rad, gg.lon_rad));
            let expected = 600.0 * cos_i.acos().tan();
            let below = earth.to_ecef(Geodetic {
                height_m: 0.0,
                ..hit.geodetic
            });
            let shift = (below - ground).length();
            // Mesh chord sag (5 cm) and curvature over 0.6 km (cm) are the
            // only departures from the formula.
            assert!(
                (shift - expected).abs() < 1.0,
                "{earth:?}: shift {shift:.2} m, expected {expected:.2} m (θi {:.2}°)",
                cos_i.acos().to_degrees()
            );
            // The shift is towards the camera (westward here: looking east).
            assert!(hit.geodetic.lon_rad < gg.lon_rad);
        }
    }

    #[test]
    fn footprint_bounds_contain_every_hit_and_cross_the_antimeridian() {
        let earth = EarthModel::Wgs84;
        let cam = camera(&earth, d3s(200, 133), 10.0, 179.9, 10.0, 0.0);
        let (lat0, lat1, lon0, lon1) = footprint_bounds(&cam, &earth, 0.0).unwrap();
        assert!(
            lon1 > std::f64::consts::PI,
            "continuous across ±180°: {lon0} {lon1}"
        );
        let map = latlon_map(&cam, &earth, None);
        for i in 0..map.lat_rad.len() {
            let (lat, lon) = (map.lat_rad[i], map.lon_rad[i]);
            assert!(lat >= lat0 - 1e-3 && lat <= lat1 + 1e-3);
            let rel = crate::earth::wrap_pi(lon - lon0);
            assert!(rel >= -1e-3 && rel <= lon1 - lon0 + 1e-3);
        }
        // No hit at all: looking at the sky.
        let up = camera(&earth, d3s(64, 43), 10.0, 20.0, 170.0, 0.0);
        assert!(footprint_bounds(&up, &earth, 0.0).is_none());
    }
}
