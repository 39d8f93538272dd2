//! The camera: pinhole intrinsics (paper §2.2.2), pose in the local N–E–U
//! frame (paper §2.2.3, eqs. 4–12) and the pixel ↔ ray mapping (eqs. 13–14).
//!
//! Pixel convention: (0, 0) is the top-left corner of the top-left pixel;
//! the centre of pixel (col, row) is at (col + 0.5, row + 0.5). Rows grow
//! downwards. The camera looks down its −Z axis with +Y up in the image and
//! +X to the right (Blender's convention, eq. 12).
//!
//! One deliberate difference from the paper's text: eq. 13 makes the
//! normalised coordinate `v` grow downwards (v = −1 on the top row), and eq. 14
//! puts `v` on +Y unchanged, which would show the scene upside down with
//! respect to Blender's render. We use `y_cam = −v · tan(θh/2) / aspect`, so
//! that the top row of a render is the camera's up (towards the horizon in an
//! oblique view), as in the paper's Blender images.

pub mod exif;
pub mod fit;
pub mod pose;
pub mod sensor;

pub use self::exif::{
    PhotoInfo, TimeOffset, read_photo_info, read_photo_info_from_bytes, verify_jpeg,
};
pub use pose::{OrientationMode, Pointing};
pub use sensor::{intrinsics_for_photo, sensor_size_m};

use glam::{DMat3, DVec3};

/// Pinhole intrinsics with optional one-parameter radial distortion.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width_px: u32,
    /// Image height in pixels.
    pub height_px: u32,
    /// Focal length in metres (EXIF FocalLength is in mm).
    pub focal_m: f64,
    /// Physical sensor width in metres (the dimension matching `width_px`).
    pub sensor_width_m: f64,
    /// Physical sensor height in metres.
    pub sensor_height_m: f64,
    /// Radial distortion on normalised image coordinates:
    /// `x_d = x_u · (1 + k1 · r_u²)` with `r_u² = x_u² + y_u²` and
    /// `x_u = X/(−Z)` in the camera frame. 0 = ideal pinhole.
    pub k1: f64,
}

impl Intrinsics {
    /// Horizontal field of view θh = 2·atan(ws / 2f), radians (eq. 3).
    pub fn hfov_rad(&self) -> f64 {
        2.0 * (self.sensor_width_m / (2.0 * self.focal_m)).atan()
    }
    /// Vertical field of view θv = 2·atan(hs / 2f), radians (eq. 3).
    pub fn vfov_rad(&self) -> f64 {
        2.0 * (self.sensor_height_m / (2.0 * self.focal_m)).atan()
    }
    /// Focal length in pixels, from the horizontal field of view and the
    /// image width (square pixels are assumed, as eq. 14 does with W/H).
    pub fn focal_px(&self) -> f64 {
        self.width_px as f64 * self.focal_m / self.sensor_width_m
    }
    /// Same intrinsics for an image resampled to `width_px` × `height_px`.
    pub fn resized(&self, width_px: u32, height_px: u32) -> Intrinsics {
        Intrinsics {
            width_px,
            height_px,
            ..*self
        }
    }
    /// Check that every field is physically meaningful.
    pub fn validate(&self) -> crate::Result<()> {
        if self.width_px == 0 || self.height_px == 0 {
            return Err(crate::Error::param(
                "image size",
                "width and height must be > 0",
            ));
        }
        if !(self.focal_m.is_finite() && self.focal_m > 0.0) {
            return Err(crate::Error::param(
                "focal length",
                format!("{} m is not > 0", self.focal_m),
            ));
        }
        if !(self.sensor_width_m.is_finite() && self.sensor_width_m > 0.0)
            || !(self.sensor_height_m.is_finite() && self.sensor_height_m > 0.0)
        {
            return Err(crate::Error::param(
                "sensor size",
                "width and height must be > 0",
            ));
        }
        if !self.k1.is_finite() || self.k1.abs() > 1.0 {
            return Err(crate::Error::param(
                "k1",
                format!("{} is outside [−1, 1]", self.k1),
            ));
        }
        Ok(())
    }

    /// Normalised undistorted image coordinates (x, y) = (X/−Z, Y/−Z) of a
    /// continuous pixel position. Inverts the radial distortion by Newton
    /// iterations when `k1 ≠ 0`.
    #[inline]
    pub fn pixel_to_normalised(&self, px: f64, py: f64) -> (f64, f64) {
        let f = self.focal_px();
        let xd = (px - 0.5 * self.width_px as f64) / f;
        let yd = (0.5 * self.height_px as f64 - py) / f;
        if self.k1 == 0.0 {
            return (xd, yd);
        }
        // Solve r_d = r_u (1 + k1 r_u²) for r_u.
        let rd = (xd * xd + yd * yd).sqrt();
        if rd == 0.0 {
            return (0.0, 0.0);
        }
        let mut ru = rd;
        for _ in 0..8 {
            let g = ru * (1.0 + self.k1 * ru * ru) - rd;
            let dg = 1.0 + 3.0 * self.k1 * ru * ru;
            ru -= g / dg;
        }
        let s = ru / rd;
        (xd * s, yd * s)
    }

    /// Inverse of [`Intrinsics::pixel_to_normalised`]: continuous pixel position.
    #[inline]
    pub fn normalised_to_pixel(&self, x: f64, y: f64) -> (f64, f64) {
        let d = 1.0 + self.k1 * (x * x + y * y);
        let f = self.focal_px();
        (
            0.5 * self.width_px as f64 + f * x * d,
            0.5 * self.height_px as f64 - f * y * d,
        )
    }
}

/// A placed camera: intrinsics, position and orientation in ECEF.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub intrinsics: Intrinsics,
    /// Optical centre, ECEF metres.
    pub position_ecef_m: DVec3,
    /// Columns are the camera axes x_cam (right), y_cam (up), z_cam (backwards,
    /// the camera looks along −z_cam) expressed in ECEF: R_cam of eq. 12.
    pub rot_cam_to_ecef: DMat3,
}

impl Camera {
    /// Place a camera at an ISS position with the paper's N–E–U pointing.
    ///
    /// The N–E–U frame is built at the sub-satellite point of `position_ecef_m`
    /// on `earth` (geodetic latitude on WGS84, spherical on the sphere);
    /// `velocity_ecef_m_s` defines the Forward-mode reference direction.
    pub fn place(
        intrinsics: Intrinsics,
        earth: &crate::earth::EarthModel,
        position_ecef_m: DVec3,
        velocity_ecef_m_s: DVec3,
        pointing: &Pointing,
    ) -> Camera {
        let sub = earth.to_geodetic(position_ecef_m);
        Camera {
            intrinsics,
            position_ecef_m,
            rot_cam_to_ecef: pose::camera_rotation(
                earth,
                sub.lat_rad,
                sub.lon_rad,
                velocity_ecef_m_s,
                pointing,
            ),
        }
    }

    /// Unit ray direction in ECEF through a continuous pixel position
    /// (eqs. 13–14; pixel centres at +0.5).
    #[inline]
    pub fn ray_dir_ecef(&self, px: f64, py: f64) -> DVec3 {
        let (x, y) = self.intrinsics.pixel_to_normalised(px, py);
        (self.rot_cam_to_ecef * DVec3::new(x, y, -1.0)).normalize()
    }

    /// Unit ray through the centre of pixel (col, row).
    #[inline]
    pub fn ray_dir_pixel_centre(&self, col: u32, row: u32) -> DVec3 {
        self.ray_dir_ecef(col as f64 + 0.5, row as f64 + 0.5)
    }

    /// Viewing direction (the optical axis), unit ECEF.
    pub fn forward_ecef(&self) -> DVec3 {
        -self.rot_cam_to_ecef.z_axis
    }

    /// Continuous pixel position where an ECEF point projects, or `None`
    /// when it lies behind the camera. The result may be outside the image.
    /// Occlusion by the Earth is not tested here (see `raycast`).
    #[inline]
    pub fn project_ecef(&self, p_ecef_m: DVec3) -> Option<(f64, f64)> {
        let c = self.rot_cam_to_ecef.transpose() * (p_ecef_m - self.position_ecef_m);
        if c.z >= 0.0 {
            return None;
        }
        let (x, y) = (c.x / -c.z, c.y / -c.z);
        Some(self.intrinsics.normalised_to_pixel(x, y))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn d3s() -> Intrinsics {
        Intrinsics {
            width_px: 4256,
            height_px: 2832,
            focal_m: 0.028,
            sensor_width_m: 0.036,
            sensor_height_m: 0.0239,
            k1: 0.0,
        }
    }

    #[test]
    fn eq3_field_of_view() {
        let k = d3s();
        assert!((k.hfov_rad() - 2.0 * (18.0f64 / 28.0).atan()).abs() < 1e-12);
        assert!((k.vfov_rad() - 2.0 * (11.95f64 / 28.0).atan()).abs() < 1e-12);
    }

    #[test]
    fn eq13_14_edges_and_centre() {
        // The left edge of the image (px = 0) is at u = −1, i.e. x = −tan(θh/2).
        let k = d3s();
        let (x, y) = k.pixel_to_normalised(0.0, 0.5 * k.height_px as f64);
        assert!((x + (k.hfov_rad() / 2.0).tan()).abs() < 1e-12);
        assert!(y.abs() < 1e-12);
        // Top edge (py = 0) is +tan(θh/2)/aspect: up in the camera frame.
        let (_, y) = k.pixel_to_normalised(0.5 * k.width_px as f64, 0.0);
        let aspect = k.width_px as f64 / k.height_px as f64;
        assert!((y - (k.hfov_rad() / 2.0).tan() / aspect).abs() < 1e-12);
    }

    #[test]
    fn distortion_round_trip() {
        let k = Intrinsics { k1: -0.08, ..d3s() };
        for &(px, py) in &[
            (0.5, 0.5),
            (100.0, 2000.0),
            (4255.5, 2831.5),
            (2128.0, 1416.0),
        ] {
            let (x, y) = k.pixel_to_normalised(px, py);
            let (qx, qy) = k.normalised_to_pixel(x, y);
            assert!(
                (qx - px).abs() < 1e-9 && (qy - py).abs() < 1e-9,
                "{px},{py} -> {qx},{qy}"
            );
        }
    }

    #[test]
    fn project_inverts_ray() {
        let cam = Camera {
            intrinsics: Intrinsics { k1: 0.03, ..d3s() },
            position_ecef_m: DVec3::new(7.0e6, 0.0, 0.0),
            rot_cam_to_ecef: DMat3::from_cols(DVec3::Y, DVec3::Z, DVec3::X),
        };
        let d = cam.ray_dir_ecef(1234.25, 567.75);
        let (px, py) = cam.project_ecef(cam.position_ecef_m + d * 4.0e5).unwrap();
        assert!((px - 1234.25).abs() < 1e-6 && (py - 567.75).abs() < 1e-6);
        assert!(cam.project_ecef(cam.position_ecef_m - d).is_none());
    }
}
