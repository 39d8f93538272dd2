//! Random scenes for the hard generator: the camera, lens, pointing and
//! realism parameters drawn from a seed ([`sample_params`]), and a time from
//! a real TLE history at which that pointing puts the boresight over the
//! chosen regional crop at night ([`PassTable`], [`PassTable::find_time`]).
//!
//! The pointing is drawn first, uniformly over the whole range (yaw
//! 0…360°, off-nadir pitch 0…75°, roll ±180°), and the time is searched for
//! it: in North mode the ground point of the boresight sits at a fixed
//! offset from the sub-satellite point, so the question is when the ISS
//! passes over the crop shifted by that offset, with the Sun well below the
//! horizon there. Some pointings have no such time (looking south from
//! beyond the crop's latitude + the ISS's 51.6° inclination); the caller
//! draws another pointing (its attempt number is in the scene's seed).

use chrono::{DateTime, Duration, Utc};
use glam::DVec3;
use rayon::prelude::*;

use super::composite::CropBounds;
use super::lens::BrownLens;
use super::noise::Rng;
use crate::camera::sensor_size_m;
use crate::earth::{EarthModel, Enu};
use crate::orbit::Ephemeris;

/// The camera bodies drawn from (EXIF Model; all in [`sensor_size_m`]).
pub const BODIES: [&str; 4] = ["NIKON D3S", "NIKON D4", "NIKON D5", "NIKON Z 9"];

/// Ranges the scenes are drawn from. The defaults are the issue's: yaw
/// 0–360°, pitch 0–75° off nadir, roll ±180°, 17–85 mm, 640–1600 px wide,
/// 1–3 frames 1 s apart.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SamplerOptions {
    pub pitch_max_deg: f64,
    pub focal_mm: [f64; 2],
    pub width_px: [u32; 2],
    pub frames: [usize; 2],
    pub interval_s: f64,
    /// Shares of the scenes with clouds, with lightning, with ISS structure
    /// and with moonlight.
    pub cloudy_share: f64,
    pub lightning_share: f64,
    pub structure_share: f64,
    pub moon_share: f64,
    /// Largest cloud cover, fraction of the ground seen.
    pub cloud_cover_max: f64,
}

impl Default for SamplerOptions {
    fn default() -> Self {
        SamplerOptions {
            pitch_max_deg: 75.0,
            focal_mm: [17.0, 85.0],
            width_px: [640, 1600],
            frames: [1, 3],
            interval_s: 1.0,
            cloudy_share: 0.5,
            lightning_share: 0.25,
            structure_share: 0.3,
            moon_share: 0.5,
            cloud_cover_max: 0.6,
        }
    }
}

/// Clouds of a scene: fractal, fixed to the ground.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CloudParams {
    /// Fraction of the first frame's ground covered.
    pub cover: f64,
    /// Optical depth at the thickest.
    pub tau_max: f64,
    /// Size of the largest cloud structures, km.
    pub scale_km: f64,
}

/// Everything random about a scene except its time.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneParams {
    /// Seed of everything drawn while rendering (noise, clouds, stars,
    /// flashes, structure).
    pub seed: u64,
    /// Name of the crop ([`super::composite::REGIONS`] or "custom").
    pub region: String,
    pub make: String,
    pub model: String,
    pub focal_mm: f64,
    pub width_px: u32,
    pub height_px: u32,
    /// North-mode pointing, degrees (see [`crate::camera::pose`]): yaw
    /// positive from north towards west, pitch off nadir, roll.
    pub yaw_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    pub lens: BrownLens,
    pub frames: usize,
    pub interval_s: f64,
    /// Exposure time, seconds (motion blur of the ground, star brightness).
    pub exposure_s: f64,
    /// Linear gain from radiance (lights: white texel = 1) to the sensor.
    pub gain: f64,
    /// Lens blur (Gaussian σ, px) and the share of the light in a wide halo.
    pub blur_sigma_px: f64,
    pub bloom: f64,
    /// Depth of the vignetting at the corners (0 = none).
    pub vignetting: f64,
    /// Sensor noise after the gain: read-noise σ and shot-noise factor k
    /// (σ² = k·signal), linear units.
    pub read_noise: f64,
    pub shot_noise: f64,
    pub jpeg_quality: u8,
    pub hot_pixels: u32,
    /// Share of white LED lamps among the orange sodium ones.
    pub led_share: f64,
    /// Radiance of the airglow band on a tangent ray.
    pub airglow: f64,
    pub stars: u32,
    /// Moonlight on cloud tops (0 = new moon or below the horizon).
    pub moon: f64,
    pub clouds: Option<CloudParams>,
    /// Lightning: at most this many flashes per frame (at least one).
    pub lightning_max_flashes: Option<u32>,
    /// ISS structure in this image corner (0 top-left, 1 top-right,
    /// 2 bottom-right, 3 bottom-left).
    pub structure_corner: Option<u8>,
}

/// Draw a scene's parameters from `seed` (the region is the caller's).
pub fn sample_params(seed: u64, region: &str, o: &SamplerOptions) -> SceneParams {
    let mut r = Rng::new(seed);
    let model = BODIES[r.int(0, BODIES.len() as u64 - 1) as usize];
    let (sw, sh) = sensor_size_m(Some("NIKON CORPORATION"), model).unwrap_or((0.0359, 0.0239));
    let focal_mm = log_uniform(&mut r, o.focal_mm[0], o.focal_mm[1]);
    let w = (r.int(o.width_px[0] as u64 / 2, o.width_px[1] as u64 / 2) * 2) as u32;
    let h = ((w as f64 * sh / sw / 2.0).round() * 2.0) as u32;
    let yaw_deg = r.range(0.0, 360.0);
    let pitch_deg = r.range(0.0, o.pitch_max_deg);
    let roll_deg = r.range(-180.0, 180.0);
    // Radial distortion as the relative displacement δ at the sensor's
    // corner (rc in normalised units): up to 4 % barrel for wide lenses,
    // less for long ones, split between the r² and r⁴ terms.
    let rc = 0.5 * (sw.hypot(sh) * 1000.0) / focal_mm;
    let scale = (24.0 / focal_mm).min(1.0);
    let delta = r.range(-0.04, 0.015) * scale;
    let share_k2 = r.range(-0.3, 0.6);
    let k1 = (1.0 - share_k2) * delta / (rc * rc);
    let k2 = share_k2 * delta / rc.powi(4);
    // Principal point within 0.5 % of the width of the centre (≈ 0.18 mm
    // on a full-frame sensor).
    let pp_r = 0.005 * w as f64 * r.uniform().sqrt();
    let pp_a = r.range(0.0, std::f64::consts::TAU);
    let lens = BrownLens {
        k1,
        k2,
        principal_dx_px: pp_r * pp_a.cos(),
        principal_dy_px: pp_r * pp_a.sin(),
    };
    let frames = r.int(o.frames[0] as u64, o.frames[1] as u64) as usize;
    let exposure_s = log_uniform(&mut r, 1.0 / 160.0, 1.0 / 10.0);
    let gain = log_uniform(&mut r, 1.5, 6.0);
    let blur_sigma_px = r.range(0.5, 1.4);
    let bloom = r.range(0.02, 0.08);
    let vignetting = r.range(0.2, 0.7);
    let read_noise = r.range(0.002, 0.008);
    let shot_noise = r.range(0.002, 0.01);
    let jpeg_quality = r.int(80, 95) as u8;
    let hot_pixels = r.int(0, 40) as u32;
    let led_share = r.range(0.05, 0.5);
    let airglow = r.range(0.015, 0.05);
    let stars = r.int(500, 4000) as u32;
    let moon = if r.chance(o.moon_share) {
        r.range(0.1, 0.8)
    } else {
        0.0
    };
    let lightning = r.chance(o.lightning_share);
    let cloudy = r.chance(o.cloudy_share) || lightning;
    let cover_min: f64 = if lightning { 0.2 } else { 0.05 };
    let clouds = cloudy.then(|| CloudParams {
        cover: r.range(cover_min.min(o.cloud_cover_max), o.cloud_cover_max),
        tau_max: r.range(1.0, 4.0),
        scale_km: r.range(150.0, 600.0),
    });
    let lightning_max_flashes = lightning.then(|| r.int(1, 4) as u32);
    let structure_corner = r.chance(o.structure_share).then(|| r.int(0, 3) as u8);
    SceneParams {
        seed: r.fork(),
        region: region.to_string(),
        make: "NIKON CORPORATION".into(),
        model: model.into(),
        focal_mm,
        width_px: w,
        height_px: h,
        yaw_deg,
        pitch_deg,
        roll_deg,
        lens,
        frames,
        interval_s: o.interval_s,
        exposure_s,
        gain,
        blur_sigma_px,
        bloom,
        vignetting,
        read_noise,
        shot_noise,
        jpeg_quality,
        hot_pixels,
        led_share,
        airglow,
        stars,
        moon,
        clouds,
        lightning_max_flashes,
        structure_corner,
    }
}

fn log_uniform(r: &mut Rng, lo: f64, hi: f64) -> f64 {
    (r.range(lo.ln(), hi.ln())).exp()
}

/// Unit vector from the Earth's centre towards the Sun in ECEF at `t`: the
/// low-precision solar coordinates of the Astronomical Almanac (about 0.01°
/// for 1950–2050), rotated by GMST.
pub fn sun_direction_ecef(t: DateTime<Utc>) -> DVec3 {
    let jd = t.timestamp() as f64 / 86_400.0
        + f64::from(t.timestamp_subsec_nanos()) * 1e-9 / 86_400.0
        + 2_440_587.5;
    let n = jd - 2_451_545.0;
    let l = (280.460 + 0.985_647_4 * n).to_radians();
    let g = (357.528 + 0.985_600_3 * n).to_radians();
    let lambda = l + (1.915f64.to_radians()) * g.sin() + (0.020f64.to_radians()) * (2.0 * g).sin();
    let eps = (23.439 - 0.000_000_4 * n).to_radians();
    let v = DVec3::new(
        lambda.cos(),
        eps.cos() * lambda.sin(),
        eps.sin() * lambda.sin(),
    );
    let (s, c) = crate::orbit::gmst_rad(t).sin_cos();
    DVec3::new(c * v.x + s * v.y, -s * v.x + c * v.y, v.z)
}

/// Elevation of the Sun above the horizon at (lat, lon), radians (no
/// refraction, geocentric direction).
pub fn sun_elevation_rad(t: DateTime<Utc>, lat_rad: f64, lon_rad: f64) -> f64 {
    let up = Enu::at(lat_rad, lon_rad).up;
    up.dot(sun_direction_ecef(t)).clamp(-1.0, 1.0).asin()
}

/// The Sun must be this far below the horizon at the aim point (nautical
/// twilight is over: the ground is dark).
pub const NIGHT_SUN_ELEVATION_DEG: f64 = -12.0;

/// Where a scene's pointing looks: the boresight, or for a pitch beyond the
/// horizon the same azimuth lowered to a few degrees inside the limb.
/// `None` when even that misses the Earth.
pub fn aim_point(
    earth: &EarthModel,
    pos_ecef_m: DVec3,
    yaw_rad: f64,
    pitch_rad: f64,
) -> Option<(f64, f64)> {
    let sub = earth.to_geodetic(pos_ecef_m);
    let enu = Enu::at(sub.lat_rad, sub.lon_rad);
    let r = crate::earth::SPHERE_RADIUS_M;
    let limb = (r / (r + sub.height_m.max(1.0))).clamp(-1.0, 1.0).asin();
    let theta = pitch_rad.min(limb - 4f64.to_radians()).max(0.0);
    // Yaw turns north towards west about Up (right-handed): N cos ψ − E sin ψ.
    let (sy, cy) = yaw_rad.sin_cos();
    let h = enu.north * cy - enu.east * sy;
    let d = -enu.up * theta.cos() + h * theta.sin();
    let p = crate::raycast::intersect(earth, pos_ecef_m, d)?;
    Some(earth.surface_lat_lon(p))
}

/// The ISS positions of an ephemeris on a regular time grid, each from the
/// element set an [`Ephemeris::state_at`] would use, within `max_gap` of its
/// epoch: the table the time search scans.
#[derive(Clone, Debug)]
pub struct PassTable {
    step_s: i64,
    samples: Vec<Sample>,
}

#[derive(Clone, Copy, Debug)]
struct Sample {
    t_unix_s: i64,
    pos_ecef_m: DVec3,
}

/// A time found for a scene.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeChoice {
    /// True time of the first frame (on a 10 ms grid, as EXIF SubSecTime
    /// holds it).
    pub start_utc: DateTime<Utc>,
    /// Ground point the pointing aims at in the first frame, degrees.
    pub aim_lat_deg: f64,
    pub aim_lon_deg: f64,
    /// The Sun's elevation there, degrees.
    pub sun_elevation_deg: f64,
}

impl PassTable {
    /// Sample every `step_s` seconds (on multiples of it since 1970) the
    /// stretch of time each set of `eph` is the closest one, within
    /// `max_gap` of its epoch.
    pub fn build(eph: &Ephemeris, step_s: i64, max_gap: Duration) -> PassTable {
        let step_s = step_s.max(1);
        let sets = eph.sets();
        let gap_s = max_gap.num_seconds();
        let mid = |a: DateTime<Utc>, b: DateTime<Utc>| {
            a.timestamp() + (b.timestamp() - a.timestamp()) / 2
        };
        let samples: Vec<Sample> = (0..sets.len())
            .into_par_iter()
            .flat_map_iter(|i| {
                let e = sets[i].epoch.timestamp();
                let mut lo = e - gap_s;
                let mut hi = e + gap_s;
                if i > 0 {
                    lo = lo.max(mid(sets[i - 1].epoch, sets[i].epoch));
                }
                if i + 1 < sets.len() {
                    hi = hi.min(mid(sets[i].epoch, sets[i + 1].epoch));
                }
                let first = lo.div_euclid(step_s) * step_s
                    + if lo.rem_euclid(step_s) == 0 {
                        0
                    } else {
                        step_s
                    };
                let set = &sets[i];
                (0..)
                    .map(move |k| first + k * step_s)
                    .take_while(move |&t| t < hi)
                    .filter_map(move |t| {
                        let when = DateTime::from_timestamp(t, 0)?;
                        let s = set.state_at(when).ok()?;
                        Some(Sample {
                            t_unix_s: t,
                            pos_ecef_m: s.pos_ecef_m,
                        })
                    })
            })
            .collect();
        PassTable { step_s, samples }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// A time at which the North-mode pointing (`yaw_rad`, `pitch_rad`)
    /// aims inside `crop` (at least `margin_deg` from its edges) with the
    /// Sun below [`NIGHT_SUN_ELEVATION_DEG`] there, for every frame
    /// (`frames` × `interval_s`), drawn with `rng`: a pass uniformly among
    /// all that qualify, a grid sample within it, then an offset below one
    /// grid step, checked again with `eph`. `None` when no time qualifies.
    #[allow(clippy::too_many_arguments)]
    pub fn find_time(
        &self,
        eph: &Ephemeris,
        max_gap: Duration,
        earth: &EarthModel,
        crop: &CropBounds,
        margin_deg: f64,
        yaw_rad: f64,
        pitch_rad: f64,
        frames: usize,
        interval_s: f64,
        rng: &mut Rng,
    ) -> Option<TimeChoice> {
        let (clat, clon) = crop.centre_deg();
        let centre = Enu::at(clat.to_radians(), clon.to_radians()).up;
        let half_diag = 0.5
            * ((crop.lat1_deg - crop.lat0_deg).powi(2)
                + ((crop.lon1_deg - crop.lon0_deg) * clat.to_radians().cos()).powi(2))
            .sqrt();
        // The aim is at most ~22° of arc from the sub-satellite point.
        let reach = (half_diag + 24.0).to_radians().cos();
        let night = NIGHT_SUN_ELEVATION_DEG.to_radians();
        let qualifies = |t: DateTime<Utc>, pos: DVec3, margin: f64| -> Option<(f64, f64, f64)> {
            let (lat, lon) = aim_point(earth, pos, yaw_rad, pitch_rad)?;
            if !crop.contains_deg(lat.to_degrees(), lon.to_degrees(), margin) {
                return None;
            }
            let sun = sun_elevation_rad(t, lat, lon);
            (sun < night).then_some((lat, lon, sun))
        };
        let hits: Vec<usize> = self
            .samples
            .par_iter()
            .enumerate()
            .filter_map(|(i, s)| {
                if s.pos_ecef_m.normalize().dot(centre) < reach {
                    return None;
                }
                let t = DateTime::from_timestamp(s.t_unix_s, 0)?;
                qualifies(t, s.pos_ecef_m, margin_deg).map(|_| i)
            })
            .collect();
        // Passes: runs of consecutive grid samples.
        let mut passes: Vec<(usize, usize)> = Vec::new();
        for &i in &hits {
            match passes.last_mut() {
                Some((_, end))
                    if self.samples[i].t_unix_s - self.samples[*end].t_unix_s == self.step_s =>
                {
                    *end = i
                }
                _ => passes.push((i, i)),
            }
        }
        let span_s = (frames.max(1) - 1) as f64 * interval_s;
        let check = |t: DateTime<Utc>| -> Option<TimeChoice> {
            let first = eph.state_at(t, max_gap).ok()?;
            let (lat, lon, sun) = qualifies(t, first.pos_ecef_m, margin_deg)?;
            let t_last = t + Duration::milliseconds((span_s * 1000.0).round() as i64);
            let last = eph.state_at(t_last, max_gap).ok()?;
            qualifies(t_last, last.pos_ecef_m, 0.0)?;
            Some(TimeChoice {
                start_utc: t,
                aim_lat_deg: lat.to_degrees(),
                aim_lon_deg: lon.to_degrees(),
                sun_elevation_deg: sun.to_degrees(),
            })
        };
        for _ in 0..20 {
            if passes.is_empty() {
                return None;
            }
            let k = rng.int(0, passes.len() as u64 - 1) as usize;
            let (a, b) = passes[k];
            let i = rng.int(a as u64, b as u64) as usize;
            let t0 = self.samples[i].t_unix_s;
            let offset_cs = rng.int(0, (self.step_s * 100 - 1) as u64) as i64;
            let base = DateTime::from_timestamp(t0, 0)?;
            let candidates = [base + Duration::milliseconds(offset_cs * 10), base];
            if let Some(c) = candidates.into_iter().find_map(check) {
                return Some(c);
            }
            passes.swap_remove(k);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, Intrinsics, OrientationMode, Pointing};
    use crate::earth::Geodetic;

    #[test]
    fn sampled_parameters_cover_the_requested_ranges() {
        let o = SamplerOptions::default();
        let n = 4000;
        let ps: Vec<SceneParams> = (0..n).map(|i| sample_params(1000 + i, "x", &o)).collect();
        let hist = |vals: &[f64], lo: f64, hi: f64, bins: usize| -> Vec<usize> {
            let mut h = vec![0; bins];
            for &v in vals {
                assert!(v >= lo && v <= hi, "{v} outside [{lo}, {hi}]");
                h[(((v - lo) / (hi - lo)) * bins as f64).min(bins as f64 - 1.0) as usize] += 1;
            }
            h
        };
        let col = |f: &dyn Fn(&SceneParams) -> f64| ps.iter().map(f).collect::<Vec<f64>>();
        // Every 30° of yaw and roll and every 7.5° of pitch is drawn, and the
        // ends of each range are approached.
        for (name, vals, lo, hi, bins) in [
            ("yaw", col(&|p| p.yaw_deg), 0.0, 360.0, 12),
            ("pitch", col(&|p| p.pitch_deg), 0.0, 75.0, 10),
            ("roll", col(&|p| p.roll_deg), -180.0, 180.0, 12),
            (
                "log focal",
                col(&|p| p.focal_mm.ln()),
                17f64.ln(),
                85f64.ln(),
                8,
            ),
            ("width", col(&|p| p.width_px as f64), 640.0, 1600.0, 8),
        ] {
            let h = hist(&vals, lo, hi, bins);
            assert!(
                h.iter().all(|&c| c > n as usize / bins / 3),
                "{name}: {h:?}"
            );
            let (mn, mx) = vals
                .iter()
                .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
            let tol = 0.01 * (hi - lo);
            assert!(mn < lo + tol && mx > hi - tol, "{name}: {mn}…{mx}");
        }
        for k in 1..=3 {
            assert!(ps.iter().filter(|p| p.frames == k).count() > n as usize / 5);
        }
        for b in BODIES {
            assert!(
                ps.iter().filter(|p| p.model == b).count() > n as usize / 6,
                "{b}"
            );
        }
        let share =
            |f: &dyn Fn(&SceneParams) -> bool| ps.iter().filter(|p| f(p)).count() as f64 / n as f64;
        let cloudy = share(&|p| p.clouds.is_some());
        assert!((0.5..0.7).contains(&cloudy), "cloudy {cloudy}");
        assert!((0.2..0.3).contains(&share(&|p| p.lightning_max_flashes.is_some())));
        assert!((0.25..0.35).contains(&share(&|p| p.structure_corner.is_some())));
        assert!(
            ps.iter()
                .all(|p| p.lightning_max_flashes.is_none() || p.clouds.is_some())
        );
        let covers: Vec<f64> = ps
            .iter()
            .filter_map(|p| p.clouds.map(|c| c.cover))
            .collect();
        assert!(covers.iter().all(|&c| (0.05..=0.6).contains(&c)));
        assert!(covers.iter().any(|&c| c < 0.1) && covers.iter().any(|&c| c > 0.55));
        // Aspect of the sensor, even sizes, and lenses that do not fold.
        for p in &ps {
            assert!(p.width_px % 2 == 0 && p.height_px % 2 == 0);
            let a = p.width_px as f64 / p.height_px as f64;
            assert!((a - 1.5).abs() < 0.02, "{a}");
            // The corner radius with the largest principal-point offset (0.18 mm).
            let rc = (0.5 * 36.0f64.hypot(23.9) + 0.18) / p.focal_mm;
            p.lens.validate(rc).unwrap();
            assert!(
                p.lens.principal_dx_px.hypot(p.lens.principal_dy_px)
                    <= 0.005 * p.width_px as f64 + 1e-9
            );
        }
        assert_eq!(sample_params(5, "x", &o), sample_params(5, "x", &o));
        assert_ne!(sample_params(5, "x", &o), sample_params(6, "x", &o));
    }

    #[test]
    fn the_sun_is_where_the_almanac_puts_it() {
        // 2017-06-21 12:00 UTC (near the solstice): declination ≈ +23.44°,
        // the subsolar point near 0°–2° of longitude (equation of time −1.7 min).
        let t = DateTime::parse_from_rfc3339("2017-06-21T12:00:00Z")
            .unwrap()
            .to_utc();
        let s = sun_direction_ecef(t);
        let dec = s.z.asin().to_degrees();
        let lon = s.y.atan2(s.x).to_degrees();
        assert!((dec - 23.44).abs() < 0.05, "{dec}");
        assert!(lon.abs() < 1.5, "{lon}");
        // Midnight in Rome: the Sun far below; noon: high.
        let night = DateTime::parse_from_rfc3339("2017-06-21T23:00:00Z")
            .unwrap()
            .to_utc();
        let (la, lo) = (41.9f64.to_radians(), 12.5f64.to_radians());
        assert!(sun_elevation_rad(night, la, lo).to_degrees() < -20.0);
        let noon = DateTime::parse_from_rfc3339("2017-06-21T11:10:00Z")
            .unwrap()
            .to_utc();
        assert!((sun_elevation_rad(noon, la, lo).to_degrees() - 71.5).abs() < 1.0);
    }

    #[test]
    fn the_aim_point_is_the_boresight_of_the_placed_camera() {
        let earth = EarthModel::Wgs84;
        let g = Geodetic::from_degrees(40.0, 10.0, 415_000.0);
        let pos = earth.to_ecef(g);
        let vel = Enu::at(g.lat_rad, g.lon_rad).east * 7_600.0;
        let k = Intrinsics {
            width_px: 100,
            height_px: 66,
            focal_m: 0.05,
            sensor_width_m: 0.036,
            sensor_height_m: 0.024,
            k1: 0.0,
        };
        for (yaw, pitch) in [(0.0, 0.0), (30.0, 40.0), (-120.0, 55.0), (200.0, 63.0)] {
            let p = Pointing::from_degrees(yaw, pitch, 17.0, OrientationMode::North);
            let cam = Camera::place(k, &earth, pos, vel, &p);
            let hit = crate::raycast::intersect(&earth, pos, cam.forward_ecef()).unwrap();
            let (la, lo) = earth.surface_lat_lon(hit);
            let (al, ao) = aim_point(&earth, pos, yaw.to_radians(), pitch.to_radians()).unwrap();
            assert!(
                (la - al).abs() < 1e-9 && (lo - ao).abs() < 1e-9,
                "yaw {yaw} pitch {pitch}"
            );
        }
        // Beyond the horizon the aim stays on the Earth, inside the limb.
        let far = aim_point(&earth, pos, 0.0, 75f64.to_radians()).unwrap();
        // (about 66° off nadir: 10.7° of arc north of the sub-point).
        assert!(
            (far.0.to_degrees() - 50.6).abs() < 0.5,
            "{}",
            far.0.to_degrees()
        );
    }

    /// The bundled 12-day TLE slice of 2017 and the fixture crop (north
    /// Italy): times are found for several pointings, and each one aims
    /// inside the crop at night for every frame when recomputed from the
    /// ephemeris.
    #[test]
    fn times_are_found_over_the_crop_at_night() {
        let eph = Ephemeris::from_paths(&[crate::testing::repo_data(
            "tle/iss_25544_2017-01-21_2017-02-02_spacetrack.txt",
        )])
        .unwrap();
        let gap = crate::orbit::default_max_gap();
        let table = PassTable::build(&eph, 30, gap);
        assert!(table.len() > 30_000, "{}", table.len());
        let crop = super::super::composite::tests::FIXTURE_BOUNDS;
        let earth = EarthModel::Wgs84;
        let mut found = 0;
        for (yaw, pitch) in [
            (0.0, 0.0),
            (90.0, 30.0),
            (200.0, 50.0),
            (300.0, 70.0),
            (45.0, 20.0),
        ] {
            let mut rng = Rng::new(42);
            let (y, p) = (f64::to_radians(yaw), f64::to_radians(pitch));
            let Some(c) = table.find_time(&eph, gap, &earth, &crop, 0.2, y, p, 3, 1.0, &mut rng)
            else {
                continue;
            };
            found += 1;
            assert_eq!(c.start_utc.timestamp_subsec_millis() % 10, 0);
            for k in 0..3 {
                let t = c.start_utc + Duration::seconds(k);
                let s = eph.state_at(t, gap).unwrap();
                let (lat, lon) = aim_point(&earth, s.pos_ecef_m, y, p).unwrap();
                let (lat, lon) = (lat.to_degrees(), lon.to_degrees());
                assert!(crop.contains_deg(lat, lon, 0.0), "yaw {yaw}: {lat},{lon}");
                let sun = sun_elevation_rad(t, lat.to_radians(), lon.to_radians()).to_degrees();
                assert!(sun < NIGHT_SUN_ELEVATION_DEG, "sun {sun}");
            }
        }
        assert!(found >= 3, "only {found} of 5 pointings found a time");
        // Looking south from beyond the ISS's reach: no time at all.
        let mut rng = Rng::new(1);
        let south = Some(table.find_time(
            &eph,
            gap,
            &earth,
            &CropBounds::parse("7,-60,13,-55").unwrap(),
            0.2,
            0.0,
            0.0,
            1,
            1.0,
            &mut rng,
        ));
        assert_eq!(south, Some(None));
    }
}
