//! The reference as seen from the camera centre: the blind solver's
//! catalogue.
//!
//! Every direction from the ISS that meets the Earth is mapped on a
//! Lambert azimuthal equal-area (LAEA) raster centred on the geocentric
//! nadir: for a unit direction d at angle α from the nadir c,
//! (X, Y) = √(2 / (1 + cos α)) · (d·e₁, d·e₂), |(X, Y)| = 2 sin(α/2), with
//! (e₁, e₂) a tangent basis (e₁ east at the sub-satellite point). The map is
//! one square raster of side n pixels of Δ (LAEA units, = radians at the
//! centre); pixel (u, v) has its centre at
//! X = (u + 0.5 − n/2)·Δ, Y = (n/2 − v − 0.5)·Δ. It holds the comparison
//! signal of [`super::photo::signal`] (log-luminance minus its blur), with
//! space at luminance 0, so photo and map compare like with like.
//!
//! The projection needs one square root per lookup (no trigonometry), and
//! its distortion at the limb (≈ 70° from the nadir) is ±23 % between the
//! radial and the tangential scale, well within what the search tolerates.

use glam::DVec3;

use crate::earth::EarthModel;
use crate::raycast::intersect;
use crate::texture::Texture;
use crate::{Error, Result};

/// The camera centre and the directions that follow from it.
#[derive(Clone, Copy, Debug)]
pub struct Geometry {
    pub position_ecef_m: DVec3,
    /// Geocentric nadir, unit ECEF.
    pub nadir_ecef: DVec3,
    /// Tangent basis of the map (e₁ east at the sub-point, e₂ = c × e₁,
    /// which is south: c points down).
    pub e1: DVec3,
    pub e2: DVec3,
    /// Distance from the Earth's centre, metres.
    pub radius_m: f64,
    /// Surface radius below the camera, metres.
    pub surface_radius_m: f64,
    /// Angle between the nadir and the Earth's limb, radians.
    pub limb_angle_rad: f64,
}

impl Geometry {
    pub fn new(earth: &EarthModel, position_ecef_m: DVec3) -> Result<Geometry> {
        let r = position_ecef_m.length();
        if !(r.is_finite() && r > 0.0) {
            return Err(Error::param(
                "camera position",
                format!("{position_ecef_m:?} is not a point above the Earth"),
            ));
        }
        let g = earth.to_geodetic(position_ecef_m);
        let surface = r - g.height_m;
        if !(g.height_m > 1_000.0 && surface > 0.0) {
            return Err(Error::param(
                "camera position",
                format!(
                    "{:.0} m above the surface: the blind solver needs a camera in orbit",
                    g.height_m
                ),
            ));
        }
        let c = -position_ecef_m / r;
        let east = DVec3::new(-g.lon_rad.sin(), g.lon_rad.cos(), 0.0);
        let e1 = (east - c * c.dot(east)).normalize();
        let e2 = c.cross(e1);
        Ok(Geometry {
            position_ecef_m,
            nadir_ecef: c,
            e1,
            e2,
            radius_m: r,
            surface_radius_m: surface,
            limb_angle_rad: (surface / r).clamp(-1.0, 1.0).asin(),
        })
    }

    /// Angle from the nadir of the ray tangent to the shell `height_m`
    /// above the surface, radians.
    pub fn tangent_angle_rad(&self, height_m: f64) -> f64 {
        ((self.surface_radius_m + height_m) / self.radius_m)
            .clamp(-1.0, 1.0)
            .asin()
    }

    /// LAEA coordinates (X, Y) of a unit direction.
    #[inline]
    pub fn laea(&self, d: DVec3) -> (f64, f64) {
        let ca = d.dot(self.nadir_ecef);
        let k = (2.0 / (1.0 + ca).max(1e-12)).sqrt();
        (k * d.dot(self.e1), k * d.dot(self.e2))
    }

    /// Unit direction of LAEA coordinates (X, Y) (|(X, Y)| ≤ 2).
    #[inline]
    pub fn direction(&self, x: f64, y: f64) -> DVec3 {
        let r2 = x * x + y * y;
        let ca = 1.0 - 0.5 * r2;
        let s = (1.0 - 0.25 * r2).max(0.0).sqrt(); // sin α / ρ
        ca * self.nadir_ecef + s * (x * self.e1 + y * self.e2)
    }
}

/// The map (see the module docs).
#[derive(Clone, Debug)]
pub struct SkyMap {
    pub geometry: Geometry,
    /// Side, pixels.
    pub n: usize,
    /// Pixel size, LAEA units (radians at the centre).
    pub pixel: f64,
    /// Reference luminance (0 in space), row-major.
    pub luminance: Vec<f32>,
    /// The comparison signal, row-major.
    pub signal: Vec<f32>,
    /// Whether the pixel's ray meets the Earth.
    pub hit: Vec<bool>,
    /// Cosine of the largest nadir angle on the map.
    cos_max: f64,
    half: f64,
    inv_pixel: f64,
}

impl SkyMap {
    /// Render the reference seen from `g` at `pixel_rad` (the working
    /// resolution of the photo it is compared with).
    pub fn render(
        g: &Geometry,
        earth: &EarthModel,
        texture: &Texture,
        pixel_rad: f64,
    ) -> Result<SkyMap> {
        if !(pixel_rad.is_finite() && pixel_rad > 1e-4) {
            return Err(Error::param(
                "sky map pixel",
                format!("{pixel_rad} rad is not > 1e-4"),
            ));
        }
        let alpha_max = (g.limb_angle_rad + 1.5f64.to_radians()).min(std::f64::consts::PI * 0.95);
        let rho_max = 2.0 * (0.5 * alpha_max).sin();
        let n = 2 * (rho_max / pixel_rad).ceil() as usize + 4;
        if n > 4096 {
            return Err(Error::Limits {
                message: format!(
                    "a sky map of {n}×{n} px at {:.3}° is too large (4096 at most): raise [blind] min_pixel_deg",
                    pixel_rad.to_degrees()
                ),
            });
        }
        let half = n as f64 * 0.5;
        let surface_r = g.surface_radius_m;
        let rows: Vec<(Vec<f32>, Vec<bool>)> = {
            use rayon::prelude::*;
            (0..n)
                .into_par_iter()
                .map(|v| {
                    let mut lum = vec![0.0f32; n];
                    let mut hit = vec![false; n];
                    let y = (half - v as f64 - 0.5) * pixel_rad;
                    for u in 0..n {
                        let x = (u as f64 + 0.5 - half) * pixel_rad;
                        if x * x + y * y > rho_max * rho_max {
                            continue;
                        }
                        let d = g.direction(x, y);
                        let Some(p) = intersect(earth, g.position_ecef_m, d) else {
                            continue;
                        };
                        let geo = earth.to_geodetic(p);
                        let up = earth.up(geo.lat_rad, geo.lon_rad);
                        let t = (p - g.position_ecef_m).length();
                        let cos_inc = (-d.dot(up)).max(0.05);
                        // The pixel's ground footprint, as a great-circle angle.
                        let fp = t * pixel_rad / cos_inc.sqrt() / surface_r;
                        lum[u] = texture.sample(geo.lat_rad, geo.lon_rad, fp);
                        hit[u] = true;
                    }
                    (lum, hit)
                })
                .collect()
        };
        let mut luminance = Vec::with_capacity(n * n);
        let mut hit = Vec::with_capacity(n * n);
        for (l, h) in rows {
            luminance.extend(l);
            hit.extend(h);
        }
        let signal = map_signal(&luminance, &hit, n);
        Ok(SkyMap {
            geometry: *g,
            n,
            pixel: pixel_rad,
            luminance,
            signal,
            hit,
            cos_max: alpha_max.cos(),
            half,
            inv_pixel: 1.0 / pixel_rad,
        })
    }

    /// Bilinear signal at a unit direction (0 beyond the map).
    #[inline]
    pub fn signal_at(&self, d: DVec3) -> f32 {
        let g = &self.geometry;
        let ca = d.dot(g.nadir_ecef);
        if ca < self.cos_max {
            return 0.0;
        }
        let k = (2.0 / (1.0 + ca)).sqrt();
        let x = k * d.dot(g.e1);
        let y = k * d.dot(g.e2);
        let fu = x * self.inv_pixel + self.half - 0.5;
        let fv = self.half - y * self.inv_pixel - 0.5;
        bilinear(&self.signal, self.n, fu, fv)
    }

    /// Luminance of the nearest map pixel in a direction (0 beyond the map).
    #[inline]
    pub fn luminance_at(&self, d: DVec3) -> f32 {
        let g = &self.geometry;
        let ca = d.dot(g.nadir_ecef);
        if ca < self.cos_max {
            return 0.0;
        }
        let k = (2.0 / (1.0 + ca)).sqrt();
        let u = (k * d.dot(g.e1) * self.inv_pixel + self.half).floor();
        let v = (self.half - k * d.dot(g.e2) * self.inv_pixel).floor();
        if u < 0.0 || v < 0.0 || u >= self.n as f64 || v >= self.n as f64 {
            return 0.0;
        }
        self.luminance[v as usize * self.n + u as usize]
    }

    /// Fraction of the map's pixels (inside the disc) whose ray meets the Earth.
    pub fn hit_count(&self) -> usize {
        self.hit.iter().filter(|h| **h).count()
    }
}

#[inline]
fn bilinear(v: &[f32], n: usize, fu: f64, fv: f64) -> f32 {
    if !(fu >= 0.0 && fv >= 0.0) {
        return 0.0;
    }
    let (u0, v0) = (fu as usize, fv as usize);
    if u0 + 1 >= n || v0 + 1 >= n {
        return 0.0;
    }
    let (a, b) = ((fu - u0 as f64) as f32, (fv - v0 as f64) as f32);
    let i = v0 * n + u0;
    let top = v[i] + a * (v[i + 1] - v[i]);
    let bot = v[i + n] + a * (v[i + n + 1] - v[i + n]);
    top + b * (bot - top)
}

/// The comparison signal of the map: ln(ε + L) minus its blur over the
/// whole raster (space is luminance 0), ε = the 60th percentile of the lit
/// values the Earth shows (floored), so that the many dark texels of land
/// and sea do not set the contrast.
fn map_signal(lum: &[f32], hit: &[bool], n: usize) -> Vec<f32> {
    let mut lit: Vec<f32> = lum
        .iter()
        .zip(hit)
        .filter(|(v, h)| **h && **v > 0.0)
        .map(|(v, _)| *v)
        .collect();
    let eps = if lit.is_empty() {
        1e-5
    } else {
        let k = ((lit.len() as f64 * 0.6) as usize).min(lit.len() - 1);
        (*lit.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1).max(1e-5)
    };
    let all = vec![true; n * n];
    super::photo::signal_with_eps(lum, &all, n, n, eps)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geometry() -> Geometry {
        let earth = EarthModel::Wgs84;
        let p = earth.to_ecef(crate::earth::Geodetic::from_degrees(41.0, -88.0, 410e3));
        Geometry::new(&earth, p).unwrap()
    }

    #[test]
    fn laea_round_trips_and_is_equal_area_at_the_centre() {
        let g = geometry();
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-1.0, 0.5), (0.0, 1.15)] {
            let d = g.direction(x, y);
            assert!((d.length() - 1.0).abs() < 1e-12);
            let (xx, yy) = g.laea(d);
            assert!((xx - x).abs() < 1e-12 && (yy - y).abs() < 1e-12);
        }
        // |(X, Y)| = 2 sin(α/2).
        let d = g.direction(0.6, 0.0);
        let alpha = d.dot(g.nadir_ecef).acos();
        assert!((2.0 * (alpha / 2.0).sin() - 0.6).abs() < 1e-12);
    }

    #[test]
    fn limb_angle_of_the_iss_is_about_70_degrees() {
        let g = geometry();
        let a = g.limb_angle_rad.to_degrees();
        assert!((69.0..71.5).contains(&a), "{a}");
        assert!(g.tangent_angle_rad(100e3) > g.limb_angle_rad);
        // The ray at the limb angle grazes the Earth; just inside it hits.
        let earth = EarthModel::Wgs84;
        let inside = (g.limb_angle_rad - 0.2f64.to_radians()).sin();
        let d = (g.nadir_ecef * (1.0 - inside * inside).sqrt() + g.e2 * inside).normalize();
        assert!(intersect(&earth, g.position_ecef_m, d).is_some());
        let outside = (g.limb_angle_rad + 0.5f64.to_radians()).sin();
        let d = (g.nadir_ecef * (1.0 - outside * outside).sqrt() + g.e2 * outside).normalize();
        assert!(intersect(&earth, g.position_ecef_m, d).is_none());
    }

    #[test]
    fn the_map_shows_a_lit_texel_where_it_is() {
        // A black globe with one bright square at (44° N, −86° E).
        let (w, h) = (720, 360);
        let mut lum = vec![0.0f32; w * h];
        let (lat, lon) = (44.0f64, -86.0f64);
        let (c, r) = (
            ((lon + 180.0) * 2.0) as usize,
            ((90.0 - lat) * 2.0) as usize,
        );
        for dy in 0..2 {
            for dx in 0..2 {
                lum[(r + dy) * w + c + dx] = 1.0;
            }
        }
        let tex = crate::texture::Texture::from_luminance_with(
            w,
            h,
            lum,
            std::path::Path::new("test"),
            &crate::texture::TextureOptions {
                black_level: crate::texture::BlackLevel::None,
                max_width: None,
            },
        )
        .unwrap();
        let earth = EarthModel::Wgs84;
        let g = geometry();
        let m = SkyMap::render(&g, &earth, &tex, 0.5f64.to_radians()).unwrap();
        // Direction to the centre of the bright square (rows 92–93 span
        // 44°–43° N, columns 188–189 span 86°–85° W).
        let target = earth.to_ecef(crate::earth::Geodetic::from_degrees(
            lat - 0.5,
            lon + 0.5,
            0.0,
        ));
        let d = (target - g.position_ecef_m).normalize();
        let (x, y) = g.laea(d);
        let u = x / m.pixel + m.n as f64 * 0.5 - 0.5;
        let v = m.n as f64 * 0.5 - y / m.pixel - 0.5;
        // From 410 km a 1° square spans ~10° of the view, so the map shows
        // a plateau: its luminance-weighted centroid is where the square is.
        let (mut sw, mut su, mut sv) = (0.0f64, 0.0f64, 0.0f64);
        for vv in 0..m.n {
            for uu in 0..m.n {
                let l = m.luminance[vv * m.n + uu] as f64;
                sw += l;
                su += l * uu as f64;
                sv += l * vv as f64;
            }
        }
        assert!(sw > 0.0);
        let (cu, cv) = (su / sw, sv / sw);
        assert!(
            (cu - u).abs() <= 2.0 && (cv - v).abs() <= 2.0,
            "light centroid ({cu:.1}, {cv:.1}), expected near ({u:.1}, {v:.1})"
        );
        // Nothing lit far from it.
        let far = g.direction(-x, -y);
        assert_eq!(m.luminance_at(far), 0.0);
        assert!(m.signal_at(d) > 0.0, "the signal is positive on the light");
        assert!(m.hit_count() > m.n * m.n / 2);
    }
}
