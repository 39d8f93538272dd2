//! Tests of the hard generator on the committed fixtures: the north-Italy
//! cut of the regional crop (`data/textures/BlackMarble_VIIRS_z8_north_italy_0.005deg.jpg`),
//! the bundled 4096×2048 global texture and the bundled 12-day TLE slice.

use std::sync::Arc;

use super::composite::tests::{FIXTURE_BOUNDS, FIXTURE_CROP};
use super::*;
use crate::testing::repo_data;

fn ephemeris() -> Ephemeris {
    Ephemeris::from_paths(&[repo_data(
        "tle/iss_25544_2017-01-21_2017-02-02_spacetrack.txt",
    )])
    .unwrap()
}

fn fixture_region() -> RegionChoice {
    RegionChoice {
        name: "north_italy".into(),
        bounds: FIXTURE_BOUNDS,
        path: repo_data(FIXTURE_CROP),
    }
}

fn global_path() -> PathBuf {
    repo_data("textures/BlackMarble_VIIRS_4096x2048.jpg")
}

fn fixture_texture() -> PhotoTexture {
    let reg = RegionalTexture::load(&repo_data(FIXTURE_CROP), FIXTURE_BOUNDS).unwrap();
    let global = load_global_lights(&global_path()).unwrap();
    PhotoTexture::new(
        Arc::new(reg),
        Arc::new(global),
        PhotoTexture::DEFAULT_FEATHER_DEG,
    )
    .unwrap()
}

/// A planned scene made tame where a test needs it: `w` px wide, no
/// clouds, lightning, structure or moon, and the given lens.
fn tame(mut plan: ScenePlan, w: u32, lens: BrownLens) -> ScenePlan {
    let p = &mut plan.params;
    p.width_px = w;
    p.height_px = (w as f64 / 1.5 / 2.0).round() as u32 * 2;
    p.lens = lens;
    p.clouds = None;
    p.lightning_max_flashes = None;
    p.structure_corner = None;
    p.moon = 0.0;
    plan
}

/// Linear light of an sRGB 8-bit photo pixel after undoing the tone curve
/// (`1 − e^−x`), summed over the channels.
fn linear(img: &image::RgbImage, x: u32, y: u32) -> f64 {
    img.get_pixel(x, y)
        .0
        .iter()
        .map(|&c| {
            let t = crate::texture::srgb::srgb_to_linear(c as f64 / 255.0).min(0.999);
            -(1.0 - t).ln()
        })
        .sum()
}

/// The texture side of the composite: inside the crop it is the crop,
/// outside exactly the global texture, and over the feather a linear mix
/// of the two (on the real fixtures).
#[test]
fn composite_of_the_fixtures_uses_crop_inside_global_outside_and_feathers() {
    let tex = fixture_texture();
    let fp = 1e-5;
    let at = |lat: f64, lon: f64| {
        let (la, lo) = (f64::to_radians(lat), f64::to_radians(lon));
        (
            tex.sample(la, lo, fp),
            tex.regional.sample(la, lo, fp),
            tex.global.sample(la, lo, fp),
        )
    };
    // Outside (Lyon, Rome, the Adriatic): the global texture, bit for bit.
    for (lat, lon) in [(45.76, 4.84), (41.9, 12.5), (44.0, 13.5)] {
        let (c, _, g) = at(lat, lon);
        assert_eq!(c, g, "{lat},{lon}");
    }
    // Rome is lit in the global texture.
    assert!(at(41.9, 12.5).2 > 0.2);
    // Inside: the crop, bit for bit; Milan lit.
    let (c, r, _) = at(45.464, 9.19);
    assert_eq!(c, r);
    assert!(c > 0.5, "Milan {c}");
    // Across the south edge near Genoa (lat 43 … 43.25): linear weights.
    let b = FIXTURE_BOUNDS;
    for k in 0..=10 {
        let lat = b.lat0_deg + 0.025 * k as f64;
        let (c, r, g) = at(lat, 8.9);
        let w = (0.025 * k as f64 / PhotoTexture::DEFAULT_FEATHER_DEG).min(1.0) as f32;
        assert!(
            (c - (w * r + (1.0 - w) * g)).abs() < 1e-6,
            "lat {lat}: {c} vs {r}/{g}"
        );
        assert!(
            (tex.crop_weight(lat.to_radians(), 8.9f64.to_radians()) - w as f64).abs() < 1e-6,
            "weight at {lat}"
        );
    }
    // The crop is finer than the global texture: it holds more structure
    // (variance of the lights over a 1°×1° box around Milan).
    let var = |f: &dyn Fn(f64, f64) -> f32| {
        let v: Vec<f64> = (0..100)
            .flat_map(|i| (0..100).map(move |j| (45.0 + 0.01 * i as f64, 8.7 + 0.01 * j as f64)))
            .map(|(la, lo)| f(la, lo) as f64)
            .collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64
    };
    let vr = var(&|la, lo| tex.regional.sample(la.to_radians(), lo.to_radians(), fp));
    let vg = var(&|la, lo| tex.global.sample(la.to_radians(), lo.to_radians(), fp));
    assert!(vr > 1.3 * vg, "crop {vr} vs global {vg}");
}

/// The centroid of a city's lights in the texture, projected through the
/// true camera (k1, k2 and an 8 px principal-point offset), is where the
/// city's light is in the render; the pipeline's camera model (no k2, no
/// offset) puts it pixels away.
#[test]
fn a_lit_city_of_the_crop_appears_where_the_truth_camera_puts_it() {
    let eph = ephemeris();
    let g = HardGenerator::new(&eph, vec![fixture_region()], SamplerOptions::default()).unwrap();
    let tex = fixture_texture();
    let lens = BrownLens {
        k1: -0.02,
        k2: 0.004,
        principal_dx_px: 6.5,
        principal_dy_px: -5.0,
    };
    let cities = [
        ("Milan", 45.464, 9.190),
        ("Turin", 45.070, 7.686),
        ("Genoa", 44.407, 8.934),
        ("Bologna", 44.494, 11.343),
        ("Florence", 43.770, 11.255),
        ("Verona", 45.438, 10.992),
    ];
    let mut checked = 0;
    for seed in 0..40 {
        let mut plan = tame(g.plan(seed, 0).unwrap(), 720, lens);
        plan.params.focal_mm = 50.0;
        let state = eph.state_at(plan.time.start_utc, g.max_gap).unwrap();
        let cam =
            scene_camera(&plan.params, &g.earth, state.pos_ecef_m, state.vel_ecef_m_s).unwrap();
        let (w, h) = (plan.params.width_px as f64, plan.params.height_px as f64);
        for (name, lat, lon) in cities {
            let centre = Geodetic::from_degrees(lat, lon, 0.0);
            let Some((u, v)) = cam.ground_to_pixel(&g.earth, centre) else {
                continue;
            };
            // A window of 0.1° of longitude around the city.
            let east = Geodetic::from_degrees(lat, lon + 0.1, 0.0);
            let Some((ue, ve)) = cam.ground_to_pixel(&g.earth, east) else {
                continue;
            };
            let r = (ue - u).hypot(ve - v);
            if !(r > 5.0
                && r < 60.0
                && u > r + 2.0
                && v > r + 2.0
                && u < w - r - 2.0
                && v < h - r - 2.0)
            {
                continue;
            }
            // The texture's light in the window: every texel of the crop
            // around the city projected through the true camera (and,
            // for the control, through the pipeline's model).
            let reg = &tex.regional;
            let (w_tex, h_tex) = reg.size();
            let inside = |x: f64, y: f64| (x - u).abs() <= r && (y - v).abs() <= r;
            let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
            let (mut sp, mut spx, mut spy) = (0.0, 0.0, 0.0);
            for j in 0..h_tex {
                for i in 0..w_tex {
                    let (la, lo) = reg.texel_centre_rad(i, j);
                    if (la.to_degrees() - lat).abs() > 0.4 || (lo.to_degrees() - lon).abs() > 0.4 {
                        continue;
                    }
                    let val = reg.texel(i, j).unwrap() as f64;
                    if val <= 0.0 {
                        continue;
                    }
                    let gp = Geodetic {
                        lat_rad: la,
                        lon_rad: lo,
                        height_m: 0.0,
                    };
                    // The same texels through both models.
                    if let Some((x, y)) = cam.ground_to_pixel(&g.earth, gp)
                        && inside(x, y)
                        && let Some((xp, yp)) = cam.camera.project_ecef(g.earth.to_ecef(gp))
                    {
                        s += val;
                        sx += val * x;
                        sy += val * y;
                        sp += val;
                        spx += val * xp;
                        spy += val * yp;
                    }
                }
            }
            if s <= 0.0 || sp <= 0.0 {
                continue;
            }
            let (tu, tv) = (sx / s, sy / s);
            let (pu, pv) = (spx / sp, spy / sp);
            let layers = shade_frame(&FrameShading {
                cam,
                earth: g.earth,
                texture: &tex,
                clouds: None,
                moon: 0.0,
                led_share: 0.0,
                airglow: 0.0,
                flashes: &[],
                lamps: noise::Noise::new(1),
                detail: noise::Noise::new(2),
                focal_px: cam.camera.intrinsics.focal_px(),
            });
            let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
            let lw = layers.width;
            for y in (v - r).floor() as usize..=(v + r).ceil() as usize {
                for x in (u - r).floor() as usize..=(u + r).ceil() as usize {
                    let (xc, yc) = (x as f64 + 0.5, y as f64 + 0.5);
                    if !inside(xc, yc) {
                        continue;
                    }
                    // Green channel: the lamp tint is the same everywhere
                    // (LED share 0); a pixel's light is its footprint's.
                    let val = layers.ground[1][y * lw + x] as f64;
                    s += val;
                    sx += val * xc;
                    sy += val * yc;
                }
            }
            assert!(s > 0.0, "{name}: no light in the render");
            let (cx, cy) = (sx / s, sy / s);
            let err = (cx - tu).hypot(cy - tv);
            let pipeline_err = (cx - pu).hypot(cy - pv);
            eprintln!(
                "seed {seed}: {name} at ({u:.1}, {v:.1}), window ±{r:.0} px: render centroid {err:.2} px from the \
                 texture's through the truth camera, {pipeline_err:.2} px through the pipeline's model"
            );
            assert!(err < 0.5, "{name}: {err} px");
            assert!(
                pipeline_err > 4.0,
                "{name}: the control is {pipeline_err} px"
            );
            checked += 1;
        }
        if checked >= 2 {
            break;
        }
    }
    assert!(checked >= 2, "only {checked} cities were in view");
}

/// Local maxima of the crop's lights brighter than `min` and at least
/// twice as bright as the ring 3 texels out: isolated towns.
fn isolated_lights(reg: &RegionalTexture, min: f32) -> Vec<(usize, usize)> {
    let (w, h) = reg.size();
    let at = |i: usize, j: usize| reg.texel(i, j).unwrap_or(0.0);
    let mut out = Vec::new();
    for j in 4..h - 4 {
        for i in 4..w - 4 {
            let c = at(i, j);
            if c < min {
                continue;
            }
            let peak =
                (j - 1..=j + 1).all(|b| (i - 1..=i + 1).all(|a| (a, b) == (i, j) || at(a, b) < c));
            let ring = (0..24)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / 24.0;
                    at(
                        (i as f64 + 3.5 * a.cos()).round() as usize,
                        (j as f64 + 3.5 * a.sin()).round() as usize,
                    )
                })
                .fold(0f32, f32::max);
            if peak && ring < 0.5 * c {
                out.push((i, j));
            }
        }
    }
    out
}

/// The photo written to disk and its `truth.json` agree: isolated bright
/// towns of the crop, projected through the truth read back from the file,
/// land on the photo's local peaks (strong k1/k2 and a principal point off
/// centre), which the pipeline's own camera model misses by pixels.
#[test]
fn truth_and_photo_agree_on_bright_points() {
    let eph = ephemeris();
    let g = HardGenerator::new(&eph, vec![fixture_region()], SamplerOptions::default()).unwrap();
    let tex = fixture_texture();
    let lens = BrownLens {
        k1: -0.045,
        k2: 0.006,
        principal_dx_px: 7.0,
        principal_dy_px: 5.0,
    };
    let towns = isolated_lights(&tex.regional, 0.15);
    assert!(towns.len() > 50, "{} isolated towns", towns.len());
    let dir = tempfile::tempdir().unwrap();
    // A pointing whose first frame sees enough of the crop.
    let mut found = None;
    for seed in 0..30 {
        let mut plan = tame(g.plan(seed, 1).unwrap(), 960, lens);
        plan.params.focal_mm = 24.0;
        plan.params.frames = 1;
        plan.params.blur_sigma_px = 0.7;
        plan.params.gain = 1.2;
        let out = dir.path().join(format!("s{seed}"));
        let truth = g.render(&plan, &tex, &global_path(), &out).unwrap();
        let extra = &truth.scene.as_ref().unwrap().frames[0];
        if extra.crop_fraction > 0.3 {
            found = Some(out);
            break;
        }
    }
    let out = found.expect("a scene over the crop");
    let truth = crate::simulate::load_truth(&out.join("truth.json")).unwrap();
    let f = &truth.frames[0];
    assert_eq!(f.lens, Some(lens));
    let tc = f.true_camera();
    let pinhole = f.camera();
    let img = image::open(out.join(&f.file)).unwrap().to_rgb8();
    let (w, h) = (img.width() as f64, img.height() as f64);
    let earth = truth.spec.earth;
    let (mut errs, mut control) = (Vec::new(), Vec::new());
    let mut bias = (0.0, 0.0);
    for &(i, j) in &towns {
        let (lat_rad, lon_rad) = tex.regional.texel_centre_rad(i, j);
        let g0 = Geodetic {
            lat_rad,
            lon_rad,
            height_m: 0.0,
        };
        let Some((u, v)) = tc.ground_to_pixel(&earth, g0) else {
            continue;
        };
        if !(u > 12.0 && v > 12.0 && u < w - 12.0 && v < h - 12.0) {
            continue;
        }
        // Only towns seen at ≥ 1 texel per pixel (a sharp peak).
        let Some((ue, ve)) = tc.ground_to_pixel(
            &earth,
            Geodetic {
                lon_rad: lon_rad + tex.regional.texel_rad(),
                ..g0
            },
        ) else {
            continue;
        };
        if (ue - u).hypot(ve - v) > 1.2 {
            continue;
        }
        // The photo's light centroid in a 7×7 window around the brightest
        // pixel within 4 px of the projection.
        let (mut best, mut bx, mut by) = (f64::MIN, 0i64, 0i64);
        for y in (v as i64 - 4)..=(v as i64 + 4) {
            for x in (u as i64 - 4)..=(u as i64 + 4) {
                let l = linear(&img, x as u32, y as u32);
                if l > best {
                    (best, bx, by) = (l, x, y);
                }
            }
        }
        let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
        let mut ring = 0.0f64;
        for y in by - 3..=by + 3 {
            for x in bx - 3..=bx + 3 {
                let l = linear(&img, x as u32, y as u32);
                if (x - bx).abs() == 3 || (y - by).abs() == 3 {
                    ring = ring.max(l);
                }
                s += l;
                sx += l * (x as f64 + 0.5);
                sy += l * (y as f64 + 0.5);
            }
        }
        if best < 3.0 * ring.max(0.02) {
            continue; // not an isolated peak in the photo (merged, faint or noisy)
        }
        let (cx, cy) = (sx / s, sy / s);
        bias.0 += cx - u;
        bias.1 += cy - v;
        errs.push((cx - u).hypot(cy - v));
        let (pu, pv) = pinhole.project_ecef(earth.to_ecef(g0)).unwrap();
        control.push((cx - pu).hypot(cy - pv));
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    assert!(errs.len() >= 8, "only {} towns checked", errs.len());
    let (me, mc) = (median(&mut errs), median(&mut control));
    let n = errs.len() as f64;
    let (bx, by) = (bias.0 / n, bias.1 / n);
    eprintln!(
        "{} towns: median offset {me:.2} px through the truth (mean ({bx:.2}, {by:.2}) px), {mc:.2} px through the pipeline's model",
        errs.len()
    );
    assert!(bx.hypot(by) < 0.25, "a systematic offset ({bx}, {by}) px");
    assert!(me < 0.6, "median {me} px");
    assert!(mc > 3.0, "control {mc} px");
}

/// The same seed gives the same bytes (photos, truth.json, exp.toml,
/// iss.tle), on one thread or the default pool; another seed differs.
#[test]
fn generation_is_deterministic_across_runs_and_thread_counts() {
    let eph = ephemeris();
    let g = HardGenerator::new(&eph, vec![fixture_region()], SamplerOptions::default()).unwrap();
    let tex = fixture_texture();
    let mut plan = g.plan(7, 3).unwrap();
    assert_eq!(plan, g.plan(7, 3).unwrap());
    // Small but with everything on: clouds, lightning, structure, moon.
    plan.params.width_px = 480;
    plan.params.height_px = 320;
    plan.params.frames = 2;
    plan.params.clouds = Some(sampler::CloudParams {
        cover: 0.4,
        tau_max: 2.5,
        scale_km: 300.0,
    });
    plan.params.lightning_max_flashes = Some(2);
    plan.params.structure_corner = Some(1);
    plan.params.moon = 0.5;
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    g.render(&plan, &tex, &global_path(), &a).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    pool.install(|| g.render(&plan, &tex, &global_path(), &b))
        .unwrap();
    let mut files: Vec<String> = vec!["truth.json".into(), "exp.toml".into(), "iss.tle".into()];
    for k in 0..2 {
        files.push(format!("raw/{}.JPG", frame_id(3, k)));
    }
    for f in &files {
        let (x, y) = (
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
        );
        assert!(x == y, "{f} differs");
    }
    let other = g.plan(8, 3).unwrap();
    assert_ne!(other.params, plan.params);
}

/// A scene is an experiment the pipeline reads as a new user's: exp.toml
/// with only the mission and the TLE file, photos whose EXIF gives the true
/// time, focal length and body, and an iss.tle giving the true ISS
/// position; `issgeo eval`'s library path scores it, pointing included.
#[test]
fn a_scene_is_a_default_experiment_with_a_readable_truth() {
    let eph = ephemeris();
    let g = HardGenerator::new(&eph, vec![fixture_region()], SamplerOptions::default()).unwrap();
    let tex = fixture_texture();
    let mut plan = g.plan(11, 0).unwrap();
    plan.params.width_px = 640;
    plan.params.height_px = 426;
    let dir = tempfile::tempdir().unwrap();
    let truth = g.render(&plan, &tex, &global_path(), dir.path()).unwrap();
    assert_eq!(truth.frames.len(), plan.params.frames);
    // exp.toml: exactly [experiment] mission and [orbit] tle.
    let text = std::fs::read_to_string(dir.path().join("exp.toml")).unwrap();
    let v: toml::Table = toml::from_str(&text).unwrap();
    let keys: Vec<String> = v
        .iter()
        .flat_map(|(k, t)| {
            t.as_table()
                .unwrap()
                .keys()
                .map(move |k2| format!("{k}.{k2}"))
        })
        .collect();
    assert_eq!(keys, ["experiment.mission", "orbit.tle"]);
    let exp = crate::pipeline::Experiment::open(dir.path()).unwrap();
    assert_eq!(exp.config.experiment.mission, MISSION);
    let tle = Ephemeris::from_paths(&[dir.path().join("iss.tle")]).unwrap();
    let loaded = crate::simulate::load_truth(&dir.path().join("truth.json")).unwrap();
    // (JSON keeps f64 to within an ulp: serde_json's parser is not
    // correctly rounded in every case.)
    let back = &loaded.scene.as_ref().unwrap().params;
    assert_eq!(
        (back.model.as_str(), back.frames, back.width_px),
        (plan.params.model.as_str(), plan.params.frames, 640)
    );
    assert!(
        (back.yaw_deg - plan.params.yaw_deg).abs() < 1e-12
            && (back.lens.k2 - plan.params.lens.k2).abs() < 1e-15
    );
    for f in &loaded.frames {
        let info = crate::camera::read_photo_info(&dir.path().join(&f.file)).unwrap();
        assert_eq!(
            info.time_utc, f.time_utc,
            "EXIF holds the true time (no clock error)"
        );
        assert_eq!(info.model.as_deref(), Some(plan.params.model.as_str()));
        assert!((info.focal_mm - plan.params.focal_mm).abs() < 0.006);
        let k = crate::camera::intrinsics_for_photo(&info, None).unwrap();
        assert_eq!(
            (k.width_px, k.sensor_width_m, k.focal_m),
            (
                f.intrinsics.width_px,
                f.intrinsics.sensor_width_m,
                k.focal_m
            )
        );
        let s = tle
            .state_at(f.time_utc, crate::orbit::default_max_gap())
            .unwrap();
        assert!((s.pos_ecef_m - DVec3::from_array(f.position_ecef_m)).length() < 1e-3);
        // The pointing recorded in North mode rebuilds the rotation.
        let again = Camera::place(
            f.intrinsics,
            &EarthModel::Wgs84,
            s.pos_ecef_m,
            s.vel_ecef_m_s,
            &f.pointing,
        );
        assert!(
            (again.rot_cam_to_ecef - f.camera().rot_cam_to_ecef)
                .to_cols_array()
                .iter()
                .all(|v| v.abs() < 1e-12)
        );
    }
    // Eval: exact GCPs through the true lens score metres at most; the
    // true rotation scores 0°, one turned by 1° fails, a missing camera fails.
    let opts = crate::eval::EvalOptions::default();
    let report = crate::eval::evaluate_truth_with_pointing(
        &loaded,
        &opts,
        |f| {
            let tc = f.true_camera();
            let k = &f.intrinsics;
            let mut gcps = Vec::new();
            for j in 0..20 {
                for i in 0..30 {
                    let (px, py) = (
                        (i as f64 + 0.5) * k.width_px as f64 / 30.0,
                        (j as f64 + 0.5) * k.height_px as f64 / 20.0,
                    );
                    if let Some(gp) = tc.pixel_to_ground(&EarthModel::Wgs84, px, py) {
                        gcps.push(crate::warp::Gcp {
                            pixel: px,
                            line: py,
                            lon_deg: gp.lon_deg(),
                            lat_deg: gp.lat_deg(),
                        });
                    }
                }
            }
            Ok(gcps)
        },
        |f| {
            let r = f.camera().rot_cam_to_ecef;
            match f.id.chars().last() {
                Some('1') => Ok(r),
                Some('2') => Ok(glam::DMat3::from_axis_angle(
                    DVec3::new(0.3, -0.5, 0.8).normalize(),
                    1f64.to_radians(),
                ) * r),
                _ => Err(Error::no_data("no camera")),
            }
        },
    )
    .unwrap();
    eprintln!("{report}");
    let p = report.pointing.as_ref().unwrap();
    assert_eq!(p.frames.len(), loaded.frames.len());
    assert!(p.frames[0].error_deg.unwrap() < 1e-6);
    // The true rotation's axis misses the image centre by the principal
    // point's angle: that is its boresight error and its error against the
    // centred truth.
    let pp = loaded.scene.as_ref().unwrap().frames[0].principal_point_angle_deg;
    assert!(pp > 0.0);
    for e in [
        p.frames[0].boresight_error_deg,
        p.frames[0].centred_error_deg,
    ] {
        assert!((e.unwrap() - pp).abs() < 1e-6, "{e:?} vs {pp}");
    }
    if loaded.frames.len() > 1 {
        assert!((p.frames[1].error_deg.unwrap() - 1.0).abs() < 1e-9);
    }
    if loaded.frames.len() > 2 {
        assert!(p.frames[2].error_deg.is_none());
    }
    assert_eq!(p.within_threshold, 1);
    assert!((p.share_within_threshold - 1.0 / loaded.frames.len() as f64).abs() < 1e-12);
    let near = report.frames[0].everywhere.bands[0].stats.median_m;
    assert!(near.is_none_or(|m| m < 100.0), "{near:?}");
    let json: serde_json::Value = serde_json::from_str(&report.to_json().unwrap()).unwrap();
    assert!(json["pointing"]["share_within_threshold"].is_number());
}

/// The CLI's contact sheet tiles the frames.
#[test]
fn contact_sheet_tiles_in_rows() {
    let a = image::RgbImage::from_pixel(64, 43, image::Rgb([200, 10, 10]));
    let b = image::RgbImage::from_pixel(64, 43, image::Rgb([10, 200, 10]));
    let s = contact_sheet(&[a.clone(), b, a], 32, 2);
    assert_eq!(s.dimensions(), (64, 2 * 22));
    assert_eq!(s.get_pixel(5, 5).0[0], 200);
    assert_eq!(s.get_pixel(40, 5).0[1], 200);
    assert_eq!(s.get_pixel(40, 30).0, [0, 0, 0]);
}

/// The pipeline's blind solver (`orientation::blind` with the default
/// `[blind]` settings, the bundled 4096×2048 reference, the EXIF intrinsics
/// without distortion — what the orient stage gives it for a default
/// `exp.toml`) on hard scenes rendered from the finer north-Italy crop:
/// its best hypothesis is within 0.5° of the centred truth (the truth
/// turned so that its axis goes through the image centre, which a camera
/// without a principal point can reach). The scenes are the first ones of
/// a fixed seed with lights on the ground (every one of them counts; see
/// `docs/blind_accuracy.md` for the measurement over many scenes and the
/// orient stage's matcher verification).
#[test]
fn blind_solver_points_hard_scenes_within_half_a_degree() {
    let eph = ephemeris();
    let g = HardGenerator::new(&eph, vec![fixture_region()], SamplerOptions::default()).unwrap();
    let tex = fixture_texture();
    let reference = crate::texture::Texture::load(&global_path()).unwrap();
    let cfg = crate::orientation::blind::BlindConfig::default();
    let mut report = Vec::new();
    for index in 0..SOLVED_SCENES {
        let mut plan = g.plan(BLIND_SEED, index).unwrap();
        // At most 1000 px wide and one frame: the test budget.
        let p = &mut plan.params;
        if p.width_px > 1000 {
            let s = 1000.0 / p.width_px as f64;
            p.height_px = (s * p.height_px as f64 / 2.0).round() as u32 * 2;
            p.width_px = 1000;
            p.lens.principal_dx_px *= s;
            p.lens.principal_dy_px *= s;
        }
        p.frames = 1;
        let f = g.render_frame(&plan, &tex, 0).unwrap();
        let p = &plan.params;
        let view = crate::orientation::blind::View {
            intrinsics: Intrinsics {
                k1: 0.0,
                ..f.truth.intrinsics
            },
            earth: g.earth,
            position_ecef_m: DVec3::from_array(f.truth.position_ecef_m),
        };
        let sol = crate::orientation::blind::solve(&f.image, &view, &reference, &cfg).unwrap();
        let err = sol.hypotheses().first().and_then(|h| {
            crate::eval::frame_pointing_error(&f.truth, h.rot_cam_to_ecef).centred_error_deg
        });
        report.push(format!(
            "scene {index}: yaw {:.0} pitch {:.0} roll {:.0} {:.0} mm, {} light sources, error {:?}°",
            p.yaw_deg, p.pitch_deg, p.roll_deg, p.focal_mm, sol.diagnostics.light_sources, err
        ));
        assert!(
            err.is_some_and(|e| e <= crate::eval::POINTING_OK_DEG),
            "{}",
            report.join("\n")
        );
    }
    eprintln!("{}", report.join("\n"));
}

/// The seed and the number of scenes of
/// [`blind_solver_points_hard_scenes_within_half_a_degree`].
const BLIND_SEED: u64 = 2;
const SOLVED_SCENES: usize = 6;
