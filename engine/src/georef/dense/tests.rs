use super::*;
use crate::camera::{Intrinsics, OrientationMode, Pointing};
use crate::earth::{Enu, haversine_m};
use crate::georef::tests::{gdal_tools_available, gdalwarp_onto};
use crate::testing::uniform_f64;
use crate::warp::{self, Tps};

/// Nikon D3S with a 28 mm lens at 4256×2832 scaled by 1/`div`, 420 km
/// above 35° N 15° E, pitched 50° off nadir towards yaw 20° (North mode):
/// the top of the frame is past the limb.
fn oblique_camera(earth: &EarthModel, div: u32) -> Camera {
    oblique_camera_yawed(earth, div, 0.0)
}

/// [`oblique_camera`] with its yaw off by `dyaw_deg` (a camera fit that
/// is slightly wrong).
fn oblique_camera_yawed(earth: &EarthModel, div: u32, dyaw_deg: f64) -> Camera {
    let k = Intrinsics {
        width_px: 4256 / div,
        height_px: 2832 / div,
        focal_m: 0.028,
        sensor_width_m: 0.036,
        sensor_height_m: 0.0239,
        k1: 0.0,
    };
    let g = Geodetic::from_degrees(35.0, 15.0, 420_000.0);
    let enu = Enu::at(g.lat_rad, g.lon_rad);
    let vel = (enu.north + enu.east) * 5_400.0;
    let p = Pointing::from_degrees(20.0 + dyaw_deg, 50.0, 0.0, OrientationMode::North);
    Camera::place(k, earth, earth.to_ecef(g), vel, &p)
}

/// `n` random photo positions with usable ground (rule (a)), seeded.
fn usable_positions(
    cam: &Camera,
    earth: &EarthModel,
    n: usize,
    max_a: f64,
    seed: u64,
) -> Vec<(f64, f64)> {
    let (w, h) = (
        f64::from(cam.intrinsics.width_px),
        f64::from(cam.intrinsics.height_px),
    );
    let mut out = Vec::with_capacity(n);
    let mut s = seed;
    while out.len() < n {
        let u = uniform_f64(2 * n, s);
        s += 1;
        for c in u.chunks_exact(2) {
            let (x, y) = (c[0] * w, c[1] * h);
            if view_angle_rad(cam, earth, None, x, y).is_some_and(|a| a < max_a) && out.len() < n {
                out.push((x, y));
            }
        }
    }
    out
}

fn exact_gcp(cam: &Camera, earth: &EarthModel, (x, y): (f64, f64)) -> Gcp {
    let g = pixel_to_ground(cam, earth, None, x, y).unwrap();
    Gcp {
        pixel: x,
        line: y,
        lon_deg: g.lon_deg(),
        lat_deg: g.lat_deg(),
    }
}

fn all_supported(cam: &Camera, earth: &EarthModel) -> Vec<SupportMatch> {
    usable_positions(cam, earth, 3000, 85f64.to_radians(), 99)
        .into_iter()
        .map(|photo_xy| SupportMatch {
            photo_xy,
            residual_px: 0.5,
        })
        .collect()
}

#[test]
fn dense_gcps_cover_the_frame_to_the_far_field_and_are_exact() {
    let earth = EarthModel::Wgs84;
    let cam = oblique_camera(&earth, 4);
    let opts = DenseOptions::default();
    let d = dense_gcps(&cam, &earth, None, &all_supported(&cam, &earth), &opts).unwrap();
    let enabled = d.enabled();
    eprintln!(
        "dense: {} sampled, {} kept, {} enabled, {} missed the Earth, {} too oblique",
        d.sampled,
        d.points.len(),
        enabled.len(),
        d.missed_earth,
        d.too_oblique
    );
    assert!(enabled.len() >= 1000, "{} enabled", enabled.len());
    assert!(d.missed_earth > 0, "the limb is in the frame");
    assert!(d.too_oblique > 0);
    assert_eq!(d.sampled, d.points.len() + d.missed_earth + d.too_oblique);
    let max_a = opts.max_view_angle_rad;
    for p in &d.points {
        assert!(p.view_angle_rad < max_a);
        // Every GCP is where the camera sees it (round trip through the
        // inverse ray cast, sub-millipixel).
        let g = Geodetic::from_degrees(p.gcp.lat_deg, p.gcp.lon_deg, 0.0);
        let (x, y) = crate::raycast::ground_to_pixel(&cam, &earth, None, g).unwrap();
        assert!((x - p.gcp.pixel).hypot(y - p.gcp.line) < 1e-3, "{p:?}");
    }
    // The far field is reached: edge points sit within 0.5° of the limit,
    // spread along the whole width of the frame.
    let edge: Vec<&DenseGcp> = d
        .points
        .iter()
        .filter(|p| p.kind == SampleKind::UsableEdge)
        .collect();
    assert!(edge.len() >= 40, "{} edge points", edge.len());
    for p in &edge {
        assert!(p.view_angle_rad > max_a - 0.5f64.to_radians(), "{p:?}");
    }
    let w = f64::from(cam.intrinsics.width_px);
    let (lo, hi) = edge.iter().fold((f64::MAX, f64::MIN), |(a, b), p| {
        (a.min(p.gcp.pixel), b.max(p.gcp.pixel))
    });
    assert!(lo < 0.05 * w && hi > 0.95 * w, "edge x range {lo}..{hi}");
    // The border ring is there (bottom corners see the ground).
    assert!(d.points.iter().any(|p| p.kind == SampleKind::Border
        && p.gcp.pixel == 0.0
        && p.gcp.line == f64::from(cam.intrinsics.height_px)));
}

#[test]
fn only_points_supported_by_good_matches_are_enabled() {
    let earth = EarthModel::Wgs84;
    let cam = oblique_camera(&earth, 4);
    let h = f64::from(cam.intrinsics.height_px);
    let diag = f64::from(cam.intrinsics.width_px).hypot(h);
    // Good matches in the lower half, bad ones (5 px) in the upper half,
    // plus one bad outlier among the good ones.
    let mut matches: Vec<SupportMatch> = all_supported(&cam, &earth)
        .into_iter()
        .map(|m| SupportMatch {
            residual_px: if m.photo_xy.1 > 0.5 * h { 0.4 } else { 5.0 },
            ..m
        })
        .collect();
    matches.push(SupportMatch {
        photo_xy: (500.0, 600.0),
        residual_px: 50.0,
    });
    let opts = DenseOptions::default();
    let d = dense_gcps(&cam, &earth, None, &matches, &opts).unwrap();
    let r = opts.support_radius_frac * diag;
    let (mut on, mut off) = (0, 0);
    for p in &d.points {
        let y = p.gcp.line;
        if y > 0.5 * h + r {
            assert!(p.enabled, "only good matches around {p:?}");
            on += 1;
        } else if y < 0.5 * h - r {
            assert!(!p.enabled, "only bad matches around {p:?}");
            assert!(p.local_residual_px > opts.max_local_residual_px);
            off += 1;
        }
    }
    assert!(on > 300 && off > 200, "{on} enabled, {off} disabled");
    // Without any match nothing is enabled; an invalid option is refused.
    let none = dense_gcps(&cam, &earth, None, &[], &opts).unwrap();
    assert!(none.enabled().is_empty() && !none.points.is_empty());
    assert!(
        none.points
            .iter()
            .all(|p| p.support_matches == 0 && p.local_residual_px.is_nan())
    );
    let bad = DenseOptions {
        max_view_angle_rad: 2.0,
        ..opts
    };
    assert!(dense_gcps(&cam, &earth, None, &matches, &bad).is_err());
}

/// The per-pixel geolocation through GDAL: `gdalwarp -geoloc` on the VRT
/// written here puts isolated lit points of a synthetic photo where the
/// camera model says they are on the ground.
#[test]
fn gdalwarp_geoloc_puts_lit_points_where_the_camera_sees_them() {
    if !gdal_tools_available() {
        return;
    }
    let earth = EarthModel::Wgs84;
    let cam = oblique_camera(&earth, 4);
    let (w, h) = (cam.intrinsics.width_px, cam.intrinsics.height_px);
    let max_a = 75f64.to_radians();
    // Lit 3x3 squares every 24 px where the viewing angle is under 60°
    // (their footprint stays compact on the output grid).
    let mut photo = image::RgbImage::new(w, h);
    let mut lights = Vec::new();
    for y in (12..h - 12).step_by(24) {
        for x in (12..w - 12).step_by(24) {
            let (cx, cy) = (f64::from(x) + 0.5, f64::from(y) + 0.5);
            if view_angle_rad(&cam, &earth, None, cx, cy).is_some_and(|a| a < 60f64.to_radians()) {
                for dy in 0..3 {
                    for dx in 0..3 {
                        photo.put_pixel(x - 1 + dx, y - 1 + dy, image::Rgb([200, 160, 90]));
                    }
                }
                lights.push((cx, cy));
            }
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let photo_path = dir.path().join("frame.png");
    photo.save(&photo_path).unwrap();
    let arrays = geolocation_arrays(&cam, &earth, None, 8, max_a).unwrap();
    assert_eq!((arrays.width, arrays.height), (134, 90));
    let (tif, vrt) = write_geolocation(dir.path(), "frame", &photo_path, &arrays).unwrap();
    let info = crate::georef::tests::run(std::process::Command::new("gdalinfo").arg(&vrt));
    assert!(
        info.contains("GEOLOCATION") || info.contains("Geolocation"),
        "{info}"
    );
    assert!(std::fs::metadata(&tif).unwrap().len() < 200_000);
    let r = crate::io::read_raster(&tif).unwrap();
    assert_eq!(r.nodata, Some(crate::io::vrt::GEOLOC_NODATA));

    // The output grid the dense GCPs suggest.
    let d = dense_gcps(
        &cam,
        &earth,
        None,
        &all_supported(&cam, &earth),
        &DenseOptions::default(),
    )
    .unwrap();
    let grid = warp::suggest_output_grid(&d.enabled(), w, h).unwrap();
    let out = dir.path().join("geoloc_warp.tif");
    gdalwarp_onto(
        &vrt,
        &out,
        &grid,
        &["-geoloc", "-r", "bilinear", "-dstalpha"],
    );
    let o = crate::io::read_raster(&out).unwrap();
    let (gw, gh) = (grid.width as i64, grid.height as i64);
    let lum = |x: i64, y: i64| -> f64 {
        if x < 0 || y < 0 || x >= gw || y >= gh {
            return 0.0;
        }
        f64::from(o.bands[0][(y * gw + x) as usize])
    };
    let m_per_deg = crate::earth::SPHERE_RADIUS_M.to_radians();
    let (mut errs_px, mut errs_m) = (Vec::new(), Vec::new());
    let mut lost = 0;
    for &(cx, cy) in &lights {
        let g = pixel_to_ground(&cam, &earth, None, cx, cy).unwrap();
        let (ex, ey) = grid.lonlat_to_pixel(g.lon_deg(), g.lat_deg());
        // Intensity centroid in a 13x13 window around the expected position.
        let (ix, iy) = (ex.floor() as i64, ey.floor() as i64);
        let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for y in iy - 6..=iy + 6 {
            for x in ix - 6..=ix + 6 {
                let v = lum(x, y);
                s += v;
                sx += v * (x as f64 + 0.5);
                sy += v * (y as f64 + 0.5);
            }
        }
        if s < 100.0 {
            lost += 1;
            continue;
        }
        let (dx, dy) = (sx / s - ex, sy / s - ey);
        errs_px.push(dx.hypot(dy));
        let lat = g.lat_rad;
        errs_m.push(
            (dx * grid.dlon_deg * m_per_deg * lat.cos()).hypot(dy * grid.dlat_deg * m_per_deg),
        );
    }
    errs_px.sort_by(f64::total_cmp);
    errs_m.sort_by(f64::total_cmp);
    let q = |v: &[f64], f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
    eprintln!(
        "gdalwarp -geoloc: {} lights, {lost} not found; error median {:.3} px ({:.0} m), p95 {:.3} px ({:.0} m), max {:.3} px; grid {:.0} m/px",
        errs_px.len(),
        q(&errs_px, 0.5),
        q(&errs_m, 0.5),
        q(&errs_px, 0.95),
        q(&errs_m, 0.95),
        q(&errs_px, 1.0),
        -grid.dlat_deg * m_per_deg
    );
    assert!(errs_px.len() > 200, "{} lights compared", errs_px.len());
    assert_eq!(
        lost, 0,
        "lights GDAL did not put near the camera's position"
    );
    // A 3x3 light is a few output pixels wide; its centroid must land
    // within a fraction of a pixel of the camera model's position.
    assert!(q(&errs_px, 0.5) < 0.25, "median {} px", q(&errs_px, 0.5));
    assert!(q(&errs_px, 0.95) < 0.5, "p95 {} px", q(&errs_px, 0.95));
}

/// Check-point error, metres, of a warp through the inverse spline
/// `inverse` (ground → photo): at the true ground point of each check
/// pixel the rectified image shows photo position `inverse(ground)`, whose
/// true ground position is this far away.
fn check_errors_m(
    cam: &Camera,
    earth: &EarthModel,
    inverse: &Tps,
    checks: &[(f64, f64)],
) -> Vec<(f64, f64)> {
    checks
        .iter()
        .map(|&(x, y)| {
            let (g, angle) = ground_and_angle(cam, earth, None, x, y).unwrap();
            let (px, py) = inverse.eval(g.lon_deg(), g.lat_deg());
            let err = match pixel_to_ground(cam, earth, None, px, py) {
                Some(s) => haversine_m(g.lat_rad, g.lon_rad, s.lat_rad, s.lon_rad),
                None => f64::INFINITY,
            };
            (angle, err)
        })
        .collect()
}

fn quantiles(errs: &[(f64, f64)], lo_deg: f64, hi_deg: f64) -> (usize, f64, f64) {
    let mut v: Vec<f64> = errs
        .iter()
        .filter(|(a, _)| a.to_degrees() >= lo_deg && a.to_degrees() < hi_deg)
        .map(|&(_, e)| e)
        .collect();
    if v.is_empty() {
        return (0, f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
    (v.len(), q(0.5), q(0.95))
}

/// The comparison the issue asks for: on a synthetic oblique 28 mm frame
/// (pitch 50°, 1064×708) with exact truth, the check-point error of the TPS
/// warp through (a) 150 / 500 random exact GCPs (the paper's path) and (b)
/// the dense camera GCPs.
#[test]
fn dense_camera_gcps_beat_random_gcps_on_check_points() {
    let earth = EarthModel::Wgs84;
    let cam = oblique_camera(&earth, 4);
    let max_a = 75f64.to_radians();
    let checks = usable_positions(&cam, &earth, 4000, max_a, 1234);
    let matches = all_supported(&cam, &earth);
    let dense = dense_gcps(&cam, &earth, None, &matches, &DenseOptions::default())
        .unwrap()
        .enabled();
    // The same without the far-field refinement, with at least as many GCPs.
    let mut uniform_opts = DenseOptions {
        grid_points: dense.len(),
        far_field_refine_above_rad: DenseOptions::default().max_view_angle_rad,
        ..DenseOptions::default()
    };
    let uniform = loop {
        let u = dense_gcps(&cam, &earth, None, &matches, &uniform_opts)
            .unwrap()
            .enabled();
        if u.len() >= dense.len() {
            break u;
        }
        uniform_opts.grid_points += uniform_opts.grid_points / 10;
    };
    let mut rows = Vec::new();
    for (label, gcps) in [
        (
            "random 150",
            usable_positions(&cam, &earth, 150, max_a, 7)
                .into_iter()
                .map(|p| exact_gcp(&cam, &earth, p))
                .collect::<Vec<_>>(),
        ),
        (
            "random 500",
            usable_positions(&cam, &earth, 500, max_a, 8)
                .into_iter()
                .map(|p| exact_gcp(&cam, &earth, p))
                .collect(),
        ),
        ("dense uniform", uniform),
        ("dense camera", dense.clone()),
        (
            "dense, yaw+0.01°",
            dense_gcps(
                &oblique_camera_yawed(&earth, 4, 0.01),
                &earth,
                None,
                &matches,
                &DenseOptions::default(),
            )
            .unwrap()
            .enabled(),
        ),
    ] {
        let inverse = warp::fit_ground_to_image(&gcps, 0.0).unwrap().tps;
        let errs = check_errors_m(&cam, &earth, &inverse, &checks);
        let all = quantiles(&errs, 0.0, 90.0);
        let bands = [(0.0, 45.0), (45.0, 60.0), (60.0, 75.0)].map(|(a, b)| quantiles(&errs, a, b));
        let below60 = quantiles(&errs, 0.0, 60.0);
        eprintln!(
            "{label:>12} ({:4} GCPs): all median {:7.1} m p95 {:8.1} m | <45° {:6.1}/{:7.1} | 45–60° {:6.1}/{:7.1} | 60–75° {:6.1}/{:8.1} (median/p95 m, n = {}/{}/{})",
            gcps.len(),
            all.1,
            all.2,
            bands[0].1,
            bands[0].2,
            bands[1].1,
            bands[1].2,
            bands[2].1,
            bands[2].2,
            bands[0].0,
            bands[1].0,
            bands[2].0
        );
        rows.push((label, all, below60));
    }
    let (r150, r500, u, d) = (rows[0].1, rows[1].1, rows[2].1, rows[3].1);
    // The far-field refinement pays at (at most) equal count.
    assert!(d.2 < u.2, "refined p95 {} vs uniform {}", d.2, u.2);
    assert!(dense.len() >= 1000);
    // Density wins, by a wide margin where it matters (p95).
    assert!(r500.1 < r150.1 && r500.2 < r150.2, "{rows:?}");
    assert!(
        d.1 < 0.5 * r500.1,
        "dense median {} vs random 500 {}",
        d.1,
        r500.1
    );
    assert!(
        d.2 < 0.25 * r500.2,
        "dense p95 {} vs random 500 {}",
        d.2,
        r500.2
    );
    // The issue's goal for an oblique 24–28 mm frame below 60°: median
    // ≤ 150 m, p95 ≤ 500 m (here with a perfect camera model, so the TPS
    // through the dense GCPs must meet it with room to spare).
    let d60 = rows[3].2;
    assert!(d60.1 <= 150.0 && d60.2 <= 500.0, "dense below 60°: {d60:?}");
    // With a camera 0.01° off in yaw the dense GCPs inherit its error (a
    // rotation about the vertical moves the ground by 0.01° × the distance
    // from nadir, ~90–260 m over this footprint): the model, not the
    // spline, then limits the accuracy.
    let y = rows[4].1;
    assert!(
        y.1 > 10.0 * d.1.max(1.0) && y.1 < 400.0,
        "yawed dense: {y:?}"
    );
}
