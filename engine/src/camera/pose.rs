//! Camera orientation in the local N–E–U frame: paper §2.2.3, eqs. 4–12.
//!
//! Angles are radians. Sign conventions:
//! - **pitch** θ: off-nadir angle; 0 looks straight down, positive lifts the
//!   line of sight from the nadir D towards the horizontal reference H0
//!   (north in North mode, the ground-projected velocity in Forward mode).
//! - **yaw** ϕ: rotation about Up by the right-hand rule (Rodrigues, eq. 9),
//!   so with Up towards the viewer a positive yaw turns the line of sight
//!   counter-clockwise: from north towards **west** in North mode.
//! - **roll** ρ: rotation of the image axes about the viewing direction
//!   (eqs. 10–11); positive roll turns the image's up vector towards its
//!   right vector (the scene appears rotated counter-clockwise in the image).

use glam::{DMat3, DVec3};

use crate::earth::{EarthModel, Enu};

/// Which horizontal direction pitch is measured towards.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum OrientationMode {
    /// Pitch lifts the line of sight from the nadir towards geographic north.
    #[default]
    North,
    /// Pitch lifts it towards the ISS velocity projected on the local tangent plane.
    Forward,
}

impl std::str::FromStr for OrientationMode {
    type Err = crate::Error;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "north" => Ok(OrientationMode::North),
            "forward" => Ok(OrientationMode::Forward),
            other => Err(crate::Error::param(
                "orientation mode",
                format!("'{other}' is neither 'north' nor 'forward'"),
            )),
        }
    }
}

/// Yaw, pitch and roll of the handheld camera, radians.
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pointing {
    pub yaw_rad: f64,
    pub pitch_rad: f64,
    pub roll_rad: f64,
    pub mode: OrientationMode,
}

impl Pointing {
    /// From degrees (for the CLI and configuration files).
    pub fn from_degrees(
        yaw_deg: f64,
        pitch_deg: f64,
        roll_deg: f64,
        mode: OrientationMode,
    ) -> Self {
        Pointing {
            yaw_rad: yaw_deg.to_radians(),
            pitch_rad: pitch_deg.to_radians(),
            roll_rad: roll_deg.to_radians(),
            mode,
        }
    }
}

/// Rodrigues rotation matrix about unit axis `k` by `angle` (eq. 9):
/// R = cosϕ I + (1 − cosϕ) k kᵀ + sinϕ [k]×.
pub fn rodrigues(k: DVec3, angle: f64) -> DMat3 {
    let (s, c) = angle.sin_cos();
    let kkt = DMat3::from_cols(k * k.x, k * k.y, k * k.z);
    let kx = DMat3::from_cols(
        DVec3::new(0.0, k.z, -k.y),
        DVec3::new(-k.z, 0.0, k.x),
        DVec3::new(k.y, -k.x, 0.0),
    );
    DMat3::IDENTITY * c + kkt * (1.0 - c) + kx * s
}

/// The horizontal reference direction H0: north, or the unit projection of
/// the velocity on the tangent plane, F = v − (v·U)U (Forward mode).
/// Falls back to north when the velocity is vertical or zero.
pub fn horizontal_reference(enu: &Enu, mode: OrientationMode, velocity_ecef: DVec3) -> DVec3 {
    match mode {
        OrientationMode::North => enu.north,
        OrientationMode::Forward => {
            let f = velocity_ecef - velocity_ecef.dot(enu.up) * enu.up;
            f.try_normalize().unwrap_or(enu.north)
        }
    }
}

/// Camera-to-ECEF rotation R_cam = [x_cam y_cam z_cam] (eq. 12) for a camera
/// above the sub-satellite point (`lat_rad`, `lon_rad`) of `earth`.
///
/// `velocity_ecef` is only used in Forward mode (any unit). At pitch 0 the
/// paper's initial up vector u0 = U − (U·d0)d0 vanishes; its limit as θ → 0,
/// H0, is used instead so that the image's up is H0 at nadir.
pub fn camera_rotation(
    earth: &EarthModel,
    lat_rad: f64,
    lon_rad: f64,
    velocity_ecef: DVec3,
    pointing: &Pointing,
) -> DMat3 {
    let _ = earth; // both models share the normal-based N–E–U frame of eqs. 4–6
    let enu = Enu::at(lat_rad, lon_rad);
    let u = enu.up;
    let d = -u; // nadir D
    let h0 = horizontal_reference(&enu, pointing.mode, velocity_ecef);
    let (st, ct) = pointing.pitch_rad.sin_cos();
    let d0 = ct * d + st * h0; // eq. 7
    let u0 = (u - u.dot(d0) * d0).try_normalize().unwrap_or(h0);
    let ry = rodrigues(u, pointing.yaw_rad); // eqs. 8–9
    let d1 = ry * d0;
    let u1 = ry * u0;
    let r1 = d1.cross(u1);
    let (sr, cr) = pointing.roll_rad.sin_cos();
    let up = cr * u1 + sr * r1; // eq. 10
    let right = -sr * u1 + cr * r1; // eq. 11
    DMat3::from_cols(right, up, -d1) // eq. 12
}

#[cfg(test)]
mod tests {
    use super::*;

    const LAT: f64 = 0.6;
    const LON: f64 = -1.7;

    fn rot(p: Pointing) -> DMat3 {
        // A velocity heading north-east.
        let enu = Enu::at(LAT, LON);
        let v = (enu.north + enu.east) * 7660.0 + enu.up * 3.0;
        camera_rotation(&EarthModel::Wgs84, LAT, LON, v, &p)
    }

    fn assert_orthonormal(m: DMat3) {
        let i = m.transpose() * m;
        for c in 0..3 {
            for r in 0..3 {
                let e = if c == r { 1.0 } else { 0.0 };
                assert!((i.col(c)[r] - e).abs() < 1e-12);
            }
        }
        assert!((m.determinant() - 1.0).abs() < 1e-12, "right-handed");
    }

    #[test]
    fn bases_are_orthonormal_and_right_handed() {
        for yaw in [-3.0, -0.4, 0.0, 1.2] {
            for pitch in [0.0, 0.3, 1.2] {
                for roll in [-0.5, 0.0, 0.2] {
                    for mode in [OrientationMode::North, OrientationMode::Forward] {
                        assert_orthonormal(rot(Pointing {
                            yaw_rad: yaw,
                            pitch_rad: pitch,
                            roll_rad: roll,
                            mode,
                        }));
                    }
                }
            }
        }
    }

    #[test]
    fn pitch_zero_is_nadir() {
        let m = rot(Pointing::default());
        let enu = Enu::at(LAT, LON);
        assert!((-m.z_axis - (-enu.up)).length() < 1e-12);
        // Image up is north at nadir in North mode.
        assert!((m.y_axis - enu.north).length() < 1e-12);
    }

    #[test]
    fn north_mode_tilts_towards_north() {
        let p = Pointing {
            pitch_rad: 0.5,
            ..Default::default()
        };
        let f = -rot(p).z_axis;
        let enu = Enu::at(LAT, LON);
        assert!((f.dot(-enu.up) - 0.5f64.cos()).abs() < 1e-12);
        assert!((f.dot(enu.north) - 0.5f64.sin()).abs() < 1e-12);
        assert!(f.dot(enu.east).abs() < 1e-12);
        // The image's up points away from the ground (towards the horizon).
        assert!(rot(p).y_axis.dot(enu.up) > 0.0);
    }

    #[test]
    fn forward_mode_tilts_towards_ground_track() {
        let p = Pointing {
            pitch_rad: 0.5,
            mode: OrientationMode::Forward,
            ..Default::default()
        };
        let f = -rot(p).z_axis;
        let enu = Enu::at(LAT, LON);
        let ne = (enu.north + enu.east).normalize();
        assert!((f.dot(ne) - 0.5f64.sin()).abs() < 1e-12);
    }

    #[test]
    fn positive_yaw_turns_north_towards_west() {
        let p = Pointing {
            pitch_rad: 0.5,
            yaw_rad: 0.3,
            ..Default::default()
        };
        let f = -rot(p).z_axis;
        let enu = Enu::at(LAT, LON);
        assert!(f.dot(enu.east) < 0.0, "yaw sign: +yaw turns towards west");
        assert!((f.dot(enu.east) + 0.5f64.sin() * 0.3f64.sin()).abs() < 1e-12);
        // Yaw leaves the off-nadir angle unchanged.
        assert!((f.dot(-enu.up) - 0.5f64.cos()).abs() < 1e-12);
    }

    #[test]
    fn roll_keeps_view_axis_and_rotates_up_towards_right() {
        let base = rot(Pointing {
            pitch_rad: 0.4,
            ..Default::default()
        });
        let rolled = rot(Pointing {
            pitch_rad: 0.4,
            roll_rad: 0.25,
            ..Default::default()
        });
        assert!((base.z_axis - rolled.z_axis).length() < 1e-12);
        assert!((rolled.y_axis.dot(base.x_axis) - 0.25f64.sin()).abs() < 1e-12);
    }

    #[test]
    fn rodrigues_matches_glam_axis_angle() {
        let k = DVec3::new(0.3, -0.5, 0.8).normalize();
        let a = rodrigues(k, 0.77);
        let b = DMat3::from_axis_angle(k, 0.77);
        for c in 0..3 {
            assert!((a.col(c) - b.col(c)).length() < 1e-12);
        }
    }
}
