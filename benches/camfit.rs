//! Physical camera fit (`issgeo::camera::fit::fit_camera`) on 2,000
//! observations: one frame with yaw, pitch, roll, focal scale and k1 from a
//! start 2° off (10 % gross outliers, 0.5 px noise), and a 4-frame timelapse
//! with the same five parameters plus one clock offset through SGP4.
//!
//! Run: `cargo bench --bench camfit -- --warm-up-time 1 --measurement-time 5`

use std::hint::black_box;

use chrono::{Duration, TimeZone, Utc};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use glam::DVec3;
use issgeo::Result;
use issgeo::camera::fit::{CameraModel, FitOptions, Observation, fit_camera};
use issgeo::camera::{Camera, Intrinsics, OrientationMode, Pointing};
use issgeo::earth::{EarthModel, Enu, Geodetic};
use issgeo::orbit::{Ephemeris, default_max_gap};
use issgeo::raycast::intersect;
use issgeo::testing::{repo_data, splitmix64};

const N: usize = 2000;

fn uniform(s: &mut u64) -> f64 {
    (splitmix64(s) >> 11) as f64 / (1u64 << 53) as f64
}

/// `n` observations of `cam`: 0.5 px noise (sum of uniforms), 10 % outliers.
fn observe(cam: &Camera, earth: &EarthModel, n: usize, seed: u64) -> Vec<Observation> {
    let mut s = seed;
    let (w, h) = (
        cam.intrinsics.width_px as f64,
        cam.intrinsics.height_px as f64,
    );
    let mut obs = Vec::with_capacity(n);
    while obs.len() < n {
        let (px, py) = (uniform(&mut s) * w, uniform(&mut s) * h);
        let Some(g) = intersect(earth, cam.position_ecef_m, cam.ray_dir_ecef(px, py)) else {
            continue;
        };
        let noise = |s: &mut u64| (uniform(s) + uniform(s) + uniform(s) - 1.5) * 1.0;
        let photo_px = if uniform(&mut s) < 0.1 {
            (uniform(&mut s) * w, uniform(&mut s) * h)
        } else {
            (px + noise(&mut s), py + noise(&mut s))
        };
        obs.push(Observation {
            photo_px,
            ground_ecef_m: g,
        });
    }
    obs
}

fn bench(c: &mut Criterion) {
    let earth = EarthModel::Wgs84;
    let nominal = Intrinsics {
        width_px: 4256,
        height_px: 2832,
        focal_m: 0.024,
        sensor_width_m: 0.036,
        sensor_height_m: 0.0239,
        k1: 0.0,
    };
    let truth = CameraModel {
        pointing: Pointing::from_degrees(23.37, 41.73, 4.61, OrientationMode::Forward),
        focal_scale: 1.0123,
        k1: -0.031,
    };
    let start = CameraModel {
        pointing: Pointing::from_degrees(25.37, 39.73, 2.61, OrientationMode::Forward),
        focal_scale: 1.0,
        k1: 0.0,
    };
    let opts = FitOptions {
        fit_k1: true,
        ..FitOptions::default()
    };

    // One frame.
    let g = Geodetic::from_degrees(38.9, -74.2, 415_000.0);
    let enu = Enu::at(g.lat_rad, g.lon_rad);
    let (pos, vel) = (earth.to_ecef(g), (enu.north + enu.east) * 5416.0);
    let obs = vec![observe(
        &truth.camera(&nominal, &earth, pos, vel),
        &earth,
        N,
        1,
    )];
    let fixed = |_: usize, _: f64| -> Result<(DVec3, DVec3)> { Ok((pos, vel)) };

    // Four frames 10 s apart through SGP4, photo clock 2.5 s late.
    let eph = match Ephemeris::from_paths(&[repo_data(
        "tle/iss_25544_2017-01-21_2017-02-02_spacetrack.txt",
    )]) {
        Ok(e) => e,
        Err(e) => panic!("bench TLE: {e}"),
    };
    let t0 = Utc.with_ymd_and_hms(2017, 1, 27, 3, 10, 0).unwrap();
    let sgp4 = |f: usize, dt: f64| -> Result<(DVec3, DVec3)> {
        let t = t0
            + Duration::seconds(10 * f as i64)
            + Duration::nanoseconds((dt * 1e9).round() as i64);
        let s = eph.state_at(t, default_max_gap())?;
        Ok((s.pos_ecef_m, s.vel_ecef_m_s))
    };
    let frames: Vec<Vec<Observation>> = (0..4)
        .map(|f| {
            let (p, v) = match sgp4(f, 2.5) {
                Ok(s) => s,
                Err(e) => panic!("{e}"),
            };
            observe(
                &truth.camera(&nominal, &earth, p, v),
                &earth,
                N / 4,
                10 + f as u64,
            )
        })
        .collect();
    let clock = FitOptions {
        fit_clock: true,
        ..opts
    };

    let mut g = c.benchmark_group("camfit");
    g.throughput(Throughput::Elements(N as u64));
    g.sample_size(20);
    g.bench_function("fit_camera_2000obs_5params", |b| {
        b.iter(|| {
            black_box(fit_camera(
                &nominal,
                &earth,
                &fixed,
                black_box(&obs),
                &start,
                &opts,
            ))
            .map(|r| r.iterations)
        })
    });
    g.bench_function("fit_camera_2000obs_4frames_6params_sgp4", |b| {
        b.iter(|| {
            black_box(fit_camera(
                &nominal,
                &earth,
                &sgp4,
                black_box(&frames),
                &start,
                &clock,
            ))
            .map(|r| r.iterations)
        })
    });
    g.finish();
    // Print what one run reaches, so the bench doubles as a sanity check.
    for (name, r) in [
        (
            "1 frame",
            fit_camera(&nominal, &earth, &fixed, &obs, &start, &opts),
        ),
        (
            "4 frames + clock",
            fit_camera(&nominal, &earth, &sgp4, &frames, &start, &clock),
        ),
    ] {
        match r {
            Ok(r) => eprintln!(
                "{name}: {} iterations, converged {}, {} of {} inliers, rms {:.3} px, \
                 clock {:.4} ± {:.4} s",
                r.iterations,
                r.converged,
                r.inlier_count,
                r.observation_count,
                r.rms_px,
                r.clock_offset_s,
                r.sigmas.clock_offset_s.unwrap_or(0.0)
            ),
            Err(e) => eprintln!("{name}: {e}"),
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
