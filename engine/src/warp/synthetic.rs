//! A smooth, exactly invertible synthetic mapping between photo pixels and
//! longitude/latitude, for tests and benchmarks of the warp (the same camera
//! as `../shared/peers/gdal_tps/camera_model.py`, so numbers are comparable):
//! a pinhole camera above a spherical Earth, tilted off-nadir, with radial
//! (barrel) distortion. The mapping is non-linear (keystone, Earth curvature,
//! lens distortion) the way a real oblique ISS photo is.
//!
//! Pixels follow the crate convention ((0, 0) = top-left corner, centres at
//! +0.5); longitudes and latitudes are in degrees because they feed GCP
//! lists and GDAL files directly.

use super::Gcp;
use glam::DVec3;

/// Radius of the spherical Earth of this model, metres (IUGG mean radius, as
/// the peer script uses).
pub const RADIUS_M: f64 = 6_371_008.8;

/// The synthetic camera. Build with [`SyntheticCamera::peer`] or
/// [`SyntheticCamera::new`].
#[derive(Clone, Copy, Debug)]
pub struct SyntheticCamera {
    pub width: u32,
    pub height: u32,
    pub focal_px: f64,
    /// Radial distortion `x_d = x_n (1 + k1 r² + k2 r⁴)` in focal units.
    pub k1: f64,
    pub k2: f64,
    centre_ecef_m: DVec3,
    /// Boresight, image-right and image-down unit vectors (ECEF).
    forward: DVec3,
    right: DVec3,
    down: DVec3,
}

fn sph_to_ecef(lon_deg: f64, lat_deg: f64, r: f64) -> DVec3 {
    let (sl, cl) = lon_deg.to_radians().sin_cos();
    let (sp, cp) = lat_deg.to_radians().sin_cos();
    DVec3::new(r * cp * cl, r * cp * sl, r * sp)
}

impl SyntheticCamera {
    /// The peer benchmark's camera: 4256×2832 px, 420 km above 48.5° N
    /// 10° E, tilted 15° off nadir towards azimuth 30°, focal 3300 px,
    /// k1 = −0.03, k2 = 0.002 (footprint ~680 × 420 km).
    pub fn peer() -> Self {
        Self::new(
            4256, 2832, 10.0, 48.5, 420e3, 15.0, 30.0, 3300.0, -0.03, 0.002,
        )
    }

    /// A camera at `alt_m` above (`lon0_deg`, `lat0_deg`), its boresight
    /// tilted `tilt_deg` from nadir towards azimuth `tilt_azimuth_deg`
    /// (clockwise from north); image up is the tilt direction (north when
    /// looking straight down).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        width: u32,
        height: u32,
        lon0_deg: f64,
        lat0_deg: f64,
        alt_m: f64,
        tilt_deg: f64,
        tilt_azimuth_deg: f64,
        focal_px: f64,
        k1: f64,
        k2: f64,
    ) -> Self {
        let c = sph_to_ecef(lon0_deg, lat0_deg, RADIUS_M + alt_m);
        let up = c.normalize();
        let (lon, lat) = (lon0_deg.to_radians(), lat0_deg.to_radians());
        let east = DVec3::new(-lon.sin(), lon.cos(), 0.0);
        let north = DVec3::new(-lat.sin() * lon.cos(), -lat.sin() * lon.sin(), lat.cos());
        let (th, az) = (tilt_deg.to_radians(), tilt_azimuth_deg.to_radians());
        let t = az.cos() * north + az.sin() * east;
        let forward = (-th.cos() * up + th.sin() * t).normalize();
        let mut v_up = t - t.dot(forward) * forward;
        if v_up.length() < 1e-9 {
            v_up = north - north.dot(forward) * forward;
        }
        let v_up = v_up.normalize();
        SyntheticCamera {
            width,
            height,
            focal_px,
            k1,
            k2,
            centre_ecef_m: c,
            forward,
            right: forward.cross(v_up).normalize(),
            down: -v_up,
        }
    }

    /// The same view at `factor` times the resolution (size and focal
    /// length scaled; distortion is in focal units and stays).
    pub fn scaled(&self, factor: f64) -> Self {
        SyntheticCamera {
            width: (f64::from(self.width) * factor).round() as u32,
            height: (f64::from(self.height) * factor).round() as u32,
            focal_px: self.focal_px * factor,
            ..*self
        }
    }

    fn principal_point(&self) -> (f64, f64) {
        (f64::from(self.width) / 2.0, f64::from(self.height) / 2.0)
    }

    /// Ground position (lon, lat degrees) seen at pixel position `(p, l)`,
    /// or `None` when the ray misses the Earth.
    pub fn pixel_to_lonlat(&self, p: f64, l: f64) -> Option<(f64, f64)> {
        let (cx, cy) = self.principal_point();
        let (xd, yd) = ((p - cx) / self.focal_px, (l - cy) / self.focal_px);
        // Undistort by fixed-point iteration (the distortion is mild).
        let (mut xn, mut yn) = (xd, yd);
        for _ in 0..30 {
            let r2 = xn * xn + yn * yn;
            let s = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
            xn = xd / s;
            yn = yd / s;
        }
        let ray = (self.forward + xn * self.right + yn * self.down).normalize();
        let c = self.centre_ecef_m;
        let cb = ray.dot(c);
        let disc = cb * cb - (c.dot(c) - RADIUS_M * RADIUS_M);
        if disc < 0.0 {
            return None;
        }
        let x = c + (-cb - disc.sqrt()) * ray;
        Some((
            x.y.atan2(x.x).to_degrees(),
            (x.z / RADIUS_M).clamp(-1.0, 1.0).asin().to_degrees(),
        ))
    }

    /// Pixel position at which ground point (lon, lat degrees) is seen.
    pub fn lonlat_to_pixel(&self, lon_deg: f64, lat_deg: f64) -> (f64, f64) {
        let dv = sph_to_ecef(lon_deg, lat_deg, RADIUS_M) - self.centre_ecef_m;
        let zc = dv.dot(self.forward);
        let (xn, yn) = (dv.dot(self.right) / zc, dv.dot(self.down) / zc);
        let r2 = xn * xn + yn * yn;
        let s = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        let (cx, cy) = self.principal_point();
        (cx + self.focal_px * xn * s, cy + self.focal_px * yn * s)
    }

    /// `n` noise-free GCPs at uniformly random pixel positions inside the
    /// image (deterministic for a given `seed`).
    pub fn gcps(&self, n: usize, seed: u64) -> Vec<Gcp> {
        let r = uniform(2 * n, seed);
        (0..n)
            .filter_map(|i| {
                let p = r[2 * i] * f64::from(self.width);
                let l = r[2 * i + 1] * f64::from(self.height);
                self.pixel_to_lonlat(p, l).map(|(lon, lat)| Gcp {
                    pixel: p,
                    line: l,
                    lon_deg: lon,
                    lat_deg: lat,
                })
            })
            .collect()
    }
}

/// splitmix64 values in [0, 1), deterministic for a seed.
pub fn uniform(n: usize, seed: u64) -> Vec<f64> {
    crate::testing::uniform_f64(n, seed)
}

/// A deterministic stand-in for a night photo: dark noisy background,
/// sparse lights of a sodium-lamp tint, brighter clusters.
pub fn night_lights_rgb(width: u32, height: u32, seed: u64) -> image::RgbImage {
    let n = (width as usize) * (height as usize);
    let r = uniform(n, seed);
    let mut lum = vec![0.0f32; n];
    for (v, &u) in lum.iter_mut().zip(&r) {
        // Background noise ~3 DN; 1 pixel in ~60 lit with a heavy tail.
        *v = 3.0 * u as f32
            + if u > 0.983 {
                (((u - 0.983) / 0.017).powi(4) * 250.0) as f32
            } else {
                0.0
            };
    }
    // Spread each light over its neighbours (3-tap box along both axes).
    let (w, h) = (width as usize, height as usize);
    let mut tmp = lum.clone();
    for y in 0..h {
        for x in 1..w.saturating_sub(1) {
            let i = y * w + x;
            tmp[i] = (lum[i - 1] + lum[i] + lum[i + 1]) / 3.0;
        }
    }
    for y in 1..h.saturating_sub(1) {
        for x in 0..w {
            let i = y * w + x;
            lum[i] = (tmp[i - w] + tmp[i] + tmp[i + w]) / 3.0 * 2.5;
        }
    }
    image::RgbImage::from_fn(width, height, |x, y| {
        let v = lum[y as usize * w + x as usize];
        image::Rgb([
            v.min(255.0) as u8,
            (0.8 * v).min(255.0) as u8,
            (0.45 * v).min(255.0) as u8,
        ])
    })
}

/// The two "coordinate" bands of a `width × height` image: each pixel holds
/// its own centre's column (`i + 0.5`) and row (`j + 0.5`). Warped with
/// bilinear resampling they tell which source position each output pixel
/// sampled (bilinear interpolation of a linear ramp is exact).
pub fn coordinate_bands(width: u32, height: u32) -> (Vec<f32>, Vec<f32>) {
    let (w, h) = (width as usize, height as usize);
    let cols = (0..w * h).map(|i| (i % w) as f32 + 0.5).collect();
    let rows = (0..w * h).map(|i| (i / w) as f32 + 0.5).collect();
    (cols, rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_footprint() {
        let cam = SyntheticCamera::peer();
        for &(p, l) in &[
            (0.0, 0.0),
            (4256.0, 0.0),
            (4256.0, 2832.0),
            (0.0, 2832.0),
            (2128.0, 1416.0),
            (100.5, 2000.25),
        ] {
            let (lon, lat) = cam.pixel_to_lonlat(p, l).unwrap();
            let (p2, l2) = cam.lonlat_to_pixel(lon, lat);
            assert!(
                (p2 - p).abs() < 1e-6 && (l2 - l).abs() < 1e-6,
                "({p},{l}) -> ({p2},{l2})"
            );
        }
        // The peer's footprint: ~676 km along the top edge, ~518 km along
        // the bottom one (camera_model.py prints these).
        let hav = |a: (f64, f64), b: (f64, f64)| {
            let (l1, p1, l2, p2) = (
                a.0.to_radians(),
                a.1.to_radians(),
                b.0.to_radians(),
                b.1.to_radians(),
            );
            let h = ((p2 - p1) / 2.0).sin().powi(2)
                + p1.cos() * p2.cos() * ((l2 - l1) / 2.0).sin().powi(2);
            2.0 * RADIUS_M * h.sqrt().asin() / 1e3
        };
        let c = |p, l| cam.pixel_to_lonlat(p, l).unwrap();
        let top = hav(c(0.0, 0.0), c(4256.0, 0.0));
        let bottom = hav(c(0.0, 2832.0), c(4256.0, 2832.0));
        assert!((top - 676.0).abs() < 5.0, "top edge {top} km");
        assert!((bottom - 518.0).abs() < 5.0, "bottom edge {bottom} km");
    }
}
