//! The acceptance tests of issue 4 item 2: known pointings recovered from
//! degraded renders through search + refinement, and the lens terms.

use std::sync::OnceLock;
use std::time::Instant;

use chrono::{DateTime, TimeZone, Utc};
use glam::DVec3;

use super::*;
use crate::camera::{Intrinsics, OrientationMode, Pointing};
use crate::earth::{EarthModel, Geodetic, haversine_m};
use crate::matcher::MatcherConfig;
use crate::orbit::{Ephemeris, default_max_gap};
use crate::orientation::search::{AngleRange, SearchConfig, prepare_photo, search};
use crate::orientation::ssim::GrayF32;
use crate::testing::splitmix64;
use crate::texture::Texture;

fn texture() -> &'static Texture {
    static T: OnceLock<Texture> = OnceLock::new();
    T.get_or_init(|| {
        Texture::load(&crate::testing::repo_data(
            "textures/BlackMarble_VIIRS_4096x2048.jpg",
        ))
        .unwrap()
    })
}

/// The matcher at the working size itself (no resizing inside).
fn matcher() -> &'static Matcher {
    static M: OnceLock<Matcher> = OnceLock::new();
    M.get_or_init(|| {
        Matcher::new(MatcherConfig {
            long_side: 0,
            ..MatcherConfig::default()
        })
        .unwrap()
    })
}

/// The time in `[from, from + 1 day)` (10 s steps) when the real ISS
/// sub-point is closest to (`lat_deg`, `lon_deg`), with the state then.
fn pass_over(lat_deg: f64, lon_deg: f64, from: DateTime<Utc>) -> (DateTime<Utc>, DVec3, DVec3) {
    let eph = Ephemeris::from_paths(&[crate::testing::repo_data(
        "tle/iss_25544_2017-01-21_2017-02-02_spacetrack.txt",
    )])
    .unwrap();
    let earth = EarthModel::Wgs84;
    let mut best = (f64::INFINITY, from);
    for i in 0..8640 {
        let t = from + chrono::Duration::seconds(10 * i);
        let s = eph.state_at(t, default_max_gap()).unwrap();
        let g = s.subpoint(&earth);
        let d = haversine_m(
            g.lat_rad,
            g.lon_rad,
            lat_deg.to_radians(),
            lon_deg.to_radians(),
        );
        if d < best.0 {
            best = (d, t);
        }
    }
    let s = eph.state_at(best.1, default_max_gap()).unwrap();
    let g = s.subpoint(&earth);
    eprintln!(
        "ISS over {:.2}°N {:.2}°E at {} ({:.0} km from the target), {:.0} km high",
        g.lat_deg(),
        g.lon_deg(),
        best.1,
        best.0 / 1e3,
        g.height_m / 1e3
    );
    // Over the region asked for (the passes of one day are ≤ ~1,200 km apart).
    assert!(best.0 < 1.2e6, "closest pass {} km away", best.0 / 1e3);
    (best.1, s.pos_ecef_m, s.vel_ecef_m_s)
}

fn uniform(state: &mut u64) -> f64 {
    (splitmix64(state) >> 11) as f64 / (1u64 << 53) as f64
}

/// A "photo" from a render: gamma 0.8, Gaussian blur σ = 1.2 px, a warm
/// tint (sodium lamps), uniform noise ±6 levels, JPEG quality 70.
fn degrade(render_gray: &image::GrayImage, seed: u64) -> RgbImage {
    let (w, h) = render_gray.dimensions();
    let gamma = image::GrayImage::from_fn(w, h, |x, y| {
        let v = render_gray.get_pixel(x, y).0[0] as f64 / 255.0;
        image::Luma([(v.powf(0.8) * 255.0).round() as u8])
    });
    let blurred = image::imageops::blur(&gamma, 1.2);
    let mut s = seed;
    let rgb = RgbImage::from_fn(w, h, |x, y| {
        let v = blurred.get_pixel(x, y).0[0] as f64;
        let mut px = [v, 0.85 * v, 0.6 * v];
        for c in &mut px {
            *c = (*c + (uniform(&mut s) - 0.5) * 12.0).clamp(0.0, 255.0);
        }
        image::Rgb([px[0] as u8, px[1] as u8, px[2] as u8])
    });
    let mut jpg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpg, 70)
        .encode_image(&rgb)
        .unwrap();
    image::load_from_memory(&jpg).unwrap().to_rgb8()
}

fn render_photo(scene: &Scene<'_>, truth: &CameraModel, w: u32, h: u32) -> RgbImage {
    let k = scene.intrinsics.resized(w, h);
    let cam = truth.camera(
        &k,
        &scene.earth,
        scene.position_ecef_m,
        scene.velocity_ecef_m_s,
    );
    let r = render(
        &cam,
        &scene.earth,
        scene.texture,
        None,
        &RenderOptions::default(),
    )
    .unwrap();
    degrade(&r.to_gray8(), 0x5eed)
}

fn errors_deg(a: &CameraModel, b: &CameraModel) -> [f64; 3] {
    [
        (a.pointing.yaw_rad - b.pointing.yaw_rad).to_degrees(),
        (a.pointing.pitch_rad - b.pointing.pitch_rad).to_degrees(),
        (a.pointing.roll_rad - b.pointing.roll_rad).to_degrees(),
    ]
}

fn print_rounds(rep: &RefineReport) {
    for (i, r) in rep.rounds.iter().enumerate() {
        let p = &r.model.pointing;
        eprintln!(
            "round {}: {} matches ({} RANSAC), {} observations, {} fit inliers, rms {:.2} px \
             (median {:.2}, p95 {:.2}); yaw {:.4}° pitch {:.4}° roll {:.4}° focal×{:.5} k1 {:.4}; \
             change {:.4}°",
            i + 1,
            r.matches,
            r.matcher_inliers,
            r.observations,
            r.inliers,
            r.rms_px,
            r.median_px,
            r.p95_px,
            p.yaw_rad.to_degrees(),
            p.pitch_rad.to_degrees(),
            p.roll_rad.to_degrees(),
            r.model.focal_scale,
            r.model.k1,
            r.change_deg
        );
    }
}

/// Issue 4 item 2: a degraded render of a known pointing (Alps / Po valley
/// at night, 28 mm, yaw, pitch and roll off any grid) is recovered within
/// 0.1° in yaw, pitch and roll from a start 10° away in yaw and pitch and
/// 4.6° in roll, by the SSIM search followed by the refinement.
#[test]
fn search_then_refine_recovers_a_degraded_render_within_a_tenth_of_a_degree() {
    let t0 = Instant::now();
    let (_, pos, vel) = pass_over(
        45.6,
        9.0,
        Utc.with_ymd_and_hms(2017, 1, 27, 0, 0, 0).unwrap(),
    );
    let scene = Scene {
        intrinsics: Intrinsics {
            width_px: 1536,
            height_px: 1024,
            focal_m: 0.028,
            sensor_width_m: 0.036,
            sensor_height_m: 0.024,
            k1: 0.0,
        },
        earth: EarthModel::Wgs84,
        position_ecef_m: pos,
        velocity_ecef_m_s: vel,
        texture: texture(),
    };
    let truth = CameraModel {
        pointing: Pointing::from_degrees(17.37, 41.73, 4.61, OrientationMode::North),
        focal_scale: 1.0,
        k1: 0.0,
    };
    let photo = render_photo(&scene, &truth, 1536, 1024);
    let start = Pointing::from_degrees(7.37, 31.73, 0.0, OrientationMode::North);

    // Coarse-to-fine SSIM search over a window around the start.
    let cfg = SearchConfig {
        mode: OrientationMode::North,
        yaw: AngleRange {
            min_deg: 7.37 - 12.0,
            max_deg: 7.37 + 12.0,
            step_deg: 4.0,
        },
        pitch: AngleRange {
            min_deg: 31.73 - 12.0,
            max_deg: 31.73 + 12.0,
            step_deg: 4.0,
        },
        roll: AngleRange {
            min_deg: -6.0,
            max_deg: 6.0,
            step_deg: 3.0,
        },
        fine_half_window_deg: [3.0, 3.0, 3.0],
        fine_step_deg: [1.0, 1.0, 1.0],
        // S = SSIM + α·N_matches, N counted by the real matcher on the three
        // best-SSIM candidates of each grid.
        alpha: 0.001,
        match_top_k: 3,
        render_long_side: 256,
    };
    let (ws, hs) = search_size(1536, 1024, cfg.render_long_side);
    let gray = image::DynamicImage::ImageRgb8(photo.clone()).to_luma8();
    let photo_search =
        image::imageops::resize(&photo, ws, hs, image::imageops::FilterType::Triangle);
    let match_calls = std::cell::Cell::new(0usize);
    let count_inliers = |render: &GrayF32| -> crate::Result<usize> {
        match_calls.set(match_calls.get() + 1);
        let g = image::GrayImage::from_fn(render.width as u32, render.height as u32, |x, y| {
            let v = render.data[y as usize * render.width + x as usize];
            image::Luma([(v.clamp(0.0, 1.0) * 255.0).round() as u8])
        });
        let rgb = image::DynamicImage::ImageLuma8(g).to_rgb8();
        Ok(matcher().match_images(&rgb, &photo_search)?.inlier_count)
    };
    let searched = search(
        &scene,
        &prepare_photo(&gray, ws, hs),
        &cfg,
        Some(&count_inliers),
    )
    .unwrap();
    let t_search = t0.elapsed().as_secs_f64();
    let from_search = CameraModel {
        pointing: searched.pointing(),
        ..CameraModel::nominal(start, &scene.intrinsics)
    };
    let e_search = errors_deg(&from_search, &truth);
    eprintln!(
        "search: {} renders, {} matcher calls in {t_search:.1} s, best {:?}, errors {e_search:.3?}°",
        searched.evaluations,
        match_calls.get(),
        searched.best
    );

    let opts = RefineOptions {
        render_long_side: 768,
        ..RefineOptions::default()
    };
    let t1 = Instant::now();
    let rep = refine_pointing(&scene, &photo, &from_search, matcher(), &opts).unwrap();
    print_rounds(&rep);
    let e = errors_deg(&rep.model, &truth);
    eprintln!(
        "refined errors yaw {:.4}° pitch {:.4}° roll {:.4}°, focal×{:.5}, σ {:?}; \
         refine {:.1} s, total {:.1} s",
        e[0],
        e[1],
        e[2],
        rep.model.focal_scale,
        rep.fit.sigmas,
        t1.elapsed().as_secs_f64(),
        t0.elapsed().as_secs_f64()
    );
    for (name, v) in ["yaw", "pitch", "roll"].iter().zip(e) {
        assert!(v.abs() < 0.1, "{name} error {v}°");
    }
    assert!((rep.model.focal_scale - 1.0).abs() < 2e-3);
    assert!(rep.rounds.len() >= 2, "at least one re-render");
    assert!(rep.fit.inlier_count >= 50);
    assert!(match_calls.get() >= 3, "the matcher scored the search");
}

/// A "photo" taken with k1 = −0.02 and a focal length 1.5 % longer than the
/// nominal 24 mm (US east coast at night): the refinement recovers both, and
/// the pointing, from a start 0.5° off with the nominal lens.
#[test]
fn refine_recovers_focal_scale_and_k1() {
    let t0 = Instant::now();
    let (_, pos, vel) = pass_over(
        39.0,
        -76.9,
        Utc.with_ymd_and_hms(2017, 1, 27, 0, 0, 0).unwrap(),
    );
    let scene = Scene {
        intrinsics: Intrinsics {
            width_px: 1536,
            height_px: 1024,
            focal_m: 0.024,
            sensor_width_m: 0.036,
            sensor_height_m: 0.024,
            k1: 0.0,
        },
        earth: EarthModel::Wgs84,
        position_ecef_m: pos,
        velocity_ecef_m_s: vel,
        texture: texture(),
    };
    let truth = CameraModel {
        pointing: Pointing::from_degrees(-38.3, 37.9, 2.7, OrientationMode::North),
        focal_scale: 1.015,
        k1: -0.02,
    };
    let photo = render_photo(&scene, &truth, 1536, 1024);
    let start = CameraModel {
        pointing: Pointing::from_degrees(-37.8, 37.5, 2.3, OrientationMode::North),
        focal_scale: 1.0,
        k1: 0.0,
    };
    let opts = RefineOptions {
        render_long_side: 768,
        fit_k1: true,
        ..RefineOptions::default()
    };
    let rep = refine_pointing(&scene, &photo, &start, matcher(), &opts).unwrap();
    print_rounds(&rep);
    let e = errors_deg(&rep.model, &truth);
    eprintln!(
        "errors yaw {:.4}° pitch {:.4}° roll {:.4}°, focal scale {:.5} (true 1.015), \
         k1 {:.4} (true −0.02), σ {:?}; {:.1} s",
        e[0],
        e[1],
        e[2],
        rep.model.focal_scale,
        rep.model.k1,
        rep.fit.sigmas,
        t0.elapsed().as_secs_f64()
    );
    assert!((rep.model.focal_scale - 1.015).abs() < 2e-3);
    assert!((rep.model.k1 + 0.02).abs() < 0.005);
    for (name, v) in ["yaw", "pitch", "roll"].iter().zip(e) {
        assert!(v.abs() < 0.1, "{name} error {v}°");
    }
}

#[test]
fn too_few_matches_is_a_clear_error() {
    // The photo is black: no keypoints, no matches.
    let g = Geodetic::from_degrees(40.0, -75.0, 415_000.0);
    let scene = Scene {
        intrinsics: Intrinsics {
            width_px: 384,
            height_px: 256,
            focal_m: 0.028,
            sensor_width_m: 0.036,
            sensor_height_m: 0.024,
            k1: 0.0,
        },
        earth: EarthModel::Wgs84,
        position_ecef_m: EarthModel::Wgs84.to_ecef(g),
        velocity_ecef_m_s: DVec3::new(0.0, 0.0, 7660.0),
        texture: texture(),
    };
    let photo = RgbImage::new(384, 256);
    let start = CameraModel {
        pointing: Pointing::from_degrees(10.0, 40.0, 0.0, OrientationMode::North),
        focal_scale: 1.0,
        k1: 0.0,
    };
    let e = refine_pointing(
        &scene,
        &photo,
        &start,
        matcher(),
        &RefineOptions {
            render_long_side: 384,
            ..RefineOptions::default()
        },
    )
    .unwrap_err();
    let m = e.to_string();
    assert!(matches!(e, Error::NoData { .. }), "{m}");
    assert!(
        m.contains("only 0 usable matches") && m.contains("at least 12"),
        "{m}"
    );
    // Bad options are refused before any work.
    let e = refine_pointing(
        &scene,
        &photo,
        &start,
        matcher(),
        &RefineOptions {
            max_rounds: 0,
            ..RefineOptions::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("max_rounds"));
}

#[test]
fn ground_observations_scale_filter_and_skip_the_sky() {
    let earth = EarthModel::Wgs84;
    let g = Geodetic::from_degrees(40.0, -75.0, 415_000.0);
    let k = Intrinsics {
        width_px: 400,
        height_px: 300,
        focal_m: 0.024,
        sensor_width_m: 0.036,
        sensor_height_m: 0.024,
        k1: 0.0,
    };
    // Pitch 60° with a 24 mm lens: the top rows see the sky.
    let cam = CameraModel::nominal(
        Pointing::from_degrees(0.0, 60.0, 0.0, OrientationMode::North),
        &k,
    )
    .camera(&k, &earth, earth.to_ecef(g), DVec3::new(0.0, 0.0, 7660.0));
    let m = |rx: f64, ry: f64, inlier: bool| crate::matcher::Match {
        photo_xy: (rx + 1.0, ry - 2.0),
        render_xy: (rx, ry),
        score: 0.9,
        inlier,
    };
    let matches = [
        m(200.5, 250.5, true),
        m(10.5, 0.5, true),
        m(100.5, 200.5, false),
    ];
    let all = ground_observations(&cam, &earth, None, &matches, (4.0, 3.0), false);
    assert_eq!(all.len(), 2, "the sky pixel is skipped");
    assert_eq!(all[0].photo_px, (201.5 * 4.0, 248.5 * 3.0));
    // The ground point is on the ellipsoid and projects back to the render pixel.
    let h = earth.to_geodetic(all[0].ground_ecef_m).height_m;
    assert!(h.abs() < 1e-3, "{h} m");
    let (u, v) = cam.project_ecef(all[0].ground_ecef_m).unwrap();
    assert!((u - 200.5).abs() < 1e-6 && (v - 250.5).abs() < 1e-6);
    let inl = ground_observations(&cam, &earth, None, &matches, (1.0, 1.0), true);
    assert_eq!(inl.len(), 1);
}

/// A camera 400 km above (lat 40°, lon −90°), 1600 × 1066 px on a full-frame
/// sensor with a `focal_mm` lens, `pitch_deg` off nadir towards north.
fn scale_camera(focal_mm: f64, pitch_deg: f64) -> Camera {
    let earth = EarthModel::Wgs84;
    let pos = earth.to_ecef(Geodetic {
        lat_rad: 40f64.to_radians(),
        lon_rad: (-90f64).to_radians(),
        height_m: 400e3,
    });
    let vel = DVec3::Z.cross(pos).normalize() * 7660.0;
    let k = Intrinsics {
        width_px: 1600,
        height_px: 1066,
        focal_m: focal_mm * 1e-3,
        sensor_width_m: 0.0359,
        sensor_height_m: 0.0239,
        k1: 0.0,
    };
    Camera::place(
        k,
        &earth,
        pos,
        vel,
        &Pointing::from_degrees(0.0, pitch_deg, 0.0, OrientationMode::North),
    )
}

#[test]
fn texel_photo_px_matches_the_nadir_geometry_and_scales_with_texel_and_focal() {
    let earth = EarthModel::Wgs84;
    // 0.05° texels ≈ 5.6 km on the ground; at nadir from 400 km with a
    // 50 mm lens (1600 px over a 39.5° field of view, ≈ 2322 px/rad) one
    // texel is ≈ 5.6 km / 400 km · 2322 ≈ 32 px; the median slant range over
    // the frame is a little longer than the 400 km at its centre.
    let texel = 0.05f64.to_radians();
    let cam = scale_camera(50.0, 0.0);
    let px = texel_photo_px(&cam, &earth, texel).unwrap();
    let (a, _) = earth.semi_axes_m();
    let px_per_rad = 1600.0 / (2.0 * (0.5 * 0.0359 / 0.050f64).atan());
    let (near, far) = (400e3, 420e3);
    let bounds = (texel * a / far * px_per_rad, texel * a / near * px_per_rad);
    assert!(px > bounds.0 && px < bounds.1, "{px} not in {bounds:?}");
    // Half the texel, half the pixels; twice the focal length, about twice.
    let half = texel_photo_px(&cam, &earth, texel / 2.0).unwrap();
    assert!((half / px - 0.5).abs() < 1e-9, "{half} {px}");
    let long = texel_photo_px(&scale_camera(100.0, 0.0), &earth, texel).unwrap();
    assert!((long / px - 2.0).abs() < 0.1, "{long} {px}");
    // Looking 55° off nadir the ground is further: fewer pixels per texel.
    let oblique = texel_photo_px(&scale_camera(50.0, 55.0), &earth, texel).unwrap();
    assert!(oblique < 0.75 * px, "{oblique} {px}");
    // A camera that sees no ground, or no texel, has no answer.
    let sky = texel_photo_px(&scale_camera(50.0, 120.0), &earth, texel);
    assert!(sky.is_none(), "{sky:?}");
    assert!(texel_photo_px(&cam, &earth, 0.0).is_none());
    assert!(texel_photo_px(&cam, &earth, f64::NAN).is_none());
}

#[test]
fn matching_long_side_gives_a_texel_its_detector_pixels_within_the_bounds() {
    let earth = EarthModel::Wgs84;
    let cam = scale_camera(50.0, 0.0);
    // A texel of ≈ 31 photo px wants 1600 · 2.5 / 31 ≈ 130 px: the floor.
    let coarse = 0.05f64.to_radians();
    assert_eq!(
        matching_long_side(&cam, &earth, coarse, 1024),
        MIN_MATCH_LONG_SIDE
    );
    // A texel of ≈ 4 photo px wants ≈ 1000 px.
    let fine = coarse / 8.0;
    let px = texel_photo_px(&cam, &earth, fine).unwrap();
    let want = (MATCH_PX_PER_TEXEL * 1600.0 / px).round() as u32;
    assert!((900..=1100).contains(&want), "{want}");
    assert_eq!(matching_long_side(&cam, &earth, fine, 2048), want);
    // Capped by the caller's size and by the image.
    assert_eq!(matching_long_side(&cam, &earth, fine, 640), 640);
    assert_eq!(matching_long_side(&cam, &earth, fine / 100.0, 4096), 1600);
    // Without a texel (or any ground) the cap serves.
    assert_eq!(matching_long_side(&cam, &earth, 0.0, 1024), 1024);
}
