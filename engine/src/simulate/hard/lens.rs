//! The true lens of a hard synthetic photo: Brown radial distortion with two
//! terms and a principal point off the image centre. The pipeline's own
//! model ([`crate::camera::Intrinsics`]) has only `k1` and a centred
//! principal point; with `k2 = 0` and no offset the two agree exactly.
//!
//! Conventions: undistorted normalised coordinates `(x, y) = (X/−Z, Y/−Z)`
//! in the camera frame (+Y up), `r² = x² + y²`,
//!
//! ```text
//! x_d = x · (1 + k1 r² + k2 r⁴),   y_d likewise
//! col = W/2 + principal_dx_px + f · x_d
//! row = H/2 + principal_dy_px − f · y_d        (f = focal length in pixels)
//! ```

use glam::DVec3;

use crate::camera::Camera;
use crate::earth::{EarthModel, Geodetic};
use crate::{Error, Result};

/// Two-term Brown radial distortion and a principal-point offset.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BrownLens {
    pub k1: f64,
    pub k2: f64,
    /// Principal point minus the image centre, pixels (+x right, +y down).
    pub principal_dx_px: f64,
    pub principal_dy_px: f64,
}

impl BrownLens {
    /// The radial factor `1 + k1 r² + k2 r⁴` at `r²`.
    #[inline]
    fn factor(&self, r2: f64) -> f64 {
        1.0 + r2 * (self.k1 + self.k2 * r2)
    }

    /// Check that the distortion is monotonic out to `r_max` (normalised
    /// radius, e.g. the image corner's), so that every pixel has one ray.
    pub fn validate(&self, r_max: f64) -> Result<()> {
        let v = [self.k1, self.k2, self.principal_dx_px, self.principal_dy_px];
        if !v.iter().all(|x| x.is_finite()) || self.k1.abs() > 1.0 {
            return Err(Error::param(
                "lens",
                format!("{self:?}: k1 must be within ±1 and every value finite"),
            ));
        }
        // d/dr [r (1 + k1 r² + k2 r⁴)] = 1 + 3 k1 r² + 5 k2 r⁴ > 0 on [0, r_max].
        let monotonic = (0..=100).all(|i| {
            let r2 = (r_max * i as f64 / 100.0).powi(2);
            1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2 > 0.05
        });
        if !monotonic {
            return Err(Error::param(
                "lens",
                format!("{self:?}: the distortion folds over before the radius {r_max:.3}"),
            ));
        }
        Ok(())
    }
}

/// A placed camera with the full true lens: `camera` holds the pose and the
/// intrinsics (whose `k1` equals `lens.k1`); `lens` adds `k2` and the
/// principal point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrueCamera {
    pub camera: Camera,
    pub lens: BrownLens,
}

impl TrueCamera {
    /// `camera` with `lens` (the intrinsics' `k1` is set to the lens's).
    pub fn new(camera: Camera, lens: BrownLens) -> TrueCamera {
        let mut camera = camera;
        camera.intrinsics.k1 = lens.k1;
        TrueCamera { camera, lens }
    }

    /// The normalised radius of the farthest image corner from the
    /// principal point.
    pub fn corner_radius(&self) -> f64 {
        let k = &self.camera.intrinsics;
        let f = k.focal_px();
        let (w, h) = (k.width_px as f64, k.height_px as f64);
        let dx = 0.5 * w + self.lens.principal_dx_px.abs();
        let dy = 0.5 * h + self.lens.principal_dy_px.abs();
        dx.hypot(dy) / f
    }

    /// Continuous pixel position of undistorted normalised coordinates.
    #[inline]
    pub fn normalised_to_pixel(&self, x: f64, y: f64) -> (f64, f64) {
        let k = &self.camera.intrinsics;
        let f = k.focal_px();
        let d = self.lens.factor(x * x + y * y);
        (
            0.5 * k.width_px as f64 + self.lens.principal_dx_px + f * x * d,
            0.5 * k.height_px as f64 + self.lens.principal_dy_px - f * y * d,
        )
    }

    /// Undistorted normalised coordinates of a continuous pixel position
    /// (Newton on the radius).
    #[inline]
    pub fn pixel_to_normalised(&self, px: f64, py: f64) -> (f64, f64) {
        let k = &self.camera.intrinsics;
        let f = k.focal_px();
        let xd = (px - 0.5 * k.width_px as f64 - self.lens.principal_dx_px) / f;
        let yd = (0.5 * k.height_px as f64 + self.lens.principal_dy_px - py) / f;
        let rd = xd.hypot(yd);
        if rd == 0.0 || (self.lens.k1 == 0.0 && self.lens.k2 == 0.0) {
            return (xd, yd);
        }
        let (k1, k2) = (self.lens.k1, self.lens.k2);
        let mut r = rd;
        for _ in 0..30 {
            let r2 = r * r;
            let g = r * (1.0 + r2 * (k1 + k2 * r2)) - rd;
            let dg = 1.0 + r2 * (3.0 * k1 + 5.0 * k2 * r2);
            let step = g / dg;
            r -= step;
            if step.abs() < 1e-15 {
                break;
            }
        }
        let s = r / rd;
        (xd * s, yd * s)
    }

    /// Unit ray in ECEF through a continuous pixel position.
    #[inline]
    pub fn ray_dir_ecef(&self, px: f64, py: f64) -> DVec3 {
        let (x, y) = self.pixel_to_normalised(px, py);
        (self.camera.rot_cam_to_ecef * DVec3::new(x, y, -1.0)).normalize()
    }

    /// Where an ECEF point (or direction, for `p_ecef_m` far away) projects,
    /// or `None` behind the camera. Occlusion is not tested.
    #[inline]
    pub fn project_ecef(&self, p_ecef_m: DVec3) -> Option<(f64, f64)> {
        self.project_dir(p_ecef_m - self.camera.position_ecef_m)
    }

    /// Where a direction from the camera (ECEF, any length) projects.
    #[inline]
    pub fn project_dir(&self, dir_ecef: DVec3) -> Option<(f64, f64)> {
        let c = self.camera.rot_cam_to_ecef.transpose() * dir_ecef;
        if c.z >= 0.0 {
            return None;
        }
        Some(self.normalised_to_pixel(c.x / -c.z, c.y / -c.z))
    }

    /// The ground point of a pixel on `earth`, or `None` when the ray misses.
    pub fn pixel_to_ground(&self, earth: &EarthModel, px: f64, py: f64) -> Option<Geodetic> {
        let d = self.ray_dir_ecef(px, py);
        let p = crate::raycast::intersect(earth, self.camera.position_ecef_m, d)?;
        let (lat_rad, lon_rad) = earth.surface_lat_lon(p);
        Some(Geodetic {
            lat_rad,
            lon_rad,
            height_m: 0.0,
        })
    }

    /// The pixel where a ground point is seen, or `None` when it is behind
    /// the camera or hidden by the Earth.
    pub fn ground_to_pixel(&self, earth: &EarthModel, g: Geodetic) -> Option<(f64, f64)> {
        let p = earth.to_ecef(g);
        let o = self.camera.position_ecef_m;
        let hit = crate::raycast::intersect(earth, o, p - o)?;
        if (hit - p).length() > crate::raycast::OCCLUSION_TOLERANCE_M {
            return None;
        }
        self.project_ecef(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use glam::DMat3;

    fn cam(lens: BrownLens) -> TrueCamera {
        let k = Intrinsics {
            width_px: 1600,
            height_px: 1066,
            focal_m: 0.017,
            sensor_width_m: 0.0359,
            sensor_height_m: 0.0239,
            k1: 0.0,
        };
        TrueCamera::new(
            Camera {
                intrinsics: k,
                position_ecef_m: DVec3::new(6.8e6, 0.0, 0.0),
                rot_cam_to_ecef: DMat3::from_cols(DVec3::Y, DVec3::Z, DVec3::X),
            },
            lens,
        )
    }

    #[test]
    fn pixel_ray_pixel_round_trips_to_the_corner() {
        let lens = BrownLens {
            k1: -0.06,
            k2: 0.012,
            principal_dx_px: 9.5,
            principal_dy_px: -6.25,
        };
        let c = cam(lens);
        lens.validate(c.corner_radius()).unwrap();
        for (px, py) in [
            (0.5, 0.5),
            (1599.5, 1065.5),
            (800.0, 533.0),
            (10.0, 900.0),
            (1234.5, 77.25),
        ] {
            let d = c.ray_dir_ecef(px, py);
            let (qx, qy) = c.project_dir(d).unwrap();
            assert!((qx - px).hypot(qy - py) < 1e-8, "{px},{py} -> {qx},{qy}");
        }
        // The principal point is where the optical axis lands.
        let (ax, ay) = c.project_dir(c.camera.forward_ecef()).unwrap();
        assert!(
            (ax - 809.5).abs() < 1e-9 && (ay - 526.75).abs() < 1e-9,
            "{ax},{ay}"
        );
    }

    #[test]
    fn without_k2_and_offset_it_is_the_pipeline_model() {
        let c = cam(BrownLens {
            k1: -0.03,
            ..BrownLens::default()
        });
        for (px, py) in [(3.0, 4.0), (1500.5, 1000.25), (800.0, 533.0)] {
            let a = c.ray_dir_ecef(px, py);
            let b = c.camera.ray_dir_ecef(px, py);
            assert!((a - b).length() < 1e-12);
        }
    }

    #[test]
    fn folding_lenses_are_refused() {
        let c = cam(BrownLens::default());
        let bad = BrownLens {
            k1: -0.5,
            k2: 0.0,
            ..BrownLens::default()
        };
        assert!(bad.validate(c.corner_radius()).is_err());
        assert!(
            BrownLens {
                k1: f64::NAN,
                ..bad
            }
            .validate(1.0)
            .is_err()
        );
        BrownLens::default().validate(c.corner_radius()).unwrap();
    }
}
