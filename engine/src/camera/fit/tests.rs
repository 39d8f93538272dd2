use super::*;
use crate::earth::{Enu, Geodetic};
use crate::raycast::intersect;
use crate::testing::splitmix64;

/// Nikon D3S with a 24 mm lens (the wide case, where k1 matters).
fn d3s_24mm() -> Intrinsics {
    Intrinsics {
        width_px: 4256,
        height_px: 2832,
        focal_m: 0.024,
        sensor_width_m: 0.036,
        sensor_height_m: 0.0239,
        k1: 0.0,
    }
}

fn uniform(state: &mut u64) -> f64 {
    (splitmix64(state) >> 11) as f64 / (1u64 << 53) as f64
}

/// Standard normal by Box–Muller.
fn gauss(state: &mut u64) -> f64 {
    let u1 = uniform(state).max(1e-300);
    let u2 = uniform(state);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// `n` observations of `cam`: random pixels ray-cast to the ground, photo
/// pixels with Gaussian noise of `noise_px` per coordinate; a fraction
/// `outliers` replaced by a random pixel at least 30 px away. Returns the
/// observations and which ones are outliers.
fn observe(
    cam: &Camera,
    earth: &EarthModel,
    n: usize,
    noise_px: f64,
    outliers: f64,
    seed: u64,
) -> (Vec<Observation>, Vec<bool>) {
    let mut s = seed;
    let (w, h) = (
        cam.intrinsics.width_px as f64,
        cam.intrinsics.height_px as f64,
    );
    let mut obs = Vec::new();
    let mut bad = Vec::new();
    while obs.len() < n {
        let (px, py) = (uniform(&mut s) * w, uniform(&mut s) * h);
        let Some(g) = intersect(earth, cam.position_ecef_m, cam.ray_dir_ecef(px, py)) else {
            continue;
        };
        let is_bad = uniform(&mut s) < outliers;
        let photo_px = if is_bad {
            loop {
                let q = (uniform(&mut s) * w, uniform(&mut s) * h);
                if (q.0 - px).hypot(q.1 - py) > 30.0 {
                    break q;
                }
            }
        } else {
            (px + noise_px * gauss(&mut s), py + noise_px * gauss(&mut s))
        };
        obs.push(Observation {
            photo_px,
            ground_ecef_m: g,
        });
        bad.push(is_bad);
    }
    (obs, bad)
}

/// 415 km over the US east coast, moving north-east.
fn station() -> (DVec3, DVec3) {
    let earth = EarthModel::Wgs84;
    let g = Geodetic::from_degrees(38.9, -74.2, 415_000.0);
    let enu = Enu::at(g.lat_rad, g.lon_rad);
    (
        earth.to_ecef(g),
        (enu.north * 0.7 + enu.east * 0.714) * 7660.0,
    )
}

#[test]
fn recovers_pose_focal_and_k1_with_outliers() {
    let earth = EarthModel::Wgs84;
    let nominal = d3s_24mm();
    let (pos, vel) = station();
    let truth = CameraModel {
        pointing: Pointing::from_degrees(23.37, 41.73, 4.61, OrientationMode::North),
        focal_scale: 1.0123,
        k1: -0.031,
    };
    let cam = truth.camera(&nominal, &earth, pos, vel);
    let (obs, bad) = observe(&cam, &earth, 600, 0.5, 0.1, 7);
    let start = CameraModel {
        pointing: Pointing::from_degrees(27.37, 38.73, 1.61, OrientationMode::North),
        focal_scale: 1.0,
        k1: 0.0,
    };
    let opts = FitOptions {
        fit_k1: true,
        ..FitOptions::default()
    };
    let state = |_: usize, _: f64| Ok((pos, vel));
    let r = fit_camera(&nominal, &earth, &state, &[obs], &start, &opts).unwrap();
    let m = &r.model;
    let e_yaw = (m.pointing.yaw_rad - truth.pointing.yaw_rad).to_degrees();
    let e_pitch = (m.pointing.pitch_rad - truth.pointing.pitch_rad).to_degrees();
    let e_roll = (m.pointing.roll_rad - truth.pointing.roll_rad).to_degrees();
    eprintln!(
        "errors: yaw {e_yaw:.5}° pitch {e_pitch:.5}° roll {e_roll:.5}° focal {:.2e} k1 {:.2e}; \
         σ {:?}; rms {:.3} px, median {:.3}, p95 {:.3}, {} of {} inliers, {} iterations",
        m.focal_scale - truth.focal_scale,
        m.k1 - truth.k1,
        r.sigmas,
        r.rms_px,
        r.median_px,
        r.p95_px,
        r.inlier_count,
        r.observation_count,
        r.iterations
    );
    assert!(r.converged);
    assert!(e_yaw.abs() < 0.02 && e_pitch.abs() < 0.02 && e_roll.abs() < 0.02);
    assert!((m.focal_scale - truth.focal_scale).abs() < 1e-3);
    assert!((m.k1 - truth.k1).abs() < 0.005);
    // Every gross outlier is flagged; (almost) no good point is lost: a
    // 2-D Gaussian of σ = 0.5 px exceeds 3 px with probability e^−18.
    let flags = &r.inliers[0];
    let caught = flags.iter().zip(&bad).filter(|(i, b)| **b && !**i).count();
    let n_bad = bad.iter().filter(|b| **b).count();
    let lost = flags.iter().zip(&bad).filter(|(i, b)| !**b && !**i).count();
    assert!(n_bad > 30, "{n_bad} outliers");
    assert_eq!(caught, n_bad, "outliers flagged");
    assert_eq!(lost, 0, "good points flagged as outliers");
    // Rayleigh with σ = 0.5 px: rms √2·0.5 = 0.71, median 0.59 px.
    assert!((r.rms_px - 0.707).abs() < 0.08, "{}", r.rms_px);
    assert!((r.sigma0_px - 0.5).abs() < 0.06, "{}", r.sigma0_px);
    // The reported σ are consistent with the errors (3σ).
    assert!(e_yaw.abs() < 3.0 * r.sigmas.yaw_deg + 1e-4);
    assert!(e_pitch.abs() < 3.0 * r.sigmas.pitch_deg + 1e-4);
    assert_eq!(r.cameras.len(), 1);
    assert_eq!(r.parameters.len(), 5);
    assert_eq!(r.covariance.len(), 25);
}

#[test]
fn cauchy_loss_also_recovers_the_pose() {
    let earth = EarthModel::Wgs84;
    let nominal = d3s_24mm();
    let (pos, vel) = station();
    let truth = CameraModel {
        pointing: Pointing::from_degrees(-61.2, 33.4, -2.2, OrientationMode::North),
        focal_scale: 0.994,
        k1: 0.0,
    };
    let cam = truth.camera(&nominal, &earth, pos, vel);
    let (obs, _) = observe(&cam, &earth, 300, 0.5, 0.1, 11);
    let start = CameraModel {
        pointing: Pointing::from_degrees(-61.0, 33.0, -2.0, OrientationMode::North),
        ..truth
    };
    let opts = FitOptions {
        loss: RobustLoss::Cauchy,
        ..FitOptions::default()
    };
    let state = |_: usize, _: f64| Ok((pos, vel));
    let r = fit_camera(&nominal, &earth, &state, &[obs], &start, &opts).unwrap();
    let e = r.model.max_angle_change_deg(&truth);
    assert!(e < 0.02, "{e}°");
    assert!((r.model.focal_scale - truth.focal_scale).abs() < 1e-3);
}

fn ephemeris() -> crate::orbit::Ephemeris {
    crate::orbit::Ephemeris::from_paths(&[crate::testing::repo_data(
        "tle/iss_25544_2017-01-21_2017-02-02_spacetrack.txt",
    )])
    .unwrap()
}

#[test]
fn timelapse_recovers_the_clock_offset() {
    use chrono::TimeZone;
    let earth = EarthModel::Wgs84;
    let nominal = Intrinsics {
        focal_m: 0.028,
        ..d3s_24mm()
    };
    let eph = ephemeris();
    let t0 = chrono::Utc.with_ymd_and_hms(2017, 1, 27, 3, 10, 0).unwrap();
    let times: Vec<_> = (0..4)
        .map(|i| t0 + chrono::Duration::seconds(10 * i))
        .collect();
    let state = |f: usize, dt: f64| -> Result<(DVec3, DVec3)> {
        let t = times
            .get(f)
            .ok_or_else(|| Error::param("frame", format!("{f}")))?;
        let s = eph.state_at(
            *t + chrono::Duration::nanoseconds((dt * 1e9).round() as i64),
            crate::orbit::default_max_gap(),
        )?;
        Ok((s.pos_ecef_m, s.vel_ecef_m_s))
    };
    let dt_true = 2.5;
    let truth = CameraModel {
        pointing: Pointing::from_degrees(12.3, 47.1, 3.2, OrientationMode::Forward),
        focal_scale: 1.0,
        k1: 0.0,
    };
    let frames: Vec<Vec<Observation>> = (0..times.len())
        .map(|f| {
            let (p, v) = state(f, dt_true).unwrap();
            let cam = truth.camera(&nominal, &earth, p, v);
            observe(&cam, &earth, 300, 0.5, 0.1, 100 + f as u64).0
        })
        .collect();
    let start = CameraModel {
        pointing: Pointing::from_degrees(14.3, 45.1, 2.2, OrientationMode::Forward),
        ..truth
    };
    let opts = FitOptions {
        fit_clock: true,
        ..FitOptions::default()
    };
    let r = fit_camera(&nominal, &earth, &state, &frames, &start, &opts).unwrap();
    let sigma = r.sigmas.clock_offset_s.unwrap();
    let e_angle = r.model.max_angle_change_deg(&truth);
    eprintln!(
        "clock offset {:.4} s (true {dt_true}), σ {sigma:.4} s; angle error {e_angle:.5}°, \
         focal error {:.2e}, σ {:?}, rms {:.3} px, {} of {} inliers",
        r.clock_offset_s,
        r.model.focal_scale - 1.0,
        r.sigmas,
        r.rms_px,
        r.inlier_count,
        r.observation_count
    );
    assert!(r.converged);
    assert!(sigma < 0.5, "σ(dt) = {sigma} s");
    assert!(
        (r.clock_offset_s - dt_true).abs() < 3.0 * sigma,
        "{} vs {dt_true} ± {sigma}",
        r.clock_offset_s
    );
    assert!(e_angle < 0.05, "{e_angle}°");
    assert_eq!(r.cameras.len(), 4);
    assert_eq!(r.inliers.len(), 4);
    // The fitted cameras are where the photo cameras were.
    for (f, c) in r.cameras.iter().enumerate() {
        let (p, _) = state(f, dt_true).unwrap();
        assert!(
            (c.position_ecef_m - p).length() < 3.0 * sigma * 7700.0,
            "frame {f}"
        );
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let earth = EarthModel::Wgs84;
    let nominal = d3s_24mm();
    let (pos, vel) = station();
    let state = |_: usize, _: f64| Ok((pos, vel));
    let model = CameraModel {
        pointing: Pointing::from_degrees(10.0, 40.0, 0.0, OrientationMode::North),
        focal_scale: 1.0,
        k1: 0.0,
    };
    let opts = FitOptions::default();
    let cam = model.camera(&nominal, &earth, pos, vel);
    let (obs, _) = observe(&cam, &earth, 50, 0.5, 0.0, 3);
    let one = vec![obs.clone()];
    let msg = |r: Result<FitReport>| r.err().map(|e| e.to_string()).unwrap_or_default();

    // No observations at all.
    let e = fit_camera(&nominal, &earth, &state, &[vec![], vec![]], &model, &opts);
    assert!(matches!(e, Err(Error::NoData { .. })));
    assert!(msg(e).contains("no observations"));
    // Fewer observations than parameters (yaw, pitch, roll, focal = 4).
    let e = fit_camera(
        &nominal,
        &earth,
        &state,
        &[obs[..3].to_vec()],
        &model,
        &opts,
    );
    assert!(matches!(e, Err(Error::NoData { .. })));
    assert!(msg(e).contains("3 observations cannot determine 4"));
    // Degenerate: the same point twenty times determines two of four parameters.
    let same = vec![obs[0]; 20];
    let e = fit_camera(&nominal, &earth, &state, &[same], &model, &opts);
    let m = msg(e);
    assert!(
        m.contains("degenerate geometry") && m.contains("do not determine"),
        "{m}"
    );
    // Degenerate: k1 with all points on the optical axis' pixel is not determined.
    let centre = (
        0.5 * nominal.width_px as f64,
        0.5 * nominal.height_px as f64,
    );
    let g = intersect(&earth, pos, cam.ray_dir_ecef(centre.0, centre.1)).unwrap();
    let on_axis: Vec<Observation> = (0..10)
        .map(|_| Observation {
            photo_px: centre,
            ground_ecef_m: g,
        })
        .collect();
    let with_k1 = FitOptions {
        fit_k1: true,
        ..opts
    };
    let m = msg(fit_camera(
        &nominal,
        &earth,
        &state,
        &[on_axis],
        &model,
        &with_k1,
    ));
    assert!(m.contains("k1"), "{m}");
    // Non-finite observation and start.
    let mut nan = obs.clone();
    nan[7].photo_px.1 = f64::NAN;
    let e = fit_camera(&nominal, &earth, &state, &[nan], &model, &opts);
    assert!(matches!(e, Err(Error::Parameter { .. })));
    assert!(msg(e).contains("observation 7"));
    let mut bad_start = model;
    bad_start.pointing.pitch_rad = f64::INFINITY;
    let e = fit_camera(&nominal, &earth, &state, &one, &bad_start, &opts);
    assert!(matches!(e, Err(Error::Parameter { .. })));
    let e = fit_camera(
        &nominal,
        &earth,
        &state,
        &one,
        &CameraModel {
            focal_scale: 0.0,
            ..model
        },
        &opts,
    );
    assert!(msg(e).contains("focal_scale"));
    // Bad options.
    let e = fit_camera(
        &nominal,
        &earth,
        &state,
        &one,
        &model,
        &FitOptions {
            outlier_px: f64::NAN,
            ..opts
        },
    );
    assert!(msg(e).contains("outlier_px"));
    // A start looking up, away from every point.
    let away = CameraModel {
        pointing: Pointing::from_degrees(10.0, 180.0, 0.0, OrientationMode::North),
        ..model
    };
    let m = msg(fit_camera(&nominal, &earth, &state, &one, &away, &opts));
    assert!(m.contains("in front of the start camera"), "{m}");
    // The caller's state error comes through; a non-finite state is refused.
    let failing = |_: usize, _: f64| -> Result<(DVec3, DVec3)> {
        Err(Error::no_data("no element set near frame 0"))
    };
    let m = msg(fit_camera(&nominal, &earth, &failing, &one, &model, &opts));
    assert!(m.contains("no element set"), "{m}");
    let nan_state = |_: usize, _: f64| Ok((DVec3::NAN, vel));
    let m = msg(fit_camera(
        &nominal, &earth, &nan_state, &one, &model, &opts,
    ));
    assert!(m.contains("station state"), "{m}");
    // All observations far off (wrong ground points): no inliers, an error not a panic.
    let scrambled: Vec<Observation> = obs
        .iter()
        .enumerate()
        .map(|(i, o)| Observation {
            photo_px: ((i * 997 % 4256) as f64, (i * 611 % 2832) as f64),
            ..*o
        })
        .collect();
    let r = fit_camera(&nominal, &earth, &state, &[scrambled], &model, &opts);
    if let Ok(r) = &r {
        // If something fits, it must at least say how few points agree.
        assert!(r.inlier_count < 50);
    }
}

#[test]
fn per_frame_fit_seeded_by_the_previous_frame() {
    // A single frame, no clock: the per-frame mode of the georeferencing.
    let earth = EarthModel::Wgs84;
    let nominal = d3s_24mm();
    let (pos, vel) = station();
    let truth = CameraModel {
        pointing: Pointing::from_degrees(101.7, 52.3, -4.1, OrientationMode::North),
        focal_scale: 1.0,
        k1: 0.0,
    };
    let cam = truth.camera(&nominal, &earth, pos, vel);
    let (obs, _) = observe(&cam, &earth, 200, 0.3, 0.0, 5);
    let state = |_: usize, _: f64| Ok((pos, vel));
    let seed = CameraModel {
        pointing: Pointing::from_degrees(101.0, 52.0, -4.0, OrientationMode::North),
        ..truth
    };
    let r = fit_camera(
        &nominal,
        &earth,
        &state,
        &[obs],
        &seed,
        &FitOptions::default(),
    )
    .unwrap();
    assert!(r.model.max_angle_change_deg(&truth) < 0.01);
    assert_eq!(r.inlier_count, 200);
    assert!(r.sigmas.clock_offset_s.is_none() && r.sigmas.k1.is_none());
    assert!(r.p95_px < 1.5 && r.median_px < r.p95_px);
}
