//! The light that reaches the lens of a hard synthetic frame, before the
//! camera: one ray per pixel centre through the true lens ([`TrueCamera`]),
//! cast analytically onto the Earth model, and
//!
//! - **ground**: the composite lights texture ([`PhotoTexture`]) filtered by
//!   the pixel's footprint (from the neighbours' ground points, as
//!   [`crate::render`] does), tinted by a mix of sodium and LED lamps, seen
//!   through fractal clouds fixed to the ground (transmission
//!   `exp(−τ / cos i)`, the rest of the light diffused by ~6 km under the
//!   deck), moonlit cloud tops and a faint moonlit ground, lightning
//!   flashes (blue-white blobs on the ground), and atmospheric extinction
//!   by air mass (which reddens and dims towards the limb);
//! - **sky** (every ray): airglow, the emission of two thin shells (a green
//!   one at 94–102 km, an orange one at 84–92 km) integrated along the ray
//!   up to the ground, the far side of low tangent rays dimmed by the lower
//!   atmosphere: a band just above the limb, and a faint veil over the
//!   ground; and stars above the limb.
//!
//! Colours are linear RGB with the lights' luminance scale (a white texel
//! of the texture is 1). Every value is a pure function of the pixel and the
//! scene, so renders do not depend on the thread count.

use glam::DVec3;
use rayon::prelude::*;

use super::composite::PhotoTexture;
use super::lens::TrueCamera;
use super::noise::{Noise, Rng, smoothstep};
use crate::earth::EarthModel;

/// Linear-RGB colour.
pub type Rgb = [f32; 3];

/// Sodium lamps (orange) and white LEDs, each of luminance 1.
const SODIUM: Rgb = [1.613, 0.887, 0.323];
const LED: Rgb = [0.955, 1.008, 1.061];
/// Moonlit cloud tops, lightning, green and orange airglow (luminance 1).
const CLOUD_WHITE: Rgb = [0.95, 0.99, 1.12];
const FLASH: Rgb = [0.86, 0.98, 1.35];
const AIRGLOW_GREEN: Rgb = [0.42, 1.18, 0.48];
const AIRGLOW_ORANGE: Rgb = [1.75, 0.82, 0.28];
/// Extinction optical depth at the zenith per channel (the blue is lost
/// first towards the limb).
const TAU_ATMOSPHERE: Rgb = [0.04, 0.07, 0.14];
/// Scale of the light diffused under a cloud deck, m on the ground.
const DIFFUSE_M: f64 = 6_000.0;

/// Octaves of an fBm of largest wavelength `scale_m` (at most `max`) whose
/// wavelength is at least two footprints `footprint_m` (at least one).
#[inline]
fn octaves_for(scale_m: f64, footprint_m: f64, max: u32) -> u32 {
    if !(footprint_m > 0.0) {
        return max;
    }
    let n = (scale_m / (2.0 * footprint_m)).log2().floor() + 1.0;
    (n.max(1.0) as u32).min(max)
}

/// Fractal clouds fixed to the ground.
#[derive(Clone, Debug)]
pub struct CloudField {
    /// The noise of the cloud shapes and of their texture.
    pub shape: Noise,
    pub texture: Noise,
    /// fBm value above which there is cloud.
    pub threshold: f64,
    pub tau_max: f64,
    /// Largest structures, metres.
    pub scale_m: f64,
}

impl CloudField {
    /// The fBm value at the ground point `p_ecef_m`, summed over the
    /// octaves wider than two pixel footprints `footprint_m` (finer ones
    /// average out within a pixel: their mean, 0, is used; 0 = all).
    pub fn value(&self, p_ecef_m: DVec3, footprint_m: f64) -> f64 {
        self.shape.fbm(
            p_ecef_m / self.scale_m,
            octaves_for(self.scale_m, footprint_m, 7),
            0.55,
        )
    }

    /// Optical depth at `p_ecef_m` seen with a pixel footprint of
    /// `footprint_m` (0 in clear sky).
    pub fn tau(&self, p_ecef_m: DVec3, footprint_m: f64) -> f64 {
        let c = smoothstep(
            self.threshold,
            self.threshold + 0.12,
            self.value(p_ecef_m, footprint_m),
        );
        if c <= 0.0 {
            return 0.0;
        }
        let fine = self.scale_m / 3.0;
        let texture = 0.5
            + 0.5
                * self
                    .texture
                    .fbm(p_ecef_m / fine, octaves_for(fine, footprint_m, 4), 0.6);
        self.tau_max * c * (0.15 + 1.3 * texture * texture)
    }

    /// Clouds of `seed` covering `cover` of the ground points `samples`
    /// (the threshold is their (1 − cover) quantile of the fBm value).
    pub fn new(seed: u64, scale_m: f64, tau_max: f64, samples: &[DVec3], cover: f64) -> CloudField {
        let mut c = CloudField {
            shape: Noise::new(seed),
            texture: Noise::new(seed ^ 0x55),
            threshold: 0.0,
            tau_max,
            scale_m,
        };
        c.threshold = c.threshold_for(samples, cover);
        c
    }

    fn threshold_for(&self, samples: &[DVec3], cover: f64) -> f64 {
        let mut v: Vec<f64> = samples.iter().map(|&p| self.value(p, 0.0)).collect();
        if v.is_empty() {
            return 1.0;
        }
        v.sort_by(f64::total_cmp);
        let k = (((1.0 - cover.clamp(0.0, 1.0)) * (v.len() - 1) as f64).round() as usize)
            .min(v.len() - 1);
        v[k]
    }
}

/// A lightning flash: a Gaussian blob on the ground (ECEF centre, radius)
/// with a wide faint halo, of peak radiance `intensity`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Flash {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub radius_km: f64,
    pub intensity: f64,
    #[serde(skip)]
    pub centre_ecef_m: DVec3,
}

impl Flash {
    #[inline]
    fn radiance(&self, p_ecef_m: DVec3) -> f64 {
        let d2 = (p_ecef_m - self.centre_ecef_m).length_squared();
        let r = self.radius_km * 1000.0;
        let core = (-d2 / (2.0 * r * r)).exp();
        let halo = 0.04 * (-d2 / (12.5 * r * r)).exp();
        self.intensity * (core + halo)
    }
}

/// Stars on the celestial sphere (inertial directions, as TEME is).
#[derive(Clone, Debug)]
pub struct StarField {
    dirs_inertial: Vec<DVec3>,
    /// Total flux per unit exposure gain, linear (before the camera's gain).
    flux: Vec<f32>,
    colour: Vec<Rgb>,
}

impl StarField {
    /// `n` stars of magnitudes 1–7.5 (more faint than bright), seeded;
    /// brightness proportional to the exposure time (1/20 s reference).
    pub fn new(seed: u64, n: usize, exposure_s: f64) -> StarField {
        let mut r = Rng::new(seed);
        let mut dirs_inertial = Vec::with_capacity(n);
        let mut flux = Vec::with_capacity(n);
        let mut colour = Vec::with_capacity(n);
        for _ in 0..n {
            let z = r.range(-1.0, 1.0);
            let a = r.range(0.0, std::f64::consts::TAU);
            let s = (1.0 - z * z).max(0.0).sqrt();
            dirs_inertial.push(DVec3::new(s * a.cos(), s * a.sin(), z));
            let mag = 1.0 + 6.5 * r.uniform().powf(0.35);
            flux.push((6.0 * 10f64.powf(-0.4 * (mag - 1.0)) * exposure_s / 0.05) as f32);
            let t = r.uniform() as f32;
            colour.push([0.85 + 0.3 * t, 0.95 + 0.05 * t, 1.2 - 0.35 * t]);
        }
        StarField {
            dirs_inertial,
            flux,
            colour,
        }
    }
}

/// Everything the shading of one frame needs.
pub struct FrameShading<'a> {
    pub cam: TrueCamera,
    pub earth: EarthModel,
    pub texture: &'a PhotoTexture,
    pub clouds: Option<&'a CloudField>,
    pub moon: f64,
    pub led_share: f64,
    pub airglow: f64,
    pub flashes: &'a [Flash],
    /// Noise of the lamp-colour field and of the moonlit cloud detail.
    pub lamps: Noise,
    pub detail: Noise,
    /// Focal length, pixels (for the footprint of the noise fields).
    pub focal_px: f64,
}

/// The light of one frame, linear RGB planes (row-major).
#[derive(Clone, Debug)]
pub struct Layers {
    pub width: usize,
    pub height: usize,
    /// Light from the ground (moves with the ground: motion-blurred).
    pub ground: [Vec<f32>; 3],
    /// Airglow and stars.
    pub sky: [Vec<f32>; 3],
    /// Latitude/longitude of each pixel's ground point, radians (NaN off
    /// the Earth).
    pub lat_rad: Vec<f64>,
    pub lon_rad: Vec<f64>,
    /// Cloud optical depth at each pixel's ground point.
    pub tau: Vec<f32>,
}

/// What the first pass knows of a pixel.
#[derive(Clone, Copy, Default)]
struct Px {
    lat: f64,
    lon: f64,
    /// The ground point, ECEF.
    p_ecef_m: DVec3,
    /// Cloud transmission along the ray, and the optical depth.
    trans: f32,
    tau: f32,
    /// Light added on top of the lamps (moon, flashes).
    add: Rgb,
    /// Extinction of the ground light along the ray.
    ext: Rgb,
    sky: Rgb,
}

const ROWS_PER_BAND: usize = 8;

/// Shade a frame: the per-pixel light before the camera (see the module
/// documentation).
pub fn shade_frame(s: &FrameShading<'_>) -> Layers {
    let k = &s.cam.camera.intrinsics;
    let (w, h) = (k.width_px as usize, k.height_px as usize);
    let origin = s.cam.camera.position_ecef_m;
    let sub = s.earth.to_geodetic(origin);
    let r_earth = origin.length() - sub.height_m;
    let mut px = vec![Px::default(); w * h];
    px.par_chunks_mut(ROWS_PER_BAND * w)
        .enumerate()
        .for_each(|(b, band)| {
            for (i, p) in band.iter_mut().enumerate() {
                let (col, row) = (i % w, b * ROWS_PER_BAND + i / w);
                *p = first_pass(s, origin, r_earth, col as f64 + 0.5, row as f64 + 0.5);
            }
        });
    let mut ground = [vec![0f32; w * h], vec![0f32; w * h], vec![0f32; w * h]];
    {
        let [g0, g1, g2] = &mut ground;
        g0.par_chunks_mut(w)
            .zip(g1.par_chunks_mut(w))
            .zip(g2.par_chunks_mut(w))
            .enumerate()
            .for_each(|(row, ((r0, r1), r2))| {
                for col in 0..w {
                    let c = second_pass(s, &px, w, h, col, row);
                    r0[col] = c[0];
                    r1[col] = c[1];
                    r2[col] = c[2];
                }
            });
    }
    let sky = [
        px.iter().map(|p| p.sky[0]).collect(),
        px.iter().map(|p| p.sky[1]).collect(),
        px.iter().map(|p| p.sky[2]).collect(),
    ];
    Layers {
        width: w,
        height: h,
        ground,
        sky,
        lat_rad: px.iter().map(|p| p.lat).collect(),
        lon_rad: px.iter().map(|p| p.lon).collect(),
        tau: px.iter().map(|p| p.tau).collect(),
    }
}

fn first_pass(s: &FrameShading<'_>, origin: DVec3, r_earth: f64, px: f64, py: f64) -> Px {
    let d = s.cam.ray_dir_ecef(px, py);
    let hit = crate::raycast::intersect(&s.earth, origin, d);
    let t_hit = hit.map(|p| (p - origin).length());
    let sky = airglow(origin, d, t_hit, r_earth, s.airglow);
    let Some(p) = hit else {
        return Px {
            lat: f64::NAN,
            lon: f64::NAN,
            sky,
            ..Px::default()
        };
    };
    let (lat, lon) = s.earth.surface_lat_lon(p);
    let up = s.earth.up(lat, lon);
    let cos_i = (-d.dot(up)).max(0.02);
    // The pixel's ground size (geometric mean of the two directions), for
    // the level of detail of the noise fields.
    let footprint_m = t_hit.unwrap_or(0.0) / (s.focal_px * cos_i.sqrt());
    let tau = s.clouds.map_or(0.0, |c| c.tau(p, footprint_m));
    let trans = (-tau / cos_i.max(0.2)).exp();
    let mut add = [0f32; 3];
    let opacity = 1.0 - (-tau).exp();
    if s.moon > 0.0 {
        // Moonlit tops: brighter where the cloud is thick, with texture.
        let cloud = if opacity > 0.01 {
            let detail = 0.55
                + 0.45
                    * (0.5
                        + 0.5
                            * s.detail
                                .fbm(p / 6_000.0, octaves_for(6_000.0, footprint_m, 3), 0.5));
            s.moon * 0.1 * opacity * opacity.sqrt() * detail
        } else {
            0.0
        };
        let ground = s.moon * 0.006 * (1.0 - opacity);
        for c in 0..3 {
            add[c] += (cloud * CLOUD_WHITE[c] as f64 + ground * [0.8, 0.9, 1.15][c]) as f32;
        }
    }
    for f in s.flashes {
        // A flash lights the cloud it is in: its blob follows the cloud.
        let v = f.radiance(p) * (0.25 + 0.75 * opacity);
        if v > 1e-4 {
            for c in 0..3 {
                add[c] += (v * FLASH[c] as f64) as f32;
            }
        }
    }
    let airmass = (1.0 / cos_i).min(40.0);
    let ext = TAU_ATMOSPHERE.map(|t| (-(t as f64) * airmass).exp() as f32);
    Px {
        lat,
        lon,
        p_ecef_m: p,
        trans: trans as f32,
        tau: tau as f32,
        add,
        ext,
        sky,
    }
}

/// Squared angular distance on the globe between two ground points
/// (locally flat), NaN when the second is off the Earth.
#[inline]
fn step2(lat: f64, lon: f64, lat2: f64, lon2: f64) -> f64 {
    let mut dl = lon2 - lon;
    if dl > std::f64::consts::PI {
        dl -= std::f64::consts::TAU;
    } else if dl < -std::f64::consts::PI {
        dl += std::f64::consts::TAU;
    }
    let (dn, de) = (lat2 - lat, lat.cos() * dl);
    dn * dn + de * de
}

fn second_pass(s: &FrameShading<'_>, px: &[Px], w: usize, h: usize, col: usize, row: usize) -> Rgb {
    let i = row * w + col;
    let p = &px[i];
    if p.lat.is_nan() {
        return [0.0; 3];
    }
    let step = |j: usize| Some(step2(p.lat, p.lon, px[j].lat, px[j].lon)).filter(|v| !v.is_nan());
    let nx = if col + 1 < w { step(i + 1) } else { None }
        .or_else(|| if col > 0 { step(i - 1) } else { None });
    let ny = if row + 1 < h { step(i + w) } else { None }
        .or_else(|| if row > 0 { step(i - w) } else { None });
    let fp = nx.unwrap_or(0.0).max(ny.unwrap_or(0.0)).sqrt();
    let sharp = s.texture.sample(p.lat, p.lon, fp) as f64;
    let diffuse = if p.trans < 0.999 {
        let r = s.earth.semi_axes_m().0;
        s.texture.sample(p.lat, p.lon, fp.max(DIFFUSE_M / r)) as f64
    } else {
        0.0
    };
    let t = p.trans as f64;
    let lamps = sharp * t + 0.45 * diffuse * (1.0 - t);
    // Lamp colour: a smooth field at ~25 km thresholded to the LED share
    // (only where there is light to colour).
    let led = if lamps > 1e-5 {
        let u = 0.5 + 0.5 * s.lamps.fbm(p.p_ecef_m / 25_000.0, 3, 0.5);
        let th = 0.5 + 0.6 * (0.5 - s.led_share);
        smoothstep(th - 0.08, th + 0.08, u) as f32
    } else {
        0.0
    };
    let mut out = [0f32; 3];
    for c in 0..3 {
        let tint = SODIUM[c] + led * (LED[c] - SODIUM[c]);
        out[c] = ((lamps as f32) * tint + p.add[c]) * p.ext[c];
    }
    out
}

/// Length of the part of the ray `o + t·d` (unit `d`) with t ∈ [a, b] that
/// lies inside the sphere of radius `r` about the Earth's centre.
#[inline]
fn inside_length(tc: f64, p2: f64, r: f64, a: f64, b: f64) -> f64 {
    let q = r * r - p2;
    if q <= 0.0 || b <= a {
        return 0.0;
    }
    let hh = q.sqrt();
    let lo = (tc - hh).max(a);
    let hi = (tc + hh).min(b);
    (hi - lo).max(0.0)
}

/// Airglow along a ray from `o` (unit `d`) up to `t_hit` (or to infinity),
/// linear RGB: two emitting shells above a sphere of radius `r_earth`, the
/// part beyond the tangent point dimmed by the lower atmosphere. `level` is
/// the radiance of a ray grazing the green shell.
fn airglow(o: DVec3, d: DVec3, t_hit: Option<f64>, r_earth: f64, level: f64) -> Rgb {
    if level <= 0.0 {
        return [0.0; 3];
    }
    let tc = -o.dot(d);
    let p2 = (o.length_squared() - tc * tc).max(0.0);
    let tangent_h = p2.sqrt() - r_earth;
    let end = t_hit.unwrap_or(f64::INFINITY);
    let far_t = if tangent_h < 0.0 {
        0.0
    } else {
        (-12.0 * (-tangent_h / 7_000.0).exp()).exp()
    };
    // Emission per metre so that a tangent ray through a shell 8 km thick
    // (path ≈ 2·√(2·R·8 km) ≈ 640 km) gives `level`.
    let per_m = level / 640_000.0;
    let shell = |lo_h: f64, hi_h: f64| -> f64 {
        let (r0, r1) = (r_earth + lo_h, r_earth + hi_h);
        let near_end = tc.min(end);
        let near =
            inside_length(tc, p2, r1, 0.0, near_end) - inside_length(tc, p2, r0, 0.0, near_end);
        let far = inside_length(tc, p2, r1, tc.max(0.0), end)
            - inside_length(tc, p2, r0, tc.max(0.0), end);
        per_m * (near.max(0.0) + far_t * far.max(0.0))
    };
    let g = shell(94_000.0, 102_000.0);
    let o2 = 0.55 * shell(84_000.0, 92_000.0);
    [0, 1, 2].map(|c| (g * AIRGLOW_GREEN[c] as f64 + o2 * AIRGLOW_ORANGE[c] as f64) as f32)
}

/// Add the stars visible above the limb (more than 60 km above the
/// surface along the line of sight) to the sky planes, as Gaussian spots
/// (σ = 0.7 px). `gmst_rad` turns the inertial directions into ECEF.
/// Returns the number of stars drawn.
pub fn add_stars(
    layers: &mut Layers,
    stars: &StarField,
    cam: &TrueCamera,
    earth: &EarthModel,
    gmst_rad: f64,
) -> usize {
    let (w, h) = (layers.width as i64, layers.height as i64);
    let (s, c) = gmst_rad.sin_cos();
    let o = cam.camera.position_ecef_m;
    let mut drawn = 0;
    for ((d, &f), col) in stars
        .dirs_inertial
        .iter()
        .zip(&stars.flux)
        .zip(&stars.colour)
    {
        let dir = DVec3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z);
        let Some((x, y)) = cam.project_dir(dir) else {
            continue;
        };
        if !(x > -2.0 && y > -2.0 && x < w as f64 + 2.0 && y < h as f64 + 2.0) {
            continue;
        }
        if crate::raycast::intersect_height(earth, o, dir, 60_000.0).is_some() {
            continue;
        }
        drawn += 1;
        let (cx, cy) = (x.floor() as i64, y.floor() as i64);
        let mut wsum = 0.0f64;
        let mut taps = [(0usize, 0f64); 25];
        let mut n = 0;
        for dy in -2..=2 {
            for dx in -2..=2 {
                let (ix, iy) = (cx + dx, cy + dy);
                let (ux, uy) = (ix as f64 + 0.5 - x, iy as f64 + 0.5 - y);
                let g = (-(ux * ux + uy * uy) / (2.0 * 0.49)).exp();
                wsum += g;
                if ix >= 0 && iy >= 0 && ix < w && iy < h {
                    taps[n] = ((iy * w + ix) as usize, g);
                    n += 1;
                }
            }
        }
        for &(i, g) in &taps[..n] {
            let v = (g / wsum) as f32 * f;
            for ch in 0..3 {
                layers.sky[ch][i] += v * col[ch];
            }
        }
    }
    drawn
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn airglow_peaks_just_above_the_limb_and_is_faint_towards_nadir() {
        let r = 6_371_000.0;
        let o = DVec3::new(r + 420_000.0, 0.0, 0.0);
        // Rays in the x–z plane at tangent height h (impact parameter r + h).
        let ray = |h: f64| {
            let b = (r + h) / o.x;
            DVec3::new(-(1.0 - b * b).sqrt(), 0.0, b)
        };
        let g = |h: f64| {
            let d = ray(h);
            let hit = crate::raycast::intersect(&EarthModel::Sphere { radius_m: r }, o, d)
                .map(|p| (p - o).length());
            airglow(o, d, hit, r, 0.03)[1]
        };
        let peak = g(96_000.0);
        assert!(peak > 0.02 && peak < 0.06, "{peak}");
        assert!(g(150_000.0) == 0.0, "above the shells");
        assert!(
            g(60_000.0) < 0.6 * peak,
            "below the band, the far side is dimmed"
        );
        let nadir = airglow(o, -DVec3::X, Some(420_000.0), r, 0.03)[1];
        assert!(nadir > 0.0 && nadir < peak / 30.0, "{nadir} vs {peak}");
    }

    #[test]
    fn cloud_threshold_gives_the_asked_cover() {
        let mut rng = Rng::new(3);
        let pts: Vec<DVec3> = (0..4000)
            .map(|_| {
                let (la, lo) = (rng.range(0.70, 0.80), rng.range(0.15, 0.25));
                crate::earth::EarthModel::Wgs84.to_ecef(crate::earth::Geodetic {
                    lat_rad: la,
                    lon_rad: lo,
                    height_m: 0.0,
                })
            })
            .collect();
        for cover in [0.1, 0.3, 0.6] {
            let f = CloudField::new(9, 300_000.0, 2.0, &pts, cover);
            let covered =
                pts.iter().filter(|&&p| f.tau(p, 0.0) > 0.0).count() as f64 / pts.len() as f64;
            assert!((covered - cover).abs() < 0.05, "{covered} vs {cover}");
        }
    }
}
